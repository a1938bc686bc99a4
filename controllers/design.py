"""What a controller factory is given to design on: the model, timing, limits and sensor channels."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from controllers.linear_model import LinearModel, discretize, hover_model
from sim.layout import Layout
from sim.params import QuadParams


@dataclass(frozen=True)
class DesignContext:
    """Everything a controller may know about the plant and the scenario (never MuJoCo state).

    Attributes:
        params: physical parameters the controller's model follows.
        ctrl_dt_s: control period, s.
        u_lower_N, u_upper_N: (4,) admissible thrust deviations from hover, N (the scenario's band).
        channels: names of the measured channels.
        state_bounds: |x_i| <= bound by state name (the scenario's constraint set).
    """

    params: QuadParams
    ctrl_dt_s: float
    u_lower_N: np.ndarray
    u_upper_N: np.ndarray
    channels: tuple[str, ...]
    state_bounds: Mapping[str, float] = field(default_factory=dict)
    circle: object | None = None  # the scenario's circle reference (schedules), if any
    max_pendulum_angle_deg: float = 50.0
    duration_s: float = 0.0  # the run's length (for designs precomputed over a schedule)

    def discrete_model(self, coupling: bool = True) -> LinearModel:
        """The hover model discretised by ZOH at the control period."""
        return discretize(hover_model(self.params, coupling=coupling), self.ctrl_dt_s)

    def constrained_states(self) -> tuple[list[str], np.ndarray]:
        """Names and bounds (|x_i| <= b_i) of the scenario's constrained states."""
        names = list(self.state_bounds)
        return names, np.array([self.state_bounds[n] for n in names], dtype=float)


def cost_design(cfg, model: LinearModel):
    """(Q, R, LQR gain, terminal weight) of a controller config: the DARE P, or p I for
    ``terminal_cost: p``, times ``terminal_scale`` (configs without these fields get the DARE P)."""
    from controllers.lqr import dlqr
    from sim.layout import INPUTS, STATES

    Q, R = weight_matrix(cfg.Q, STATES), weight_matrix(cfg.R, INPUTS)
    gain = dlqr(model, Q, R)
    tc = getattr(cfg, "terminal_cost", "dare")
    P = gain.P if tc == "dare" else float(tc) * np.eye(model.n)
    return Q, R, gain, getattr(cfg, "terminal_scale", 1.0) * P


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
