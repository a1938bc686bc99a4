"""QP backends on hard starts: per-step solve time, accuracy and failures of every backend, in one
table, same run.

    pip install -e ".[bench]"; pip install --no-deps tinympc; python benchmarks/bench_qp.py [--repeats 3] [--save]

States: the paper's start and the 200 seeded states around it at 1-2x its size
(``quadpend.controllers.qp.backends.start_states``), from which the input band is active for 4-12
steps. Each is a closed loop of ``STEPS`` control steps on the linear design model
(``x+ = A x + B u0``, the paper's model, N = 20, the paper's constraints), so warm starts act as in
use; a step's time is the wall time of ``qp.solve(x)`` (what ``solve_ms`` records: vector updates,
the interior shortcut, the backend). "Constrained" steps are those where the unconstrained optimum
violates a constraint (with the shortcut on, the steps where the backend is called). The first-input error is against quadprog
(Goldfarb-Idnani) on the condensed problem at every visited state (first repeat). Times: medians
over the repeats of each statistic; ratios against the baseline (``qpsolvers:daqp``, the former
default path), measured in the same repeat on the same starts (the slow backends run the first
``N_SLOW + 1``, and are compared with the baseline's steps from those starts).

Every start is an episode: the backend is ``reset()`` before it (as the runner resets a controller),
so warm starts never cross from one start to the next.

Goals: default backend constrained steps median <= 0.1 ms, max <= 1 ms; OSQP every step <= 0.2 ms,
constrained <= 0.5 ms, answered by OSQP itself (the share the DAQP fallback answered is printed);
no failed solve; first input within 1e-5 N for every backend. ``--save`` writes the two tables (times;
accuracy, failures and iterations) to ``docs/data/bench_qp.json`` and ``bench_qp_accuracy.json`` (the
docs' benchmarks page).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
import warnings

import numpy as np
from machine import command, load, machine, save, sig  # benchmarks/machine.py

from quadpend.controllers.design.gains import dlqr
from quadpend.controllers.models.linear import discretize, hover_model
from quadpend.controllers.qp.condensed import PredictionQP
from quadpend.controllers.qp.problems import PAPER_START, start_states
from quadpend.controllers.qp.sparse import SPARSE_OSQP_OPTIONS, SparseQP
from quadpend.core.layout import STATES
from quadpend.core.params import make_params

BOUNDS = {"r": 0.25, "s": 0.25, "beta": 0.5, "gamma": 0.5, "xdot": 4.0, "ydot": 4.0, "zdot": 4.0}
STEPS = 30  # the band is active in the first 4-12 steps; the rest are near the origin
N_STATES = 200
N_SLOW = 10  # states for the backends that take 10-600 ms a solve on this machine
BASELINE = "qpsolvers:daqp (former default)"
U_TOL = 1e-5


def design():
    dm = discretize(hover_model(make_params("paper")), 0.1)
    Q, R = 10 * np.eye(16), 0.1 * np.eye(4)
    g = dlqr(dm, Q, R)
    b = np.array(list(BOUNDS.values()))
    kw = dict(state_idx=STATES.indices(BOUNDS), x_lower=-b, x_upper=b)
    args = (dm.A, dm.B, Q, R, g.P, 20, g.K, -0.1 * np.ones(4), 0.1 * np.ones(4))
    return dm, args, kw


def cases(args, kw):
    """name -> (make() -> (qp, fallback or None), interior shortcut, number of states)."""

    def cond(solver, **o):
        return lambda: (PredictionQP(*args, solver=solver, **kw, **o), None)

    def osqp(solver="osqp"):  # the MPC's OSQP path: hard QP first, the softened one if it fails
        return lambda: (
            SparseQP(*args, solver=solver, soft=False, **kw),
            SparseQP(*args, solver=solver, soft=True, **kw),
        )

    def tiny():
        from quadpend.controllers.qp.tinympc import TinyMPCQP

        return TinyMPCQP(*args, **kw), None

    return {
        "daqp native (default)": (cond("daqp"), True, N_STATES),
        "daqp native, solver every step": (cond("daqp"), False, N_STATES),
        "daqp native, cold start": (lambda: (_cold(PredictionQP(*args, solver="daqp", **kw)), None), True, N_STATES),
        BASELINE: (cond("qpsolvers:daqp"), True, N_STATES),
        "qpsolvers:daqp, solver every step": (cond("qpsolvers:daqp"), False, N_STATES),
        "osqp native (sparse, setup once; DAQP fallback)": (osqp(), True, N_STATES),
        "osqp native, solver every step": (osqp(), False, N_STATES),
        "qpsolvers:osqp (sparse, rebuilt per call)": (osqp("qpsolvers:osqp"), True, N_SLOW),
        "piqp native (dense, setup once)": (cond("piqp_native"), True, N_SLOW),
        "proxqp native (dense, setup once, cold)": (cond("proxqp_native"), True, N_SLOW),
        "tinympc (own API, every step)": (tiny, False, N_SLOW),
    }


def _cold(qp):
    qp.warm_start = False
    qp._native.warm_start = False
    return qp


def _osqp_iterations(qp) -> float:
    """OSQP's iterations in the last solve of an ``osqp`` SparseQP (NaN for other backends / no OSQP call)."""
    info = getattr(qp, "last_info", None) if isinstance(qp, SparseQP) and qp.solver == "osqp" else None
    return float(info.iter) if info is not None else np.nan


def closed_loop(make, shortcut: bool, X0: np.ndarray, dm, probe):
    """Per-step wall and thread-CPU times (ms), visited states, first inputs, constrained mask, ok and
    fell-back flags, OSQP iterations (NaN: not an OSQP solve)."""
    qp, fallback = make()
    if not shortcut:
        qp.interior_shortcut = False
        if fallback is not None:
            fallback.interior_shortcut = False
    ms, cpu, xs, us, con, ok, fb, its = [], [], [], [], [], [], [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for x0 in X0:
            x = x0.copy()
            for q in (qp, fallback):  # a new episode
                if q is not None and hasattr(q, "reset"):
                    q.reset()
            for _ in range(STEPS):
                t0, c0 = time.perf_counter(), time.thread_time()
                sol = qp.solve(x)
                it = np.nan if sol.interior else _osqp_iterations(qp)
                if not sol.ok and fallback is not None:
                    sol = fallback.solve(x)
                    it += _osqp_iterations(fallback)
                cpu.append((time.thread_time() - c0) * 1e3)
                ms.append((time.perf_counter() - t0) * 1e3)
                xs.append(x)
                us.append(sol.u0)
                # constrained: the unconstrained optimum violates a constraint (also when the backend
                # is called on every step); the probe's own shortcut test, outside the timed region
                con.append(not sol.interior if shortcut else not probe.solve(x).interior)
                ok.append(sol.ok)
                fb.append(sol.fell_back and sol.ok)
                its.append(it)
                x = dm.A @ x + dm.B @ sol.u0
    return (
        np.array(ms),
        np.array(cpu),
        np.array(xs),
        np.array(us),
        np.array(con),
        np.array(ok),
        np.array(fb),
        np.array(its),
    )


TIME_COLUMNS = [
    "backend",
    "starts",
    "steps",
    "constrained steps",
    "all: median [ms]",
    "all: p99 [ms]",
    "all: max [ms]",
    "constrained: median [ms]",
    "constrained: p99 [ms]",
    "constrained: max [ms]",
    "vs baseline [x]",
    "wall: median [ms]",
    "wall: constrained median [ms]",
    "wall: max [ms]",
]
ACCURACY_COLUMNS = [
    "backend",
    "first-input error [N]",
    "failed [%]",
    "fell back [%]",
    "OSQP iterations, constrained: median",
    "p90",
    "max",
    "repeats bit-identical",
]
DEFAULT = "daqp native (default)"
OSQP = "osqp native (sparse, setup once; DAQP fallback)"


def _goals(stats) -> dict[str, tuple[str, float | str, bool]]:
    """The docstring's goals: name -> (goal, measured value, met)."""

    def med(name, key):
        return statistics.median(stats[name][key])

    out = {}
    if "c_median" in stats.get(DEFAULT, {}):
        out["default_constrained_median"] = ("default, constrained median <= 0.1 ms", med(DEFAULT, "c_median"), 0.1)
        out["default_constrained_max"] = ("default, constrained max <= 1 ms", med(DEFAULT, "c_max"), 1.0)
    if "c_median" in stats.get(OSQP, {}):
        out["osqp_all_median"] = ("OSQP, every step (median) <= 0.2 ms", med(OSQP, "median"), 0.2)
        out["osqp_constrained_median"] = ("OSQP, constrained median <= 0.5 ms", med(OSQP, "c_median"), 0.5)
    measured = {k: s for k, s in stats.items() if "error" not in s}
    failed = [k for k, s in measured.items() if s["fail"][0] > 0]
    off = [k for k, s in measured.items() if not s["err"][0] <= U_TOL]
    out["no_failed_solve"] = ("no failed solve", ", ".join(failed) or "none failed", 0)
    out["first_input"] = (f"first input within {U_TOL:g} N for every backend", ", ".join(off) or "all within", 0)
    return {
        k: (g, v, (v <= lim) if isinstance(v, float) else v in ("none failed", "all within"))
        for k, (g, v, lim) in out.items()
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", nargs="*", help="case names containing any of these words")
    ap.add_argument(
        "--save", action="store_true", help="write the tables to docs/data/bench_qp.json and bench_qp_accuracy.json"
    )
    a = ap.parse_args()
    load_start = load()
    dm, args, kw = design()
    X0 = np.vstack([STATES.vector(PAPER_START), start_states(N_STATES)])
    ref = PredictionQP(*args, solver="quadprog", **kw)
    table = cases(args, kw)
    if a.only:
        table = {k: v for k, v in table.items() if k == BASELINE or any(w in k for w in a.only)}
    table = {BASELINE: table[BASELINE], **table}  # the baseline first in every repeat (the ratios need it)
    stats: dict[str, dict[str, list]] = {k: {} for k in table}
    print(f"machine: {machine()}; python {platform.python_version()}")
    for rep in range(a.repeats):
        base_ms = base_con = None
        for name, (make, shortcut, n_states) in table.items():
            try:
                wall, ms, xs, us, con, ok, fb, its = closed_loop(make, shortcut, X0[: n_states + 1], dm, ref)
            except ImportError as e:
                stats[name]["error"] = [str(e)]
                continue
            if name == BASELINE:
                base_ms, base_con = ms, con
            s = stats[name]
            cms = ms[con]
            # the baseline on the same starts (the slow backends run the first N_SLOW + 1 only)
            b = base_ms[: ms.size][base_con[: ms.size]]
            for key, val in (
                ("median", np.median(ms)),
                ("p99", np.percentile(ms, 99)),
                ("max", ms.max()),
                ("c_median", np.median(cms) if cms.size else np.nan),
                ("c_p99", np.percentile(cms, 99) if cms.size else np.nan),
                ("c_max", cms.max() if cms.size else np.nan),
                ("ratio", np.median(cms) / np.median(b) if cms.size and b.size else np.nan),
                ("wall_median", np.median(wall)),
                ("wall_c_median", np.median(wall[con]) if con.any() else np.nan),
                ("wall_max", wall.max()),
            ):
                s.setdefault(key, []).append(float(val))
            if rep == 0:
                s["u_first"] = [us]
            else:  # the same starts, a fresh backend: the same inputs, bit for bit?
                s["same"] = [
                    s.get("same", [True])[0]
                    and us.shape == s["u_first"][0].shape
                    and bool(np.array_equal(us, s["u_first"][0]))
                ]
            if rep == 0:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    u_ref = np.array([ref.solve(x, interior_shortcut=False).u0 for x in xs])
                err = np.abs(us - u_ref).max(axis=1)
                s["err"] = [float(err[ok].max()) if ok.any() else np.nan]
                s["fail"] = [float(np.mean(~ok))]
                s["fb"] = [float(np.mean(fb[con])) if con.any() else 0.0]
                ci = its[con & np.isfinite(its)]
                s["its"] = [
                    (float(np.median(ci)), float(np.percentile(ci, 90)), float(ci.max())) if ci.size else (None,) * 3
                ]
                s["n"] = [(n_states + 1, (n_states + 1) * STEPS, int(con.sum()))]
        print(f"repeat {rep + 1}/{a.repeats} done", flush=True)

    def med(s, k):
        return statistics.median(s[k])

    times, accuracy = [], []
    for name, s in stats.items():
        if "error" in s:
            print(f"{name}: not installable: {s['error'][0]}")
            continue
        times.append(
            [name, *s["n"][0]]
            + [
                sig(med(s, k), 3)
                for k in (
                    "median",
                    "p99",
                    "max",
                    "c_median",
                    "c_p99",
                    "c_max",
                    "ratio",
                    "wall_median",
                    "wall_c_median",
                    "wall_max",
                )
            ]
        )
        accuracy.append(
            [
                name,
                sig(s["err"][0], 2),
                sig(100 * s["fail"][0], 3),
                sig(100 * s["fb"][0], 3),
                *s["its"][0],
                ("yes" if s["same"][0] else "no") if "same" in s else None,
            ]
        )

    def md(columns, rows, fmt):
        print("| " + " | ".join(columns) + " |")
        print("|" + "---|" * len(columns))
        for r in rows:
            print("| " + " | ".join("" if v is None else fmt(i, v) for i, v in enumerate(r)) + " |")

    print(
        f"\nMPC N = 20, closed loops of {STEPS} steps on the linear model from the paper's start + {N_STATES} "
        f"states at 1-2x it; per-step solve time [ms] in thread CPU time (the machine is shared: wall time "
        f"adds descheduling, its median and max are the last columns), medians of {a.repeats} repeats; "
        f"vs baseline: constrained median / the baseline's ({BASELINE}) on the same starts, repeat by repeat"
    )
    md(TIME_COLUMNS, times, lambda i, v: f"{v:.3g}" if isinstance(v, float) else str(v))
    print(
        "\nfailed: no backend answered (the saturated LQR was sent); fell back: share of the constrained steps "
        "the condensed DAQP answered after the OSQP backend gave up (no certified polish within its "
        f"{SPARSE_OSQP_OPTIONS['max_iter']}-iteration budget); OSQP iterations: per constrained step, all chunks; "
        "first-input error: against quadprog at every visited state (first repeat)"
    )
    md(
        ACCURACY_COLUMNS,
        accuracy,
        lambda i, v: (f"{v:.1e}" if i == 1 else f"{v:.3g}") if isinstance(v, float) else str(v),
    )
    goals = _goals(stats)
    for g, v, ok in goals.values():
        print(f"goal: {g}: {v if isinstance(v, str) else f'{v:.3g}'} -> {'met' if ok else 'missed'}")
    if a.save:
        notes = {
            "repeats": a.repeats,
            "load_start": load_start,
            "load_end": load(),
            "steps": STEPS,
            "starts": N_STATES + 1,
            "slow_starts": N_SLOW + 1,
            "baseline": BASELINE,
            "osqp_max_iter": SPARSE_OSQP_OPTIONS["max_iter"],
        }
        for k, (g, v, ok) in goals.items():
            notes[f"{k}_goal"] = g
            notes[f"{k}_value"] = v if isinstance(v, str) else sig(v, 3)
            notes[f"{k}_status"] = "met" if ok else "missed"
        notes["goals_met"] = sum(ok for _, _, ok in goals.values())
        notes["goals"] = len(goals)
        osqp = stats.get(OSQP, {})
        if "fb" in osqp:
            notes["osqp_fell_back_percent"] = sig(100 * osqp["fb"][0], 3)
        save("qp", TIME_COLUMNS, times, command(), notes)
        save("qp_accuracy", ACCURACY_COLUMNS, accuracy, command(), {"u_tol_N": U_TOL})


if __name__ == "__main__":
    main()
