"""Stability-analysis timings (issue 7): X_f for the 16-state paper setting, an exact 2-D slice of
X_N with 64 directions, and a 50 x 50 feasibility grid. Medians of repeats; goals 5 s, 10 s, 60 s.

    python benchmarks/bench_sets.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from quadpend.apps.analysis import Design, slice_xn
from quadpend.core.layout import STATES
from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build
from quadpend.sim.scenario import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    path = scenarios_dir() / "paper/fig4_mpc_outside_xf.yaml"
    scn = load_scenario(path)
    d = Design.from_context(scn.controller, build(scn, str(path)).context)
    t_xf, t_poly, t_grid = [], [], []
    for _ in range(a.repeats):
        t = time.perf_counter()
        xf = d.terminal_set(use_cache=False)
        t_xf.append(time.perf_counter() - t)
        fs = d.feasible_set(xf)
        t = time.perf_counter()
        poly = fs.slice_polygon(np.zeros(16), STATES.index("r"), STATES.index("rdot"), 64)
        t_poly.append(time.perf_counter() - t)
    t = time.perf_counter()
    sl = slice_xn(d, xf, ("r", "rdot"), np.zeros(16), grid=50, exact=False)
    t_grid.append(time.perf_counter() - t)
    print(
        f"X_f: k* = {xf.k_star}, {xf.n_before} -> {xf.n_after} inequalities; exact slice: {len(poly)} vertices; "
        f"grid {sl.feasible.mean():.1%} feasible"
    )
    for name, ts, goal in (
        ("X_f, 16 states (no cache)", t_xf, 5),
        ("exact slice, 64 directions", t_poly, 10),
        ("50 x 50 feasibility grid", t_grid, 60),
    ):
        med = statistics.median(ts)
        print(f"{name:32s} {med:8.2f} s   goal <= {goal} s: {'ok' if med <= goal else 'MISS'} ({med / goal:.2f} of it)")


if __name__ == "__main__":
    main()
