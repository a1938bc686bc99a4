"""State estimators with one interface: ``update(meas, u_prev_N) -> (x_hat (16,), d_hat (n_d,))``.

:class:`controllers.base.PassThroughEstimator` serves full-state feedback; :class:`KalmanEstimator`
is the steady-state Kalman filter on the disturbance-augmented model (paper §II-B).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from controllers.base import Measurement
from controllers.disturbance_model import AugmentedModel


def kalman_gain(Aa: np.ndarray, Ca: np.ndarray, Qkf: np.ndarray, Rkf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state filter gain ``L`` and a-priori covariance ``P`` of ``x+ = Aa x + w``, ``y = Ca x + v``
    with ``cov(w) = Qkf``, ``cov(v) = Rkf``: ``L = P Ca' (Ca P Ca' + R)^-1``."""
    P = scipy.linalg.solve_discrete_are(Aa.T, Ca.T, Qkf, Rkf)
    S = Ca @ P @ Ca.T + Rkf
    L = np.linalg.solve(S.T, (P @ Ca.T).T).T
    return L, P


class KalmanEstimator:
    """Steady-state Kalman filter ("current" form) on the augmented model.

    Each step: predict ``xa- = Aa xa + Ba u_prev``, correct ``xa = xa- + L (y - Ca xa-)``. A dropped-out
    channel contributes no innovation. The first update starts from the measured states (others 0).
    """

    def __init__(self, aug: AugmentedModel, Qkf: np.ndarray, Rkf: np.ndarray):
        aug.check()
        self.aug = aug
        self.Aa, self.Ba, self.Ca = aug.Aa, aug.Ba, aug.Ca
        self.L, self.P = kalman_gain(self.Aa, self.Ca, Qkf, Rkf)
        self.n = aug.A.shape[0]
        self.nd = aug.Bd.shape[1]
        self._direct = [(i, int(np.argmax(row))) for i, row in enumerate(aug.C) if np.count_nonzero(row) == 1]
        self.reset()

    def reset(self) -> None:
        self._xa: np.ndarray | None = None

    def update(self, meas: Measurement, u_prev_N: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        y = meas.y
        if self._xa is None:
            prior = np.zeros(self.n + self.nd)
            for i, j in self._direct:
                prior[j] = y[i]
        else:
            u = np.zeros(self.Ba.shape[1]) if u_prev_N is None else u_prev_N
            prior = self.Aa @ self._xa + self.Ba @ u
        innov = y - self.Ca @ prior
        if not np.all(meas.valid):
            innov = np.where(meas.valid, innov, 0.0)
        self._xa = prior + self.L @ innov
        return self._xa[:self.n].copy(), self._xa[self.n:].copy()
