"""Regenerate the X_f goldens the tests compare against (tests/golden/xf_paper.json): the terminal
set of the paper's regulation MPC (scenarios/paper/fig4_mpc_outside_xf.yaml), computed from scratch.

    python scripts/xf_goldens.py           # rewrite the golden file
    python scripts/xf_goldens.py --check   # exit 1 if a fresh computation is outside its tolerances

Tolerances: ``k_star`` and ``n_before`` are exact (``n_before`` is (k* + 1) times the constraint rows);
``n_after`` (the rows left by the LP redundancy removal) may move by ``n_after_tolerance`` rows
between LP solver versions on near-degenerate rows.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "tests" / "golden" / "xf_paper.json"
SCENARIO = "paper/fig4_mpc_outside_xf.yaml"
N_AFTER_TOLERANCE = 2


def compute() -> dict:
    from quadpend.apps.analysis import Design
    from quadpend.core.paths import scenarios_dir
    from quadpend.pipeline import build
    from quadpend.sim.scenario import load_scenario

    path = scenarios_dir() / SCENARIO
    scn = load_scenario(path)
    setup = build(scn, str(path))
    xf = Design.from_context(scn.controller, setup.context).terminal_set(use_cache=False)
    return {
        "scenario": SCENARIO,
        "k_star": xf.k_star,
        "n_before": xf.n_before,
        "n_after": xf.n_after,
        "n_after_tolerance": N_AFTER_TOLERANCE,
        "paper": {"n_after": 320},
        "command": "python scripts/xf_goldens.py",
    }


def within(golden: dict, fresh: dict) -> list[str]:
    """What of ``fresh`` is outside ``golden``'s tolerances (empty: it agrees)."""
    bad = [k for k in ("k_star", "n_before") if fresh[k] != golden[k]]
    if abs(fresh["n_after"] - golden["n_after"]) > golden["n_after_tolerance"]:
        bad.append("n_after")
    return [f"{k}: golden {golden[k]}, now {fresh[k]}" for k in bad]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the golden file instead of writing it")
    a = ap.parse_args(argv)
    fresh = compute()
    if a.check:
        bad = within(json.loads(GOLDEN.read_text()), fresh)
        print("\n".join(bad) or "X_f goldens agree")
        return 1 if bad else 0
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_text(json.dumps(fresh, indent=1) + "\n")
    print(f"wrote {GOLDEN}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
