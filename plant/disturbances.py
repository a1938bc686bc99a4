"""Disturbances: forces (N) and torques (N*m) on the vehicle body, world frame, at its centre of mass
(MuJoCo's ``xfrc_applied``), evaluated on **physics steps** with integer step counters, so the physics
never depends on how (or how often) a run is recorded.

Each disturbance type is one config class (the scenario's ``disturbances:`` entry, tagged by
``type``) whose ``build(rng)`` makes its model; :data:`DISTURBANCE_TYPES` lists them. The simple types
live here; a larger one has its own module (:mod:`quadpend.plant.turbulence`: Dryden turbulence) and
is only named in :data:`DISTURBANCE_TYPES`.

Every model follows :class:`Disturbance`: ``bind(dt_s)`` once with the physics step, ``reset()`` per
run, then ``segment(n, v_W)`` for physics step ``n`` (``v_W``: the vehicle's world-frame velocity at
the start of that step, for velocity-dependent forces such as drag) returns the wrench held over step
``n`` and the first step at which it may change (a constant window reports its next edge, so the
runner steps MuJoCo in whole chunks; a random or velocity-dependent model reports ``n + 1``). Times
convert to steps as ``ceil(t / dt)``: a window ``[t0, t1)`` acts on exactly the physics steps whose
start time lies inside it.
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal, Protocol

import numpy as np
from pydantic import PositiveFloat, field_validator

from quadpend.core.schema import Strict, Vec3

_ZERO = np.zeros(3)
_NEVER = 1 << 62  # a step index no run reaches


def time_to_step(t_s: float, dt_s: float) -> int:
    """The first physics step whose start time ``n * dt_s`` is >= ``t_s`` (robust to float sums:
    1.0 / 0.002 is step 500, not 501)."""
    steps = t_s / dt_s
    if math.isinf(steps):  # (a finite 1e305 s overflows too)
        return _NEVER if steps > 0 else 0
    return min(_NEVER, max(0, math.ceil(steps - 1e-9)))


class Disturbance(Protocol):
    def bind(self, dt_s: float) -> None:
        """Fix the physics step, s (called once before any run)."""

    def reset(self) -> None:
        """Start a new run (random processes restart from their stationary distribution)."""

    def segment(self, n: int, v_W: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        """(force_W (3,) N, torque_W (3,) N*m) held over physics step ``n``, and the first step > n at
        which they may change. ``v_W`` (3,) m/s: the vehicle's linear velocity, world frame, at the
        start of step ``n`` (read-only; None: not known, taken as at rest); models whose force does
        not depend on it ignore it."""


class WindWindows:
    """Constant force/torque on the physics steps inside any window ``[t0, t1)`` (s)."""

    def __init__(self, force_W: np.ndarray, torque_W: np.ndarray, windows: list[tuple[float, float]]):
        self.force_W, self.torque_W = np.asarray(force_W, float), np.asarray(torque_W, float)
        self.windows = list(windows)
        self._steps: list[tuple[int, int]] = []

    def bind(self, dt_s: float) -> None:
        self._steps = sorted((time_to_step(a, dt_s), time_to_step(b, dt_s)) for a, b in self.windows)

    def reset(self) -> None:
        pass

    def segment(self, n: int, v_W: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        nxt = _NEVER
        on = False
        for a, b in self._steps:
            if a <= n < b:
                on = True
                nxt = min(nxt, b)
            elif a > n:
                nxt = min(nxt, a)
        return (self.force_W, self.torque_W, nxt) if on else (_ZERO, _ZERO, nxt)


class StepDisturbance(WindWindows):
    """A force/torque that switches on at ``at_s`` (and off at ``until_s``)."""

    def __init__(self, force_W: np.ndarray, torque_W: np.ndarray, at_s: float, until_s: float | None):
        super().__init__(force_W, torque_W, [(at_s, math.inf if until_s is None else until_s)])


class Gusts:
    """Ornstein-Uhlenbeck gusts per axis: stationary std ``std_N``, correlation time ``tau_s``.

    Advanced exactly once per physics step (``f+ = a f + std sqrt(1 - a^2) w``, ``a = exp(-dt/tau)``),
    so the sequence depends only on the generator and the physics step, and is drawn whether or
    not the gust is on (switching it on later does not shift the stream).
    """

    def __init__(
        self,
        std_N: np.ndarray,
        tau_s: float,
        mean_N: np.ndarray,
        start_s: float,
        stop_s: float | None,
        rng: np.random.Generator,
    ):
        self.std_N, self.tau_s, self.mean_N = np.asarray(std_N, float), float(tau_s), np.asarray(mean_N, float)
        self.start_s, self.stop_s, self.rng = start_s, (math.inf if stop_s is None else stop_s), rng
        self._a = 0.0
        self._on = (0, _NEVER)
        self.reset()

    def bind(self, dt_s: float) -> None:
        self._a = math.exp(-dt_s / self.tau_s)
        self._on = (time_to_step(self.start_s, dt_s), time_to_step(self.stop_s, dt_s))

    def reset(self) -> None:
        self._n: int | None = None
        self._f = np.zeros(3)

    def segment(self, n: int, v_W: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        if self._n is None:
            self._f = self.std_N * self.rng.standard_normal(3)  # start in the stationary distribution
            self._n = 0
        if n < self._n:
            raise ValueError("gusts are advanced forward in physics steps only")
        a, w = self._a, self.std_N * math.sqrt(1.0 - self._a * self._a)
        while self._n < n:
            self._f = a * self._f + w * self.rng.standard_normal(3)
            self._n += 1
        on = self._on[0] <= n < self._on[1]
        return (self.mean_N + self._f if on else _ZERO), _ZERO, n + 1


class DisturbanceSum:
    """The sum of several disturbance models."""

    def __init__(self, parts: list):
        self.parts = parts

    def bind(self, dt_s: float) -> None:
        for p in self.parts:
            p.bind(dt_s)

    def reset(self) -> None:
        for p in self.parts:
            p.reset()

    @property
    def active(self) -> bool:
        return bool(self.parts)

    def segment(self, n: int, v_W: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        F, T, nxt = np.zeros(3), np.zeros(3), _NEVER
        for p in self.parts:
            f, t, k = p.segment(n, v_W)
            F += f
            T += t
            nxt = min(nxt, k)
        return F, T, nxt


# ---- the scenario's disturbances: one config per type, each building its model ---------------------
class DisturbanceConfig(Strict):
    """Base of a ``disturbances:`` entry."""

    type: str
    random: ClassVar[bool] = False  # draws from its own seeded generator

    def build(self, rng: np.random.Generator) -> Disturbance:
        """The model of this entry (``rng``: its own child stream of the scenario seed)."""
        raise NotImplementedError

    def constant_windows(self) -> list[tuple[float, float, np.ndarray]]:
        """(t0_s, t1_s, force_W (3,) N) of every constant-wind window (scored by the wind metrics)."""
        return []


class Wind(DisturbanceConfig):
    """Constant force (and torque) on the vehicle during time windows [t0, t1) s."""

    type: Literal["wind"]
    force_N: Vec3 = Vec3()
    """the force, N, world frame"""
    torque_Nm: Vec3 = Vec3()
    """the torque, N*m, world frame"""
    windows: list[tuple[float, float]]
    """[t0, t1) time windows, s, during which it acts"""

    @field_validator("windows")
    @classmethod
    def _w(cls, ws):
        for a, b in ws:
            if not b > a:
                raise ValueError(f"window [{a}, {b}] must have t1 > t0")
        return ws

    def build(self, rng: np.random.Generator) -> WindWindows:
        return WindWindows(self.force_N.array(), self.torque_Nm.array(), self.windows)

    def constant_windows(self) -> list[tuple[float, float, np.ndarray]]:
        return [(a, b, self.force_N.array()) for a, b in self.windows]


class Step(DisturbanceConfig):
    """A force/torque step from ``at_s`` (until ``until_s`` if given)."""

    type: Literal["step"]
    at_s: float
    """the step's onset, s"""
    until_s: float | None = None
    """its end, s (null: to the end of the run)"""
    force_N: Vec3 = Vec3()
    """the force, N, world frame"""
    torque_Nm: Vec3 = Vec3()
    """the torque, N*m, world frame"""

    def build(self, rng: np.random.Generator) -> StepDisturbance:
        return StepDisturbance(self.force_N.array(), self.torque_Nm.array(), self.at_s, self.until_s)


class Gust(DisturbanceConfig):
    """Seeded gusts: first-order filtered white noise (Ornstein-Uhlenbeck) per axis, stationary
    standard deviation ``std_N`` and correlation time ``tau_s``, around ``mean_N``."""

    type: Literal["gust"]
    random: ClassVar[bool] = True
    std_N: Vec3
    """stationary standard deviation per axis, N"""
    tau_s: PositiveFloat = 0.5
    """correlation time, s"""
    mean_N: Vec3 = Vec3()
    """mean force per axis, N"""
    start_s: float = 0.0
    """the gusts' start, s"""
    stop_s: float | None = None
    """their end, s (null: to the end of the run)"""

    def build(self, rng: np.random.Generator) -> Gusts:
        return Gusts(self.std_N.array(), self.tau_s, self.mean_N.array(), self.start_s, self.stop_s, rng)
