"""Rotation helpers (plain numpy). Quaternions are MuJoCo's (w, x, y, z) order.

Euler angles are the Z-Y-X sequence of the paper: ``R_WB = Rz(alpha) Ry(beta) Rx(gamma)`` with
yaw alpha, pitch beta, roll gamma, in rad. Body rates ``omega_B = E(beta, gamma) @ (gammadot,
betadot, alphadot)``.
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a):
    """Angle(s) in rad wrapped to (-pi, pi]: a float for a scalar (the controllers' per-step path,
    plain ``math``), else an array."""
    if type(a) is float or np.ndim(a) == 0:
        w = math.remainder(float(a), 2.0 * math.pi)
        return math.pi if w == -math.pi else w
    w = np.remainder(np.asarray(a, dtype=float), 2 * np.pi)  # [0, 2 pi]; 2 pi itself by rounding
    return np.where(w > np.pi, w - 2 * np.pi, w)  # exact (Sterbenz), so never below -pi


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def matrix_from_euler(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """``R_WB = Rz(alpha) Ry(beta) Rx(gamma)`` (yaw, pitch, roll in rad)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    cg, sg = math.cos(gamma), math.sin(gamma)
    return np.array(
        [
            [ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg],
            [sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg],
            [-sb, cb * sg, cb * cg],
        ]
    )


def euler_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """(alpha, beta, gamma) of ``R_WB``; pitch in [-pi/2, pi/2]."""
    beta = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    gamma = math.atan2(R[2, 1], R[2, 2])
    alpha = math.atan2(R[1, 0], R[0, 0])
    return alpha, beta, gamma


def euler_rate_matrix(beta: float, gamma: float) -> np.ndarray:
    """E with ``omega_B = E @ (gammadot, betadot, alphadot)`` (the body-rate relation)."""
    cb, sb = math.cos(beta), math.sin(beta)
    cg, sg = math.cos(gamma), math.sin(gamma)
    return np.array([[1.0, 0.0, -sb], [0.0, cg, sg * cb], [0.0, -sg, cg * cb]])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    t = np.trace(R)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def swing_from_z(a: np.ndarray) -> np.ndarray:
    """The rotation with no twist that takes world +z onto the unit vector ``a``."""
    a = a / np.linalg.norm(a)
    k = np.array([-a[1], a[0], 0.0])  # e_z x a
    sin_t = float(np.linalg.norm(k))
    cos_t = float(a[2])
    if sin_t < 1e-300:
        return np.eye(3) if cos_t > 0 else rot_x(math.pi)
    k /= sin_t
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + sin_t * K + (1.0 - cos_t) * (K @ K)
