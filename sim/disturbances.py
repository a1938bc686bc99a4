"""Disturbances: forces (N) and torques (N*m) on the vehicle body, world frame, at its centre of mass
(MuJoCo's ``xfrc_applied``). Each model answers ``wrench(t_s)``; a scenario sums a list of them."""

from __future__ import annotations

import math

import numpy as np


class WindWindows:
    """Constant force/torque while ``t0 <= t < t1`` for any of the windows."""

    def __init__(self, force_W: np.ndarray, torque_W: np.ndarray, windows: list[tuple[float, float]]):
        self.force_W, self.torque_W, self.windows = np.asarray(force_W, float), np.asarray(torque_W, float), windows

    def reset(self) -> None:
        pass

    def wrench(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        on = any(a <= t_s < b for a, b in self.windows)
        return (self.force_W, self.torque_W) if on else (np.zeros(3), np.zeros(3))


class StepDisturbance:
    """A force/torque that switches on at ``at_s`` (and off at ``until_s``)."""

    def __init__(self, force_W: np.ndarray, torque_W: np.ndarray, at_s: float, until_s: float | None):
        self.inner = WindWindows(force_W, torque_W, [(at_s, math.inf if until_s is None else until_s)])

    def reset(self) -> None:
        pass

    def wrench(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.wrench(t_s)


class Gusts:
    """Ornstein-Uhlenbeck gusts per axis: stationary std ``std_N``, correlation time ``tau_s``.

    The process is advanced exactly at each call's time (calls must be in increasing time), so the
    sequence depends only on the generator and the sampling times.
    """

    def __init__(self, std_N: np.ndarray, tau_s: float, mean_N: np.ndarray, start_s: float,
                 stop_s: float | None, rng: np.random.Generator):
        self.std_N, self.tau_s, self.mean_N = np.asarray(std_N, float), float(tau_s), np.asarray(mean_N, float)
        self.start_s, self.stop_s, self.rng = start_s, (math.inf if stop_s is None else stop_s), rng
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self._f = np.zeros(3)

    def wrench(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        if self._t is None:
            self._f = self.std_N * self.rng.standard_normal(3)  # start in the stationary distribution
        else:
            a = math.exp(-(t_s - self._t) / self.tau_s)
            self._f = a * self._f + self.std_N * math.sqrt(1 - a * a) * self.rng.standard_normal(3)
        self._t = t_s
        on = self.start_s <= t_s < self.stop_s
        return (self.mean_N + self._f if on else np.zeros(3)), np.zeros(3)


class DisturbanceSum:
    """The sum of several disturbance models."""

    def __init__(self, parts: list):
        self.parts = parts

    def reset(self) -> None:
        for p in self.parts:
            p.reset()

    @property
    def active(self) -> bool:
        return bool(self.parts)

    def wrench(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        F, T = np.zeros(3), np.zeros(3)
        for p in self.parts:
            f, t = p.wrench(t_s)
            F += f
            T += t
        return F, T
