"""Faults and model mismatch on the real MuJoCo plant: each fault acts where and when it says (physics
steps for rotors, control instants for sensors and latency), shows up as an event in the metrics,
and leaves the physics independent of the recording; a truth plant that differs from the design
model behaves as the physics predicts."""

from __future__ import annotations

import json

import numpy as np
import pytest

import quadpend
from helpers import cli_in_process, write_yaml
from quadpend.core.layout import INPUTS, STATES
from quadpend.pipeline import build
from quadpend.sim.runner import Episode
from quadpend.sim.scenario import ScenarioError, load_scenario, scenario_from_dict

#: The physical preset (rotors 0.2-3.8 N: room to fly with a weak rotor), LQR, a small offset.
BASE = {
    "name": "fault_base",
    "model": {"preset": "physical"},
    "timing": {"duration_s": 3.0, "ctrl_dt_s": 0.02},
    "x0": {"r": 0.01, "x": 0.1},
    "controller": {"type": "lqr", "Q": 10.0, "R": 0.1},
    "recording": {"enabled": False},
}


def scn(**changes) -> dict:
    d = json.loads(json.dumps(BASE))
    d.update(changes)
    return d


def step_until(setup, t_s: float) -> Episode:
    """An Episode run closed-loop up to control instant ``t_s``."""
    ep, ctrl = Episode(setup), setup.controller
    ctrl.reset()
    while ep.t_s < t_s - 1e-12 and not ep.done:
        cmd = ctrl.step(*ep.observe())
        ep.apply(np.asarray(cmd.u_N, float), cmd.info, cmd.x_hat)
    return ep


# ---- actuator faults: on physics steps --------------------------------------------------------------
@pytest.mark.parametrize("at_s", [1.0, 1.003, 0.0])
def test_rotor_loss_scales_the_rotor_from_the_first_physics_step_at_or_after_onset(at_s):
    setup = build(
        scenario_from_dict(scn(faults=[{"type": "rotor_loss", "rotor": 2, "effectiveness": 0.6, "at_s": at_s}]))
    )
    plant = setup.plant
    act = plant.model.actuator("thrust_2").id
    onset_step = int(np.ceil(at_s / plant.dt_s - 1e-9))
    ep = step_until(setup, max(0.0, at_s - 0.02))
    # step through the onset (three control periods), then read what each rotor made per physics step
    for _ in range(3):
        cmd = setup.controller.step(*ep.observe())
        ep.apply(np.asarray(cmd.u_N, float))
    tr = ep.trajectory()
    n_end = round(plant.time_s / plant.dt_s)
    assert onset_step < n_end  # the onset lies inside what was stepped
    spc = ep.spc  # physics steps per control period
    made = tr.thrust_N[:n_end]  # (n, 4) N over physics step n -> n + 1
    asked = tr.hover_thrust_N + np.repeat(tr.u_applied_N, spc, axis=0)[:n_end]  # no motor lag here
    ratio = made / asked
    steps = np.arange(n_end)
    i2 = INPUTS.index("u2")
    # rotor 2 makes 60 % from the first physics step at or after the onset, 100 % before it, exactly
    assert np.allclose(ratio[steps >= onset_step, i2], 0.6, rtol=0, atol=1e-12)
    assert np.allclose(ratio[steps < onset_step, i2], 1.0, rtol=0, atol=1e-12)
    assert np.allclose(np.delete(ratio, i2, axis=1), 1.0, rtol=0, atol=1e-12)
    gear = plant.model.actuator_gear[act]
    assert gear[2] == pytest.approx(0.6) and gear[5] == pytest.approx(0.6 * -plant.params.yaw_coefficient_m)
    # the other rotors untouched; the shared compiled model untouched (the plant works on a copy)
    from quadpend.plant.model import compile_model

    assert compile_model(plant.params).actuator_gear[act][2] == 1.0
    assert all(plant.model.actuator(f"thrust_{i}").gear[2] == 1.0 for i in (1, 3, 4))


def test_rotor_loss_acts_at_its_physics_step_whatever_the_recording_rate():
    """The same fault at 1.003 s (between control instants) gives bit-identical physics at 5 and 500 Hz."""
    runs = [
        quadpend.simulate(
            scn(
                faults=[{"type": "rotor_loss", "rotor": 1, "effectiveness": 0.5, "at_s": 1.003}],
                recording={"enabled": True, "rate_hz": hz},
            )
        )
        for hz in (5.0, 500.0)
    ]
    assert np.array_equal(runs[0].trajectory.x_true, runs[1].trajectory.x_true)
    # and the fault did something: the run differs from the fault-free one after 1.004 s only
    free = quadpend.simulate(scn()).trajectory
    tr = runs[0].trajectory
    first = int(np.argmax(np.any(tr.x_true != free.x_true, axis=1)))
    assert tr.t_s[first] == pytest.approx(1.004 + 0.002)  # the first state after the first faulty step


def test_rotor_loss_of_one_is_no_fault_and_of_zero_brings_the_vehicle_down():
    free = quadpend.simulate(scn()).trajectory
    same = quadpend.simulate(scn(faults=[{"type": "rotor_loss", "rotor": 3, "effectiveness": 1.0}])).trajectory
    assert np.array_equal(free.x_true, same.x_true)
    dead = quadpend.simulate(scn(faults=[{"type": "rotor_loss", "rotor": 3, "effectiveness": 0.0, "at_s": 0.5}]))
    assert dead.status in ("fell", "diverged"), dead.metrics["message"]
    assert dead.metrics["events"][0]["t_s"] == 0.5 and dead.metrics["events"][0]["type"] == "rotor_loss"


@pytest.mark.parametrize("at_s", [0.105, 0.5])
def test_with_motor_lag_a_stuck_rotor_holds_what_its_motor_made_at_the_onset(at_s):
    """Under a 30 ms motor lag a rotor that sticks (on or between control instants) keeps the thrust its
    motor made at that physics step, not the command it was lagging behind: MuJoCo's thrust of that rotor
    (motor state x gear) is constant from the onset on, while the others keep moving (an audit found it
    drifting 18 mN after the onset)."""
    setup = build(
        scenario_from_dict(
            scn(
                model={"preset": "physical", "overrides": {"motor_tau_s": 0.03}},
                x0={"r": 0.02, "x": 0.3},
                faults=[{"type": "rotor_stuck", "rotor": 2, "at_s": at_s}],
            )
        )
    )
    ep = Episode(setup)
    ctrl, plant = setup.controller, setup.plant
    ctrl.reset()
    made = []
    i2 = INPUTS.index("u2")
    while not ep.done and ep.t_s < 1.0 - 1e-12:
        cmd = ctrl.step(*ep.observe())
        ep.apply(np.asarray(cmd.u_N, float), cmd.info, cmd.x_hat)
        made.append(plant.thrust_now_N())
    made = np.array(made)
    k_on = int(np.ceil(at_s / 0.02 - 1e-9))  # the first control instant at or after the onset
    assert ep.status == "ok"
    assert np.ptp(made[k_on:, i2]) < 1e-12 and np.ptp(made[k_on:, INPUTS.index("u1")]) > 1e-3


def test_rotor_stuck_holds_its_onset_thrust_and_thrust_bias_adds():
    setup = build(
        scenario_from_dict(
            scn(
                faults=[
                    {"type": "rotor_stuck", "rotor": 1, "at_s": 0.5},
                    {"type": "thrust_bias", "rotor": 4, "bias_N": -0.05, "at_s": 0.5},
                ]
            )
        )
    )
    ep = step_until(setup, 2.0)
    tr = ep.trajectory()
    k0 = round(0.5 / 0.02)
    u1 = tr.thrust_cmd_N[k0:, INPUTS.index("u1")]
    assert (
        np.ptp(u1) == 0.0 and np.ptp(tr.u_applied_N[k0:, INPUTS.index("u1")]) > 1e-4
    )  # commanded moves, rotor does not
    assert u1[0] == pytest.approx(tr.thrust_cmd_N[k0 - 1, 0], abs=0.2)
    i4 = INPUTS.index("u4")
    made = tr.thrust_cmd_N[k0:, i4] - (setup.params.hover_thrust_N + tr.u_applied_N[k0:, i4])
    assert np.allclose(made, -0.05, atol=1e-12)
    assert np.allclose(
        tr.thrust_cmd_N[:k0, i4] - (setup.params.hover_thrust_N + tr.u_applied_N[:k0, i4]), 0, atol=1e-12
    )
    # without motor lag what the rotors make over each period's physics steps is that period's thrust
    spc = setup.steps_per_ctrl
    per_step = tr.thrust_N[:-1].reshape(-1, spc, 4)
    assert np.array_equal(per_step, np.repeat(tr.thrust_cmd_N[:, None, :], spc, axis=1))
    # the MuJoCo actuator thrust is what is recorded
    data, act = setup.plant.data, setup.plant.model.actuator("thrust_1").id
    assert data.actuator_force[act] * setup.plant.model.actuator_gear[act, 2] == pytest.approx(u1[-1])


# ---- sensor faults: on control instants -------------------------------------------------------------
def test_sensor_bias_freeze_and_dropout_burst_change_only_what_the_controller_sees():
    faults = [
        {"type": "sensor_bias", "bias": {"x": 0.05}, "at_s": 0.5},
        {"type": "sensor_freeze", "channels": "r", "at_s": 0.5, "until_s": 1.0},
        {"type": "dropout_burst", "channels": ["y", "z"], "at_s": 0.3, "until_s": 0.4},
    ]
    tr = quadpend.simulate(scn(faults=faults, timing={"duration_s": 8.0, "ctrl_dt_s": 0.02})).trajectory
    k = np.arange(tr.tc_s.size)
    I, names = tr.meas_names.index, tr.meas_names
    x_at_k = tr.x_true[k * round(0.02 / 0.002)]
    err = tr.y - x_at_k[:, [STATES.index(n) for n in names]]
    # bias: exactly +0.05 m on x from t = 0.5 s, nothing before
    assert np.allclose(err[k >= 25, I("x")], 0.05, atol=1e-12) and np.allclose(err[k < 25, I("x")], 0, atol=1e-12)
    # freeze: r repeats the sample before 0.5 s, flagged valid, then follows again
    r = tr.y[:, I("r")]
    assert np.all(r[25:50] == r[24]) and tr.valid[25:50, I("r")].all()
    assert np.allclose(err[50:, I("r")], 0, atol=1e-12)
    # dropout burst: y and z invalid on [0.3, 0.4), last value held; x unaffected
    burst = (k >= 15) & (k < 20)
    assert not tr.valid[burst][:, [I("y"), I("z")]].any() and tr.valid[~burst][:, I("y")].all()
    assert np.all(tr.y[burst, I("z")] == tr.y[14, I("z")])
    # the truth is what the controller's wrong x made of it: a biased x settles 0.05 m off
    assert tr.state("x")[-1] == pytest.approx(-0.05, abs=0.005)


def test_latency_step_delays_the_commands_from_its_onset():
    tr = quadpend.simulate(
        scn(
            faults=[{"type": "latency_step", "latency_steps": 3, "at_s": 1.0}],
            timing={"duration_s": 3.0, "ctrl_dt_s": 0.02, "latency_steps": 1},
        )
    ).trajectory
    k0 = 50
    ua = tr.u_applied_N
    u = np.clip(tr.u_cmd_N, tr.u_lower_N, tr.u_upper_N)  # (the band still applies)
    assert np.array_equal(ua[1:k0], u[: k0 - 1])  # one period before the step
    assert np.array_equal(ua[k0 + 3 :], u[k0:-3])  # three after it
    assert np.allclose(ua[k0 : k0 + 2], ua[k0 - 1])  # the longer queue repeats the last applied command


# ---- events, errors --------------------------------------------------------------------------------
def test_events_in_metrics_in_time_order_and_only_within_the_run():
    res = quadpend.simulate(
        scn(
            faults=[
                {"type": "sensor_bias", "bias": {"z": 0.01}, "at_s": 2.0, "until_s": 2.5},
                {"type": "rotor_loss", "rotor": 4, "effectiveness": 0.9, "at_s": 1.0},
                {"type": "thrust_bias", "rotor": 1, "bias_N": 0.01, "at_s": 9.0},
            ]
        )
    )
    ev = res.metrics["events"]
    assert [(e["t_s"], e["kind"]) for e in ev] == [(1.0, "fault"), (2.0, "fault"), (2.5, "fault_cleared")]
    assert "rotor 4 at 90 % effectiveness" in ev[0]["text"] and ev[1]["bias"] == {"z": 0.01}


def test_a_fault_far_beyond_the_run_never_acts():
    """A finite but huge onset (1e305 s: its step count overflows a float, found by the schema fuzz)
    is a fault that never starts, not an OverflowError."""
    res = quadpend.simulate(
        scn(
            faults=[
                {"type": "rotor_loss", "rotor": 1, "effectiveness": 0.5, "at_s": 3.6e305},
                {"type": "thrust_bias", "rotor": 2, "bias_N": 0.1, "at_s": 1.0, "until_s": 1e308},
            ]
        )
    )
    assert res.status == "ok"
    assert [e["kind"] for e in res.metrics["events"]] == ["fault"]  # only the bias starts; neither ends
    only_bias = quadpend.simulate(scn(faults=[{"type": "thrust_bias", "rotor": 2, "bias_N": 0.1, "at_s": 1.0}]))
    assert np.array_equal(res.trajectory.x_true, only_bias.trajectory.x_true)  # the far loss changes nothing


@pytest.mark.parametrize(
    "fault, field",
    [
        ({"type": "rotor_loss", "rotor": 1, "effectiveness": 1.5}, "faults[0].effectiveness"),
        ({"type": "rotor_loss", "rotor": 5, "effectiveness": 0.5}, "faults[0].rotor"),
        ({"type": "rotor_loss", "rotor": 1, "effectiveness": -0.1}, "faults[0].effectiveness"),
        ({"type": "sensor_freeze", "channels": ["omega_x"]}, "faults[0]"),
        ({"type": "sensor_bias", "bias": {"q": 1.0}}, "faults[0]"),
        ({"type": "rotor_melt", "rotor": 1}, "faults[0]"),
        ({"type": "latency_step", "latency_steps": 1000}, "faults[0].latency_steps"),
        ({"type": "dropout_burst", "at_s": 2.0, "until_s": 1.0}, "faults[0]"),
    ],
)
def test_bad_faults_are_one_line_errors_naming_the_field(tmp_path, fault, field):
    p = write_yaml(tmp_path, scn(faults=[fault]))
    with pytest.raises(ScenarioError) as e:
        build(load_scenario(p), str(p))
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{p}:") and f": {field}" in msg, msg
    if "until_s" not in fault and fault["type"] != "rotor_melt" and "." in field:
        assert f"{p}:" in msg and msg.split(":")[1].strip().isdigit(), msg  # the YAML line, too


def test_a_bad_fault_makes_the_cli_exit_2_and_write_nothing(tmp_path, capsys):
    p = write_yaml(tmp_path, scn(faults=[{"type": "rotor_loss", "rotor": 1, "effectiveness": 1.5}]))
    r = cli_in_process(capsys, "run", str(p), "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and ": faults[0].effectiveness" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


# ---- model mismatch -------------------------------------------------------------------------------
def test_heavier_plant_sags_by_what_the_nominal_lqr_gain_predicts():
    """The controller designs on 0.5 kg; the truth weighs 30 % more. Its hover feed-forward is short
    by 0.15 kg * g, and the LQR (no integral action) settles where its z feedback makes that up:
    z = -dW / sum_i K[i, z] (the other states return to 0)."""
    res = quadpend.simulate(
        scn(
            model={"preset": "physical", "plant_scale": {"vehicle_mass_kg": 1.3}},
            timing={"duration_s": 8.0, "ctrl_dt_s": 0.02},
        )
    )
    setup = build(scenario_from_dict(scn(model={"preset": "physical", "plant_scale": {"vehicle_mass_kg": 1.3}})))
    assert setup.plant.params.vehicle_mass_kg == pytest.approx(0.65) and setup.params.vehicle_mass_kg == 0.5
    assert setup.plant.model.body("vehicle").mass[0] == pytest.approx(0.65)
    K = setup.controller.gain.K
    dW = 0.15 * setup.params.g_mps2
    z_pred = -dW / K[:, STATES.index("z")].sum()
    assert res.ok or res.status == "ok"
    assert res.trajectory.state("z")[-1] == pytest.approx(z_pred, rel=0.02)
    assert z_pred < -0.01  # visible: the test would fail if the plant followed the design


def test_pivot_offset_on_the_plant_follows_the_offset_model_not_the_design_model():
    """Nominal LQR on a truth plant whose pivot sits 5 cm above the centre of mass: MuJoCo's closed loop
    equals the linear closed loop of the *offset* model (small start), not that of the design model."""
    from quadpend.controllers.models.linear import discretize, hover_model

    d = scn(
        model={"preset": "physical", "plant_overrides": {"pivot_offset_m": 0.05}},
        x0={"r": 0.002},
        timing={"duration_s": 2.0, "ctrl_dt_s": 0.02},
    )
    res = quadpend.simulate(d)
    setup = build(scenario_from_dict(d))
    assert setup.plant.model.body("pendulum").pos[2] == pytest.approx(0.05)
    K = setup.controller.gain.K
    x0 = STATES.vector({"r": 0.002})

    def linear_loop(params):
        m = discretize(hover_model(params), 0.02)
        x, out = x0.copy(), [x0.copy()]
        for _ in range(100):
            x = m.A @ x + m.B @ (-K @ x)
            out.append(x)
        return np.array(out)

    mj = res.trajectory.x_true[::10][:101]
    off = linear_loop(setup.plant.params)
    nom = linear_loop(setup.params)
    err_off, err_nom = np.abs(mj - off).max(), np.abs(mj - nom).max()
    assert err_off < 2e-5 and err_nom > 50 * err_off, (err_off, err_nom)


@pytest.mark.parametrize(
    "model, field",
    [
        ({"plant_scale": {"vehicle_mass": 1.2}}, "model.plant_scale"),
        ({"plant_scale": {"vehicle_mass_kg": -1.0}}, "model.plant_scale"),
        ({"plant_scale": {"pivot_offset_m": 2.0}}, "model.plant_scale.pivot_offset_m"),
        ({"plant_overrides": {"rotor_thrust_gain": [1.0, 1.0]}}, "model.plant_overrides.rotor_thrust_gain"),
        ({"plant_overrides": {"pivot_offset_m": 1.0}}, "model.plant_overrides.pivot_offset_m"),
        ({"plant_overrides": {"vehicle_mass_kg": [1.0]}}, "model.plant_overrides.vehicle_mass_kg"),
    ],
)
def test_bad_mismatch_is_a_scenario_error_naming_the_field(model, field):
    with pytest.raises(ScenarioError) as e:
        build(scenario_from_dict(scn(model={"preset": "physical", **model})))
    assert e.value.field.startswith(field), str(e.value)


def test_rotor_gain_mismatch_is_static_loss_from_t0():
    a = quadpend.simulate(scn(model={"preset": "physical", "plant_overrides": {"rotor_thrust_gain": [1, 0.8, 1, 1]}}))
    b = quadpend.simulate(scn(faults=[{"type": "rotor_loss", "rotor": 2, "effectiveness": 0.8}]))
    assert np.allclose(a.trajectory.x_true, b.trajectory.x_true, atol=1e-12)
    assert a.metrics["events"] == [] and b.metrics["events"][0]["t_s"] == 0.0


# ---- what the rotors make is what MuJoCo applies (found by an independent audit) ---------------------
@pytest.mark.parametrize(
    "faults, gain",
    [
        ([{"type": "thrust_bias", "rotor": 2, "bias_N": -2.0}], [1, 1, 1, 1]),  # clipped at the rotor's minimum
        ([{"type": "rotor_stuck", "rotor": 3, "thrust_N": 1.2}], [1, 1, 0.9, 1]),  # 1.2 N made, on a weak rotor
        (
            [
                {"type": "thrust_bias", "rotor": 1, "bias_N": 0.2},
                {"type": "rotor_loss", "rotor": 1, "effectiveness": 0.5},
            ],
            [0.9, 1, 1, 1],
        ),  # 0.9 * 0.5 * cmd + 0.2 N
    ],
)
def test_recorded_thrust_is_what_mujoco_applies(faults, gain):
    d = scn(
        model={"preset": "physical", "plant_overrides": {"rotor_thrust_gain": gain}},
        faults=faults,
        timing={"duration_s": 0.3, "ctrl_dt_s": 0.02},
    )
    setup = build(scenario_from_dict(d))
    ep = step_until(setup, 0.3)
    tr = ep.trajectory()
    acts = [setup.plant.model.actuator(f"thrust_{i}").id for i in range(1, 5)]
    # MuJoCo's actuator force is in actuator space; the thrust along body z is it times gear[2]
    # (no motor lag: the thrust of the last control period)
    applied = setup.plant.data.actuator_force[acts] * setup.plant.model.actuator_gear[acts, 2]
    assert np.allclose(tr.thrust_N[-1], applied, atol=1e-12) and np.allclose(tr.thrust_cmd_N[-1], applied, atol=1e-12)
    f = faults[0]
    i = f["rotor"] - 1
    cmd = setup.params.hover_thrust_N + tr.u_applied_N[-1, i]
    expect = {
        "thrust_bias": max(0.2 * gain[i], gain[i] * (0.5 if len(faults) > 1 else 1.0) * cmd + f.get("bias_N", 0)),
        "rotor_stuck": f.get("thrust_N"),
    }[f["type"]]
    assert applied[i] == pytest.approx(expect, abs=1e-12)


@pytest.mark.parametrize(
    "fault, what",
    [
        (
            {"type": "sensor_bias", "bias": {"x": 0.01}, "at_s": 0.31, "until_s": 0.35},
            "control instant (one every 0.1 s)",
        ),
        ({"type": "latency_step", "latency_steps": 2, "at_s": 0.45, "until_s": 0.5}, "control instant"),
        ({"type": "rotor_loss", "rotor": 1, "effectiveness": 0.5, "at_s": 0.5001, "until_s": 0.5015}, "physics step"),
    ],
)
def test_a_fault_window_between_two_instants_is_an_error_naming_its_line(tmp_path, fault, what):
    """A window that holds no control instant (sensor, timing faults) or physics step (rotor faults) would
    never act: a ScenarioError at build naming the entry's until_s and its line, not a silent no-op."""
    path = write_yaml(tmp_path, scn(timing={"duration_s": 1.0, "ctrl_dt_s": 0.1}, faults=[fault]))
    with pytest.raises(ScenarioError) as e:
        build(load_scenario(path), str(path))
    assert e.value.field == "faults[0].until_s" and what in str(e.value) and "never act" in str(e.value)
    assert (
        str(e.value).startswith(f"{path}:{e.value.line}: ")
        and "until_s" in path.read_text().splitlines()[e.value.line - 1]
    )


def test_events_are_stamped_where_the_fault_acts_and_only_if_it_does():
    res = quadpend.simulate(
        scn(
            timing={"duration_s": 1.0, "ctrl_dt_s": 0.1},
            faults=[
                {"type": "rotor_loss", "rotor": 1, "effectiveness": 0.9, "at_s": 0.9999},  # after the last physics step
                {"type": "sensor_bias", "bias": {"x": 0.01}, "at_s": 0.95},  # after the last control instant
                {"type": "sensor_bias", "bias": {"y": 0.01}, "at_s": 0.31, "until_s": 0.52},
                {"type": "rotor_loss", "rotor": 2, "effectiveness": 0.9, "at_s": 0.503},
            ],
        )
    )
    ev = [(e["t_s"], e["kind"], e["at_s"]) for e in res.metrics["events"]]
    assert ev == [
        (pytest.approx(0.4), "fault", 0.31),
        (pytest.approx(0.504), "fault", 0.503),
        (pytest.approx(0.6), "fault_cleared", 0.31),
    ], ev


def test_a_frozen_channel_stays_valid_under_random_dropout():
    tr = quadpend.simulate(
        scn(
            sensors={"channels": "full_state", "dropout_prob": 0.3},
            faults=[{"type": "sensor_freeze", "channels": ["x"], "at_s": 0.5}],
        )
    ).trajectory
    i = tr.meas_names.index("x")
    assert tr.valid[25:, i].all() and np.ptp(tr.y[25:, i]) == 0.0
    assert not tr.valid[:25].all()  # the dropout does act on the others


def test_saturation_counts_the_truth_plants_own_limits():
    m = quadpend.simulate(
        scn(model={"preset": "physical", "plant_scale": {"thrust_max_N": 0.35}}, x0={"r": 0.05, "x": 0.5})
    ).metrics
    assert m["saturated_fraction"] > 0.01


@pytest.mark.parametrize(
    "entry, field",
    [
        ({"model": {"preset": "physical", "plant_scale": {"thrust_min_N": 30.0}}}, "model.plant_scale"),
        ({"model": {"preset": "physical", "plant_scale": {"vehicle_mass_kg": 1e300}}}, "model.plant_scale"),
        ({"faults": [{"type": "rotor_loss", "rotor": True, "effectiveness": 0.5}]}, "faults[0].rotor"),
        ({"faults": [{"type": "sensor_freeze", "channels": ["r", "r"]}]}, "faults[0]"),
        ({"faults": [{"type": "rotor_stuck", "rotor": 1, "thrust_N": 10.0}]}, "faults[0]"),
        ({"faults": [{"type": "thrust_bias", "rotor": 1, "bias_N": 1e30}]}, "faults[0]"),
    ],
)
def test_audit_hostile_values_name_their_field(entry, field):
    with pytest.raises(ScenarioError) as e:
        build(scenario_from_dict(scn(**entry)))
    assert e.value.field == field or e.value.field.startswith(field + "."), str(e.value)


# ---- the envelope: faults, mismatch and turbulence together, away from the shipped scenarios ---------
@pytest.mark.parametrize(
    "alpha, lag_s, latency, ctrl_dt_s", [(1.5, 0.0, 0, 0.1), (-2.8, 0.015, 1, 0.02), (0.7, 0.015, 2, 0.02)]
)
def test_faults_mismatch_and_turbulence_at_another_heading_rate_latency_and_lag(alpha, lag_s, latency, ctrl_dt_s):
    """A 10 % heavier plant with the pivot 5 cm up, a weak rotor, a sensor bias and light Dryden turbulence,
    at a heading far from 0, with motor lag and latency: the nominal LQR balances (measured peaks 1.4-3.8 deg),
    and the physics does not depend on the recording rate."""
    d = scn(
        model={
            "preset": "physical",
            "overrides": {"motor_tau_s": lag_s},
            "plant_scale": {"vehicle_mass_kg": 1.1},
            "plant_overrides": {"pivot_offset_m": 0.05},
        },
        timing={"duration_s": 6.0, "ctrl_dt_s": ctrl_dt_s, "latency_steps": latency},
        x0={"alpha": alpha, "r": 0.01, "x": 0.1},
        seed=3,
        faults=[
            {"type": "rotor_loss", "rotor": 2, "effectiveness": 0.95, "at_s": 1.0},
            {"type": "sensor_bias", "bias": {"x": 0.02}, "at_s": 2.0},
        ],
        disturbances=[{"type": "dryden", "severity": "light", "include_mean_wind": False}],
    )
    runs = [quadpend.simulate({**d, "recording": {"enabled": True, "rate_hz": hz}}) for hz in (12.5, 500.0)]
    m = runs[0].metrics
    assert m["status"] == "ok" and m["peak_pendulum_angle_deg"] < 10.0, m["message"]
    assert [e["type"] for e in m["events"]] == ["rotor_loss", "sensor_bias"]
    assert np.array_equal(runs[0].trajectory.x_true, runs[1].trajectory.x_true)


@pytest.mark.parametrize("tau_s, heading", [(0.015, 0.0), (0.03, 1.2)])
def test_under_motor_lag_the_trajectory_holds_the_thrust_made_and_names_the_commanded_one(tau_s, heading):
    """``thrust_N`` is what MuJoCo applies at every physics step, ``thrust_cmd_N`` what the rotors are
    driven to: under a first-order lag the first follows the second as c + (m0 - c) exp(-t / tau)
    (RK4 on act' = (u - act) / tau, checked here against the closed form, not the code's own model)."""
    d = scn(
        model={"preset": "physical", "overrides": {"motor_tau_s": tau_s}},
        x0={"x": 0.3, "alpha": heading},
        references={"setpoints": [{"at_s": 0.0, "alpha": heading}]},
        timing={"duration_s": 0.4, "ctrl_dt_s": 0.1},
    )
    setup = build(scenario_from_dict(d))
    tr = ep_trajectory(setup)
    dt, spc = setup.plant.dt_s, setup.steps_per_ctrl
    assert tr.thrust_N.shape == (tr.t_s.size, 4) and tr.thrust_cmd_N.shape == (tr.tc_s.size, 4)
    for k in range(1, tr.tc_s.size):
        n0 = k * spc
        c, m0 = tr.thrust_cmd_N[k], tr.thrust_N[n0]
        n = np.arange(spc)[:, None]
        np.testing.assert_allclose(tr.thrust_N[n0 : n0 + spc], c + (m0 - c) * np.exp(-n * dt / tau_s), atol=2e-7)
    gap = np.abs(tr.thrust_N[spc:-1:spc] - tr.thrust_cmd_N[1:]).max()  # at a period's first step: last period's
    assert gap > 1e-3  # the two differ under lag (the old record held the command)


def ep_trajectory(setup):
    from quadpend.sim.runner import run

    return run(setup)


def test_a_faults_stage_tag_names_its_kind():
    """FaultSet sorts faults by their ``stage`` tag and then uses each kind's own methods (typed
    predicates in plant/faults.py): every actuator fault is an ActuatorFault, every sensor fault a
    SensorFault, the timing fault the LatencyStep."""
    from quadpend.plant import faults as F

    kinds = {"actuator": F.ActuatorFault, "sensor": F.SensorFault, "timing": F.LatencyStep}
    for cls in F.FAULT_TYPES:
        stage = cls.stage
        assert stage in kinds, cls
        assert issubclass(cls, kinds[stage]), (cls, stage)
