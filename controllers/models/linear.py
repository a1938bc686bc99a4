"""The paper's linear hover model (16 states, 4 rotor-thrust deviations) and its discretisation.

Continuous time, about hover (see :mod:`quadpend.core.layout` for the state conventions)::

    r''  = k g/L r - k g beta          x''  = k g beta - mu g/L r          beta''  = l/Iyy (u2 - u1)
    s''  = k g/L s - k g gamma         y''  = -k g gamma + mu g/L s        gamma'' = l/Ixx (u4 - u3)
    z''  = (u1 + u2 + u3 + u4)/(M + m_p)                                   alpha'' = kappa/Izz (-u1 - u2 + u3 + u4)

with mu = m_p/M and k = 1 + mu when the pendulum-mass coupling is on; ``coupling=False`` gives the
paper's model (mu = 0, k = 1, z'' = sum(u)/M), which the `paper` preset matches to ~1e-5.

With the pivot a height ``d = pivot_offset_m`` above the vehicle's centre of mass (the real rig:
~0.05 m) the pivot accelerates with ``x'' + d beta''`` and the pendulum's force on the vehicle acts
at the pivot, so the x-r-beta block becomes four linear equations in (x'', beta'', r'', F) -- F the
horizontal force of the vehicle on the pendulum -- solved by :func:`_planar_block`::

    m (x'' + d beta'' + r'') = F                       pendulum, translation (point mass)
    L (x'' + d beta'') + L r'' = g r                   pendulum, rotation about its centre of mass
    M x'' + F = (M + m) g beta                         vehicle, translation (thrust tilted by beta)
    Iyy beta'' + d F = l (u2 - u1) + d m g beta        vehicle, rotation (F and the weight m g at the pivot)

With d = 0 they reduce to the closed form above. The y-s-gamma block is the same with
(x, beta, r, Iyy, u2 - u1) -> (-y, gamma, s, Ixx, u4 - u3) (see the state conventions).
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


def _planar_block(M: float, m: float, L: float, d: float, I: float, g: float) -> np.ndarray:
    """(3, 3) accelerations (x'', beta'', r'') per unit of (r m, beta rad, torque N*m) for one
    vertical plane: the four equations of the module docstring solved for (x'', beta'', r'', F)."""
    # unknowns: x'', beta'', r'', F
    lhs = np.array([[m, m * d, m, -1.0], [L, L * d, L, 0.0], [M, 0.0, 0.0, 1.0], [0.0, I, 0.0, d]])
    # columns: r, beta, torque
    rhs = np.array([[0.0, 0.0, 0.0], [g, 0.0, 0.0], [0.0, (M + m) * g, 0.0], [0.0, d * m * g, 1.0]])
    return np.linalg.solve(lhs, rhs)[:3]


def hover_model(params: QuadParams, coupling: bool = True) -> LinearModel:
    """Continuous-time linearisation about hover; ``coupling`` includes the pendulum's reaction
    (and its pivot offset, ``params.pivot_offset_m``)."""
    if coupling and params.pivot_offset_m != 0.0:
        return _offset_hover_model(params)
    S, U = STATES.index, INPUTS.index
    g, L, l = params.g_mps2, params.pendulum_length_m, params.arm_length_m
    Ixx, Iyy, Izz = params.vehicle_inertia_kgm2
    mu = params.pendulum_mass_kg / params.vehicle_mass_kg if coupling else 0.0
    k = 1.0 + mu
    A = np.zeros((STATES.size, STATES.size))
    B = np.zeros((STATES.size, INPUTS.size))
    for pos, vel in (
        ("r", "rdot"),
        ("x", "xdot"),
        ("beta", "betadot"),
        ("s", "sdot"),
        ("y", "ydot"),
        ("gamma", "gammadot"),
        ("z", "zdot"),
        ("alpha", "alphadot"),
    ):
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


def _offset_hover_model(params: QuadParams) -> LinearModel:
    """The coupled hover model with the pivot ``pivot_offset_m`` above the centre of mass."""
    S, U = STATES.index, INPUTS.index
    base = hover_model(params.replace(pivot_offset_m=0.0), coupling=True)
    A, B = base.A.copy(), base.B.copy()
    g, L, l, d = params.g_mps2, params.pendulum_length_m, params.arm_length_m, params.pivot_offset_m
    M, m = params.vehicle_mass_kg, params.pendulum_mass_kg
    Ixx, Iyy, _ = params.vehicle_inertia_kgm2
    # plane x-z: (x, beta, r), torque l (u2 - u1); plane y-z in (-y, gamma, s), torque l (u4 - u3)
    for pos, ang, pend, I, (neg, posu), sign in (
        ("x", "beta", "r", Iyy, ("u1", "u2"), 1.0),
        ("y", "gamma", "s", Ixx, ("u3", "u4"), -1.0),
    ):
        acc = _planar_block(M, m, L, d, I, g)  # rows x'', ang'', pend''; columns pend, ang, torque
        rows = (S(pos + "dot"), S(ang + "dot"), S(pend + "dot"))
        signs = (sign, 1.0, 1.0)  # y'' = -(the plane's first acceleration)
        for row, sg, a in zip(rows, signs, acc):
            A[row, S(pend)] = sg * a[0]
            A[row, S(ang)] = sg * a[1]
            B[row, U(neg)], B[row, U(posu)] = -sg * a[2] * l, sg * a[2] * l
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
