"""Real-time factor of a 20 s LQR episode, with and without recording (issue 3).

Baseline, measured in the same run: MuJoCo stepping the same 10,000 physics steps with nothing else
(the ceiling for any closed loop). Prints medians over repeats and ratios against the baseline.

    python benchmarks/bench_closed_loop.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from quadpend.sim.metrics import compute_metrics
from quadpend.sim.recording import save_recording
from quadpend.pipeline import build, run
from quadpend.sim.scenario import scenario_from_dict

EPISODE = {"name": "bench", "x0": {"r": 0.01, "x": 0.2}, "timing": {"duration_s": 20.0}}


def physics_only(setup) -> float:
    plant = setup.plant
    plant.reset(setup.x0)
    plant.set_thrust(np.full(4, setup.params.hover_thrust_N))
    t = time.perf_counter()
    for _ in range(setup.n_ctrl * setup.steps_per_ctrl // setup.steps_per_record):
        mujoco.mj_step(plant.model, plant.data, nstep=setup.steps_per_record)
    return time.perf_counter() - t


def episode(setup, record_dir: Path | None) -> float:
    t = time.perf_counter()
    tr = run(setup)
    m = compute_metrics(tr)
    if record_dir is not None:
        save_recording(record_dir / "bench.rrd", tr, "bench", m, setup.geometry)
    assert tr.status == "ok"
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    setup = build(scenario_from_dict(EPISODE))
    sim_s = EPISODE["timing"]["duration_s"]
    episode(setup, None)  # warm up imports and caches
    res = {"physics only (baseline)": [], "closed loop, no recording": [], "closed loop + .rrd": []}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(a.repeats):
            res["physics only (baseline)"].append(physics_only(setup))
            res["closed loop, no recording"].append(episode(setup, None))
            res["closed loop + .rrd"].append(episode(setup, Path(d)))
    base = statistics.median(res["physics only (baseline)"])
    goals = {"closed loop, no recording": 200, "closed loop + .rrd": 100}
    print(f"20 s LQR episode, {a.repeats} repeats, medians (real-time factor = simulated / wall time)")
    print(f"{'case':28s} {'wall [ms]':>10s} {'RTF':>7s} {'vs baseline':>12s} {'goal':>6s}")
    for k, v in res.items():
        med = statistics.median(v)
        goal = goals.get(k)
        flag = "" if goal is None else (f">= {goal}" + (" ok" if sim_s / med >= goal else " MISS"))
        print(f"{k:28s} {med*1e3:10.1f} {sim_s/med:7.0f} {med/base:11.2f}x {flag:>6s}")


if __name__ == "__main__":
    main()
