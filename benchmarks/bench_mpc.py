"""Regulation-MPC solve time per backend over a 150-step closed loop on MuJoCo (issue 4), against
the paper's approach of rebuilding a cvxpy problem every step (the baseline, same states, same run),
plus the real-time factor of a 20 s MPC episode with recording.

    pip install -e ".[bench]"; python benchmarks/bench_mpc.py [--repeats 7] [--save]

Goals on the 2-core machine: default backend median <= 0.1 ms and p95 <= 0.2 ms; OSQP median <= 1 ms;
default >= 300x faster than the rebuild; 20 s episode >= 100x real time with recording. ``--save``
writes the table and the episode's numbers to ``docs/data/bench_mpc.json`` (the docs' benchmarks page).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_closed_loop import physics_only
from machine import command, load, machine, save, sig  # benchmarks/machine.py

from quadpend.pipeline import build, run
from quadpend.sim.metrics import compute_metrics
from quadpend.sim.recording import save_recording
from quadpend.sim.scenario import scenario_from_dict

X0 = {"beta": 0.1, "s": 0.05, "y": 0.12, "z": 0.1, "alpha": 0.12, "r": 0.01, "x": 0.2}
BOUNDS = {"r": 0.25, "s": 0.25, "beta": 0.5, "gamma": 0.5, "xdot": 4.0, "ydot": 4.0, "zdot": 4.0}
STEPS = 150

# Each backend as the controller runs it (the exact interior shortcut first: the backend is called
# only when the unconstrained optimum violates a constraint) and with the backend called every step.
CASES = {
    "daqp, condensed (default)": {"type": "mpc"},
    "daqp, condensed, solver every step": {"type": "mpc", "interior_shortcut": False},
    "osqp, sparse, hard first": {"type": "mpc", "solver": "osqp"},
    "osqp, sparse, solver every step": {"type": "mpc", "solver": "osqp", "interior_shortcut": False},
}


def scenario(ctrl, duration):
    return scenario_from_dict(
        {"name": "bench_mpc", "x0": X0, "constraints": BOUNDS, "controller": ctrl, "timing": {"duration_s": duration}}
    )


def closed_loop(ctrl):
    setup = build(scenario(ctrl, STEPS * 0.1))
    tr = run(setup)
    assert tr.status == "ok", tr.message
    return tr, tr.info["solve_ms"], tr.info["qp_interior"] > 0.5


def cvxpy_rebuild(states: np.ndarray, setup) -> np.ndarray:
    """What the paper's CVX code does: formulate and solve the QP from scratch at every step."""
    import cvxpy as cp

    from quadpend.controllers.design.gains import dlqr
    from quadpend.core.layout import STATES

    dm = setup.context.discrete_model()
    Q, R = 10 * np.eye(16), 0.1 * np.eye(4)
    P = dlqr(dm, Q, R).P
    idx = STATES.indices(BOUNDS)
    b = np.array(list(BOUNDS.values()))
    N = 20
    times = []
    for x0 in states:
        t0 = time.perf_counter()
        x = cp.Variable((16, N + 1))
        u = cp.Variable((4, N))
        cost, cons = 0, [x[:, 0] == x0]
        for k in range(N):
            cost += cp.quad_form(x[:, k], Q) + cp.quad_form(u[:, k], R)
            cons += [x[:, k + 1] == dm.A @ x[:, k] + dm.B @ u[:, k], cp.abs(u[:, k]) <= 0.1, cp.abs(x[idx, k + 1]) <= b]
        cost += cp.quad_form(x[:, N], cp.psd_wrap(P))
        cp.Problem(cp.Minimize(cost), cons).solve()
        times.append(time.perf_counter() - t0)
    return np.array(times) * 1e3


COLUMNS = [
    "backend",
    "median [ms]",
    "p95 [ms]",
    "speed-up vs rebuild [x]",
    "constrained steps: median [ms]",
    "goal",
]
DEFAULT, OSQP, BASELINE = "daqp, condensed (default)", "osqp, sparse, hard first", "cvxpy rebuilt every step (baseline)"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7, help="repeats of the 20 s episode")
    ap.add_argument("--save", action="store_true", help="write the table to docs/data/bench_mpc.json")
    a = ap.parse_args()
    repeats, load_start = a.repeats, load()
    print(f"machine: {machine()}")
    rows, constrained = {}, {}
    states = interior = None
    for name, ctrl in CASES.items():
        tr, ms, inside = closed_loop(ctrl)
        rows[name] = ms
        if interior is None:
            interior = inside
            states = tr.x_hat - tr.x_ref
            setup = build(scenario(ctrl, 1.0))
        constrained[name] = ms[~interior]  # the steps whose QP has an active constraint
    try:
        rows[BASELINE] = cvxpy_rebuild(states, setup)
    except ImportError:
        print("cvxpy not installed (pip install -e '.[bench]'): no rebuild baseline")
    base = rows.get(BASELINE)
    med = {k: float(np.median(v)) for k, v in rows.items()}
    p95 = {k: float(np.percentile(v, 95)) for k, v in rows.items()}
    speedup = None if base is None else med[BASELINE] / med[DEFAULT]
    goals = {  # (goal, met)
        DEFAULT: ("median <= 0.1 ms, p95 <= 0.2 ms", med[DEFAULT] <= 0.1 and p95[DEFAULT] <= 0.2),
        OSQP: ("median <= 1 ms", med[OSQP] <= 1.0),
    }
    if speedup is not None:
        goals[BASELINE] = ("default >= 300x faster", speedup >= 300)
    n_con = int((~interior).sum())
    print(
        f"MPC N = 20, {STEPS}-step closed loop on MuJoCo from the paper's start state; per-step solve time "
        f"({n_con} of {interior.size} steps have an active constraint)"
    )
    print(
        f"{'backend':40s} {'median [ms]':>12s} {'p95 [ms]':>10s} {'speed-up vs rebuild':>20s} "
        f"{'constrained steps: median [ms]':>31s}  goal"
    )
    table = []
    for name in rows:
        con = constrained.get(name)
        g = goals.get(name)
        table.append(
            [
                name,
                sig(med[name], 3),
                sig(p95[name], 3),
                None if base is None else sig(med[BASELINE] / med[name], 3),
                sig(float(np.median(con)), 3) if con is not None and con.size else None,
                None if g is None else f"{g[0]}: {'met' if g[1] else 'missed'}",
            ]
        )
        sp = "" if base is None else f"{med[BASELINE] / med[name]:19.0f}x"
        cs = f"{np.median(con):31.3f}" if con is not None and con.size else " " * 31
        print(f"{name:40s} {med[name]:12.3f} {p95[name]:10.3f} {sp:>20s} {cs}  {table[-1][-1] or ''}")

    # the 20 s episode, interleaved with its baseline (MuJoCo alone stepping the same physics) so a
    # busy machine shows up in both
    setup = build(scenario({"type": "mpc"}, 20.0))
    walls, base_walls = [], []
    with tempfile.TemporaryDirectory() as d:
        tr = run(setup)  # warm up: first calls, rerun's start-up
        save_recording(Path(d) / "w.rrd", tr, "bench", compute_metrics(tr), setup.geometry)
        for _ in range(repeats):
            t0 = time.perf_counter()
            physics_only(setup)
            base_walls.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            tr = run(setup)
            save_recording(Path(d) / "b.rrd", tr, "bench", compute_metrics(tr), setup.geometry)
            walls.append(time.perf_counter() - t0)
    emed, bmed = statistics.median(walls), statistics.median(base_walls)
    rtf = 20 / emed
    print(
        f"20 s regulation-MPC episode with recording: {emed * 1e3:.0f} ms median of {repeats} -> {rtf:.0f}x real time "
        f"(goal 100x: {'met' if rtf >= 100 else 'missed'}); physics alone {bmed * 1e3:.0f} ms ({20 / bmed:.0f}x): "
        f"the episode costs {emed / bmed:.2f}x the physics"
    )
    if a.save:
        status = {k: "met" if v[1] else "missed" for k, v in goals.items()}
        save(
            "mpc",
            COLUMNS,
            table,
            command(),
            {
                "repeats": repeats,
                "load_start": load_start,
                "load_end": load(),
                "steps": STEPS,
                "constrained_steps": n_con,
                "default_median_ms": sig(med[DEFAULT], 3),
                "default_p95_ms": sig(p95[DEFAULT], 3),
                "default_goal_status": status[DEFAULT],
                "osqp_median_ms": sig(med[OSQP], 3),
                "osqp_goal_status": status[OSQP],
                "rebuild_median_ms": None if base is None else sig(med[BASELINE], 3),
                "speedup_vs_rebuild": None if speedup is None else sig(speedup, 3),
                "speedup_goal_status": status.get(BASELINE, "not measured (cvxpy not installed)"),
                "episode_ms": sig(emed * 1e3, 3),
                "episode_rtf": sig(rtf, 3),
                "episode_goal_status": "met" if rtf >= 100 else "missed",
                "episode_physics_ms": sig(bmed * 1e3, 3),
                "episode_physics_rtf": sig(20 / bmed, 3),
                "episode_vs_physics": sig(emed / bmed, 3),
            },
        )


if __name__ == "__main__":
    main()
