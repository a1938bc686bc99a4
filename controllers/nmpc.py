"""Nonlinear MPC (issue 28): the registered controller ``nmpc``, its config and its factory.

Multiple shooting over ``horizon`` steps on the project's nonlinear vehicle-plus-pendulum model
(:mod:`quadpend.controllers.models.symbolic`: generated in CasADi from the numpy model's own equations), RK4
at the control period (``substeps`` per period), the paper's cost ``x'Qx + u'Ru`` with the linear
MPC's DARE terminal weight, the thrust band (or the rotors' range) as hard input limits and the
scenario's state constraints softened by an exact penalty (:mod:`quadpend.controllers.nlp.ocp`).
Two modes:

* ``sqp_rti`` (the default): one Gauss-Newton QP per step about the previous solution shifted by
  one step (:mod:`quadpend.controllers.nlp.rti`: condensed, pre-stabilised, DAQP); the first step of
  a run, which has no previous solution, iterates ``warmup_iterations`` times from the saturated
  LQR's rollout on the nonlinear model.
* ``ipopt``: the NLP solved to convergence every step (:mod:`quadpend.controllers.nlp.ipopt`), the
  reference the RTI is measured against.

The front end is the other hover controllers' (:class:`~quadpend.controllers.feedback.NonlinearFeedback`:
the yaw frame, here of the reference heading, since the nonlinear model has the heading in its
dynamics; the motor thrusts when the plant's motors lag; the commands in flight predicted to the
instant the new one lands, on the NMPC's own model). A failed solve never ends the run: the command is
the previous plan's next input, or the saturated LQR's when there is none (``fallback``).

CasADi is an optional dependency (``pip install 'quadpend[nmpc]'``): this module imports without it,
and a scenario with ``type: nmpc`` is then refused at load with one line naming the extra.
"""

from __future__ import annotations

import importlib
import math
import time
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, PositiveFloat, PositiveInt, field_validator

from quadpend.controllers.config import MissingExtraError, PredictiveDesign
from quadpend.controllers.design.context import DesignContext, cost_design, horizon_steps, hover_design_model
from quadpend.controllers.feedback import NonlinearFeedback
from quadpend.controllers.models.frames import ALPHA, rotate_pairs_rows
from quadpend.controllers.registry import register
from quadpend.core.interface import Command, Diagnostic, Measurement, PassThroughEstimator, ReferenceSample
from quadpend.core.layout import STATES
from quadpend.core.rotations import wrap_angle

#: The optional-dependency extra (pyproject.toml) that installs CasADi.
EXTRA = "nmpc"
SLACK_ACTIVE = 1e-6  # slack above this (state units) counts as a softened constraint
NX = STATES.size


def require_casadi() -> Any:
    """``import casadi``, or a ValueError naming the extra (what a scenario's validation reports)."""
    try:
        return importlib.import_module("casadi")
    except ImportError:
        raise MissingExtraError(
            f"type: nmpc needs CasADi, which is not installed: pip install 'quadpend[{EXTRA}]' (or pip install casadi)"
        ) from None


class NMPCConfig(PredictiveDesign):
    """Nonlinear MPC on the nonlinear model (issue 28): multiple shooting over ``horizon`` steps, cost
    x'Qx + u'Ru plus x_N' P x_N (the DARE of the hover model), inputs within the thrust limits, the
    scenario's ``constraints:`` softened (exact penalty); SQP-RTI or IPOPT."""

    type: Literal["nmpc"] = Field("nmpc", validate_default=True)
    mode: Literal["sqp_rti", "ipopt"] = Field(
        "sqp_rti",
        description="sqp_rti: one Gauss-Newton QP per step about the shifted previous solution (real time); "
        "ipopt: the NLP solved to convergence every step (the reference; ~10-100x slower)",
    )
    substeps: PositiveInt | None = Field(
        None,
        le=20,
        description="RK4 substeps per control period in the prediction model; default: 1 (RK4 at the control "
        "period), or with the motor lag modelled the fewest substeps of at most 4 motor time constants "
        "(2 at 10 Hz with 15 ms: one RK4 step misses the lag's transient; docs/explanation/nmpc.md)",
    )
    thrust_limits: Literal["band", "rotors"] = Field(
        "band",
        description="band: the scenario's thrust band (what the runner clips to; on both presets without "
        "an actuators: band it is the rotors' whole range); rotors: the model's absolute rotor limits "
        "thrust_min_N..thrust_max_N, whatever the band",
    )
    soft_weight: PositiveFloat = Field(1e6, description="exact-penalty weight per unit of state-constraint slack")
    sqp_iterations: PositiveInt = Field(
        1, le=50, description="Gauss-Newton QPs per step in sqp_rti mode (1: the real-time iteration)"
    )
    warmup_iterations: PositiveInt = Field(
        10, le=100, description="Gauss-Newton QPs at a run's first step, from the saturated LQR's rollout"
    )
    ipopt_tol: PositiveFloat = Field(1e-8, description="IPOPT's convergence tolerance (mode: ipopt)")
    ipopt_max_iter: PositiveInt = Field(200, le=10_000, description="IPOPT's iteration limit per step (mode: ipopt)")
    solver: Literal["daqp"] = Field(
        "daqp", description="the RTI's QP backend: DAQP on the condensed QP (the measured choice, docs: nmpc)"
    )
    model_coupling: Literal[True] = Field(
        True, description="the nonlinear model always carries the pendulum's mass (its reaction on the vehicle)"
    )

    @field_validator("type")
    @classmethod
    def _casadi_installed(cls, v):
        require_casadi()
        return v


class NonlinearMPC:
    """The NMPC controller (see the module docstring). ``solver`` plans (``plan(x0, X, V, warm) ->
    Plan``), ``front`` gives the state, ``step_fn`` is the model's discrete step (for shifting and
    the first guess), ``K`` (4, nx) the LQR gain (the tail of a shifted plan and the last fallback),
    ``u_lower``/``u_upper`` (4,) the thrust limits of the plan, N."""

    diagnostics: ClassVar[dict[str, Diagnostic]] = {
        "solve_ms": Diagnostic("ms", description="the optimisation: shift, linearisation and QP (or IPOPT)"),
        "model_ms": Diagnostic("ms", description="the RTI's linearisation (model and its derivatives)"),
        "qp_ms": Diagnostic("ms", description="the RTI's QP (condensing and DAQP), or IPOPT's whole solve"),
        "iterations": Diagnostic(description="Gauss-Newton QPs (sqp_rti) or IPOPT iterations this step"),
        "qp_iterations": Diagnostic(description="DAQP's active-set iterations this step (sqp_rti)"),
        "solve_failed": Diagnostic(description="1: the QP or IPOPT failed; the fallback input was sent"),
        "fallback": Diagnostic(
            description="0: the plan's input; 1: the previous plan's next input; 2: saturated LQR; 3: hover "
            "(the predicted state left the model's domain)"
        ),
        "sqp_step_N": Diagnostic("N", description="largest input change the last Gauss-Newton step made"),
        "cost": Diagnostic(description="the plan's cost (x'Qx + u'Ru + terminal + slack penalty)"),
        "slack_max": Diagnostic("state units", description="largest state-constraint slack of the plan"),
        "slack_active": Diagnostic(description="1: the state constraints were softened at this step"),
    }

    def __init__(self, solver, front: NonlinearFeedback, step_fn, K, ocp, u_band, warmup_iterations: int):
        self.solver = solver
        self.front = front
        self.step_fn = step_fn
        self.K = np.asarray(K, float)
        self.ocp = ocp
        self.band = u_band
        self.warmup_iterations = warmup_iterations
        self.reset()

    def reset(self) -> None:
        self.front.reset()
        self.solver.forget()
        self._plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (X, V, eps) of the last plan
        self._heading_rad = 0.0  # the heading of the frame it is expressed in

    # ---- guesses ---------------------------------------------------------------------------------
    def _lqr_input(self, x: np.ndarray) -> np.ndarray:
        return np.clip(-self.K @ x, self.ocp.u_lower, self.ocp.u_upper)

    def _shifted(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The last plan one step on, its tail the LQR's, in this step's frame: turned by the change of
        the frame's heading (the linearisation depends on the heading within the frame). A moved
        setpoint needs nothing: the model is invariant under translations, so the QP is the same
        whether the guess moves with the setpoint or not."""
        if self._plan is None:
            return None
        X, V, eps = self._plan
        v_tail = self._lqr_input(X[-1])
        x_tail = self.step_fn(X[-1], v_tail)
        Xs, Vs = np.vstack([X[1:], x_tail]), np.vstack([V[1:], v_tail])
        dpsi = wrap_angle(self.front.heading_rad - self._heading_rad)
        if dpsi:
            Xs = rotate_pairs_rows(Xs, dpsi)  # the planar pairs into the new frame
            Xs[:, ALPHA] -= dpsi  # the heading is relative to the frame's
        if not np.all(np.isfinite(Xs)):
            return None
        return Xs, Vs, eps

    # ---- the loop --------------------------------------------------------------------------------
    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        x_hat, x0 = self.front.error(meas, ref)
        t0 = time.perf_counter()
        shifted = self._shifted()
        plan = None
        if shifted is not None:
            X, V, eps = shifted
            plan = self.solver.plan(x0, X, V, eps, warm=True)
        if plan is None or not plan.ok:  # no previous plan, or its iteration failed: start afresh
            self.solver.forget()
            Xc, Vc = self.solver.cold_guess(x0)
            plan = self.solver.plan(x0, Xc, Vc, None, warm=False, iterations=self.warmup_iterations)
        fallback = 0
        if plan.ok:
            u = plan.V[0]
            self._plan = (plan.X, plan.V, plan.eps)
        else:
            self.solver.forget()
            if shifted is not None:  # the previous plan's next input; it ages on (shifted again next step)
                u, fallback = V[0], 1
                self._plan = (X, V, np.zeros(self.ocp.nc) if eps is None else eps)
            else:
                u, fallback = self._lqr_input(x0), 2
                self._plan = None
        if not np.all(np.isfinite(u)):  # the prediction through the commands in flight left the model's
            u, fallback = np.zeros(len(self.band[0])), 3  # domain (x0 not finite): hover thrust, no plan kept
            self._plan = None
        self._heading_rad = self.front.heading_rad
        u = np.clip(u, self.band[0], self.band[1])
        solve_s = time.perf_counter() - t0
        slack = float(np.max(plan.eps)) if plan.ok and plan.eps.size else 0.0
        self.front.commit(u)
        cost = self.ocp.cost(plan.X, plan.V, plan.eps) if plan.ok else math.nan
        return Command(
            u,
            {
                "solve_ms": solve_s * 1e3,
                "model_ms": plan.model_s * 1e3,
                "qp_ms": plan.solver_s * 1e3,
                "iterations": float(plan.iterations),
                "qp_iterations": float(plan.qp_iterations),
                "solve_failed": float(not plan.ok),
                "fallback": float(fallback),
                "sqp_step_N": plan.step_N if np.isfinite(plan.step_N) else math.nan,
                "cost": cost,
                "slack_max": slack,
                "slack_active": float(slack > SLACK_ACTIVE),
            },
            x_hat=x_hat,
        )


class _RTIPlanner:
    """``plan()`` by SQP-RTI (``sqp_iterations`` QPs per step; globalised, more, when not warm)."""

    def __init__(self, rti, iterations: int):
        self.rti, self.iterations = rti, iterations

    def cold_guess(self, x0):
        """The saturated LQR's rollout on the model (gap-free; not finite where it leaves the domain)."""
        return self.rti.lqr_guess(x0)

    def forget(self) -> None:
        self.rti.forget()

    def plan(self, x0, X, V, eps, warm: bool, iterations: int | None = None):
        return self.rti.iterate(x0, X, V, iterations or self.iterations, shift=warm, globalise=not warm)


class _IpoptPlanner:
    """``plan()`` by IPOPT to convergence."""

    def __init__(self, ipopt, rollout):
        self.ipopt, self._rollout = ipopt, rollout

    def cold_guess(self, x0):
        """The saturated LQR's rollout on the model, held at ``x0`` where it leaves the domain."""
        N = self.ipopt.tr.N
        X, V = self._rollout(x0, np.zeros((x0.size, N + 1)), np.zeros((4, N)))
        X, V = np.asarray(X).T, np.asarray(V).T
        if not np.all(np.isfinite(X)):
            X, V = np.tile(x0, (N + 1, 1)), np.zeros((N, 4))
        return X, V

    def forget(self) -> None:
        pass

    def plan(self, x0, X, V, eps, warm: bool, iterations: int | None = None):
        return self.ipopt.solve(x0, X, V, eps)


#: with the motor lag modelled, the longest RK4 substep in motor time constants (``substeps`` default)
LAG_SUBSTEP_TAUS = 4.0


def default_substeps(cfg: NMPCConfig, ctx: DesignContext, motor_lag: bool) -> int:
    """``cfg.substeps``, or by default 1, and with the motor lag the fewest substeps of at most
    :data:`LAG_SUBSTEP_TAUS` motor time constants."""
    if cfg.substeps is not None:
        return int(cfg.substeps)
    if not motor_lag:
        return 1
    return max(1, math.ceil(ctx.ctrl_dt_s / (LAG_SUBSTEP_TAUS * ctx.params.motor_tau_s) - 1e-9))


@register("nmpc", config=NMPCConfig)
def build_nmpc(cfg: NMPCConfig, ctx: DesignContext) -> NonlinearMPC:
    require_casadi()
    from quadpend.controllers.models.symbolic import feedback_rollout, symbolic_model
    from quadpend.controllers.nlp.ocp import OCP

    lin = hover_design_model(cfg, ctx)  # the hover model: Q, R, the DARE P and the LQR gain
    Qm, Rm, gain, P = cost_design(cfg, lin)
    motor_lag = lin.n > NX
    names, bounds = ctx.constrained_states()
    if cfg.thrust_limits == "rotors":
        p = ctx.params
        lo, hi = np.full(4, p.input_lower_N), np.full(4, p.input_upper_N)
    else:
        lo, hi = np.asarray(ctx.u_lower_N, float), np.asarray(ctx.u_upper_N, float)
    ocp = OCP(
        horizon_steps(cfg, ctx.ctrl_dt_s),
        Qm,
        Rm,
        P,
        lo,
        hi,
        tuple(STATES.indices(names)),
        bounds,
        cfg.soft_weight,
    )
    model = symbolic_model(ctx.params, ctx.ctrl_dt_s, default_substeps(cfg, ctx, motor_lag), motor_lag)
    F = model.F

    def step_fn(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(F(x, u), float).ravel()

    planner: _RTIPlanner | _IpoptPlanner
    if cfg.mode == "ipopt":
        from quadpend.controllers.nlp.ipopt import IpoptSolver

        rollout = feedback_rollout(model, gain.K, ocp.u_lower, ocp.u_upper, ocp.N)
        planner = _IpoptPlanner(IpoptSolver(model, ocp, cfg.ipopt_tol, cfg.ipopt_max_iter), rollout)
    else:
        from quadpend.controllers.nlp.rti import RealTimeIteration

        planner = _RTIPlanner(RealTimeIteration(model, ocp, gain.K), cfg.sqp_iterations)
    front = NonlinearFeedback(
        PassThroughEstimator(ctx.channels),
        ctx.pipeline(lin, cfg.compensate_latency),
        cfg.max_yaw_error_rad,
        step_fn,
    )
    return NonlinearMPC(
        planner,
        front,
        step_fn,
        gain.K,
        ocp,
        (np.asarray(ctx.u_lower_N, float), np.asarray(ctx.u_upper_N, float)),
        cfg.warmup_iterations,
    )
