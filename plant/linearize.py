"""Numerical linearisation of the MuJoCo plant itself, by finite differences.

``mjd_transitionFD`` rejects the RK4 integrator, so the continuous-time derivative of the 16-state
is taken as a central directional difference of the state map along (qvel, qacc), and Jacobians as
central differences of that; the discrete model is differenced from ZOH rollouts.
"""

from __future__ import annotations

import mujoco
import numpy as np

from quadpend.core.layout import INPUTS, STATES
from quadpend.core.numerics import jacobians
from quadpend.core.params import QuadParams
from quadpend.plant.plant import Plant


class MujocoDerivative:
    """Evaluates the plant's 16-state derivative and rollouts for one parameter set."""

    def __init__(self, params: QuadParams):
        self.params = params
        self.plant = Plant(params)  # its own MjData: setting states here never touches a running plant
        self.model, self.data, self.map = self.plant.model, self.plant.data, self.plant.map

    def _set(self, x: np.ndarray, thrust_N: np.ndarray, force_W: np.ndarray | None) -> None:
        self.plant.reset(x, thrust_N)  # motors in steady state at thrust_N, no wrench
        if force_W is not None:
            self.plant.set_wrench(force_W)

    def derivative(
        self, x: np.ndarray, thrust_N: np.ndarray, force_W: np.ndarray | None = None, h: float = 1e-6
    ) -> np.ndarray:
        """d/dt of the 16-state at ``x`` with absolute thrusts ``thrust_N`` (4,) N."""
        m, d = self.model, self.data
        self._set(x, thrust_N, force_W)
        mujoco.mj_forward(m, d)
        qpos, qvel, qacc = d.qpos.copy(), d.qvel.copy(), d.qacc.copy()
        qp, qm = qpos.copy(), qpos.copy()
        mujoco.mj_integratePos(m, qp, qvel, h)
        mujoco.mj_integratePos(m, qm, qvel, -h)
        return (self.map.to_state(qp, qvel + h * qacc) - self.map.to_state(qm, qvel - h * qacc)) / (2 * h)

    def rollout(self, x: np.ndarray, thrust_N: np.ndarray, n_steps: int) -> np.ndarray:
        """16-state after ``n_steps`` physics steps with thrusts held."""
        self._set(x, thrust_N, None)
        mujoco.mj_step(self.model, self.data, nstep=n_steps)
        return self.map.to_state(self.data.qpos, self.data.qvel)


def linearize_continuous(
    params: QuadParams, x0: np.ndarray | None = None, u0_dev_N: np.ndarray | None = None, eps: float = 1e-5
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the MuJoCo plant in continuous time about ``x0`` and hover + ``u0_dev_N``."""
    md = MujocoDerivative(params)
    x0 = np.zeros(STATES.size) if x0 is None else np.asarray(x0, float)
    u0 = params.hover_thrust_N + (np.zeros(INPUTS.size) if u0_dev_N is None else np.asarray(u0_dev_N, float))
    return jacobians(md.derivative, x0, u0, eps, eps)


def linearize_discrete(params: QuadParams, dt_s: float, eps: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the MuJoCo plant over one ZOH interval ``dt_s`` about hover."""
    n_steps = round(dt_s / params.timestep_s)
    if abs(n_steps * params.timestep_s - dt_s) > 1e-9:
        raise ValueError(f"dt_s = {dt_s} is not a multiple of the physics step {params.timestep_s}")
    md = MujocoDerivative(params)
    u0 = np.full(INPUTS.size, params.hover_thrust_N)
    return jacobians(lambda x, u: md.rollout(x, u, n_steps), np.zeros(STATES.size), u0, eps, eps)
