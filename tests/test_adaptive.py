"""Circle nominal, frame-C deviation model and the adaptive MPC (issue 6)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import run_paper
from quadpend.controllers.models.circle import (
    C_to_world,
    derivative_C,
    linearize_C,
    nominal,
    pendulum_offset_exact,
    pendulum_offset_one_step,
    world_to_C,
)
from quadpend.controllers.models.linear import hover_model, zoh
from quadpend.core.layout import STATES
from quadpend.core.params import make_params
from quadpend.pipeline import build, run
from quadpend.plant.linearize import MujocoDerivative
from quadpend.sim.scenario import ScenarioError, scenario_from_dict

#: how a closed loop that lost balance ends: the pendulum fell, or a state left its termination bound
#: (an ``error`` -- a bug, a non-finite command -- is not a loss of balance)
LOST = ("fell", "diverged")


@pytest.mark.parametrize("preset", ["paper", "physical"])
@pytest.mark.parametrize("R, Om", [(2.0, 1.0), (1.0, 1.5), (0.5, 0.3), (3.0, 0.8)])
def test_nominal_is_an_equilibrium_in_C(preset, R, Om):
    p = make_params(preset)
    n = nominal(p, R, Om, 1.0)
    assert np.abs(derivative_C(p, n.x, n.thrust_N, Om)).max() <= 1e-9
    assert n.x[STATES.index("x")] == R and n.x[STATES.index("r")] < 0  # leans inwards
    if preset == "paper":  # negligible pendulum mass: the massless formulas are exact
        assert n.p0_m == pytest.approx(n.p0_exact_m, abs=1e-6)
        assert n.x[STATES.index("beta")] == pytest.approx(n.mu0_rad, abs=1e-6)


def test_exact_p0_versus_one_fixed_point_step():
    g, L = 9.81, 0.565
    p = pendulum_offset_exact(2.0, 1.0, L, g)
    assert p == pytest.approx(-0.1070, abs=1e-4)
    assert 1.0**2 * (2.0 + p) + g * p / np.sqrt(L * L - p * p) == pytest.approx(0.0, abs=1e-12)
    assert abs(pendulum_offset_one_step(2.0, 1.0, L, g) - p) > 1e-3


def test_frame_C_round_trip():
    rng = np.random.default_rng(0)
    for x in rng.normal(size=(50, 16)) * 0.2:
        np.testing.assert_allclose(C_to_world(world_to_C(x, 0.7, 1.3), 0.7, 1.3), x, atol=1e-12)


@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_linearisation_matches_mujoco_rollouts_along_the_circle(preset):
    """Discrete (0.1 s, ZOH) A, B in C against central differences of MuJoCo rollouts that start on
    the circle and are mapped back into the rotated frame."""
    p = make_params(preset)
    md = MujocoDerivative(p)
    R, Om = 2.0, 1.0
    n = nominal(p, R, Om, 1.0)
    Ad, Bd = zoh(*linearize_C(p, n), 0.1)

    def f(xc, u):
        return world_to_C(md.rollout(C_to_world(xc, 0.0, Om), u, 50), Om * 0.1, Om)

    assert np.abs(f(n.x, n.thrust_N) - n.x).max() < 1e-8  # the nominal is an equilibrium of MuJoCo too
    eps = 1e-5
    Am = np.column_stack([(f(n.x + e, n.thrust_N) - f(n.x - e, n.thrust_N)) / (2 * eps) for e in np.eye(16) * eps])
    Bm = np.column_stack([(f(n.x, n.thrust_N + e) - f(n.x, n.thrust_N - e)) / (2 * eps) for e in np.eye(4) * eps])
    assert np.abs(Am - Ad).max() < 1e-6 and np.abs(Bm - Bd).max() < 1e-6  # measured 3e-8


def test_linearisation_against_its_own_finite_differences():
    p = make_params("physical")
    n = nominal(p, 1.5, 0.9)
    A, B = linearize_C(p, n, eps=1e-4)
    A2, B2 = linearize_C(p, n, eps=5e-5)
    assert np.abs(A - A2).max() < 1e-5 and np.abs(B - B2).max() < 1e-5


@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_hover_limit(preset):
    p = make_params(preset)
    A, B = linearize_C(p, nominal(p, 0.0, 0.0))
    lm = hover_model(p)
    assert np.abs(A - lm.A).max() < 1e-6 and np.abs(B - lm.B).max() < 1e-6
    A1, _ = linearize_C(p, nominal(p, 1e-4, 1e-3))
    assert np.abs(A1 - lm.A).max() < 2.5e-3  # the Coriolis terms 2 Omega remain


CIRCLE = {"radius_m": 2.0, "omega_radps": 1.0, "altitude_m": 1.0, "start_on_circle": True}


@pytest.mark.parametrize(
    "circle, words, preset",
    [
        ({**CIRCLE, "radius_m": -1.0}, "radius_m must be >= 0", "paper"),
        (
            {**CIRCLE, "omega_radps": {"ramp": {"start": 1.0, "end": 3.0, "t1_s": 2.0}}},
            "no equilibrium within the pendulum limit",
            "physical",
        ),
        ({**CIRCLE, "radius_m": 3.0, "omega_radps": 1.7}, "outside the limits", "paper"),
    ],
)
def test_bad_schedules_are_rejected(circle, words, preset):
    with pytest.raises(ScenarioError, match=words) as e:
        scn = scenario_from_dict(
            {
                "timing": {"duration_s": 3},
                "references": {"circle": circle},
                "model": {"preset": preset},
                "controller": {"type": "adaptive_mpc"},
            }
        )
        build(scn)
    assert "references.circle" in str(e.value)


def test_adaptive_mpc_needs_a_circle():
    with pytest.raises(ScenarioError, match="needs a circle reference"):
        build(scenario_from_dict({"controller": {"type": "adaptive_mpc"}}))


@pytest.fixture(scope="module")
def adaptive():
    return run_paper("fig14_adaptive_circle")


def test_adaptive_mpc_flies_the_ramp(adaptive):
    tr, m = adaptive
    assert m["status"] == "ok" and tr.duration_s == pytest.approx(40.0)
    late = tr.tc_s >= 10.0  # after the initial offset has decayed
    rad = np.sqrt(np.mean(tr.info["radial_error_m"][late] ** 2))
    alt = np.sqrt(np.mean(tr.info["altitude_error_m"][late] ** 2))
    perr = np.abs(tr.info["p_actual_m"] - tr.info["p_nominal_m"])[late].max()
    assert rad < 0.02 and alt < 0.02 and perr < 0.005, (rad, alt, perr)
    # the nominal offset moves inwards as Omega grows, and the pendulum follows it
    assert tr.info["p_nominal_m"][-1] < tr.info["p_nominal_m"][60] - 0.08
    # the relative pitch in C decreases (leans further in) with Omega
    assert tr.info["euler_C"][-1, 1] < tr.info["euler_C"][60, 1] - 0.1


def test_adaptive_beats_the_fixed_linearisation(adaptive):
    _, m_a = adaptive
    _, m_f = run_paper("fig14_nonadaptive_circle")
    assert m_a["controller"]["radial_error_m"]["rms"] < 0.5 * m_f["controller"]["radial_error_m"]["rms"]


def test_recording_shows_the_circle(adaptive, tmp_path):
    from rerun.chunk import RrdReader

    from quadpend.sim.recording import save_recording

    tr, m = adaptive
    p = save_recording(tmp_path / "c.rrd", tr, "", m, {"arm_length_m": 0.17, "pendulum_length_m": 0.565})
    paths = set(RrdReader(str(p)).store().schema().entity_paths())
    for e in [
        "/world/reference",
        "/world/trails/vehicle",
        "/world/trails/tip",
        "/controller/euler_C",
        "/controller/p_nominal_m",
        "/controller/p_actual_m",
    ]:
        assert e in paths, e


@pytest.mark.parametrize("design_grid, expected", [("nearest", 21), ("interpolate", 2)])
def test_precomputed_designs_leave_no_cache_miss_in_the_loop(design_grid, expected):
    scn = scenario_from_dict(
        {
            "timing": {"duration_s": 3},
            "references": {
                "circle": {
                    "radius_m": 1.0,
                    "omega_radps": {"ramp": {"start": 0.5, "end": 0.6, "t1_s": 3.0}},
                    "altitude_m": 1.0,
                    "start_on_circle": True,
                }
            },
            "controller": {
                "type": "adaptive_mpc",
                "precompute": True,
                "design_grid": design_grid,
                "grid_omega_radps": 0.1,
            },
        }
    )
    setup = build(scn)
    n_designs = len(setup.controller.cache)
    tr = run(setup)
    assert tr.status == "ok" and np.all(tr.info["cache_hit"] == 1) and np.all(tr.info["relin_ms"] == 0)
    # 0.1 rad/s at 0.005 rad/s per design (nearest), or the two nodes 0.5 and 0.6 rad/s (interpolate)
    assert n_designs == len(setup.controller.cache) == expected


# ---- actuator band, terminal cost, motor lag, latency ---------------------------------------------
def _circle_scn(
    R=1.0, Om=1.0, dt=0.1, preset="physical", dur=6.0, actuators=None, overrides=None, latency=0, ctrl=None, x0=None
):
    d = {
        "timing": {"duration_s": dur, "ctrl_dt_s": dt, "latency_steps": latency},
        "model": {"preset": preset, "overrides": overrides or {}},
        "x0": x0 if x0 is not None else {"r": 0.03},
        "references": {"circle": {"radius_m": R, "omega_radps": Om, "altitude_m": 1.0, "start_on_circle": True}},
        "controller": {"type": "adaptive_mpc", **(ctrl or {})},
        "recording": {"enabled": False, "rate_hz": 100},
    }
    if actuators:
        d["actuators"] = actuators
    return scenario_from_dict(d)


def test_the_scenario_band_bounds_the_qp_and_nothing_is_clipped_behind_its_back():
    """band_N 0.06 on the physical preset (hardware 0.2-3.8 N): the QP's bounds are the band moved to
    the nominal, the commands stay inside it (and reach it), and the runner never clips them."""
    setup = build(_circle_scn(2.0, 1.0, actuators={"band_N": 0.06}))
    c = setup.controller
    tr = run(setup)
    assert tr.status == "ok", tr.message
    hover = setup.params.hover_thrust_N
    for d in c.cache.values():
        np.testing.assert_allclose(d.lo, hover - 0.06 - d.nom.thrust_N, atol=1e-12)
        np.testing.assert_allclose(d.hi, hover + 0.06 - d.nom.thrust_N, atol=1e-12)
    assert np.array_equal(tr.u_cmd_N, tr.u_applied_N)
    assert np.abs(tr.u_cmd_N).max() <= 0.06 and np.abs(tr.u_cmd_N).max() > 0.06 - 1e-9  # the band was active
    assert np.nansum(tr.info["qp_failed"]) == 0


def test_a_circle_whose_nominal_leaves_the_band_is_refused_at_build(tmp_path):
    from helpers import cli, write_yaml

    # R = 2 m, Omega = 1.6 rad/s needs ~0.17 N above hover per rotor: inside the hardware band, not in +-0.06 N
    with pytest.raises(ScenarioError, match="outside the actuator band") as e:
        build(_circle_scn(2.0, 1.6, actuators={"band_N": 0.06}))
    assert e.value.field == "controller"
    # ... also when only a later part of the schedule leaves it (a ramp), before anything flies
    with pytest.raises(ScenarioError, match="outside the actuator band"):
        build(
            _circle_scn(2.0, {"ramp": {"start": 0.5, "end": 1.6, "t0_s": 1.0, "t1_s": 5.0}}, actuators={"band_N": 0.06})
        )
    path = write_yaml(
        tmp_path,
        {
            "timing": {"duration_s": 2.0},
            "model": {"preset": "physical"},
            "actuators": {"band_N": 0.06},
            "controller": {"type": "adaptive_mpc"},
            "references": {"circle": {"radius_m": 2.0, "omega_radps": 1.6, "start_on_circle": True}},
        },
    )
    r = cli("run", str(path), "--no-record", "--out", str(tmp_path))
    err = r.stderr.strip()
    assert r.returncode == 2 and len(err.splitlines()) == 1 and "controller" in err and "actuator band" in err, err


def test_dare_terminal_cost_per_design_is_the_default():
    import scipy.linalg

    setup = build(_circle_scn(1.0, {"ramp": {"start": 1.0, "end": 1.02, "t1_s": 1.0}}, dur=1.0))
    c = setup.controller
    assert c.terminal == "dare"
    run(setup)
    assert len(c.cache) >= 2
    for d in c.cache.values():  # each design carries the DARE of its own (A, B, Q, R)
        P = scipy.linalg.solve_discrete_are(d.A, d.B, c.Q, c.R)
        np.testing.assert_allclose(d.P, P, rtol=1e-8, atol=1e-8 * np.abs(P).max())
    P20 = build(_circle_scn(1.0, 1.0, ctrl={"terminal_cost": 20.0})).controller.cache
    assert all(np.array_equal(d.P, 20 * np.eye(16)) for d in P20.values())


def test_paper_setting_needs_dare_at_50_hz():
    """P = 20 I with N = 20 is a 0.4 s horizon at 50 Hz: it falls on the Fig 14 circle; the DARE
    terminal cost balances it with the same N (and at 100 Hz)."""
    base = dict(R=2.0, Om=1.0, preset="paper", dur=6.0)
    tr = run(build(_circle_scn(dt=0.02, ctrl={"terminal_cost": 20.0}, **base)))
    assert tr.status == "fell"
    for dt in (0.1, 0.02, 0.01):
        tr = run(build(_circle_scn(dt=dt, **base)))
        assert tr.status == "ok" and np.abs(tr.info["radial_error_m"][-10:]).max() < 0.05, (dt, tr.message)
        assert np.array_equal(tr.u_cmd_N, tr.u_applied_N)  # the +-0.1 N band is respected


def test_motor_lag_model_has_20_states_relative_to_the_nominal_thrusts():
    lag = {"motor_tau_s": 0.05}
    c = build(_circle_scn(1.0, 3.0, dt=0.02, overrides=lag)).controller
    d = next(iter(c.cache.values()))
    assert c.n == 20 and d.A.shape == (20, 20) and d.B.shape == (20, 4)
    assert np.allclose(d.A[16:, 16:], np.exp(-0.02 / 0.05) * np.eye(4)) and np.allclose(d.A[16:, :16], 0)
    assert build(_circle_scn(1.0, 3.0, dt=0.02, overrides=lag, ctrl={"model_motor_lag": False})).controller.n == 16
    # a 50 ms lag at 50 Hz: the lag model balances, the 16-state design does not
    tr = run(build(_circle_scn(1.0, 3.0, dt=0.02, overrides=lag, x0={"r": 0.02})))
    assert tr.status == "ok", tr.message
    tr = run(build(_circle_scn(1.0, 3.0, dt=0.02, overrides=lag, x0={"r": 0.02}, ctrl={"model_motor_lag": False})))
    assert tr.status in LOST, (tr.status, tr.message)


@pytest.mark.parametrize("dt, latency", [(0.1, 1), (0.02, 2)])
def test_latency_is_predicted_through_the_commands_in_flight(dt, latency):
    kw = dict(R=1.0, Om=2.0, dt=dt, latency=latency, x0={"r": 0.02})
    tr = run(build(_circle_scn(**kw)))
    assert tr.status == "ok", tr.message
    assert np.abs(tr.info["radial_error_m"][-5:]).max() < 0.02
    blind = run(build(_circle_scn(**kw, ctrl={"compensate_latency": False})))
    assert blind.status in LOST, (blind.status, blind.message)


def test_nonlinear_latency_predictor_holds_10_hz_with_latency_at_high_rate():
    """Measured limit of the linear prediction: at 10 Hz with one period (100 ms) of latency, Omega =
    4.17 rad/s falls (the per-design linear model mispredicts the large first transients); predicting
    with the nonlinear model (the default) balances it."""
    kw = dict(R=0.5, Om=4.17, dt=0.1, latency=1, x0={"r": 0.02})
    assert run(build(_circle_scn(**kw, ctrl={"latency_predictor": "linear"}))).status == "fell"
    tr = run(build(_circle_scn(**kw)))
    assert tr.status == "ok" and np.abs(tr.info["radial_error_m"]).max() < 0.2, tr.message


# ---- the fast design path (issue: a design in ~1 ms instead of ~24 ms) ---------------------------------
# Tolerances, measured on these designs: nominal 2e-14 (thrust, N), A and B 1e-8 (the round-off of the
# nested central differences, the same for the scalar path at another evaluation order), relative K and
# P 3e-8, first inputs 2e-8 N; the bounds below leave 10-50x.
TOL_NOMINAL, TOL_AB, TOL_KP_REL, TOL_U = 1e-11, 2e-7, 1e-6, 1e-6


def _fast_and_reference(c, R, Om):
    from quadpend.controllers.models.circle import nominal_and_linearization

    fast = c._fast_design(*nominal_and_linearization(c.params, R, Om, 0.0, c.max_angle))  # what design() builds
    return fast, c.reference_design(R, Om)


@pytest.mark.parametrize(
    "preset, terminal, lag, dt",
    [("paper", 20.0, False, 0.1), ("paper", "dare", False, 0.02), ("physical", "dare", True, 0.02)],
)
def test_fast_designs_equal_the_from_scratch_design(preset, terminal, lag, dt):
    """At grid points, and off the grid (the fast path built at exactly (R, Omega)), the fast design
    equals the original construction: nominal, A, B, K, P, bounds, and the QP's first input on random
    states, some of them far enough out for the band to be active."""
    setup = build(
        _circle_scn(
            2.0,
            1.0,
            dt=dt,
            preset=preset,
            dur=dt * 2,
            overrides={"motor_tau_s": 0.015} if lag else None,
            ctrl={"terminal_cost": terminal},
        )
    )
    c = setup.controller
    rng = np.random.default_rng(0)
    for R, Om in [(2.0, 1.0), (2.0, 0.5037), (0.73, 1.21), (0.1, 3.9) if preset == "physical" else (0.1, 2.0)]:
        f, r = _fast_and_reference(c, R, Om)
        assert np.abs(f.nom.thrust_N - r.nom.thrust_N).max() <= TOL_NOMINAL
        assert np.abs(f.nom.x - r.nom.x).max() <= TOL_NOMINAL
        assert np.abs(f.A - r.A).max() <= TOL_AB and np.abs(f.B - r.B).max() <= TOL_AB
        assert np.abs(f.K - r.K).max() <= TOL_KP_REL * np.abs(r.K).max()
        assert np.abs(f.P - r.P).max() <= TOL_KP_REL * np.abs(r.P).max()
        assert np.abs(f.lo - r.lo).max() <= TOL_NOMINAL and np.abs(f.hi - r.hi).max() <= TOL_NOMINAL
        X = rng.normal(size=(40, c.n)) * np.linspace(0.01, 0.3, 40)[:, None]
        sols = [(f.qp.solve(x), r.qp.solve(x)) for x in X]
        assert max(np.abs(a.u0 - b.u0).max() for a, b in sols) <= TOL_U
        assert sum(not b.interior for _, b in sols) >= 5  # the band is active on some of them


def test_condensing_builds_the_same_qp_as_prediction_qp():
    """CircleQP has every attribute PredictionQP sets (a new one there shows up here), equal to round-off;
    its solves, states and residuals agree."""
    from quadpend.controllers.qp.condensed import PredictionQP

    c = build(_circle_scn(2.0, 1.0, preset="paper", dur=0.2)).controller
    d = next(iter(c.cache.values()))
    ref = PredictionQP(d.A, d.B, c.Q, c.R, d.P, c.N, d.K, d.lo, d.hi, solver=c.solver)
    assert all(hasattr(d.qp, k) for k in vars(ref))  # G and _Z are rebuilt on demand (properties)
    for k, v in vars(ref).items():
        w = getattr(d.qp, k)
        if isinstance(v, np.ndarray):
            scale = max(1.0, np.abs(v[np.isfinite(v)]).max(initial=0.0))
            np.testing.assert_allclose(w, v, rtol=0, atol=1e-9 * scale, err_msg=k)
        elif v is None or isinstance(v, (int, float, str, bool, dict, tuple)):
            assert w == v, k
    rng = np.random.default_rng(5)
    for x in rng.normal(size=(10, c.n)) * 0.1:
        a, b = ref.solve(x), d.qp.solve(x)
        assert np.abs(a.u0 - b.u0).max() <= TOL_U
        np.testing.assert_allclose(d.qp.states(b.z, x), ref.states(a.z, x), rtol=0, atol=1e-6)
        assert d.qp.residuals(b.z, x) <= 1e-9


def test_dare_by_doubling_matches_scipy():
    import scipy.linalg

    from quadpend.controllers.adaptive_mpc import dare_doubling
    from quadpend.controllers.design.context import pad_states

    p = make_params("physical")
    for dt, (R, Om) in [(0.1, (2.0, 1.0)), (0.01, (0.0, 0.0)), (0.01, (0.5, 3.8))]:
        A, B = zoh(*linearize_C(p, nominal(p, R, Om)), dt)
        for Q, Rw in [(15 * np.eye(16), 0.8 * np.eye(4)), (10 * np.eye(16), 0.1 * np.eye(4))]:
            P = dare_doubling(A, B, Q, Rw)
            Ps = scipy.linalg.solve_discrete_are(A, B, Q, Rw)
            assert np.abs(P - Ps).max() <= 1e-10 * np.abs(Ps).max()
    # the padded (singular) weight of the motor-lag model
    from quadpend.controllers.models.actuation import with_motor_lag

    lag = with_motor_lag(hover_model(p), 0.015)
    A, B = zoh(lag.A, lag.B, 0.02)
    Q = pad_states(15 * np.eye(16), 20)
    Ps = scipy.linalg.solve_discrete_are(A, B, Q, 0.8 * np.eye(4))
    assert np.abs(dare_doubling(A, B, Q, 0.8 * np.eye(4)) - Ps).max() <= 1e-10 * np.abs(Ps).max()


def test_batched_frame_maps_and_dynamics_equal_the_scalar_ones():
    import quadpend.controllers.models.nonlinear as nlm
    from quadpend.controllers.models import circle

    rng = np.random.default_rng(3)
    X = rng.normal(size=(25, 16)) * 0.3
    X[:, STATES.indices(["r", "s"])] *= 0.3  # the pendulum stays on its sphere (|offset| < L)
    for preset in ("paper", "physical"):
        p = make_params(preset)
        T = p.hover_thrust_N + rng.normal(size=(25, 4)) * 0.1
        W, Cx = circle.world_to_C_batch(X, 0.7, 1.3), circle.C_to_world_batch(X, 0.7, 1.3)
        F, FC = circle.world_derivative_batch(p, X, T), circle.derivative_C_batch(p, X, T, 1.3)
        for i, x in enumerate(X):
            np.testing.assert_allclose(W[i], world_to_C(x, 0.7, 1.3), rtol=0, atol=1e-14)
            np.testing.assert_allclose(Cx[i], C_to_world(x, 0.7, 1.3), rtol=0, atol=1e-14)
            np.testing.assert_allclose(F[i], nlm.derivative(p, x, T[i]), rtol=0, atol=1e-12)
            np.testing.assert_allclose(FC[i], derivative_C(p, x, T[i], 1.3), rtol=0, atol=1e-9)  # h = 1e-5 differences


@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_newton_nominal_equals_hybr(preset):
    p = make_params(preset)
    for R, Om in [(2.0, 0.5), (2.0, 1.2), (0.1, 4.17), (0.0, 0.0), (1e-4, 1e-3)]:
        a, b = nominal(p, R, Om, 1.0, method="hybr"), nominal(p, R, Om, 1.0, method="newton")
        assert np.abs(a.x - b.x).max() <= 1e-12 and np.abs(a.thrust_N - b.thrust_N).max() <= 1e-12
        assert b.residual <= 1e-9


def test_episode_commands_match_the_from_scratch_designs():
    """A compressed Fig 14 ramp (a new design almost every step): every command of the fast path is
    within 1e-6 N of the original construction's (measured 1.3e-8 N on the full 40 s Fig 14 run)."""
    d = {
        "model": {"preset": "paper"},
        "timing": {"duration_s": 3.0},
        "x0": {"r": 0.03},
        "references": {
            "circle": {
                "radius_m": 2.0,
                "omega_radps": {"ramp": {"start": 0.5, "end": 0.62, "t0_s": 0.5, "t1_s": 2.5}},
                "altitude_m": 1.0,
                "start_on_circle": True,
            }
        },
        "controller": {
            "type": "adaptive_mpc",
            "horizon": 20,
            "Q": 15.0,
            "R": 0.8,
            "terminal_cost": 20.0,
            "design_grid": "nearest",
        },
        "recording": {"enabled": False},
    }
    runs = []
    for path in ("fast", "reference"):
        setup = build(scenario_from_dict(d))
        setup.controller.design_path = path
        setup.controller.cache.clear()
        runs.append(run(setup))
    fast, ref = runs
    assert fast.status == ref.status == "ok"
    assert np.sum(fast.info["cache_hit"] == 0) >= 20
    assert np.abs(fast.u_cmd_N - ref.u_cmd_N).max() <= TOL_U


@settings(max_examples=300, deadline=None)
@given(t=st.floats(-10.0, 60.0), kind=st.sampled_from(["constant", "ramp", "steps"]))
def test_a_schedule_at_one_instant_equals_the_array_evaluation(t, kind):
    """The scalar path (the reference evaluates three schedules every control step) gives the same bits
    as the array path, on and off the ramp and the step times."""
    from quadpend.core import schedule as S

    sch = {
        "constant": 1.5,
        "ramp": S.RampSchedule(ramp=S.Ramp(start=0.5, end=1.2, t0_s=5.0, t1_s=35.0)),
        "steps": S.StepsSchedule(steps=[(0.0, 1.0), (2.0, 3.0), (5.5, -1.0)]),
    }[kind]
    for ti in (t, 5.0, 35.0, 2.0, 5.5):
        got = S.evaluate(sch, ti)
        assert type(got) is float and got == float(S.evaluate(sch, np.array([ti]))[0])
