"""The studies over many runs that the docs quote: the Monte Carlo of the regulation MPC and the
output MPC's gust rejection over 50 noise seeds (the shipped sweeps ``monte_carlo`` and
``fig11_seeds``), summarised into ``docs/data/studies.json``.

    python scripts/studies.py              # ~2 min on 2 cores; rewrites docs/data/studies.json
    python scripts/studies.py --check      # exit 1 if the data differ from the committed file

The runs are deterministic (seeded), so the summary is too: a slow test regenerates it and fails on
any difference (``tests/test_studies.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "docs" / "data" / "studies.json"
WIND_TOL_M = 0.01  # the acceptance: the xy error back below 1 cm inside each wind window


def _rows(name: str, out: Path, workers: int | None) -> list[dict]:
    from quadpend.apps import sweep
    from quadpend.core.paths import sweeps_dir

    spec, runs = sweep.load_spec(sweeps_dir() / f"{name}.yaml")
    results = sweep.Results(out / name)
    sweep.execute(runs, results, spec.batch_size, None, workers)
    ids = {r.run_id for r in runs}
    return [r for r in results.rows if r["run_id"] in ids]


def _pct(values: list[float], q: float) -> float:
    return round(float(np.percentile(values, q)), 3)


def summarise(mc: list[dict], f11: list[dict]) -> dict:
    ok = [r for r in mc if r["status"] == "ok"]
    settle = [r["settling_time_s.r"] for r in ok if r["settling_time_s.r"] is not None]
    mc_out = {
        "runs": len(mc),
        "balanced": len(ok),
        "fell": sum(r["status"] == "fell" for r in mc),
        "settled_r": len(settle),
        "settle_r_median_s": _pct(settle, 50),
        "settle_r_p10_s": _pct(settle, 10),
        "settle_r_p90_s": _pct(settle, 90),
    }

    def meets(r):
        return all(
            r[f"wind_windows.{i}.recovery_time_s"] is not None and r[f"wind_windows.{i}.end_error_m"] < WIND_TOL_M
            for i in (0, 1)
        )

    met = [r for r in f11 if r["status"] == "ok" and meets(r)]
    missed = [r for r in f11 if r not in met]
    gust_end = [r["wind_windows.0.end_error_m"] for r in missed if r.get("wind_windows.0.end_error_m") is not None]
    f11_out = {
        "runs": len(f11),
        "balanced": sum(r["status"] == "ok" for r in f11),
        "met": len(met),
        "missed": len(missed),
        "tracked_step": sum((r.get("final_abs_error.x") or 1.0) < 0.01 for r in f11),
        "missed_gust_end_min_cm": round(100 * min(gust_end), 2) if gust_end else None,
        "missed_gust_end_max_cm": round(100 * max(gust_end), 2) if gust_end else None,
    }
    return {
        "monte_carlo": mc_out,
        "fig11_seeds": f11_out,
        "command": "python scripts/studies.py",
        "sweeps": ["sweeps/monte_carlo.yaml", "sweeps/fig11_seeds.yaml"],
    }


def compute(workers: int | None = None) -> dict:
    with tempfile.TemporaryDirectory() as d:
        return summarise(_rows("monte_carlo", Path(d), workers), _rows("fig11_seeds", Path(d), workers))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/data/studies.json differs")
    ap.add_argument("--workers", type=int, default=None, help="local dask workers (0: serial)")
    a = ap.parse_args(argv)
    got = compute(a.workers)
    text = json.dumps(got, indent=1, sort_keys=True) + "\n"
    if a.check:
        same = DATA.exists() and DATA.read_text() == text
        print("docs/data/studies.json is current" if same else f"docs/data/studies.json differs:\n{text}")
        return 0 if same else 1
    DATA.parent.mkdir(parents=True, exist_ok=True)
    DATA.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
