"""References: setpoint steps on x, y, z, alpha, and a circular trajectory R(t), Omega(t), z(t)."""

from __future__ import annotations

import bisect
import math

import numpy as np

from quadpend.core import schedule
from quadpend.core.interface import ReferenceSample, frozen
from quadpend.core.layout import STATES

_X, _Y, _Z, _A = (STATES.index(n) for n in ("x", "y", "z", "alpha"))
_XD, _YD, _ZD = (STATES.index(n) for n in ("xdot", "ydot", "zdot"))


class Reference:
    """Piecewise-constant setpoints, optionally superposed on a circle.

    Args:
        setpoints: list of (at_s, {name: value}) with names among x, y, z, alpha.
        circle: optional (radius, omega, altitude) schedules and start time; the phase is
            theta(t) = integral of Omega from start_s, integrated on a 1 ms grid.
        duration_s: horizon over which the circle phase is tabulated.
    """

    def __init__(
        self,
        setpoints: list[tuple[float, dict[str, float]]],
        circle: schedule.CircleSchedules | None = None,
        duration_s: float = 0.0,
    ):
        self.setpoints = sorted(setpoints, key=lambda p: p[0])
        self.circle = circle
        # the setpoint in force from each step on, (16,) on immutable memory: what at() starts from
        self._times = [t0 for t0, _ in self.setpoints]
        x = np.zeros(16)
        self._held = [frozen(x)]
        for _, vals in self.setpoints:
            for name, v in vals.items():
                x[STATES.index(name)] = v
            self._held.append(frozen(x))
        if circle is not None:
            t = np.arange(0.0, duration_s + 1.0, 1e-3)
            om = schedule.evaluate(circle.omega_radps, t) * (t >= circle.start_s)
            self._t_tab = t
            self._theta_tab = np.concatenate([[0.0], np.cumsum(0.5 * (om[1:] + om[:-1]) * np.diff(t))])

    def __setstate__(self, state):  # pickle and deepcopy give writeable copies: immutable again
        self.__dict__.update(state)
        self._held = [frozen(h) for h in self._held]

    def step_times(self) -> list[tuple[float, list[str]]]:
        """(time, changed state names) of each setpoint step."""
        return [(t, list(v)) for t, v in self.setpoints if t > 0]

    def at(self, t_s: float) -> ReferenceSample:
        """The reference at ``t_s`` (s). Before a circle starts ``x_ref`` is the one array a setpoint
        segment shares, on immutable memory (numpy refuses to make it writeable); on a circle, a
        fresh array."""
        i = bisect.bisect_right(self._times, t_s) if t_s == t_s else 0  # the setpoints with t0 <= t_s (none at NaN)
        held = self._held[i]
        extras: dict[str, float] = {}
        if self.circle is None or not t_s >= self.circle.start_s:
            return ReferenceSample(t_s, held, extras)  # (immutable: no caller can change later instants)
        x_ref = held.copy()
        c = self.circle
        R = schedule.evaluate(c.radius_m, t_s)
        Om = schedule.evaluate(c.omega_radps, t_s)
        Rd = schedule.rate(c.radius_m, t_s)
        th = float(np.interp(t_s, self._t_tab, self._theta_tab))
        ct, st = math.cos(th), math.sin(th)
        x_ref[_X] += R * ct
        x_ref[_Y] += R * st
        x_ref[_Z] += schedule.evaluate(c.altitude_m, t_s)
        x_ref[_XD] += Rd * ct - R * Om * st
        x_ref[_YD] += Rd * st + R * Om * ct
        x_ref[_ZD] += schedule.rate(c.altitude_m, t_s)
        extras = {"radius_m": R, "omega_radps": Om, "theta_rad": th}
        return ReferenceSample(t_s, x_ref, extras)
