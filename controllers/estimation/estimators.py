"""State estimators with one interface: ``update(meas, u_prev_N) -> (x_hat (16,), d_hat (n_d,))``.

:class:`quadpend.core.interface.PassThroughEstimator` serves full-state feedback; :class:`KalmanEstimator`
is the steady-state Kalman filter on the disturbance-augmented model (paper §II-B).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from quadpend.controllers.estimation.propagation import LinearPropagator
from quadpend.controllers.models.disturbance import AugmentedModel
from quadpend.controllers.models.frames import ALPHA, pair_indices, rotate_pairs, wrap_angle
from quadpend.core.interface import Measurement


def kalman_gain(Aa: np.ndarray, Ca: np.ndarray, Qkf: np.ndarray, Rkf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state filter gain ``L`` and a-priori covariance ``P`` of ``x+ = Aa x + w``, ``y = Ca x + v``
    with ``cov(w) = Qkf``, ``cov(v) = Rkf``: ``L = P Ca' (Ca P Ca' + R)^-1``."""
    P = scipy.linalg.solve_discrete_are(Aa.T, Ca.T, Qkf, Rkf)
    S = Ca @ P @ Ca.T + Rkf
    L = np.linalg.solve(S.T, (P @ Ca.T).T).T
    return L, P


class KalmanEstimator:
    """Steady-state Kalman filter ("current" form) on the augmented model, in the yaw frame.

    Each step: predict the prior ``xa-`` from ``xa`` with ``u`` the input the plant applied over the
    last period (``propagator``: the hover model ``Aa xa + Ba u`` by default, or the nonlinear model,
    :mod:`quadpend.controllers.estimation.propagation`), correct ``xa = xa- + L (y - Ca xa-)`` with the
    steady-state gain of the hover model. A dropped-out channel contributes no innovation. The first
    update starts from the measured states (others 0).

    The model is the yaw-0 hover model, valid in the frame turned by the current heading
    (:mod:`quadpend.controllers.models.frames`): the filter's planar states (x, y, their rates, r, s and their rates,
    and a planar disturbance d_x, d_y) are kept in the frame of the predicted yaw ``psi`` (the
    filter's own yaw estimate); each step the prior is turned into the frame of its own heading and
    the measured planar pairs are turned from the world frame into it. ``psi`` after an update is
    :attr:`psi` (rad); the yaw state itself stays absolute.
    """

    def __init__(
        self, aug: AugmentedModel, Qkf: np.ndarray, Rkf: np.ndarray, propagator: LinearPropagator | None = None
    ):
        aug.check()
        self.Aa, self.Ba, self.Ca = aug.Aa, aug.Ba, aug.Ca
        self.L, self.P = kalman_gain(self.Aa, self.Ca, Qkf, Rkf)
        self.n = aug.A.shape[0]
        self.nd = aug.Bd.shape[1]
        self.propagator = LinearPropagator(aug) if propagator is None else propagator
        self._direct = [(i, int(np.argmax(row))) for i, row in enumerate(aug.C) if np.count_nonzero(row) == 1]
        self._state_pairs = self.propagator.pairs  # the planar disturbance (d_x, d_y) turns like (x, y)
        self._meas_pairs = pair_indices(aug.channels)
        self._angles = [i for i, ch in enumerate(aug.channels) if ch == "alpha"]
        self.reset()

    def reset(self) -> None:
        self._xa: np.ndarray | None = None
        self.psi = 0.0

    def update(self, meas: Measurement, u_applied_N: np.ndarray | None = None) -> np.ndarray:
        """The augmented estimate (x_hat (n,), then d_hat (n_d,)) in the yaw frame of :attr:`psi`, after
        ``meas``; ``u_applied_N`` (4,) N: the input the plant applied over the last interval (the
        :class:`~quadpend.core.interface.Estimator` signature)."""
        y = meas.y
        if self._xa is None:
            prior = np.zeros(self.n + self.nd)
            for i, j in self._direct:
                prior[j] = y[i]
            psi = float(prior[ALPHA])
            prior = rotate_pairs(prior, psi, self._state_pairs)
        else:
            u = np.zeros(self.Ba.shape[1]) if u_applied_N is None else u_applied_N
            prior, psi = self.propagator.step(self._xa, self.psi, u)
        self.psi = psi
        y_Y = rotate_pairs(y, psi, self._meas_pairs)
        innov = y_Y - self.Ca @ prior
        for i in self._angles:  # a measured yaw jumps by 2 pi where it crosses +-pi; the filter's does not
            innov[i] = wrap_angle(innov[i])
        valid = meas.valid
        if not np.all(valid):
            valid = valid.copy()
            for i, j, _ in self._meas_pairs:  # a turned pair mixes both channels: both or neither
                valid[i] = valid[j] = valid[i] and valid[j]
            innov = np.where(valid, innov, 0.0)
        self._xa = prior + self.L @ innov
        return self._xa.copy()
