"""MuJoCo (qpos, qvel) <-> the paper's 16-state, by name. See :mod:`quadpend.core.layout` for conventions.

The 16-state does not contain the pendulum's twist about its own rod (it has no effect on the
dynamics of a point mass); :meth:`StateMap.to_mujoco` sets it, and its rate, to zero in the world.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from quadpend.core.layout import STATES
from quadpend.core.rotations import (
    euler_rate_matrix,
    matrix_from_euler,
    matrix_to_quat,
    swing_from_z,
)

_I = {n: STATES.index(n) for n in STATES.names}
_R, _RDOT, _S, _SDOT, _X, _Y, _Z, _XDOT, _YDOT, _ZDOT = STATES.indices(
    ["r", "rdot", "s", "sdot", "x", "y", "z", "xdot", "ydot", "zdot"]
)
_ALPHA, _BETA, _GAMMA, _ALPHADOT, _BETADOT, _GAMMADOT = STATES.indices(
    ["alpha", "beta", "gamma", "alphadot", "betadot", "gammadot"]
)


class StateMap:
    """Maps between MuJoCo's generalised coordinates and the 16-state for one compiled model."""

    def __init__(self, model: mujoco.MjModel, pendulum_length_m: float):
        self.L = float(pendulum_length_m)
        free = model.joint("vehicle_free")
        ball = model.joint("pendulum_ball")
        self.nq, self.nv = model.nq, model.nv
        qf, vf = int(free.qposadr[0]), int(free.dofadr[0])
        qb, vb = int(ball.qposadr[0]), int(ball.dofadr[0])
        # free joint: qpos = position (world, m), quaternion wxyz of R_WB; qvel = linear velocity (world,
        # m/s), angular velocity (body frame, rad/s)
        self.q_pos_W, self.q_quat_WB = slice(qf, qf + 3), slice(qf + 3, qf + 7)
        self.v_lin_W, self.v_ang_B = slice(vf, vf + 3), slice(vf + 3, vf + 6)
        # ball joint: qpos = quaternion of the pendulum in the vehicle frame (R_BP); qvel = its angular
        # velocity (pendulum frame, rad/s)
        self.q_quat_BP, self.v_ang_P = slice(qb, qb + 4), slice(vb, vb + 3)

    # ---- MuJoCo -> 16-state --------------------------------------------------------------
    def to_state(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """16-state from ``qpos`` (nq,) and ``qvel`` (nv,) (free joint: world linear, body angular velocity;
        ball joint: child-frame angular velocity). Plain floats, no small numpy arrays: this runs every
        control step (~4 us); :func:`states_from_mujoco` is the same formula on columns."""
        return np.array(self.state_and_cos_tilt(qpos.tolist(), qvel.tolist())[0])

    def state_and_cos_tilt(self, qpos: list[float], qvel: list[float]) -> tuple[list[float], float]:
        """(the 16 state values in layout order, the cosine of the pendulum's tilt from the world
        vertical) of ``qpos`` (nq,) and ``qvel`` (nv,) as plain float lists: the runner's per-period
        path (one formula with :meth:`to_state` and :meth:`cos_tilt`, bit for bit)."""
        return _state_values(
            _SCALAR,
            qpos[self.q_pos_W],
            qpos[self.q_quat_WB],
            qvel[self.v_lin_W],
            qvel[self.v_ang_B],
            qpos[self.q_quat_BP],
            qvel[self.v_ang_P],
            self.L,
        )

    def cos_tilt(self, qpos: np.ndarray) -> float:
        """Cosine of the pendulum's tilt from the world vertical, ``(R_WB R_BP e_z)_z``, of ``qpos``
        (nq,) (plain floats; :func:`pendulum_cos_tilt` for rows)."""
        return _cos_tilt(_SCALAR, qpos[self.q_quat_WB].tolist(), qpos[self.q_quat_BP].tolist())

    # ---- 16-state -> MuJoCo --------------------------------------------------------------
    def to_mujoco(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) for a 16-state; raises ValueError if the pendulum offset exceeds L."""
        qpos = np.zeros(self.nq)
        qvel = np.zeros(self.nv)
        R_WB = matrix_from_euler(x[_I["alpha"]], x[_I["beta"]], x[_I["gamma"]])
        omega_B = euler_rate_matrix(x[_I["beta"]], x[_I["gamma"]]) @ np.array(
            [x[_I["gammadot"]], x[_I["betadot"]], x[_I["alphadot"]]]
        )
        qpos[self.q_pos_W] = x[_I["x"]], x[_I["y"]], x[_I["z"]]
        qpos[self.q_quat_WB] = matrix_to_quat(R_WB)
        qvel[self.v_lin_W] = x[_I["xdot"]], x[_I["ydot"]], x[_I["zdot"]]
        qvel[self.v_ang_B] = omega_B

        r, s, rd, sd = x[_I["r"]], x[_I["s"]], x[_I["rdot"]], x[_I["sdot"]]
        zeta2 = self.L**2 - r * r - s * s
        if zeta2 <= 0:
            raise ValueError(
                f"pendulum offset sqrt(r^2+s^2) = {math.sqrt(r * r + s * s):.3f} m must be < L = {self.L} m"
            )
        zeta = math.sqrt(zeta2)
        dp = np.array([r, -s, zeta])
        dp_dot = np.array([rd, -sd, -(r * rd + s * sd) / zeta])
        R_WP = swing_from_z(dp / self.L)
        omega_P = np.cross(dp, dp_dot) / self.L**2  # no spin about the rod
        qpos[self.q_quat_BP] = matrix_to_quat(R_WB.T @ R_WP)
        qvel[self.v_ang_P] = R_WP.T @ (omega_P - R_WB @ omega_B)
        return qpos, qvel


class _Ops:
    """The elementary functions :func:`_state_values` uses, for floats or for arrays."""

    def __init__(self, sqrt, asin, atan2, cos, sin, tan, clip1):
        self.sqrt, self.asin, self.atan2, self.cos, self.sin, self.tan, self.clip1 = (
            sqrt,
            asin,
            atan2,
            cos,
            sin,
            tan,
            clip1,
        )


_SCALAR = _Ops(
    math.sqrt,
    math.asin,
    math.atan2,
    math.cos,
    math.sin,
    math.tan,
    lambda a: a if -1.0 <= a <= 1.0 else (1.0 if a > 1.0 else -1.0 if a < -1.0 else a),
)  # NaN stays NaN
_ARRAY = _Ops(np.sqrt, np.arcsin, np.arctan2, np.cos, np.sin, np.tan, lambda a: np.clip(a, -1.0, 1.0))


def _rotation(f: _Ops, q) -> tuple:
    """The rows of the rotation matrix of the quaternion ``q`` (w, x, y, z), normalised first (floats, or
    arrays of samples)."""
    w, x, y, z = q
    n = f.sqrt(w * w + x * x + y * y + z * z)
    if f is _SCALAR and n == 0.0:
        n = math.nan  # no rotation: NaN, as for arrays (not a ZeroDivisionError)
    w, x, y, z = w / n, x / n, y / n, z / n
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def _cos_tilt(f: _Ops, q_WB, q_BP):
    """``(R_WB R_BP e_z)_z``: the cosine of the pendulum's tilt from the world vertical."""
    r2, B = _rotation(f, q_WB)[2], _rotation(f, q_BP)
    return r2[0] * B[0][2] + r2[1] * B[1][2] + r2[2] * B[2][2]  # (the same sum as _state_values' cz)


def _state_values(f: _Ops, p_W, q_WB, v_W, w_B, q_BP, w_P, L: float) -> tuple[list[Any], Any]:
    """(the 16 state values in layout order, the cosine of the pendulum's tilt ``(R_WB R_BP e_z)_z``,
    bit for bit :func:`_cos_tilt`) (floats, or arrays of samples) from the vehicle's position
    ``p_W`` (m) and quaternion ``q_WB`` (w, x, y, z), its world-frame velocity ``v_W`` (m/s) and body
    rates ``w_B`` (rad/s), the pendulum's quaternion in the vehicle frame ``q_BP`` and its rates in its
    own frame ``w_P`` (rad/s), and the pivot-to-centre-of-mass length ``L`` (m). One formula for
    :meth:`StateMap.to_state` (floats) and :func:`states_from_mujoco` (columns)."""
    px, py, pz = p_W
    vx, vy, vz = v_W
    wx, wy, wz = w_B
    ux, uy, uz = w_P
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = _rotation(f, q_WB)  # R_WB
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = _rotation(f, q_BP)  # R_BP
    beta = -f.asin(f.clip1(r20))  # Z-Y-X Euler angles of R_WB
    gamma = f.atan2(r21, r22)
    alpha = f.atan2(r10, r00)
    cg, sg = f.cos(gamma), f.sin(gamma)
    yaw_part = sg * wy + cg * wz  # closed-form inverse of the Euler-rate matrix E
    gdot = wx + f.tan(beta) * yaw_part
    bdot = cg * wy - sg * wz
    adot = yaw_part / f.cos(beta)
    # the pendulum's angular velocity: omega_B + R_BP omega_P (vehicle frame), then world frame
    ax, ay, az = (
        wx + b00 * ux + b01 * uy + b02 * uz,
        wy + b10 * ux + b11 * uy + b12 * uz,
        wz + b20 * ux + b21 * uy + b22 * uz,
    )
    ox, oy, oz = r00 * ax + r01 * ay + r02 * az, r10 * ax + r11 * ay + r12 * az, r20 * ax + r21 * ay + r22 * az
    # the pendulum's centre of mass minus the pivot, world frame: L R_WB R_BP e_z
    dx = L * (r00 * b02 + r01 * b12 + r02 * b22)
    dy = L * (r10 * b02 + r11 * b12 + r12 * b22)
    cz = r20 * b02 + r21 * b12 + r22 * b22
    dz = L * cz
    out = [0.0] * STATES.size
    out[_R], out[_RDOT] = dx, oy * dz - oz * dy  # (omega_P x dp)_x
    out[_S], out[_SDOT] = -dy, -(oz * dx - ox * dz)
    out[_X], out[_Y], out[_Z] = px, py, pz
    out[_XDOT], out[_YDOT], out[_ZDOT] = vx, vy, vz
    out[_ALPHA], out[_BETA], out[_GAMMA] = alpha, beta, gamma
    out[_ALPHADOT], out[_BETADOT], out[_GAMMADOT] = adot, bdot, gdot
    return out, cz


def states_from_mujoco(smap: StateMap, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Vectorised :meth:`StateMap.to_state`: (T, nq), (T, nv) -> (T, 16), the same formula on columns."""
    qp, qv = np.ascontiguousarray(qpos.T), np.ascontiguousarray(qvel.T)  # one contiguous row per coordinate
    vals = _state_values(
        _ARRAY,
        qp[smap.q_pos_W],
        qp[smap.q_quat_WB],
        qv[smap.v_lin_W],
        qv[smap.v_ang_B],
        qp[smap.q_quat_BP],
        qv[smap.v_ang_P],
        smap.L,
    )[0]
    X = np.empty((qpos.shape[0], STATES.size))
    for i, v in enumerate(vals):
        X[:, i] = v
    return X


def pendulum_cos_tilt(smap: StateMap, qpos: np.ndarray) -> np.ndarray:
    """(T,) cosine of the pendulum's tilt from the world vertical, ``(R_WB R_BP e_z)_z``, of (T, nq)
    ``qpos`` rows (the quantity of the fall check)."""
    return cos_tilt_of(qpos, smap.q_quat_WB, smap.q_quat_BP)


def cos_tilt_of(qpos: np.ndarray, q_WB: slice, q_BP: slice) -> np.ndarray:
    """:func:`pendulum_cos_tilt` with the two quaternions' columns given as slices of ``qpos``."""
    q = np.ascontiguousarray(qpos.T)  # one contiguous row per coordinate
    return _cos_tilt(_ARRAY, q[q_WB], q[q_BP])
