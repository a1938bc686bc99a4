"""Nonlinear reference model of the quadrotor-pendulum, plain numpy (no MuJoCo).

Rigid-body vehicle (Z-Y-X Euler attitude, body rates from :func:`quadpend.core.rotations.euler_rate_matrix`)
carrying a point-mass pendulum on a frictionless pivot at its centre of mass. The pendulum obeys
Hehn & D'Andrea (2011), eqs. 13-14: given the base acceleration (x'', y'', z''), the accelerations of
the physical offsets (r, dy) solve a coupled 2x2 linear system (:func:`pendulum_accelerations`).
With a pendulum mass, the rod force also acts on the vehicle; the tension then follows in closed
form from the rod constraint (:func:`derivative`).

State vectors use :data:`quadpend.core.layout.STATES`; ``s = -dy`` (see the layout's conventions).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from quadpend.core.layout import STATES
from quadpend.core.numerics import jacobians
from quadpend.core.params import QuadParams
from quadpend.core.rotations import euler_rate_matrix, matrix_from_euler

_I = {n: STATES.index(n) for n in STATES.names}


def pendulum_accelerations(
    r: float, dy: float, rdot: float, dydot: float, a_base_W: np.ndarray, L: float, g: float
) -> tuple[float, float]:
    """Hehn & D'Andrea eqs. 13-14: (r'', dy'') in m/s^2 of the pendulum's centre of mass relative to
    the pivot, along world x and y, for a pivot accelerating at ``a_base_W`` (m/s^2, world frame).

    Eliminating zeta'' with zeta = sqrt(L^2 - r^2 - dy^2) couples r'' and dy'' as M [r'', dy''] = b.
    """
    zeta2 = L * L - r * r - dy * dy
    zeta = math.sqrt(zeta2)
    zdot = -(r * rdot + dy * dydot) / zeta
    v2 = rdot * rdot + dydot * dydot + zdot * zdot
    ax, ay, az = a_base_W
    M = np.array([[1.0 + r * r / zeta2, r * dy / zeta2], [r * dy / zeta2, 1.0 + dy * dy / zeta2]])
    c = (az + g) / zeta - v2 / zeta2
    b = np.array([-ax + r * c, -ay + dy * c])
    rdd, dydd = np.linalg.solve(M, b)
    return float(rdd), float(dydd)


def body_torque(params: QuadParams, thrust_N: np.ndarray) -> np.ndarray:
    """Torque on the vehicle in the body frame, N*m, from absolute rotor thrusts (4,) in N."""
    l, kap = params.arm_length_m, params.yaw_coefficient_m
    t1, t2, t3, t4 = thrust_N
    return np.array([l * (t4 - t3), l * (t2 - t1), kap * (-t1 - t2 + t3 + t4)])


def derivative(
    params: QuadParams,
    x: np.ndarray,
    thrust_N: np.ndarray,
    force_W: np.ndarray | None = None,
    torque_W: np.ndarray | None = None,
) -> np.ndarray:
    """Time derivative of the 16-state.

    Args:
        x: 16-state (see :mod:`quadpend.core.layout`).
        thrust_N: absolute rotor thrusts (4,), N.
        force_W, torque_W: external force (N) and torque (N*m) on the vehicle, world frame, at its
            centre of mass (as MuJoCo's ``xfrc_applied``).
    """
    g, L = params.g_mps2, params.pendulum_length_m
    M, mp = params.vehicle_mass_kg, params.pendulum_mass_kg
    I = np.asarray(params.vehicle_inertia_kgm2)
    alpha, beta, gamma = x[_I["alpha"]], x[_I["beta"]], x[_I["gamma"]]
    rates = np.array([x[_I["gammadot"]], x[_I["betadot"]], x[_I["alphadot"]]])
    R_WB = matrix_from_euler(alpha, beta, gamma)
    E = euler_rate_matrix(beta, gamma)
    omega_B = E @ rates

    thrust_N = np.asarray(thrust_N, dtype=float)
    F_W = R_WB[:, 2] * thrust_N.sum()
    if force_W is not None:
        F_W = F_W + np.asarray(force_W)
    tau_B = body_torque(params, thrust_N)
    if torque_W is not None:
        tau_B = tau_B + R_WB.T @ np.asarray(torque_W)
    omega_dot_B = (tau_B - np.cross(omega_B, I * omega_B)) / I

    # Euler accelerations: d/dt (E^-1 omega) = E^-1 (omega_dot - E_dot rates)
    cb, sb, cg, sg = math.cos(beta), math.sin(beta), math.cos(gamma), math.sin(gamma)
    gd, bd = rates[0], rates[1]
    dE = np.array(
        [
            [0.0, 0.0, -cb * bd],
            [0.0, -sg * gd, cg * cb * gd - sg * sb * bd],
            [0.0, -cg * gd, -sg * cb * gd - cg * sb * bd],
        ]
    )
    rates_dot = np.linalg.solve(E, omega_dot_B - dE @ rates)

    # Pendulum: rod tension lam (per unit mass and length) from the rod constraint, then the base
    # acceleration, then Hehn's 2x2 system for the pendulum.
    r, s, rd, sd = x[_I["r"]], x[_I["s"]], x[_I["rdot"]], x[_I["sdot"]]
    dy, dyd = -s, -sd
    zeta = math.sqrt(L * L - r * r - dy * dy)
    zd = -(r * rd + dy * dyd) / zeta
    dp = np.array([r, dy, zeta])
    v2 = rd * rd + dyd * dyd + zd * zd
    lam = (dp @ F_W / M - v2) / (L * L * (1.0 + mp / M))
    a_W = (F_W - mp * lam * dp) / M - np.array([0.0, 0.0, g])
    rdd, dydd = pendulum_accelerations(r, dy, rd, dyd, a_W, L, g)

    xd = np.empty(STATES.size)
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
        xd[_I[pos]] = x[_I[vel]]
    xd[_I["rdot"]], xd[_I["sdot"]] = rdd, -dydd
    xd[_I["xdot"]], xd[_I["ydot"]], xd[_I["zdot"]] = a_W
    xd[_I["gammadot"]], xd[_I["betadot"]], xd[_I["alphadot"]] = rates_dot
    return xd


_KIN = [
    (_I[p], _I[v])
    for p, v in (
        ("r", "rdot"),
        ("x", "xdot"),
        ("beta", "betadot"),
        ("s", "sdot"),
        ("y", "ydot"),
        ("gamma", "gammadot"),
        ("z", "zdot"),
        ("alpha", "alphadot"),
    )
]
_UNPACK = tuple(_I[n] for n in ("alpha", "beta", "gamma", "gammadot", "betadot", "alphadot", "r", "s", "rdot", "sdot"))
_ACC = tuple(_I[n] for n in ("rdot", "sdot", "xdot", "ydot", "zdot", "gammadot", "betadot", "alphadot"))


def derivative_terms(
    ops: Any, params: QuadParams, xs: Sequence, thrust: Sequence, force_W: Sequence | None = None
) -> list:
    """The equations of :func:`derivative` (no external torque), written once for any math namespace:
    ``ops`` provides ``cos``, ``sin`` and ``sqrt`` (the ``math`` module for floats, ``casadi`` for
    symbols: :mod:`quadpend.controllers.models.symbolic` generates the NMPC's model from this function), and
    the arguments are sequences of scalars (floats, or CasADi ``SX`` elements) supporting + - * /.

    Args:
        xs: 16 scalars, the world state in :data:`~quadpend.core.layout.STATES` order.
        thrust: 4 absolute rotor thrusts, N.
        force_W: 3 scalars, the external force on the vehicle at its centre of mass, world frame, N
            (None: none).

    Returns:
        The 16 scalars of the state's time derivative, in ``STATES`` order.
    """
    cos, sin, sqrt = ops.cos, ops.sin, ops.sqrt
    g, L = params.g_mps2, params.pendulum_length_m
    M, mp = params.vehicle_mass_kg, params.pendulum_mass_kg
    Ixx, Iyy, Izz = params.vehicle_inertia_kgm2
    l, kap = params.arm_length_m, params.yaw_coefficient_m
    alpha, beta, gamma, gd, bd, ad, r, s, rd, sd = (xs[i] for i in _UNPACK)
    ca, sa = cos(alpha), sin(alpha)
    cb, sb, cg, sg = cos(beta), sin(beta), cos(gamma), sin(gamma)
    t1, t2, t3, t4 = thrust
    total = t1 + t2 + t3 + t4
    Fx, Fy, Fz = (ca * sb * cg + sa * sg) * total, (sa * sb * cg - ca * sg) * total, cb * cg * total  # R_WB e_z T
    if force_W is not None:
        Fx, Fy, Fz = Fx + force_W[0], Fy + force_W[1], Fz + force_W[2]
    # body rates omega_B = E (gammadot, betadot, alphadot); (tau_B - omega x I omega) / I - E_dot rates
    w0, w1, w2 = gd - sb * ad, cg * bd + sg * cb * ad, -sg * bd + cg * cb * ad
    d0 = (l * (t4 - t3) - (w1 * Izz * w2 - w2 * Iyy * w1)) / Ixx + cb * bd * ad
    d1 = (l * (t2 - t1) - (w2 * Ixx * w0 - w0 * Izz * w2)) / Iyy - (-sg * gd * bd + (cg * cb * gd - sg * sb * bd) * ad)
    d2 = (kap * (-t1 - t2 + t3 + t4) - (w0 * Iyy * w1 - w1 * Ixx * w0)) / Izz - (
        -cg * gd * bd + (-sg * cb * gd - cg * sb * bd) * ad
    )
    add = (sg * d1 + cg * d2) / cb  # E^-1 in closed form (det E = cos beta)
    gdd, bdd = d0 + sb * add, cg * d1 - sg * d2
    # the rod tension, the base acceleration, Hehn's 2x2 system by Cramer's rule
    dy, dyd = -s, -sd
    zeta2 = L * L - r * r - dy * dy
    zeta = sqrt(zeta2)
    zd = -(r * rd + dy * dyd) / zeta
    v2 = rd * rd + dyd * dyd + zd * zd
    lam = ((r * Fx + dy * Fy + zeta * Fz) / M - v2) / (L * L * (1.0 + mp / M))
    ax, ay, az = (Fx - mp * lam * r) / M, (Fy - mp * lam * dy) / M, (Fz - mp * lam * zeta) / M - g
    m00, m01, m11 = 1.0 + r * r / zeta2, r * dy / zeta2, 1.0 + dy * dy / zeta2
    c = (az + g) / zeta - v2 / zeta2
    b0, b1 = -ax + r * c, -ay + dy * c
    det = m00 * m11 - m01 * m01
    rdd, dydd = (m11 * b0 - m01 * b1) / det, (m00 * b1 - m01 * b0) / det
    out: list = [0.0] * STATES.size
    for pos, vel in _KIN:
        out[pos] = xs[vel]
    for i, v in zip(_ACC, (rdd, -dydd, ax, ay, az, gdd, bdd, add)):
        out[i] = v
    return out


def derivative_point(params: QuadParams, x: np.ndarray, thrust_N, force_W=None) -> np.ndarray:
    """:func:`derivative` (no external torque) of one state in scalar ``math``: the same equations
    (:func:`derivative_terms`), ~8x faster (a controller integrates them every control step); equal to
    :func:`derivative` to round-off (tests/test_nonlinear_prediction.py).

    Args:
        x: (16,) world state; thrust_N: (4,) absolute rotor thrusts, N; force_W: (3,) external
            force on the vehicle at its centre of mass, world frame, N (None: none).
    """
    xs = x.tolist() if isinstance(x, np.ndarray) else list(x)
    thrust = [float(t) for t in thrust_N]
    force = None if force_W is None else [float(force_W[0]), float(force_W[1]), float(force_W[2])]
    return np.array(derivative_terms(math, params, xs, thrust, force))


#: Longest RK4 substep of :func:`advance`, s (the pendulum's 4.2 rad/s: (omega h)^5 / 120 ~ 1e-10).
MAX_SUBSTEP_S = 0.01


def substeps(dt_s: float, max_substep_s: float = MAX_SUBSTEP_S) -> int:
    """RK4 substeps for a period of ``dt_s``: the fewest of at most ``max_substep_s`` each."""
    return max(1, math.ceil(dt_s / max_substep_s - 1e-9))


def advance(
    params: QuadParams,
    x: np.ndarray,
    f_N: np.ndarray | None,
    u_N: np.ndarray,
    dt_s: float,
    force_W: np.ndarray | Sequence[float] | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The world state after holding one command for ``dt_s``: RK4 on :func:`derivative_point` in
    substeps of at most :data:`MAX_SUBSTEP_S` (:func:`hold_rk4`).

    Args:
        x: (16,) world state; u_N: (4,) the command held, thrust deviations from hover, N.
        f_N: (4,) the rotor thrust deviations now (N) when the motors lag the command
            (``f' = (u - f) / params.motor_tau_s``), else None (the thrust is the command). The lag is
            integrated exactly (``f(t) = u + (f0 - u) e^(-t/tau)``, what the controllers' discrete
            models and their command pipeline assume), not by the RK4 stages.
        force_W: (3,) constant external force on the vehicle, world frame, N.

    Returns:
        (x (16,), f_N (4,) or None) after ``dt_s``.
    """
    u = np.asarray(u_N, float)
    f = None if f_N is None else np.asarray(f_N, float)
    return hold_rk4(lambda x, T: derivative_point(params, x, T, force_W), params, x, f, u, dt_s, substeps(dt_s))


def hold_rk4(derivative_fn: Callable, params: QuadParams, x, f, u, dt_s: float, n_sub: int):
    """RK4 in ``n_sub`` equal substeps over ``dt_s`` with the command ``u`` held, written once for
    arrays that support + - * (numpy arrays for :func:`advance`, CasADi symbols for the NMPC's model).

    ``derivative_fn(x, thrust)`` is the state derivative at absolute thrusts ``thrust`` (hover + the
    motors' deviations). Without motor lag (``f`` None) the thrust is ``hover + u``; with it the lag
    ``f' = (u - f) / tau`` is integrated exactly, ``f(t) = u + (f0 - u) e^(-t/tau)``, and the RK4
    stages see the thrust of their instant (so the 15 ms lag does not limit the substep).

    Returns:
        (x, f) after ``dt_s`` (f None without motor lag).
    """
    h = dt_s / n_sub
    hover = params.hover_thrust_N
    if f is None:
        thrust = hover + u
        for _ in range(n_sub):
            k1 = derivative_fn(x, thrust)
            k2 = derivative_fn(x + h / 2 * k1, thrust)
            k3 = derivative_fn(x + h / 2 * k2, thrust)
            k4 = derivative_fn(x + h * k3, thrust)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x, None
    tau = params.motor_tau_s
    if not tau > 0:
        raise ValueError(f"motor thrusts f_N given, but params.motor_tau_s = {tau!r} (no motor lag: pass f_N=None)")
    lag0 = f - u  # f(t) - u = lag0 e^(-t/tau)
    for j in range(n_sub):
        t0 = j * h
        T0, Th, T1 = (hover + u + lag0 * math.exp(-t / tau) for t in (t0, t0 + h / 2, t0 + h))
        k1 = derivative_fn(x, T0)
        k2 = derivative_fn(x + h / 2 * k1, Th)
        k3 = derivative_fn(x + h / 2 * k2, Th)
        k4 = derivative_fn(x + h * k3, T1)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x, u + lag0 * math.exp(-dt_s / tau)


def linearize(
    params: QuadParams, x0: np.ndarray, thrust0_N: np.ndarray, eps: float = 1e-6, force_W: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Central finite-difference Jacobians (A (16,16), B (16,4)) of :func:`derivative` at (x0, thrust0)."""
    return jacobians(lambda x, u: derivative(params, x, u, force_W), x0, thrust0_N, eps, eps)
