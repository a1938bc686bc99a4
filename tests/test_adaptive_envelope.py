"""The adaptive MPC's flight envelope on the MuJoCo plant: control rates 10 / 50 / 100 Hz (physics 2 ms),
the physical preset (hardware band 0.2-3.8 N per rotor), radii 0.1-2 m, rates up to the pendulum's
natural rate sqrt(g/L) = 4.17 rad/s where an equilibrium exists, with and without a 15 ms motor lag
and one control period of latency; and the paper preset (+-0.1 N) on the Fig 14 circle.

Every run starts on the nominal circle with the pendulum pushed 2 cm outwards (6 s; 10 s at 10 Hz,
whose transients with latency are slower). A circle without an equilibrium inside the limits is
refused at build, never flown. Every run starts with the latency queue and the motors at the nominal
thrusts (what a vehicle already flying the circle holds). Every run uses the default configuration (its
``latency_predictor`` is the nonlinear model). Measured limits: with a 100 ms latency (10 Hz, one
period) and the 15 ms lag, the linear prediction through the command in flight falls from Omega = 3.6 /
3.3 / 2.8 / 2.6 / 2.3 rad/s at R = 0.1 / 0.2 / 0.5 / 1 / 2 m (pinned in ``tests/test_adaptive.py`` and
below); and a circle within ~1 deg of the 50 deg termination (R = 2 m,
Omega = 2.7 rad/s: the nominal lean is 49.4 deg) falls from the 2 cm push at every rate, so the
samples keep the nominal lean <= 47.5 deg; with 100 ms latency and the motor lag (10 Hz) the envelope
ends at Omega = 4.0 rad/s (R <= 1 m) and 2.3 rad/s (R = 2 m).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from quadpend.controllers.models.circle import CircleError, nominal
from quadpend.core.params import make_params
from quadpend.pipeline import build, run
from quadpend.sim.scenario import ScenarioError, load_scenario, scenario_from_dict

RATES = {10: 0.1, 50: 0.02, 100: 0.01}
TAU = 0.015
PHYSICAL = make_params("physical")


def _scenario(hz, R, Om, lag=False, latency=0, preset="physical", actuators=None, controller=None):
    ctrl = {"type": "adaptive_mpc", **(controller or {})}
    dur = 10.0 if hz == 10 else 6.0
    d = {
        "timing": {"duration_s": dur, "ctrl_dt_s": RATES[hz], "latency_steps": latency},
        "model": {"preset": preset, "overrides": {"motor_tau_s": TAU} if lag else {}},
        "x0": {"r": 0.02},
        "references": {"circle": {"radius_m": R, "omega_radps": Om, "altitude_m": 1.0, "start_on_circle": True}},
        "controller": ctrl,
        "recording": {"enabled": False, "rate_hz": 100},
    }
    if actuators:
        d["actuators"] = actuators
    return scenario_from_dict(d)


def _check_balanced(tr, what):
    """Status ok, radial and altitude errors bounded over the run and settling in its last second
    (measured maxima over the grid: 0.27 m radial, 0.28 m altitude, at 10 Hz with latency)."""
    assert tr.status == "ok", (what, tr.message)
    rad, alt = np.abs(tr.info["radial_error_m"]), np.abs(tr.info["altitude_error_m"])
    assert rad.max() < 0.35 and alt.max() < 0.35, (what, rad.max(), alt.max())
    last = tr.tc_s >= tr.tc_s[-1] - 1.0
    assert rad[last].max() < 0.1 and alt[last].max() < 0.1, (what, rad[last].max(), alt[last].max())
    if not tr.u_cmd_N.size or np.isnan(tr.u_cmd_N).any():
        return
    lo, hi = tr.u_lower_N, tr.u_upper_N
    assert np.all(tr.u_cmd_N >= lo) and np.all(tr.u_cmd_N <= hi), what  # never clipped by the runner


# the edges of the envelope: the smallest and largest radius at the natural rate, the largest radius at
# (almost) the largest lean that still balances, a slow large circle and a middle one
EDGES = [(0.1, 4.17), (1.0, 4.17), (2.0, 2.6), (2.0, 0.5), (0.5, 3.0)]


@pytest.mark.parametrize("lag, latency", [(False, 0), (True, 1)], ids=["ideal", "lag+latency"])
@pytest.mark.parametrize("R, Om", EDGES, ids=[f"R{R}-Om{Om}" for R, Om in EDGES])
@pytest.mark.parametrize("hz", sorted(RATES), ids=[f"{hz}Hz" for hz in sorted(RATES)])
def test_envelope_edges_balance(hz, R, Om, lag, latency):
    if hz == 10 and latency:
        R, Om = LATENT_10HZ_EDGES.get((R, Om), (R, Om))
    tr = run(build(_scenario(hz, R, Om, lag, latency)))
    _check_balanced(tr, (hz, R, Om, lag, latency))


# The issue's grid, the default configuration: 10 Hz, 15 ms lag, one period (100 ms) of latency, the 2 cm
# push. With the linear latency prediction (the former default) R = 0.5 m fell at every Omega here and
# R = 0.2 m diverged at 3.5 and 4 rad/s (measured peak radial / altitude error with the nonlinear one:
# <= 0.18 / 0.22 m).
ISSUE_GRID = [(R, Om) for R in (0.2, 0.5) for Om in (3.0, 3.5, 4.0)]


@pytest.mark.parametrize("R, Om", ISSUE_GRID, ids=[f"R{R}-Om{Om}" for R, Om in ISSUE_GRID])
def test_the_default_balances_10hz_with_lag_and_latency(R, Om):
    tr = run(build(_scenario(10, R, Om, lag=True, latency=1)))
    _check_balanced(tr, (10, R, Om, "default"))


@pytest.mark.parametrize("R, Om", [(0.5, 3.0), (0.2, 3.5)])
def test_the_linear_latency_prediction_falls_there(R, Om):
    """The control case (what the issue measured): the same runs with the linear prediction fall."""
    tr = run(build(_scenario(10, R, Om, lag=True, latency=1, controller={"latency_predictor": "linear"})))
    assert tr.status in ("fell", "diverged"), tr.status


# With 100 ms of latency (10 Hz, one period) and the motor lag the 2 cm push is recovered up to
# Omega = 4.0 rad/s at R = 0.1 and 1 m and up to 2.3 rad/s at R = 2 m (measured with the queue and the
# motors starting at the nominal thrusts); at 4.17 and 2.6 rad/s only a 1 cm push is.
LATENT_10HZ_EDGES = {(0.1, 4.17): (0.1, 4.0), (1.0, 4.17): (1.0, 4.0), (2.0, 2.6): (2.0, 2.3)}


@pytest.mark.parametrize("R, Om", sorted(LATENT_10HZ_EDGES))
def test_at_the_latent_10hz_edge_the_basin_shrinks(R, Om):
    """At the 50/100 Hz edges, 10 Hz with 100 ms latency and 15 ms lag still balances on the circle
    (from a 1 cm push of the pendulum) but no longer recovers from the 2 cm push: the limit is the
    region of attraction, not the circle."""
    scn = _scenario(10, R, Om, True, 1)
    tr = run(build(scn.model_copy(update={"x0": {"r": 0.01}})))
    _check_balanced(tr, (10, R, Om, True, 1, "1 cm"))
    tr = run(build(scn))
    assert tr.status in ("fell", "diverged"), tr.status


def _lean_deg(R, Om):
    try:
        n = nominal(PHYSICAL, R, Om)
    except CircleError:
        return math.inf
    return math.degrees(math.asin(abs(n.p0_m) / PHYSICAL.pendulum_length_m))


@settings(max_examples=16, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(
    hz=st.sampled_from(sorted(RATES)),
    R=st.floats(0.1, 2.0),
    Om=st.floats(0.0, 4.17),
    lag=st.booleans(),
    latency=st.sampled_from([0, 1]),
)
def test_sampled_circles_inside_the_envelope_balance(hz, R, Om, lag, latency):
    assume(_lean_deg(R, Om) <= 47.5)  # margin to the 50 deg termination (the 2 cm push)
    if hz == 10 and latency:  # the latent 10 Hz envelope (see LATENT_10HZ_EDGES)
        assume(Om <= 4.0 and (R <= 1.0 or Om <= 2.3))
    tr = run(build(_scenario(hz, R, Om, lag, latency)))
    _check_balanced(tr, (hz, R, Om, lag, latency))


@pytest.mark.parametrize(
    "R, Om, actuators, field, words",
    [
        (2.0, 3.0, None, "references.circle", "no equilibrium within the pendulum limit"),  # leans 55 deg
        (2.0, 4.17, None, "references.circle", "no equilibrium within the pendulum limit"),  # leans 69 deg
        (1.0, 4.17, {"band_N": 0.5}, "controller", "outside the actuator band"),  # needs +1.3 N per rotor
        (1.0, 4.17, {"upper_N": 1.0}, "controller", "outside the actuator band"),
    ],
)
def test_circles_outside_the_envelope_are_refused_at_build(R, Om, actuators, field, words):
    with pytest.raises(ScenarioError, match=words) as e:
        build(_scenario(50, R, Om, actuators=actuators))
    assert e.value.field == field


@pytest.mark.parametrize("hz", [10, 50])
def test_paper_preset_flies_the_fig14_ramp(hz):
    """The paper's +-0.1 N band on the Fig 14 scenario (R = 2 m, 1 m altitude, 3 cm push, Omega ramps
    0.5 -> 1.2 rad/s over 5-35 s) with the default DARE terminal cost, at 10 and 50 Hz (measured late
    RMS radial error 5.6 / 4.7 mm)."""
    from quadpend.core.paths import scenarios_dir

    d = load_scenario(scenarios_dir() / "paper/fig14_adaptive_circle.yaml").model_dump(mode="json")
    d["timing"]["ctrl_dt_s"] = RATES[hz]
    d["controller"]["terminal_cost"] = "dare"
    d["controller"]["quantum_omega_radps"] = 0.02  # 36 designs on the ramp instead of 141: a short test
    d["expect"] = {}
    tr = run(build(scenario_from_dict(d)))
    assert tr.status == "ok", tr.message
    late = tr.tc_s >= 10.0
    assert np.sqrt(np.mean(tr.info["radial_error_m"][late] ** 2)) < 0.02
    assert np.sqrt(np.mean(tr.info["altitude_error_m"][late] ** 2)) < 0.02
    assert np.array_equal(tr.u_cmd_N, tr.u_applied_N) and np.all(np.abs(tr.u_cmd_N) <= tr.u_upper_N)
