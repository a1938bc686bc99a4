"""Metrics score only the states a reference defines, and the yaw error is wrapped.

On a circle the reference defines x, y, z and their rates only; yaw, tilts, pendulum offsets and body
rates have a time-varying nominal that is not in ``x_ref`` (comparing them with 0 reported a 3.1 rad
"yaw error" on Fig 14). The circle is scored by the ``circle`` block instead.
"""

import json
import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import synthetic
from quadpend.controllers.models.circle import C_to_world, nominal, pendulum_offset_exact
from quadpend.core.layout import STATES
from quadpend.core.params import make_params
from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build, run, score
from quadpend.plant.references import Reference
from quadpend.sim.metrics import CIRCLE_STATES, KNOWN_METRICS, check_expect, compute_metrics, wrap_angle
from quadpend.sim.scenario import Circle, scenario_from_dict

I = {n: STATES.index(n) for n in STATES.names}
UNREFERENCED_ON_A_CIRCLE = sorted(set(STATES.names) - set(CIRCLE_STATES))


# ---- circle --------------------------------------------------------------------------------------
FIG14 = scenarios_dir() / "paper/fig14_adaptive_circle.yaml"
DURATION = 8.0


@pytest.fixture(scope="module")
def fig14_short():
    data = yaml.safe_load(FIG14.read_text())
    data["timing"]["duration_s"] = DURATION
    scn = scenario_from_dict(data, str(FIG14))
    setup = build(scn, str(FIG14))
    tr = run(setup)
    return setup, tr, score(setup, tr)


def test_circle_scores_only_the_referenced_states(fig14_short):
    _, tr, m = fig14_short
    assert m["status"] == "ok" and tr.duration_s == pytest.approx(DURATION)
    json.dumps(m, allow_nan=False)
    for key in ("final_abs_error", "max_abs_error", "settling_time_s"):
        assert set(m[key]) == set(CIRCLE_STATES), key
        assert not set(m[key]) & set(UNREFERENCED_ON_A_CIRCLE), key
    assert set(m["overshoot_pct"]) <= set(CIRCLE_STATES)
    # the old metric reported the nominal yaw rate Omega as a "final alphadot error" and ~pi in yaw
    assert "alpha" not in m["max_abs_error"] and "alphadot" not in m["final_abs_error"]
    # the final error is taken where the reference is (the last control instant), so it is small
    assert m["final_abs_error"]["z"] < 0.01 and max(m["final_abs_error"][n] for n in ("x", "y")) < 0.1


def _theta_fig14(t):
    """Closed-form phase of Omega = 0.5 rad/s, ramping 0.5 -> 1.2 over 5-35 s."""
    t = np.asarray(t, float)
    tau = np.clip(t - 5.0, 0.0, 30.0)
    return 0.5 * t + 0.7 / 60.0 * tau**2 + 0.7 * np.clip(t - 35.0, 0.0, None)


def _omega_fig14(t):
    return 0.5 + 0.7 * np.clip((np.asarray(t, float) - 5.0) / 30.0, 0.0, 1.0)


def test_circle_errors_match_an_independent_computation(fig14_short):
    setup, tr, m = fig14_short
    c = m["circle"]
    ci = tr.ctrl_index()
    X = tr.x_true[ci]
    radial = np.hypot(X[:, I["x"]], X[:, I["y"]]) - 2.0  # centre (0, 0), R = 2 m
    alt = X[:, I["z"]] - 1.0
    th, Om = _theta_fig14(tr.tc_s), _omega_fig14(tr.tc_s)
    # the pendulum offset (r along +x, s along -y) rotated into the frame of the reference phase
    r_C = np.cos(th) * X[:, I["r"]] - np.sin(th) * X[:, I["s"]]
    s_C = np.sin(th) * X[:, I["r"]] + np.cos(th) * X[:, I["s"]]
    noms = {w: nominal(setup.params, 2.0, w, 1.0, 90.0) for w in np.unique(Om)}
    lean = np.hypot(r_C - np.array([noms[w].x[I["r"]] for w in Om]), s_C - np.array([noms[w].x[I["s"]] for w in Om]))
    for name, e in (("radial_error_m", radial), ("altitude_error_m", alt), ("pendulum_lean_error_m", lean)):
        assert c[f"rms_{name}"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-6, abs=1e-9), name
        assert c[f"max_{name}"] == pytest.approx(np.abs(e).max(), rel=1e-6, abs=1e-9), name
        assert c[f"final_{name}"] == pytest.approx(e[-1], rel=1e-6, abs=1e-9), name
    assert c["samples"] == tr.tc_s.size
    # small: the run starts on the circle with the pendulum pushed 3 cm out of its lean
    assert c["max_altitude_error_m"] < 0.03 and abs(c["final_radial_error_m"]) < 0.01
    assert c["rms_radial_error_m"] < 0.15 and 0.025 < c["max_pendulum_lean_error_m"] < 0.05
    assert abs(c["final_pendulum_lean_error_m"]) < 0.01
    # and they agree with what the adaptive MPC reports about itself
    assert c["rms_altitude_error_m"] == pytest.approx(m["controller"]["altitude_error_m"]["rms"], abs=1e-12)
    perr = np.abs(tr.info["p_actual_m"] - tr.info["p_nominal_m"]).max()  # its nominal is on a 0.005 rad/s grid
    assert c["max_pendulum_lean_error_m"] == pytest.approx(perr, abs=2e-3)


@pytest.mark.parametrize("preset", ["paper", "physical"])
@pytest.mark.parametrize("R, Om", [(2.0, 0.5), (2.0, 1.2), (1.0, 1.5), (0.5, 0.3), (3.0, 0.8), (0.0, 1.0)])
def test_the_nominal_lean_is_the_circle_nominal(preset, R, Om):
    """The metric's closed-form lean (exact root) is the pendulum offset of the full nominal circle."""
    p = make_params(preset)
    n = nominal(p, R, Om, 0.0, 90.0)
    assert pendulum_offset_exact(R, Om, p.pendulum_length_m, p.g_mps2) == pytest.approx(n.x[I["r"]], abs=1e-12)
    assert abs(n.x[I["s"]]) < 1e-12


def _on_circle(
    circle: Circle, centre: dict, params, tc: np.ndarray, lean_sign: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """(x_true, x_ref) of a vehicle exactly on the nominal circle around ``centre`` at each instant
    (pendulum at its nominal lean, or mirrored outwards with ``lean_sign = -1``)."""
    ref = Reference([(0.0, centre)], circle, float(tc[-1]))
    X, XR, noms = [], [], {}
    for t in tc:
        sm = ref.at(float(t))
        R, Om, th = sm.extras["radius_m"], sm.extras["omega_radps"], sm.extras["theta_rad"]
        if (R, Om) not in noms:
            noms[R, Om] = nominal(params, R, Om, 0.0, 90.0)
        xc = noms[R, Om].x.copy()
        xc[I["r"]] *= lean_sign
        xw = C_to_world(xc, th, Om)
        xw[I["x"]] += centre["x"]
        xw[I["y"]] += centre["y"]
        xw[I["z"]] += sm.x_ref[I["z"]]
        X.append(xw)
        XR.append(sm.x_ref)
    return np.array(X), np.array(XR)


def test_circle_metrics_vanish_on_the_nominal_circle_around_an_offset_centre(paper):
    circle = Circle(radius_m=1.5, omega_radps={"steps": [[0.0, 0.8], [1.0, 1.0]]}, altitude_m=0.5)
    centre = {"x": 1.0, "y": -2.0, "z": 0.25}
    tc = np.arange(20) * 0.1
    X, XR = _on_circle(circle, centre, paper, tc)
    tr = synthetic(tc, X, XR, 0.1, paper.pendulum_length_m)
    m = compute_metrics(tr, circle=circle, params=paper)
    c = m["circle"]
    for k in ("max_radial_error_m", "max_altitude_error_m", "max_pendulum_lean_error_m"):
        assert c[k] < 1e-9, (k, c[k])
    assert max(m["max_abs_error"].values()) < 1e-9 and set(m["max_abs_error"]) == set(CIRCLE_STATES)
    # a pendulum mirrored outwards is off by twice its nominal lean
    Xo, _ = _on_circle(circle, centre, paper, tc, lean_sign=-1.0)
    mo = compute_metrics(synthetic(tc, Xo, XR, 0.1, paper.pendulum_length_m), circle=circle, params=paper)
    p0 = abs(pendulum_offset_exact(1.5, 1.0, paper.pendulum_length_m, paper.g_mps2))
    assert mo["circle"]["final_pendulum_lean_error_m"] == pytest.approx(2 * p0, rel=1e-9)


def test_expect_blocks_can_name_circle_metrics(fig14_short):
    assert "circle" in KNOWN_METRICS
    scn = scenario_from_dict({"expect": {"circle.rms_radial_error_m": {"max": 0.2}}})
    _, _, m = fig14_short
    assert check_expect(m, scn.expect) == []
    # not a circle run: the block is absent and the check says so
    hover = compute_metrics(_yaw_trajectory(0.5, 0.5)[0])
    assert "circle" not in hover
    assert check_expect(hover, scn.expect) == ["circle.rms_radial_error_m: no such metric in this run"]


# ---- yaw wrapping --------------------------------------------------------------------------------
def _yaw_trajectory(alpha_ref: float, alpha_end: float, T: float = 5.0, offset: float = 0.0):
    """Hover with a yaw setpoint: the (unwrapped) yaw goes from 0 to ``alpha_end`` exponentially and
    is reported wrapped like the plant's atan2 (plus ``offset``)."""
    dt, ctrl_dt = 0.01, 0.1
    t = np.arange(round(T / dt) + 1) * dt
    X = np.zeros((t.size, 16))
    X[:, I["alpha"]] = np.arctan2(np.sin(a := alpha_end * (1 - np.exp(-t / 0.4))), np.cos(a)) + offset
    X[:, I["alphadot"]] = alpha_end / 0.4 * np.exp(-t / 0.4)
    K = round(T / ctrl_dt)
    XR = np.zeros((K, 16))
    XR[:, I["alpha"]] = alpha_ref
    return synthetic(t, X, XR, ctrl_dt), X


def test_yaw_near_pi_reached_across_the_cut_is_a_small_error():
    ref = math.pi - 0.01  # +3.1316 rad, reached from 0 with a slight overshoot past pi
    tr, X = _yaw_trajectory(ref, ref + 0.02)
    assert X[-1, I["alpha"]] < -3.1  # the plant reports it near -pi
    m = compute_metrics(tr)
    assert m["final_abs_error"]["alpha"] == pytest.approx(0.02, abs=1e-4)  # not 2 pi - 0.02
    assert m["max_abs_error"]["alpha"] == pytest.approx(ref, abs=1e-9)  # the initial error
    assert m["settling_time_s"]["alpha"] is not None and m["settling_time_s"]["alpha"] < 2.0
    assert m["overshoot_pct"]["alpha"] == pytest.approx(0.02 / ref * 100, rel=1e-3)
    # every state keeps its entry on a hover run
    assert set(m["final_abs_error"]) == set(STATES.names) == set(m["settling_time_s"])


def test_a_yaw_step_across_the_cut_is_measured_the_short_way():
    """A step of the setpoint from +3.1 to -3.1 rad is 0.083 rad, flown through +pi."""
    dt, ctrl_dt, T, ts = 0.01, 0.1, 6.0, 2.0
    t = np.arange(round(T / dt) + 1) * dt
    step = 2 * math.pi - 6.2
    a = 3.1 + step * (1 - np.exp(-np.clip(t - ts, 0, None) / 0.3)) * (t >= ts)
    X = np.zeros((t.size, 16))
    X[:, I["alpha"]] = np.arctan2(np.sin(a), np.cos(a))
    K = round(T / ctrl_dt)
    XR = np.zeros((K, 16))
    XR[:, I["alpha"]] = np.where(np.arange(K) * ctrl_dt >= ts, -3.1, 3.1)
    m = compute_metrics(synthetic(t, X, XR, ctrl_dt), step_times=[(ts, ["alpha"])])
    s = m["steps"][0]
    assert s["states"] == ["alpha"]
    assert s["settling_time_s"]["alpha"] == pytest.approx(-0.3 * math.log(0.02), abs=0.02)
    assert s["overshoot_pct"]["alpha"] == pytest.approx(0.0, abs=1e-9)
    assert m["final_abs_error"]["alpha"] < 1e-3


finite_angles = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
special = st.sampled_from(
    [
        math.pi,
        -math.pi,
        0.0,
        -0.0,
        2 * math.pi,
        -2 * math.pi,
        3 * math.pi,
        math.nextafter(math.pi, 4),
        math.nextafter(-math.pi, -4),
        1e-300,
        -1e-300,
    ]
)


def _circular_distance(a: float, b: float) -> float:
    d = abs(a - b) % (2 * math.pi)
    return min(d, 2 * math.pi - d)


@settings(max_examples=300, deadline=None)
@given(a=st.one_of(finite_angles, special), k=st.integers(-100, 100))
def test_wrap_is_in_half_open_range_and_ignores_whole_turns(a, k):
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert _circular_distance(w, a) <= 1e-12 * (1 + abs(a))  # the same angle
    wk = wrap_angle(a + 2 * math.pi * k)
    assert -math.pi < wk <= math.pi
    tol = 1e-12 * (1 + abs(a) + 2 * math.pi * abs(k))
    assert _circular_distance(wk, w) <= tol and abs(abs(wk) - abs(w)) <= tol
    if abs(w) < math.pi - 1e-6:  # away from the cut the wrapped value itself is the same
        assert wk == pytest.approx(w, abs=tol)
    arr = wrap_angle(np.array([a, a + 2 * math.pi * k]))
    assert arr.shape == (2,) and np.all(arr > -math.pi) and np.all(arr <= math.pi)


@settings(max_examples=30, deadline=None)
@given(ref=st.floats(-math.pi, math.pi), end=st.floats(-0.5, 0.5), k=st.integers(-5, 5))
def test_yaw_metrics_ignore_whole_turns_of_the_true_yaw(ref, end, k):
    tr0, _ = _yaw_trajectory(ref, ref + end, T=2.0)
    trk, _ = _yaw_trajectory(ref, ref + end, T=2.0, offset=2 * math.pi * k)
    m0, mk = compute_metrics(tr0), compute_metrics(trk)
    for key in ("final_abs_error", "max_abs_error"):
        assert 0.0 <= mk[key]["alpha"] <= math.pi
        assert mk[key]["alpha"] == pytest.approx(m0[key]["alpha"], abs=1e-9)
    assert mk["final_abs_error"]["alpha"] == pytest.approx(abs(end) * 1.0, abs=abs(ref + end) * math.exp(-5) + 1e-9)


def test_max_abs_error_covers_the_final_error_of_a_run_that_falls():
    """A run that falls ends between control instants; its largest error is at least its final one
    (2.5x the paper start, regulation MPC: it falls at 1.4 s)."""
    from quadpend.pipeline import build, run, score
    from quadpend.sim.scenario import scenario_from_dict

    x0 = {"beta": 0.25, "s": 0.125, "y": 0.3, "z": 0.25, "alpha": 0.3, "r": 0.025, "x": 0.5}
    setup = build(scenario_from_dict({"timing": {"duration_s": 5.0}, "x0": x0, "controller": {"type": "mpc"}}))
    tr = run(setup)
    m = score(setup, tr)
    assert m["status"] == "fell"
    for name, final in m["final_abs_error"].items():
        assert m["max_abs_error"][name] >= final, name


# ---- the reference at an instant: setpoints held per segment ---------------------------------------
_SETPOINT = st.tuples(
    st.sampled_from([0.0, 0.05, 0.1, 0.3, 0.30000000000000004, 1.0, 2.5]),
    st.dictionaries(
        st.sampled_from(["x", "y", "z", "alpha"]), st.floats(-3, 3, allow_nan=False), min_size=1, max_size=3
    ),
)


@settings(max_examples=60, deadline=None)
@given(setpoints=st.lists(_SETPOINT, max_size=6), t_s=st.sampled_from([0.0, 0.05, 0.1, 0.2, 0.3, 0.31, 1.0, 3.0]))
def test_the_setpoint_at_an_instant_is_every_earlier_step_applied_in_order(setpoints, t_s):
    """``Reference.at`` keeps one read-only array per setpoint segment: it equals applying, in time
    order (ties in the order given), every setpoint whose time is at or before the instant; and a
    caller cannot change what later instants get."""
    ref = Reference(list(setpoints), None, 5.0)
    naive = np.zeros(16)
    for t0, vals in sorted(setpoints, key=lambda p: p[0]):
        if t0 <= t_s:
            for name, v in vals.items():
                naive[I[name]] = v
    got = ref.at(t_s)
    assert got.x_ref.tolist() == naive.tolist() and got.t_s == t_s and got.extras == {}
    with pytest.raises(ValueError):
        got.x_ref[I["x"]] = 99.0
    assert ref.at(t_s).x_ref.tolist() == naive.tolist()


def test_on_a_circle_each_instant_gets_its_own_array():
    circle = Circle(radius_m=1.0, omega_radps=1.0, altitude_m=0.5)
    ref = Reference([(0.0, {"z": 0.2})], circle, 2.0)
    a = ref.at(0.5)
    a.x_ref[I["x"]] += 1.0  # a caller's scratch work on its own copy
    b = ref.at(0.5)
    assert b.x_ref[I["x"]] == pytest.approx(a.x_ref[I["x"]] - 1.0) and b.x_ref[I["z"]] == pytest.approx(0.7)
    assert ref.at(0.0).x_ref[I["z"]] == pytest.approx(0.7)  # the held setpoint was not changed


def test_a_circle_starting_just_after_an_instant_is_scored_from_the_next_one():
    """A start 1e-10 s after the instant at 1.0 s (an audit: the circle score counted that instant,
    where the reference had not started yet, and crashed with KeyError)."""
    res = quadpend_simulate(
        {
            "timing": {"duration_s": 2.0},
            "references": {"circle": {"radius_m": 0.5, "omega_radps": 0.5, "start_s": 1.0000000001}},
        }
    )
    assert res.status == "ok" and res.metrics["circle"]["samples"] == 9  # 1.1 .. 1.9 s


def quadpend_simulate(d):
    import quadpend

    return quadpend.simulate(d)
