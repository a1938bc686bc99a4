"""Output MPC with disturbance estimation and optimal target selection (paper §II-B, eqs. 15-18).

Each step: the Kalman filter estimates (x, d) from the measurements and the previous input; the
target selector finds (x_r, u_r) that put the tracked outputs on the reference given d_hat; the
shared QP builder then solves the tracking problem (18) in deviations ``x - x_r``, ``u - u_r`` with
the constraints shifted accordingly.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, PositiveFloat, field_validator

from quadpend.controllers.config import AUGMENTED, AugmentedWeight, PredictiveDesign, Weight
from quadpend.controllers.design.context import (
    DesignContext,
    cost_design,
    horizon_steps,
    hover_design_model,
    weight_matrix,
)
from quadpend.controllers.estimation.estimators import KalmanEstimator
from quadpend.controllers.estimation.propagation import LinearPropagator, NonlinearPropagator
from quadpend.controllers.estimation.targets import TargetSelector
from quadpend.controllers.models.actuation import CommandPipeline
from quadpend.controllers.models.frames import ALPHA, clip_yaw, rotate_pairs, wrap_angle
from quadpend.controllers.models.linear import LinearModel
from quadpend.controllers.mpc import SLACK_ACTIVE, RegulationMPC
from quadpend.controllers.qp.condensed import PredictionQP
from quadpend.controllers.registry import register
from quadpend.core.interface import DISTURBANCE_ESTIMATE_N, Command, Diagnostic, Measurement, ReferenceSample
from quadpend.core.layout import STATES, Layout

_NX = STATES.size


class OutputMPC:
    """Offset-free tracking MPC on estimated states. Diagnostics (see :attr:`diagnostics`):
    ``d_hat_N`` or ``d_hat_m`` (n_d,), ``x_target`` (16,), ``u_target`` (4,), ``ots_infeasible``,
    ``solve_ms``, ``slack_max``, ``slack_active``, ``qp_failed`` (estimates and targets reported in
    the world frame); the state estimate is ``Command.x_hat``.

    The filter works in the yaw frame of its heading (see
    :class:`~quadpend.controllers.estimation.estimators.KalmanEstimator`). With latency, the filter is told the
    input the plant applied, and the estimate is predicted through the commands in flight (the
    ``pipeline``'s pending commands, one period each with the filter's propagator, the disturbance
    held constant) to the instant the new command lands, **in the yaw frame of the heading it will
    then have**: the command acts on the vehicle at that heading, so the target selection and the QP
    work in that frame (the frame of the estimate now was ~0.1 rad off it in a 0.5 rad/s turn with
    200 ms latency, and a yaw step alone then fell on the physical preset at 10 Hz). The reference is
    turned into that frame and its yaw taken the short way round, at most ``max_yaw_error_rad`` ahead
    of the predicted estimate.
    """

    def __init__(
        self,
        estimator: KalmanEstimator,
        targets: TargetSelector,
        qp: PredictionQP,
        tracked_idx: list[int],
        u_lower: np.ndarray,
        u_upper: np.ndarray,
        x_lower: np.ndarray,
        x_upper: np.ndarray,
        d_unit: str,
        pipeline: CommandPipeline,
        max_yaw_error_rad: float = np.inf,
    ):
        self.estimator, self.targets, self.qp = estimator, targets, qp
        self.tracked_idx = np.asarray(tracked_idx, int)
        self.u_lower, self.u_upper = u_lower, u_upper
        self.x_lower, self.x_upper = x_lower, x_upper
        self.d_key = DISTURBANCE_ESTIMATE_N if d_unit == "N" else f"d_hat_{d_unit}"
        nd = estimator.nd
        self.diagnostics = {
            self.d_key: Diagnostic(
                d_unit,
                "disturbance",
                ("d_x", "d_y")[:nd] if nd == 2 else (),
                description="estimated disturbance, world frame",
            ),
            "x_target": Diagnostic(kind="state", label="target", description="the target state x_r, world frame"),
            "u_target": Diagnostic("N", "input", description="the target input u_r (deviation from hover)"),
            "ots_infeasible": Diagnostic(description="1: the target selection was infeasible (nearest target used)"),
            **{
                k: d
                for k, d in RegulationMPC.diagnostics.items()
                if k in ("solve_ms", "slack_max", "slack_active", "qp_failed")
            },
        }
        self.pipeline = pipeline
        self.max_yaw_error_rad = max_yaw_error_rad
        self.n = estimator.n
        self.reset()

    def reset(self) -> None:
        self.estimator.reset()
        self.pipeline.reset()
        self.qp.reset()

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        est = self.estimator
        xa_now = est.update(meas, self.pipeline.applied)
        x_now, d_now = xa_now[: self.n], xa_now[self.n :]
        psi_now = psi = est.psi
        xa = xa_now
        for u_pending in self.pipeline.pending:  # to the instant the new command lands, in its yaw frame
            xa, psi = est.propagator.step(xa, psi, u_pending)
        x_hat, d_hat = xa[: self.n], xa[self.n :]
        r = rotate_pairs(ref.x_ref, psi)
        r[ALPHA] = x_hat[ALPHA] - clip_yaw(wrap_angle(x_hat[ALPHA] - ref.x_ref[ALPHA]), self.max_yaw_error_rad)
        tgt = self.targets.solve(d_hat, r[self.tracked_idx])
        idx = self.qp.state_idx
        self.qp.set_bounds(
            self.u_lower - tgt.u_r, self.u_upper - tgt.u_r, self.x_lower - tgt.x_r[idx], self.x_upper - tgt.x_r[idx]
        )
        sol = self.qp.solve(x_hat - tgt.x_r)
        u = np.clip(tgt.u_r + sol.u0, self.u_lower, self.u_upper)
        self.pipeline.push(u)
        slack = float(np.max(sol.slack)) if sol.slack.size and sol.ok else 0.0
        d_world = rotate_pairs(d_now, -psi_now, [(0, 1, 1)]) if d_now.size == 2 else d_now
        return Command(
            u,
            {
                self.d_key: d_world,
                "x_target": rotate_pairs(tgt.x_r[:_NX], -psi),
                "u_target": tgt.u_r,
                "ots_infeasible": float(not tgt.feasible),
                "solve_ms": sol.solve_s * 1e3,
                "slack_max": slack,
                "slack_active": float(slack > SLACK_ACTIVE),
                "qp_failed": float(not sol.ok),
            },
            x_hat=rotate_pairs(x_now[:_NX], -psi_now),
        )


class OutputMPCConfig(PredictiveDesign):
    """Output MPC (paper §II-B): Kalman filter with disturbance states, optimal target selection and
    tracking MPC. Measured channels come from ``sensors.channels``."""

    type: Literal["output_mpc"] = "output_mpc"
    R: Weight = 1.0
    """input weight: a number (times the identity) or {u1..u4: weight, scale: rest}"""
    tracked: list[str] = Field(
        default_factory=lambda: ["x", "y", "z", "alpha"],
        description="outputs the target selector puts on the reference",
    )
    disturbance_model: Literal["wind_force", "position_offset", "none"] = Field(
        "wind_force",
        description="wind_force: d = (Fx, Fy) in N on the vehicle (physical); "
        "position_offset: the paper's offset on x, y; none: no disturbance states",
    )
    kalman_Q: AugmentedWeight = Field(1.0, description="process noise covariance (diagonal) over states and d_x, d_y")
    kalman_R: Weight = Field(1.0, description="measurement noise covariance (diagonal) by channel")
    soft_weight: PositiveFloat = 1e6
    """weight of the exact L1 penalty that softens the state constraints"""
    prediction_model: Literal["nonlinear", "linear"] | None = Field(
        None,
        description="the model the Kalman filter predicts with, and the estimate is predicted through the "
        "commands in flight with: nonlinear (the rigid-body and pendulum equations, RK4; "
        "~0.1-0.3 ms per control period predicted) or linear (the hover model, whose yaw-0, "
        "small-angle kinematics lose the unmeasured yaw and climb rates when the vehicle tilts on "
        "both axes: a 1 m diagonal step fell at 10 Hz with 200 ms latency); default: nonlinear, "
        "or linear when the controllers' model has a pivot offset (the nonlinear model has none)",
    )

    @field_validator("tracked")
    @classmethod
    def _tracked(cls, v):
        return STATES.known(v)


@register("output_mpc", config=OutputMPCConfig)
def build_output_mpc(cfg: OutputMPCConfig, ctx: DesignContext) -> OutputMPC:
    from quadpend.controllers.models.disturbance import (
        AugmentedModel,
        disturbance_input,
        disturbance_output,
        output_matrix,
    )

    model = hover_design_model(cfg, ctx)
    C = output_matrix(ctx.channels, model.n)
    if cfg.disturbance_model == "none":
        Bd, Cd = np.zeros((model.n, 0)), np.zeros((C.shape[0], 0))
    else:
        Bd = disturbance_input(ctx.params, model, cfg.disturbance_model)
        Cd = disturbance_output(ctx.channels, cfg.disturbance_model)
    nd = Bd.shape[1]
    aug = AugmentedModel(model.A, model.B, Bd, C, Cd, ctx.channels)
    if isinstance(cfg.kalman_R, dict):
        unknown = [k for k in cfg.kalman_R if k != "scale" and k not in ctx.channels]
        if unknown:
            raise ValueError(f"kalman_R names {unknown}, which are not measured channels ({', '.join(ctx.channels)})")
    aug_names = STATES.names + AUGMENTED.names[_NX : _NX + nd]
    Qnamed = (
        weight_matrix(cfg.kalman_Q, Layout(aug_names, "state"))
        if isinstance(cfg.kalman_Q, dict)
        else float(cfg.kalman_Q) * np.eye(_NX + nd)
    )
    # motor-thrust states (with the lag model) follow the known applied inputs: (almost) no process
    # noise; 1e-12 N^2 keeps the Riccati solver's balancing away from an exactly zero block
    keep = list(range(_NX)) + list(range(model.n, model.n + nd))
    Qkf = np.diag(np.full(model.n + nd, 1e-12))
    Qkf[np.ix_(keep, keep)] = Qnamed
    Rkf = weight_matrix(cfg.kalman_R, Layout(ctx.channels, "channel"))
    prediction = cfg.prediction_model or ("linear" if ctx.params.pivot_offset_m else "nonlinear")
    propagator = (
        NonlinearPropagator(aug, ctx.params, ctx.ctrl_dt_s, cfg.disturbance_model == "wind_force")
        if prediction == "nonlinear"
        else LinearPropagator(aug)
    )
    est = KalmanEstimator(aug, Qkf, Rkf, propagator)

    Qm, Rm, gain, P = cost_design(cfg, model)
    names, b = ctx.constrained_states()
    idx = STATES.indices(names)
    qp = PredictionQP(
        model.A,
        model.B,
        Qm,
        Rm,
        P,
        horizon_steps(cfg, ctx.ctrl_dt_s),
        gain.K,
        ctx.u_lower_N,
        ctx.u_upper_N,
        idx,
        -b,
        b,
        soft_weight=cfg.soft_weight,
        solver=cfg.solver,
    )
    H = np.zeros((len(cfg.tracked), model.n))
    for i, n in enumerate(cfg.tracked):
        H[i, STATES.index(n)] = 1.0
    # tracked outputs' disturbance offsets: the rows of C_d of the tracked channels (0 if unmeasured)
    Hd = np.array([Cd[ctx.channels.index(n)] if n in ctx.channels else np.zeros(nd) for n in cfg.tracked]).reshape(
        len(cfg.tracked), nd
    )
    ots = TargetSelector(model.A, model.B, Bd, H, Hd, ctx.u_lower_N, ctx.u_upper_N, idx, -b, b)
    unit = "N" if cfg.disturbance_model == "wind_force" else "m"
    pipeline = ctx.pipeline(LinearModel(aug.Aa, aug.Ba, ctx.ctrl_dt_s), cfg.compensate_latency, model.n + nd)
    return OutputMPC(
        est,
        ots,
        qp,
        STATES.indices(cfg.tracked),
        ctx.u_lower_N,
        ctx.u_upper_N,
        -b,
        b,
        unit,
        pipeline,
        cfg.max_yaw_error_rad,
    )
