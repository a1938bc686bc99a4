"""Time schedules for scalar scenario quantities: a constant, a linear ramp or piecewise steps."""

from __future__ import annotations

import bisect
import itertools
from typing import Protocol, overload

import numpy as np
from pydantic import ConfigDict, model_validator

from quadpend.core.schema import RefuseBool


class Ramp(RefuseBool):
    """Linear from ``start`` at ``t0_s`` to ``end`` at ``t1_s``, constant outside."""

    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)
    start: float
    """the value before t0_s"""
    end: float
    """the value after t1_s"""
    t0_s: float = 0.0
    """the ramp's start, s"""
    t1_s: float
    """the ramp's end, s"""

    @model_validator(mode="after")
    def _order(self):
        if not self.t1_s > self.t0_s:
            raise ValueError(f"ramp needs t1_s > t0_s, got t0_s={self.t0_s}, t1_s={self.t1_s}")
        return self


class RampSchedule(RefuseBool):
    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)
    ramp: Ramp
    """a linear ramp from start to end between t0_s and t1_s"""


class StepsSchedule(RefuseBool):
    """Piecewise constant: ``steps: [[t_s, value], ...]``; before the first time, the first value."""

    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)
    steps: list[tuple[float, float]]
    """(time s, value) pairs: each value holds from its time on"""

    @model_validator(mode="after")
    def _sorted(self):
        ts = [t for t, _ in self.steps]
        if not ts:
            raise ValueError("steps must not be empty")
        if any(b <= a for a, b in itertools.pairwise(ts)):
            raise ValueError("steps times must be strictly increasing")
        return self


Schedule = float | RampSchedule | StepsSchedule


class CircleSchedules(Protocol):
    """A circle reference's schedules (a scenario's ``references.circle``): radius R(t) m, angular
    rate Omega(t) rad/s, altitude z(t) m, from ``start_s``."""

    @property
    def radius_m(self) -> Schedule: ...
    @property
    def omega_radps(self) -> Schedule: ...
    @property
    def altitude_m(self) -> Schedule: ...
    @property
    def start_s(self) -> float: ...


@overload
def evaluate(s: Schedule, t_s: float) -> float: ...
@overload
def evaluate(s: Schedule, t_s: np.ndarray) -> float | np.ndarray: ...  # a float for a 0-d array


def evaluate(s: Schedule, t_s: float | np.ndarray) -> float | np.ndarray:
    """Value of a schedule at time(s) ``t_s``."""
    if isinstance(t_s, (float, int)):  # one instant (the reference, every control step): plain floats
        return _evaluate_at(s, float(t_s))
    t = np.asarray(t_s, dtype=float)
    if isinstance(s, (int, float)):
        out = np.full(t.shape, float(s))
    elif isinstance(s, RampSchedule):
        r = s.ramp
        out = r.start + (r.end - r.start) * np.clip((t - r.t0_s) / (r.t1_s - r.t0_s), 0.0, 1.0)
    else:
        ts = np.array([p[0] for p in s.steps])
        vs = np.array([p[1] for p in s.steps])
        out = vs[np.clip(np.searchsorted(ts, t, side="right") - 1, 0, None)]
    return float(out) if out.ndim == 0 else out


def _evaluate_at(s: Schedule, t: float) -> float:
    """:func:`evaluate` at one instant, the same arithmetic in floats."""
    if isinstance(s, (int, float)):
        return float(s)
    if isinstance(s, RampSchedule):
        r = s.ramp
        return r.start + (r.end - r.start) * min(max((t - r.t0_s) / (r.t1_s - r.t0_s), 0.0), 1.0)
    i = bisect.bisect_right([p[0] for p in s.steps], t) - 1
    return float(s.steps[max(i, 0)][1])


def rate(s: Schedule, t_s: float) -> float:
    """Time derivative of a schedule at ``t_s`` (0 for steps except at the jumps)."""
    if isinstance(s, RampSchedule):
        r = s.ramp
        return (r.end - r.start) / (r.t1_s - r.t0_s) if r.t0_s <= t_s < r.t1_s else 0.0
    return 0.0


def value_range(s: Schedule) -> tuple[float, float]:
    """(min, max) the schedule takes."""
    if isinstance(s, (int, float)):
        return float(s), float(s)
    if isinstance(s, RampSchedule):
        return min(s.ramp.start, s.ramp.end), max(s.ramp.start, s.ramp.end)
    vs = [v for _, v in s.steps]
    return min(vs), max(vs)
