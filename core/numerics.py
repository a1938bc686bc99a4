"""Numerical helpers shared by the models: the one finite-difference Jacobian."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def jacobians(
    f: Callable[[np.ndarray, np.ndarray], np.ndarray], x0: np.ndarray, u0: np.ndarray, eps_x: float, eps_u: float
) -> tuple[np.ndarray, np.ndarray]:
    """Central finite-difference Jacobians ``A = df/dx``, ``B = df/du`` of ``f(x, u)`` at ``(x0, u0)``.

    Column ``i`` of ``A`` is ``(f(x0 + eps_x e_i, u0) - f(x0 - eps_x e_i, u0)) / (2 eps_x)``, and
    likewise for ``B`` with ``eps_u``; all columns of ``A`` are evaluated first, then those of ``B``.

    Args:
        f: maps a state ``x`` (n,) and an input ``u`` (m,) to a vector (p,), e.g. the time
            derivative of the state (units of x per second) or the state after one sample period.
        x0: (n,) state to linearise about, in the units of ``f``'s first argument.
        u0: (m,) input to linearise about (for the plant models: absolute rotor thrusts, N).
        eps_x: step in every entry of ``x``, in the units of ``x`` (one step for all entries).
        eps_u: step in every entry of ``u``, in the units of ``u``.

    Returns:
        A (p, n): d f / d x, in units of f per unit of x; B (p, m): d f / d u, units of f per unit of u.
    """
    x0, u0 = np.asarray(x0, dtype=float), np.asarray(u0, dtype=float)
    cols_A, cols_B = [], []
    for i in range(x0.size):
        e = np.zeros(x0.size)
        e[i] = eps_x
        cols_A.append((f(x0 + e, u0) - f(x0 - e, u0)) / (2 * eps_x))
    for j in range(u0.size):
        e = np.zeros(u0.size)
        e[j] = eps_u
        cols_B.append((f(x0, u0 + e) - f(x0, u0 - e)) / (2 * eps_u))
    return np.column_stack(cols_A), np.column_stack(cols_B)
