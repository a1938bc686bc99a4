"""The plug-in interface between the runner and a controller.

A controller sees a :class:`Measurement` (never MuJoCo state), the time and the reference, and
returns a :class:`Command` of rotor-thrust *deviations from hover* plus an ``info`` dict of
diagnostics (floats, or arrays of fixed length, recorded per step). State-feedback and
output-feedback controllers share this shape: full-state feedback is a :class:`PassThroughEstimator`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from quadpend.core.layout import STATES


@dataclass(frozen=True)
class Measurement:
    """What the sensors report at one control instant.

    Attributes:
        t_s: time, s.
        names: channel names (16-state names, or ``omega_x``/``omega_y``/``omega_z`` body rates in rad/s).
        y: (len(names),) values in SI units.
        valid: (len(names),) False where a sample dropped out (``y`` then holds the last valid value).
    """

    t_s: float
    names: tuple[str, ...]
    y: np.ndarray
    valid: np.ndarray


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at one instant: a 16-state setpoint ``x_ref`` (positions, velocities, yaw)."""

    t_s: float
    x_ref: np.ndarray  # (16,)
    extras: dict = field(default_factory=dict)  # e.g. circle radius/rate for the adaptive MPC


@dataclass
class Command:
    """Rotor-thrust deviations from hover ``u_N`` (4,) in N, plus per-step diagnostics."""

    u_N: np.ndarray
    info: dict = field(default_factory=dict)


class Controller(Protocol):
    """What the runner needs from a controller."""

    def reset(self) -> None:
        """Forget all internal state (called before each run)."""

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        """Compute the command held over the next control interval."""


class PassThroughEstimator:
    """Full-state 'estimator': reorders a full-state measurement into the 16-state layout."""

    def __init__(self, channel_names: tuple[str, ...]):
        missing = [n for n in STATES.names if n not in channel_names]
        if missing:
            raise ValueError(
                "a state-feedback controller needs every state measured; the sensors lack "
                + ", ".join(missing) + " (use sensors.channels: full_state, or an output-feedback controller)"
            )
        self._idx = np.array([channel_names.index(n) for n in STATES.names])

    def reset(self) -> None:
        pass

    def update(self, meas: Measurement, u_prev_N: np.ndarray | None = None) -> np.ndarray:
        """State estimate (16,) from a measurement."""
        return meas.y[self._idx]
