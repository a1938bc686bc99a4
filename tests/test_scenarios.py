"""Shipped scenarios load, build and pass their expect: blocks; bad input fails with one clear line."""

import json

import pytest

from helpers import cli, cli_in_process, write_yaml
from quadpend.apps.cli import shipped_scenarios
from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build
from quadpend.sim.scenario import load_scenario, scenario_from_dict

SHIPPED = sorted(scenarios_dir().rglob("*.yaml"))
SLOW: set[str] = set()  # folders whose scenarios are long studies (none so far: the paper's run in ~0.1 s)


def _id(p):
    return p.relative_to(scenarios_dir()).with_suffix("").as_posix()


@pytest.mark.parametrize("path", SHIPPED, ids=_id)
def test_shipped_scenario_loads_and_builds(path):
    scn = load_scenario(path)
    setup = build(scn, str(path))
    assert setup.n_ctrl >= 1 and scn.expect, "every shipped scenario pins its results in expect:"
    assert scn.description


@pytest.mark.parametrize("path", [p for p in SHIPPED if p.parent.name not in SLOW], ids=_id)
def test_shipped_scenario_passes_check(path, tmp_path, capsys):
    # in process (the exit-1 path of --check runs in a real subprocess below)
    r = cli_in_process(capsys, "run", str(path), "--out", str(tmp_path), "--check", "--no-record")
    assert r.returncode == 0, r.stdout + r.stderr
    m = json.loads((tmp_path / f"{load_scenario(path).name}.metrics.json").read_text())
    assert m["expect"]["checked"] and not m["expect"]["failures"]


def test_list_shows_every_shipped_scenario():
    r = cli("list")
    assert r.returncode == 0
    names = [n for n, _ in shipped_scenarios()]
    assert "lqr_hover" in names
    for n in names:
        assert n in r.stdout


BASE = {"x0": {"r": 0.01}, "timing": {"duration_s": 1.0}}


@pytest.mark.parametrize(
    "change, field, words",
    [
        ({"controler": {"type": "lqr"}}, "controler", "Extra inputs are not permitted"),
        ({"controller": {"type": "lqr", "kdd": 1}}, "controller.kdd", "Extra inputs"),
        ({"controller": {"type": "lqr", "Q": "big"}}, "controller.Q", ""),
        ({"timing": {"duration_s": 1.0, "ctrl_dt_s": 0.0}}, "timing.ctrl_dt_s", "greater than 0"),
        ({"timing": {"duration_s": -1.0}}, "timing.duration_s", "greater than 0"),
        ({"timing": {"duration_s": 1.0, "ctrl_dt_s": 0.0033}}, "timing.ctrl_dt_s", "multiple of the physics step"),
        (
            {"controller": {"type": "mpcc"}},
            "controller",
            # plug-ins other tests registered in this process may sit between the built-ins
            ("available: adaptive_mpc,", " external,", " lqr,", " mpc,", " nmpc,", " output_mpc,", " saturated_lqr"),
        ),
        ({"x0": {"rr": 0.1}}, "x0", "unknown state 'rr'"),
        ({"model": {"preset": "lab"}}, "model.preset", "available: paper, physical"),
        ({"model": {"preset": "paper", "overrides": {"vehicle_mass_kg": -1}}}, "model.overrides", "vehicle_mass_kg"),
        (
            {"disturbances": [{"type": "wind", "force_N": {"x": "strong"}, "windows": [[1, 2]]}]},
            "disturbances[0].force_N.x",
            "valid number",
        ),
        ({"expect": {"settle_time.x": {"max": 1}}}, "expect", "unknown metric"),
        ({"sensors": {"channels": ["x", "y"]}}, "controller", "needs every state measured"),
        # a boolean where a number goes (YAML's yes/no too) was taken as 1 or 0 (an audit: horizon: true ran N = 1)
        ({"controller": {"type": "mpc", "horizon": True}}, "controller.horizon", "not the boolean true"),
        ({"controller": {"type": "lqr", "Q": {"x": 2.0, "scale": False}}}, "controller.Q", ""),
        ({"timing": {"duration_s": True}}, "timing.duration_s", "not the boolean true"),
        ({"seed": False}, "seed", "not the boolean false"),
        (
            {"disturbances": [{"type": "wind", "force_N": {"x": True}, "windows": [[1, 2]]}]},
            "disturbances[0].force_N.x",
            "boolean",
        ),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, change, field, words):
    # in process; test_yaml_errors_name_the_line and test_missing_file_and_broken_yaml run the subprocess
    path = write_yaml(tmp_path, {**BASE, **change})
    r = cli_in_process(capsys, "run", str(path), "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stdout + r.stderr
    err = r.stderr.strip()
    assert "Traceback" not in r.stderr and len(err.splitlines()) == 1, err
    words = (words,) if isinstance(words, str) else words
    assert str(path) in err and field in err and all(w in err for w in words), err


def test_yaml_errors_name_the_line(tmp_path):
    path = write_yaml(tmp_path, "x0: {r: 0.01}\ntiming:\n  duration_s: 1.0\n  ctrl_dt: 0.1\n")
    r = cli("run", str(path))
    assert r.returncode == 2
    assert f"{path}:4: timing.ctrl_dt: Extra inputs are not permitted" in r.stderr


def test_missing_file_and_broken_yaml(tmp_path):
    r = cli("run", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and "nope.yaml" in r.stderr and "not found" in r.stderr
    assert "Traceback" not in r.stderr
    bad = write_yaml(tmp_path, "x0: {r: 0.01\n", "broken.yaml")
    r = cli("run", str(bad))
    assert r.returncode == 2 and "broken.yaml" in r.stderr and "invalid YAML" in r.stderr


def test_check_fails_with_exit_1(tmp_path):
    path = write_yaml(tmp_path, {**BASE, "expect": {"peak_pendulum_angle_deg": {"max": 0.01}}})
    r = cli("run", str(path), "--out", str(tmp_path), "--check", "--no-record")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "expect failed: peak_pendulum_angle_deg" in r.stdout
    r = cli("run", str(path), "--out", str(tmp_path), "--no-record")  # without --check it reports, exits 0
    assert r.returncode == 0 and "expect failed: peak_pendulum_angle_deg" in r.stdout


def test_a_duration_that_is_not_a_whole_number_of_control_periods_is_an_error(tmp_path):
    """1.05 s at 10 Hz used to run 1.0 s silently (an audit): now a one-line error naming the field, its
    line and the two durations that would work."""
    from quadpend.sim.scenario import ScenarioError

    p = write_yaml(tmp_path, "name: d\ntiming:\n  duration_s: 1.05\n")
    with pytest.raises(ScenarioError) as e:
        build(load_scenario(p), str(p))
    assert e.value.field == "timing.duration_s" and e.value.line == 3 and "use 1 or 1.1" in str(e.value)
    assert build(scenario_from_dict({"timing": {"duration_s": 7.5, "ctrl_dt_s": 0.02}})).n_ctrl == 375


def _models(base):
    """``base`` and every model class derived from it (the registry imported: every controller config)."""
    import quadpend.apps.bench.suite  # (the bench suite's models)
    import quadpend.apps.robustness  # (the scorecard specs)
    import quadpend.apps.sweep  # (the sweep specs)
    import quadpend.controllers.registry  # noqa: F401 - registers the shipped controllers' configs

    out, todo = [], [base]
    while todo:
        c = todo.pop()
        out.append(c)
        todo.extend(c.__subclasses__())
    return out


def test_no_model_takes_a_boolean_for_a_number():
    """Every scenario section, controller config, schedule, sweep, scorecard and bench-suite model a
    stranger's file is validated into refuses ``true``/``false`` in every field that takes no boolean (naming the field), and still
    takes them where a field does (a planted bug: the refusal dropped from one base turns this red)."""
    from pydantic import ValidationError

    from quadpend.core.schema import RefuseBool, admits_bool

    models = _models(RefuseBool)
    names = {c.__name__ for c in models}
    assert {"Scenario", "NMPCConfig", "SweepSpec", "RampSchedule", "RobustnessSpec", "Suite"} <= names
    refused = taken = 0
    for cls in models:
        for name, field in cls.model_fields.items():
            if admits_bool(field.annotation):
                continue
            with pytest.raises(ValidationError) as e:
                cls.model_validate({name: True})
            assert [(err["loc"], err["type"]) for err in e.value.errors()] == [((name,), "bool_for_number")], (
                cls,
                name,
            )
            refused += 1
    assert refused > 100
    from quadpend.controllers.config import HoverDesign

    assert admits_bool(HoverDesign.model_fields["model_motor_lag"].annotation)
    scenario_from_dict({**BASE, "controller": {"type": "mpc", "model_motor_lag": True, "compensate_latency": False}})
    taken += 1
    assert taken
