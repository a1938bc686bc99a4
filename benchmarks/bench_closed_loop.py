"""Real-time factor of 20 s episodes against MuJoCo alone (issues 3 and 17).

Baseline, measured in the same run, interleaved with every case: MuJoCo stepping the same 10,000
RK4 physics steps with nothing else (``mj_step(nstep=...)`` at hover, the ceiling for any closed
loop). A second one: the bare physics of the LQR episode itself, its applied commands replayed one
``mj_step(nstep=steps per period)`` per period (the same trajectory, nothing else). Cases: the LQR
episode (``run`` only; then with its metrics; then with the ``.rrd`` recording), the LQR at 100 Hz
(5 physics steps a period: the runner's per-period cost shows most), and a 20 s regulation-MPC
episode with metrics and recording. Times are medians over repeats, in wall time and in the
thread's CPU time (``time.thread_time``: on a shared machine the wall time adds descheduling, the
CPU time does not). The last column is what the closed loop adds per control period, in CPU time.
Goals (issue 17): the LQR episode without recording within 1.1x of the physics alone; the MPC
episode with recording at >= 400x real time.

    python benchmarks/bench_closed_loop.py [--repeats 7] [--save]

``--save`` writes the table to ``docs/data/bench_closed_loop.json`` (the docs' benchmarks page).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
from machine import command, load, machine, save, sig  # benchmarks/machine.py

from quadpend.pipeline import build, run
from quadpend.sim.metrics import compute_metrics
from quadpend.sim.recording import save_recording
from quadpend.sim.scenario import scenario_from_dict

LQR = {"name": "bench", "x0": {"r": 0.01, "x": 0.2}, "timing": {"duration_s": 20.0}}
MPC = {
    "name": "bench_mpc",
    "timing": {"duration_s": 20.0},
    "x0": {"beta": 0.1, "s": 0.05, "y": 0.12, "z": 0.1, "alpha": 0.12, "r": 0.01, "x": 0.2},
    "constraints": {"r": 0.25, "s": 0.25, "beta": 0.5, "gamma": 0.5, "xdot": 4.0, "ydot": 4.0, "zdot": 4.0},
    "controller": {"type": "mpc"},
}
CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}


LQR_100HZ = {**LQR, "name": "bench_100hz", "timing": {"duration_s": 20.0, "ctrl_dt_s": 0.01}}
COLUMNS = [
    "case",
    "wall [ms]",
    "CPU [ms]",
    "real-time factor, wall [x]",
    "vs physics only, CPU [x]",
    "vs its physics replayed, CPU [x]",
    "added per period, CPU [µs]",
    "goal",
]


def physics_only(setup) -> None:
    plant = setup.plant
    plant.reset(setup.x0)
    plant.set_thrust(np.full(4, setup.params.hover_thrust_N))
    mujoco.mj_step(plant.model, plant.data, nstep=setup.n_ctrl * setup.steps_per_ctrl)


def replay(setup, thrust_N: np.ndarray) -> None:
    """The episode's physics and nothing else: its rotor thrusts (K, 4) N, one per period."""
    plant, spc = setup.plant, setup.steps_per_ctrl
    plant.reset(setup.x0)
    m, d = plant.model, plant.data
    assert thrust_N.shape == (setup.n_ctrl, 4), "replay takes one thrust row per control period"
    for u in thrust_N:
        plant.set_thrust(u)
        mujoco.mj_step(m, d, nstep=spc)


def episode(setup, metrics: bool, record_dir: Path | None) -> None:
    tr = run(setup)
    assert tr.status == "ok", tr.message
    if metrics or record_dir is not None:
        m = compute_metrics(tr)
    if record_dir is not None:
        save_recording(record_dir / f"{setup.scenario.name}.rrd", tr, setup.scenario.name, m, setup.geometry)


def timed(fn) -> dict[str, float]:
    t = {k: c() for k, c in CLOCKS.items()}
    fn()
    return {k: c() - t[k] for k, c in CLOCKS.items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--save", action="store_true", help="write the table to docs/data/bench_closed_loop.json")
    a = ap.parse_args()
    load_start = load()
    lqr, mpc = build(scenario_from_dict(LQR)), build(scenario_from_dict(MPC))
    lqr100 = build(scenario_from_dict(LQR_100HZ))
    sim_s = LQR["timing"]["duration_s"]
    thrust = run(lqr).thrust_cmd_N  # what the LQR episode's rotors are driven to, per period
    periods = {
        "LQR, run only": lqr.n_ctrl,
        "LQR, run + metrics": lqr.n_ctrl,
        "LQR, run + metrics + .rrd": lqr.n_ctrl,
        "LQR at 100 Hz, run only": lqr100.n_ctrl,
        "MPC, run only": mpc.n_ctrl,
        "MPC, run + metrics + .rrd": mpc.n_ctrl,
    }
    with tempfile.TemporaryDirectory() as d:
        out = Path(d)
        cases = {
            "physics only (baseline)": lambda: physics_only(lqr),
            "LQR's physics, replayed": lambda: replay(lqr, thrust),
            "LQR, run only": lambda: episode(lqr, False, None),
            "LQR, run + metrics": lambda: episode(lqr, True, None),
            "LQR, run + metrics + .rrd": lambda: episode(lqr, True, out),
            "LQR at 100 Hz, run only": lambda: episode(lqr100, False, None),
            "MPC, run only": lambda: episode(mpc, False, None),
            "MPC, run + metrics + .rrd": lambda: episode(mpc, True, out),
        }
        for fn in cases.values():  # warm up imports and caches
            fn()
        res = {k: [] for k in cases}
        for _ in range(a.repeats):  # interleaved: a busy machine shows up in every case
            for k, fn in cases.items():
                res[k].append(timed(fn))
    med = {k: {c: statistics.median(r[c] for r in v) for c in CLOCKS} for k, v in res.items()}
    base, same = med["physics only (baseline)"], med["LQR's physics, replayed"]
    goals = {
        "LQR, run only": ("<= 1.1x physics", lambda m: m["cpu"] / base["cpu"] <= 1.1),
        "MPC, run + metrics + .rrd": (">= 400x real time", lambda m: sim_s / m["wall"] >= 400),
    }
    rows = []
    for k, m in med.items():
        goal = goals.get(k)
        rows.append(
            [
                k,
                sig(m["wall"] * 1e3),
                sig(m["cpu"] * 1e3),
                sig(sim_s / m["wall"], 3),
                sig(m["cpu"] / base["cpu"], 3),
                sig(m["cpu"] / same["cpu"], 3) if k.startswith("LQR,") else None,
                sig((m["cpu"] - base["cpu"]) / periods[k] * 1e6, 3) if k in periods else None,
                None if goal is None else f"{goal[0]}: {'met' if goal[1](m) else 'missed'}",
            ]
        )
    print(f"20 s episodes, {a.repeats} interleaved repeats, medians; machine: {machine()}")
    print(
        f"{'case':28s} {'wall [ms]':>10s} {'cpu [ms]':>9s} {'RTF wall':>9s} {'vs physics (cpu)':>17s} "
        f"{'vs replay':>10s} {'per period':>11s}  goal"
    )
    for k, wall, cpu, rtf, vs_base, vs_replay, added, goal in rows:
        print(
            f"{k:28s} {wall:10.1f} {cpu:9.1f} {rtf:8.0f}x {vs_base:16.2f}x "
            + (f"{vs_replay:9.2f}x " if vs_replay is not None else " " * 11)
            + (f"{added:8.0f} us" if added is not None else " " * 11)
            + f"  {goal or ''}"
        )
    if a.save:
        by = {r[0]: r for r in rows}
        lqr_row, mpc_row = by["LQR, run only"], by["MPC, run + metrics + .rrd"]
        save(
            "closed_loop",
            COLUMNS,
            rows,
            command(),
            {
                "repeats": a.repeats,
                "load_start": load_start,
                "load_end": load(),
                "physics_rtf": by["physics only (baseline)"][3],
                "physics_wall_ms": by["physics only (baseline)"][1],
                "replay_vs_physics": by["LQR's physics, replayed"][4],
                "lqr_vs_physics": lqr_row[4],
                "lqr_vs_replay": lqr_row[5],
                "lqr_per_period_us": lqr_row[6],
                "lqr_goal": "LQR episode without recording within 1.1x of the physics alone (CPU time)",
                "lqr_goal_status": lqr_row[7].rsplit(": ", 1)[1],
                "lqr_100hz_vs_physics": by["LQR at 100 Hz, run only"][4],
                "mpc_rtf": mpc_row[3],
                "mpc_vs_physics": mpc_row[4],
                "mpc_goal": "20 s MPC episode with metrics and recording at >= 400x real time (wall time)",
                "mpc_goal_status": mpc_row[7].rsplit(": ", 1)[1],
                # what the 400x goal leaves for a 20 s episode, against what the physics alone takes
                "mpc_goal_budget_ms": sim_s / 400 * 1e3,
                "physics_over_mpc_budget": sig(by["physics only (baseline)"][1] / (sim_s / 400 * 1e3), 3),
            },
        )


if __name__ == "__main__":
    main()
