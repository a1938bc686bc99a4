"""What a controller factory is given to design on: the model, timing, limits and sensor channels."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from quadpend.controllers.design.gains import dlqr
from quadpend.controllers.models.actuation import CommandPipeline, with_motor_lag
from quadpend.controllers.models.linear import LinearModel, discretize, hover_model
from quadpend.core.layout import STATES, Layout
from quadpend.core.params import QuadParams
from quadpend.core.schedule import CircleSchedules


@dataclass(frozen=True)
class DesignContext:
    """Everything a controller may know about the plant and the scenario (never MuJoCo state).

    Attributes:
        params: physical parameters the controller's model follows.
        ctrl_dt_s: control period, s.
        u_lower_N, u_upper_N: (4,) admissible thrust deviations from hover, N (the scenario's band).
        channels: names of the measured channels.
        state_bounds: |x_i| <= bound by state name (the scenario's constraint set).
        latency_steps: whole control periods between computing a command and its reaching the
            motors (the scenario's ``timing.latency_steps``).
    """

    params: QuadParams
    ctrl_dt_s: float
    u_lower_N: np.ndarray
    u_upper_N: np.ndarray
    channels: tuple[str, ...]
    state_bounds: Mapping[str, float] = field(default_factory=dict)
    circle: CircleSchedules | None = None  # the scenario's circle reference (schedules), if any
    max_pendulum_angle_deg: float = 50.0
    duration_s: float = 0.0  # the run's length (for designs precomputed over a schedule)
    latency_steps: int = 0
    u_initial_N: np.ndarray | None = None  # (4,) command held before t = 0 (hover deviation; None: 0)
    scenario_name: str = ""  # the scenario's name (what an external controller is told in its handshake)

    def motor_lag(self, requested: bool | None) -> bool:
        """Whether to design on the motor-lag model: ``requested``, or by default whenever the plant
        has a lag (``params.motor_tau_s > 0``)."""
        has_lag = self.params.motor_tau_s > 0
        if requested and not has_lag:
            raise ValueError("model_motor_lag: true, but the plant has no motor lag (set model.overrides.motor_tau_s)")
        return has_lag if requested is None else bool(requested)

    def discrete_model(self, coupling: bool = True, motor_lag: bool = False) -> LinearModel:
        """The hover model discretised by ZOH at the control period; with ``motor_lag`` its state is
        the 16-state plus the rotor thrusts ``f1..f4`` (see :mod:`quadpend.controllers.models.actuation`)."""
        model = hover_model(self.params, coupling=coupling)
        if motor_lag:
            model = with_motor_lag(model, self.params.motor_tau_s)
        return discretize(model, self.ctrl_dt_s)

    def pipeline(self, model: LinearModel, compensate: bool = True, n_plant: int = 16) -> CommandPipeline:
        """The controller's copy of its commands in flight on ``model`` (latency 0 when not
        ``compensate``: the loop then ignores the delay, as a design blind to it would)."""
        return CommandPipeline(
            model.A,
            model.B,
            self.latency_steps if compensate else 0,
            self.u_lower_N,
            self.u_upper_N,
            n_plant,
            self.u_initial_N,
        )

    def constrained_states(self) -> tuple[list[str], np.ndarray]:
        """Names and bounds (|x_i| <= b_i) of the scenario's constrained states."""
        names = list(self.state_bounds)
        return names, np.array([self.state_bounds[n] for n in names], dtype=float)


def hover_design_model(cfg, ctx: DesignContext) -> LinearModel:
    """The discrete design model of a :class:`~quadpend.controllers.config.HoverDesign` config: the
    16-state hover model, or 20 states with the motor lag (``model_motor_lag``)."""
    return ctx.discrete_model(cfg.model_coupling, ctx.motor_lag(cfg.model_motor_lag))


def cost_design(cfg, model: LinearModel):
    """(Q, R, LQR gain, terminal weight) of a controller config: the DARE P, or p I for
    ``terminal_cost: p``, times ``terminal_scale`` (configs without these fields get the DARE P)."""
    from quadpend.core.layout import INPUTS

    Q, R = pad_states(weight_matrix(cfg.Q, STATES), model.n), weight_matrix(cfg.R, INPUTS)
    gain = dlqr(model, Q, R)
    tc = getattr(cfg, "terminal_cost", "dare")
    P = gain.P if tc == "dare" else pad_states(float(tc) * np.eye(STATES.size), model.n)
    return Q, R, gain, getattr(cfg, "terminal_scale", 1.0) * P


def horizon_steps(cfg, ctrl_dt_s: float) -> int:
    """The prediction horizon in control steps: ``horizon_s`` (seconds) when given, else ``horizon``."""
    from quadpend.controllers.config import MAX_HORIZON_STEPS

    horizon_s = getattr(cfg, "horizon_s", None)
    if horizon_s is None:
        return int(cfg.horizon)
    n = math.ceil(horizon_s / ctrl_dt_s - 1e-9)
    if n > MAX_HORIZON_STEPS:
        raise ValueError(f"horizon_s = {horizon_s:g} s is {n} steps at {ctrl_dt_s:g} s; at most {MAX_HORIZON_STEPS}")
    return max(1, n)


def pad_states(W: np.ndarray, n: int) -> np.ndarray:
    """A 16-state weight ``W`` on an ``n``-state model (motor thrusts appended): zero weight on the
    extra states, so the cost is the same physical cost with and without the lag model."""
    out = np.zeros((n, n))
    k = W.shape[0]
    out[:k, :k] = W
    return out


def weight_matrix(weight: float | Mapping[str, float], layout: Layout) -> np.ndarray:
    """Diagonal weight from a scalar (times identity) or a mapping of names, with an optional
    ``scale`` entry for the unnamed diagonal (default 1)::

        10                 -> 10 I
        {scale: 10, r: 50} -> diag(10, ..., r = 50, ...)
    """
    if isinstance(weight, (int, float)):
        return float(weight) * np.eye(layout.size)
    named = dict(weight)
    scale = float(named.pop("scale", 1.0))
    return np.diag(layout.vector(named, fill=scale))
