"""Regulation MPC and the shared QP builder (issue 4): accuracy against an independent reference,
LQR equivalence, constraint residuals, softening, and the closed loop on MuJoCo."""

import warnings

import numpy as np
import pytest

from helpers import PAPER_BOUNDS, PAPER_X0, SPREAD, U_TOL
from quadpend.controllers.qp.condensed import PredictionQP
from quadpend.controllers.qp.sparse import SparseQP
from quadpend.core.layout import STATES
from quadpend.pipeline import build, run
from quadpend.sim.metrics import compute_metrics
from quadpend.sim.scenario import scenario_from_dict

N_DEFAULT = 50  # of the 200 accuracy states, the default run checks the first 50 (`pytest -m slow`: all 200)


def _accuracy_states() -> np.ndarray:
    """200 random states inside the constraint set (0.1 x the constraint box and comparable spreads
    for the free states: every QP feasible, input constraints active in ~95 % of them)."""
    rng = np.random.default_rng(2024)
    return rng.uniform(-1, 1, (200, 16)) * SPREAD * 0.1


def _reference(design, X: np.ndarray) -> np.ndarray:
    """The high-accuracy reference first inputs (len(X), 4): the sparse formulation solved by
    quadprog (Goldfarb-Idnani), ~0.2 s a state."""
    _, _, args, kw = design
    ref = SparseQP(*args, solver="quadprog", **kw)
    return np.array([ref.solve(x).u0 for x in X])


@pytest.fixture(scope="module")
def states():
    return _accuracy_states()[:N_DEFAULT]


@pytest.fixture(scope="module")
def states_and_reference(design, states):
    """The first N_DEFAULT accuracy states and their independent reference."""
    return states, _reference(design, states)


@pytest.fixture(scope="module")
def all_states_and_reference(design, states_and_reference):
    """All 200 accuracy states: the default run's reference, extended by the other 150."""
    X = _accuracy_states()
    return X, np.vstack([states_and_reference[1], _reference(design, X[N_DEFAULT:])])


# (backend, formulation, softened): the configurations the MPC controller uses. OSQP runs on the
# sparse form, hard constraints first (its ADMM needs ~1e4 iterations for exact-penalty slacks).
BACKENDS = [("daqp", "condensed", True), ("daqp", "condensed", False), ("osqp", "sparse", False)]


def _check_first_inputs(design, X, U_ref, solver, form, soft):
    _, _, args, kw = design
    cls = PredictionQP if form == "condensed" else SparseQP
    qp = cls(*args, solver=solver, soft=soft, **kw)
    worst = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for x, u_ref in zip(X, U_ref):
            sol = qp.solve(x, interior_shortcut=False)  # the backend itself, on every state
            assert sol.ok
            worst = max(worst, np.abs(sol.u0 - u_ref).max())
    assert worst <= U_TOL, worst
    assert np.mean([np.abs(u).max() >= 0.1 - 1e-9 for u in U_ref]) > 0.5  # the set exercises the bounds


# the tests that share the reference run on one xdist worker, so that it is computed once
@pytest.mark.xdist_group("mpc_reference")
@pytest.mark.parametrize("solver, form, soft", BACKENDS, ids=lambda v: str(v))
def test_first_input_matches_reference(design, states_and_reference, solver, form, soft):
    _check_first_inputs(design, *states_and_reference, solver, form, soft)


@pytest.mark.slow
@pytest.mark.xdist_group("mpc_reference")
@pytest.mark.parametrize("solver, form, soft", BACKENDS, ids=lambda v: str(v))
def test_first_input_matches_reference_on_all_200_states(design, all_states_and_reference, solver, form, soft):
    _check_first_inputs(design, *all_states_and_reference, solver, form, soft)


def test_constraint_residuals(design, states):
    _, _, args, kw = design
    qp = PredictionQP(*args, **kw)
    for x in states[:50]:
        sol = qp.solve(x, interior_shortcut=False)
        assert qp.residuals(sol.z, x) <= 1e-9
        U = qp.inputs(sol.z, x)
        assert np.all(np.abs(U) <= 0.1 + 1e-9)
        Xp = qp.states(sol.z, x)
        assert np.all(np.abs(Xp[1:, STATES.indices(PAPER_BOUNDS)]) <= np.array(list(PAPER_BOUNDS.values())) + 1e-9)


def test_soft_constraints_when_infeasible(design):
    """Outside the feasible set the softened QP still solves, its slack is the (least) violation, and
    it agrees with the independent sparse reference."""
    _, _, args, kw = design
    rng = np.random.default_rng(7)
    qp = PredictionQP(*args, **kw)
    hard = PredictionQP(*args, soft=False, **kw)
    ref = SparseQP(*args, solver="quadprog", **kw)
    n_inf = 0
    for x in rng.uniform(-1, 1, (25, 16)) * SPREAD * 0.3:
        sol = qp.solve(x, interior_shortcut=False)
        assert sol.ok
        if not hard.solve(x, interior_shortcut=False).ok:
            n_inf += 1
            assert sol.slack.max() > 1e-6
        assert np.abs(sol.u0 - ref.solve(x).u0).max() <= U_TOL
    assert n_inf >= 2


def test_unconstrained_mpc_is_lqr(design):
    """With no active constraint the DARE terminal cost makes MPC reproduce u = -K x."""
    _, g, args, kw = design
    rng = np.random.default_rng(3)
    for solver, cls, soft in (("daqp", PredictionQP, True), ("osqp", SparseQP, False)):
        qp = cls(*args, solver=solver, soft=soft, **kw)
        for x in rng.uniform(-1, 1, (20, 16)) * SPREAD * 0.005:
            sol = qp.solve(x, interior_shortcut=False)
            assert np.abs(sol.u0 - (-g.K @ x)).max() <= 1e-6


def test_interior_shortcut_is_exact(design, states):
    _, _, args, kw = design
    qp = PredictionQP(*args, **kw)
    for x in np.vstack([states[:30], states[:30] * 0.01]):
        a, b = qp.solve(x, interior_shortcut=True), qp.solve(x, interior_shortcut=False)
        assert np.abs(a.u0 - b.u0).max() <= 1e-9


@pytest.mark.parametrize("terminal", ["dare", "identity"])
def test_sparse_interior_shortcut_is_exact(design, states, terminal):
    """The sparse form's shortcut (finite-horizon Riccati feedback, so also for P = p I, where the
    unconstrained MPC is not the LQR) returns the QP's solution; it takes over only inside. Where it
    declines, the answer is the backend's (the same call as without the shortcut), so only the
    declining itself is checked there: the unconstrained minimiser breaks a bound."""
    _, _, args, kw = design
    args = args if terminal == "dare" else (*args[:4], np.eye(16), *args[5:])
    qp = SparseQP(*args, solver="quadprog", **kw)
    X = states[:30]
    idx, bound = STATES.indices(PAPER_BOUNDS), np.array(list(PAPER_BOUNDS.values()))
    hits = 0
    for x in np.vstack([X, X * 0.01]):
        a = qp.solve(x, interior_shortcut=True)
        U, Xs = qp.unconstrained(x)
        if a.interior:
            b = qp.solve(x, interior_shortcut=False)
            assert np.abs(a.u0 - b.u0).max() <= 1e-9
            assert np.all(np.abs(U) <= 0.1) and np.abs(a.u0 - U[0]).max() == 0.0
            hits += 1
        else:
            assert a.backend == "quadprog" and a.ok
            assert np.any(np.abs(U) > 0.1 + 1e-12) or np.any(np.abs(Xs[:, idx]) > bound + 1e-12)
    assert 20 <= hits < 60  # the scaled-down half is interior, most of the first half is not


def test_prestabilised_hessian_is_well_conditioned(design):
    _dm, g, args, kw = design
    qp = PredictionQP(*args, **kw)
    assert np.linalg.cond(qp.H[: qp.nv, : qp.nv]) < 1e5
    # the naive condensed Hessian (K = 0) is what solvers.md warns about
    naive = PredictionQP(*args[:6], np.zeros_like(g.K), *args[7:], **kw)
    assert np.linalg.cond(naive.H[: naive.nv, : naive.nv]) > 1e10


# ---- closed loop on MuJoCo -----------------------------------------------------------------
def _run(controller, x0, duration=15.0):
    scn = scenario_from_dict(
        {"x0": x0, "timing": {"duration_s": duration}, "controller": controller, "constraints": PAPER_BOUNDS}
    )
    setup = build(scn)
    tr = run(setup)
    return tr, compute_metrics(tr, scn.constraints)


def test_mpc_balances_the_paper_start_state_where_saturated_lqr_falls():
    """From the paper's start both balance once the errors are in the yaw frame (the saturated LQR
    fell in 1.3 s when they were fed in world axes with the start yaw of 0.12 rad), the MPC faster and
    with a smaller peak; from 1.25x that start the saturated LQR falls and the MPC still balances."""
    _tr, m = _run({"type": "mpc"}, PAPER_X0)
    assert m["status"] == "ok" and m["max_abs_input_N"] <= 0.1 + 1e-12
    assert m["saturated_fraction"] > 0  # the band is used
    assert m["final_abs_error"]["x"] < 1e-3 and m["controller"]["qp_failed"]["sum"] == 0
    _, m_lqr = _run({"type": "saturated_lqr"}, PAPER_X0)
    assert m_lqr["status"] == "ok"
    assert m["settling_time_s"]["x"] < m_lqr["settling_time_s"]["x"]
    assert m["peak_pendulum_angle_deg"] < m_lqr["peak_pendulum_angle_deg"]
    bigger = {n: 1.25 * v for n, v in PAPER_X0.items()}
    _, m = _run({"type": "mpc"}, bigger)
    _, m_lqr = _run({"type": "saturated_lqr"}, bigger)
    assert m["status"] == "ok" and m_lqr["status"] == "fell"


def test_infeasible_start_never_crashes_the_loop(tmp_path):
    tr, m = _run({"type": "mpc"}, {"r": 0.3, "xdot": 4.5}, duration=3.0)
    assert m["status"] in ("ok", "fell", "diverged")
    assert m["controller"]["slack_active"]["sum"] >= 1 and m["controller"]["qp_failed"]["sum"] == 0
    assert np.any(tr.info["slack_active"] > 0)
    # the softened steps are marked in the recording
    from rerun.chunk import RrdReader

    from quadpend.sim.recording import save_recording

    p = save_recording(tmp_path / "inf.rrd", tr, "", m, {"arm_length_m": 0.17, "pendulum_length_m": 0.565})
    rows = sum(
        c.num_rows for c in RrdReader(str(p)).store().stream().filter(is_static=False) if c.entity_path == "/events"
    )
    assert rows == int(m["controller"]["slack_active"]["sum"]) + 1  # one per softened step, plus the end


def test_mpc_equals_lqr_inside_the_terminal_set():
    tr_m, _ = _run({"type": "mpc"}, {"r": 0.01, "x": 0.2}, duration=8)
    tr_l, _ = _run({"type": "lqr"}, {"r": 0.01, "x": 0.2}, duration=8)
    assert np.abs(tr_m.u_applied_N - tr_l.u_applied_N).max() <= 1e-9


def test_fig4_start_is_outside_and_fig5_start_inside_the_terminal_set(design):
    """X_f is the LQR's maximal constraint-admissible set. Fig 4's start is outside it: the LQR input
    there already leaves the band. Fig 5's start is inside: its LQR trajectory on the linear model
    meets no constraint over 60 s and has converged (a sufficient certificate)."""
    from quadpend.core.paths import scenarios_dir
    from quadpend.sim.scenario import load_scenario

    dm, g, _, _ = design
    out = STATES.vector(load_scenario(scenarios_dir() / "paper/fig4_mpc_outside_xf.yaml").x0)
    assert np.abs(g.K @ out).max() > 0.1
    x = STATES.vector(load_scenario(scenarios_dir() / "paper/fig5_mpc_inside_xf.yaml").x0)
    idx = STATES.indices(PAPER_BOUNDS)
    bounds = np.array(list(PAPER_BOUNDS.values()))
    for _ in range(600):
        u = -g.K @ x
        assert np.abs(u).max() <= 0.1 and np.all(np.abs(x[idx]) <= bounds)
        x = dm.A @ x + dm.B @ u
    assert np.abs(x).max() < 1e-8
