"""The setup-once QP backends (controllers/qp/backends.py, tinympc_qp.py) against an independent
reference on the hard-start set of benchmarks/bench_qp.py: first input, constraint residuals, no
failed solve, warm start = cold start, the scenario field, and the error for a missing package.
Timings are benchmarked (bench_qp.py), not asserted."""

import importlib.util
import pickle

import numpy as np
import pytest

from helpers import PAPER_BOUNDS, U_TOL
from quadpend.controllers.qp import backends as qp_backends
from quadpend.controllers.qp import problems
from quadpend.controllers.qp.condensed import PredictionQP
from quadpend.controllers.qp.sparse import SparseQP
from quadpend.core.layout import STATES
from quadpend.pipeline import build
from quadpend.sim.scenario import scenario_from_dict

# one xdist worker runs this module's tests (`--dist loadgroup`), so the quadprog reference
# is computed once, not once per worker
pytestmark = pytest.mark.xdist_group("qp_backends")

RESIDUAL_TOL = 1e-8  # constraint violation accepted of a backend's solution (whitened rows: 1e-6 in DAQP)
N_SUBSET = 20
STEPS = 12  # the closed loops leave the band by then


def installed(module):
    return importlib.util.find_spec(module) is not None


NATIVE = [
    pytest.param(name, marks=pytest.mark.skipif(not installed(mod), reason=f"{mod} not installed"))
    for name, mod in (("daqp", "daqp"), ("piqp_native", "piqp"), ("proxqp_native", "proxsuite"))
]
#: states per backend (ProxQP takes ~0.5 s a solve here, 1e-9 tolerance; the others < 20 ms)
SUBSET = {"daqp": N_SUBSET, "piqp_native": N_SUBSET, "proxqp_native": 4}


@pytest.fixture(scope="module")
def states_and_reference(design):
    """The first 20 of the benchmark's 200 hard starts and their reference first input: the
    condensed problem solved by quadprog, checked on 4 of them against the sparse form solved by
    quadprog (a formulation that shares no matrix with the condensed one)."""
    _, _, args, kw = design
    X = problems.start_states()[:N_SUBSET]
    assert X.shape == (N_SUBSET, 16) and np.array_equal(X, problems.start_states()[:N_SUBSET])  # seeded
    ref = PredictionQP(*args, solver="quadprog", **kw)
    U = np.array([ref.solve(x, interior_shortcut=False).u0 for x in X])
    sparse_ref = SparseQP(*args, solver="quadprog", **kw)
    for i in range(0, N_SUBSET, 5):
        assert np.abs(sparse_ref.solve(X[i]).u0 - U[i]).max() <= 1e-8
    assert np.mean(np.abs(U).max(axis=1) >= 0.1 - 1e-9) > 0.9  # the band is active
    return X, U, ref


def test_start_states_are_1_to_2x_the_paper_start():
    X = problems.start_states()
    x0 = STATES.vector(problems.PAPER_START)
    nz = x0 != 0
    ratio = np.abs(X[:, nz]) / np.abs(x0[nz])
    assert X.shape == (200, 16) and np.all(X[:, ~nz] == 0)
    assert ratio.min() >= 1 and ratio.max() <= 2
    assert 0.3 < np.mean(X[:, nz] < 0) < 0.7  # random signs


@pytest.mark.parametrize("solver", NATIVE)
def test_first_input_matches_reference(design, states_and_reference, solver):
    _, _, args, kw = design
    X, U_ref, _ = states_and_reference
    qp = PredictionQP(*args, solver=solver, **kw)
    for x, u_ref in zip(X[: SUBSET[solver]], U_ref):
        sol = qp.solve(x, interior_shortcut=False)
        assert sol.ok and sol.backend == solver
        assert np.abs(sol.u0 - u_ref).max() <= U_TOL
        assert qp.residuals(sol.z, x) <= RESIDUAL_TOL


@pytest.mark.parametrize("solver", NATIVE)
def test_closed_loop_warm_start_equals_cold_and_reference(design, states_and_reference, solver):
    """Along closed loops (linear model) the warm-started backend answers every step, as the cold
    one and as the reference does."""
    dm, _, args, kw = design
    X, _, ref = states_and_reference
    warm = PredictionQP(*args, solver=solver, **kw)
    cold = PredictionQP(*args, solver=solver, **kw)
    cold.warm_start = cold.native_backend().warm_start = False
    n_con, n_loops = 0, min(8, SUBSET[solver] // 2)
    for x0 in X[:n_loops]:
        x = x0.copy()
        for _ in range(STEPS):
            a, b = warm.solve(x), cold.solve(x)
            assert a.ok and b.ok
            assert np.abs(a.u0 - b.u0).max() <= U_TOL
            assert np.abs(a.u0 - ref.solve(x, interior_shortcut=False).u0).max() <= U_TOL
            assert warm.residuals(a.z, x) <= RESIDUAL_TOL
            n_con += not a.interior
            x = dm.A @ x + dm.B @ a.u0
    assert n_con >= n_loops * 4  # the band is active for several steps of each loop


def test_daqp_warm_start_takes_fewer_iterations(design, states_and_reference):
    dm, _, args, kw = design
    X, _, _ = states_and_reference
    qp = PredictionQP(*args, solver="daqp", **kw)
    cold = PredictionQP(*args, solver="daqp", **kw)
    cold.native_backend().warm_start = False
    it_warm = it_cold = 0
    for x0 in X[:5]:
        x = x0.copy()
        for _ in range(STEPS):
            a, _ = qp.solve(x, interior_shortcut=False), cold.solve(x, interior_shortcut=False)
            it_warm += qp.native_backend().last_info["iterations"]
            it_cold += cold.native_backend().last_info["iterations"]
            x = dm.A @ x + dm.B @ a.u0
    assert it_warm < 0.5 * it_cold


def test_qpsolvers_path_is_the_former_default(design, states_and_reference):
    _, _, args, kw = design
    X, U_ref, _ = states_and_reference
    old = PredictionQP(*args, solver="qpsolvers:daqp", **kw)
    new = PredictionQP(*args, solver="daqp", **kw)
    assert old.native_backend() is None and new.native_backend() is not None
    for x, u_ref in zip(X, U_ref):
        a, b = old.solve(x), new.solve(x)
        assert a.ok and b.ok and np.abs(a.u0 - b.u0).max() <= U_TOL and np.abs(b.u0 - u_ref).max() <= U_TOL


def test_hard_infeasible_is_a_failure_not_a_crash(design):
    _, _, args, kw = design
    hard = PredictionQP(*args, solver="daqp", soft=False, **kw)
    sol = hard.solve(STATES.vector({"r": 0.3, "xdot": 4.5}))
    assert not sol.ok and sol.backend == "saturated_lqr"
    soft = PredictionQP(*args, solver="daqp", **kw)
    assert soft.solve(STATES.vector({"r": 0.3, "xdot": 4.5})).ok


def test_native_qp_pickles(design, states_and_reference):
    _, _, args, kw = design
    X, U_ref, _ = states_and_reference
    qp = PredictionQP(*args, solver="daqp", **kw)
    qp.solve(X[0])
    qp2 = pickle.loads(pickle.dumps(qp))
    assert np.abs(qp2.solve(X[1]).u0 - U_ref[1]).max() <= U_TOL


@pytest.mark.skipif(not installed("tinympc"), reason="tinympc not installed")
def test_tinympc_runs_and_reports_what_it_solved(design, states_and_reference):
    """TinyMPC solves its own problem (hard bounds, its own terminal cost): it must answer within
    the band and flag non-convergence (ok=False with the saturated LQR), never crash."""
    from quadpend.controllers.qp.tinympc import TinyMPCQP

    _, _, args, kw = design
    X, _, _ = states_and_reference
    t = TinyMPCQP(*args, **kw)
    for x in X[:3]:
        sol = t.solve(x)
        assert np.all(np.abs(sol.u0) <= 0.1 + 1e-9)
        assert sol.ok == t.last_info["solved"]
    with pytest.raises(ValueError, match="diagonal"):
        TinyMPCQP(*args[:2], np.ones((16, 16)), *args[3:], **kw)


# ---- the scenario field --------------------------------------------------------------------
def _controller(solver):
    scn = scenario_from_dict(
        {
            "x0": problems.PAPER_START,
            "constraints": PAPER_BOUNDS,
            "timing": {"duration_s": 1.0},
            "controller": {"type": "mpc", **({"solver": solver} if solver else {})},
        }
    )
    return build(scn).controller


def test_scenario_solver_names():
    assert _controller(None).qp.solver == "daqp" and _controller(None).qp.native_backend() is not None
    assert isinstance(_controller("qpsolvers:daqp").qp, PredictionQP)
    assert isinstance(_controller("osqp").qp, SparseQP)
    if installed("piqp"):
        assert isinstance(_controller("piqp_native").qp, PredictionQP)
        assert isinstance(_controller("piqp").qp, SparseQP)  # through qpsolvers, sparse form
    with pytest.raises(Exception, match="not known; available"):
        _controller("no_such_solver")


def test_missing_package_names_the_extra(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def fake_import(name, *a, **k):
        if name.split(".")[0] in ("piqp", "proxsuite", "tinympc"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    monkeypatch.setattr(qp_backends.importlib, "import_module", lambda n: fake_import(n))
    for name, pkg in (("piqp_native", "piqp"), ("proxqp_native", "proxsuite"), ("tinympc", "tinympc")):
        with pytest.raises(ImportError, match=rf"{name}.*{pkg}.*\.\[bench\]"):
            qp_backends.check_solver(name)
    with pytest.raises(Exception, match=r"\.\[bench\]"):
        _controller("piqp_native")


# (osqp too: its budget is iterations, not wall time, so its constrained steps do not depend on the load)
@pytest.mark.parametrize(
    "solver",
    [
        "daqp",
        "qpsolvers:daqp",
        "osqp",
        pytest.param("piqp_native", marks=pytest.mark.skipif(not installed("piqp"), reason="piqp not installed")),
        pytest.param("tinympc", marks=pytest.mark.skipif(not installed("tinympc"), reason="tinympc not installed")),
    ],
)
def test_a_reset_controller_repeats_its_episode_bit_for_bit(solver):
    """Warm starts live in the backends' workspaces: ``reset()`` must forget them, or a second
    episode of the same controller object (a Gymnasium reset, a sweep worker) differs from the first."""
    import quadpend
    from quadpend.pipeline import build
    from quadpend.sim.scenario import scenario_from_dict

    scn = {
        "name": "rep",
        "timing": {"duration_s": 3.0},
        "x0": {"beta": 0.1, "s": 0.05, "y": 0.12, "r": 0.01, "x": 0.2},
        "constraints": PAPER_BOUNDS,
        "controller": {"type": "mpc", "horizon": 20, "solver": solver},
    }
    ctrl = build(scenario_from_dict(scn)).controller
    first = quadpend.simulate(scn, controller=ctrl).trajectory
    second = quadpend.simulate(scn, controller=ctrl).trajectory
    assert np.array_equal(first.x_true, second.x_true) and np.array_equal(first.u_cmd_N, second.u_cmd_N)
