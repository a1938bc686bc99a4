"""The nonlinear one-period prediction (controllers/nonlinear_model.advance) the adaptive MPC's latency
compensation uses: the fast scalar dynamics equal the reference ones, the integration converges and
holds hover, and the motor lag ends where the discrete models put it."""

from __future__ import annotations

import math

import numpy as np
import pytest

import quadpend.controllers.nonlinear_model as nlm
from quadpend.core.layout import STATES
from quadpend.core.params import make_params

S = STATES.index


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
            np.testing.assert_allclose(nlm.derivative_point(p, x, T, force), ref, rtol=0,
                                       atol=1e-13 * max(1.0, np.abs(ref).max()))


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
