"""The paper's linear hover model (16 states, 4 rotor-thrust deviations) and its discretisation.

Continuous time, about hover (see :mod:`quadpend.core.layout` for the state conventions)::

    r''  = k g/L r - k g beta          x''  = k g beta - mu g/L r          beta''  = l/Iyy (u2 - u1)
    s''  = k g/L s - k g gamma         y''  = -k g gamma + mu g/L s        gamma'' = l/Ixx (u4 - u3)
    z''  = (u1 + u2 + u3 + u4)/(M + m_p)                                   alpha'' = kappa/Izz (-u1 - u2 + u3 + u4)

with mu = m_p/M and k = 1 + mu when the pendulum-mass coupling is on; ``coupling=False`` gives the
paper's model (mu = 0, k = 1, z'' = sum(u)/M), which the `paper` preset matches to ~1e-5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from quadpend.core.layout import INPUTS, STATES
from quadpend.core.params import QuadParams


@dataclass(frozen=True)
class LinearModel:
    """``x' = A x + B u`` (continuous) or ``x+ = A x + B u`` (discrete, ``dt_s`` set)."""

    A: np.ndarray  # (16, 16)
    B: np.ndarray  # (16, 4), per newton of thrust deviation
    dt_s: float | None = None  # None: continuous time
    Ac: np.ndarray | None = None  # the continuous A a discrete model came from (for other ZOH inputs)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]


def hover_model(params: QuadParams, coupling: bool = True) -> LinearModel:
    """Continuous-time linearisation about hover; ``coupling`` includes the pendulum's reaction."""
    S, U = STATES.index, INPUTS.index
    g, L, l = params.g_mps2, params.pendulum_length_m, params.arm_length_m
    Ixx, Iyy, Izz = params.vehicle_inertia_kgm2
    mu = params.pendulum_mass_kg / params.vehicle_mass_kg if coupling else 0.0
    k = 1.0 + mu
    A = np.zeros((STATES.size, STATES.size))
    B = np.zeros((STATES.size, INPUTS.size))
    for pos, vel in (("r", "rdot"), ("x", "xdot"), ("beta", "betadot"), ("s", "sdot"),
                     ("y", "ydot"), ("gamma", "gammadot"), ("z", "zdot"), ("alpha", "alphadot")):
        A[S(pos), S(vel)] = 1.0
    A[S("rdot"), S("r")] = k * g / L
    A[S("rdot"), S("beta")] = -k * g
    A[S("xdot"), S("beta")] = k * g
    A[S("xdot"), S("r")] = -mu * g / L
    A[S("sdot"), S("s")] = k * g / L
    A[S("sdot"), S("gamma")] = -k * g
    A[S("ydot"), S("gamma")] = -k * g
    A[S("ydot"), S("s")] = mu * g / L
    B[S("betadot"), U("u1")], B[S("betadot"), U("u2")] = -l / Iyy, l / Iyy
    B[S("gammadot"), U("u3")], B[S("gammadot"), U("u4")] = -l / Ixx, l / Ixx
    B[S("zdot"), :] = 1.0 / (params.total_mass_kg if coupling else params.vehicle_mass_kg)
    kap = params.yaw_coefficient_m / Izz
    B[S("alphadot"), :] = [-kap, -kap, kap, kap]
    return LinearModel(A, B)


def zoh(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of ``x' = A x + B u`` over ``dt_s`` seconds.

    Args:
        A: (n, n) continuous state matrix, 1/s.
        B: (n, m) continuous input matrix, units of x per second per unit of u.
        dt_s: the hold interval, s.

    Returns:
        Ad (n, n) = expm(A dt_s) and Bd (n, m) = integral_0^dt_s expm(A t) dt B (units of x per unit
        of u held over the interval), both from one block matrix exponential ``expm([[A, B], [0, 0]] dt_s)``.
    """
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * dt_s)
    return E[:n, :n], E[:n, n:]


def discretize(model: LinearModel, dt_s: float) -> LinearModel:
    """Zero-order-hold discretisation at ``dt_s`` seconds (exact, via the block matrix exponential)."""
    if model.dt_s is not None:
        raise ValueError("model is already discrete")
    if not dt_s > 0:
        raise ValueError(f"dt_s must be positive, got {dt_s!r}")
    Ad, Bd = zoh(model.A, model.B, dt_s)
    return LinearModel(Ad, Bd, float(dt_s), model.A)


def controllability_rank(model: LinearModel, tol: float | None = None) -> int:
    """Rank of ``[B, AB, ..., A^(n-1) B]`` (SVD of the column-normalised matrix)."""
    n = model.n
    blocks, AkB = [], model.B
    for _ in range(n):
        blocks.append(AkB)
        AkB = model.A @ AkB
    W = np.hstack(blocks)
    W = W / np.maximum(np.linalg.norm(W, axis=0), 1e-300)
    return int(np.linalg.matrix_rank(W, tol=tol))


def observability_matrix(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``[C; CA; ...; CA^(n-1)]`` with rows normalised (for rank tests)."""
    blocks, CA = [], C
    for _ in range(A.shape[0]):
        blocks.append(CA)
        CA = CA @ A
    O = np.vstack(blocks)
    return O / np.maximum(np.linalg.norm(O, axis=1, keepdims=True), 1e-300)
