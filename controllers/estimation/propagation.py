"""One control period of the output MPC's augmented estimate, in the yaw frame.

The Kalman filter (:class:`~quadpend.controllers.estimation.estimators.KalmanEstimator`) advances its estimate
to the next measurement with the input the plant applied, and the output MPC advances the estimate
through the commands in flight (``timing.latency_steps``), both with :meth:`step`: the augmented
state ``[x (16); f (n_f rotor thrusts, with the motor-lag model); d (n_d disturbance)]`` in the yaw
frame of heading ``psi`` (:mod:`quadpend.controllers.models.frames`) and the input held over the period give
the state one period later **in the frame of the heading it then has**.

* :class:`LinearPropagator`: the hover model ``Aa xa + Ba u`` (linearised at yaw 0, so valid in the
  frame of ``psi``), then the planar pairs turned by the change of heading.
* :class:`NonlinearPropagator`: the rigid-body and pendulum equations
  (:func:`quadpend.controllers.models.nonlinear.advance`, RK4) in the world frame, the wind-force
  estimate acting on the vehicle, the motor lag integrated exactly; the disturbance held constant.

Why the nonlinear one is the default (measured on the physical preset, 10 Hz, 200 ms latency, a
(0.7, -0.7) m step under the 0.1 N wind of ``fig11_output_mpc_realistic_noise``, no sensor noise):
with the hover model the filter, which trusts its model (process noise 1e-6 on the states), lost the
rates it does not measure as soon as the vehicle tilted on both axes at once: the yaw rate (the Euler
kinematics ``alphadot = (sin(gamma) omega_y + cos(gamma) omega_z) / cos(beta)`` turn pitching while
rolled into yaw, ~gamma betadot, which the yaw-0 model lacks) was off by 0.21 rad/s rms (the true yaw
rate: 0.25 rad/s rms) and the climb rate (the thrust's tilt loss ``T cos(beta) cos(gamma)``) by
0.31 m/s rms; predicted 200 ms ahead, the loop fell at 8-11 s. With the nonlinear model the same
errors were 0.001 rad/s and 0.0003 m/s and the run balanced (peak 12 deg, altitude error 5 cm).
"""

from __future__ import annotations

import math

import numpy as np

import quadpend.controllers.models.nonlinear as nlm
from quadpend.controllers.models.disturbance import DISTURBANCES, AugmentedModel
from quadpend.controllers.models.frames import ALPHA, STATE_PAIRS, rotate_pairs
from quadpend.core.layout import STATES
from quadpend.core.params import QuadParams

_NX = STATES.size
#: the planar disturbance (d_x, d_y) of the augmented state turns like (x, y) (relative indices)
_D_PAIR = [(DISTURBANCES.index("d_x"), DISTURBANCES.index("d_y"), 1)]


def augmented_pairs(n: int, nd: int) -> list[tuple[int, int, int]]:
    """The planar pairs of an augmented state with ``n`` model states (16, or 20 with the rotor
    thrusts) and ``nd`` disturbance states: the 16-state's pairs, and (d_x, d_y) (a world vector, a
    force or a position offset) when there is a planar disturbance."""
    return list(STATE_PAIRS) + ([(n + i, n + j, s) for i, j, s in _D_PAIR] if nd == DISTURBANCES.size else [])


class LinearPropagator:
    """:meth:`step` on the discrete hover model of ``aug`` (see the module docstring)."""

    def __init__(self, aug: AugmentedModel):
        self.Aa, self.Ba = aug.Aa, aug.Ba
        self.n, self.nd = aug.A.shape[0], aug.Bd.shape[1]
        self.pairs = augmented_pairs(self.n, self.nd)

    def step(self, xa: np.ndarray, psi: float, u_N: np.ndarray) -> tuple[np.ndarray, float]:
        """(augmented state (n + n_d,) one period after ``xa`` (in the frame of ``psi``, rad) under the
        input ``u_N`` (4,) N held over it, the heading it then has (rad)); the state is in the frame of
        that heading."""
        prior = self.Aa @ xa + self.Ba @ u_N
        psi_next = float(prior[ALPHA])
        return rotate_pairs(prior, psi_next - psi, self.pairs), psi_next


class NonlinearPropagator(LinearPropagator):
    """:meth:`step` on the nonlinear model (see the module docstring).

    Args:
        aug: the augmented hover model (its state layout; its linear step where the nonlinear model
            is undefined: a pendulum offset at or beyond its length, or a non-finite result).
        params: the controller's model parameters (``pivot_offset_m`` must be 0: the nonlinear model
            puts the pivot at the vehicle's centre of mass).
        dt_s: the control period, s.
        wind_force: the disturbance states are a wind force on the vehicle (N, world frame); else
            they do not act on the dynamics (a position offset, or none).
    """

    def __init__(self, aug: AugmentedModel, params: QuadParams, dt_s: float, wind_force: bool):
        super().__init__(aug)
        if params.pivot_offset_m != 0.0:
            raise ValueError(
                "the nonlinear model puts the pendulum's pivot at the vehicle's centre of mass; "
                "with model.overrides.pivot_offset_m use prediction_model: linear (or offset only "
                "the truth plant: model.plant_overrides.pivot_offset_m)"
            )
        self.params, self.dt_s = params, float(dt_s)
        self.motor_lag = self.n > _NX
        self.wind_force = bool(wind_force) and self.nd == DISTURBANCES.size

    def step(self, xa: np.ndarray, psi: float, u_N: np.ndarray) -> tuple[np.ndarray, float]:
        n = self.n
        x_W = rotate_pairs(xa[:_NX], -psi)
        d_Y = xa[n:]
        force = None
        if self.wind_force:
            c, s = math.cos(psi), math.sin(psi)  # (d_x, d_y) from the frame of psi to the world
            force = (c * d_Y[0] - s * d_Y[1], s * d_Y[0] + c * d_Y[1], 0.0)
        try:
            x_W, f = nlm.advance(self.params, x_W, xa[_NX:n] if self.motor_lag else None, u_N, self.dt_s, force)
        except (ValueError, ZeroDivisionError):  # the pendulum beyond its length: no nonlinear model
            return super().step(xa, psi, u_N)
        if not np.all(np.isfinite(x_W)):
            return super().step(xa, psi, u_N)
        psi_next = float(x_W[ALPHA])
        out = np.empty_like(np.asarray(xa, float))
        out[:_NX] = rotate_pairs(x_W, psi_next)
        if self.motor_lag:
            out[_NX:n] = f
        out[n:] = rotate_pairs(d_Y, psi_next - psi, _D_PAIR) if self.nd == DISTURBANCES.size else d_Y
        return out, psi_next
