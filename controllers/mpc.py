"""Regulation MPC (paper §II-A) on the shared :class:`~quadpend.controllers.qp.PredictionQP`."""

from __future__ import annotations

import numpy as np

from quadpend.core.interface import Command, Measurement, ReferenceSample
from quadpend.controllers.feedback import HoverFeedback
from quadpend.controllers.qp import PredictionQP, SparseQP

SLACK_ACTIVE = 1e-6  # slack above this (state units) counts as a softened constraint


class RegulationMPC:
    """Full-state MPC about a setpoint: minimise the paper's eq. (10)-(11) cost over ``N`` steps.

    The state sent to the QP is the error of :class:`~quadpend.controllers.feedback.HoverFeedback`: ``x_hat -
    x_ref`` in the yaw frame (a position/yaw setpoint is an equilibrium of the hover model with zero
    input), with the modelled motor thrusts, predicted to the instant the command lands. Diagnostics per step: ``solve_ms``, ``slack_max`` (largest
    state-constraint slack), ``slack_active``, ``qp_failed``, ``qp_interior`` (1 or 0; 1: the
    unconstrained optimum was feasible, so the backend was not called), ``qp_fallback`` (1: the
    sparse backend, e.g. OSQP, failed and the condensed DAQP problem answered), ``x_hat``.
    """

    def __init__(self, qp: PredictionQP | SparseQP, front: HoverFeedback,
                 fallback: PredictionQP | SparseQP | None = None):
        """``qp`` is solved every step; ``fallback`` (the softened problem) only when ``qp`` fails,
        e.g. a hard-constrained ``qp`` that is infeasible ("hard first" softening)."""
        self.qp = qp
        self.fallback = fallback
        self.front = front
        self.terminal_set = None  # X_f when the terminal constraint is on (for the x0_in_xf metric)

    def reset(self) -> None:
        self.front.reset()

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        x_hat, x0 = self.front.error(meas, ref)
        sol = self.qp.solve(x0)
        solve_s, hard_infeasible = sol.solve_s, 0.0
        if not sol.ok and self.fallback is not None:
            hard_infeasible = 1.0
            sol = self.fallback.solve(x0)
            solve_s += sol.solve_s
        slack = float(np.max(sol.slack)) if sol.slack.size and sol.ok else 0.0
        self.front.commit(sol.u0)
        return Command(sol.u0, {
            "solve_ms": solve_s * 1e3,
            "slack_max": slack,
            "slack_active": float(slack > SLACK_ACTIVE or hard_infeasible > 0),
            "qp_failed": float(not sol.ok),
            "qp_interior": float(sol.interior),
            "qp_fallback": float(sol.ok and sol.fell_back),  # the sparse backend failed; DAQP answered
            "x_hat": x_hat,
        })
