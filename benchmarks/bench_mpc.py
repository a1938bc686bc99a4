"""Regulation-MPC solve time per backend over a 150-step closed loop on MuJoCo (issue 4), against
the paper's approach of rebuilding a cvxpy problem every step (the baseline, same states, same run),
plus the real-time factor of a 20 s MPC episode with recording.

    pip install -e ".[bench]"; python benchmarks/bench_mpc.py [--repeats 7]

Goals on the 2-core machine: default backend median <= 0.1 ms and p95 <= 0.2 ms; OSQP median <= 1 ms;
default >= 300x faster than the rebuild; 20 s episode >= 100x real time with recording.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_closed_loop import physics_only
from machine import machine  # benchmarks/machine.py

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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7, help="repeats of the 20 s episode")
    repeats = ap.parse_args().repeats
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
        rows["cvxpy rebuilt every step (baseline)"] = cvxpy_rebuild(states, setup)
    except ImportError:
        print("cvxpy not installed (pip install -e '.[bench]'): no rebuild baseline")
    base = rows.get("cvxpy rebuilt every step (baseline)")
    print(
        f"MPC N = 20, {STEPS}-step closed loop on MuJoCo from the paper's start state; per-step solve time "
        f"({int((~interior).sum())} of {interior.size} steps have an active constraint)"
    )
    print(
        f"{'backend':40s} {'median [ms]':>12s} {'p95 [ms]':>10s} {'speed-up vs rebuild':>20s} "
        f"{'constrained steps: median [ms]':>31s}"
    )
    for name, ms in rows.items():
        med, p95 = float(np.median(ms)), float(np.percentile(ms, 95))
        sp = "" if base is None else f"{np.median(base) / med:19.0f}x"
        con = constrained.get(name)
        cs = f"{np.median(con):31.3f}" if con is not None and con.size else ""
        print(f"{name:40s} {med:12.3f} {p95:10.3f} {sp:>20s} {cs}")

    # the 20 s episode, interleaved with its baseline (MuJoCo alone stepping the same physics) so a
    # busy machine shows up in both
    setup = build(scenario({"type": "mpc"}, 20.0))
    walls, base_walls = [], []
    with tempfile.TemporaryDirectory() as d:
        for _ in range(repeats):
            t0 = time.perf_counter()
            physics_only(setup)
            base_walls.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            tr = run(setup)
            save_recording(
                Path(d) / "b.rrd", tr, "bench", compute_metrics(tr), {"arm_length_m": 0.17, "pendulum_length_m": 0.565}
            )
            walls.append(time.perf_counter() - t0)
    med, bmed = statistics.median(walls), statistics.median(base_walls)
    print(
        f"20 s regulation-MPC episode with recording: {med * 1e3:.0f} ms median of {repeats} -> {20 / med:.0f}x real time "
        f"(goal 100x); physics alone {bmed * 1e3:.0f} ms ({20 / bmed:.0f}x): the episode costs {med / bmed:.2f}x the physics"
    )


if __name__ == "__main__":
    main()
