"""The MuJoCo truth plant: set a 16-state, hold thrusts, apply a wrench, step, read the true state.

Controllers never see this object; the runner reads :meth:`Plant.state` only to feed sensors,
metrics and recordings.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from quadpend.core.layout import INPUTS
from quadpend.core.params import QuadParams
from quadpend.plant.mapping import StateMap
from quadpend.plant.model import XFRC_FORCE, XFRC_TORQUE, compile_model, thrust_actuator_ids


class Plant:
    """One MuJoCo simulation of the quadrotor-pendulum for a parameter set."""

    def __init__(self, params: QuadParams, private_model: bool = False):
        """``private_model``: work on a copy of the (per-process cached) compiled model, so that
        :meth:`set_thrust_gain` may change it without touching other plants."""
        self.params = params
        self.model = copy.copy(compile_model(params)) if private_model else compile_model(params)
        self.data = mujoco.MjData(self.model)
        self.map = StateMap(self.model, params.pendulum_length_m)
        self._act = thrust_actuator_ids(self.model)
        # where set_thrust writes: a slice when the rotors are consecutive actuators (cheaper per period)
        a0 = int(self._act[0])
        self._ctrl_at = (
            slice(a0, a0 + self._act.size) if (self._act == np.arange(a0, a0 + self._act.size)).all() else self._act
        )
        self._gear0 = self.model.actuator_gear[self._act].copy()  # (4, 6) thrust and yaw reaction per N
        self._private = private_model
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
        self.data.ctrl[self._ctrl_at] = thrust_N

    def set_thrust_gain(self, gain: np.ndarray) -> None:
        """Thrust made per newton commanded (4,), rotors 1..4, relative to the plant's own gains (a
        rotor fault); scales the thrust and its yaw reaction. Needs ``private_model``."""
        if not self._private:
            raise RuntimeError("set_thrust_gain needs Plant(..., private_model=True): the compiled model is shared")
        self.model.actuator_gear[self._act] = self._gear0 * np.asarray(gain, float)[:, None]

    @property
    def thrust_gain(self) -> np.ndarray:
        """Thrust made per newton of actuator force (4,), rotors 1..4: the plant's own gains times a
        rotor fault's (:meth:`set_thrust_gain`); a fresh array."""
        return self.model.actuator_gear[self._act, 2].copy()

    def thrust_now_N(self) -> np.ndarray | None:
        """The thrust each rotor makes now (4,) N, rotors 1..4: its motor state times its current gain
        (after :meth:`set_thrust_gain`); None without motor lag, where it is the command times the gain."""
        if not self.model.na:
            return None
        return self.data.act[self.model.actuator_actadr[self._act]] * self.model.actuator_gear[self._act, 2]

    def set_wrench(self, force_W: np.ndarray, torque_W: np.ndarray | None = None) -> None:
        """External force (N) and torque (N*m) on the vehicle, world frame, at its centre of mass; held."""
        self.data.xfrc_applied[self._vehicle, XFRC_FORCE] = force_W
        self.data.xfrc_applied[self._vehicle, XFRC_TORQUE] = 0.0 if torque_W is None else torque_W

    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` physics steps (RK4, ``dt_s`` each)."""
        mujoco.mj_step(self.model, self.data, nstep=n_steps)
