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

import quadpend.controllers.models.nonlinear as nlm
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
    if f(lo) > 0:  # no root in (-min(R, L), 0): the pendulum would have to lean past horizontal
        raise CircleError(
            f"no equilibrium: at R = {R:g} m, Omega = {Omega:g} rad/s the pendulum would lean past horizontal"
        )
    return float(scipy.optimize.brentq(f, lo, 0.0, xtol=1e-15, rtol=1e-15))


def pendulum_offset_one_step(R: float, Omega: float, L: float, g: float) -> float:
    """One fixed-point step from zeta0 = L (for comparison: -0.1089 m against the exact -0.1070 m at
    R = 2 m, Omega = 1 rad/s; the physics notes measured the paper's own code at -0.0970 m)."""
    return -(Omega**2) * R / (Omega**2 + g / L)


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
    omega_B = Ec @ np.array([xc[_I["gammadot"]], xc[_I["betadot"]], xc[_I["alphadot"]]]) + R_CB.T @ np.array(
        [0.0, 0.0, Omega]
    )
    gd, bd, ad = np.linalg.solve(euler_rate_matrix(b, c), omega_B)
    out[_I["alphadot"]], out[_I["betadot"]], out[_I["gammadot"]] = ad, bd, gd
    return out


def derivative_C(params: QuadParams, xc: np.ndarray, thrust_N: np.ndarray, Omega: float, h: float = 1e-5) -> np.ndarray:
    """Time derivative of the C-frame 16-state (constant Omega), by a central difference of the map
    along the world dynamics of :func:`quadpend.controllers.models.nonlinear.derivative` (at theta = 0)."""
    xw = C_to_world(xc, 0.0, Omega)
    f = nlm.derivative(params, xw, thrust_N)
    plus = world_to_C(xw + h * f, Omega * h, Omega)
    minus = world_to_C(xw - h * f, -Omega * h, Omega)
    return (plus - minus) / (2 * h)


# ---- the same maps on a batch of points (one numpy pass instead of one Python call per point) ----
# A design needs derivative_C at ~60 points (the linearisation's 40 central differences, the nominal's
# Newton iterations); each scalar call costs ~0.2 ms of small-array overhead, the batch ~0.1 ms for all.
# The formulas are those of the scalar functions (and of nonlinear_model.derivative), written for rows;
# tests/test_adaptive.py checks them against the scalar versions.
_VEL = STATES.indices(["xdot", "ydot", "zdot"])
_RATES = STATES.indices(["gammadot", "betadot", "alphadot"])  # the order of euler_rate_matrix's argument
_KIN = [
    (STATES.index(p), STATES.index(v))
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


def _rotate_z(c, s, v0, v1) -> tuple[np.ndarray, np.ndarray]:
    """The first two components of ``Rz(a) v`` with c = cos a, s = sin a (the third is unchanged)."""
    return c * v0 - s * v1, s * v0 + c * v1


def _attitude(alpha, beta, gamma, c, s) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Euler angles (alpha, beta, gamma) of ``Rz(a) R(alpha, beta, gamma)`` (c = cos a, s = sin a) as
    :func:`euler_from_matrix` computes them, and ``(k, 3)`` the third row of that matrix (which the
    rotation about z leaves unchanged)."""
    ca, sa, cb, sb, cg, sg = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
    r00, r10 = _rotate_z(c, s, ca * cb, sa * cb)
    row2 = np.empty((*alpha.shape, 3))
    row2[:, 0], row2[:, 1], row2[:, 2] = -sb, cb * sg, cb * cg
    return (np.arctan2(r10, r00), -np.arcsin(np.clip(row2[:, 0], -1.0, 1.0)), np.arctan2(row2[:, 1], row2[:, 2]), row2)


def _body_rates(beta, gamma, rates) -> np.ndarray:
    """(k, 3) ``E(beta, gamma) @ (gammadot, betadot, alphadot)``."""
    cb, sb, cg, sg = np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
    gd, bd, ad = rates[:, 0], rates[:, 1], rates[:, 2]
    w = np.empty(rates.shape)
    w[:, 0], w[:, 1], w[:, 2] = gd - sb * ad, cg * bd + sg * cb * ad, -sg * bd + cg * cb * ad
    return w


def _euler_rates(beta, gamma, w) -> np.ndarray:
    """(k, 3) ``(gammadot, betadot, alphadot) = E(beta, gamma)^-1 w`` in closed form (det E = cos beta)."""
    cb, sb, cg, sg = np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
    out = np.empty(w.shape)
    ad = (sg * w[:, 1] + cg * w[:, 2]) / cb
    out[:, 0], out[:, 1], out[:, 2] = w[:, 0] + sb * ad, cg * w[:, 1] - sg * w[:, 2], ad
    return out


def world_to_C_batch(X: np.ndarray, theta, Omega: float) -> np.ndarray:
    """:func:`world_to_C` of (k, 16) world states at phase ``theta`` (rad; a scalar or one per row)
    and rate ``Omega`` (rad/s)."""
    c, s = np.cos(theta), -np.sin(theta)  # Rz(-theta)
    out = np.empty_like(X)
    x, y = _rotate_z(c, s, X[:, _I["x"]], X[:, _I["y"]])
    vx, vy = _rotate_z(c, s, X[:, _I["xdot"]], X[:, _I["ydot"]])
    out[:, _I["x"]], out[:, _I["y"]], out[:, _I["z"]] = x, y, X[:, _I["z"]]
    out[:, _I["xdot"]], out[:, _I["ydot"]], out[:, _I["zdot"]] = vx + Omega * y, vy - Omega * x, X[:, _I["zdot"]]
    # the pendulum offset (r, -s, 0) and its rate, rotated the same way
    r, ms = _rotate_z(c, s, X[:, _I["r"]], -X[:, _I["s"]])
    rd, msd = _rotate_z(c, s, X[:, _I["rdot"]], -X[:, _I["sdot"]])
    out[:, _I["r"]], out[:, _I["s"]], out[:, _I["rdot"]], out[:, _I["sdot"]] = (
        r,
        -ms,
        rd + Omega * ms,
        -(msd - Omega * r),
    )
    a, b, g, row2 = _attitude(X[:, _I["alpha"]], X[:, _I["beta"]], X[:, _I["gamma"]], c, s)
    out[:, _I["alpha"]], out[:, _I["beta"]], out[:, _I["gamma"]] = a, b, g
    omega_B = _body_rates(X[:, _I["beta"]], X[:, _I["gamma"]], X[:, _RATES])
    out[:, _RATES] = _euler_rates(b, g, omega_B - Omega * row2)  # R_CB' e_z = third row of R_CB
    return out


_W2C = tuple(
    _I[n]
    for n in (
        "x",
        "y",
        "z",
        "xdot",
        "ydot",
        "zdot",
        "r",
        "s",
        "rdot",
        "sdot",
        "alpha",
        "beta",
        "gamma",
        "alphadot",
        "betadot",
        "gammadot",
    )
)
_W2C_IDX = np.array(_W2C)


def world_to_C_point(x: np.ndarray, theta: float, Omega: float) -> np.ndarray:
    """:func:`world_to_C` of one (16,) world state, in scalar ``math`` (the formulas of
    :func:`world_to_C_batch`): ~8 us instead of ~75 us, the controller's per-step frame map (it was
    40 % of the adaptive MPC's step). Equal to :func:`world_to_C` to ~1e-15 (tests/test_design_grid.py)."""
    (px, py, pz, vx, vy, vz, r, s, rd, sd, al, be, ga, ad, bd, gd) = (float(x[i]) for i in _W2C)
    c, sn = math.cos(theta), -math.sin(theta)  # Rz(-theta)
    u, v = c * px - sn * py, sn * px + c * py
    du, dv = c * vx - sn * vy, sn * vx + c * vy
    rc, msc = c * r + sn * s, sn * r - c * s  # (r, -s) rotated
    rdc, msdc = c * rd + sn * sd, sn * rd - c * sd
    ca, sa, cb, sb, cg, sg = math.cos(al), math.sin(al), math.cos(be), math.sin(be), math.cos(ga), math.sin(ga)
    r00, r10 = c * ca * cb - sn * sa * cb, sn * ca * cb + c * sa * cb
    row0, row1, row2 = -sb, cb * sg, cb * cg  # third row of R_WB (unchanged by the rotation about z)
    a2, b2, g2 = math.atan2(r10, r00), -math.asin(min(1.0, max(-1.0, row0))), math.atan2(row1, row2)
    w0, w1, w2 = gd - sb * ad, cg * bd + sg * cb * ad, -sg * bd + cg * cb * ad  # body rates
    w0, w1, w2 = w0 - Omega * row0, w1 - Omega * row1, w2 - Omega * row2  # relative to frame C
    cb2, sb2, cg2, sg2 = math.cos(b2), math.sin(b2), math.cos(g2), math.sin(g2)
    ad2 = (sg2 * w1 + cg2 * w2) / cb2
    out = np.empty(STATES.size)
    out[_W2C_IDX] = (
        u,
        v,
        pz,
        du + Omega * v,
        dv - Omega * u,
        vz,
        rc,
        -msc,
        rdc + Omega * msc,
        -(msdc - Omega * rc),
        a2,
        b2,
        g2,
        ad2,
        cg2 * w1 - sg2 * w2,
        w0 + sb2 * ad2,
    )
    return out


def C_to_world_batch(XC: np.ndarray, theta, Omega: float) -> np.ndarray:
    """:func:`C_to_world` of (k, 16) C-frame states (``theta`` a scalar or one per row)."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty_like(XC)
    u, v = XC[:, _I["x"]], XC[:, _I["y"]]
    out[:, _I["x"]], out[:, _I["y"]] = _rotate_z(c, s, u, v)
    out[:, _I["xdot"]], out[:, _I["ydot"]] = _rotate_z(
        c, s, XC[:, _I["xdot"]] - Omega * v, XC[:, _I["ydot"]] + Omega * u
    )
    out[:, _I["z"]], out[:, _I["zdot"]] = XC[:, _I["z"]], XC[:, _I["zdot"]]
    r, ms = XC[:, _I["r"]], -XC[:, _I["s"]]
    dw0, dw1 = _rotate_z(c, s, r, ms)
    dwd0, dwd1 = _rotate_z(c, s, XC[:, _I["rdot"]] - Omega * ms, -XC[:, _I["sdot"]] + Omega * r)
    out[:, _I["r"]], out[:, _I["s"]], out[:, _I["rdot"]], out[:, _I["sdot"]] = dw0, -dw1, dwd0, -dwd1
    beta_c, gamma_c = XC[:, _I["beta"]], XC[:, _I["gamma"]]
    a, b, g, row2 = _attitude(XC[:, _I["alpha"]], beta_c, gamma_c, c, s)
    out[:, _I["alpha"]], out[:, _I["beta"]], out[:, _I["gamma"]] = a, b, g
    omega_B = _body_rates(beta_c, gamma_c, XC[:, _RATES]) + Omega * row2
    out[:, _RATES] = _euler_rates(b, g, omega_B)
    return out


def world_derivative_batch(params: QuadParams, X: np.ndarray, thrust_N: np.ndarray) -> np.ndarray:
    """:func:`quadpend.controllers.models.nonlinear.derivative` (no external wrench) of (k, 16) world
    states under (k, 4) absolute rotor thrusts (N)."""
    g, L = params.g_mps2, params.pendulum_length_m
    M, mp = params.vehicle_mass_kg, params.pendulum_mass_kg
    I = np.asarray(params.vehicle_inertia_kgm2, float)
    l, kap = params.arm_length_m, params.yaw_coefficient_m
    beta, gamma = X[:, _I["beta"]], X[:, _I["gamma"]]
    rates = X[:, _RATES]
    alpha = X[:, _I["alpha"]]
    ca, sa = np.cos(alpha), np.sin(alpha)
    cb, sb, cg, sg = np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
    w = _body_rates(beta, gamma, rates)
    t1, t2, t3, t4 = thrust_N.T
    total = t1 + t2 + t3 + t4
    F_W = np.empty((len(X), 3))  # the third column of R_WB times the total thrust
    F_W[:, 0], F_W[:, 1], F_W[:, 2] = (
        (ca * sb * cg + sa * sg) * total,
        (sa * sb * cg - ca * sg) * total,
        cb * cg * total,
    )
    Iw = I * w
    # (tau_B - omega x I omega) / I
    dw = np.empty_like(w)
    dw[:, 0] = (l * (t4 - t3) - (w[:, 1] * Iw[:, 2] - w[:, 2] * Iw[:, 1])) / I[0]
    dw[:, 1] = (l * (t2 - t1) - (w[:, 2] * Iw[:, 0] - w[:, 0] * Iw[:, 2])) / I[1]
    dw[:, 2] = (kap * (-t1 - t2 + t3 + t4) - (w[:, 0] * Iw[:, 1] - w[:, 1] * Iw[:, 0])) / I[2]
    gd, bd, ad = rates[:, 0], rates[:, 1], rates[:, 2]
    dw[:, 0] -= -cb * bd * ad  # minus E_dot @ rates
    dw[:, 1] -= -sg * gd * bd + (cg * cb * gd - sg * sb * bd) * ad
    dw[:, 2] -= -cg * gd * bd + (-sg * cb * gd - cg * sb * bd) * ad
    rates_dot = _euler_rates(beta, gamma, dw)

    r, dy, rd, dyd = X[:, _I["r"]], -X[:, _I["s"]], X[:, _I["rdot"]], -X[:, _I["sdot"]]
    zeta2 = L * L - r * r - dy * dy
    zeta = np.sqrt(zeta2)
    zd = -(r * rd + dy * dyd) / zeta
    v2 = rd * rd + dyd * dyd + zd * zd
    lam = ((r * F_W[:, 0] + dy * F_W[:, 1] + zeta * F_W[:, 2]) / M - v2) / (L * L * (1.0 + mp / M))
    a_W = np.empty_like(F_W)
    a_W[:, 0], a_W[:, 1] = (F_W[:, 0] - mp * lam * r) / M, (F_W[:, 1] - mp * lam * dy) / M
    a_W[:, 2] = (F_W[:, 2] - mp * lam * zeta) / M - g
    # Hehn's 2x2 system (nonlinear_model.pendulum_accelerations), solved by Cramer's rule
    m00, m01, m11 = 1.0 + r * r / zeta2, r * dy / zeta2, 1.0 + dy * dy / zeta2
    c = (a_W[:, 2] + g) / zeta - v2 / zeta2
    b0, b1 = -a_W[:, 0] + r * c, -a_W[:, 1] + dy * c
    det = m00 * m11 - m01 * m01
    rdd, dydd = (m11 * b0 - m01 * b1) / det, (m00 * b1 - m01 * b0) / det

    xd = np.empty_like(X)
    for pos, vel in _KIN:
        xd[:, pos] = X[:, vel]
    xd[:, _I["rdot"]], xd[:, _I["sdot"]] = rdd, -dydd
    xd[:, _VEL] = a_W
    xd[:, _RATES] = rates_dot
    return xd


def derivative_C_batch(
    params: QuadParams, XC: np.ndarray, thrust_N: np.ndarray, Omega: float, h: float = 1e-5
) -> np.ndarray:
    """:func:`derivative_C` of (k, 16) C-frame states under (k, 4) absolute rotor thrusts (N)."""
    XW = C_to_world_batch(XC, 0.0, Omega)
    F = world_derivative_batch(params, XW, thrust_N)
    k = len(XC)
    theta = np.repeat([Omega * h, -Omega * h], k)
    C = world_to_C_batch(np.vstack([XW + h * F, XW - h * F]), theta, Omega)  # both sides in one pass
    return (C[:k] - C[k:]) / (2 * h)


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


def nominal(
    params: QuadParams,
    R: float,
    Omega: float,
    altitude_m: float = 0.0,
    max_pendulum_angle_deg: float = 50.0,
    method: str = "newton",
) -> Nominal:
    """The exact equilibrium of the circle (R, Omega); raises :class:`CircleError` when none exists
    within the pendulum angle limit or the thrust limits.

    ``method``: ``"newton"`` (Newton's method, each iteration one :func:`derivative_C_batch` call for
    the residual and its central-difference Jacobian, 3-4 iterations, ~1 ms; it falls back to
    ``"hybr"`` when it does not converge) or ``"hybr"`` (scipy's root from the same start, one scalar
    :func:`derivative_C` per evaluation, ~10-15 ms: the scenario build's schedule check, 32 nominals
    for Fig 14, took 0.36 s with it). The two roots agree to ~1e-13 (tests/test_adaptive.py: <= 1e-12)."""
    return _nominal(params, R, Omega, altitude_m, max_pendulum_angle_deg, method)[0]


def _nominal(
    params: QuadParams, R: float, Omega: float, altitude_m: float, max_pendulum_angle_deg: float, method: str
) -> tuple[Nominal, tuple[np.ndarray, np.ndarray] | None]:
    """:func:`nominal`, and (A, B) at it when Newton's method found it (else None)."""
    g, L = params.g_mps2, params.pendulum_length_m
    if R < 0:
        raise CircleError(f"radius must be >= 0, got {R} m")
    p0 = pendulum_offset_exact(R, Omega, L, g)
    angle = math.degrees(math.asin(min(1.0, abs(p0) / L)))
    if angle > max_pendulum_angle_deg:
        raise CircleError(
            f"no equilibrium within the pendulum limit: at R = {R} m, Omega = {Omega} rad/s the "
            f"pendulum would lean {angle:.0f} deg (> {max_pendulum_angle_deg:g})"
        )
    mu0 = math.atan(-(Omega**2) * R / g)
    a0 = math.hypot(g, Omega**2 * R)
    x = np.zeros(STATES.size)
    x[_I["x"]], x[_I["z"]], x[_I["r"]], x[_I["beta"]] = R, altitude_m, p0, mu0
    T = np.full(INPUTS.size, params.total_mass_kg * a0 / INPUTS.size)
    # unknowns: r, s, beta, gamma, and the four thrusts; equations: the 8 accelerations in C
    free = STATES.indices(["r", "s", "beta", "gamma"])
    acc = STATES.indices(["rdot", "sdot", "xdot", "ydot", "zdot", "betadot", "gammadot", "alphadot"])

    def unpack(z):
        xc = x.copy()
        xc[free] = z[: len(free)]
        return xc, z[len(free) :]

    def res(z):
        xc, th = unpack(z)
        return derivative_C(params, xc, th, Omega)[acc]

    z0 = np.r_[p0, 0.0, mu0, 0.0, T]
    found = _newton_equilibrium(params, x, free, acc, z0, Omega) if method == "newton" else None
    AB = None
    if found is not None:
        z, r, *AB = found
        xc, th = unpack(z)
    else:
        if method not in ("hybr", "newton"):
            raise ValueError(f"method must be 'hybr' or 'newton', got {method!r}")
        sol = scipy.optimize.root(res, z0, method="hybr", tol=1e-14)
        xc, th = unpack(sol.x)
        r = float(np.max(np.abs(derivative_C(params, xc, th, Omega))))
        if not sol.success and r > 1e-8:
            raise CircleError(f"no equilibrium found for R = {R} m, Omega = {Omega} rad/s ({sol.message})")
    if np.any(th < params.thrust_min_N) or np.any(th > params.thrust_max_N):
        raise CircleError(
            f"the circle R = {R} m, Omega = {Omega} rad/s needs rotor thrusts "
            f"{np.round(th, 4).tolist()} N, outside the limits [{params.thrust_min_N:.4g}, "
            f"{params.thrust_max_N:.4g}] N"
        )
    return Nominal(R, Omega, xc, th, p0, mu0, a0, r), (tuple(AB) if AB else None)


def _difference_points(x: np.ndarray, u: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """The 2 (n + m) points of the central differences of :func:`linearize_C`: (X (2(n+m), n), U (2(n+m), m))."""
    n, m = x.size, u.size
    X, U = np.tile(x, (2 * (n + m), 1)), np.tile(u, (2 * (n + m), 1))
    X[:n] += eps * np.eye(n)
    X[n : 2 * n] -= eps * np.eye(n)
    U[2 * n : 2 * n + m] += eps * np.eye(m)
    U[2 * n + m :] -= eps * np.eye(m)
    return X, U


def _jacobians_from(F: np.ndarray, n: int, m: int, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """(A (p, n), B (p, m)) from the values ``F`` (2(n+m), p) at the points of :func:`_difference_points`."""
    return (F[:n] - F[n : 2 * n]).T / (2 * eps), (F[2 * n : 2 * n + m] - F[2 * n + m :]).T / (2 * eps)


def _newton_equilibrium(
    params: QuadParams,
    x: np.ndarray,
    free: list[int],
    acc: list[int],
    z0: np.ndarray,
    Omega: float,
    eps: float = 1e-4,
    max_iter: int = 12,
):
    """(z, max |derivative_C|, A, B) at the root of the accelerations ``acc`` over the unknowns ``z`` =
    (the states ``free``, the 4 thrusts), by Newton's method; None when it does not converge.

    Each iteration evaluates, in one :func:`derivative_C_batch` call, the residual and the 40 points
    of :func:`linearize_C`'s central differences (step ``eps``), whose ``acc`` rows and ``free``/thrust
    columns are Newton's Jacobian; at the accepted iterate they are the linearisation (A (16, 16),
    B (16, 4)), so the design needs no further evaluation. Returns the iterate whose Newton step is
    <= 1e-12 (3-4 iterations; its residual is the round-off floor of the nested differences, 1e-11
    to 2e-9, as for ``hybr``) if its whole 16-state derivative is <= 1e-8 (``hybr``'s acceptance)."""
    nf, n, m = len(free), STATES.size, INPUTS.size
    z = np.array(z0, float)
    xk = np.array(x, float)
    for _ in range(max_iter):
        xk[free] = z[:nf]
        X, U = _difference_points(xk, z[nf:], eps)
        F = derivative_C_batch(params, np.vstack([xk, X]), np.vstack([z[nf:], U]), Omega)
        if not np.all(np.isfinite(F)):
            return None
        A, B = _jacobians_from(F[1:], n, m, eps)
        J = np.hstack([A[acc][:, free], B[acc]])
        try:
            dz = np.linalg.solve(J, -F[0, acc])
        except np.linalg.LinAlgError:
            return None
        if np.max(np.abs(dz)) <= 1e-12:
            r = float(np.max(np.abs(F[0])))
            return (z, r, A, B) if r <= 1e-8 else None
        z = z + dz
    return None


def linearize_C(
    params: QuadParams, nom: Nominal, eps: float = 1e-4, batched: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A (16,16), B (16,4)) of the C-frame deviation dynamics about the nominal,
    inputs = rotor thrust deviations (N): central differences of :func:`derivative_C` with step
    ``eps`` in every state and thrust. ``batched``: all 40 points in one :func:`derivative_C_batch`
    call (~0.2 ms); False: one :func:`derivative_C` call per point (~10 ms; the two agree to ~1e-7,
    the round-off of the nested differences)."""
    if not batched:
        return jacobians(lambda x, u: derivative_C(params, x, u, nom.Omega), nom.x, nom.thrust_N, eps, eps)
    X, U = _difference_points(nom.x, np.asarray(nom.thrust_N, float), eps)
    return _jacobians_from(derivative_C_batch(params, X, U, nom.Omega), STATES.size, INPUTS.size, eps)


def nominal_and_linearization(
    params: QuadParams, R: float, Omega: float, altitude_m: float = 0.0, max_pendulum_angle_deg: float = 50.0
) -> tuple[Nominal, np.ndarray, np.ndarray]:
    """(:func:`nominal` by ``method="newton"``, then A, B of :func:`linearize_C` about it) in ~3-4
    batched evaluations: the last Newton iteration already holds the linearisation's points."""
    nom, AB = _nominal(params, R, Omega, altitude_m, max_pendulum_angle_deg, "newton")
    return (nom, *AB) if AB is not None else (nom, *linearize_C(params, nom))
