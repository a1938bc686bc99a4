"""Every metric against a value computed by hand on a synthetic trajectory, to the sample (no
tolerance wider than float round-off): a settling time one sample late, an RMS that drops a
coordinate or a total variation that drops an input must fail here. The trajectories are built
without a plant (``helpers.synthetic``), so each expected number is arithmetic written in the test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import synthetic
from quadpend.core.layout import STATES
from quadpend.sim.metrics import compute_metrics, settling_time

I = {n: STATES.index(n) for n in STATES.names}
DT = 0.01  # record = control period here: one sample per control instant


def _traj(x_series: dict[str, list[float]], x_ref: dict[str, float] | None = None, **kw):
    n = len(next(iter(x_series.values())))
    t = np.arange(n) * DT
    X = np.zeros((n, 16))
    for name, v in x_series.items():
        X[:, I[name]] = v
    R = np.zeros((n, 16))
    for name, v in (x_ref or {}).items():
        R[:, I[name]] = v
    return synthetic(t, X, R, DT, **kw)


# ---- settling time -----------------------------------------------------------------------------
def test_settling_at_the_band_boundary_sample():
    """Band = 2 % of the initial error of 1.0 = 0.02. A sample exactly on the band is inside, so
    settling is the time of the first sample after the last one outside: index 3, 0.03 s."""
    e = [1.0, 0.5, 0.03, 0.02, 0.01, -0.015, 0.0, 0.0]
    m = compute_metrics(_traj({"x": e}))
    assert m["settling_time_s"]["x"] == 3 * DT
    # one part in 1e9 beyond the band at index 3: one sample later
    e2 = list(e)
    e2[3] = 0.02 * (1 + 1e-9)
    assert compute_metrics(_traj({"x": e2}))["settling_time_s"]["x"] == 4 * DT
    # outside at the last sample: never settled
    assert compute_metrics(_traj({"x": [*e[:-1], 0.05]}))["settling_time_s"]["x"] is None


def test_settling_band_floor_and_a_state_that_starts_at_zero():
    # |e0| = 0.001 -> 2 % is 2e-5, below the 1e-4 floor: the floor is the band
    e = [0.001, 0.0005, 0.00011, 0.0001, 0.00005, 0.0]
    assert compute_metrics(_traj({"y": e}))["settling_time_s"]["y"] == 3 * DT
    # a state that starts at 0 uses its peak excursion (0.5) as the scale: band 0.01
    z = [0.0, 0.5, 0.2, 0.011, 0.01, 0.0, 0.0]
    m = compute_metrics(_traj({"z": z}))
    assert m["settling_time_s"]["z"] == 4 * DT and "z" not in m["overshoot_pct"]


def test_settling_fraction_and_floor_from_the_scenario():
    e = [1.0, 0.2, 0.1, 0.05, 0.049, 0.0]
    assert compute_metrics(_traj({"x": e}), settling_fraction=0.05)["settling_time_s"]["x"] == 3 * DT
    assert compute_metrics(_traj({"x": e}), settling_floor=0.1)["settling_time_s"]["x"] == 2 * DT


def test_settling_time_function_counts_from_the_first_sample():
    t = np.array([2.0, 2.5, 3.0, 3.5])
    assert settling_time(t, np.array([1.0, 0.5, 0.0, 0.0]), 1.0) == 1.0
    assert settling_time(t, np.array([0.0, 0.0, 0.0, 0.0]), 1.0) == 0.0
    assert settling_time(t, np.array([1.0, np.nan, 0.0, 0.0]), 1.0) == 1.0  # NaN is outside the band


def test_a_step_settles_from_its_own_time_and_scale():
    """Reference x: 0 then 1.0 from t = 0.03 s (index 3). The step block's band is 2 % of the step."""
    x = [0.0, 0.0, 0.0, 0.0, 0.6, 1.1, 1.01, 0.995, 1.0, 1.0]
    ref = np.zeros(10)
    ref[3:] = 1.0
    tr = _traj({"x": x})
    tr.x_ref[:, I["x"]] = ref
    m = compute_metrics(tr, step_times=[(3 * DT, ["x"])])
    step = m["steps"][0]
    assert step["at_s"] == 3 * DT and step["states"] == ["x"]
    # last sample outside |x - 1| <= 0.02 is index 5 (1.1): settled at index 6, 3 samples after the step
    assert step["settling_time_s"]["x"] == pytest.approx(3 * DT, abs=1e-15)
    assert step["overshoot_pct"]["x"] == pytest.approx(10.0, abs=1e-9)  # 1.1 over a 1.0 step


# ---- overshoot ---------------------------------------------------------------------------------
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_overshoot_is_the_excursion_past_zero_opposite_the_start(sign):
    e = [sign * v for v in (0.8, 0.3, -0.1, -0.2, -0.05, 0.03, 0.0)]
    m = compute_metrics(_traj({"x": e}))
    assert m["overshoot_pct"]["x"] == pytest.approx(25.0, abs=1e-12)  # 0.2 / 0.8
    no_cross = [sign * v for v in (0.8, 0.3, 0.1, 0.0)]
    assert compute_metrics(_traj({"x": no_cross}))["overshoot_pct"]["x"] == 0.0


def test_yaw_errors_are_wrapped():
    """alpha from 3.1 rad towards a reference of -3.1 rad is 0.083 rad off, not 6.2 rad."""
    a = [3.1, 3.12, 3.14, 3.14]
    m = compute_metrics(_traj({"alpha": a}, {"alpha": -3.1}))
    gap = 2 * math.pi - 6.2  # 0.0831...
    assert m["max_abs_error"]["alpha"] == pytest.approx(gap, abs=1e-12)
    assert m["final_abs_error"]["alpha"] == pytest.approx(abs(3.14 + 3.1 - 2 * math.pi), abs=1e-12)


# ---- tracking, inputs, saturation --------------------------------------------------------------
def test_rms_tracking_error_covers_x_y_and_z():
    """Errors (3, 4, 12) m at every instant: the 3-D distance is 13 m (dropping z gives 5, dropping x
    12.37, dropping y 12.37). A second half at (0, 0, 0) halves the mean square."""
    n = 8
    x, y, z = [3.0] * n, [4.0] * n, [12.0] * n
    assert compute_metrics(_traj({"x": x, "y": y, "z": z}))["rms_tracking_error_m"] == 13.0
    x2, y2, z2 = x[:4] + [0.0] * 4, y[:4] + [0.0] * 4, z[:4] + [0.0] * 4
    assert compute_metrics(_traj({"x": x2, "y": y2, "z": z2}))["rms_tracking_error_m"] == pytest.approx(
        13.0 / math.sqrt(2), abs=1e-12
    )
    # the reference counts: the same errors about a reference at (1, 1, 1)
    shifted = _traj({"x": [4.0] * n, "y": [5.0] * n, "z": [13.0] * n}, {"x": 1.0, "y": 1.0, "z": 1.0})
    assert compute_metrics(shifted)["rms_tracking_error_m"] == 13.0


def test_input_total_variation_sums_every_input_and_step():
    u = np.array([[0.0, 0.0, 0.0, 0.0], [0.1, -0.2, 0.0, 0.05], [0.1, 0.2, -0.3, 0.05], [0.0, 0.2, -0.3, 0.0]])
    # |0.1|+|-0.2|+0+|0.05| + 0+|0.4|+|-0.3|+0 + |-0.1|+0+0+|-0.05| = 0.35 + 0.7 + 0.15
    # commands of twice the size, clipped to u: the metrics are of what was applied
    m = compute_metrics(_traj({"x": [0.0] * 4}, u_applied_N=u, u_cmd_N=2 * u))
    assert m["input_total_variation_N"] == pytest.approx(1.2, abs=1e-12)
    assert m["max_abs_input_N"] == pytest.approx(0.3, abs=1e-15)


def test_saturated_fraction_counts_steps_with_any_rotor_on_a_bound():
    band = 0.1
    u = np.array(
        [
            [0.0, 0.0, 0.0, 0.0],
            [0.1, 0.0, 0.0, 0.0],  # upper bound
            [0.0, -0.1, 0.0, 0.0],  # lower bound
            [0.0999999, 0.0, 0.0, 0.0],  # 1e-7 inside: not saturated
            [0.1, -0.1, 0.1, -0.1],
        ]
    )  # all four: still one step
    m = compute_metrics(_traj({"x": [0.0] * 5}, u_applied_N=u, band_N=band))
    assert m["saturated_fraction"] == 3 / 5


# ---- final and largest errors, constraints, tilt ------------------------------------------------
def test_final_and_max_errors_and_constraint_violation():
    x = [0.5, -0.7, 0.2, 0.1]
    m = compute_metrics(_traj({"x": x, "r": [0.0, 0.03, -0.01, 0.0]}), constraints={"x": 0.6, "r": 0.05})
    assert m["final_abs_error"]["x"] == 0.1 and m["max_abs_error"]["x"] == 0.7
    assert m["constraint_violation"] == {"x": pytest.approx(0.1, abs=1e-15), "r": 0.0}
    assert m["max_constraint_violation"] == pytest.approx(0.1, abs=1e-15)


def test_peak_pendulum_angle_is_asin_of_the_offset_over_L():
    L = 0.565
    r, s = [0.0, 0.3, 0.1], [0.0, 0.4, 0.0]  # |(r, s)| = 0.5 at index 1
    m = compute_metrics(_traj({"r": r, "s": s}, L=L))
    assert m["peak_pendulum_angle_deg"] == pytest.approx(math.degrees(math.asin(0.5 / L)), abs=1e-12)


# ---- wind windows: recovery and the disturbance estimate ----------------------------------------
def test_wind_window_recovery_and_estimate_times():
    """Window [0.02, 0.08) s with a 0.1 N x force. Position error |x| (m) per sample below; it stays
    under 1 cm from index 6 on, 0.04 s after the window opens. The estimate d_hat_N reaches 10 % of
    the force first at index 4 and stays from index 5."""
    x = [0.0, 0.0, 0.005, 0.02, 0.015, 0.011, 0.009, 0.002, 0.0, 0.0]
    d = np.zeros((10, 3))
    d[:, 0] = [0.0, 0.0, 0.02, 0.06, 0.095, 0.08, 0.092, 0.1, 0.1, 0.1]
    tr = _traj({"x": x}, info={"d_hat_N": d})
    m = compute_metrics(tr, wind_windows=[(2 * DT, 8 * DT, np.array([0.1, 0.0, 0.0]))])
    w = m["wind_windows"][0]
    assert w["peak_error_m"] == 0.02 and w["end_error_m"] == 0.002
    assert w["recovery_time_s"] == pytest.approx(4 * DT, abs=1e-15)
    assert w["d_hat_reach_s"] == pytest.approx(2 * DT, abs=1e-15)  # index 4 (0.095 >= 0.09)
    assert w["d_hat_settling_s"] == pytest.approx(4 * DT, abs=1e-15)  # index 6 on (0.08 at 5 is outside)


def test_a_window_never_recovered_has_no_recovery_time():
    x = [0.0, 0.0, 0.02, 0.03, 0.04, 0.05]
    m = compute_metrics(_traj({"x": x}), wind_windows=[(0.0, 1.0, np.array([0.1, 0.0, 0.0]))])
    assert m["wind_windows"][0]["recovery_time_s"] is None


# ---- the circle --------------------------------------------------------------------------------
def test_circle_errors_of_a_known_offset():
    """A vehicle 1 cm outside a 1 m circle, 2 cm low, its pendulum offset (p0 + 3 mm, 4 mm) in the
    rotating frame C: radial 0.01 m, altitude -0.02 m and lean 5 mm at every instant, as rms, max and
    final alike."""
    from quadpend.controllers.models.circle import pendulum_offset_exact
    from quadpend.plant.references import Reference
    from quadpend.sim.scenario import Circle

    R, Om, n = 1.0, 0.8, 40
    circle = Circle(radius_m=R, omega_radps=Om, altitude_m=0.5)
    ref = Reference([], circle, n * DT)
    tc = np.arange(n) * DT
    samples = [ref.at(float(t)) for t in tc]
    th = np.array([sm.extras["theta_rad"] for sm in samples])
    XR = np.array([sm.x_ref for sm in samples])
    p0 = pendulum_offset_exact(R, Om, 0.565, 9.81)
    X = np.zeros((n, 16))
    X[:, I["x"]], X[:, I["y"]] = (R + 0.01) * np.cos(th), (R + 0.01) * np.sin(th)
    X[:, I["z"]] = 0.5 - 0.02
    rC, sC = p0 + 0.003, 0.004  # offsets in frame C, rotated back into the world frame
    X[:, I["r"]] = np.cos(th) * rC + np.sin(th) * sC
    X[:, I["s"]] = -np.sin(th) * rC + np.cos(th) * sC
    tr = synthetic(tc, X, XR, DT)
    c = compute_metrics(tr, circle=circle)["circle"]
    assert c["samples"] == n
    for agg in ("rms", "max", "final"):
        assert c[f"{agg}_radial_error_m"] == pytest.approx(0.01, abs=1e-12)
        assert c[f"{agg}_pendulum_lean_error_m"] == pytest.approx(0.005, abs=1e-12)
    assert c["rms_altitude_error_m"] == pytest.approx(0.02, abs=1e-12)
    assert c["max_altitude_error_m"] == pytest.approx(0.02, abs=1e-12)
    assert c["final_altitude_error_m"] == pytest.approx(-0.02, abs=1e-12)
