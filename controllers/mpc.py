"""Regulation MPC (paper §II-A) on the shared :class:`~quadpend.controllers.qp.condensed.PredictionQP`."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar, Literal

import numpy as np
from pydantic import Field, PositiveFloat, ValidationInfo, field_validator

from quadpend.controllers.config import PredictiveDesign
from quadpend.controllers.design.context import DesignContext, cost_design, horizon_steps, hover_design_model
from quadpend.controllers.feedback import HoverFeedback
from quadpend.controllers.qp.backends import CONDENSED_BACKENDS, qpsolvers_name
from quadpend.controllers.qp.condensed import SPARSE_SOLVERS, MPCProblem, PredictionQP
from quadpend.controllers.qp.sparse import SparseQP
from quadpend.controllers.registry import register
from quadpend.core.interface import Command, Diagnostic, Measurement, ReferenceSample
from quadpend.core.layout import STATES

if TYPE_CHECKING:
    from quadpend.controllers.qp.tinympc import TinyMPCQP

SLACK_ACTIVE = 1e-6  # slack above this (state units) counts as a softened constraint


class RegulationMPC:
    """Full-state MPC about a setpoint: minimise the paper's eq. (10)-(11) cost over ``N`` steps.

    The state sent to the QP is the error of :class:`~quadpend.controllers.feedback.HoverFeedback`: ``x_hat -
    x_ref`` in the yaw frame (a position/yaw setpoint is an equilibrium of the hover model with zero
    input), with the modelled motor thrusts, predicted to the instant the command lands. Diagnostics per step: ``solve_ms``, ``slack_max`` (largest
    state-constraint slack), ``slack_active``, ``qp_failed``, ``qp_interior`` (1 or 0; 1: the
    unconstrained optimum was feasible, so the backend was not called), ``qp_fallback`` (1: the
    sparse backend, e.g. OSQP, failed and the condensed DAQP problem answered).
    """

    diagnostics: ClassVar[dict[str, Diagnostic]] = {
        "solve_ms": Diagnostic("ms", description="QP solve time (both problems when the fallback ran)"),
        "slack_max": Diagnostic("state units", description="largest state-constraint slack"),
        "slack_active": Diagnostic(description="1: the state constraints were softened at this step"),
        "qp_failed": Diagnostic(description="1: no QP answered; the saturated LQR input was sent"),
        "qp_interior": Diagnostic(description="1: the unconstrained optimum was feasible (no solver call)"),
        "qp_fallback": Diagnostic(description="1: the sparse backend failed and the condensed DAQP problem answered"),
    }

    def __init__(
        self,
        qp: MPCProblem,
        front: HoverFeedback,
        fallback: MPCProblem | None = None,
        terminal_set=None,
    ):
        """``qp`` is solved every step; ``fallback`` (the softened problem) only when ``qp`` fails,
        e.g. a hard-constrained ``qp`` that is infeasible ("hard first" softening); ``terminal_set``:
        X_f when the terminal constraint is on (for the ``x0_in_xf`` metric)."""
        self.qp = qp
        self.fallback = fallback
        self.front = front
        self.terminal_set = terminal_set

    def reset(self) -> None:
        self.front.reset()
        self.qp.reset()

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
        return Command(
            sol.u0,
            {
                "solve_ms": solve_s * 1e3,
                "slack_max": slack,
                "slack_active": float(slack > SLACK_ACTIVE or hard_infeasible > 0),
                "qp_failed": float(not sol.ok),
                "qp_interior": float(sol.interior),
                "qp_fallback": float(sol.ok and sol.fell_back),  # the sparse backend failed; DAQP answered
            },
            x_hat=x_hat,
        )


class MPCConfig(PredictiveDesign):
    """Regulation MPC (paper §II-A): cost x'Qx + u'Ru over ``horizon`` steps plus x_N' P x_N, inputs
    within the thrust band, the scenario's ``constraints:`` on states (softened, exact penalty)."""

    type: Literal["mpc"] = "mpc"
    formulation: Literal["condensed", "sparse"] | None = Field(
        None, description="default: sparse for osqp/clarabel/piqp/highs/proxqp (qpsolvers), condensed otherwise"
    )
    softening: Literal["slack", "hard_first"] | None = Field(
        None,
        description="slack: exact-penalty slacks in every QP; hard_first: hard QP, the slack QP only "
        "when it is infeasible (default for sparse: ADMM converges slowly on large penalties)",
    )
    soft_weight: PositiveFloat = Field(1e6, description="exact-penalty weight per unit of state-constraint slack")
    interior_shortcut: bool = Field(
        True,
        description="skip the solver when the unconstrained optimum is feasible (exact: it is then the QP's solution)",
    )
    terminal_constraint: Literal["none", "xf"] = Field(
        "none", description="xf: x_N in X_f (Algorithm 1, cached), softened like the state constraints"
    )

    @field_validator("formulation")
    @classmethod
    def _osqp_needs_the_sparse_form(cls, v, info: ValidationInfo):
        try:
            name = qpsolvers_name(str(info.data.get("solver", "")))
        except (ValueError, ImportError):
            return v  # an unknown solver is reported by the solver check
        if v == "condensed" and name == "osqp":
            raise ValueError(
                "formulation: condensed with solver osqp: OSQP's ADMM on the condensed problem (dense "
                "rows) does not reach the accuracy the MPC needs (measured: failed solves, first "
                "inputs off by up to 0.15 N); use formulation: sparse, or a condensed backend (daqp)"
            )
        return v


@register("mpc", config=MPCConfig)
def build_mpc(cfg: MPCConfig, ctx: DesignContext) -> RegulationMPC:
    model = hover_design_model(cfg, ctx)
    Qm, Rm, gain, P = cost_design(cfg, model)
    names, bounds = ctx.constrained_states()
    terminal = xf = None
    if cfg.terminal_constraint == "xf":
        from quadpend.controllers.sets.admissible import terminal_set_for

        if model.n != STATES.size:
            raise ValueError(
                "terminal_constraint: xf is computed on the 16-state model; "
                "set model_motor_lag: false to use it on a plant with motor lag"
            )
        if not np.allclose(ctx.u_lower_N, -ctx.u_upper_N):
            raise ValueError("terminal_constraint: xf needs a symmetric thrust band")
        if not names:
            raise ValueError("terminal_constraint: xf needs state constraints (the scenario's constraints:)")
        xf = terminal_set_for(
            model.A - model.B @ gain.K, gain.K, ctx.u_upper_N, STATES.indices(names), bounds, list(STATES.names)
        )
        terminal = (xf.H, xf.h)
    formulation = cfg.formulation or (
        "sparse"
        if qpsolvers_name(cfg.solver) in SPARSE_SOLVERS and cfg.solver not in CONDENSED_BACKENDS
        else "condensed"
    )
    softening = cfg.softening or ("hard_first" if formulation == "sparse" else "slack")
    cls: type[SparseQP] | type[PredictionQP] | type[TinyMPCQP] = SparseQP if formulation == "sparse" else PredictionQP
    if cfg.solver == "tinympc":  # its own MPC-structured problem (hard state bounds)
        from quadpend.controllers.qp.tinympc import TinyMPCQP

        cls, softening = TinyMPCQP, "slack"

    def make(soft: bool):
        return cls(
            model.A,
            model.B,
            Qm,
            Rm,
            P,
            horizon_steps(cfg, ctx.ctrl_dt_s),
            gain.K,
            ctx.u_lower_N,
            ctx.u_upper_N,
            STATES.indices(names),
            -bounds,
            bounds,
            terminal=terminal,
            soft_weight=cfg.soft_weight,
            solver=cfg.solver,
            soft=soft,
        )

    if softening == "slack" or not names:
        qp, fallback = make(True), None
    else:
        qp, fallback = make(False), make(True)
    if not cfg.interior_shortcut:
        qp.interior_shortcut = False
    return RegulationMPC(qp, HoverFeedback.for_design(cfg, ctx, model), fallback, xf)
