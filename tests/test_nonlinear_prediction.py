"""The nonlinear one-period prediction the output MPC's filter and both MPCs' latency compensation use
(controllers/nonlinear_model.advance, controllers/propagation): the fast scalar dynamics equal the
reference ones, the integration converges and holds hover, the motor lag ends where the discrete
models put it, and in the yaw frame the nonlinear step agrees with the hover model to first order at
any heading (frames, signs and the wind force included) while it keeps what the hover model lacks."""

from __future__ import annotations

import math

import numpy as np
import pytest

import quadpend.controllers.models.nonlinear as nlm
from quadpend.controllers.estimation.propagation import LinearPropagator, NonlinearPropagator
from quadpend.controllers.models.disturbance import AugmentedModel, disturbance_input, disturbance_output, output_matrix
from quadpend.controllers.models.frames import ALPHA
from quadpend.core.layout import STATES
from quadpend.core.params import make_params
from quadpend.sim.scenario import scenario_from_dict

S = STATES.index
MOCAP = ("r", "s", "x", "y", "z", "alpha", "beta", "gamma", "betadot", "gammadot")


def _random_states(rng, k=60):
    X = rng.normal(size=(k, 16)) * 0.4
    X[:, STATES.indices(["r", "s"])] *= 0.3  # on the pendulum's sphere (|offset| < L)
    X[:, S("alpha")] = rng.uniform(-math.pi, math.pi, k)
    return X


@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_scalar_dynamics_equal_the_reference(preset):
    p = make_params(preset, pendulum_mass_kg=0.03)
    rng = np.random.default_rng(7)
    for x in _random_states(rng):
        T = p.hover_thrust_N + rng.normal(size=4) * 0.3
        F = rng.normal(size=3) * 0.2
        for force in (None, F):
            ref = nlm.derivative(p, x, T, force)
            np.testing.assert_allclose(
                nlm.derivative_point(p, x, T, force), ref, rtol=0, atol=1e-13 * max(1.0, np.abs(ref).max())
            )


def test_advance_holds_hover_and_converges():
    p = make_params("physical")
    x = np.zeros(16)
    x[S("alpha")] = 0.7
    held, _ = nlm.advance(p, x, None, np.zeros(4), 0.1)
    assert np.abs(held - x).max() < 1e-12  # hover is an equilibrium at any heading
    rng = np.random.default_rng(3)
    x = _random_states(rng, 1)[0] * 0.5
    u = rng.normal(size=4) * 0.2
    fine = x
    for _ in range(20):  # 5 ms substeps against the default 10 ms
        fine, _ = nlm.advance(p, fine, None, u, 0.005)
    coarse, _ = nlm.advance(p, x, None, u, 0.1)
    assert np.abs(coarse - fine).max() < 1e-5


def test_motor_lag_ends_where_the_discrete_models_put_it():
    """The lag is integrated exactly: after a period f = a f0 + (1 - a) u with a = exp(-dt / tau), the
    ZOH of CommandPipeline and of the lag model (not RK4's approximation of it)."""
    p = make_params("physical", motor_tau_s=0.015)
    f0, u = np.array([0.2, -0.1, 0.05, 0.0]), np.array([-0.3, 0.1, 0.2, 0.4])
    for dt in (0.1, 0.02, 0.01):
        _, f = nlm.advance(p, np.zeros(16), f0, u, dt)
        a = math.exp(-dt / 0.015)
        np.testing.assert_allclose(f, a * f0 + (1 - a) * u, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="motor_tau_s"):
        nlm.advance(make_params("physical"), np.zeros(16), f0, u, 0.1)


def _models(preset, dt, lag, channels=MOCAP):
    from quadpend.controllers.design.context import DesignContext

    p = make_params(preset, motor_tau_s=0.015 if lag else 0.0)
    ctx = DesignContext(p, dt, np.full(4, -1.0), np.full(4, 1.0), channels)
    model = ctx.discrete_model(True, lag)
    Bd = disturbance_input(p, model, "wind_force")
    aug = AugmentedModel(
        model.A, model.B, Bd, output_matrix(channels, model.n), disturbance_output(channels, "wind_force"), channels
    )
    return p, aug


@pytest.mark.parametrize("lag", [False, True], ids=["no-lag", "lag"])
@pytest.mark.parametrize("preset, dt", [("physical", 0.1), ("paper", 0.02)])
def test_in_the_yaw_frame_the_nonlinear_step_is_the_hover_model_to_first_order(preset, dt, lag):
    """Small deviations at headings all round, with a wind-force estimate: the nonlinear step (world
    frame and back) and the hover model's step agree to second order, in the frame of the new heading
    -- a wrong sign or frame anywhere (the pairs, s = -dy, the force's rotation) would be first order."""
    p, aug = _models(preset, dt, lag)
    lin, nl = LinearPropagator(aug), NonlinearPropagator(aug, p, dt, wind_force=True)
    rng = np.random.default_rng(11)
    n = aug.A.shape[0]
    for psi in (0.0, 1.0, -2.5, 3.1):
        for eps in (1e-3, 1e-4):
            xa = rng.normal(size=n + 2) * eps
            xa[n:] *= 10  # a wind force of ~10 eps N
            xa[ALPHA] += psi
            u = rng.normal(size=4) * eps
            (a, pa), (b, pb) = lin.step(xa, psi, u), nl.step(xa, psi, u)
            ratio = np.abs(a - b).max() / np.abs(a - xa).max()  # measured: <= 1.9 eps + 2e-4
            assert ratio < 5 * eps + 5e-4 and abs(pa - pb) < 5 * eps**2, (psi, eps, ratio)


def test_the_hover_model_loses_the_yaw_and_climb_rates_of_a_double_tilt():
    """The root cause of the output MPC's fall (controllers/estimation/propagation.py): rolled by 0.3 rad and
    pitched by a pure pitch torque from rest for one 0.1 s period, the Euler yaw rate grows to
    sin(gamma) omega_y / cos(beta) ~ 0.3 rad/s without any yaw torque, and the tilted thrust sinks the
    vehicle (the lift lost is (1 - cos gamma) g ~ 0.44 m/s^2); the yaw-0 hover model predicts neither."""
    p, aug = _models("physical", 0.1, False)
    lin, nl = LinearPropagator(aug), NonlinearPropagator(aug, p, 0.1, wind_force=True)
    xa = np.zeros(18)
    xa[S("gamma")] = 0.3
    u = np.array([-0.1, 0.1, 0.0, 0.0])  # u2 - u1: pitch torque; no yaw torque, no extra thrust
    (a, _), (b, _) = lin.step(xa, 0.0, u), nl.step(xa, 0.0, u)
    assert a[S("alphadot")] == 0.0 and a[S("zdot")] == 0.0 and a[S("betadot")] > 1.0
    assert b[S("alphadot")] > 0.25 and b[S("zdot")] < -0.03
    assert b[S("betadot")] == pytest.approx(a[S("betadot")], rel=0.1)


def test_the_pendulum_beyond_its_length_falls_back_to_the_hover_model():
    p, aug = _models("physical", 0.1, False)
    lin, nl = LinearPropagator(aug), NonlinearPropagator(aug, p, 0.1, wind_force=True)
    xa = np.zeros(18)
    xa[S("r")] = 0.7  # beyond L = 0.565 m: the nonlinear model has no such state
    a, b = lin.step(xa, 0.4, np.zeros(4)), nl.step(xa, 0.4, np.zeros(4))
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_the_output_mpc_refuses_a_nonlinear_model_with_a_pivot_offset():
    """The nonlinear model puts the pivot at the centre of mass: with a pivot offset in the
    controllers' model the default is the hover model, and asking for the nonlinear one is refused."""
    from quadpend.apps import envelope as E
    from quadpend.pipeline import build
    from quadpend.sim.scenario import ScenarioError

    d = E.output_mpc_case("physical", 10, 0, 0.0, 0, duration_s=1.0)
    d["model"]["overrides"] = {"pivot_offset_m": 0.05}
    c = build(scenario_from_dict(d)).controller
    assert type(c.estimator.propagator) is LinearPropagator
    d["controller"]["prediction_model"] = "nonlinear"
    with pytest.raises(ScenarioError, match="pivot"):
        build(scenario_from_dict(d))
    d.pop("model")
    assert type(build(scenario_from_dict(d)).controller.estimator.propagator) is NonlinearPropagator
