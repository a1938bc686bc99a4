"""Circle nominal, frame-C deviation model and the adaptive MPC (issue 6)."""

import numpy as np
import pytest

from helpers import run_paper

from controllers.circle import (C_to_world, linearize_C, nominal, pendulum_offset_exact,
                                pendulum_offset_one_step, world_to_C, zoh, derivative_C)
from controllers.linear_model import hover_model
from sim.layout import STATES
from sim.linearize import MujocoDerivative
from sim.params import make_params
from sim.runner import build, run
from sim.scenario import ScenarioError, scenario_from_dict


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


@pytest.mark.parametrize("circle, words, preset", [
    ({**CIRCLE, "radius_m": -1.0}, "radius_m must be >= 0", "paper"),
    ({**CIRCLE, "omega_radps": {"ramp": {"start": 1.0, "end": 3.0, "t1_s": 2.0}}}, "no equilibrium within the pendulum limit", "physical"),
    ({**CIRCLE, "radius_m": 3.0, "omega_radps": 1.7}, "outside the limits", "paper"),
])
def test_bad_schedules_are_rejected(circle, words, preset):
    with pytest.raises(ScenarioError, match=words) as e:
        scn = scenario_from_dict({"timing": {"duration_s": 3}, "references": {"circle": circle},
                                  "model": {"preset": preset}, "controller": {"type": "adaptive_mpc"}})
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
    from sim.recording import save_recording
    tr, m = adaptive
    p = save_recording(tmp_path / "c.rrd", tr, "", m, {"arm_length_m": 0.17, "pendulum_length_m": 0.565})
    paths = set(RrdReader(str(p)).store().schema().entity_paths())
    for e in ["/world/reference", "/world/trails/vehicle", "/world/trails/tip", "/controller/euler_C",
              "/controller/p_nominal_m", "/controller/p_actual_m"]:
        assert e in paths, e


def test_precomputed_designs_leave_no_cache_miss_in_the_loop():
    scn = scenario_from_dict({"timing": {"duration_s": 3},
                              "references": {"circle": {"radius_m": 1.0, "omega_radps": {"ramp": {"start": 0.5, "end": 0.6, "t1_s": 3.0}},
                                                        "altitude_m": 1.0, "start_on_circle": True}},
                              "controller": {"type": "adaptive_mpc", "precompute": True}})
    setup = build(scn)
    n_designs = len(setup.controller.cache)
    tr = run(setup)
    assert tr.status == "ok" and np.all(tr.info["cache_hit"] == 1) and np.all(tr.info["relin_ms"] == 0)
    assert n_designs == len(setup.controller.cache) >= 15  # 0.1 rad/s at 0.005 rad/s per design
