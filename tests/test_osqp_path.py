"""The OSQP path (``controller: {type: mpc, solver: osqp}``: SparseQP on
:class:`~quadpend.controllers.qp.osqp.OsqpMPC`, "hard first" softening) as the registry assembles
it: accurate on the 200-state set and on closed loops from the benchmark's hard starts, answered by
OSQP itself (its polished, KKT-certified iterate) on all but a bounded share of the constrained
steps, a condensed DAQP fallback (not the saturated LQR) when OSQP fails, an iteration budget that
bounds the work, nothing printed, and bit-identical episodes (iterations, not wall time). Timings are
measured in ``benchmarks/bench_qp.py``, not asserted (a noisy machine); iteration counts are
deterministic and asserted."""

import pickle
import warnings

import numpy as np
import pytest

import quadpend
from helpers import PAPER_BOUNDS, PAPER_X0, SPREAD, U_TOL
from quadpend.controllers.qp import osqp as osqp_qp
from quadpend.controllers.qp.condensed import PredictionQP
from quadpend.controllers.qp.problems import start_states
from quadpend.controllers.qp.sparse import SparseQP
from quadpend.pipeline import build, run, score
from quadpend.sim.scenario import scenario_from_dict

# one xdist worker runs this module's tests (`--dist loadgroup`), so the quadprog reference on 200 states
# is computed once, not once per worker
pytestmark = pytest.mark.xdist_group("osqp_path")

X0_2X = {k: 2 * v for k, v in PAPER_X0.items()}


def _scenario(controller, x0=PAPER_X0, duration=15.0):
    return scenario_from_dict(
        {"x0": x0, "timing": {"duration_s": duration}, "controller": controller, "constraints": PAPER_BOUNDS}
    )


@pytest.fixture(scope="module")
def osqp_mpc():
    """The OSQP controller exactly as ``_build_mpc`` assembles it (through the runner)."""
    ctrl = build(_scenario({"type": "mpc", "solver": "osqp"})).controller
    assert isinstance(ctrl.qp, SparseQP) and ctrl.qp.solver == "osqp" and not ctrl.qp.soft
    assert isinstance(ctrl.fallback, SparseQP) and ctrl.fallback.soft  # hard_first
    return ctrl


def _like(qp: SparseQP, **kw):
    """A SparseQP on ``qp``'s data (model, weights, bounds) with other backend settings."""
    return SparseQP(
        qp.A,
        qp.B,
        qp.Q,
        qp.R,
        qp.P,
        qp.N,
        qp.K,
        qp.u_lower,
        qp.u_upper,
        qp.state_idx,
        qp.x_lower,
        qp.x_upper,
        terminal=qp.terminal,
        soft_weight=qp.soft_weight,
        soft_quadratic=qp.soft_quadratic,
        **kw,
    )


def _condensed(qp: SparseQP, **kw) -> PredictionQP:
    return PredictionQP(
        qp.A,
        qp.B,
        qp.Q,
        qp.R,
        qp.P,
        qp.N,
        qp.K,
        qp.u_lower,
        qp.u_upper,
        qp.state_idx,
        qp.x_lower,
        qp.x_upper,
        terminal=qp.terminal,
        soft_weight=qp.soft_weight,
        soft_quadratic=qp.soft_quadratic,
        **kw,
    )


@pytest.fixture(scope="module")
def states_and_reference(osqp_mpc):
    """test_mpc's 200 states (all hard-feasible, the band active in most) and their reference first
    input on the controller's own model and weights: the softened condensed problem solved by
    quadprog (Goldfarb-Idnani; 0.1 ms a solve), checked on a subset against test_mpc's independent
    reference, the sparse form solved by quadprog (0.2-0.3 s a solve: all 200 would take a minute)."""
    rng = np.random.default_rng(2024)
    X = rng.uniform(-1, 1, (200, 16)) * SPREAD * 0.1
    ref = _condensed(osqp_mpc.fallback, solver="quadprog", soft=True)
    U = np.array([ref.solve(x, interior_shortcut=False).u0 for x in X])
    sparse_ref = _like(osqp_mpc.fallback, solver="quadprog", soft=True)
    assert sparse_ref.fallback_qp is None  # the independent reference does not lean on DAQP
    for i in range(0, 200, 25):
        assert np.abs(sparse_ref.solve(X[i]).u0 - U[i]).max() <= 1e-8
    return X, U


def _hard_first(mpc, x):
    """RegulationMPC's "hard first" step: the hard QP, the softened one when it fails."""
    sol = mpc.qp.solve(x, interior_shortcut=False)
    return sol if sol.ok else mpc.fallback.solve(x, interior_shortcut=False)


@pytest.mark.parametrize("path", ["hard", "hard_first", "soft"])
def test_200_states_no_failure_and_accurate(osqp_mpc, states_and_reference, path):
    X, U_ref = states_and_reference
    solve = {
        "hard": lambda x: osqp_mpc.qp.solve(x, interior_shortcut=False),
        "hard_first": lambda x: _hard_first(osqp_mpc, x),
        "soft": lambda x: osqp_mpc.fallback.solve(x, interior_shortcut=False),
    }[path]
    worst, n_osqp = 0.0, 0
    for x, u_ref in zip(X, U_ref):
        sol = solve(x)
        assert sol.ok and sol.backend in ("osqp", "daqp"), sol.backend
        worst = max(worst, np.abs(sol.u0 - u_ref).max())
        n_osqp += sol.backend == "osqp"
    assert worst <= U_TOL, worst
    if path != "soft":
        # unrelated states in a row (no warm start helps): OSQP itself answers 179 of 200 in its
        # 300-iteration budget (194 in 500)
        assert n_osqp >= 170, n_osqp


def test_osqp_solutions_it_accepts_are_accurate(osqp_mpc, states_and_reference):
    """With a budget of 3000 iterations OSQP itself (no fallback) answers the hard QP of nearly all
    states, each to round-off: a certified polish is the QP's optimum."""
    X, U_ref = states_and_reference
    qp = _like(osqp_mpc.qp, solver="osqp", soft=False, solver_options={"max_iter": 3000})
    n_osqp, worst = 0, 0.0
    for x, u_ref in zip(X[:60], U_ref[:60]):
        sol = qp.solve(x, interior_shortcut=False)
        assert sol.ok and np.abs(sol.u0 - u_ref).max() <= U_TOL
        if sol.backend == "osqp":
            assert qp.last_info.certified and qp.last_info.iter <= 3000
            n_osqp += 1
            worst = max(worst, np.abs(sol.u0 - u_ref).max())
    assert n_osqp >= 58 and worst <= 1e-9, (n_osqp, worst)


def test_the_certificate_accepts_only_the_optimum(osqp_mpc, states_and_reference):
    """The polish's KKT certificate, fed by hand: the reference's own active set is certified and
    gives the reference input; the empty set (the unconstrained optimum, infeasible here) and the
    true set with one active row dropped are rejected."""
    X, U_ref = states_and_reference
    o = osqp_mpc.qp._osqp
    cond = o.cond
    ref = _condensed(osqp_mpc.qp, solver="quadprog", soft=False)
    checked = 0
    for x, u_ref in zip(X[:20], U_ref[:20]):
        r = ref.solve(x, interior_shortcut=False)
        w_ref = np.linalg.solve(cond._LinvT, r.z)
        slack = (cond._h0 + cond._W @ x) - cond._Gw @ w_ref
        active = np.flatnonzero(slack < 1e-9)
        if active.size < 2:
            continue
        checked += 1
        # OSQP-row duals that encode a chosen active set (upper rows +1, lower rows -1) at C y = bounds
        l, u = o._bounds(x)

        def iterate(rows, l=l, u=u):
            lam = np.zeros(o.C.shape[0])
            Cy = np.zeros(o.C.shape[0])
            Cy[o.nx :] = (l[o.nx :] + np.minimum(u[o.nx :], 1e29)) / 2  # strictly inside the bounds
            for row in rows:
                i = np.flatnonzero(o._up == row)
                lam[o.nx + i] = 1.0 if i.size else 0.0
                if not i.size:
                    lam[o.nx + np.flatnonzero(o._lo == row)] = -1.0
            return Cy, lam

        w = o.polish(x, *iterate(active), l, u)
        assert w is not None
        assert np.abs(cond.inputs(cond._LinvT @ w, x)[0] - u_ref).max() <= 1e-9
        assert o.polish(x, *iterate([]), l, u) is None
        assert o.polish(x, *iterate(active[1:]), l, u) is None
    assert checked >= 15


@pytest.mark.parametrize("soft", [False, True])
def test_forced_osqp_failure_falls_back_to_condensed_daqp(osqp_mpc, states_and_reference, soft):
    """A budget of 1 iteration: OSQP's iterate rarely has the active set, and then the answer is the
    condensed DAQP problem's (the reference's first input), not the saturated LQR clip(-K x0)."""
    X, U_ref = states_and_reference
    base = osqp_mpc.fallback if soft else osqp_mpc.qp
    qp = _like(base, solver="osqp", soft=soft, solver_options={"max_iter": 1})
    far_from_lqr = n_fell = 0
    for x, u_ref in zip(X[:40], U_ref[:40]):
        sol = qp.solve(x, interior_shortcut=False)
        assert qp.last_info.iter == 1 and qp.last_info.status == "maximum iterations reached"
        assert sol.ok and sol.fell_back == (not qp.last_info.certified)
        assert np.abs(sol.u0 - u_ref).max() <= U_TOL
        if sol.fell_back:
            n_fell += 1
            assert sol.backend == "daqp"
            lqr = np.clip(-qp.K @ x, qp.u_lower, qp.u_upper)
            far_from_lqr += np.abs(lqr - u_ref).max() > 1e-3
            # the decision comes back in the sparse layout: its predicted states are the condensed ones
            d = qp.fallback_qp.solve(x, interior_shortcut=False)
            assert np.allclose(qp.states(sol.z, x), qp.fallback_qp.states(d.z, x), atol=1e-12)
    assert n_fell >= 35  # measured 39 of 40
    assert far_from_lqr >= 10  # the saturated LQR would have been visibly wrong


def test_the_iteration_budget_bounds_the_work(osqp_mpc, states_and_reference):
    X, _ = states_and_reference
    for budget in (7, 60):
        qp = _like(osqp_mpc.qp, solver="osqp", soft=False, solver_options={"max_iter": budget})
        n_checks = sum(c < budget for c in osqp_qp.CHECKPOINTS) + 1
        for x in X[:30]:
            sol = qp.solve(x, interior_shortcut=False)
            assert sol.ok and qp.last_info.iter <= budget and qp.last_info.polishes <= n_checks
            assert qp.last_info.certified or qp.last_info.iter == budget


def test_osqp_prints_nothing(osqp_mpc, states_and_reference, capfd):
    """No output at the C level either (OSQP's own polish prints "Polishing not needed" whatever
    ``verbose`` says; this path does not use it): hard, soft and interior solves."""
    X, _ = states_and_reference
    capfd.readouterr()
    for x in X[:5]:
        osqp_mpc.qp.solve(x, interior_shortcut=False)
        osqp_mpc.fallback.solve(x, interior_shortcut=False)
        osqp_mpc.qp.solve(x * 1e-3, interior_shortcut=False)  # unconstrained: no active set
    out, err = capfd.readouterr()
    assert out == "" and err == ""


# ---- closed loops on the benchmark's hard starts (the linear design model, as bench_qp.py) ----------


def _bench_loops(qp, dm, X0, steps=30):
    """Closed loops ``x+ = A x + B u0`` from each start (the QP reset per start, as an episode):
    visited states, first inputs, constrained flags, backends, OSQP iterations."""
    xs, us, con, backend, its = [], [], [], [], []
    for x0 in X0:
        qp.reset()
        x = x0.copy()
        for _ in range(steps):
            sol = qp.solve(x)
            xs.append(x)
            us.append(sol.u0)
            con.append(not sol.interior)
            backend.append(sol.backend)
            its.append(qp.last_info.iter if not sol.interior else 0)
            x = dm.A @ x + dm.B @ sol.u0
    return np.array(xs), np.array(us), np.array(con), np.array(backend), np.array(its)


def test_bench_starts_osqp_answers_accurately_and_deterministically(design):
    """20 of the benchmark's hard starts, 30 steps each: every first input within 1e-5 N of quadprog
    at every visited state, no failed solve, OSQP itself answers >= 95 % of the constrained steps
    (bench_qp.py, all 201 starts: 99.2 %), a warm step takes a median of 5 iterations, and a second
    run of the same (reset) object repeats every input bit for bit."""
    dm, _, args, kw = design
    X0 = start_states()[:20]
    qp = SparseQP(*args, solver="osqp", soft=False, **kw)
    xs, us, con, backend, its = _bench_loops(qp, dm, X0)
    assert con.sum() >= 100 and np.all(backend != "saturated_lqr")
    ref = PredictionQP(*args, solver="quadprog", **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u_ref = np.array([ref.solve(x, interior_shortcut=False).u0 for x in xs])
    assert np.abs(us - u_ref).max() <= U_TOL
    assert np.mean(backend[con] == "osqp") >= 0.95, np.mean(backend[con] == "osqp")
    assert np.median(its[con]) <= 5
    _, us2, _, backend2, its2 = _bench_loops(qp, dm, X0)
    assert np.array_equal(us, us2) and np.array_equal(backend, backend2) and np.array_equal(its, its2)


def test_hard_infeasible_state_reports_failure_and_soft_answers(osqp_mpc):
    """A hard QP that DAQP also finds infeasible keeps ok=False (the last resort, saturated LQR), so
    "hard first" moves on; the softened SparseQP answers with the reference's input and a slack."""
    rng = np.random.default_rng(7)
    ref = _condensed(osqp_mpc.fallback, solver="quadprog", soft=True)
    hard = _condensed(osqp_mpc.qp, solver="quadprog", soft=False)
    n_inf = 0
    for x in rng.uniform(-1, 1, (25, 16)) * SPREAD * 0.3:
        if hard.solve(x, interior_shortcut=False).ok:
            continue
        n_inf += 1
        h = osqp_mpc.qp.solve(x, interior_shortcut=False)
        assert not h.ok and h.backend == "saturated_lqr"
        s = _hard_first(osqp_mpc, x)
        assert s.ok and s.slack.max() > 1e-6
        assert np.abs(s.u0 - ref.solve(x, interior_shortcut=False).u0).max() <= U_TOL
    assert n_inf >= 2


def test_sparse_qp_pickles(osqp_mpc, states_and_reference):
    X, _ = states_and_reference
    qp = pickle.loads(pickle.dumps(osqp_mpc.qp))
    a, b = qp.solve(X[0], interior_shortcut=False), osqp_mpc.qp.solve(X[0], interior_shortcut=False)
    assert np.abs(a.u0 - b.u0).max() <= U_TOL


def test_closed_loop_from_twice_the_paper_start_balances_without_failed_qp():
    """Twice the paper's start through the real runner: tight constraints, where ADMM needs
    thousands of iterations per step (the fallback carries those steps) and some steps are
    hard-infeasible (the softened QP answers). It balances, no QP fails, and every step agrees
    with the default condensed DAQP controller's."""
    setup = build(_scenario({"type": "mpc", "solver": "osqp"}, X0_2X))
    tr = run(setup)
    m = score(setup, tr)
    assert m["status"] == "ok" and m["controller"]["qp_failed"]["sum"] == 0
    assert m["max_abs_input_N"] <= 0.1 + 1e-12 and m["final_abs_error"]["x"] < 1e-3
    assert m["controller"]["slack_active"]["sum"] >= 1  # the softened QP was needed
    ref_setup = build(_scenario({"type": "mpc"}, X0_2X))
    ref = run(ref_setup)
    m_ref = score(ref_setup, ref)
    assert np.abs(tr.u_applied_N - ref.u_applied_N).max() <= U_TOL
    # softened exactly on the hard-infeasible steps (a failed hard solve would count as one too)
    assert m["controller"]["slack_active"]["sum"] == m_ref["controller"]["slack_active"]["sum"]


def test_a_reset_osqp_controller_repeats_its_episode_bit_for_bit():
    """On MuJoCo from twice the paper's start (OSQP answers, DAQP falls back, the hard QP is
    infeasible on some steps and the softened one answers): the same controller object after a reset,
    and a freshly built one, repeat the episode bit for bit. (The wall-time budget of the former
    path made this load-dependent.)"""
    scn = {
        "name": "rep",
        "timing": {"duration_s": 3.0},
        "x0": X0_2X,
        "constraints": PAPER_BOUNDS,
        "controller": {"type": "mpc", "solver": "osqp"},
    }
    ctrl = build(scenario_from_dict(scn)).controller
    first = quadpend.simulate(scn, controller=ctrl).trajectory
    second = quadpend.simulate(scn, controller=ctrl).trajectory
    fresh = quadpend.simulate(scn).trajectory
    for tr in (second, fresh):
        assert np.array_equal(first.x_true, tr.x_true) and np.array_equal(first.u_cmd_N, tr.u_cmd_N)
    info = first.info
    constrained = info["qp_interior"] == 0
    assert np.sum((info["qp_fallback"] == 0) & constrained) >= 3  # OSQP answered steps (5 of the 30) ...
    assert np.sum(info["qp_fallback"] == 1) >= 1 and np.sum(info["slack_active"] == 1) >= 1  # ... and the others


def test_osqp_without_state_constraints_runs_like_daqp():
    """No ``constraints:`` (five shipped scenarios have none): the osqp path builds and gives daqp's
    inputs (an audit found it raising AttributeError at build); condensed + osqp is refused at load."""
    import quadpend
    from quadpend.sim.scenario import ScenarioError

    d = {"model": {"preset": "paper"}, "timing": {"duration_s": 2.0}, "x0": {"r": 0.05, "x": 0.3}}
    a = quadpend.simulate({**d, "controller": {"type": "mpc", "solver": "osqp"}}).trajectory
    b = quadpend.simulate({**d, "controller": {"type": "mpc", "solver": "daqp"}}).trajectory
    assert a.status == b.status == "ok" and np.abs(a.u_cmd_N - b.u_cmd_N).max() < 1e-6
    with pytest.raises(ScenarioError, match=r"controller\.formulation"):
        quadpend.simulate({**d, "controller": {"type": "mpc", "solver": "osqp", "formulation": "condensed"}})
