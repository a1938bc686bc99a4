"""A refusal test for every validator of the files a user writes: each constraint gets its own case
that must raise a ScenarioError naming its field, beside a value just inside it that must pass (so a
deleted validator, or one that refuses everything, fails here). The declarative bounds (gt, ge, lt,
le, max_length) are found by walking the models; the custom validators are listed by hand, one case
each (the fuzz tests cannot stand in: they accept "raises, or builds a sane run")."""

from __future__ import annotations

import copy
import typing

import pytest
from pydantic import BaseModel

from helpers import write_yaml
from quadpend.sim.scenario import Scenario, ScenarioError, scenario_from_dict

#: a valid scenario holding one of every section, disturbance and fault type
BASE = {
    "name": "v",
    "seed": 0,
    "model": {
        "preset": "paper",
        "overrides": {"pendulum_mass_kg": 0.01},
        "plant_scale": {"vehicle_mass_kg": 1.1},
        "plant_overrides": {"pivot_offset_m": 0.02},
    },
    "timing": {"duration_s": 2.0, "ctrl_dt_s": 0.1, "physics_dt_s": 0.002, "latency_steps": 0},
    "x0": {"r": 0.01, "x": 0.2},
    "controller": {"type": "mpc", "horizon": 10, "Q": 10.0, "R": 0.1},
    "actuators": {"band_N": 0.1},
    "constraints": {"r": 0.25},
    "sensors": {"channels": "full_state", "noise_std": 0.001, "bias": {"x": 0.0}, "dropout_prob": 0.01},
    "disturbances": [
        {"type": "wind", "force_N": {"x": 0.1}, "windows": [[0.5, 1.0]]},
        {"type": "step", "at_s": 0.5, "until_s": 1.0, "force_N": {"y": 0.05}},
        {"type": "gust", "std_N": {"x": 0.01}, "tau_s": 0.5, "start_s": 0.1, "stop_s": 1.5},
        {"type": "dryden", "severity": "light", "start_s": 0.1, "stop_s": 1.5},
    ],
    "faults": [
        {"type": "rotor_loss", "rotor": 1, "effectiveness": 0.9, "at_s": 0.5, "until_s": 1.5},
        {"type": "rotor_stuck", "rotor": 2, "at_s": 0.5},
        {"type": "thrust_bias", "rotor": 3, "bias_N": 0.01, "at_s": 0.5},
        {"type": "sensor_bias", "bias": {"x": 0.01}, "at_s": 0.2, "until_s": 1.0},
        {"type": "sensor_freeze", "channels": ["x"], "at_s": 0.2, "until_s": 0.3},
        {"type": "dropout_burst", "channels": ["y"], "at_s": 0.2, "until_s": 0.3},
        {"type": "latency_step", "latency_steps": 1, "at_s": 1.0},
    ],
    "references": {
        "setpoints": [{"at_s": 1.0, "x": 0.5}],
        "circle": {"radius_m": 1.0, "omega_radps": 0.5, "altitude_m": 0.0, "start_s": 0.5},
    },
    "recording": {"rate_hz": 50.0},
    "termination": {"max_pendulum_angle_deg": 50.0},
    "metrics": {"settling_fraction": 0.02, "settling_floor": 1e-4},
    "expect": {"settling_time_s.x": {"max": 6.0}},
}


def _fmt(path: tuple) -> str:
    s = ""
    for p in path:
        s += f"[{p}]" if isinstance(p, int) else (f".{p}" if s else p)
    return s


def _set(doc: dict, path: tuple, value) -> dict:
    d = copy.deepcopy(doc)
    node = d
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return d


def _models(a) -> list[type]:
    if isinstance(a, type) and issubclass(a, BaseModel):
        return [a]
    return [m for x in typing.get_args(a) for m in _models(x)]


def _walk(model, doc, path=()):
    """(path, field) of every field of every model the base document reaches."""
    for name, f in model.model_fields.items():
        p = (*path, name)
        yield p, f
        value = doc.get(name) if isinstance(doc, dict) else None
        subs = _models(f.annotation)
        if name == "controller" and model is Scenario:
            from quadpend.controllers import registry

            subs = [registry.get(value["type"]).config]
        if isinstance(value, dict) and subs:
            yield from _walk(subs[0] if len(subs) == 1 else _tagged(subs, value), value, p)
        elif isinstance(value, list) and subs:
            for i, item in enumerate(value):
                if isinstance(item, dict):
                    yield from _walk(_tagged(subs, item), item, (*p, i))


def _tagged(models: list[type], item: dict):
    for m in models:
        t = m.model_fields.get("type")
        if t is not None and item.get("type") in typing.get_args(t.annotation):
            return m
    return models[0]


def _metadata(f) -> list:
    """A field's constraints, also those inside ``Optional[...]`` / unions of annotated types."""
    out = list(f.metadata)

    def inner(a):
        if typing.get_origin(a) is typing.Annotated:
            out.extend(typing.get_args(a)[1:])
            inner(typing.get_args(a)[0])
        else:
            for x in typing.get_args(a):
                inner(x)

    inner(f.annotation)
    return out


def _bound_cases():
    seen = set()
    for path, f in _walk(Scenario, BASE):
        for meta in _metadata(f):
            for attr in ("gt", "ge", "lt", "le"):
                v = getattr(meta, attr, None)
                if v is None or isinstance(v, bool):
                    continue
                if path[-1] == "seed" and attr == "le":
                    continue  # (2**63 - 1: covered by test_edges' seed cases)
                step = 1 if f.annotation is int or (isinstance(v, int) and "steps" in path[-1]) else 1e-6 * (1 + abs(v))
                bad = {"gt": v, "ge": v - step, "lt": v, "le": v + step}[attr]
                good = {"gt": v + step, "ge": v, "lt": v - step, "le": v}[attr]
                key = (path, attr)
                if key not in seen:
                    seen.add(key)
                    yield pytest.param(path, bad, good, id=f"{_fmt(path)}-{attr}-{v:g}")


BOUNDS = list(_bound_cases())


#: the declared bounds the schema holds today: a bound deleted from a model disappears from the walk,
#: so it is named here to fail loudly (add a new bound here when you declare one)
EXPECTED_BOUNDS = {
    "actuators.band_N-gt-0",
    "controller.horizon-gt-0",
    "controller.horizon-le-500",
    "controller.horizon_s-gt-0",
    "controller.max_yaw_error_rad-gt-0",
    "controller.soft_weight-gt-0",
    "controller.terminal_cost-gt-0",
    "controller.terminal_scale-gt-0",
    "disturbances[2].tau_s-gt-0",
    "faults[0].at_s-ge-0",
    "faults[0].effectiveness-ge-0",
    "faults[0].effectiveness-le-1",
    "faults[1].at_s-ge-0",
    "faults[1].thrust_N-ge-0",
    "faults[2].at_s-ge-0",
    "faults[3].at_s-ge-0",
    "faults[4].at_s-ge-0",
    "faults[5].at_s-ge-0",
    "faults[6].at_s-ge-0",
    "faults[6].latency_steps-ge-0",
    "metrics.settling_floor-gt-0",
    "metrics.settling_fraction-gt-0",
    "metrics.settling_fraction-lt-1",
    "recording.rate_hz-gt-0",
    "references.setpoints[0].at_s-ge-0",
    "seed-ge-0",
    "sensors.dropout_prob-ge-0",
    "sensors.dropout_prob-lt-1",
    "sensors.noise_std-ge-0",
    "termination.max_pendulum_angle_deg-gt-0",
    "termination.max_pendulum_angle_deg-le-180",
    "timing.ctrl_dt_s-gt-0",
    "timing.duration_s-gt-0",
    "timing.latency_steps-ge-0",
    "timing.physics_dt_s-gt-0",
}


def test_no_declared_bound_was_dropped():
    assert {p.id for p in BOUNDS} == EXPECTED_BOUNDS


def test_the_walk_finds_the_bounds_of_every_section():
    found = {_fmt(p.values[0]).split("[")[0].split(".")[0] for p in BOUNDS}
    assert {
        "seed",
        "timing",
        "sensors",
        "disturbances",
        "faults",
        "termination",
        "metrics",
        "controller",
        "actuators",
        "recording",
    } <= found, found
    assert len(BOUNDS) >= 25


@pytest.mark.parametrize("path, bad, good", BOUNDS)
def test_a_declared_bound_is_refused_naming_its_field_and_its_boundary_passes(path, bad, good):
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(_set(BASE, path, bad), "v.yaml")
    assert e.value.field == _fmt(path), (str(e.value), _fmt(path))
    scenario_from_dict(_set(BASE, path, good), "v.yaml")  # just inside: accepted


#: (change: {dotted path: value}, the field the error must name, a good neighbour of the change)
CUSTOM = [
    ({"timing.latency_steps": 20}, "timing", {"timing.latency_steps": 19}),  # not shorter than the run
    ({"actuators": {"band_N": 0.1, "lower_N": -0.1}}, "actuators", {"actuators": {"band_N": 0.1}}),
    ({"actuators": {"lower_N": 0.0}}, "actuators", {"actuators": {"lower_N": -0.01}}),
    ({"actuators": {"upper_N": 0.0}}, "actuators", {"actuators": {"upper_N": 0.01}}),
    ({"sensors.channels": ["x", "nope"]}, "sensors", {"sensors.channels": ["x", "y"]}),
    ({"sensors.channels": ["x", "x"]}, "sensors", {"sensors.channels": ["x"]}),
    (
        {"sensors": {"channels": ["x"], "noise_std": {"y": 0.1}}},
        "sensors",
        {"sensors": {"channels": ["x"], "noise_std": {"x": 0.1}}},
    ),
    (
        {"sensors": {"channels": ["x"], "bias": {"y": 0.1}}},
        "sensors",
        {"sensors": {"channels": ["x"], "bias": {"x": 0.1}}},
    ),
    ({"sensors.noise_std": -0.1}, "sensors.noise_std", {"sensors.noise_std": 0.0}),
    ({"sensors.dropout_prob": 1.0}, "sensors.dropout_prob", {"sensors.dropout_prob": 0.99}),
    (
        {"references.circle.radius_m": {"ramp": {"start": 1.0, "end": -0.5, "t0_s": 0.0, "t1_s": 1.0}}},
        "references.circle",
        {"references.circle.radius_m": {"ramp": {"start": 1.0, "end": 0.5, "t0_s": 0.0, "t1_s": 1.0}}},
    ),
    (
        {"references.circle.radius_m": {"ramp": {"start": 1.0, "end": 0.5, "t0_s": 1.0, "t1_s": 0.5}}},
        "references.circle.radius_m.ramp",
        {"references.circle.radius_m": {"ramp": {"start": 1.0, "end": 0.5, "t0_s": 0.5, "t1_s": 1.0}}},
    ),
    (
        {"references.circle.omega_radps": {"steps": [[1.0, 0.5], [0.5, 0.6]]}},
        "references.circle.omega_radps",
        {"references.circle.omega_radps": {"steps": [[0.5, 0.5], [1.0, 0.6]]}},
    ),
    ({"termination.max_abs": {"xx": 1.0}}, "termination.max_abs", {"termination.max_abs": {"x": 1.0}}),
    ({"name": "../x"}, "name", {"name": "x"}),
    ({"x0": {"rr": 0.1}}, "x0", {"x0": {"r": 0.1}}),
    ({"constraints": {"r": 0.0}}, "constraints", {"constraints": {"r": 0.01}}),
    ({"constraints": {"nope": 1.0}}, "constraints", {"constraints": {"beta": 1.0}}),
    ({"controller": {"type": "nosuch"}}, "controller.type", {"controller": {"type": "lqr"}}),
    ({"expect": {"nosuch": {"max": 1}}}, "expect", {"expect": {"status": "ok"}}),
    ({"expect": {"settling_time_s.nope": {"max": 1}}}, "expect", {"expect": {"settling_time_s.r": {"max": 1}}}),
    (
        {"model.plant_scale": {"vehicle_mass_kg": 1e4}},
        "model.plant_scale",
        {"model.plant_scale": {"vehicle_mass_kg": 10.0}},
    ),
    ({"model.plant_scale": {"nope": 1.0}}, "model.plant_scale", {"model.plant_scale": {"arm_length_m": 1.0}}),
    (
        {"model.plant_overrides": {"nope": 1.0}},
        "model.plant_overrides",
        {"model.plant_overrides": {"arm_length_m": 0.2}},
    ),
    ({"disturbances[0].windows": [[1.0, 0.5]]}, "disturbances[0].windows", {"disturbances[0].windows": [[0.5, 1.0]]}),
    ({"disturbances[3].stop_s": 0.05}, "disturbances[3].stop_s", {"disturbances[3].stop_s": 0.2}),
    ({"disturbances[3].altitude_m": -1.0}, "disturbances[3].altitude_m", {"disturbances[3].altitude_m": 10.0}),
    ({"disturbances[3].airspeed_mps": -1.0}, "disturbances[3].airspeed_mps", {"disturbances[3].airspeed_mps": 5.0}),
    (
        {"disturbances[3].direction_deg": float("nan")},
        "disturbances[3].direction_deg",
        {"disturbances[3].direction_deg": 90.0},
    ),
    ({"disturbances[3].cd_area_m2": -0.1}, "disturbances[3].cd_area_m2", {"disturbances[3].cd_area_m2": 0.01}),
    (
        {"disturbances[3].air_density_kgpm3": 0.0},
        "disturbances[3].air_density_kgpm3",
        {"disturbances[3].air_density_kgpm3": 1.2},
    ),
    ({"faults[0].until_s": 0.4}, "faults[0]", {"faults[0].until_s": 0.6}),
    ({"faults[0].rotor": 5}, "faults[0].rotor", {"faults[0].rotor": 4}),
    ({"faults[4].channels": []}, "faults[4].channels", {"faults[4].channels": ["y"]}),
    ({"controller.solver": "nosuch"}, "controller.solver", {"controller.solver": "daqp"}),
    (
        {"controller": {"type": "mpc", "solver": "osqp", "formulation": "condensed"}},
        "controller.formulation",
        {"controller": {"type": "mpc", "solver": "osqp", "formulation": "sparse"}},
    ),
    ({"controller": {"type": "lqr", "Q": -1.0}}, "controller.Q", {"controller": {"type": "lqr", "Q": 0.0}}),
    (
        {"controller": {"type": "lqr", "Q": {"nope": 1.0}}},
        "controller.Q",
        {"controller": {"type": "lqr", "Q": {"x": 1.0}}},
    ),
    (
        {"controller": {"type": "lqr", "R": {"u9": 1.0}}},
        "controller.R",
        {"controller": {"type": "lqr", "R": {"u1": 1.0}}},
    ),
    (
        {"controller": {"type": "output_mpc", "tracked": ["nope"]}},
        "controller.tracked",
        {"controller": {"type": "output_mpc", "tracked": ["x", "y"]}},
    ),
]


def _apply(doc: dict, change: dict) -> dict:
    from quadpend.sim.overrides import apply_overrides

    d = copy.deepcopy(doc)
    plain = {k: v for k, v in change.items() if "." not in k and "[" not in k}
    d.update(copy.deepcopy(plain))
    apply_overrides(d, {k: v for k, v in change.items() if k not in plain})
    return d


@pytest.mark.parametrize(
    "change, field, good", CUSTOM, ids=[c[1] + ":" + str(next(iter(c[0].values())))[:30] for c in CUSTOM]
)
def test_a_custom_validator_refuses_naming_its_field_and_a_neighbour_passes(change, field, good):
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(_apply(BASE, change), "v.yaml")
    assert e.value.field == field, str(e.value)
    scenario_from_dict(_apply(BASE, good), "v.yaml")


@pytest.mark.parametrize(
    "change, field",
    [
        ({"timing.duration_s": 1.05}, "timing.duration_s"),  # not a whole number of periods
        ({"timing.ctrl_dt_s": 0.003}, "timing.ctrl_dt_s"),  # not a multiple of the physics step
        ({"model.overrides": {"motor_tau_s": 0.001}}, "model.overrides.motor_tau_s"),  # shorter than a physics step
        ({"model.overrides": {"motor_tau_s": 2.0}}, "model.overrides.motor_tau_s"),  # not a rotor's time constant
        ({"recording.rate_hz": 333.0}, "recording.rate_hz"),  # does not divide the physics rate
        ({"recording.rate_hz": 1000.0}, "recording.rate_hz"),  # above the physics rate
        ({"model.preset": "nosuch"}, "model.preset"),
    ],
)
def test_what_only_a_build_checks_is_refused_naming_its_field(change, field):
    from quadpend.pipeline import build

    d = _apply({k: v for k, v in BASE.items() if k not in ("references", "faults", "disturbances")}, change)
    with pytest.raises(ScenarioError) as e:
        build(scenario_from_dict(d, "v.yaml"), "v.yaml")
    assert e.value.field == field, str(e.value)


SWEEP = {"name": "s", "base": "lqr_hover", "grid": {"x0.x": [0.1]}}


@pytest.mark.parametrize(
    "change, field",
    [
        ({"grid": {"x0.x": []}}, "grid"),
        ({"zip": {"x0.x": [1, 2], "x0.y": [1]}}, "zip"),
        ({"random": {"n": 0, "axes": {"x0.x": {"uniform": [0, 1]}}}}, "random.n"),
        ({"random": {"n": 2, "axes": {"x0.x": {"uniform": [0, 1], "normal": [0, 1]}}}}, "random.axes.x0.x"),
        ({"random": {"n": 2, "axes": {"x0.x": {"uniform": [1, 0]}}}}, "random.axes.x0.x"),
        ({"random": {"n": 2, "axes": {"x0.x": {"normal": [0, -1]}}}}, "random.axes.x0.x"),
        ({"repeat": 0}, "repeat"),
        ({"name": "a/b"}, "name"),
        ({"grid": {"x0..x": [1]}}, ""),
        ({"repeat": 30000}, ""),
    ],
)
def test_a_sweep_validator_refuses_naming_its_field(tmp_path, change, field):
    from quadpend.apps.sweep import load_spec

    with pytest.raises(ScenarioError) as e:
        load_spec(write_yaml(tmp_path, {**SWEEP, **change}, "s.yaml"))
    assert e.value.field == field, str(e.value)
    load_spec(write_yaml(tmp_path, SWEEP, "ok.yaml"))


ROB = {
    "name": "r",
    "base": "lqr_hover",
    "seeds": 2,
    "controllers": {"lqr": {"controller": {"type": "lqr"}}},
    "axes": {"m": {"path": "model.plant_scale.vehicle_mass_kg", "levels": [1.0, 1.1]}},
}


@pytest.mark.parametrize(
    "change, field",
    [
        ({"controllers": {}}, "controllers"),
        ({"controllers": {"a/b": {"controller": {"type": "lqr"}}}}, "controllers"),
        ({"axes": {"m": {"levels": [1.0]}}}, "axes.m"),  # a list of levels needs a path
        ({"axes": {"m": {"path": "x0.x", "levels": []}}}, "axes.m"),
        ({"seeds": [1, 1]}, "seeds"),
        ({"seeds": 0}, "seeds"),
        ({"x0_jitter": {"nope": 0.1}}, "x0_jitter"),
        ({"x0_jitter": {"x": 20.0}}, "x0_jitter.x"),
        ({"settling_state": "nope"}, "settling_state"),
        ({"success": {"nosuch": {"max": 1}}}, "success"),
    ],
)
def test_a_robustness_validator_refuses_naming_its_field(tmp_path, change, field):
    from quadpend.apps.robustness import load_spec

    with pytest.raises(ScenarioError) as e:
        load_spec(write_yaml(tmp_path, {**ROB, **change}, "r.yaml"))
    assert e.value.field == field, str(e.value)
    load_spec(write_yaml(tmp_path, ROB, "ok.yaml"))
