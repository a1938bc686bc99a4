"""Gains by the discrete algebraic Riccati equation: the LQR that the LQR, the MPCs' terminal costs
and the terminal sets are designed from."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from quadpend.controllers.models.linear import LinearModel


@dataclass(frozen=True)
class LQRGain:
    """``u = -K x`` with ``K`` (4, 16) and ``P`` (16, 16) the DARE solution (cost ``x' P x``)."""

    K: np.ndarray
    P: np.ndarray


def dlqr(model: LinearModel, Q: np.ndarray, R: np.ndarray) -> LQRGain:
    """Infinite-horizon discrete LQR for ``x+ = A x + B u`` with stage cost ``x'Qx + u'Ru``."""
    if model.dt_s is None:
        raise ValueError("dlqr needs a discrete model (see quadpend.controllers.models.linear.discretize)")
    A, B = model.A, model.B
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return LQRGain(K, P)
