"""Nonlinear MPC per-step compute (issue 28), the linear MPC measured in the same run: a 150-step
closed loop on MuJoCo from the paper's start (N = 20, 10 Hz), the NMPC's SQP-RTI (the default) and
its IPOPT reference against the linear MPC (DAQP), each step's ``solve_ms`` (what the runner
records); then the RTI's QP solved by the alternatives (CasADi's HPIPM, OSQP, qpOASES, PIQP, ProxQP,
QRQP and DAQP on the sparse QP; quadprog on the condensed one) at the linearisations of that loop
(the condensed rows include the condensing; the sparse ones time the solver call on data built before).

    python benchmarks/bench_nmpc.py [--repeats 3] [--save]

Goal on the 2-core machine: SQP-RTI median <= 5 ms and p99 <= 20 ms at N = 20. ``--repeats``: the
closed loops run that many times, interleaved (a busy machine shows in every controller); the
statistics are over all their steps. ``--save`` writes ``docs/data/bench_nmpc.json`` and
``docs/data/bench_nmpc_qp.json`` (the docs' NMPC and benchmarks pages).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from machine import command, load, machine, save, sig  # benchmarks/machine.py

from quadpend.pipeline import build, run
from quadpend.sim.scenario import scenario_from_dict

X0 = {"beta": 0.1, "s": 0.05, "y": 0.12, "z": 0.1, "alpha": 0.12, "r": 0.01, "x": 0.2}
BOUNDS = {"r": 0.25, "s": 0.25, "beta": 0.5, "gamma": 0.5, "xdot": 4.0, "ydot": 4.0, "zdot": 4.0}
STEPS = 150
LINEAR, RTI, IPOPT = "linear MPC, DAQP (baseline)", "NMPC, SQP-RTI (default)", "NMPC, IPOPT (reference)"
CASES = {LINEAR: {"type": "mpc"}, RTI: {"type": "nmpc"}, IPOPT: {"type": "nmpc", "mode": "ipopt"}}
GOAL_MEDIAN_MS, GOAL_P99_MS = 5.0, 20.0


def scenario(ctrl: dict, steps: int = STEPS):
    return scenario_from_dict(
        {
            "name": "bench_nmpc",
            "model": {"preset": "paper"},
            "x0": X0,
            "constraints": BOUNDS,
            "controller": ctrl,
            "timing": {"duration_s": steps * 0.1},
        }
    )


def closed_loops(repeats: int, steps: int = STEPS) -> tuple[dict[str, np.ndarray], dict[str, dict[str, np.ndarray]]]:
    """solve_ms per case (all repeats), and the last run's diagnostics per case."""
    setups = {name: build(scenario(c, steps)) for name, c in CASES.items()}
    ms: dict[str, list] = {name: [] for name in CASES}
    info = {}
    for _ in range(repeats):
        for name, setup in setups.items():
            tr = run(setup)
            assert tr.status == "ok", (name, tr.message)
            ms[name].append(tr.info["solve_ms"])
            info[name] = tr.info
    return {k: np.concatenate(v) for k, v in ms.items()}, info


# ---- the RTI's QP by the alternatives ------------------------------------------------------------
def captured_linearisations(limit: int = STEPS):
    """(x0, A (N,nx,nx), B (N,nx,4), d (N,nx)) of every RTI QP along the paper's closed loop, and the
    first input the NMPC's own (condensed DAQP) QP gave, and that QP's wall time (condensing + DAQP)."""
    setup = build(scenario({"type": "nmpc"}, limit))
    rti = setup.controller.solver.rti
    real_qp = rti._qp
    out = []

    def spy(x0, Xb, Vb, Fk, A, B, shift):
        t0 = time.perf_counter()
        res = real_qp(x0, Xb, Vb, Fk, A, B, shift)
        dt = time.perf_counter() - t0
        d = Fk - np.einsum("kij,kj->ki", A, Xb[:-1]) - np.einsum("kij,kj->ki", B, Vb)
        if res is not None:
            out.append((x0.copy(), A.copy(), B.copy(), d.copy(), res[1][0].copy(), dt))
        return res

    rti._qp = spy
    run(setup)
    return rti, out[1:]  # (the first step's warm-up iterations are not a real-time QP)


def sparse_qp(rti, x0, A, B, d):
    """The reduced RTI QP (inputs bounded, no state rows) in the sparse, stage-wise order HPIPM needs,
    ``z = [xi_0, v_0, xi_1, v_1, ..., xi_N]``: (H, g, Asp, lba, uba, lbx, ubx, sizes) as CasADi DMs."""
    import casadi as ca
    import scipy.sparse as sp

    ocp, N, nx, nu = rti.ocp, rti.N, rti.nx, rti.nu
    nz = N * (nx + nu) + nx
    blocks = []
    for _ in range(N):
        blocks += [2 * ocp.Q, 2 * ocp.R]
    blocks.append(2 * ocp.P)
    H = sp.block_diag(blocks, format="csc")
    rows = []
    for k in range(N):
        row = sp.lil_matrix((nx, nz))
        c = k * (nx + nu)
        row[:, c : c + nx] = A[k]
        row[:, c + nx : c + nx + nu] = B[k]
        row[:, c + nx + nu : c + 2 * nx + nu] = -np.eye(nx)
        rows.append(row)
    Asp = sp.vstack(rows, format="csc")
    lba = uba = -d.ravel()
    lbx, ubx = np.full(nz, -np.inf), np.full(nz, np.inf)
    for k in range(N):
        c = k * (nx + nu)
        lbx[c + nx : c + nx + nu], ubx[c + nx : c + nx + nu] = ocp.u_lower, ocp.u_upper
    lbx[:nx] = ubx[:nx] = x0

    def dm(M):
        M = M.tocsc()
        return ca.DM(ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist()), M.data)

    return dm(H), ca.DM.zeros(nz), dm(Asp), lba, uba, lbx, ubx, (N, nx, nu)


def _hpipm_opts(sizes):
    N, nx, nu = sizes
    return {"N": N, "nx": [nx] * (N + 1), "nu": [nu] * N + [0], "ng": [0] * (N + 1)}


#: name -> (plugin, options); the sparse QP through CasADi's conic interface
SPARSE = {
    "HPIPM (CasADi, OCP structure)": ("hpipm", lambda s: {**_hpipm_opts(s), "hpipm": {"mode": "speed"}}),
    "OSQP (CasADi)": (
        "osqp",
        lambda s: {"osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 20000}},
    ),
    "PIQP (CasADi)": ("piqp", lambda s: {}),
    "ProxQP (CasADi)": ("proxqp", lambda s: {}),
    "qpOASES (CasADi, dense)": ("qpoases", lambda s: {"printLevel": "none"}),
    "DAQP (CasADi, sparse form densified)": ("daqp", lambda s: {}),
    "QRQP (CasADi's active set)": ("qrqp", lambda s: {"print_iter": False, "print_header": False, "print_info": False}),
}
#: the slow ones are timed on the first steps only
SPARSE_STEPS = {
    "qpOASES (CasADi, dense)": 10,
    "DAQP (CasADi, sparse form densified)": 10,
    "QRQP (CasADi's active set)": 5,
}


def qp_alternatives(limit: int = STEPS) -> list[list]:
    """Every solver on the same QPs, interleaved step by step (a busy machine slows them all alike):
    the NMPC's own condensed QP replayed through its code (condensing and DAQP, warm-started as in
    the loop), quadprog on the same condensed QP (condensing timed too), and the CasADi solvers on
    the sparse form (the solver call timed; the slow ones on the first steps only)."""
    import casadi as ca

    rti, steps = captured_linearisations(limit)
    names = ["condensed + DAQP (the NMPC's)", "(of which condensing, numpy)", "condensed + quadprog", *SPARSE]
    times: dict[str, list] = {n: [] for n in names}
    gaps: dict[str, list] = {n: [] for n in names}
    failed = dict.fromkeys(names, 0)
    solvers: dict = {}
    try:
        import quadprog
    except ImportError:
        quadprog = None
    zero_X, zero_V = np.zeros((rti.N + 1, rti.nx)), np.zeros((rti.N, rti.nu))
    rti.forget()
    for i, (x0, A, B, d, u_ref, _) in enumerate(steps):
        t0 = time.perf_counter()
        res = rti._qp(x0, zero_X, zero_V, d, A, B, i > 0)  # (with X, V = 0 the gaps are d itself)
        times[names[0]].append(time.perf_counter() - t0)
        gaps[names[0]].append(0.0 if res is None else float(np.abs(res[1][0] - u_ref).max()))
        t0 = time.perf_counter()
        H, f, Uf, bu, bl = _condensed(rti, x0, A, B, d)
        times[names[1]].append(time.perf_counter() - t0)
        if quadprog is not None:
            t0 = time.perf_counter()
            H, f, Uf, bu, bl = _condensed(rti, x0, A, B, d)
            w = quadprog.solve_qp(H, -f, np.vstack([-Uf, Uf]).T, np.concatenate([-bu, bl]))[0]
            times[names[2]].append(time.perf_counter() - t0)
            gaps[names[2]].append(float(np.abs(_first_input(rti, x0, A, B, d, w) - u_ref).max()))
        for name, (plugin, opts) in SPARSE.items():
            if i >= SPARSE_STEPS.get(name, len(steps)):
                continue
            H, g, Asp, lba, uba, lbx, ubx, sizes = sparse_qp(rti, x0, A, B, d)
            if name not in solvers:
                solvers[name] = ca.conic(
                    "alt", plugin, {"h": H.sparsity(), "a": Asp.sparsity()}, {**opts(sizes), "error_on_fail": False}
                )
            t0 = time.perf_counter()
            sol = solvers[name](h=H, g=g, a=Asp, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
            times[name].append(time.perf_counter() - t0)
            u0 = np.asarray(sol["x"]).ravel()[sizes[1] : sizes[1] + 4]
            failed[name] += not (bool(solvers[name].stats().get("success", False)) and np.all(np.isfinite(u0)))
            gaps[name].append(float(np.abs(u0 - u_ref).max()) if np.all(np.isfinite(u0)) else np.inf)
    rows = []
    for name in names:
        if not times[name]:
            continue
        n = len(times[name])
        label = name + (f", {failed[name]} of {n} not converged" if failed[name] else "")
        st = _stats(times[name], gaps[name] or [0.0])
        rows.append([label, st[0], st[1], None if name == names[1] else st[2], n])
    return rows


def _condensed(rti, x0, A, B, d):
    """The NMPC's reduced condensed QP at a linearisation (its own code path, without solving)."""
    _G, _e, U, u0, H, f = rti.condense(x0, A, B, d)
    return H, f, U.reshape(-1, rti.nw), rti._hi - u0.ravel(), rti._lo - u0.ravel()


def _first_input(rti, x0, A, B, d, w):
    K = rti.K
    u0 = -K @ x0
    return w[:4] + u0


def _stats(times, gaps) -> list:
    ms = np.array(times) * 1e3
    return [sig(np.median(ms), 3), sig(np.percentile(ms, 99), 3), sig(float(np.max(gaps)), 2), len(times)]


COLUMNS = ["controller", "median [ms]", "p99 [ms]", "max [ms]", "median vs linear MPC [x]", "goal"]
QP_COLUMNS = ["RTI QP solved by", "median [ms]", "p99 [ms]", "first input vs the NMPC's [N]", "QPs timed"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3, help="closed loops per controller, interleaved")
    ap.add_argument("--save", action="store_true", help="write docs/data/bench_nmpc.json and bench_nmpc_qp.json")
    ap.add_argument("--steps", type=int, default=STEPS, help="control steps per closed loop (a quick check: fewer)")
    a = ap.parse_args()
    load_start = load()
    print(f"machine: {machine()}")
    ms, info = closed_loops(a.repeats, a.steps)
    med = {k: float(np.median(v)) for k, v in ms.items()}
    p99 = {k: float(np.percentile(v, 99)) for k, v in ms.items()}
    mx = {k: float(np.max(v)) for k, v in ms.items()}
    met = med[RTI] <= GOAL_MEDIAN_MS and p99[RTI] <= GOAL_P99_MS
    print(
        f"{a.repeats} x {a.steps}-step closed loops on MuJoCo from the paper's start (N = 20, 10 Hz), solve_ms per step"
    )
    print(f"{'controller':32s} {'median [ms]':>12s} {'p99 [ms]':>10s} {'max [ms]':>10s} {'vs linear MPC':>14s}  goal")
    table = []
    for name in CASES:
        ratio = med[name] / med[LINEAR]
        goal = (
            f"median <= {GOAL_MEDIAN_MS:g} ms, p99 <= {GOAL_P99_MS:g} ms: {'met' if met else 'missed'}"
            if name == RTI
            else None
        )
        table.append([name, sig(med[name], 3), sig(p99[name], 3), sig(mx[name], 3), sig(ratio, 3), goal])
        print(f"{name:32s} {med[name]:12.3f} {p99[name]:10.3f} {mx[name]:10.3f} {ratio:13.1f}x  {goal or ''}")
    rti_info = info[RTI]
    lin_ms, qp_ms = float(np.median(rti_info["model_ms"])), float(np.median(rti_info["qp_ms"]))
    print(
        f"ratios: SQP-RTI / linear MPC {med[RTI] / med[LINEAR]:.0f}x, IPOPT / SQP-RTI {med[IPOPT] / med[RTI]:.1f}x "
        f"(medians); the RTI's step: linearisation {lin_ms:.2f} ms, QP {qp_ms:.2f} ms (medians)"
    )
    qp_rows = qp_alternatives(a.steps)
    print("the RTI's QP (inputs bounded; its state rows are left out for every solver) at the loop's linearisations")
    print(f"{'RTI QP solved by':52s} {'median [ms]':>12s} {'p99 [ms]':>10s} {'first input vs the NMPC [N]':>28s}")
    for r in qp_rows:
        gap = "" if r[3] is None else f"{r[3]:28.2g}"
        print(f"{r[0]:52s} {r[1]:12.3f} {r[2]:10.3f} {gap}")
    if a.save:
        notes = {
            "repeats": a.repeats,
            "steps": a.steps,
            "load_start": load_start,
            "load_end": load(),
            "rti_median_ms": sig(med[RTI], 3),
            "rti_p99_ms": sig(p99[RTI], 3),
            "rti_max_ms": sig(mx[RTI], 3),
            "linear_median_ms": sig(med[LINEAR], 3),
            "ipopt_median_ms": sig(med[IPOPT], 3),
            "rti_vs_linear": sig(med[RTI] / med[LINEAR], 3),
            "ipopt_vs_rti": sig(med[IPOPT] / med[RTI], 3),
            "rti_linearise_median_ms": sig(lin_ms, 3),
            "rti_qp_median_ms": sig(qp_ms, 3),
            "goal_status": "met" if met else "missed",
        }
        save("nmpc", COLUMNS, table, command(), notes)
        save("nmpc_qp", QP_COLUMNS, qp_rows, command(), {"steps": a.steps})


if __name__ == "__main__":
    main()
