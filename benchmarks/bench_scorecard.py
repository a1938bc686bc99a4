"""The robustness scorecard's wall time with its runs' physics batched against one run at a time
(issue 30), measured in the same run: ``paper_controllers --quick`` (4 controllers x 21 levels x 3
seeds, 204 distinct 10 s runs), serially in this process and on the default local cluster (one
worker per core), interleaved repeats, medians; every row of the two results tables is checked equal
(timings aside).

    python benchmarks/bench_scorecard.py [--repeats 1] [--spec paper_controllers] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from machine import machine  # benchmarks/machine.py

from quadpend.apps import robustness
from quadpend.apps.sweep import Results

TIMINGS = ("wall", "real_time", "_ms", "deadline")


def _rows(folder: Path, name: str) -> dict[str, dict]:
    rows = Results(folder / name).rows
    return {r["run_id"]: {k: v for k, v in r.items() if not any(t in k for t in TIMINGS)} for r in rows}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--spec", default="paper_controllers")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    times: dict[str, list[float]] = {}
    same = True
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(a.repeats):
            for workers, where in ((0, "serial"), (None, "local cluster")):
                tables = {}
                for batched in (False, True):
                    out = Path(tmp) / f"{rep}-{where}-{batched}"
                    t = time.perf_counter()
                    robustness.main(a.spec, out=str(out), workers=workers, quick=True, quiet=True, batched=batched)
                    times.setdefault(f"{where}, {'batched' if batched else 'one run at a time'}", []).append(
                        time.perf_counter() - t
                    )
                    tables[batched] = _rows(out, robustness.load_spec(robustness.resolve_spec(a.spec)).spec.name)
                same = same and tables[True] == tables[False]
    load1 = os.getloadavg()[0]
    med = {k: statistics.median(v) for k, v in times.items()}
    rows = []
    for where in ("serial", "local cluster"):
        before, after = med[f"{where}, one run at a time"], med[f"{where}, batched"]
        rows.append({"mode": where, "before_s": before, "after_s": after, "speedup": before / after})
    print(
        f"{a.spec} --quick, {a.repeats} repeat(s), medians; machine: {machine()}; "
        f"load average {load0:.1f} at the start, {load1:.1f} at the end; results tables equal: {same}"
    )
    print(f"{'mode':15s} {'one at a time [s]':>18s} {'batched [s]':>12s} {'speedup':>8s}")
    for r in rows:
        print(f"{r['mode']:15s} {r['before_s']:18.1f} {r['after_s']:12.1f} {r['speedup']:7.2f}x")
    if a.out:
        doc = {
            "command": "python benchmarks/bench_scorecard.py " + " ".join(sys.argv[1:]),
            "machine": machine(),
            "cpu_count": os.cpu_count(),
            "load_average_1min": {"start": round(load0, 2), "end": round(load1, 2)},
            "spec": a.spec,
            "repeats": a.repeats,
            "tables_equal": same,
            "date": time.strftime("%Y-%m-%d"),
            "rows": rows,
        }
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {a.out}")
    if not same:
        raise SystemExit("the batched results differ from the runs alone")


if __name__ == "__main__":
    main()
