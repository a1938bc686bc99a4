"""Output MPC: disturbance model checks, Kalman gain, target selection, offset-free tracking (issue 5)."""

import itertools

import numpy as np
import pytest
import scipy.linalg

from helpers import cli_in_process, run_paper, write_yaml
from quadpend.controllers.estimation.estimators import kalman_gain
from quadpend.controllers.estimation.targets import TargetSelector
from quadpend.controllers.models.disturbance import (
    AugmentedModel,
    ModelCheckError,
    disturbance_input,
    disturbance_output,
    output_matrix,
)
from quadpend.controllers.models.linear import discretize, hover_model
from quadpend.core.layout import STATES
from quadpend.pipeline import build, run, score

MOCAP = ("r", "s", "x", "y", "z", "alpha", "beta", "gamma", "betadot", "gammadot")
PAPER_SENSORS = ("r", "s", "x", "y", "z", "betadot", "gammadot", "alpha")


@pytest.fixture(scope="module")
def dm(paper):
    return discretize(hover_model(paper), 0.1)


def _aug(paper, dm, channels, kind="wind_force"):
    Bd = disturbance_input(paper, dm, kind)
    return AugmentedModel(dm.A, dm.B, Bd, output_matrix(channels), disturbance_output(channels, kind), channels)


def test_wind_force_model_is_observable_with_mocap_attitude(paper, dm):
    _aug(paper, dm, MOCAP).check()


def test_rank_check_fails_for_the_paper_sensors_with_a_force(paper, dm):
    """A wind force and a steady tilt are indistinguishable without an attitude measurement."""
    with pytest.raises(ModelCheckError, match=r"rank .* = 16 < n \+ n_d = 18.*(beta|d_x)"):
        _aug(paper, dm, PAPER_SENSORS).check()


def test_position_offset_model_fails_the_rank_check(paper, dm):
    """Positions are pure integrators of the hover model: an offset on them is a shifted position."""
    with pytest.raises(ModelCheckError, match="not observable"):
        _aug(paper, dm, MOCAP, "position_offset").check()


def test_unobservable_channels_are_rejected(paper, dm):
    with pytest.raises(ModelCheckError, match=r"\(A, C\) is not observable"):
        _aug(paper, dm, ("r", "s", "y", "z", "alpha", "beta", "gamma")).check()


def test_wind_force_enters_x_and_r_with_opposite_signs(paper, dm):
    Bd = disturbance_input(paper, dm, "wind_force")
    S = STATES.index
    assert Bd[S("xdot"), 0] > 0 and Bd[S("rdot"), 0] < 0
    assert Bd[S("xdot"), 0] == pytest.approx(0.1 / paper.vehicle_mass_kg, rel=0.05)
    assert Bd[S("ydot"), 1] > 0 and Bd[S("sdot"), 1] > 0  # s = -dy


def test_kalman_gain_matches_the_riccati_recursion(paper, dm):
    aug = _aug(paper, dm, MOCAP)
    Aa, Ca = aug.Aa, aug.Ca
    Q, R = np.diag(np.r_[np.full(16, 1e-3), 1e-2, 1e-2]), 1e-4 * np.eye(len(MOCAP))
    L, P = kalman_gain(Aa, Ca, Q, R)
    # independent: iterate the filter's covariance recursion until it converges
    Pk = np.eye(18)
    for _ in range(20000):
        S = Ca @ Pk @ Ca.T + R
        Lk = Pk @ Ca.T @ np.linalg.inv(S)
        Pn = Aa @ (Pk - Lk @ Ca @ Pk) @ Aa.T + Q
        if np.abs(Pn - Pk).max() < 1e-14 * max(1.0, np.abs(Pk).max()):
            break
        Pk = Pn
    np.testing.assert_allclose(L, Pk @ Ca.T @ np.linalg.inv(Ca @ Pk @ Ca.T + R), atol=1e-8)
    np.testing.assert_allclose(P, scipy.linalg.solve_discrete_are(Aa.T, Ca.T, Q, R), rtol=1e-10)
    assert np.all(np.abs(np.linalg.eigvals(Aa - Aa @ L @ Ca)) < 1)  # the estimator is stable


def _ots(paper, dm, u_band=0.1, bound_beta=0.5):
    Bd = disturbance_input(paper, dm, "wind_force")
    tracked = ["x", "y", "z", "alpha"]
    H = np.zeros((4, 16))
    for i, n in enumerate(tracked):
        H[i, STATES.index(n)] = 1
    return (
        TargetSelector(
            dm.A,
            dm.B,
            Bd,
            H,
            np.zeros((4, 2)),
            -u_band * np.ones(4),
            u_band * np.ones(4),
            STATES.indices(["beta", "gamma"]),
            -bound_beta * np.ones(2),
            bound_beta * np.ones(2),
        ),
        Bd,
        H,
    )


def test_ots_matches_an_independent_solve(paper, dm):
    ots, Bd, H = _ots(paper, dm)
    d, y_ref = np.array([0.1, -0.05]), np.array([1.0, 0.5, 0.2, 0.1])
    t = ots.solve(d, y_ref)
    assert t.feasible
    # the steady-state equations are square here: solve them directly
    Msq = np.block([[np.eye(16) - dm.A, -dm.B], [H, np.zeros((4, 4))]])
    sol = np.linalg.lstsq(Msq, np.r_[Bd @ d, y_ref], rcond=None)[0]
    np.testing.assert_allclose(np.r_[t.x_r, t.u_r], sol, atol=1e-9)
    # the tilt leans into the wind, the pendulum stays above the pivot (r = 0 at steady state)
    assert t.x_r[STATES.index("beta")] < 0 and t.x_r[STATES.index("gamma")] < 0
    assert abs(t.x_r[STATES.index("r")]) < 1e-9


def test_ots_falls_back_to_the_closest_feasible_target(paper, dm):
    """With a tilt bound that the wind's equilibrium violates, the target is the closest feasible one
    (quadprog on the same relaxed problem as an independent solve), flagged infeasible."""
    ots, Bd, _H = _ots(paper, dm, bound_beta=0.01)
    d, y_ref = np.array([0.2, 0.0]), np.zeros(4)
    t = ots.solve(d, y_ref)
    assert not t.feasible
    assert abs(t.x_r[STATES.index("beta")]) <= 0.01 + 1e-9
    assert t.x_r[STATES.index("beta")] == pytest.approx(-0.01, abs=1e-9)  # leans as far as allowed
    # independent: the penalised least-squares problem with the active bound beta = -0.01 eliminated
    n, m = 16, 4
    W = ots.miss_weight
    A_all = np.vstack([ots.Aeq_dyn, ots.Aeq_out])
    b_all = np.r_[Bd @ d, y_ref]
    free = [i for i in range(n + m) if i != STATES.index("beta")]
    z = np.zeros(n + m)
    z[STATES.index("beta")] = -0.01
    Pf = ots.P[np.ix_(free, free)] + W * A_all[:, free].T @ A_all[:, free]
    rhs = W * A_all[:, free].T @ (b_all - A_all @ z)
    z[free] = np.linalg.solve(Pf, rhs)
    assert np.all(np.abs(z[n:]) <= 0.1 + 1e-9)  # no other bound active
    np.testing.assert_allclose(np.r_[t.x_r, t.u_r], z, atol=1e-6)


# ---- closed loop on MuJoCo -----------------------------------------------------------------
@pytest.fixture(scope="module")
def fig11():
    return run_paper("fig11_output_mpc")


def test_offset_free_under_wind_with_noise(fig11):
    tr, m = fig11
    assert m["status"] == "ok"
    for (t0, t1), w in zip([(1, 2), (10, 15)], m["wind_windows"]):
        # the error leaves the 1 cm band and returns below it while the wind still blows
        assert w["peak_error_m"] > 0.01
        assert w["recovery_time_s"] is not None and w["recovery_time_s"] < t1 - t0 and w["end_error_m"] < 0.01
    # the x step is tracked to 1 cm, and y held
    assert m["final_abs_error"]["x"] < 0.01 and m["final_abs_error"]["y"] < 0.01
    assert m["saturated_fraction"] > 0.1  # the thrust band is active
    assert np.std(tr.y[:, tr.meas_names.index("x")] - tr.x_true[tr.ctrl_index(), STATES.index("x")]) > 1e-5


@pytest.mark.parametrize("seed", range(1, 10))
def test_gust_rejection_holds_for_other_noise_seeds(seed):
    """The fast tuning is not tuned to one noise realisation: the acceptance holds for seeds 1-9."""
    _, m = run_paper("fig11_output_mpc", seed)
    assert m["status"] == "ok"
    for (t0, t1), w in zip([(1, 2), (10, 15)], m["wind_windows"]):
        assert w["peak_error_m"] > 0.01
        assert w["recovery_time_s"] is not None and w["recovery_time_s"] < t1 - t0 and w["end_error_m"] < 0.01
    assert m["final_abs_error"]["x"] < 0.01 and m["max_abs_error"]["z"] < 0.2


def test_with_ten_times_the_noise_the_short_gust_outlasts_the_robust_tuning():
    """Documented finding: at 0.2 mm / 0.4 mrad the tuning that survives the noise returns below
    1 cm in the 5 s window but not within the 1 s gust."""
    _, m = run_paper("fig11_output_mpc_realistic_noise")
    short, long_ = m["wind_windows"]
    assert m["status"] == "ok"
    assert short["recovery_time_s"] is None and short["end_error_m"] > 0.01
    assert long_["recovery_time_s"] is not None and 1.0 < long_["recovery_time_s"] < 5.0 and long_["end_error_m"] < 0.01
    assert long_["recovery_time_s"] / long_["d_hat_reach_s"] >= 3.0


def test_disturbance_estimate_is_much_faster_than_the_loop(fig11):
    _, m = fig11
    w2 = m["wind_windows"][1]
    step_settle = m["steps"][0]["settling_time_s"]["x"]
    assert w2["d_hat_reach_s"] <= 0.3 + 1e-9
    assert step_settle / w2["d_hat_reach_s"] >= 5.0  # the loop's own time scale
    assert w2["recovery_time_s"] / w2["d_hat_reach_s"] >= 2.0  # even the fast wind recovery


def test_without_the_disturbance_model_a_steady_offset_remains(fig11):
    _, m = run_paper("fig11_output_mpc_no_disturbance_model")
    w2 = m["wind_windows"][1]
    assert w2["end_error_m"] > 0.1 > 10 * fig11[1]["wind_windows"][1]["end_error_m"]


def test_unobservable_sensor_set_exits_2(tmp_path, capsys):
    path = write_yaml(tmp_path, {"controller": {"type": "output_mpc"}, "sensors": {"channels": list(PAPER_SENSORS)}})
    r = cli_in_process(capsys, "run", str(path), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "controller: the disturbance is not observable" in r.stderr and "measure one of them" in r.stderr


def test_recording_shows_estimates_targets_and_disturbance(fig11, tmp_path):
    from rerun.chunk import RrdReader

    from quadpend.sim.recording import save_recording

    tr, m = fig11
    p = save_recording(tmp_path / "f11.rrd", tr, "", m, {"arm_length_m": 0.17, "pendulum_length_m": 0.565})
    paths = set(RrdReader(str(p)).store().schema().entity_paths())
    for e in [
        "/states/x/est",
        "/states/x/target",
        "/states/beta/target",
        "/disturbance/d_hat_N",
        "/disturbance/force",
        "/inputs/u_target",
        "/meas/x",
        "/states/x/true",
    ]:
        assert e in paths, e


def test_unreachable_target_is_flagged_and_the_loop_goes_on():
    from quadpend.sim.scenario import scenario_from_dict

    scn = scenario_from_dict(
        {
            "timing": {"duration_s": 4},
            "constraints": {"beta": 0.01, "gamma": 0.01, "r": 0.25, "s": 0.25},
            "controller": {
                "type": "output_mpc",
                "kalman_Q": {"scale": 1e-6, "d_x": 1e-3, "d_y": 1e-3},
                "kalman_R": 1e-6,
            },
            "sensors": {"channels": list(MOCAP)},
            "disturbances": [{"type": "wind", "force_N": {"x": 0.1}, "windows": [[1.0, 10.0]]}],
        }
    )
    setup = build(scn)
    tr = run(setup)
    m = score(setup, tr)
    assert m["status"] == "ok", m["message"]  # the loop goes on to the end (an infeasible target is not a crash)
    assert m["controller"]["ots_infeasible"]["sum"] > 0


def test_gust_rejection_bound(paper, fig11):
    """The plant does not rule out rejecting the 0.1 N gust within 1 s: a clairvoyant controller
    that knows the force after 3 periods returns x, y to 0 by 0.8 s inside the band; what it cannot
    avoid is the early error, which grows with the detection delay. No causal controller (delay >= 1)
    beats the bound: the MuJoCo peak is above it."""
    from quadpend.apps.gust_bound import gust_rejection_bound as bound

    F = (0.1, 0.1)
    assert bound(paper, F, 3, 8, 10) <= 1e-6
    assert bound(paper, F, 3, 7, 10) > 1e-3  # ... but not by 0.7 s
    peaks = [bound(paper, F, d, max(d, 1), 10) for d in range(5)]
    assert all(a < b for a, b in itertools.pairwise(peaks))
    assert 0.015 < peaks[3] < 0.025
    assert fig11[1]["wind_windows"][0]["peak_error_m"] >= peaks[1]
    with pytest.raises(ValueError):
        bound(paper, F, 3, 2, 10)


def test_weight_on_a_missing_disturbance_state_exits_2(tmp_path, capsys):
    path = write_yaml(
        tmp_path,
        {
            "controller": {"type": "output_mpc", "disturbance_model": "none", "kalman_Q": {"scale": 1e-6, "d_x": 1e-3}},
            "sensors": {"channels": list(MOCAP)},
        },
    )
    r = cli_in_process(capsys, "run", str(path), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "controller: unknown state 'd_x'" in r.stderr


# ---- a translation and a turn together, with latency (the envelope issue) --------------------------
# fig11_output_mpc_realistic_noise on the physical preset at 10 Hz with 200 ms latency, the step at
# 1 s inside the first wind window. Measured before the fix: the 1 rad yaw step alone diverged on seeds
# 1-3 (gamma beyond its bound at 6.5-8.7 s), the (0.7, -0.7) m step fell or diverged on every seed at
# 6.4-8.6 s, and the runs that balanced sank 0.35-0.6 m; after it: peak 10-12 deg, altitude error
# <= 6 cm, x and y within 1 cm of the step (to the noise), on seeds 0-3.
def _combined(step: dict, latency=2, seed=1, duration_s=20.0, **controller):
    from quadpend.apps import envelope as E

    d = E.output_mpc_case(
        "physical",
        10,
        latency,
        0.0,
        seed,
        duration_s=duration_s,
        setpoints=[{"at_s": 1.0, **step}],
        windows=[[1.0, 2.0], [10.0, 15.0]],
    )
    d["controller"].update(controller)
    return d


def _estimation_rms(tr, name, until_s=6.0):
    k = tr.tc_s < until_s
    return float(
        np.sqrt(np.mean((tr.x_hat[k, STATES.index(name)] - tr.x_true[tr.ctrl_index(), STATES.index(name)][k]) ** 2))
    )


@pytest.mark.parametrize(
    "step",
    [{"x": 1.0, "alpha": 1.0}, {"x": 1.0, "alpha": 2.5}, {"x": 0.7, "y": -0.7}, {"alpha": 1.0}],
    ids=["x1-yaw1", "x1-yaw2.5", "xy-diagonal", "yaw1"],
)
def test_a_translation_and_a_turn_together_balance_with_200ms_latency(step):
    from quadpend.core.rotations import wrap_angle
    from quadpend.pipeline import simulate

    res = simulate(_combined(step))
    m, tr = res.metrics, res.trajectory
    assert m["status"] == "ok", m["message"]
    assert m["peak_pendulum_angle_deg"] < 15.0 and m["max_abs_error"]["z"] < 0.1
    # settled to the noise (the 0.2 mm mocap noise predicted 200 ms ahead moves x by ~6 mm rms)
    assert m["final_abs_error"]["x"] < 0.02 and m["final_abs_error"]["y"] < 0.02
    assert abs(wrap_angle(tr.state("alpha")[-1] - step.get("alpha", 0.0))) < 0.01
    assert m["wind_windows"][1]["end_error_m"] < 0.02  # offset-free under the second window


def test_the_filter_keeps_the_unmeasured_yaw_and_climb_rates_in_a_diagonal_step():
    """The root cause (controllers/estimation/propagation.py), without sensor noise: through the (0.7, -0.7) m step
    the filter's yaw rate and climb rate (neither is measured) stay within 0.01 of the truth on the
    nonlinear model; on the hover model they were off by 0.21 rad/s and 0.31 m/s rms (about the true
    rates themselves), and with 200 ms of latency the loop fell."""
    from quadpend.pipeline import simulate

    quiet = _combined({"x": 0.7, "y": -0.7}, seed=0, duration_s=12.0)
    quiet["sensors"]["noise_std"] = {}
    res = simulate(quiet)
    assert res.metrics["status"] == "ok", res.metrics["message"]
    assert _estimation_rms(res.trajectory, "alphadot") < 0.01 and _estimation_rms(res.trajectory, "zdot") < 0.01
    quiet["controller"]["prediction_model"] = "linear"
    res = simulate(quiet)
    assert res.metrics["status"] in ("fell", "diverged")
    assert _estimation_rms(res.trajectory, "alphadot") > 0.1 and _estimation_rms(res.trajectory, "zdot") > 0.1


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_on_the_hover_model_the_latency_prediction_ends_in_the_frame_of_the_heading_it_reaches(seed):
    """The commands in flight land at the heading the vehicle then has: the estimate is predicted
    through them period by period, each ending in the frame of its new heading, and the targets and
    the QP work in the last one. Predicted in the frame of the heading now (~0.1 rad behind in the
    0.5 rad/s turn), the 1 rad yaw step alone diverged on these seeds (gamma beyond its bound at
    6.5-8.7 s), on the hover model as on the nonlinear one."""
    from quadpend.pipeline import simulate

    m = simulate(_combined({"alpha": 1.0}, seed=seed, duration_s=12.0, prediction_model="linear")).metrics
    assert m["status"] == "ok", m["message"]
    assert m["peak_pendulum_angle_deg"] < 15.0 and m["final_abs_error"]["alpha"] < 0.01
