"""Scenario files: YAML loaded with ``safe_load`` into a strict pydantic v2 schema, keyed by names.

Errors name the file, the line and the field: ``scenarios/x.yaml:7: controller.kdd: Extra inputs
are not permitted``. See the README's "Scenario schema" for every section.
"""

from __future__ import annotations

import math
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import yaml
from pydantic import (
    Field,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    ValidationError,
    field_validator,
    model_validator,
)

from quadpend.controllers import registry
from quadpend.controllers.config import ControllerConfig
from quadpend.core import yamlio
from quadpend.core.fsio import name_problem
from quadpend.core.layout import STATES
from quadpend.core.schedule import Schedule
from quadpend.core.schema import Strict as _Strict
from quadpend.core.schema import Vec3  # noqa: F401  (part of the schema: forces by axis)
from quadpend.core.suggest import did_you_mean
from quadpend.plant.disturbance_types import DisturbanceSpec
from quadpend.plant.faults import FaultSpec
from quadpend.plant.references import Reference
from quadpend.plant.sensors import SensorSuite

if TYPE_CHECKING:
    from pydantic_core import ErrorDetails

#: the most disturbances, and the most faults, one scenario may hold
MAX_COMPONENTS = 64
#: the largest seed (results tables store seeds as 64-bit integers)
MAX_SEED = 2**63 - 1


def printable(text: str) -> str:
    """``text`` with control characters (a newline in a file name) escaped, so a message stays one line."""
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in str(text))


class ScenarioError(ValueError):
    """A scenario that cannot be loaded or built; ``str()`` is one line naming file, line and field."""

    def __init__(self, source: str, field: str, message: str, line: int | None = None):
        message = " ".join(str(message).split())  # one line, whatever the cause printed (e.g. MuJoCo)
        if len(message) > 500:
            message = message[:497] + "..."
        self.source, self.field, self.message, self.line = source, field, message, line
        where = f"{printable(source)}:{line}" if line else printable(source)
        super().__init__(f"{where}: {field}: {message}" if field else f"{where}: {message}")


#: QuadParams fields a truth plant may perturb (``model.plant_scale`` / ``model.plant_overrides``)
PLANT_FIELDS = (
    "vehicle_mass_kg",
    "vehicle_inertia_kgm2",
    "arm_length_m",
    "pendulum_length_m",
    "pendulum_mass_kg",
    "yaw_coefficient_m",
    "rotor_thrust_gain",
    "pivot_offset_m",
    "motor_tau_s",
    "thrust_min_N",
    "thrust_max_N",
    "pendulum_gyration_radius_m",
)


def _check_plant_fields(d: dict) -> dict:
    for k in d:
        if k not in PLANT_FIELDS:
            raise ValueError(f"unknown plant parameter {k!r}; known: {', '.join(PLANT_FIELDS)}")
    return d


class ModelSection(_Strict):
    """The parameters: a preset with ``overrides`` (plant and controllers alike), and a truth plant
    that may differ from what the controllers design on (model mismatch): ``plant_scale`` multiplies
    the plant's value of a field (every component of a vector field), ``plant_overrides`` sets it."""

    preset: str = Field(default="paper", description="parameter preset: paper or physical")
    overrides: dict[str, float] = Field(default_factory=dict, description="QuadParams fields to change")
    plant_scale: dict[str, float] = Field(
        default_factory=dict,
        description="factor on the truth plant's value of a field; the controllers design on the nominal value",
    )
    plant_overrides: dict[str, float | list[float]] = Field(
        default_factory=dict,
        description="the truth plant's value of a field (e.g. pivot_offset_m: 0.05, "
        "rotor_thrust_gain: [1, 1, 0.9, 1]); the controllers design on the nominal",
    )

    @field_validator("plant_scale")
    @classmethod
    def _scale(cls, d):
        _check_plant_fields(d)
        for k, v in d.items():
            if not (np.isfinite(v) and 1e-3 <= v <= 1e3):
                raise ValueError(f"plant_scale of {k!r} must be a factor in [0.001, 1000], got {v}")
        return d

    @field_validator("plant_overrides")
    @classmethod
    def _plant(cls, d):
        return _check_plant_fields(d)


class Timing(_Strict):
    duration_s: PositiveFloat = 10.0
    """length of the run, s (a whole number of control periods)"""
    ctrl_dt_s: PositiveFloat = 0.1
    """control period, s (a whole number of physics steps)"""
    physics_dt_s: PositiveFloat | None = Field(default=None, description="override the MJCF timestep")
    latency_steps: NonNegativeInt = Field(
        default=0, strict=True, description="controller latency in whole control periods"
    )

    @model_validator(mode="after")
    def _latency_within_run(self):
        if self.latency_steps * self.ctrl_dt_s >= self.duration_s:
            raise ValueError(
                f"latency_steps = {self.latency_steps} ({self.latency_steps * self.ctrl_dt_s:g} s) "
                f"is not shorter than the run ({self.duration_s:g} s): no command would ever act"
            )
        return self


class Actuators(_Strict):
    """Thrust band the runner clips to, as deviations from hover in N per rotor. Default: the preset's
    physical limits. ``band_N: b`` is shorthand for lower = -b, upper = +b."""

    band_N: PositiveFloat | None = None
    """a symmetric band: lower = -band_N, upper = +band_N, N per rotor about hover"""
    lower_N: float | None = None
    """the lowest thrust deviation the runner applies, N per rotor (negative)"""
    upper_N: float | None = None
    """the highest thrust deviation the runner applies, N per rotor (positive)"""

    @model_validator(mode="after")
    def _consistent(self):
        if self.band_N is not None and (self.lower_N is not None or self.upper_N is not None):
            raise ValueError("give band_N or lower_N/upper_N, not both")
        if self.lower_N is not None and self.lower_N >= 0:
            raise ValueError("lower_N must be negative (a deviation below hover)")
        if self.upper_N is not None and self.upper_N <= 0:
            raise ValueError("upper_N must be positive (a deviation above hover)")
        return self

    def band(self, params) -> tuple[np.ndarray, np.ndarray]:
        """(lower (4,), upper (4,)) thrust deviations from hover, N, never beyond ``params``' limits."""
        lo, hi = params.input_lower_N, params.input_upper_N
        if self.band_N is not None:
            lo, hi = -self.band_N, self.band_N
        lo = self.lower_N if self.lower_N is not None else lo
        hi = self.upper_N if self.upper_N is not None else hi
        return np.full(4, max(lo, params.input_lower_N)), np.full(4, min(hi, params.input_upper_N))


SENSOR_EXTRA_CHANNELS = ("omega_x", "omega_y", "omega_z")


class Sensors(_Strict):
    """Measured channels (16-state names, or body rates omega_x/y/z in rad/s), with white noise
    (standard deviation per channel, SI units), constant bias and per-sample dropout probability."""

    channels: Literal["full_state"] | list[str] = "full_state"
    """the measured channels: full_state, or a list of 16-state names and omega_x/y/z (body rates, rad/s)"""
    noise_std: NonNegativeFloat | dict[str, NonNegativeFloat] = Field(
        default=0.0, description="white noise, standard deviation per sample (SI units): one for all, or by channel"
    )
    bias: dict[str, float] = Field(default_factory=dict)
    """a constant added to a channel, by name (SI units)"""
    dropout_prob: float = Field(default=0.0, ge=0.0, lt=1.0)
    """probability that a sample drops out (the controller sees the last valid value, valid = false)"""

    def channel_names(self) -> tuple[str, ...]:
        return STATES.names if self.channels == "full_state" else tuple(self.channels)

    @model_validator(mode="after")
    def _names(self):
        names = self.channel_names()
        known = STATES.names + SENSOR_EXTRA_CHANNELS
        for n in names:
            if n not in known:
                raise ValueError(f"unknown channel {n!r}; known: {', '.join(known)}")
        if len(set(names)) != len(names):
            raise ValueError("channels must not repeat")
        named = list(self.bias) + (list(self.noise_std) if isinstance(self.noise_std, dict) else [])
        for n in named:
            if n not in names:
                raise ValueError(f"noise/bias for {n!r}, which is not a measured channel")
        return self  # (noise_std >= 0: its type)

    def build(self, rng: np.random.Generator) -> SensorSuite:
        """The sensor suite of this section (``rng``: its own child stream of the scenario seed)."""
        names = self.channel_names()
        if isinstance(self.noise_std, dict):
            std = np.array([self.noise_std.get(n, 0.0) for n in names])
        else:
            std = np.full(len(names), float(self.noise_std))
        bias = np.array([self.bias.get(n, 0.0) for n in names])
        return SensorSuite(names, std, bias, self.dropout_prob, rng)


class Setpoint(_Strict):
    """From ``at_s`` on, hold these position/yaw targets (others keep their previous value)."""

    at_s: float = Field(ge=0.0)
    """the time the setpoint takes effect, s"""
    x: float | None = None
    """position target x, m (world frame)"""
    y: float | None = None
    """position target y, m"""
    z: float | None = None
    """altitude target, m"""
    alpha: float | None = None
    """heading target, rad"""


class Circle(_Strict):
    """Circular reference: radius R(t) m, angular rate Omega(t) rad/s, altitude z(t) m."""

    radius_m: Schedule
    """radius R(t), m: a number, or a ramp/steps schedule"""
    omega_radps: Schedule
    """angular rate Omega(t), rad/s: a number or a schedule"""
    altitude_m: Schedule = 0.0
    """altitude z(t), m: a number or a schedule"""
    start_s: float = 0.0
    """the time the vehicle starts to fly the circle, s"""
    start_on_circle: bool = Field(
        False, description="start on the nominal circle at t = 0; x0 then gives offsets in the rotating frame C"
    )

    @model_validator(mode="after")
    def _radius(self):
        from quadpend.core.schedule import value_range

        lo, _ = value_range(self.radius_m)
        if lo < 0:
            raise ValueError(f"radius_m must be >= 0, the schedule reaches {lo} m")
        return self


class References(_Strict):
    setpoints: list[Setpoint] = Field(default_factory=list)
    """position and heading setpoints, each from its at_s on"""
    circle: Circle | None = None
    """a circular reference (flown by the adaptive MPC)"""

    def build(self, duration_s: float) -> Reference:
        """The reference of this section over a run of ``duration_s``."""
        setpoints = [
            (sp.at_s, {k: v for k, v in sp.model_dump().items() if k != "at_s" and v is not None})
            for sp in self.setpoints
        ]
        return Reference(setpoints, self.circle, duration_s)


class Recording(_Strict):
    enabled: bool = True
    """write a .rrd recording when the run is saved"""
    rate_hz: PositiveFloat = Field(default=50.0, description="rate of the recorded true state and 3D scene")


class Termination(_Strict):
    """The run ends early: ``fell`` when the pendulum tilts beyond the angle, ``diverged`` on NaN or
    when a named state leaves its bound."""

    max_pendulum_angle_deg: float = Field(default=50.0, gt=0.0, le=180.0)
    """the run ends as fell when the pendulum tilts beyond this from the vertical, deg (checked at every physics step)"""
    max_abs: dict[str, float] = Field(
        default_factory=lambda: {"x": 100.0, "y": 100.0, "z": 100.0, "beta": 1.4, "gamma": 1.4}
    )
    """the run ends as diverged when a named state leaves |x_i| <= bound (SI units), checked at every control instant"""

    @field_validator("max_abs")
    @classmethod
    def _n(cls, d):
        return STATES.known(d)


class MetricsSection(_Strict):
    """How metrics are scored: the settling band is max(fraction x initial deviation, floor), in the
    state's units. Widen the floor above the noise level for runs with sensor noise."""

    settling_fraction: float = Field(default=0.02, gt=0.0, lt=1.0)
    """the settling band as a fraction of the initial deviation (or step size)"""
    settling_floor: float = Field(default=1e-4, gt=0.0)
    """the smallest settling band, in the state's unit (raise it above the noise level)"""


class Bound(_Strict):
    min: float | None = None
    """the metric must be at least this (null: no lower bound)"""
    max: float | None = None
    """the metric must be at most this (null: no upper bound)"""

    @model_validator(mode="after")
    def _ordered(self):
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"min {self.min:g} is above max {self.max:g}: no value can meet the bound")
        return self


ExpectValue = Bound | str | bool


class Scenario(_Strict):
    name: str = ""
    """the run's name (file names of its outputs); default: the file's name"""
    description: str = ""
    """one line for `quadpend list`"""
    seed: int = Field(
        0,
        strict=True,
        ge=0,
        le=MAX_SEED,
        description="one numpy Generator; sensors and each disturbance get child streams (0 .. 2**63 - 1)",
    )
    model: ModelSection = ModelSection()
    """parameters and model mismatch"""
    timing: Timing = Timing()
    """run length, control period, physics step, latency"""
    x0: dict[str, float] = Field(default_factory=dict, description="initial 16-state by name")
    controller: Any = Field(
        default_factory=lambda: registry.validate({"type": "lqr"}),
        description="a registered controller type and its config fields",
    )
    actuators: Actuators = Actuators()
    """the thrust band the runner clips commands to"""
    constraints: dict[str, float] = Field(default_factory=dict, description="|x_i| <= bound, by state name")
    sensors: Sensors = Sensors()
    """what the controller measures, with noise, bias and dropout"""
    disturbances: list[DisturbanceSpec] = Field(
        default_factory=list,
        max_length=MAX_COMPONENTS,
        description=f"at most {MAX_COMPONENTS} (each acts at every physics step)",
    )
    faults: list[FaultSpec] = Field(
        default_factory=list,
        max_length=MAX_COMPONENTS,
        description=f"rotor, sensor and timing faults from a time on (at most {MAX_COMPONENTS})",
    )
    references: References = References()
    """setpoints and the circle"""
    recording: Recording = Recording()
    """what the .rrd holds"""
    termination: Termination = Termination()
    """when a run ends early"""
    metrics: MetricsSection = MetricsSection()
    """how settling is scored"""
    expect: dict[str, ExpectValue] = Field(default_factory=dict)
    """bounds on metrics by dotted path (settling_time_s.x: {max: 6}; status: ok): quadpend run --check exits 1 when one fails"""

    @field_validator("name")
    @classmethod
    def _file_name(cls, v):
        problem = name_problem(v) if v else None
        if problem:
            raise ValueError(problem)
        return v

    @field_validator("x0", "constraints")
    @classmethod
    def _states(cls, d):
        return STATES.known(d)

    @field_validator("constraints")
    @classmethod
    def _positive(cls, d):
        for k, v in d.items():
            if not v > 0:
                raise ValueError(f"bound for {k!r} must be positive, got {v}")
        return d

    @field_validator("controller", mode="before")
    @classmethod
    def _controller(cls, v) -> ControllerConfig:
        return registry.validate(v)

    @field_validator("expect")
    @classmethod
    def _expect(cls, d):
        from quadpend.sim.metrics import KNOWN_METRICS

        per_state = ("settling_time_s", "overshoot_pct", "final_abs_error", "max_abs_error", "constraint_violation")
        for k in d:
            parts = k.split(".")
            if parts[0] not in KNOWN_METRICS:
                raise ValueError(f"unknown metric {k!r}; known: {', '.join(KNOWN_METRICS)}")
            if parts[0] == "steps" and len(parts) > 2:
                parts = parts[2:]  # steps.<i>.<metric>.<state>
            if parts[0] in per_state and len(parts) > 1 and parts[1] not in STATES:
                raise ValueError(f"{k!r}: {parts[1]!r} is not a state; known: {', '.join(STATES.names)}")
        return d

    # ---- derived timing -------------------------------------------------------------------
    def physics_dt(self, default_s: float) -> float:
        return self.timing.physics_dt_s or default_s

    def n_ctrl(self) -> int:
        """Control periods in the run; ValueError when ``duration_s`` is not a whole number of them (it
        would be rounded silently)."""
        t = self.timing
        periods = t.duration_s / t.ctrl_dt_s
        if abs(periods - round(periods)) > 1e-6 * max(1.0, periods):
            lo, hi = math.floor(periods) * t.ctrl_dt_s, math.ceil(periods) * t.ctrl_dt_s
            use = f"{round(lo, 9):g} or {round(hi, 9):g}" if lo > 0 else f"{round(hi, 9):g}"  # (0 is refused)
            raise ValueError(
                f"duration_s = {t.duration_s:g} s is not a whole number of control periods "
                f"({t.ctrl_dt_s:g} s): use {use}"
            )
        return max(1, round(periods))

    def steps_per_ctrl(self, physics_dt_s: float) -> int:
        n = self.timing.ctrl_dt_s / physics_dt_s
        if not math.isfinite(n) or abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError(
                f"ctrl_dt_s = {self.timing.ctrl_dt_s} must be a multiple of the physics step {physics_dt_s}"
            )
        return round(n)

    def steps_per_record(self, physics_dt_s: float) -> int:
        """Physics steps between recorded samples: the physics rate divided by the recording rate, a
        whole number (the trajectory keeps every physics step; the recording only decimates it, so any
        rate that divides the physics rate works with any control rate); ValueError otherwise."""
        physics_hz = 1.0 / physics_dt_s
        if self.recording.rate_hz > physics_hz * (1 + 1e-9):
            raise ValueError(
                f"recording.rate_hz = {self.recording.rate_hz:g} exceeds the physics rate "
                f"{physics_hz:g} Hz (nothing happens between physics steps)"
            )
        if self.recording.rate_hz * self.timing.duration_s < 1.0:
            raise ValueError(
                f"recording.rate_hz = {self.recording.rate_hz:g} records no sample after t = 0 in a "
                f"{self.timing.duration_s:g} s run"
            )
        ratio = 1.0 / (self.recording.rate_hz * physics_dt_s)  # (finite where 1 / physics_dt_s overflows)
        if not math.isfinite(ratio):
            raise ValueError(
                f"recording.rate_hz = {self.recording.rate_hz:g} with a physics step of {physics_dt_s:g} s "
                "is no sampling period"
            )
        n = max(1, round(ratio))
        if abs(ratio - n) > 1e-6 * ratio:  # it would be rounded silently (333 Hz recorded at 250 Hz)
            lo, hi = max(1, math.floor(ratio)), math.ceil(ratio)
            near = sorted({round(physics_hz / hi, 6), round(physics_hz / lo, 6)})
            raise ValueError(
                f"recording.rate_hz = {self.recording.rate_hz:g} does not divide the physics rate "
                f"{physics_hz:g} Hz (a sample every {ratio:.4g} physics steps): use "
                + " or ".join(f"{r:g}" for r in near)
                + " Hz"
            )
        return n

    def with_overrides(self, **changes: Any) -> Scenario:
        data = self.model_dump(mode="python")
        data.update(changes)
        return Scenario.model_validate(data)


# ---- loading --------------------------------------------------------------------------------
def _line_map(text: str) -> dict[tuple, int]:
    """1-based line of every mapping key / sequence item, keyed by its path."""
    lines: dict[tuple, int] = {}

    def walk(node, path):
        lines.setdefault(path, node.start_mark.line + 1)
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                p = (*path, k.value)
                lines[p] = k.start_mark.line + 1
                walk(v, p)
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                walk(v, (*path, i))

    try:
        root = yamlio.compose(text)
    except yaml.YAMLError:
        return lines
    if root is not None:
        walk(root, ())
    return lines


def _rank(err: ErrorDetails, data: Any) -> int:
    """Which of pydantic's errors to report (lowest first): an unknown key outside any union (it
    explains a "Field required" beside it: a typo), then what a validator of the matching member said
    (a bad ramp inside ``float | ramp | steps``, not the other members' "extra key"), then a missing
    field, then the rest (type errors of the members that do not match)."""
    loc = tuple(err["loc"])
    in_union = _untagged_member(loc, data)
    kind = err["type"]
    if kind == "extra_forbidden" and not in_union:
        return 0
    if (
        kind not in ("extra_forbidden", "missing")
        and not kind.endswith(("_type", "_parsing"))
        and kind != "union_tag_invalid"
    ):
        return 1
    if kind == "missing" and not in_union:
        return 2
    return 3


def _untagged_member(loc: tuple, data: Any) -> bool:
    """Whether an error's location passes through a member of an untagged union (a label that is not
    in the data); the member a ``type:`` key selects (a tagged union's label is that type) is the one
    the data meant, not "a member"."""
    node = data
    for i, part in enumerate(loc):
        in_dict = isinstance(node, dict) and part in node
        if in_dict or (isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node)):
            node = node[part]
        elif i == len(loc) - 1:
            return False  # the field itself (missing, or an unknown key)
        elif isinstance(node, dict) and node.get("type") == part:
            continue  # the tagged member the data names
        else:
            return True
    return False


def _clean_loc(loc: tuple, data: Any, keep_missing: bool = True) -> tuple:
    """Keep the parts of a pydantic error location that exist in the data (dropping union and tag
    labels such as ``wind`` or ``function-after[...]``); a last part that is missing is the field
    (``keep_missing``: for a missing or an unknown key; not for a union member's label)."""
    out, node = [], data
    for i, part in enumerate(loc):
        present = (isinstance(node, dict) and part in node) or (
            isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node)
        )
        if present:
            out.append(part)
            node = node[part]
        elif keep_missing and i == len(loc) - 1 and isinstance(node, dict) and isinstance(part, str):
            out.append(part)
    return tuple(out)


def _fmt(path: tuple) -> str:
    s = ""
    for p in path:
        s += f"[{p}]" if isinstance(p, int) else (f".{p}" if s else str(p))
    return s


def _parse_field(field: str) -> tuple:
    """``faults[0].rotor`` -> ("faults", 0, "rotor")."""
    out: list = []
    for part in field.replace("[", ".[").split("."):
        if part.startswith("[") and part.endswith("]") and part[1:-1].isdigit():
            out.append(int(part[1:-1]))
        elif part:
            out.append(part)
    return tuple(out)


def _field_at(text: str, mark) -> str:
    """The deepest field whose value holds the YAML position ``mark`` (a value YAML cannot convert;
    in a one-line ``{a: 1, b: 2}`` the one the mark is in, not the line's first), or ""."""
    if mark is None:
        return ""
    try:
        root = yamlio.compose(text)
    except yaml.YAMLError:
        return _field_on_line(text, mark.line + 1)
    best: tuple = ()

    def walk(node, path):
        nonlocal best
        if not (node.start_mark.index <= mark.index <= node.end_mark.index):
            return
        if len(path) > len(best):
            best = path
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                walk(v, (*path, k.value))
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                walk(v, (*path, i))

    if root is not None:
        walk(root, ())
    return _fmt(best) if best else _field_on_line(text, mark.line + 1)


def _field_on_line(text: str, line: int | None) -> str:
    """The deepest field that starts on ``line`` (for a value YAML cannot convert), or ""."""
    if line is None:
        return ""
    paths = [p for p, ln in _line_map(text).items() if ln == line and p]
    return _fmt(max(paths, key=len)) if paths else ""


def line_of(path: tuple, text: str | None) -> int | None:
    """The 1-based line of ``path`` in the YAML ``text``, or of its nearest parent that is there (a
    missing field is reported where its section starts)."""
    if not text:
        return None
    lines = _line_map(text)
    for n in range(len(path), 0, -1):
        if path[:n] in lines:
            return lines[path[:n]]
    return None


def with_line(e: ScenarioError) -> ScenarioError:
    """``e`` with the line of its field added when it has none and its source is a readable file (for
    errors found while building, after the file was validated)."""
    if e.line is not None or not e.field:
        return e
    try:
        text = read_text(Path(e.source), e.source)
    except (ScenarioError, OSError, ValueError):
        return e
    line = line_of(_parse_field(e.field), text)
    return ScenarioError(e.source, e.field, e.message, line) if line else e


def validate_mapping(model, data: Any, source: str, text: str | None = None, what: str = "scenario"):
    """``model.model_validate(data)``; the first error becomes a one-line :class:`ScenarioError`
    naming the field and, given the file's ``text``, its line."""
    if not isinstance(data, dict):
        raise ScenarioError(source, "", f"a {what} must be a YAML mapping")
    try:
        return model.model_validate(data)
    except ValidationError as e:
        errs = e.errors()
        err = min(errs, key=lambda x: _rank(x, data))
        path = _clean_loc(tuple(err["loc"]), data, err["type"] in ("missing", "extra_forbidden"))
        msg = err["msg"].removeprefix("Value error, ")
        node = data.get(path[0]) if path and isinstance(data, dict) else None
        if len(path) == 1 and isinstance(node, dict) and "type" in node and msg.startswith("unknown controller"):
            path += ("type",)  # the type is what is wrong, on its own line
        if err["type"] == "extra_forbidden" and path and isinstance(path[-1], str):
            msg += did_you_mean(path[-1], _keys_at(model, data, path[:-1]))
        line = line_of(path, text)
        raise ScenarioError(source, _fmt(path), msg, line) from None


def _keys_at(model, data: Any, path: tuple) -> list[str]:
    """The field names of the model that validates ``data`` at ``path`` (for a misspelt key's "did you
    mean"): through nested models, lists, mappings, tagged unions (by the item's ``type``) and the
    controller (by its registered config)."""
    from pydantic import BaseModel

    def models(a) -> list[type]:
        if isinstance(a, type) and issubclass(a, BaseModel):
            return [a]
        return [m for x in typing.get_args(a) for m in models(x)]

    node, current = data, [model]
    for part in path:
        nxt: list = []
        for m in current:
            if isinstance(part, str) and isinstance(m, type) and issubclass(m, BaseModel) and part in m.model_fields:
                if m is Scenario and part == "controller":
                    try:
                        nxt = [registry.get(node[part]["type"]).config]
                    except (KeyError, TypeError, registry.UnknownControllerError):
                        nxt = []
                else:
                    nxt += models(m.model_fields[part].annotation)
        if isinstance(part, int):  # a list item: the models the list holds (the same candidates)
            nxt = current
        node = node[part] if isinstance(node, (dict, list)) else None
        if isinstance(node, dict) and "type" in node and len(nxt) > 1:  # a tagged union: its member
            tagged = [
                m
                for m in nxt
                if "type" in m.model_fields and node["type"] in typing.get_args(m.model_fields["type"].annotation)
            ]
            nxt = tagged or nxt
        current = nxt
    return sorted({f for m in current for f in m.model_fields})


def scenario_from_dict(data: Any, source: str = "<scenario>", text: str | None = None) -> Scenario:
    """Validate a mapping into a :class:`Scenario`; errors become one-line :class:`ScenarioError`."""
    scn = validate_mapping(Scenario, data, source, text)
    if not scn.name:
        stem = Path(source).stem if source != "<scenario>" else "scenario"
        problem = name_problem(stem)
        if problem:
            raise ScenarioError(
                source,
                "name",
                f"the file's name {stem!r} cannot name the run ({problem}); give the scenario a name:",
                line_of(("name",), text),
            )
        scn = scn.model_copy(update={"name": stem})
    return scn


def read_text(p: Path, src: str) -> str:
    """The text of a scenario or sweep file (a regular file of at most ``yamlio.MAX_FILE_BYTES``, UTF-8);
    anything else is a :class:`ScenarioError`."""
    from quadpend.core import fsio

    try:
        raw = fsio.read_bytes_capped(p, yamlio.MAX_FILE_BYTES, "scenario file", follow_links=True)
    except FileNotFoundError:
        raise ScenarioError(src, "", "file not found") from None
    except fsio.OutputError as e:
        why = str(e).split(": ", 1)[-1]
        if "bytes" in why:
            why = f"{why} (a scenario or spec is a few kB)"
        raise ScenarioError(src, "", why) from None
    except IsADirectoryError:
        raise ScenarioError(src, "", "a folder, not a file") from None
    except OSError as e:
        raise ScenarioError(src, "", f"cannot read: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(src, "", f"not UTF-8 text (byte {e.start})") from None
    return text.removeprefix("\ufeff")  # a byte-order mark is not part of the YAML


def read_yaml(path: str | Path) -> tuple[Any, str]:
    """(data, text) of a scenario or sweep file, through :mod:`quadpend.core.yamlio` (empty: {});
    errors are a :class:`ScenarioError` with the line."""
    src = str(path)
    text = read_text(Path(path), src)
    try:
        data = yamlio.load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = mark.line + 1 if mark else None
        raise ScenarioError(
            src,
            _field_at(text, mark) if isinstance(e, yaml.constructor.ConstructorError) else "",
            f"invalid YAML: {getattr(e, 'problem', e)}",
            line,
        ) from None
    except (ValueError, OverflowError) as e:  # PyYAML's own conversions, e.g. an integer of over 4300 digits
        raise ScenarioError(src, "", f"invalid YAML value: {str(e)[:200]}") from None
    return (data if data is not None else {}), text


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate one scenario file (an empty one is an error: it would run a do-nothing default)."""
    data, text = read_yaml(path)
    if data == {}:
        raise ScenarioError(str(path), "", "empty scenario (give at least a name, a controller or an x0)")
    return scenario_from_dict(data, str(path), text)
