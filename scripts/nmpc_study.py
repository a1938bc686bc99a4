"""The NMPC study the docs quote (docs/explanation/nmpc.md), into ``docs/data/nmpc.json``: the shipped
NMPC scenarios side by side with the linear MPC and with IPOPT; the first input from the paper's
start against the linear MPC's and the size of the linearisation error; SQP-RTI against IPOPT along
the closed loops; the RK4 error per substep count; and a basin of hard starts.

    python scripts/nmpc_study.py            # ~5 min on 2 cores; rewrites docs/data/nmpc.json
    python scripts/nmpc_study.py --check    # exit 1 if the deterministic data differ from the file

Everything but the timing columns is deterministic (seeded runs, deterministic solvers): ``--check``
compares those. Timings (solve medians) are in ``timing`` and move with the machine's load.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "docs" / "data" / "nmpc.json"
SCENARIOS = ("paper_start", "large_pitch", "aggressive_turn", "one_period_late")
BOUNDS = {"r": 0.25, "s": 0.25, "beta": 0.5, "gamma": 0.5, "xdot": 4.0, "ydot": 4.0, "zdot": 4.0}
PAPER_X0 = {"beta": 0.1, "s": 0.05, "y": 0.12, "z": 0.1, "alpha": 0.12, "r": 0.01, "x": 0.2}
FIG5_X0 = {"r": 0.01, "x": 0.2}


def _r(v, n: int = 4):
    """A number rounded to ``n`` significant digits (None for None or NaN)."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return None
    v = float(v)
    return 0.0 if v == 0 else round(v, n - 1 - math.floor(math.log10(abs(v))))


def shipped(name: str) -> dict:
    scn = yaml.safe_load((REPO / "scenarios" / "nmpc" / f"{name}.yaml").read_text())
    scn.pop("expect", None)
    return scn


def variants(scn: dict) -> dict[str, dict]:
    """The scenario with the linear MPC (the NMPC's weights, horizon and yaw limit), SQP-RTI and IPOPT."""
    c = scn["controller"]
    keep = {k: v for k, v in c.items() if k in ("horizon", "Q", "R", "max_yaw_error_rad")}
    return {
        "linear MPC": {**scn, "controller": {"type": "mpc", **keep}},
        "NMPC, SQP-RTI": scn,
        "NMPC, IPOPT": {**scn, "controller": {**c, "mode": "ipopt"}},
    }


def closed_loop_cost(tr, Q: float | dict = 10.0, R: float = 0.1) -> float:
    """sum over the control instants of e'Qe + u'Ru (the error in the controller's frame is not
    recorded, so the world-frame error; the weights' diagonal scalars)."""
    from quadpend.controllers.design.context import weight_matrix
    from quadpend.core.layout import INPUTS, STATES

    e, u = tr.x_hat - tr.x_ref, tr.u_cmd_N
    e[:, STATES.index("alpha")] = (e[:, STATES.index("alpha")] + math.pi) % (2 * math.pi) - math.pi
    Qm, Rm = weight_matrix(Q, STATES), weight_matrix(R, INPUTS)
    return float(np.einsum("ki,ij,kj->", e, Qm, e) + np.einsum("ki,ij,kj->", u, Rm, u))


# ---- 1. side by side -----------------------------------------------------------------------------
def side_by_side() -> tuple[dict, dict]:
    import quadpend

    rows, timing = [], []
    for name in SCENARIOS:
        for label, scn in variants(shipped(name)).items():
            res = quadpend.simulate(scn)
            m, tr = res.metrics, res.trajectory
            c = scn["controller"]
            steps = m.get("steps") or []  # after a setpoint step: its settling time
            settle = steps[0]["settling_time_s"].get("x") if steps else m["settling_time_s"]["x"]
            rows.append(
                [
                    name,
                    label,
                    res.status,
                    _r(m["peak_pendulum_angle_deg"], 3),
                    _r(settle, 3) if res.status == "ok" else None,
                    _r(m["final_abs_error"]["x"], 2),
                    _r(closed_loop_cost(tr, c.get("Q", 10.0), c.get("R", 0.1)), 4),
                    _r(float(np.abs(tr.u_cmd_N).max()), 3),
                    int(np.nansum(tr.info.get("solve_failed", np.zeros(1)))),
                ]
            )
            timing.append([name, label, _r(float(np.median(tr.info["solve_ms"])), 3)])
    cols = [
        "scenario",
        "controller",
        "status",
        "peak pendulum angle [deg]",
        "settling time x [s] (after the step)",
        "final abs error x [m]",
        "closed-loop cost",
        "max abs input [N]",
        "failed solves",
    ]
    return {"columns": cols, "rows": rows}, {"columns": ["scenario", "controller", "solve median [ms]"], "rows": timing}


# ---- 2. the first input, and the linearisation error -------------------------------------------
def first_inputs() -> dict:
    from quadpend.controllers.models.linear import discretize, hover_model
    from quadpend.core.layout import STATES
    from quadpend.core.params import make_params
    from quadpend.pipeline import build, run
    from quadpend.sim.scenario import scenario_from_dict

    def scn(ctrl, x0):
        return scenario_from_dict(
            {
                "name": "first",
                "model": {"preset": "paper"},
                "timing": {"duration_s": 0.1},
                "x0": x0,
                "constraints": BOUNDS,
                "controller": ctrl,
            }
        )

    def u0(ctrl, x0):
        return run(build(scn(ctrl, x0))).u_cmd_N[0]

    out: dict = {}
    u_mpc, u_rti, u_ip = (
        u0(c, PAPER_X0) for c in ({"type": "mpc"}, {"type": "nmpc"}, {"type": "nmpc", "mode": "ipopt"})
    )
    # the linearisation error: the hover model's one-period prediction against the nonlinear model's,
    # at each stage of the NMPC's own plan from the paper's start, relative to the largest change
    setup = build(scn({"type": "nmpc"}, PAPER_X0))
    c = setup.controller
    x0 = STATES.vector(PAPER_X0)
    rti = c.solver.rti
    plan = rti.iterate(x0, np.tile(x0, (rti.N + 1, 1)), np.zeros((rti.N, 4)), 12, shift=False)
    dm = discretize(hover_model(make_params("paper")), 0.1)
    nl = np.array([c.step_fn(x, v) for x, v in zip(plan.X[:-1], plan.V)])
    lin = plan.X[:-1] @ dm.A.T + plan.V @ dm.B.T
    lin_err = float(np.abs(lin - nl).max() / np.abs(nl - plan.X[:-1]).max())
    one_err = float(np.abs(lin[0] - nl[0]).max() / np.abs(nl[0] - x0).max())
    gap = float(np.abs(u_rti - u_mpc).max())
    out["paper_start"] = {
        "u0_linear_mpc_N": [_r(v) for v in u_mpc],
        "u0_nmpc_rti_N": [_r(v) for v in u_rti],
        "u0_nmpc_ipopt_N": [_r(v) for v in u_ip],
        "gap_N": _r(gap, 3),
        "gap_of_band": _r(gap / 0.1, 3),
        "rti_vs_ipopt_gap_N": _r(float(np.abs(u_rti - u_ip).max()), 2),
        "linearisation_error_horizon": _r(lin_err, 3),
        "linearisation_error_one_step": _r(one_err, 3),
        "collective_mpc_N": _r(float(u_mpc.sum()), 3),
        "collective_nmpc_N": _r(float(u_rti.sum()), 3),
    }
    rows = []
    for s in (0.001, 0.01, 0.1, 0.5, 1.0):
        x = {k: v * s for k, v in FIG5_X0.items()}
        a, b = u0({"type": "mpc"}, x), u0({"type": "nmpc"}, x)
        rows.append(
            [
                s,
                _r(float(np.abs(a).max()), 3),
                _r(float(np.abs(b - a).max()), 3),
                _r(float(np.abs(b - a).max() / np.abs(a).max()), 3),
            ]
        )
    out["scaling"] = {
        "columns": ["start (x Fig 5's)", "linear MPC max abs u0 [N]", "first-input gap [N]", "gap / abs u0"],
        "rows": rows,
    }
    return out


# ---- 3. SQP-RTI against IPOPT along closed loops ---------------------------------------------------
def rti_vs_ipopt() -> dict:
    from quadpend.controllers.nlp.ipopt import IpoptSolver
    from quadpend.pipeline import build, run
    from quadpend.sim.scenario import scenario_from_dict

    rows = []
    for name in SCENARIOS:
        setup = build(scenario_from_dict(shipped(name)))
        c = setup.controller
        ipopt = IpoptSolver(c.solver.rti.model, c.ocp, tol=1e-8)
        real = c.solver.plan
        gaps, ratios, costs = [], [], []

        def plan(
            x0, X, V, eps, warm, iterations=None, real=real, ipopt=ipopt, gaps=gaps, ratios=ratios, costs=costs, c=c
        ):
            p = real(x0, X, V, eps, warm, iterations)
            q = ipopt.solve(x0, X, V, eps)  # from the guess the RTI had
            if p.ok and q.ok:
                J, Jq = (c.ocp.cost(r.X, r.V, c.ocp.violation(r.X)) for r in (p, q))
                gaps.append(float(np.abs(p.V[0] - q.V[0]).max()))
                ratios.append(J / Jq)
                costs.append(Jq)
            return p

        c.solver.plan = plan
        tr = run(setup)
        gaps_a, ratios_a = np.array(gaps), np.array(ratios)
        rows.append(
            [
                name,
                tr.status,
                len(gaps),
                _r(float(np.median(gaps_a)), 2),
                _r(float(np.percentile(gaps_a, 95)), 2),
                _r(float(gaps_a.max()), 2),
                _r(float(np.median(ratios_a)), 6),
                _r(float(ratios_a.max()), 4),
                _r(costs[0], 5),
                _r(float(np.median(costs)), 4),
            ]
        )
    cols = [
        "scenario",
        "RTI run",
        "steps compared",
        "first-input gap median [N]",
        "p95 [N]",
        "max [N]",
        "cost RTI / IPOPT median",
        "max",
        "IPOPT's cost at t = 0",
        "IPOPT's cost, median over the run",
    ]
    return {"columns": cols, "rows": rows}


# ---- 4. RK4 substeps -----------------------------------------------------------------------------
def substeps() -> dict:
    import quadpend
    from quadpend.controllers.models.actuation import with_motor_lag
    from quadpend.controllers.models.linear import discretize, hover_model
    from quadpend.controllers.models.symbolic import symbolic_model
    from quadpend.core.params import make_params

    out = {}
    rows = []
    cases = {
        "paper start (paper preset)": ("paper", 0.0, shipped("paper_start")),
        "large pitch (physical)": ("physical", 0.0, shipped("large_pitch")),
        "paper start, 15 ms motor lag (physical)": (
            "physical",
            0.015,
            {**shipped("paper_start"), "model": {"preset": "physical", "overrides": {"motor_tau_s": 0.015}}},
        ),
    }
    for label, (preset, tau, scn) in cases.items():
        tr = quadpend.simulate(scn).trajectory
        p = make_params(preset, motor_tau_s=tau)
        lag = tau > 0
        X, U = tr.x_hat, tr.u_applied_N
        if lag:  # the motors' thrusts from the applied inputs (the exact ZOH of the lag, as the controller's pipeline)
            a = math.exp(-0.1 / tau)
            Fm = np.zeros_like(U)
            for k in range(1, len(U)):
                Fm[k] = a * Fm[k - 1] + (1 - a) * U[k - 1]
            X = np.hstack([X, Fm])
        ref = symbolic_model(p, 0.1, 50, lag).F
        R = np.array([np.asarray(ref(x, u)).ravel() for x, u in zip(X, U)])
        change = np.abs(R - X).max()
        hm = hover_model(p)
        dm = discretize(with_motor_lag(hm, tau) if lag else hm, 0.1)  # (the linear MPC's design model)
        lin = X @ dm.A.T + U @ dm.B.T
        lin_err = np.abs(lin - R).max()
        row = [label, _r(change, 3), _r(lin_err, 3)]
        for n in (1, 2, 3, 4):
            F = symbolic_model(p, 0.1, n, lag).F
            Y = np.array([np.asarray(F(x, u)).ravel() for x, u in zip(X, U)])
            row.append(_r(float(np.abs(Y - R).max()), 2))
        rows.append(row)
    out["one_step"] = {
        "columns": [
            "closed loop (NMPC's states and inputs)",
            "largest one-period change",
            "hover model's error",
            "RK4 error, 1 substep",
            "2 substeps",
            "3 substeps",
            "4 substeps",
        ],
        "rows": rows,
    }
    rows = []
    base = {
        **shipped("paper_start"),
        "model": {"preset": "physical", "overrides": {"motor_tau_s": 0.015}},
        "timing": {"duration_s": 10.0, "latency_steps": 1},
    }
    for n in (1, 2, 3, 5):
        res = quadpend.simulate({**base, "controller": {**base["controller"], "substeps": n}})
        m = res.metrics
        rows.append(
            [
                n,
                res.status,
                _r(m["peak_pendulum_angle_deg"], 3),
                _r(m["settling_time_s"]["x"], 3),
                _r(m["final_abs_error"]["x"], 2),
            ]
        )
    out["lag_latency"] = {
        "columns": ["substeps", "status", "peak pendulum angle [deg]", "settling time x [s]", "final abs error x [m]"],
        "rows": rows,
    }
    return out


# ---- 5. a basin of hard starts -------------------------------------------------------------------
BASIN = {
    "paper preset, r = 0.10 m": ("paper", {"r": 0.10}),
    "paper preset, r = 0.15 m": ("paper", {"r": 0.15}),
    "paper preset, beta = 0.3 rad": ("paper", {"beta": 0.3}),
    "paper preset, beta = 0.4 rad": ("paper", {"beta": 0.4}),
    "physical, r = 0.2 m": ("physical", {"r": 0.2}),
    "physical, r = s = 0.21 m": ("physical", {"r": 0.21, "s": 0.21}),
    "physical, beta = 0.8 rad": ("physical", {"beta": 0.8}),
    "physical, beta = 1.0 rad": ("physical", {"beta": 1.0}),
}


def basin() -> dict:
    import quadpend

    rows = []
    for label, (preset, x0) in BASIN.items():
        row = [label]
        for ctrl in ({"type": "mpc"}, {"type": "nmpc"}, {"type": "nmpc", "mode": "ipopt"}):
            res = quadpend.simulate(
                {
                    "name": "basin",
                    "model": {"preset": preset},
                    "timing": {"duration_s": 10.0},
                    "x0": x0,
                    "constraints": BOUNDS,
                    "controller": ctrl,
                }
            )
            row.append(f"{res.status}, {res.metrics['peak_pendulum_angle_deg']:.1f} deg")
        rows.append(row)
    return {
        "columns": ["start (10 s, the paper's weights)", "linear MPC", "NMPC, SQP-RTI", "NMPC, IPOPT"],
        "rows": rows,
    }


#: the envelope map: the paper's start turned to these headings (rad), on the paper's band at 10 Hz
ENVELOPE_HEADINGS = tuple(-math.pi + k * math.pi / 6 for k in range(12))
#: everyday motion-capture noise (the envelope test's): 0.2 mm, 0.4 mrad
ENVELOPE_NOISE = dict.fromkeys(("r", "s", "x", "y", "z"), 2e-4) | dict.fromkeys(("alpha", "beta", "gamma"), 4e-4)
SETTLED_X_M, UPRIGHT_DEG = 0.05, 30.0  # the envelope test's bounds: final |x error|, peak pendulum angle


def envelope_run(args: tuple) -> dict:
    """One run of the envelope map: (controller, heading rad, latency steps, motor lag s[, seed]); the
    controller a type or a controller section; the seed 434 unless given."""
    import quadpend

    ctrl, heading, latency, tau, *seed = args
    ctrl = {"type": ctrl} if isinstance(ctrl, str) else ctrl
    res = quadpend.simulate(
        {
            "name": "envelope",
            "seed": seed[0] if seed else 434,
            "model": {"preset": "paper", "overrides": {"motor_tau_s": tau}},
            "timing": {"duration_s": 6.0, "ctrl_dt_s": 0.1, "latency_steps": latency},
            "x0": {**PAPER_X0, "alpha": heading + PAPER_X0["alpha"]},
            "references": {"setpoints": [{"at_s": 0.0, "alpha": heading}]},
            "sensors": {"noise_std": ENVELOPE_NOISE},
            "constraints": BOUNDS,
            "controller": ctrl,
        }
    )
    m = res.metrics
    fb = res.trajectory.info.get("fallback")
    return {
        "status": res.status,
        "x_m": m["final_abs_error"]["x"],
        "peak_deg": m["peak_pendulum_angle_deg"],
        "fallbacks": 0 if fb is None else int(np.count_nonzero(np.asarray(fb) > 0)),
        "z_m": m["final_abs_error"]["z"],
    }


def _settled(r: dict) -> bool:
    return r["status"] == "ok" and r["x_m"] < SETTLED_X_M and r["peak_deg"] < UPRIGHT_DEG


def _rounded(r: dict) -> dict:
    return {k: _r(v) if isinstance(v, float) else v for k, v in r.items()}


def envelope() -> dict:
    """The paper's start at 12 headings on the paper's band at 10 Hz (the envelope test's hardest
    corner), with and without one period of latency and the motor lag: the linear MPC and the NMPC
    (SQP-RTI) side by side, seed 434, 6 s (two processes)."""
    from multiprocessing import get_context

    corners = [(lat, tau) for lat in (0, 1) for tau in (0.0, 0.015)]
    jobs = [(c, h, lat, tau) for lat, tau in corners for h in ENVELOPE_HEADINGS for c in ("mpc", "nmpc")]
    ipopt, three = {"type": "nmpc", "mode": "ipopt"}, {"type": "nmpc", "sqp_iterations": 3}
    with get_context("spawn").Pool(2) as pool:
        got = dict(zip(jobs, pool.map(envelope_run, jobs), strict=True))
        # the NMPC's misses re-run: one period late and unsettled, by IPOPT (the problem or the RTI?);
        # swinging further than the linear MPC, by IPOPT and by 3 Gauss-Newton steps per period
        unsettled = [
            (h, lat, tau)
            for h in ENVELOPE_HEADINGS
            for lat, tau in corners[2:3]
            if got[("nmpc", h, lat, tau)]["status"] == "ok" and not _settled(got[("nmpc", h, lat, tau)])
        ]
        further = [
            (h, lat, tau)
            for lat, tau in corners
            for h in ENVELOPE_HEADINGS
            if got[("mpc", h, lat, tau)]["status"] == "ok"
            and got[("nmpc", h, lat, tau)]["peak_deg"] > got[("mpc", h, lat, tau)]["peak_deg"] + 1.0
        ]
        again = [(ipopt, *c) for c in unsettled] + [(c_, *c) for c in further for c_ in (ipopt, three)]
        redo = dict(zip([(str(a[0]), *a[1:]) for a in again], pool.map(envelope_run, again), strict=True))
    rows, cases = [], []
    for lat, tau in corners:
        row = [f"{lat} period{'s' if lat != 1 else ''}", "15 ms" if tau else "none"]
        for c in ("mpc", "nmpc"):
            runs = [got[(c, h, lat, tau)] for h in ENVELOPE_HEADINGS]
            up = sum(r["status"] == "ok" for r in runs)
            settled = sum(_settled(r) for r in runs)
            row += [f"{up}/{len(runs)}", f"{settled}/{len(runs)}"]
        n_further = sum(
            got[("mpc", h, lat, tau)]["status"] == "ok"
            and got[("nmpc", h, lat, tau)]["peak_deg"] > got[("mpc", h, lat, tau)]["peak_deg"] + 1.0
            for h in ENVELOPE_HEADINGS
        )
        rows.append([*row, str(n_further)])
        for h in ENVELOPE_HEADINGS:
            m, n = got[("mpc", h, lat, tau)], got[("nmpc", h, lat, tau)]
            cases.append(
                {
                    "latency_steps": lat,
                    "motor_tau_s": tau,
                    "heading_rad": _r(h),
                    "mpc": _rounded(m),
                    "nmpc": _rounded(n),
                }
            )
    cols = [
        "latency",
        "motor lag",
        "linear MPC: up",
        "linear MPC: settled",
        "NMPC: up",
        "NMPC: settled",
        "NMPC swings >1 deg further",
    ]
    one_late = [got[("mpc", h, 1, 0.0)] for h in ENVELOPE_HEADINGS]
    notes = {
        "mpc_fell_one_late": sum(r["status"] == "fell" for r in one_late),
        "unsettled": [
            {
                "heading_rad": _r(h),
                "nmpc": _rounded(got[("nmpc", h, lat, tau)]),
                "ipopt": _rounded(redo[(str(ipopt), h, lat, tau)]),
            }
            for h, lat, tau in unsettled
        ],
        "further": [
            {
                "heading_rad": _r(h),
                "latency_steps": lat,
                "motor_tau_s": tau,
                "mpc": _rounded(got[("mpc", h, lat, tau)]),
                "nmpc": _rounded(got[("nmpc", h, lat, tau)]),
                "ipopt": _rounded(redo[(str(ipopt), h, lat, tau)]),
                "sqp_iterations_3": _rounded(redo[(str(three), h, lat, tau)]),
            }
            for h, lat, tau in further
        ],
    }
    return {"columns": cols, "rows": rows, "cases": cases, **notes, "seeds": envelope_seeds()}


#: the seed sweep of the envelope's hardest corner: this heading (rad), one period late, no lag
SEEDS_HEADING, SEEDS = 0.5, tuple(range(10))


def envelope_seeds() -> dict:
    """The one-period-late corner under 10 noise seeds at :data:`SEEDS_HEADING` (the shipped
    ``nmpc/one_period_late``'s heading): the linear MPC, the NMPC (SQP-RTI) and IPOPT (two processes)."""
    from multiprocessing import get_context

    ctrls = {"linear MPC": "mpc", "NMPC, SQP-RTI": "nmpc", "NMPC, IPOPT": {"type": "nmpc", "mode": "ipopt"}}
    jobs = [(c, SEEDS_HEADING, 1, 0.0, seed) for c in ctrls.values() for seed in SEEDS]
    with get_context("spawn").Pool(2) as pool:
        got = pool.map(envelope_run, jobs)
    rows = []
    for j, label in enumerate(ctrls):
        runs = got[j * len(SEEDS) : (j + 1) * len(SEEDS)]
        rows.append(
            [
                label,
                f"{sum(r['status'] == 'ok' for r in runs)}/{len(runs)}",
                f"{sum(_settled(r) for r in runs)}/{len(runs)}",
                ", ".join(str(s) for s, r in zip(SEEDS, runs, strict=True) if r["status"] != "ok") or "none",
            ]
        )
    return {
        "heading_rad": SEEDS_HEADING,
        "columns": ["controller", "up", "settled", "seeds that fell"],
        "rows": rows,
    }


def scorecard() -> dict:
    """The shipped ``robustness/nmpc.yaml`` scorecard with ``--quick`` (its first 3 seeds)."""
    import tempfile

    import pyarrow.parquet as pq

    from quadpend.apps import robustness as rb

    with tempfile.TemporaryDirectory() as d:
        assert rb.main("nmpc", d, workers=2, quick=True, quiet=True) in (0, 1)
        card = pq.read_table(Path(d) / "nmpc" / "scorecard_quick.parquet").to_pylist()
    by = {(r["axis"], r["level"], r["controller"]): r for r in card}
    rows = []
    for axis, level in dict.fromkeys((r["axis"], r["level"]) for r in card):
        m, n = by[(axis, level, "mpc")], by[(axis, level, "nmpc")]
        rows.append(
            [
                axis,
                level + (" (nominal)" if m["nominal"] else ""),
                f"{m['successes']}/{m['n']}",
                f"{n['successes']}/{n['n']}",
                f"{m['balanced']}/{m['n']}",
                f"{n['balanced']}/{n['n']}",
            ]
        )
    cols = ["axis", "level", "linear MPC: success", "NMPC: success", "linear MPC: balanced", "NMPC: balanced"]
    return {"columns": cols, "rows": rows, "command": "quadpend robustness nmpc --quick"}


def study() -> dict:
    table, timing = side_by_side()
    return {
        "command": "python scripts/nmpc_study.py",
        "side_by_side": table,
        "first_input": first_inputs(),
        "rti_vs_ipopt": rti_vs_ipopt(),
        "substeps": substeps(),
        "basin": basin(),
        "envelope": envelope(),
        "scorecard_quick": scorecard(),
        "timing": timing,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the data differ from docs/data/nmpc.json")
    a = ap.parse_args(argv)
    got = study()
    text = json.dumps(got, indent=1, sort_keys=True) + "\n"
    if a.check:
        old = json.loads(DATA.read_text())
        old.pop("timing", None)
        new = json.loads(text)
        new.pop("timing", None)
        if old != new:
            print("docs/data/nmpc.json differs from a fresh study: python scripts/nmpc_study.py")
            return 1
        print("docs/data/nmpc.json is current")
        return 0
    DATA.write_text(text)
    print(f"wrote {DATA}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
