"""Stability-analysis timings (issue 7): X_f for the 16-state paper setting, an exact 2-D slice of
X_N with 64 directions, and a 50 x 50 feasibility grid. Medians of repeats (wall time); goals 5 s,
10 s, 60 s. ``--save`` writes the table to ``docs/data/bench_sets.json`` (the docs' benchmarks page).

    python benchmarks/bench_sets.py [--repeats 3] [--save]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from machine import command, load, machine, save, sig  # benchmarks/machine.py

from quadpend.apps.analysis import Design, slice_xn
from quadpend.core.layout import STATES
from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build
from quadpend.sim.scenario import load_scenario

COLUMNS = ["computation", "wall, median [s]", "process CPU, median [s]", "goal [s]", "share of the goal", "goal"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--save", action="store_true", help="write the table to docs/data/bench_sets.json")
    a = ap.parse_args()
    load_start = load()
    print(f"machine: {machine()}")
    path = scenarios_dir() / "paper/fig4_mpc_outside_xf.yaml"
    scn = load_scenario(path)
    d = Design.from_context(scn.controller, build(scn, str(path)).context)
    t_xf, t_poly, t_grid = [], [], []  # (wall, process CPU) pairs, s

    def timed(times, fn, *args, **kw):
        t, c = time.perf_counter(), time.process_time()
        out = fn(*args, **kw)
        times.append((time.perf_counter() - t, time.process_time() - c))
        return out

    for _ in range(a.repeats):  # each repeat times all three (the grid was timed once before)
        xf = timed(t_xf, d.terminal_set, use_cache=False)
        fs = d.feasible_set(xf)
        poly = timed(t_poly, fs.slice_polygon, np.zeros(16), STATES.index("r"), STATES.index("rdot"), 64)
        sl = timed(t_grid, slice_xn, d, xf, ("r", "rdot"), np.zeros(16), grid=50, exact=False)
    print(
        f"X_f: k* = {xf.k_star}, {xf.n_before} -> {xf.n_after} inequalities; exact slice: {len(poly)} vertices; "
        f"grid {sl.feasible.mean():.1%} feasible; medians of {a.repeats}, wall time (and the process's CPU time, "
        f"all its threads: the machine is shared)"
    )
    rows = []
    for name, ts, goal in (
        ("X_f, 16 states (no cache)", t_xf, 5),
        ("exact slice, 64 directions", t_poly, 10),
        ("50 x 50 feasibility grid", t_grid, 60),
    ):
        med, cpu = statistics.median(w for w, _ in ts), statistics.median(c for _, c in ts)
        rows.append([name, sig(med, 3), sig(cpu, 3), goal, sig(med / goal, 2), "met" if med <= goal else "missed"])
        print(f"{name:32s} {med:8.2f} s (CPU {cpu:.2f} s)   goal <= {goal} s: {rows[-1][-1]} ({med / goal:.2f} of it)")
    if a.save:
        save(
            "sets",
            COLUMNS,
            rows,
            command(),
            {
                "repeats": a.repeats,
                "load_start": load_start,
                "load_end": load(),
                "k_star": int(xf.k_star),
                "inequalities_before": int(xf.n_before),
                "inequalities_after": int(xf.n_after),
                "slice_vertices": len(poly),
                "grid_feasible_share": sig(float(sl.feasible.mean()), 3),
                "goals_met": sum(r[-1] == "met" for r in rows),
                "goals": len(rows),
            },
        )


if __name__ == "__main__":
    main()
