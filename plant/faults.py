"""Faults: what breaks during a run, from ``at_s`` (until ``until_s``, if given).

Each fault type is one config class here (a scenario's ``faults:`` entry, tagged by ``type``);
:data:`FAULT_TYPES` lists them, and adding a type touches this file (and its test) only. A fault acts
at one of three places of the loop, its ``stage``:

* ``actuator`` -- on the rotors, evaluated on **physics steps** (integer counters, like the
  disturbances: a fault at 1.003 s acts from the first physics step at or after it, whatever the
  control or recording rate). ``rotor_loss``: the rotor keeps a fraction of its thrust (and of its
  yaw reaction); ``rotor_stuck``: the rotor holds one thrust whatever it is commanded;
  ``thrust_bias``: a constant error added to a rotor's thrust.
* ``sensor`` -- on the measurement a controller receives, at the **control instants** from the first
  one at or after ``at_s``: ``sensor_bias`` (a step in a channel's offset), ``sensor_freeze`` (a
  channel repeats its last value and still reports it valid: the silent failure),
  ``dropout_burst`` (channels lost, flagged invalid, last value held).
* ``timing`` -- ``latency_step``: from ``at_s`` the command reaches the motors after a different
  number of control periods (a longer queue holds the last applied command; a shorter one drops
  the oldest pending ones).

Every fault reports its onset (and end) as an :class:`~quadpend.core.interface.Event`, which the
recording shows on its timeline and the metrics list.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, ClassVar, Literal, TypeGuard, Union

import numpy as np
from pydantic import Field, NonNegativeFloat, NonNegativeInt, field_validator, model_validator

from quadpend.core.interface import Event, Measurement
from quadpend.core.schema import Strict
from quadpend.plant.disturbances import time_to_step

_NEVER = 1 << 62  # a step index no run reaches
Rotor = Literal[1, 2, 3, 4]


@dataclass(frozen=True)
class FaultContext:
    """What a fault is built against: the physics step and control period (s), the measured channels,
    the rotors' commandable thrust range (N) and the truth plant's own thrust gains."""

    physics_dt_s: float
    ctrl_dt_s: float
    channels: tuple[str, ...]
    thrust_range_N: tuple[float, float] = (0.0, math.inf)
    rotor_gain: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


class FaultConfig(Strict):
    """Base of a ``faults:`` entry: active on ``[at_s, until_s)`` (``until_s`` null: to the end)."""

    type: str
    at_s: NonNegativeFloat = 0.0
    """the fault's onset, s"""
    until_s: float | None = None
    """its end, s (null: to the end of the run)"""
    stage: ClassVar[str] = ""

    @model_validator(mode="after")
    def _window(self):
        if self.until_s is not None and not self.until_s > self.at_s:
            raise ValueError(f"until_s = {self.until_s} must be later than at_s = {self.at_s}")
        return self

    def describe(self) -> str:
        """One line: what breaks (for the event's text)."""
        raise NotImplementedError

    def events(self, on_s: float, off_s: float | None) -> list[Event]:
        """Onset (and end) of this fault at the times it takes effect, s: the first physics step or
        control instant at or after ``at_s`` (``until_s``); the data keep what was asked for."""
        data = self.model_dump()
        out = [Event(on_s, "fault", f"{self.describe()} from {on_s:g} s", data)]
        if off_s is not None:
            out.append(Event(off_s, "fault_cleared", f"{self.describe()} cleared at {off_s:g} s", data))
        return out

    def steps(self, dt_s: float) -> tuple[int, int]:
        """(first, last + 1) step index of the active window at a step of ``dt_s`` s."""
        return time_to_step(self.at_s, dt_s), (_NEVER if self.until_s is None else time_to_step(self.until_s, dt_s))

    def check(self, ctx: FaultContext) -> None:
        """Raise ``ValueError`` naming the problem when this fault cannot act in ``ctx``."""


# ---- actuator faults (physics steps) ---------------------------------------------------------------
class ActuatorFault(FaultConfig):
    """A rotor fault. Faults act on the thrust each rotor *makes*, N, in this order: losses (scaling),
    then biases (adding), then stuck rotors (replacing); the rotor never leaves its own range."""

    stage: ClassVar[str] = "actuator"
    order: ClassVar[int] = 0
    rotor: Rotor
    """the rotor, 1..4 (1, 2 on the +x and -x arm; 3, 4 on the -y and +y arm)"""

    @field_validator("rotor", mode="before")
    @classmethod
    def _number(cls, v):
        if isinstance(v, bool):  # True == 1 in Python: not a rotor number
            raise ValueError("give the rotor's number, 1-4")
        return v

    def act(self, made_N: np.ndarray, gain: np.ndarray, memory: dict, now_N: np.ndarray | None = None) -> None:
        """Change ``made_N`` (4,) (the thrust the rotors are driven to make, N) and ``gain`` (4,) (thrust
        made per newton commanded, relative to the plant's own) in place while active; ``memory``: this
        fault's own state within a run; ``now_N`` (4,): the thrust the rotors make at this instant when
        it lags what they are driven to (motor lag), else None."""
        raise NotImplementedError


class RotorLoss(ActuatorFault):
    """Rotor ``rotor`` keeps the fraction ``effectiveness`` of its thrust (and of its yaw reaction)."""

    type: Literal["rotor_loss"]
    effectiveness: float = Field(ge=0.0, le=1.0, description="fraction of the thrust the rotor keeps, 0..1")

    def describe(self) -> str:
        return f"rotor {self.rotor} at {100 * self.effectiveness:g} % effectiveness"

    def act(self, made_N, gain, memory, now_N=None) -> None:
        gain[self.rotor - 1] *= self.effectiveness
        made_N[self.rotor - 1] *= self.effectiveness


class RotorStuck(ActuatorFault):
    """Rotor ``rotor`` holds ``thrust_N`` (default: the thrust it makes at the onset; with motor lag
    its motor's thrust then, not the command it was lagging behind)."""

    type: Literal["rotor_stuck"]
    order: ClassVar[int] = 2
    thrust_N: NonNegativeFloat | None = Field(None, description="absolute thrust it is stuck at, N")

    def check(self, ctx: FaultContext) -> None:
        lo, hi = (g * ctx.rotor_gain[self.rotor - 1] for g in ctx.thrust_range_N)
        if self.thrust_N is not None and not lo <= self.thrust_N <= hi:
            raise ValueError(
                f"thrust_N = {self.thrust_N:g} N is outside what rotor {self.rotor} can make ({lo:g}-{hi:g} N)"
            )

    def describe(self) -> str:
        at = f"{self.thrust_N:g} N" if self.thrust_N is not None else "its thrust at the onset"
        return f"rotor {self.rotor} stuck at {at}"

    def act(self, made_N, gain, memory, now_N=None) -> None:
        i = self.rotor - 1
        if "value" not in memory:
            memory["value"] = (
                self.thrust_N if self.thrust_N is not None else float((made_N if now_N is None else now_N)[i])
            )
        made_N[i] = memory["value"]


class ThrustBias(ActuatorFault):
    """Rotor ``rotor`` makes ``bias_N`` more thrust than it is commanded (negative: less)."""

    type: Literal["thrust_bias"]
    order: ClassVar[int] = 1
    bias_N: float
    """newtons added to what the rotor makes"""

    def check(self, ctx: FaultContext) -> None:
        span = ctx.thrust_range_N[1] - ctx.thrust_range_N[0]
        if not abs(self.bias_N) <= span:
            raise ValueError(f"bias_N = {self.bias_N:g} N is beyond the rotor's whole range ({span:g} N)")

    def describe(self) -> str:
        return f"rotor {self.rotor} thrust biased by {self.bias_N:+g} N"

    def act(self, made_N, gain, memory, now_N=None) -> None:
        made_N[self.rotor - 1] += self.bias_N


# ---- sensor faults (control instants) --------------------------------------------------------------
class SensorFault(FaultConfig):
    stage: ClassVar[str] = "sensor"

    def names(self) -> list[str]:
        raise NotImplementedError

    def check(self, ctx: FaultContext) -> None:
        names = self.names()
        for n in names:
            if n not in ctx.channels:
                raise ValueError(f"channel {n!r} is not measured; measured: {', '.join(ctx.channels)}")
        if len(set(names)) != len(names):
            raise ValueError("channels must not repeat")

    def sense(self, idx: np.ndarray, y: np.ndarray, valid: np.ndarray, active: bool, memory: dict) -> None:
        """Change the measurement ``y``/``valid`` (of the channels ``idx``) in place; called at every
        control instant (``active`` inside the window), so a fault can remember what came before."""
        raise NotImplementedError


def _channel_list(v):
    """A channel name or a list of them, as a list."""
    return [v] if isinstance(v, str) else v


class SensorBias(SensorFault):
    """A step in the offset of channels: ``bias: {x: 0.05, alpha: 0.02}`` (channel units: m, rad, ...)."""

    type: Literal["sensor_bias"]
    bias: dict[str, float] = Field(min_length=1)
    """added to channels, by name (SI units)"""

    def names(self) -> list[str]:
        return list(self.bias)

    def describe(self) -> str:
        return "sensor bias " + ", ".join(f"{k} {v:+g}" for k, v in self.bias.items())

    def sense(self, idx, y, valid, active, memory) -> None:
        if active:
            y[idx] += np.array(list(self.bias.values()))


class SensorFreeze(SensorFault):
    """Channels repeat the last value they gave before the onset, flagged valid (also where the
    sensors' random ``dropout_prob`` would have dropped a sample: the stuck value keeps coming)."""

    type: Literal["sensor_freeze"]
    channels: list[str] = Field(min_length=1)
    """the channels that hold their value at the onset"""

    @field_validator("channels", mode="before")
    @classmethod
    def _one(cls, v):
        return _channel_list(v)

    def names(self) -> list[str]:
        return list(self.channels)

    def describe(self) -> str:
        return "frozen " + ", ".join(self.channels)

    def sense(self, idx, y, valid, active, memory) -> None:
        if active:
            y[idx] = memory.setdefault("held", y[idx].copy())
            valid[idx] = True
        else:
            memory["held"] = y[idx].copy()


class DropoutBurst(SensorFault):
    """Channels (``all`` by default) are lost: flagged invalid, their last value held."""

    type: Literal["dropout_burst"]
    channels: Literal["all"] | list[str] = "all"
    """the channels that drop out (all when empty)"""

    @field_validator("channels", mode="before")
    @classmethod
    def _one(cls, v):
        return v if v == "all" else _channel_list(v)

    def names(self) -> list[str]:
        return [] if self.channels == "all" else list(self.channels)

    def describe(self) -> str:
        return f"dropout of {'all channels' if self.channels == 'all' else ', '.join(self.channels)}"

    def sense(self, idx, y, valid, active, memory) -> None:
        if active:
            if "last" in memory:
                y[idx] = memory["last"]
            valid[idx] = False
        else:
            memory["last"] = y[idx].copy()


# ---- timing faults (control instants) --------------------------------------------------------------
class LatencyStep(FaultConfig):
    """From ``at_s`` the command reaches the motors after ``latency_steps`` control periods."""

    type: Literal["latency_step"]
    stage: ClassVar[str] = "timing"
    latency_steps: NonNegativeInt = Field(strict=True)
    """the latency in control periods while it lasts"""

    def describe(self) -> str:
        return f"latency {self.latency_steps} control periods"


#: Every fault type a scenario may name (its ``type`` tag selects the config).
FAULT_TYPES = (RotorLoss, RotorStuck, ThrustBias, SensorBias, SensorFreeze, DropoutBurst, LatencyStep)
if TYPE_CHECKING:  # a Union of a runtime tuple is no static type: the checker sees the common base
    FaultSpec = FaultConfig
else:
    FaultSpec = Annotated[Union[FAULT_TYPES], Field(discriminator="type")]  # noqa: UP007 - a Union of the registry's tuple (X | Y cannot spread one)


# the stage tag selects a fault's kind (every actuator fault is an ActuatorFault, ...): typed predicates
def _acts_on_rotors(f: FaultConfig) -> TypeGuard[ActuatorFault]:
    return f.stage == "actuator"


def _acts_on_sensors(f: FaultConfig) -> TypeGuard[SensorFault]:
    return f.stage == "sensor"


def _acts_on_timing(f: FaultConfig) -> TypeGuard[LatencyStep]:
    return f.stage == "timing"


class FaultSet:
    """The faults of one run, by stage, with integer step windows; what the runner calls.

    ``actuation(n, thrust_N)`` for physics step ``n``; ``sense(k, meas)`` and ``latency(k, base)`` for
    control instant ``k``. ``events`` are the onsets and ends, in time order."""

    def __init__(self, faults: list[FaultConfig], ctx: FaultContext, duration_s: float):
        self.faults = list(faults)
        for f in self.faults:
            f.check(ctx)
        self.actuator = sorted(
            ((f, *f.steps(ctx.physics_dt_s)) for f in self.faults if _acts_on_rotors(f)), key=lambda e: e[0].order
        )
        self.range_N = ctx.thrust_range_N
        self.plant_gain = np.asarray(ctx.rotor_gain, float)
        chan = {n: i for i, n in enumerate(ctx.channels)}
        self.sensor = [
            (
                f,
                *f.steps(ctx.ctrl_dt_s),
                np.array([chan[n] for n in f.names()] if f.names() else range(len(ctx.channels)), dtype=int),
            )
            for f in self.faults
            if _acts_on_sensors(f)
        ]
        self.timing = [(f, *f.steps(ctx.ctrl_dt_s)) for f in self.faults if _acts_on_timing(f)]

        def at(
            step: int, dt_s: float
        ) -> float:  # the step's start time, without float noise (0.6, not 0.6000000000000001)
            return round(step * dt_s, 12)

        timed: list[tuple[FaultConfig, float, float]] = [
            (f, at(a, ctx.physics_dt_s), at(b, ctx.physics_dt_s)) for f, a, b in self.actuator
        ]
        timed += [(f, at(a, ctx.ctrl_dt_s), at(b, ctx.ctrl_dt_s)) for f, a, b, *_ in self.sensor + self.timing]
        #: onsets and ends at the physics step / control instant where they take effect (the runner
        #: keeps those inside what was simulated)
        self.events = sorted(
            (e for f, on, off in timed if on <= duration_s for e in f.events(on, off if off <= duration_s else None)),
            key=lambda e: e.t_s,
        )
        self._edges = sorted({e for _, a, b in self.actuator for e in (a, b)})
        self.reset()

    def reset(self) -> None:
        """Start a new run (stuck values and held samples are forgotten)."""
        self._mem: dict[int, dict] = {id(f): {} for f in self.faults}

    def next_change(self, n: int) -> int:
        """The first physics step > ``n`` at which an actuator fault starts or ends."""
        for e in self._edges:
            if e > n:
                return e
        return _NEVER

    def actuation(
        self,
        n: int,
        thrust_N: np.ndarray,
        now_N: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At physics step ``n``, for the thrusts ``thrust_N`` (4,) N the runner commands: (the
        command MuJoCo gets (4,) N, the actuator gain relative to the plant's own (4,), the thrust the
        rotors are driven to make (4,) N = gain x plant gain x command, which MuJoCo applies without
        motor lag). ``now_N``: what the rotors make at this instant under motor lag (a rotor that
        gets stuck now holds that)."""
        lo, hi = self.range_N
        cmd = np.clip(np.asarray(thrust_N, float), lo, hi)
        gain = np.ones(4)
        made = cmd * self.plant_gain
        for f, a, b in self.actuator:
            if a <= n < b:
                f.act(made, gain, self._mem[id(f)], now_N)
        g = gain * self.plant_gain
        made = np.clip(made, g * lo, g * hi)  # a rotor never leaves its own (scaled) range
        ctrl = np.divide(made, g, out=cmd.copy(), where=g > 0)
        return ctrl, gain, np.where(g > 0, made, 0.0)

    def sense(self, k: int, meas: Measurement) -> Measurement:
        """The measurement a controller receives at control instant ``k``."""
        if not self.sensor:
            return meas
        y, valid = meas.y.copy(), meas.valid.copy()
        for f, a, b, idx in self.sensor:
            f.sense(idx, y, valid, a <= k < b, self._mem[id(f)])
        return Measurement(meas.t_s, meas.names, y, valid)

    def latency(self, k: int, base_steps: int) -> int:
        """Control periods between computing a command at instant ``k`` and its reaching the motors
        (the last fault that has started wins; ``base_steps`` outside every window)."""
        steps = base_steps
        for f, a, b in self.timing:
            if a <= k < b:
                steps = f.latency_steps
        return steps
