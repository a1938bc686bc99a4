"""MuJoCo (qpos, qvel) <-> the paper's 16-state, by name. See :mod:`sim.layout` for conventions.

The 16-state does not contain the pendulum's twist about its own rod (it has no effect on the
dynamics of a point mass); :meth:`StateMap.to_mujoco` sets it, and its rate, to zero in the world.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sim.layout import STATES
from sim.rotations import (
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
        self.q_free = int(free.qposadr[0])
        self.v_free = int(free.dofadr[0])
        self.q_ball = int(ball.qposadr[0])
        self.v_ball = int(ball.dofadr[0])

    # ---- MuJoCo -> 16-state --------------------------------------------------------------
    def to_state(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """16-state from ``qpos`` (nq,) and ``qvel`` (nv,) (free joint: world linear, body angular velocity;
        ball joint: child-frame angular velocity)."""
        qf, vf, qb, vb = self.q_free, self.v_free, self.q_ball, self.v_ball
        R_WB = quat_to_matrix(qpos[qf + 3:qf + 7])
        alpha, beta, gamma = euler_from_matrix(R_WB)
        omega_B = qvel[vf + 3:vf + 6]
        gdot, bdot, adot = np.linalg.solve(euler_rate_matrix(beta, gamma), omega_B)
        R_WP = R_WB @ quat_to_matrix(qpos[qb:qb + 4])
        dp = self.L * R_WP[:, 2]  # pendulum centre of mass minus pivot, world frame
        omega_P = R_WB @ omega_B + R_WP @ qvel[vb:vb + 3]
        dp_dot = np.cross(omega_P, dp)
        x = np.empty(16)
        x[_I["r"]], x[_I["rdot"]] = dp[0], dp_dot[0]
        x[_I["s"]], x[_I["sdot"]] = -dp[1], -dp_dot[1]
        x[_I["x"]], x[_I["y"]], x[_I["z"]] = qpos[qf:qf + 3]
        x[_I["xdot"]], x[_I["ydot"]], x[_I["zdot"]] = qvel[vf:vf + 3]
        x[_I["alpha"]], x[_I["beta"]], x[_I["gamma"]] = alpha, beta, gamma
        x[_I["alphadot"]], x[_I["betadot"]], x[_I["gammadot"]] = adot, bdot, gdot
        return x

    # ---- 16-state -> MuJoCo --------------------------------------------------------------
    def to_mujoco(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) for a 16-state; raises ValueError if the pendulum offset exceeds L."""
        qf, vf, qb, vb = self.q_free, self.v_free, self.q_ball, self.v_ball
        qpos = np.zeros(self.nq)
        qvel = np.zeros(self.nv)
        R_WB = matrix_from_euler(x[_I["alpha"]], x[_I["beta"]], x[_I["gamma"]])
        omega_B = euler_rate_matrix(x[_I["beta"]], x[_I["gamma"]]) @ np.array(
            [x[_I["gammadot"]], x[_I["betadot"]], x[_I["alphadot"]]]
        )
        qpos[qf:qf + 3] = x[_I["x"]], x[_I["y"]], x[_I["z"]]
        qpos[qf + 3:qf + 7] = matrix_to_quat(R_WB)
        qvel[vf:vf + 3] = x[_I["xdot"]], x[_I["ydot"]], x[_I["zdot"]]
        qvel[vf + 3:vf + 6] = omega_B

        r, s, rd, sd = x[_I["r"]], x[_I["s"]], x[_I["rdot"]], x[_I["sdot"]]
        zeta2 = self.L**2 - r * r - s * s
        if zeta2 <= 0:
            raise ValueError(f"pendulum offset sqrt(r^2+s^2) = {math.sqrt(r*r+s*s):.3f} m must be < L = {self.L} m")
        zeta = math.sqrt(zeta2)
        dp = np.array([r, -s, zeta])
        dp_dot = np.array([rd, -sd, -(r * rd + s * sd) / zeta])
        R_WP = swing_from_z(dp / self.L)
        omega_P = np.cross(dp, dp_dot) / self.L**2  # no spin about the rod
        qpos[qb:qb + 4] = matrix_to_quat(R_WB.T @ R_WP)
        qvel[vb:vb + 3] = R_WP.T @ (omega_P - R_WB @ omega_B)
        return qpos, qvel

    def pendulum_offset_W(self, x: np.ndarray) -> np.ndarray:
        """Pendulum centre of mass minus pivot in the world frame, m, from a 16-state."""
        r, s = x[_I["r"]], x[_I["s"]]
        return np.array([r, -s, math.sqrt(max(self.L**2 - r * r - s * s, 0.0))])
