"""Circular flight: frame C, the nominal circle as an exact equilibrium, and the deviation model.

Frame C rotates with the circle: ``(x, y, z) = Rz(theta) (u, v, w)`` with ``theta = integral Omega``.
The 16-state in C uses the layout of :mod:`quadpend.core.layout` with positions (u, v, w) and their time
derivatives *in C*, the Euler angles of ``R_CB = Rz(-theta) R_WB`` (yaw relative to the frame), and
the pendulum offset rotated into C (``r`` radial outwards, ``s`` minus the tangential offset).

On the nominal circle of radius R at rate Omega the vehicle sits at u = R, faces outwards, and every
C-frame quantity is constant. The nominal (pendulum offset p0, tilt, per-rotor thrusts) is solved as
an exact equilibrium of :func:`derivative_C`, starting from the massless-pendulum formulas
``Omega^2 (R + p0) + g p0 / zeta0 = 0`` (solved exactly, not by one fixed-point step) and
``mu0 = atan(-Omega^2 R / g)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

import quadpend.controllers.nonlinear_model as nlm
from quadpend.core.layout import INPUTS, STATES
from quadpend.core.numerics import jacobians
from quadpend.core.params import QuadParams
from quadpend.core.rotations import euler_from_matrix, euler_rate_matrix, matrix_from_euler, rot_z

_I = {n: STATES.index(n) for n in STATES.names}


class CircleError(ValueError):
    """A circle that the vehicle cannot fly (the message says why)."""


def pendulum_offset_exact(R: float, Omega: float, L: float, g: float) -> float:
    """p0 (m, radial, negative = inwards) solving Omega^2 (R + p0) + g p0 / sqrt(L^2 - p0^2) = 0."""
    if R < 0:
        raise CircleError(f"radius must be >= 0, got {R}")
    if Omega == 0 or R == 0:
        return 0.0
    f = lambda p: Omega**2 * (R + p) + g * p / math.sqrt(L * L - p * p)  # noqa: E731
    lo = -min(R, L) * (1 - 1e-12)
    return float(scipy.optimize.brentq(f, lo, 0.0, xtol=1e-15, rtol=1e-15))


def pendulum_offset_one_step(R: float, Omega: float, L: float, g: float) -> float:
    """One fixed-point step from zeta0 = L (for comparison: -0.1089 m against the exact -0.1070 m at
    R = 2 m, Omega = 1 rad/s; the physics notes measured the paper's own code at -0.0970 m)."""
    return -Omega**2 * R / (Omega**2 + g / L)


# ---- frame C <-> world -----------------------------------------------------------------------
def world_to_C(x: np.ndarray, theta: float, Omega: float) -> np.ndarray:
    """16-state in C from the world 16-state at phase ``theta`` (rad) and rate ``Omega`` (rad/s)."""
    Rt = rot_z(-theta)
    J = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # Omega x (.) = Omega J (.)
    out = np.empty(STATES.size)
    p = np.array([x[_I["x"]], x[_I["y"]], x[_I["z"]]])
    pd = np.array([x[_I["xdot"]], x[_I["ydot"]], x[_I["zdot"]]])
    pc = Rt @ p
    pcd = Rt @ pd - Omega * J @ pc
    out[_I["x"]], out[_I["y"]], out[_I["z"]] = pc
    out[_I["xdot"]], out[_I["ydot"]], out[_I["zdot"]] = pcd
    dp = np.array([x[_I["r"]], -x[_I["s"]], 0.0])
    dpd = np.array([x[_I["rdot"]], -x[_I["sdot"]], 0.0])
    dc = Rt @ dp
    dcd = Rt @ dpd - Omega * J @ dc
    out[_I["r"]], out[_I["s"]] = dc[0], -dc[1]
    out[_I["rdot"]], out[_I["sdot"]] = dcd[0], -dcd[1]
    R_WB = matrix_from_euler(x[_I["alpha"]], x[_I["beta"]], x[_I["gamma"]])
    a, b, c = euler_from_matrix(Rt @ R_WB)
    out[_I["alpha"]], out[_I["beta"]], out[_I["gamma"]] = a, b, c
    # body rates are frame-independent up to the frame's own rotation: omega_B = R_BW (omega_WB)
    E = euler_rate_matrix(x[_I["beta"]], x[_I["gamma"]])
    omega_B = E @ np.array([x[_I["gammadot"]], x[_I["betadot"]], x[_I["alphadot"]]])
    omega_B_rel = omega_B - (Rt @ R_WB).T @ np.array([0.0, 0.0, Omega])
    gd, bd, ad = np.linalg.solve(euler_rate_matrix(b, c), omega_B_rel)
    out[_I["alphadot"]], out[_I["betadot"]], out[_I["gammadot"]] = ad, bd, gd
    return out


def C_to_world(xc: np.ndarray, theta: float, Omega: float) -> np.ndarray:
    """Inverse of :func:`world_to_C`."""
    Rt = rot_z(theta)
    J = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    out = np.empty(STATES.size)
    pc = np.array([xc[_I["x"]], xc[_I["y"]], xc[_I["z"]]])
    pcd = np.array([xc[_I["xdot"]], xc[_I["ydot"]], xc[_I["zdot"]]])
    out[_I["x"]], out[_I["y"]], out[_I["z"]] = Rt @ pc
    out[_I["xdot"]], out[_I["ydot"]], out[_I["zdot"]] = Rt @ (pcd + Omega * J @ pc)
    dc = np.array([xc[_I["r"]], -xc[_I["s"]], 0.0])
    dcd = np.array([xc[_I["rdot"]], -xc[_I["sdot"]], 0.0])
    dw, dwd = Rt @ dc, Rt @ (dcd + Omega * J @ dc)
    out[_I["r"]], out[_I["s"]], out[_I["rdot"]], out[_I["sdot"]] = dw[0], -dw[1], dwd[0], -dwd[1]
    R_CB = matrix_from_euler(xc[_I["alpha"]], xc[_I["beta"]], xc[_I["gamma"]])
    R_WB = Rt @ R_CB
    a, b, c = euler_from_matrix(R_WB)
    out[_I["alpha"]], out[_I["beta"]], out[_I["gamma"]] = a, b, c
    Ec = euler_rate_matrix(xc[_I["beta"]], xc[_I["gamma"]])
    omega_B = Ec @ np.array([xc[_I["gammadot"]], xc[_I["betadot"]], xc[_I["alphadot"]]]) + R_CB.T @ np.array([0.0, 0.0, Omega])
    gd, bd, ad = np.linalg.solve(euler_rate_matrix(b, c), omega_B)
    out[_I["alphadot"]], out[_I["betadot"]], out[_I["gammadot"]] = ad, bd, gd
    return out


def derivative_C(params: QuadParams, xc: np.ndarray, thrust_N: np.ndarray, Omega: float, h: float = 1e-5) -> np.ndarray:
    """Time derivative of the C-frame 16-state (constant Omega), by a central difference of the map
    along the world dynamics of :func:`quadpend.controllers.nonlinear_model.derivative` (at theta = 0)."""
    xw = C_to_world(xc, 0.0, Omega)
    f = nlm.derivative(params, xw, thrust_N)
    plus = world_to_C(xw + h * f, Omega * h, Omega)
    minus = world_to_C(xw - h * f, -Omega * h, Omega)
    return (plus - minus) / (2 * h)


@dataclass(frozen=True)
class Nominal:
    """The nominal circle in C: state ``x`` (16,), absolute rotor thrusts ``thrust_N`` (4,), and the
    massless-pendulum references ``p0_exact_m`` (exact root) and ``mu0_rad``, ``a0_mps2``."""

    R: float
    Omega: float
    x: np.ndarray
    thrust_N: np.ndarray
    p0_exact_m: float
    mu0_rad: float
    a0_mps2: float
    residual: float

    @property
    def p0_m(self) -> float:
        """Radial pendulum offset of the equilibrium (with the pendulum-mass coupling), m."""
        return float(self.x[_I["r"]])


def nominal(params: QuadParams, R: float, Omega: float, altitude_m: float = 0.0,
            max_pendulum_angle_deg: float = 50.0) -> Nominal:
    """The exact equilibrium of the circle (R, Omega); raises :class:`CircleError` when none exists
    within the pendulum angle limit or the thrust limits."""
    g, L = params.g_mps2, params.pendulum_length_m
    if R < 0:
        raise CircleError(f"radius must be >= 0, got {R} m")
    p0 = pendulum_offset_exact(R, Omega, L, g)
    angle = math.degrees(math.asin(min(1.0, abs(p0) / L)))
    if angle > max_pendulum_angle_deg:
        raise CircleError(f"no equilibrium within the pendulum limit: at R = {R} m, Omega = {Omega} rad/s the "
                          f"pendulum would lean {angle:.0f} deg (> {max_pendulum_angle_deg:g})")
    mu0 = math.atan(-Omega**2 * R / g)
    a0 = math.hypot(g, Omega**2 * R)
    x = np.zeros(STATES.size)
    x[_I["x"]], x[_I["z"]], x[_I["r"]], x[_I["beta"]] = R, altitude_m, p0, mu0
    T = np.full(INPUTS.size, params.total_mass_kg * a0 / INPUTS.size)
    # unknowns: r, s, beta, gamma, and the four thrusts; equations: the 8 accelerations in C
    free = STATES.indices(["r", "s", "beta", "gamma"])
    acc = STATES.indices(["rdot", "sdot", "xdot", "ydot", "zdot", "betadot", "gammadot", "alphadot"])

    def unpack(z):
        xc = x.copy()
        xc[free] = z[:len(free)]
        return xc, z[len(free):]

    def res(z):
        xc, th = unpack(z)
        return derivative_C(params, xc, th, Omega)[acc]

    z0 = np.r_[p0, 0.0, mu0, 0.0, T]
    sol = scipy.optimize.root(res, z0, method="hybr", tol=1e-14)
    xc, th = unpack(sol.x)
    r = float(np.max(np.abs(derivative_C(params, xc, th, Omega))))
    if not sol.success and r > 1e-8:
        raise CircleError(f"no equilibrium found for R = {R} m, Omega = {Omega} rad/s ({sol.message})")
    if np.any(th < params.thrust_min_N) or np.any(th > params.thrust_max_N):
        raise CircleError(f"the circle R = {R} m, Omega = {Omega} rad/s needs rotor thrusts "
                          f"{np.round(th, 4).tolist()} N, outside the limits [{params.thrust_min_N:.4g}, "
                          f"{params.thrust_max_N:.4g}] N")
    return Nominal(R, Omega, xc, th, p0, mu0, a0, r)


def linearize_C(params: QuadParams, nom: Nominal, eps: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A (16,16), B (16,4)) of the C-frame deviation dynamics about the nominal,
    inputs = rotor thrust deviations (N)."""
    return jacobians(lambda x, u: derivative_C(params, x, u, nom.Omega), nom.x, nom.thrust_N, eps, eps)
