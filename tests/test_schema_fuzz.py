"""Schema fuzzing (issue 18, item 3): any malformed value anywhere in a scenario is a one-line
ScenarioError naming the field -- never another exception, and never a run that silently starts
with an absurd size. Hypothesis mutates one field of a valid scenario at a time."""

import copy
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import cli, cli_in_process
from quadpend.pipeline import ScenarioError, build
from quadpend.sim.scenario import scenario_from_dict

BASE = {
    "name": "fuzz",
    "seed": 0,
    "model": {
        "preset": "paper",
        "overrides": {"pendulum_mass_kg": 0.01},
        "plant_scale": {"vehicle_mass_kg": 1.1},
        "plant_overrides": {"pivot_offset_m": 0.02, "rotor_thrust_gain": [1, 1, 0.9, 1]},
    },
    "timing": {"duration_s": 2.0, "ctrl_dt_s": 0.1, "latency_steps": 0},
    "x0": {"r": 0.01, "x": 0.2},
    "controller": {"type": "lqr", "Q": 10.0, "R": 0.1},
    "actuators": {"band_N": 0.1},
    "constraints": {"r": 0.25},
    "sensors": {"channels": "full_state", "noise_std": 0.0, "dropout_prob": 0.0},
    "disturbances": [{"type": "wind", "force_N": {"x": 0.1}, "windows": [[0.5, 1.0]]}],
    "faults": [
        {"type": "rotor_loss", "rotor": 1, "effectiveness": 0.9, "at_s": 0.5},
        {"type": "sensor_bias", "bias": {"x": 0.01}, "at_s": 0.2, "until_s": 1.0},
        {"type": "latency_step", "latency_steps": 1, "at_s": 1.0},
    ],
    "references": {"setpoints": [{"at_s": 1.0, "x": 0.5}]},
    "recording": {"rate_hz": 50.0},
    "termination": {"max_pendulum_angle_deg": 50.0},
    "metrics": {"settling_fraction": 0.02, "settling_floor": 1e-4},
}
PATHS = [
    ("name",),
    ("seed",),
    ("model", "preset"),
    ("model", "overrides", "pendulum_mass_kg"),
    ("model", "overrides", "pendulum_length_m"),
    ("model", "overrides", "motor_tau_s"),
    ("model", "overrides", "timestep_s"),
    ("timing", "duration_s"),
    ("timing", "ctrl_dt_s"),
    ("timing", "physics_dt_s"),
    ("timing", "latency_steps"),
    ("x0", "r"),
    ("x0", "x"),
    ("x0", "alpha"),
    ("controller", "Q"),
    ("controller", "R"),
    ("controller", "type"),
    ("controller", "max_yaw_error_rad"),
    ("actuators", "band_N"),
    ("constraints", "r"),
    ("sensors", "channels"),
    ("sensors", "noise_std"),
    ("sensors", "dropout_prob"),
    ("disturbances",),
    ("references", "setpoints"),
    ("recording", "rate_hz"),
    ("termination", "max_pendulum_angle_deg"),
    ("metrics", "settling_fraction"),
    ("metrics", "settling_floor"),
    ("model", "plant_scale", "vehicle_mass_kg"),
    ("model", "plant_scale", "arm_length_m"),
    ("model", "plant_overrides", "pivot_offset_m"),
    ("model", "plant_overrides", "rotor_thrust_gain"),
    ("faults",),
    ("faults", 0, "effectiveness"),
    ("faults", 0, "rotor"),
    ("faults", 0, "at_s"),
    ("faults", 1, "bias"),
    ("faults", 1, "until_s"),
    ("faults", 2, "latency_steps"),
]
HOSTILE = st.one_of(
    st.sampled_from(
        [
            math.nan,
            math.inf,
            -math.inf,
            0,
            0.0,
            -1,
            -1e-12,
            1e-300,
            1e300,
            10**30,
            -(10**30),
            True,
            False,
            None,
            "",
            "x",
            [],
            {},
            [1, 2],
            {"a": 1},
            "1e400",
            1e6,
            1e9,
        ]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.text(max_size=20),
)


def _mutate(path, value):
    d = copy.deepcopy(BASE)
    node = d
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return d


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(PATHS), value=HOSTILE)
def test_a_hostile_value_is_a_scenario_error_or_a_buildable_sane_run(path, value):
    d = _mutate(path, value)
    try:
        scn = scenario_from_dict(d, "fuzz.yaml")
        setup = build(scn, "fuzz.yaml")
    except ScenarioError as e:
        msg = str(e)
        assert "\n" not in msg and msg.startswith("fuzz.yaml"), msg
        return
    # accepted: then it must be a run of a sane size (what the runner will allocate and step)
    assert setup.n_ctrl * setup.steps_per_ctrl <= 10_000_000, (path, value)
    assert all(math.isfinite(v) for v in setup.x0), (path, value)


def test_an_empty_scenario_file_exits_2(tmp_path, capsys):
    for text in ("", "# only a comment\n", "{}\n"):
        f = tmp_path / "empty.yaml"
        f.write_text(text)
        p = cli_in_process(capsys, "run", str(f), "--out", str(tmp_path / "out"))
        assert p.returncode == 2 and "empty scenario" in p.stderr and "Traceback" not in p.stderr, p.stderr


@pytest.mark.parametrize(
    "field, value", [("timing.duration_s", 1e9), ("timing.ctrl_dt_s", 1e-9), ("recording.rate_hz", 1e-9)]
)
def test_absurd_sizes_exit_2_at_once(tmp_path, field, value):
    sec, key = field.split(".")
    f = tmp_path / "big.yaml"
    import yaml

    f.write_text(yaml.safe_dump(_mutate((sec, key), value)))
    p = cli("run", str(f), "--out", str(tmp_path / "out"), timeout=60)
    assert p.returncode == 2 and field in p.stderr and "Traceback" not in p.stderr, p.stderr


#: MPC settings that only a positive number may take (an accepted zero or negative one is a lost validator)
POSITIVE_MPC = {"horizon", "horizon_s", "terminal_scale", "soft_weight"}

MPC_PATHS = [
    "horizon",
    "horizon_s",
    "terminal_cost",
    "terminal_scale",
    "soft_weight",
    "solver",
    "formulation",
    "softening",
    "terminal_constraint",
    "Q",
    "R",
    "model_motor_lag",
    "compensate_latency",
]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(MPC_PATHS), value=HOSTILE)
def test_hostile_mpc_settings_are_scenario_errors(key, value):
    d = _mutate(("controller",), {"type": "mpc", "horizon": 10, key: value})
    try:
        setup = build(scenario_from_dict(d, "fuzz.yaml"), "fuzz.yaml")
    except ScenarioError as e:
        assert "\n" not in str(e) and str(e).startswith("fuzz.yaml"), str(e)
        return
    # accepted: then the value is one the schema allows, and the controller it built steps sanely
    if key in POSITIVE_MPC and isinstance(value, (int, float)) and not isinstance(value, bool):
        assert value > 0, (key, value)
    import numpy as np

    from quadpend.sim.runner import Episode

    ep = Episode(setup)
    setup.controller.reset()
    u = np.asarray(setup.controller.step(*ep.observe()).u_N, float)
    assert u.shape == (4,) and np.isfinite(u).all(), (key, value, u)
