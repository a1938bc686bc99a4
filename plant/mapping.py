"""MuJoCo (qpos, qvel) <-> the paper's 16-state, by name. See :mod:`quadpend.core.layout` for conventions.

The 16-state does not contain the pendulum's twist about its own rod (it has no effect on the
dynamics of a point mass); :meth:`StateMap.to_mujoco` sets it, and its rate, to zero in the world.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from quadpend.core.layout import STATES
from quadpend.core.rotations import (
    euler_from_matrix,
    euler_rate_matrix,
    matrix_from_euler,
    matrix_to_quat,
    quat_to_matrix,
    swing_from_z,
)

_I = {n: STATES.index(n) for n in STATES.names}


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
        ball joint: child-frame angular velocity). Scalar code: this runs every control step."""
        R_WB = quat_to_matrix(qpos[self.q_quat_WB])
        alpha, beta, gamma = euler_from_matrix(R_WB)
        wx, wy, wz = qvel[self.v_ang_B]
        cg, sg = math.cos(gamma), math.sin(gamma)
        yaw_part = sg * wy + cg * wz  # closed-form inverse of the Euler-rate matrix E
        gdot = wx + math.tan(beta) * yaw_part
        bdot = cg * wy - sg * wz
        adot = yaw_part / math.cos(beta)
        R_WP = R_WB @ quat_to_matrix(qpos[self.q_quat_BP])
        dp = self.L * R_WP[:, 2]  # pendulum centre of mass minus pivot, world frame
        ox, oy, oz = R_WB @ qvel[self.v_ang_B] + R_WP @ qvel[self.v_ang_P]
        px, py, pz = dp
        x = np.empty(STATES.size)
        x[_I["r"]], x[_I["rdot"]] = px, oy * pz - oz * py  # (omega_P x dp)_x
        x[_I["s"]], x[_I["sdot"]] = -py, -(oz * px - ox * pz)
        x[_I["x"]], x[_I["y"]], x[_I["z"]] = qpos[self.q_pos_W]
        x[_I["xdot"]], x[_I["ydot"]], x[_I["zdot"]] = qvel[self.v_lin_W]
        x[_I["alpha"]], x[_I["beta"]], x[_I["gamma"]] = alpha, beta, gamma
        x[_I["alphadot"]], x[_I["betadot"]], x[_I["gammadot"]] = adot, bdot, gdot
        return x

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
            raise ValueError(f"pendulum offset sqrt(r^2+s^2) = {math.sqrt(r*r+s*s):.3f} m must be < L = {self.L} m")
        zeta = math.sqrt(zeta2)
        dp = np.array([r, -s, zeta])
        dp_dot = np.array([rd, -sd, -(r * rd + s * sd) / zeta])
        R_WP = swing_from_z(dp / self.L)
        omega_P = np.cross(dp, dp_dot) / self.L**2  # no spin about the rod
        qpos[self.q_quat_BP] = matrix_to_quat(R_WB.T @ R_WP)
        qvel[self.v_ang_P] = R_WP.T @ (omega_P - R_WB @ omega_B)
        return qpos, qvel


def _quat_to_matrix_batch(q: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotation matrices of (T, 4) quaternions (w, x, y, z)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.empty((q.shape[0], 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - w * z)
    R[:, 0, 2] = 2 * (x * z + w * y)
    R[:, 1, 0] = 2 * (x * y + w * z)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - w * x)
    R[:, 2, 0] = 2 * (x * z - w * y)
    R[:, 2, 1] = 2 * (y * z + w * x)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def states_from_mujoco(smap: StateMap, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Vectorised :meth:`StateMap.to_state`: (T, nq), (T, nv) -> (T, 16)."""
    R_WB = _quat_to_matrix_batch(qpos[:, smap.q_quat_WB])
    beta = -np.arcsin(np.clip(R_WB[:, 2, 0], -1.0, 1.0))
    gamma = np.arctan2(R_WB[:, 2, 1], R_WB[:, 2, 2])
    alpha = np.arctan2(R_WB[:, 1, 0], R_WB[:, 0, 0])
    w = qvel[:, smap.v_ang_B]
    cg, sg, cb, tb = np.cos(gamma), np.sin(gamma), np.cos(beta), np.tan(beta)
    yaw_part = sg * w[:, 1] + cg * w[:, 2]
    gdot = w[:, 0] + tb * yaw_part  # closed-form inverse of the Euler-rate matrix E
    bdot = cg * w[:, 1] - sg * w[:, 2]
    adot = yaw_part / cb
    R_WP = R_WB @ _quat_to_matrix_batch(qpos[:, smap.q_quat_BP])
    dp = smap.L * R_WP[:, :, 2]
    omega_P = np.einsum("tij,tj->ti", R_WB, w) + np.einsum("tij,tj->ti", R_WP, qvel[:, smap.v_ang_P])
    dp_dot = np.cross(omega_P, dp)
    X = np.empty((qpos.shape[0], STATES.size))
    X[:, _I["r"]], X[:, _I["rdot"]] = dp[:, 0], dp_dot[:, 0]
    X[:, _I["s"]], X[:, _I["sdot"]] = -dp[:, 1], -dp_dot[:, 1]
    X[:, _I["x"]], X[:, _I["y"]], X[:, _I["z"]] = qpos[:, smap.q_pos_W].T
    X[:, _I["xdot"]], X[:, _I["ydot"]], X[:, _I["zdot"]] = qvel[:, smap.v_lin_W].T
    X[:, _I["alpha"]], X[:, _I["beta"]], X[:, _I["gamma"]] = alpha, beta, gamma
    X[:, _I["alphadot"]], X[:, _I["betadot"]], X[:, _I["gammadot"]] = adot, bdot, gdot
    return X
