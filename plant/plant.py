"""The MuJoCo truth plant: set a 16-state, hold thrusts, apply a wrench, step, read the true state.

Controllers never see this object; the runner reads :meth:`Plant.state` only to feed sensors,
metrics and recordings.
"""

from __future__ import annotations

import mujoco
import numpy as np

from quadpend.plant.mapping import StateMap
from quadpend.plant.model import XFRC_FORCE, XFRC_TORQUE, compile_model, thrust_actuator_ids
from quadpend.core.layout import INPUTS
from quadpend.core.params import QuadParams


class Plant:
    """One MuJoCo simulation of the quadrotor-pendulum for a parameter set."""

    def __init__(self, params: QuadParams):
        self.params = params
        self.model = compile_model(params)
        self.data = mujoco.MjData(self.model)
        self.map = StateMap(self.model, params.pendulum_length_m)
        self._act = thrust_actuator_ids(self.model)
        self._vehicle = self.model.body("vehicle").id
        self.dt_s = float(self.model.opt.timestep)

    # ---- state ---------------------------------------------------------------------------
    def reset(self, x0: np.ndarray, thrust_N: np.ndarray | None = None) -> None:
        """Start at 16-state ``x0`` holding ``thrust_N`` (4,) N per rotor (default hover; the motor
        states start there too) and no wrench."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = self.map.to_mujoco(np.asarray(x0, float))
        thrust = np.full(INPUTS.size, self.params.hover_thrust_N) if thrust_N is None else np.asarray(thrust_N, float)
        d.ctrl[self._act] = thrust
        if m.na:
            d.act[:] = thrust  # else the motors start from zero thrust
        mujoco.mj_forward(m, d)

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def state(self) -> np.ndarray:
        """True 16-state (a fresh array)."""
        return self.map.to_state(self.data.qpos, self.data.qvel)

    # ---- inputs --------------------------------------------------------------------------
    def set_thrust(self, thrust_N: np.ndarray) -> None:
        """Absolute rotor thrusts (4,) N, rotors 1..4; held until changed (MuJoCo clamps to ctrlrange)."""
        self.data.ctrl[self._act] = thrust_N

    def set_wrench(self, force_W: np.ndarray, torque_W: np.ndarray | None = None) -> None:
        """External force (N) and torque (N*m) on the vehicle, world frame, at its centre of mass; held."""
        self.data.xfrc_applied[self._vehicle, XFRC_FORCE] = force_W
        self.data.xfrc_applied[self._vehicle, XFRC_TORQUE] = 0.0 if torque_W is None else torque_W

    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` physics steps (RK4, ``dt_s`` each)."""
        mujoco.mj_step(self.model, self.data, nstep=n_steps)
