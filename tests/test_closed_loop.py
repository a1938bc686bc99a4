"""The closed-loop runner, sensors, disturbances, references, LQR and metrics (issue 3)."""

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

import quadpend
from helpers import REPO, write_yaml
from quadpend.controllers import registry
from quadpend.controllers.design.context import weight_matrix
from quadpend.controllers.design.gains import dlqr
from quadpend.controllers.lqr import saturate
from quadpend.controllers.models.linear import discretize, hover_model
from quadpend.core.layout import INPUTS, STATES
from quadpend.pipeline import build, run
from quadpend.plant.disturbances import Gusts
from quadpend.plant.sensors import SensorSuite
from quadpend.sim.metrics import compute_metrics
from quadpend.sim.runner import Episode
from quadpend.sim.scenario import scenario_from_dict

S = STATES.index


def _run(d: dict):
    scn = scenario_from_dict(d)
    setup = build(scn)
    tr = run(setup)
    return scn, setup, tr, compute_metrics(tr, scn.constraints, setup.reference.step_times())


# ---- LQR -----------------------------------------------------------------------------------
def test_lqr_cost_equals_x0_P_x0(paper):
    """On the linear model the closed-loop LQR cost is x0' P x0 (dm_control's analytic test)."""
    dm = discretize(hover_model(paper), 0.1)
    Q, R = 10 * np.eye(16), 0.1 * np.eye(4)
    g = dlqr(dm, Q, R)
    x0 = STATES.vector({"r": 0.01, "x": 0.2, "alpha": 0.1})
    x, cost = x0.copy(), 0.0
    for _ in range(3000):
        u = -g.K @ x
        cost += x @ Q @ x + u @ R @ u
        x = dm.A @ x + dm.B @ u
    assert cost == pytest.approx(x0 @ g.P @ x0, rel=1e-9)


def test_lqr_on_mujoco_matches_the_linear_prediction(paper):
    """From the paper's small offset the MuJoCo loop follows the linear closed loop to ~1e-4."""
    _, setup, tr, m = _run({"x0": {"r": 0.01, "x": 0.2}, "timing": {"duration_s": 10}})
    assert m["status"] == "ok" and m["max_abs_input_N"] < 0.1
    dm = setup.context.discrete_model()
    K = setup.controller.gain.K
    x = setup.x0.copy()
    worst = 0.0
    for i in tr.ctrl_index():
        worst = max(worst, np.abs(tr.x_true[i] - x).max())
        x = dm.A @ x + dm.B @ (-K @ x)
    assert worst < 1e-3, worst
    assert np.abs(tr.x_true[-1]).max() < 1e-3


def test_weights_by_name_and_scale():
    W = weight_matrix({"scale": 2.0, "r": 50.0}, STATES)
    assert W[S("r"), S("r")] == 50 and W[S("x"), S("x")] == 2 and np.count_nonzero(W - np.diag(np.diag(W))) == 0
    assert np.array_equal(weight_matrix(0.1, INPUTS), 0.1 * np.eye(4))


def test_unknown_controller_lists_the_registry():
    with pytest.raises(KeyError, match="available: adaptive_mpc, external, lqr, mpc, nmpc, output_mpc, saturated_lqr"):
        registry.get("pid")


def test_saturation_modes():
    lo, hi = -np.full(4, 0.1), np.full(4, 0.1)
    u = np.array([0.3, -0.05, 0.0, 0.15])
    assert np.allclose(saturate(u, lo, hi, "clip"), [0.1, -0.05, 0.0, 0.1])
    s = saturate(u, lo, hi, "scale")
    assert np.allclose(s, u / 3) and np.abs(s).max() == pytest.approx(0.1)


# ---- runner: ZOH, clipping, latency, termination --------------------------------------------
def test_command_is_clipped_and_both_are_logged():
    _, setup, tr, m = _run({"x0": {"r": 0.04}, "timing": {"duration_s": 3}})
    over = np.abs(tr.u_cmd_N) > 0.1 + 1e-12
    assert over.any(), "this start state must ask for more than the band"
    assert np.all(np.abs(tr.u_applied_N) <= 0.1 + 1e-12)
    np.testing.assert_allclose(tr.u_applied_N, np.clip(tr.u_cmd_N, -0.1, 0.1))
    np.testing.assert_allclose(tr.thrust_cmd_N, setup.params.hover_thrust_N + tr.u_applied_N)
    # the fraction of control steps with a rotor on the band, counted here from the applied inputs
    on_band = (np.abs(tr.u_applied_N) >= 0.1 - 1e-9).any(axis=1)
    assert 0 < on_band.mean() < 1 and m["saturated_fraction"] == pytest.approx(on_band.mean(), abs=1e-12)


def test_zero_order_hold_over_substeps():
    """Between control instants the thrust is constant: replaying each control period by hand in
    MuJoCo (its state at the control instant, the held thrust, one mj_step at a time) gives every
    physics step of the trajectory bit for bit, with MuJoCo's ctrl equal to the held command."""
    setup = build(scenario_from_dict({"x0": {"r": 0.02}, "timing": {"duration_s": 0.3}}))
    tr = run(setup)
    m, spc = setup.plant.model, setup.steps_per_ctrl
    d = mujoco.MjData(m)
    assert tr.qpos.shape[0] == setup.n_ctrl * spc + 1
    for k in range(setup.n_ctrl):
        n0 = k * spc
        d.qpos[:], d.qvel[:] = tr.qpos[n0], tr.qvel[n0]
        d.ctrl[:] = tr.thrust_cmd_N[k]
        d.time = tr.t_s[n0]
        for n in range(n0, n0 + spc):
            mujoco.mj_step(m, d)
            np.testing.assert_array_equal(d.ctrl, tr.thrust_cmd_N[k])
            # what the rotors made over this step: MuJoCo's actuator force (no lag: the command) times the gear
            np.testing.assert_array_equal(tr.thrust_N[n], d.actuator_force * m.actuator_gear[:, 2])
            np.testing.assert_array_equal(d.qpos, tr.qpos[n + 1])
            np.testing.assert_array_equal(d.qvel, tr.qvel[n + 1])


@pytest.mark.parametrize("case", ["faults_and_wind", "mujoco_warning"])
def test_rollout_runs_equal_single_steps(monkeypatch, case):
    """Runs of constant-input physics steps go to MuJoCo's rollout in C, short runs (turbulence that
    changes every step, a fault onset between control instants) step in Python: the trajectory is
    bit-identical to stepping every physics step in Python, also when MuJoCo warns mid-period (a
    rollout stops at a warning; the runner then steps that period one by one)."""
    import quadpend.sim.runner as runner

    if case == "faults_and_wind":
        d = {
            "model": {"preset": "physical", "overrides": {"motor_tau_s": 0.015}},
            "seed": 4,
            "timing": {"duration_s": 3.0, "ctrl_dt_s": 0.02, "latency_steps": 1},
            "x0": {"alpha": 0.7, "r": 0.01},
            "faults": [
                {"type": "rotor_loss", "rotor": 2, "effectiveness": 0.9, "at_s": 1.0},
                {"type": "thrust_bias", "rotor": 3, "bias_N": 0.05, "at_s": 1.003, "until_s": 1.5},
            ],
            "disturbances": [
                {"type": "step", "force_N": {"x": 0.2}, "at_s": 0.507, "until_s": 2.011},
                {"type": "gust", "std_N": {"y": 0.05}, "tau_s": 0.5, "start_s": 2.2},
            ],
        }
    else:  # a 1e12 N push makes MuJoCo's accelerations blow up 3 steps into a period
        d = {
            "x0": {"r": 0.01},
            "timing": {"duration_s": 2.0},
            "disturbances": [{"type": "step", "force_N": {"x": 1e12}, "at_s": 1.006, "until_s": 1.02}],
        }
    fast = run(build(scenario_from_dict(d)))
    monkeypatch.setattr(runner, "ROLLOUT_MIN_STEPS", 10**9)
    slow = run(build(scenario_from_dict(d)))
    assert fast.status == slow.status and fast.message == slow.message
    assert fast.status == ("ok" if case == "faults_and_wind" else "diverged"), fast.message
    for a, b in [
        (fast.qpos, slow.qpos),
        (fast.qvel, slow.qvel),
        (fast.u_applied_N, slow.u_applied_N),
        (fast.force_W, slow.force_W),
    ]:
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("how", ["ok", "fell", "bound"])
def test_the_episode_state_is_the_plant_state_at_every_instant(how):
    """The runner computes each period's last state once (for the fall check and the next
    observation): it is what MuJoCo holds, bit for bit, at every control instant and after the run
    ends inside a period."""
    d = {
        "x0": {"r": 0.01, "x": 0.2, "alpha": 2.0},
        "timing": {"duration_s": 2.0, "ctrl_dt_s": 0.02},
        "seed": 3,
        "sensors": {"noise_std": 0.001},
        "disturbances": [{"type": "gust", "std_N": {"y": 0.05}, "tau_s": 0.3}],
    }
    if how == "fell":
        d.update(x0={"r": 0.3}, controller={"type": "lqr"})
    if how == "bound":
        d["termination"] = {"max_abs": {"x": 0.1}}
        d["x0"] = {"x": 0.0, "xdot": 0.5}
    setup = build(scenario_from_dict(d))
    ep, ctrl = Episode(setup), setup.controller
    ctrl.reset()
    while not ep.done:
        assert ep.state().tolist() == setup.plant.state().tolist()
        obs = ep.observe()
        if obs is None:
            break
        assert obs[0].y.tolist() != ep.state().tolist()  # (the sensors are noisy: a state, not a copy)
        ep.apply(ctrl.step(*obs).u_N)
    assert ep.status == how if how != "bound" else ep.status == "diverged", ep.message
    assert ep.state().tolist() == setup.plant.state().tolist()
    assert ep.state().tolist() == ep.trajectory().x_true[-1].tolist()


def test_a_controller_cannot_unfreeze_what_later_instants_share():
    """The setpoint of a segment and the all-valid mask are shared between instants (one array each):
    a controller that turns writing back on gets numpy's error, the run ends as ``error``, and the
    record is what the reference and the sensors gave."""

    class Unfreezer:
        def __init__(self, what):
            self.what, self.k = what, 0

        def reset(self):
            self.k = 0

        def step(self, meas, ref):
            self.k += 1
            if self.k == 3:
                arr = ref.x_ref if self.what == "x_ref" else meas.valid
                arr.flags.writeable = True
                arr[0] = 0.3
            return quadpend.Command(np.zeros(4))

    for what in ("x_ref", "valid"):
        setup = build(
            scenario_from_dict({"timing": {"duration_s": 1.0}, "references": {"setpoints": [{"at_s": 0.5, "x": 0.5}]}}),
            controller=Unfreezer(what),
        )
        tr = run(setup)
        assert tr.status == "error" and "WRITEABLE" in tr.message, tr.message
        assert tr.x_ref[:, STATES.index("x")].tolist() == [0.0, 0.0] and tr.valid.all()  # (the third step raised)
        assert setup.reference.at(0.2).x_ref[0] == 0.0 and setup.sensors.measure(0.0, np.zeros(16)).valid.all()


def test_what_later_instants_share_cannot_be_unfrozen_through_its_base():
    """An audit un-froze the shared arrays through ``.base`` (a view of a read-only array that owned
    its memory): they now live on immutable memory, refused at every level."""
    setup = build(
        scenario_from_dict({"timing": {"duration_s": 0.3}, "references": {"setpoints": [{"at_s": 0.1, "x": 0.5}]}})
    )
    shared = [
        setup.reference.at(0.0).x_ref,
        setup.reference.at(0.2).x_ref,
        setup.sensors.measure(0.0, np.zeros(16)).valid,
    ]
    import copy
    import pickle

    ref2, sens2 = pickle.loads(pickle.dumps(setup.reference)), copy.deepcopy(setup.sensors)  # (copies stay immutable)
    shared += [ref2.at(0.0).x_ref, ref2.at(0.2).x_ref, sens2.measure(0.0, np.zeros(16)).valid]
    for arr in shared:
        a = arr
        while a is not None and isinstance(a, np.ndarray):
            with pytest.raises(ValueError):
                a.flags.writeable = True
            a = a.base


def test_a_controller_that_reuses_its_buffers_gets_what_it_returned_recorded_and_applied():
    """A controller that returns the same command array and the same diagnostics dict every step,
    rewriting them in place: the latency queue and the record hold what each step returned (an audit:
    the queue followed the buffer, and every diagnostic read as the last step's)."""

    class Reuser:
        def __init__(self, inner):
            self.inner, self.u, self.info, self.arr = inner, np.zeros(4), {}, np.zeros(2)

        def reset(self):
            self.inner.reset()

        def step(self, meas, ref):
            cmd = self.inner.step(meas, ref)
            self.u[:] = cmd.u_N
            self.arr[:] = meas.t_s, -meas.t_s
            self.info["t"] = meas.t_s
            self.info["pair"] = self.arr
            return quadpend.Command(self.u, self.info)

    d = {"x0": {"r": 0.01, "x": 0.2}, "timing": {"duration_s": 2.0, "latency_steps": 2}}
    fresh = run(build(scenario_from_dict(d)))
    setup = build(scenario_from_dict(d))
    setup.controller = Reuser(setup.controller)
    reused = run(setup)
    assert reused.status == fresh.status and np.array_equal(reused.x_true, fresh.x_true)
    np.testing.assert_array_equal(
        reused.u_applied_N[2:], np.clip(reused.u_cmd_N[:-2], reused.u_lower_N, reused.u_upper_N)
    )
    np.testing.assert_array_equal(reused.info["t"], reused.tc_s)
    np.testing.assert_array_equal(reused.info["pair"], np.column_stack([reused.tc_s, -reused.tc_s]))


def test_a_controller_unfreezing_its_own_measurement_changes_nothing_kept():
    """``meas.y`` is the controller's own copy: written into after un-freezing it (deliberately), it
    changes neither the record nor what dropout holds for later instants."""

    class Scribbler:
        def __init__(self, inner):
            self.inner = inner

        def reset(self):
            self.inner.reset()

        def step(self, meas, ref):
            cmd = self.inner.step(meas, ref)
            meas.y.flags.writeable = True
            meas.y[:] = 5.0
            return cmd

    d = {
        "x0": {"r": 0.01, "x": 0.2},
        "timing": {"duration_s": 3.0},
        "seed": 2,
        "sensors": {"noise_std": 0.001, "dropout_prob": 0.3},
        "controller": {"type": "output_mpc"},
    }
    base = run(build(scenario_from_dict(d)))
    setup = build(scenario_from_dict(d))
    setup.controller = Scribbler(setup.controller)
    tr = run(setup)
    assert tr.status == base.status and np.array_equal(tr.y, base.y) and np.array_equal(tr.x_true, base.x_true)


@pytest.mark.parametrize("where", ["disturbance", "fault at the period's start", "fault inside the period"])
def test_an_exception_inside_a_period_ends_the_run_as_error_with_its_data(monkeypatch, where):
    """A bug in a disturbance or a fault model (here an injected RuntimeError at 1.0 s or 1.034 s)
    never escapes ``run``: the run ends as ``error`` at the last state kept, MuJoCo is put back there,
    and the trajectory keeps what was simulated (an audit: it escaped quadpend.simulate)."""
    d = {"x0": {"r": 0.01, "x": 0.2}, "timing": {"duration_s": 2.0}}
    if where == "disturbance":
        d["disturbances"] = [{"type": "gust", "std_N": {"x": 0.02}}]
    else:  # (a fault's model is called at each period's start, and at its own onset: 1.034 s, step 517)
        d["faults"] = [{"type": "thrust_bias", "rotor": 1, "bias_N": 0.01, "at_s": 0.5 if "start" in where else 1.034}]
    setup = build(scenario_from_dict(d))
    at = 500 if where == "fault at the period's start" else 517
    if where == "disturbance":
        obj, name = setup.disturbances, "segment"
    else:
        obj, name = setup.faults, "actuation"
    orig = getattr(obj, name)

    def broken(n, *a, **k):
        if n == at:
            raise RuntimeError("injected")
        return orig(n, *a, **k)

    monkeypatch.setattr(obj, name, broken)
    tr = run(setup)
    assert tr.status == "error" and "RuntimeError" in tr.message and "injected" in tr.message, tr.message
    assert tr.tc_s.size == 10 and tr.t_s[-1] == pytest.approx(1.0)
    assert setup.plant.state().tolist() == tr.x_true[-1].tolist()
    ep, ctrl = Episode(setup), setup.controller  # the same through the Episode: it ends, then raises
    ctrl.reset()
    with pytest.raises(RuntimeError):
        while not ep.done:
            ep.apply(ctrl.step(*ep.observe()).u_N)
    assert ep.done and ep.status == "error" and ep.k == 10 and len(ep.infos) == 10


@pytest.mark.parametrize("u", [0.01, [[0.01, 0.0, 0.0, -0.01]]])
def test_episode_apply_broadcasts_a_command_as_numpy_does(u):
    """Driving ``Episode`` directly (the env's code path): a scalar or a (1, 4) row is broadcast to the
    four rotors, as before the per-period path went to plain floats."""
    ep = Episode(build(scenario_from_dict({"timing": {"duration_s": 0.3}})))
    ep.observe()
    ep.apply(u)
    assert ep.status == "ok" and ep.u_app[0].tolist() == np.broadcast_to(np.asarray(u, float), (1, 4))[0].tolist()


def test_an_interrupt_inside_a_period_puts_mujoco_back_at_the_last_state_kept(monkeypatch):
    """Ctrl-C lands where it lands; here inside the physics of the 6th period: the run ends as
    ``interrupted`` and MuJoCo holds the trajectory's last state, not the half-stepped one."""
    setup = build(scenario_from_dict({"x0": {"r": 0.01, "x": 0.2}, "timing": {"duration_s": 2.0}}))
    advance, calls = Episode._advance, []

    def interrupted(self, n, stop):
        advance(self, n, stop)  # MuJoCo has stepped the period
        calls.append(n)
        if len(calls) == 6:
            raise KeyboardInterrupt
        return None

    monkeypatch.setattr(Episode, "_advance", interrupted)
    tr = run(setup)
    assert tr.status == "interrupted" and tr.tc_s.size == 5 and tr.t_s[-1] == pytest.approx(0.5)
    assert setup.plant.state().tolist() == tr.x_true[-1].tolist()
    # driving the Episode directly, the interrupt reaches the caller; the episode has ended consistently
    calls.clear()
    ep, ctrl = Episode(setup), setup.controller
    ctrl.reset()
    with pytest.raises(KeyboardInterrupt):
        while not ep.done:
            ep.apply(ctrl.step(*ep.observe()).u_N, {"k": float(ep.k)})
    assert ep.done and ep.status == "interrupted" and ep.k == 5 and len(ep.infos) == 5
    assert ep.state().tolist() == setup.plant.state().tolist() == ep.trajectory().x_true[-1].tolist()


def test_latency_delays_the_command():
    """One control period (0.1 s) of latency topples the paper's LQR when the design ignores it
    (``compensate_latency: false``): the pendulum's unstable pole (~4.2 rad/s) leaves no phase margin.
    Predicting the state through the command in flight (the default) balances it again."""
    _, _, _tr0, m0 = _run({"x0": {"r": 0.01}, "timing": {"duration_s": 5}})
    blind = {"type": "lqr", "compensate_latency": False}
    _, _, tr1, m1 = _run({"x0": {"r": 0.01}, "timing": {"duration_s": 5, "latency_steps": 1}, "controller": blind})
    assert np.all(tr1.u_applied_N[0] == 0)
    np.testing.assert_allclose(tr1.u_applied_N[1:], np.clip(tr1.u_cmd_N[:-1], -0.1, 0.1))
    assert m0["status"] == "ok" and m1["status"] == "fell"
    _, _, tr2, m2 = _run({"x0": {"r": 0.01}, "timing": {"duration_s": 5, "latency_steps": 1}})
    np.testing.assert_allclose(tr2.u_applied_N[1:], np.clip(tr2.u_cmd_N[:-1], -0.1, 0.1))
    assert m2["status"] == "ok" and m2["final_abs_error"]["r"] < 1e-3


def test_fall_ends_the_run_with_status():
    _, _, tr, m = _run({"x0": {"r": 0.08}, "timing": {"duration_s": 10}, "controller": {"type": "saturated_lqr"}})
    assert m["status"] == "fell" and "pendulum beyond 50 deg" in m["message"]
    assert tr.duration_s < 5 and m["peak_pendulum_angle_deg"] > 50


def test_divergence_ends_the_run_with_status():
    _, _, _tr, m = _run(
        {
            "x0": {"beta": 0.3},
            "timing": {"duration_s": 10},
            "controller": {"type": "saturated_lqr", "saturation": "scale"},
        }
    )
    assert m["status"] == "diverged" and "beta beyond its bound" in m["message"]


def test_bad_controller_output_is_an_error_status():
    scn = scenario_from_dict({"x0": {"r": 0.01}, "timing": {"duration_s": 1}})
    setup = build(scn)
    setup.controller.gain = type(setup.controller.gain)(setup.controller.gain.K * np.nan, setup.controller.gain.P)
    tr = run(setup)
    assert tr.status == "error" and "non-finite" in tr.message and tr.tc_s.size == 0


# ---- determinism ---------------------------------------------------------------------------
NOISY = {
    "x0": {"r": 0.01, "x": 0.2},
    "timing": {"duration_s": 3},
    "seed": 3,
    "sensors": {"noise_std": 0.001, "dropout_prob": 0.05},
    "disturbances": [{"type": "gust", "std_N": {"x": 0.02, "y": 0.02}, "tau_s": 0.3}],
}
VOLATILE = {"wall_time_s", "real_time_factor", "compute_ms", "deadline_misses"}


def _stable(m):
    return {k: v for k, v in m.items() if k not in VOLATILE}


def test_same_seed_same_metrics_and_trajectory():
    _, _, a, ma = _run(NOISY)
    _, _, b, mb = _run(NOISY)
    assert _stable(ma) == _stable(mb)
    assert np.array_equal(a.x_true, b.x_true) and np.array_equal(a.y, b.y)


def test_different_seed_different_noise():
    _, _, a, ma = _run(NOISY)
    _, _, b, mb = _run({**NOISY, "seed": 4})
    assert not np.allclose(a.y, b.y) and not np.allclose(a.force_W, b.force_W)
    assert _stable(ma) != _stable(mb)


def test_adding_a_disturbance_keeps_the_sensor_noise_stream():
    _, _, a, _ = _run({**NOISY, "disturbances": []})
    _, _, b, _ = _run(NOISY)
    clean_a = a.y[0] - a.x_true[0]
    clean_b = b.y[0] - b.x_true[0]
    np.testing.assert_array_equal(clean_a, clean_b)  # the first sample precedes any wind effect


# ---- sensors, disturbances, references ------------------------------------------------------
def test_sensor_noise_bias_and_dropout_statistics():
    names = ("x", "beta", "omega_y")
    rng = np.random.default_rng(0)
    sens = SensorSuite(names, np.array([0.01, 0.0, 0.002]), np.array([0.0, 0.05, 0.0]), 0.1, rng)
    x = STATES.vector({"x": 1.0, "beta": 0.1, "betadot": 0.3})
    Y, V = [], []
    for k in range(20000):
        mm = sens.measure(k * 0.1, x)
        Y.append(mm.y)
        V.append(mm.valid)
    Y, V = np.array(Y), np.array(V)
    assert 1 - V.mean() == pytest.approx(0.1, abs=0.01)
    fresh = V[:, 0]
    assert Y[fresh, 0].std() == pytest.approx(0.01, rel=0.03) and Y[fresh, 0].mean() == pytest.approx(1.0, abs=5e-4)
    assert np.all(Y[:, 1] == pytest.approx(0.15))  # noiseless channel: value + bias
    # gyro measures the body rate: omega_y = cos(gamma) betadot + ... = 0.3 at gamma = 0
    assert Y[V[:, 2], 2].mean() == pytest.approx(0.3, abs=1e-4)
    held = np.nonzero(~V[1:, 0])[0] + 1
    assert np.all(Y[held, 0] == Y[held - 1, 0])


def test_gusts_have_the_stated_statistics():
    g = Gusts(np.array([0.1, 0.0, 0.05]), 0.5, np.array([0.2, 0, 0]), 0.0, None, np.random.default_rng(1))
    g.bind(0.02)  # advanced once per (here 20 ms) physics step
    F = np.array([g.segment(k)[0] for k in range(100000)])
    assert F[:, 0].mean() == pytest.approx(0.2, abs=0.01) and F[:, 0].std() == pytest.approx(0.1, rel=0.05)
    assert np.all(F[:, 1] == 0) and F[:, 2].std() == pytest.approx(0.05, rel=0.05)
    lag = round(0.5 / 0.02)  # autocorrelation e^-1 at one correlation time
    c = np.corrcoef(F[:-lag, 0], F[lag:, 0])[0, 1]
    assert c == pytest.approx(math.exp(-1), abs=0.03)


def test_wind_windows_reach_the_plant_and_push_it():
    _, _, tr, _ = _run(
        {
            "timing": {"duration_s": 3},
            "disturbances": [{"type": "wind", "force_N": {"x": 0.05}, "windows": [[1.0, 2.0]]}],
        }
    )
    on = (tr.t_s >= 1.0) & (tr.t_s < 2.0)
    assert np.all(tr.force_W[on, 0] == 0.05) and np.all(tr.force_W[~on & (tr.t_s < 2.99), 0] == 0)
    i1 = np.searchsorted(tr.t_s, 1.3)
    assert tr.state("xdot")[i1] > 0 and tr.state("rdot")[i1] < 0  # wind: +F/M on x'', -F/M on r''


def test_setpoint_step_is_tracked_and_scored():
    _, _, tr, m = _run(
        {"timing": {"duration_s": 12}, "references": {"setpoints": [{"at_s": 2.0, "x": 0.5, "alpha": 0.1}]}}
    )
    assert m["status"] == "ok"
    assert tr.state("x")[-1] == pytest.approx(0.5, abs=2e-3) and tr.state("alpha")[-1] == pytest.approx(0.1, abs=1e-3)
    (step,) = m["steps"]
    assert step["at_s"] == 2.0 and set(step["states"]) == {"x", "alpha"}
    assert 0 < step["settling_time_s"]["x"] < 8


def test_circle_reference():
    scn = scenario_from_dict(
        {
            "timing": {"duration_s": 4},
            "references": {
                "circle": {
                    "radius_m": 1.0,
                    "omega_radps": {"ramp": {"start": 0.0, "end": 1.0, "t1_s": 2.0}},
                    "altitude_m": 0.5,
                }
            },
        }
    )
    ref = build(scn).reference
    for t in (0.0, 1.0, 3.0):
        r = ref.at(t)
        assert np.hypot(r.x_ref[S("x")], r.x_ref[S("y")]) == pytest.approx(1.0)
        assert r.x_ref[S("z")] == 0.5
    assert ref.at(3.0).extras["theta_rad"] == pytest.approx(1.0 + 1.0, abs=1e-6)  # 1 rad during the ramp, then 1 rad/s
    r = ref.at(3.0)
    assert np.hypot(r.x_ref[S("xdot")], r.x_ref[S("ydot")]) == pytest.approx(1.0)


# ---- CLI robustness ------------------------------------------------------------------------
def test_diverging_run_keeps_recording_and_metrics(tmp_path):
    import json

    from helpers import cli

    path = write_yaml(
        tmp_path,
        {
            "name": "div",
            "x0": {"beta": 0.3},
            "timing": {"duration_s": 10},
            "controller": {"type": "saturated_lqr", "saturation": "scale"},
        },
    )
    r = cli("run", str(path), "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "div.metrics.json").read_text())
    assert m["status"] == "diverged"
    from rerun.chunk import RrdReader

    assert "/world/vehicle" in RrdReader(str(tmp_path / "div.rrd")).store().schema().entity_paths()


def _wait_for_cpu(pid: int, cpu_s: float, timeout_s: float = 120.0) -> None:
    """Until process ``pid`` has used ``cpu_s`` of CPU time (its start-up takes ~2-3 s of CPU; on a
    loaded machine far more wall time, so a wall-clock sleep would interrupt the imports instead)."""
    tick = os.sysconf("SC_CLK_TCK")
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        if (int(fields[11]) + int(fields[12])) / tick >= cpu_s:  # utime + stime
            return
        time.sleep(0.2)


def test_ctrl_c_keeps_what_was_recorded(tmp_path):
    import json

    path = write_yaml(
        tmp_path, {"name": "long", "x0": {"r": 0.01}, "timing": {"duration_s": 6000}}
    )  # (3e6 steps: fits)
    p = subprocess.Popen(
        [sys.executable, "-m", "quadpend.apps.cli", "run", str(path), "--out", str(tmp_path)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # Ctrl-C's default even where this test runs in the background (a shell without job control
        # starts background jobs with SIGINT ignored, and a child would inherit that)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    _wait_for_cpu(p.pid, 6.0)  # past start-up (imports, model compile): the run loop is going
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, out + err
    assert "Traceback" not in err
    m = json.loads((tmp_path / "long.metrics.json").read_text())
    assert m["status"] == "interrupted" and 0 < m["sim_time_s"] < 20000
    from rerun.chunk import RrdReader

    rows = sum(
        c.num_rows
        for c in RrdReader(str(tmp_path / "long.rrd")).store().stream().filter(is_static=False)
        if c.entity_path == "/states/x/true"
    )
    assert rows == round(m["sim_time_s"] * 50) + 1


# ---- where a run ends (an independent audit: a diverging run lost its metrics to NaN rows) ----------
def test_a_diverging_run_ends_at_the_step_mujoco_warns_on_with_finite_metrics():
    """A 1e12 N push at 0.503 s (between control instants): the run ends as diverged at the physics step
    where MuJoCo reports bad accelerations, its trajectory stops at that (finite) state and its metrics
    are numbers, not nulls."""
    from quadpend.sim.score import score

    setup = build(
        scenario_from_dict(
            {
                "model": {"preset": "physical"},
                "x0": {"r": 0.01, "x": 0.2},
                "timing": {"duration_s": 3.0},
                "disturbances": [{"type": "step", "at_s": 0.503, "force_N": {"x": 1e12}}],
            }
        )
    )
    tr = run(setup)
    assert tr.status == "diverged" and "bad accelerations at t = 0.504 s" in tr.message, tr.message
    assert tr.t_s[-1] == pytest.approx(0.504) and np.isfinite(tr.x_true).all()
    m = score(setup, tr)
    assert m["peak_pendulum_angle_deg"] is not None and all(v is not None for v in m["final_abs_error"].values())


@pytest.mark.parametrize("ctrl_dt_s", [0.1, 0.02])
def test_a_fall_and_a_bound_end_the_run_at_the_physics_step_they_happen(ctrl_dt_s):
    """The fall and the termination bounds are checked every control period, and the run ends at the
    first physics step past them, whatever the control rate: the trajectory's last state is past the
    limit and the one before it is not."""
    from quadpend.plant.mapping import pendulum_cos_tilt

    base = {
        "model": {"preset": "physical"},
        "x0": {"r": 0.01, "x": 0.2},
        "timing": {"duration_s": 3.0, "ctrl_dt_s": ctrl_dt_s},
    }
    push = {"disturbances": [{"type": "step", "at_s": 0.5, "force_N": {"x": 3.0}}]}
    setup = build(scenario_from_dict({**base, **push, "termination": {"max_abs": {"x": 0.3}}}))
    tr = run(setup)
    assert tr.status == "diverged" and "x beyond its bound" in tr.message
    x = tr.state("x")
    assert abs(x[-1]) > 0.3 >= np.abs(x[:-1]).max() and f"t = {round(tr.t_s[-1], 6):g} s" in tr.message
    from quadpend.core.interface import Command

    class Hover:  # holds the hover thrust: the pendulum falls freely from its 5 cm offset
        def reset(self):
            pass

        def step(self, meas, ref):
            return Command(np.zeros(4))

    setup = build(scenario_from_dict({**base, "x0": {"r": 0.05}}), controller=Hover())
    tr = run(setup)
    cos_fall = math.cos(math.radians(setup.scenario.termination.max_pendulum_angle_deg))
    c = pendulum_cos_tilt(setup.plant.map, tr.qpos)
    assert tr.status == "fell" and c[-1] < cos_fall <= c[:-1].min(), (tr.message, c[-3:])
    assert f"t = {round(tr.t_s[-1], 6):g} s" in tr.message


def test_the_peak_pendulum_angle_goes_past_90_degrees_with_a_limit_beyond_it():
    """With termination.max_pendulum_angle_deg 120 the run ends past 120 deg, and the metric says so
    (the pendulum below its pivot; it read 89.99 deg before)."""
    from quadpend.core.interface import Command
    from quadpend.sim.score import score

    class Hover:
        def reset(self):
            pass

        def step(self, meas, ref):
            return Command(np.zeros(4))

    setup = build(
        scenario_from_dict(
            {
                "model": {"preset": "physical"},
                "x0": {"r": 0.05},
                "timing": {"duration_s": 5.0},
                "termination": {"max_pendulum_angle_deg": 120, "max_abs": {"beta": 10.0, "gamma": 10.0}},
            }
        ),
        controller=Hover(),
    )
    tr = run(setup)
    m = score(setup, tr)
    assert tr.status == "fell" and "120 deg" in tr.message, tr.message
    assert 120.0 < m["peak_pendulum_angle_deg"] < 125.0


def test_a_fall_between_two_control_instants_is_seen():
    """The pendulum passes the limit and comes back inside one control period (Fig 4's MPC peaks at
    6.845 deg at 0.29 s; the 0.3 s instant reads 6.839): the fall is checked at every physics step (the
    pendulum's axis is a MuJoCo sensor a rollout returns per step), so a 6.842 deg limit ends the run at
    0.284 s, the first step past it; the audit that found it saw status ok."""
    import quadpend

    free = quadpend.simulate("paper/fig4_mpc_outside_xf", overrides={"timing.duration_s": 1.0})
    peak = free.metrics["peak_pendulum_angle_deg"]
    limit = peak - 0.003
    r = quadpend.simulate(
        "paper/fig4_mpc_outside_xf", overrides={"timing.duration_s": 1.0, "termination.max_pendulum_angle_deg": limit}
    )
    assert r.metrics["status"] == "fell" and r.trajectory.t_s[-1] % 0.1 > 1e-9  # inside a period
    n = r.trajectory.t_s.size
    assert np.array_equal(r.trajectory.qpos, free.trajectory.qpos[:n])  # the same run, cut where it passed


def test_a_bound_crossed_in_the_last_control_period_ends_the_run():
    """No control instant follows the last period, so its bounds are checked when the run ends (an audit's
    case: x reached 0.57 m past a 0.45 m bound in the final period and the run said ok); the env reports
    it as terminated, not truncated."""
    import quadpend
    import quadpend.envs as E

    over = {"timing.duration_s": 0.5, "x0.x": 0.0, "x0.xdot": 1.0, "termination.max_abs": {"x": 0.45}}
    r = quadpend.simulate("lqr_hover", overrides=over)
    x = r.trajectory.state("x")
    assert r.metrics["status"] == "diverged" and "x beyond its bound" in r.metrics["message"]
    assert abs(x[-1]) > 0.45 >= np.abs(x[:-1]).max()
    env = E.QuadpendEnv("lqr_hover", overrides=over)
    env.reset(seed=0)
    policy = E.controller_policy(build(quadpend.load_scenario("lqr_hover")).controller)
    obs, info = env.reset(seed=0)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step_newtons(policy(obs, info).u_N)
        done = terminated or truncated
    assert terminated and not truncated and info["status"] == "diverged"


@pytest.mark.timeout(120)
@pytest.mark.parametrize("stuck_at_s, window", [(0.0, [0.0, 0.6]), (0.5, [0.2, 0.5]), (1.234, [0.2, 1.234])])
def test_a_disturbance_that_never_moves_on_ends_the_run_as_an_error(stuck_at_s, window):
    """A planted bug (a disturbance whose next change is the current step) once made the runner loop
    for ever; the runner's guard ends such a run with status error at that step, its data kept. (The
    wind's segment is asked at each window edge: the bug bites at the first edge from ``stuck_at_s``.)"""
    from quadpend.plant.disturbances import WindWindows

    stuck: list[int] = []  # the physics step it sticks at (set once the plant's step is known)

    class Stuck(WindWindows):  # the real wind, with its next change broken from ``stuck_at_s`` on
        def segment(self, n, v_W=None):
            F, T, nxt = super().segment(n, v_W)
            return (F, T, n) if n >= stuck[0] else (F, T, nxt)

    setup = build(
        scenario_from_dict(
            {
                "timing": {"duration_s": 2.0},
                "x0": {"r": 0.01},
                "disturbances": [{"type": "wind", "force_N": {"x": 0.01}, "windows": [window]}],
                "recording": {"enabled": False},
            }
        )
    )
    dt = setup.plant.dt_s
    stuck.append(round(stuck_at_s / dt))
    wind = setup.disturbances.parts[0]
    setup.disturbances.parts[0] = Stuck(wind.force_W, wind.torque_W, wind.windows)
    setup.disturbances.parts[0].bind(setup.plant.dt_s)
    tr = run(setup)
    assert tr.status == "error" and "a disturbance gave its next change" in tr.message, tr.message
    assert stuck[0] * dt - 1e-9 <= tr.t_s[-1] <= stuck[0] * dt + 0.1  # it ended in the period it stuck in
