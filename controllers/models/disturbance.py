"""Disturbance models for offset-free output MPC (paper §II-B), and the model checks they need.

The augmented model is ``[x; d]+ = [[A, B_d], [0, I]] [x; d] + [B; 0] u``, ``y = C x + C_d d``.

* ``wind_force`` (default, physical): d = (F_x, F_y), a force on the vehicle in N, world frame. It
  enters the continuous model as +F/M on x'' **and -F/M on r''** (the pendulum feels the base's
  acceleration), +F/M on y'' and +F/M on s'' (s = -dy); discretised with the inputs by ZOH.
* ``position_offset`` (the paper's "constant lateral offset"): d = (d_x, d_y) in m, an offset on the
  measured x and y positions (``C_d``; ``B_d = 0``). It has the wrong physics for wind: under a real
  force the estimate absorbs the force's effect as a position offset and a steady offset remains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from quadpend.controllers.models.actuation import MOTOR_STATES
from quadpend.controllers.models.linear import LinearModel, observability_matrix, zoh
from quadpend.core.layout import STATES, Layout
from quadpend.core.params import QuadParams

DISTURBANCES = Layout(("d_x", "d_y"), "disturbance")


class ModelCheckError(ValueError):
    """The estimator's model fails an observability condition; the message says which and why."""


def output_matrix(channels: tuple[str, ...], n: int = STATES.size) -> np.ndarray:
    """C (ny, n) of the hover model for named channels (``n`` > 16: motor-thrust states appended,
    unmeasured). Body rates omega_x/y/z linearise to the Euler rates gammadot/betadot/alphadot at hover."""
    gyro = {"omega_x": "gammadot", "omega_y": "betadot", "omega_z": "alphadot"}
    C = np.zeros((len(channels), n))
    for i, ch in enumerate(channels):
        C[i, STATES.index(gyro.get(ch, ch))] = 1.0
    return C


def disturbance_output(channels: tuple[str, ...], kind: str) -> np.ndarray:
    """C_d (ny, 2): the position-offset model adds d to the measured x and y; zero otherwise."""
    Cd = np.zeros((len(channels), DISTURBANCES.size))
    if kind == "position_offset":
        for d, name in (("d_x", "x"), ("d_y", "y")):
            if name not in channels:
                raise ModelCheckError(
                    f"the position_offset disturbance model needs {name!r} among the measured channels"
                )
            Cd[channels.index(name), DISTURBANCES.index(d)] = 1.0
    return Cd


def disturbance_input(params: QuadParams, model: LinearModel, kind: str) -> np.ndarray:
    """Discrete B_d (n, 2) for ``kind`` at the model's sampling time (n = model.n: 16, or 20 with the
    motor-thrust states, on which the wind does not act)."""
    S, D = STATES.index, DISTURBANCES.index
    if kind == "position_offset":
        return np.zeros((model.n, DISTURBANCES.size))
    if kind != "wind_force":
        raise ValueError(f"unknown disturbance model {kind!r}; known: wind_force, position_offset")
    M = params.vehicle_mass_kg
    Bc = np.zeros((model.n, DISTURBANCES.size))
    Bc[S("xdot"), D("d_x")], Bc[S("rdot"), D("d_x")] = 1.0 / M, -1.0 / M
    Bc[S("ydot"), D("d_y")], Bc[S("sdot"), D("d_y")] = 1.0 / M, 1.0 / M
    return _zoh_input(model, Bc)


def _zoh_input(model: LinearModel, Bc: np.ndarray) -> np.ndarray:
    """Discrete input matrix of a continuous input Bc held over the model's step (needs A_c)."""
    if model.dt_s is None:
        return Bc
    Ac = getattr(model, "Ac", None)
    if Ac is None:
        raise ValueError("the discrete model must carry its continuous A (LinearModel.Ac)")
    return zoh(Ac, Bc, model.dt_s)[1]


def observability_rank(A: np.ndarray, C: np.ndarray) -> int:
    return int(np.linalg.matrix_rank(observability_matrix(A, C)))


@dataclass(frozen=True)
class AugmentedModel:
    """Discrete model with disturbance states: ``A (n,n) B (n,m) Bd (n,nd) C (ny,n) Cd (ny,nd)``."""

    A: np.ndarray
    B: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    Cd: np.ndarray
    channels: tuple[str, ...]

    @property
    def Aa(self) -> np.ndarray:
        n, nd = self.Bd.shape
        return np.block([[self.A, self.Bd], [np.zeros((nd, n)), np.eye(nd)]])

    @property
    def Ba(self) -> np.ndarray:
        return np.vstack([self.B, np.zeros((self.Bd.shape[1], self.B.shape[1]))])

    @property
    def Ca(self) -> np.ndarray:
        return np.hstack([self.C, self.Cd])

    def check(self) -> None:
        """Raise :class:`ModelCheckError` unless (A, C) is observable and
        rank [[I - A, -B_d], [C, C_d]] = n + n_d (paper eq. 16)."""
        n, nd = self.Bd.shape
        r = observability_rank(self.A, self.C)
        if r < n:
            raise ModelCheckError(
                f"(A, C) is not observable with channels {', '.join(self.channels)}: rank {r} < {n}; "
                "measure the positions x, y, z, the yaw alpha and the pendulum r, s"
            )
        M = np.block([[np.eye(n) - self.A, -self.Bd], [self.C, self.Cd]])
        r = int(np.linalg.matrix_rank(M))
        if r < n + nd:
            # name what the outputs cannot see: the largest entries of a null vector of M
            v = scipy.linalg.null_space(M)[:, 0]
            names = list(STATES.names) + list(MOTOR_STATES[: n - STATES.size]) + list(DISTURBANCES.names[:nd])
            big = [names[i] for i in np.argsort(-np.abs(v)) if abs(v[i]) > 0.05 * np.abs(v).max()][:4]
            raise ModelCheckError(
                f"the disturbance is not observable with channels {', '.join(self.channels)}: "
                f"rank [[I - A, -B_d], [C, C_d]] = {r} < n + n_d = {n + nd}; a steady state moving "
                f"{', '.join(big)} produces no output (measure one of them)"
            )
