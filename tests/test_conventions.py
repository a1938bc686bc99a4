"""Frame and design conventions checked against what the test writes out itself, never through the
code under test: the yaw-frame rotation of every planar pair (the pendulum's (r, -s) included), the
wrapped yaw error, the terminal weight of ``cost_design``, and the unconstrained MPC equal to the
LQR through the real controller factory."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

import quadpend
from helpers import world_to_yaw_by_hand
from quadpend.controllers import registry
from quadpend.controllers.design.context import cost_design
from quadpend.controllers.models.frames import rotate_pairs, yaw_error
from quadpend.controllers.models.linear import discretize, hover_model
from quadpend.core.interface import Measurement, ReferenceSample
from quadpend.core.layout import STATES
from quadpend.core.params import make_params

finite = st.floats(-5, 5, allow_nan=False)
heading = st.floats(-3 * math.pi, 3 * math.pi, allow_nan=False)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(vals=st.lists(finite, min_size=16, max_size=16), psi=heading)
def test_every_planar_pair_turns_as_the_hand_rotation(vals, psi):
    x = dict(zip(STATES.names, vals, strict=True))
    want = world_to_yaw_by_hand(x, psi)
    got = rotate_pairs(STATES.vector(x), psi)
    for name in STATES.names:
        assert got[STATES.index(name)] == pytest.approx(want[name], abs=1e-12), name


def test_the_pendulum_pair_turns_the_other_way_from_a_position():
    """At heading +90 deg a world offset along +x is, in the yaw frame, along -y for a position but
    along +s for the pendulum (whose s axis points along -y): the sign planted wrong fails here."""
    x = STATES.vector({"x": 1.0, "r": 1.0})
    e = rotate_pairs(x, math.pi / 2)
    assert e[STATES.index("x")] == pytest.approx(0, abs=1e-15)
    assert e[STATES.index("y")] == pytest.approx(-1)
    assert e[STATES.index("r")] == pytest.approx(0, abs=1e-15)
    assert e[STATES.index("s")] == pytest.approx(1)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(
    a=st.lists(finite, min_size=16, max_size=16),
    b=st.lists(finite, min_size=16, max_size=16),
    psi=heading,
    psi_ref=heading,
)
def test_yaw_error_is_the_world_error_turned_into_the_current_heading(a, b, psi, psi_ref):
    xa = dict(zip(STATES.names, a, strict=True)) | {"alpha": psi}
    xb = dict(zip(STATES.names, b, strict=True)) | {"alpha": psi_ref}
    diff = {n: xa[n] - xb[n] for n in STATES.names}
    want = world_to_yaw_by_hand(diff, psi)
    # the heading error wrapped to (-pi, pi], written out
    d = (psi - psi_ref) % (2 * math.pi)
    want["alpha"] = d - 2 * math.pi if d > math.pi else d
    got = yaw_error(STATES.vector(xa), STATES.vector(xb))
    for name in STATES.names:
        assert got[STATES.index(name)] == pytest.approx(want[name], abs=1e-9), name
    assert -math.pi < got[STATES.index("alpha")] <= math.pi + 1e-12


def test_a_yaw_error_across_pi_takes_the_short_way_and_is_limited():
    x = STATES.vector({"alpha": 3.0})
    r = STATES.vector({"alpha": -3.0})
    e = yaw_error(x, r)[STATES.index("alpha")]
    assert e == pytest.approx(6.0 - 2 * math.pi)  # -0.283 rad, not +6
    assert yaw_error(STATES.vector({"alpha": 1.2}), STATES.vector({}), 0.5)[STATES.index("alpha")] == 0.5


@pytest.fixture(scope="module")
def model():
    return discretize(hover_model(make_params("paper")), 0.1)


def _cfg(**kw):
    return registry.validate({"type": "mpc", **kw})


def test_cost_design_dare_terminal_weight_is_scipys_riccati_solution(model):
    Q, R = 10 * np.eye(16), 0.1 * np.eye(4)
    P = scipy.linalg.solve_discrete_are(model.A, model.B, Q, R)
    Qd, Rd, gain, Pd = cost_design(_cfg(), model)
    assert np.array_equal(Qd, Q) and np.array_equal(Rd, R)
    assert np.abs(Pd - P).max() <= 1e-9 * np.abs(P).max()
    K = np.linalg.solve(R + model.B.T @ P @ model.B, model.B.T @ P @ model.A)
    assert np.abs(gain.K - K).max() <= 1e-9 * np.abs(K).max()


@pytest.mark.parametrize("p", [0.5, 3.0, 250.0])
def test_cost_design_number_terminal_weight_is_p_times_identity(model, p):
    *_, P = cost_design(_cfg(terminal_cost=p), model)
    assert np.array_equal(P, p * np.eye(16))


@pytest.mark.parametrize("scale", [0.25, 1.0, 4.0])
def test_cost_design_terminal_weight_scales_with_terminal_scale(model, scale):
    *_, P1 = cost_design(_cfg(), model)
    *_, Ps = cost_design(_cfg(terminal_scale=scale), model)
    assert np.array_equal(Ps, scale * P1)
    *_, Pn = cost_design(_cfg(terminal_cost=2.0, terminal_scale=scale), model)
    assert np.array_equal(Pn, scale * 2.0 * np.eye(16))


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_unconstrained_mpc_through_the_factory_is_the_lqr(solver):
    """Built by quadpend.make_controller as a run would build them, with no constraint active the
    MPC (DARE terminal weight) returns the LQR's command."""
    scn = "lqr_hover"
    lqr = quadpend.make_controller({"type": "lqr"}, scn)
    mpc = quadpend.make_controller({"type": "mpc", "solver": solver, "horizon": 10}, scn)
    rng = np.random.default_rng(5)
    ref = ReferenceSample(0.0, STATES.vector({}))
    for c in (lqr, mpc):
        c.reset()
    for k in range(10):
        x = rng.uniform(-1, 1, 16) * 1e-3
        m = Measurement(0.1 * k, STATES.names, x, np.ones(16, bool))
        ul, um = lqr.step(m, ref).u_N, mpc.step(m, ref).u_N
        assert np.abs(ul).max() > 1e-5  # the state is big enough to ask for a command
        assert np.abs(um - ul).max() <= 1e-6, (k, um - ul)
