"""The in-memory result of one run: arrays by name. Metrics and recordings are computed from it
alone, so a run can be re-scored without re-running it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadpend.core.interface import Diagnostic, Event
from quadpend.core.layout import INPUTS, STATES


@dataclass
class Trajectory:
    """One closed-loop run.

    Physics-rate arrays (``T`` samples, one per physics step, index 0 is the initial state at t = 0;
    independent of the recording rate, so metrics are too — a recording keeps every
    ``steps_per_record``-th sample):
        t_s (T,) s; x_true (T, 16) true 16-state; qpos (T, nq), qvel (T, nv) MuJoCo coordinates;
        force_W, torque_W (T, 3): disturbance wrench applied over the physics step from each sample to
        the next, N / N*m;
        thrust_N (T, 4): the thrust each rotor *makes* over the physics step from each sample to the next,
        what MuJoCo applies: its actuator force (after the motor lag and the rotor's range) times the
        rotor's gain (its own and a fault's), N; the last sample, which no step follows, repeats the
        one before. ``thrust_N - hover_thrust_N`` is the deviation made, beside ``u_applied_N``.
    Control-rate arrays (``K`` steps):
        tc_s (K,) s; y (K, ny) measurements with names ``meas_names``, ``valid`` (K, ny);
        x_ref (K, 16) reference; x_hat (K, 16) the controller's state estimate (NaN if it reports none);
        u_cmd_N (K, 4) command (deviation); u_applied_N (K, 4) deviation actually applied after latency
        and clipping; thrust_cmd_N (K, 4) absolute thrust the rotors are driven to at the start of each
        period (the commanded thrust after the rotor faults active then: what a stuck rotor holds, a
        weak one's share; a fault that starts or ends inside a period shows from the next one; with
        motor lag the thrust made lags it), N; compute_s (K,) controller wall time;
        info: per-step diagnostics reported by the controller, name -> (K,) or (K, m);
        diagnostics: what the controller declared about them (unit, kind, names), name -> Diagnostic.
    """

    name: str
    ctrl_dt_s: float
    steps_per_record: int
    pendulum_length_m: float
    u_lower_N: np.ndarray
    u_upper_N: np.ndarray
    t_s: np.ndarray
    x_true: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    force_W: np.ndarray
    torque_W: np.ndarray
    tc_s: np.ndarray
    meas_names: tuple[str, ...]
    y: np.ndarray
    valid: np.ndarray
    x_ref: np.ndarray
    x_hat: np.ndarray
    u_cmd_N: np.ndarray
    u_applied_N: np.ndarray
    thrust_cmd_N: np.ndarray
    thrust_N: np.ndarray
    compute_s: np.ndarray
    info: dict[str, np.ndarray] = field(default_factory=dict)
    diagnostics: dict[str, Diagnostic] = field(default_factory=dict)
    #: columns of ``qpos`` by name: ``p_W`` vehicle position (3), ``q_WB`` vehicle attitude (4, w x y z),
    #: ``q_BP`` pendulum attitude in the body frame (4); the free joint and the ball joint's addresses
    coordinates: dict[str, slice] = field(default_factory=dict)
    #: what happened when (fault onsets and ends, latency changes), in time order
    events: list[Event] = field(default_factory=list)
    #: the hover thrust per rotor the runner feeds forward (the controllers' nominal model), N
    hover_thrust_N: float = float("nan")
    status: str = "ok"
    message: str = ""
    wall_s: float = 0.0

    @property
    def duration_s(self) -> float:
        """Simulated time covered, s."""
        return float(self.t_s[-1]) if self.t_s.size else 0.0

    def state(self, name: str) -> np.ndarray:
        """(T,) true series of one named state at every physics step (``t_s``), in its SI unit."""
        return self.x_true[:, STATES.index(name)]

    def estimate(self, name: str) -> np.ndarray:
        """(K,) the controller's estimate of one named state at the control instants (``tc_s``; NaN
        when it reports none)."""
        return self.x_hat[:, STATES.index(name)]

    def reference(self, name: str) -> np.ndarray:
        """(K,) the reference of one named state at the control instants (``tc_s``)."""
        return self.x_ref[:, STATES.index(name)]

    def command(self, name: str, applied: bool = False) -> np.ndarray:
        """(K,) one rotor's thrust deviation from hover, N: commanded, or ``applied`` (after latency
        and clipping) -- ``name`` one of ``INPUTS`` (u1..u4)."""
        return (self.u_applied_N if applied else self.u_cmd_N)[:, INPUTS.index(name)]

    def ctrl_index(self) -> np.ndarray:
        """Indices into the record-rate arrays of the control instants."""
        rpc = round(self.ctrl_dt_s / (self.t_s[1] - self.t_s[0])) if self.t_s.size > 1 else 1
        return np.minimum(np.arange(self.tc_s.size) * rpc, self.t_s.size - 1)
