"""What lies between a controller's command and the rotor thrust, and the controller's copy of it.

A command computed at control step k reaches the motors ``latency_steps`` periods later (the
runner's queue), is clipped to the thrust band, and the motors follow it with a first-order lag
``f' = (u - f) / tau`` (MuJoCo ``dyntype="filter"``). A controller that knows this can

* design on a model whose state includes the four rotor thrusts ``f1..f4`` (:func:`with_motor_lag`),
* feed its estimator the input the plant actually applied over the last period, and
* predict the state through the commands still in flight to the instant its new command lands
  (:class:`CommandPipeline`): with L steps of latency the loop sees x_k but acts on x_{k+L}.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from quadpend.controllers.models.linear import LinearModel
from quadpend.core.layout import STATES

#: Rotor thrust deviations the motors actually produce (N): the lag states appended to the 16-state.
MOTOR_STATES = ("f1", "f2", "f3", "f4")


def with_motor_lag(model: LinearModel, tau_s: float) -> LinearModel:
    """The continuous model with the motor lag: state ``[x (n); f (m)]``, input the command ``u`` (m)::

    x' = A x + B f,    f' = (u - f) / tau_s
    """
    if model.dt_s is not None:
        raise ValueError("with_motor_lag takes a continuous model")
    if not tau_s > 0:
        raise ValueError(f"motor time constant must be positive, got {tau_s!r}")
    n, m = model.n, model.m
    A = np.zeros((n + m, n + m))
    A[:n, :n], A[:n, n:] = model.A, model.B
    A[n:, n:] = -np.eye(m) / tau_s
    B = np.zeros((n + m, m))
    B[n:] = np.eye(m) / tau_s
    return LinearModel(A, B)


class CommandPipeline:
    """The controller's model of its commands in flight.

    Args:
        A, B: (n, n), (n, m) discrete model at the control period (n = 16, or 20 with motor states).
        latency_steps: whole control periods between computing a command and its reaching the motors.
        u_lower, u_upper: (m,) thrust band the plant clips to (deviations from the design point, N).
        n_plant: states of the plant proper (16); the rest (motor thrusts) are tracked here, open
            loop, from the applied inputs (they are not measured).

    Per step: :meth:`augment` appends the modelled motor thrusts to a measured state, :meth:`predict`
    advances a state through the pending commands, :meth:`push` queues the new command and returns
    the input the plant applies over the coming period (what an estimator should be told next).
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        latency_steps: int,
        u_lower,
        u_upper,
        n_plant: int = STATES.size,
        u_initial=None,
    ):
        self.A, self.B = np.asarray(A, float), np.asarray(B, float)
        self.L = int(latency_steps)
        self.n, self.m = self.B.shape
        self.n_plant = n_plant
        self.u_lower, self.u_upper = np.asarray(u_lower, float), np.asarray(u_upper, float)
        # the command held before t = 0 (what the plant's queue and motors start with): hover, or the
        # nominal thrusts of a run that starts on a circle
        self.u_initial = np.zeros(self.m) if u_initial is None else np.asarray(u_initial, float)
        self.reset()

    def reset(self) -> None:
        self._queue: deque[np.ndarray] = deque([self.u_initial.copy() for _ in range(self.L)])
        self.applied = self.u_initial.copy()  # input applied over the period that just ended
        nf = self.n - self.n_plant
        self._f = self.u_initial[:nf].copy() if nf else np.zeros(0)  # modelled motor thrusts now

    @classmethod
    def queue_only(
        cls,
        dt_s: float,
        motor_tau_s: float,
        latency_steps: int,
        u_lower,
        u_upper,
        u_initial=None,
        n_plant: int = STATES.size,
    ) -> CommandPipeline:
        """A pipeline that queues the commands and tracks the motor thrusts (exact ZOH of the lag,
        ``f+ = a f + (1 - a) u``, ``a = exp(-dt/tau)``; none when ``motor_tau_s`` is 0) for a caller
        that predicts the plant with its own, changing model (the adaptive MPC): its plant block is
        zero, so :meth:`predict` is not meaningful on it."""
        m = len(np.atleast_1d(u_lower))
        nf = m if motor_tau_s > 0 else 0
        A, B = np.zeros((n_plant + nf, n_plant + nf)), np.zeros((n_plant + nf, m))
        if nf:
            a = np.exp(-dt_s / motor_tau_s)
            A[n_plant:, n_plant:], B[n_plant:] = a * np.eye(m), (1.0 - a) * np.eye(m)
        return cls(A, B, latency_steps, u_lower, u_upper, n_plant, u_initial)

    @property
    def pending(self) -> list[np.ndarray]:
        """Commands computed but not yet applied, oldest first (applied next)."""
        return list(self._queue)

    def augment(self, x: np.ndarray) -> np.ndarray:
        """``x`` (n_plant,) with the modelled motor thrusts appended (n,)."""
        return np.concatenate([x, self._f]) if self._f.size else np.asarray(x, float)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """State (n,) at the instant a command computed now reaches the motors: ``x`` advanced
        through the pending commands (``x`` unchanged without latency)."""
        for u in self._queue:
            x = self.A @ x + self.B @ u
        return x

    def push(self, u: np.ndarray) -> np.ndarray:
        """Queue the new command (clipped to the band, as the plant will); return the input the
        plant applies over the coming period, and advance the modelled motor thrusts by it."""
        self._queue.append(
            np.minimum(np.maximum(np.asarray(u, float), self.u_lower), self.u_upper)
        )  # (np.clip, cheaper)
        self.applied = self._queue.popleft()
        if self._f.size:
            np_ = self.n_plant
            self._f = self.A[np_:, np_:] @ self._f + self.B[np_:] @ self.applied
        return self.applied
