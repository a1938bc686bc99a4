"""The controller registry: a plain dict from a scenario's ``controller.type`` to a config schema and
a factory ``build(config, DesignContext) -> Controller``. Register new controllers with
:func:`register`; an unknown name raises an error listing the available ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Optional, Union

import numpy as np

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, PositiveInt, StrictBool, field_validator

from quadpend.core.interface import Controller, PassThroughEstimator
from quadpend.controllers.design import DesignContext, cost_design, horizon_steps, weight_matrix
from quadpend.controllers.feedback import HoverFeedback
from quadpend.controllers.linear_model import LinearModel
from quadpend.controllers.lqr import LQRController
from quadpend.controllers.mpc import RegulationMPC
from quadpend.controllers.qp import SPARSE_SOLVERS, PredictionQP, SparseQP
from quadpend.core.layout import INPUTS, STATES, Layout

Weight = Union[float, dict[str, float]]
AUGMENTED = Layout(STATES.names + ("d_x", "d_y"), "state or disturbance")


def _check_weight(w: Weight, layout: Layout) -> Weight:
    if isinstance(w, dict):
        for k, v in w.items():
            if k != "scale" and k not in layout:
                raise ValueError(f"unknown {layout.kind} {k!r}; known: scale, {', '.join(layout.names)}")
            if v < 0:
                raise ValueError(f"weight {k!r} must be >= 0, got {v}")
    elif w < 0:
        raise ValueError(f"weight must be >= 0, got {w}")
    return w


class ControllerConfig(BaseModel):
    """Fields shared by every controller config."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    model_coupling: bool = Field(True, description="design on the hover model with pendulum-mass coupling")
    model_motor_lag: Optional[StrictBool] = Field(
        None, description="design on the model with the motor lag (4 rotor-thrust states, open-loop "
                          "tracked from the commands); default: on when the plant has motor_tau_s > 0")
    compensate_latency: StrictBool = Field(
        True, description="predict the state through the commands in flight (timing.latency_steps) and "
                          "feed the estimator the applied inputs; false: a design blind to the delay")
    max_yaw_error_rad: PositiveFloat = Field(
        0.5, allow_inf_nan=False,
        description="the yaw error the design acts on is limited to +-this (rad), so a large turn runs at a "
                    "bounded yaw rate: the hover model assumes a slow heading change (turns of 2-3 rad while "
                    "translating made aggressive tunings fall)")


class LQRConfig(ControllerConfig):
    """Discrete LQR on the hover model; the runner clips its command to the thrust band."""

    type: Literal["lqr"] = "lqr"
    Q: Weight = 10.0
    R: Weight = 0.1

    @field_validator("Q")
    @classmethod
    def _q(cls, v):
        return _check_weight(v, STATES)

    @field_validator("R")
    @classmethod
    def _r(cls, v):
        return _check_weight(v, INPUTS)


class SaturatedLQRConfig(LQRConfig):
    """The paper's "constrained LQR": LQR whose command is saturated to the thrust band."""

    type: Literal["saturated_lqr"] = "saturated_lqr"
    saturation: Literal["clip", "scale"] = "clip"


def _hover_model(cfg: ControllerConfig, ctx: DesignContext):
    """The discrete design model of a hover controller (16 states, or 20 with the motor lag)."""
    return ctx.discrete_model(cfg.model_coupling, ctx.motor_lag(cfg.model_motor_lag))


def _front(cfg: ControllerConfig, ctx: DesignContext, model) -> HoverFeedback:
    return HoverFeedback(PassThroughEstimator(ctx.channels), ctx.pipeline(model, cfg.compensate_latency),
                         cfg.max_yaw_error_rad)


def _build_lqr(cfg: LQRConfig, ctx: DesignContext) -> Controller:
    model = _hover_model(cfg, ctx)
    gain = cost_design(cfg, model)[2]
    front = _front(cfg, ctx, model)
    if isinstance(cfg, SaturatedLQRConfig):
        return LQRController(gain, front, (ctx.u_lower_N, ctx.u_upper_N), cfg.saturation)
    return LQRController(gain, front)


class MPCConfig(ControllerConfig):
    """Regulation MPC (paper §II-A): cost x'Qx + u'Ru over ``horizon`` steps plus x_N' P x_N, inputs
    within the thrust band, the scenario's ``constraints:`` on states (softened, exact penalty)."""

    type: Literal["mpc"] = "mpc"
    horizon: PositiveInt = Field(20, description="prediction horizon in control steps (see horizon_s)")
    horizon_s: Optional[PositiveFloat] = Field(
        None, description="prediction horizon in seconds; overrides horizon: N = ceil(horizon_s / ctrl_dt_s)")
    Q: Weight = 10.0
    R: Weight = 0.1
    terminal_cost: Union[Literal["dare"], PositiveFloat] = Field(
        "dare", description="'dare' (the LQR cost-to-go) or p for P = p I")
    terminal_scale: PositiveFloat = Field(1.0, description="beta: the terminal weight is beta * P (paper §III)")
    solver: str = Field("daqp", description="qpsolvers backend")
    formulation: Optional[Literal["condensed", "sparse"]] = Field(
        None, description="default: sparse for osqp/clarabel/piqp/highs/proxqp, condensed otherwise")
    softening: Optional[Literal["slack", "hard_first"]] = Field(
        None, description="slack: exact-penalty slacks in every QP; hard_first: hard QP, the slack QP only "
                          "when it is infeasible (default for sparse: ADMM converges slowly on large penalties)")
    soft_weight: PositiveFloat = Field(1e6, description="exact-penalty weight per unit of state-constraint slack")
    interior_shortcut: bool = Field(True, description="skip the solver when the unconstrained optimum is feasible "
                                                       "(exact: it is then the QP's solution)")
    terminal_constraint: Literal["none", "xf"] = Field(
        "none", description="xf: x_N in X_f (Algorithm 1, cached), softened like the state constraints")

    _q = field_validator("Q")(classmethod(lambda cls, v: _check_weight(v, STATES)))
    _r = field_validator("R")(classmethod(lambda cls, v: _check_weight(v, INPUTS)))

    @field_validator("solver")
    @classmethod
    def _solver(cls, v):
        import qpsolvers
        if v not in qpsolvers.available_solvers:
            raise ValueError(f"QP solver {v!r} is not installed; available: {', '.join(qpsolvers.available_solvers)}")
        return v


def _build_mpc(cfg: MPCConfig, ctx: DesignContext) -> Controller:
    model = _hover_model(cfg, ctx)
    Qm, Rm, gain, P = cost_design(cfg, model)
    names, bounds = ctx.constrained_states()
    terminal = xf = None
    if cfg.terminal_constraint == "xf":
        from quadpend.controllers.sets import terminal_set_for
        if model.n != STATES.size:
            raise ValueError("terminal_constraint: xf is computed on the 16-state model; "
                             "set model_motor_lag: false to use it on a plant with motor lag")
        if not np.allclose(ctx.u_lower_N, -ctx.u_upper_N):
            raise ValueError("terminal_constraint: xf needs a symmetric thrust band")
        if not names:
            raise ValueError("terminal_constraint: xf needs state constraints (the scenario's constraints:)")
        xf = terminal_set_for(model.A - model.B @ gain.K, gain.K, ctx.u_upper_N, STATES.indices(names), bounds,
                              list(STATES.names))
        terminal = (xf.H, xf.h)
    formulation = cfg.formulation or ("sparse" if cfg.solver in SPARSE_SOLVERS else "condensed")
    softening = cfg.softening or ("hard_first" if formulation == "sparse" else "slack")
    cls = SparseQP if formulation == "sparse" else PredictionQP

    def make(soft: bool):
        return cls(model.A, model.B, Qm, Rm, P, horizon_steps(cfg, ctx.ctrl_dt_s), gain.K, ctx.u_lower_N,
                   ctx.u_upper_N, STATES.indices(names), -bounds, bounds, terminal=terminal,
                   soft_weight=cfg.soft_weight, solver=cfg.solver, soft=soft)

    if softening == "slack" or not names:
        qp, fallback = make(True), None
    else:
        qp, fallback = make(False), make(True)
    if not cfg.interior_shortcut:
        qp.interior_shortcut = False
    mpc = RegulationMPC(qp, _front(cfg, ctx, model), fallback)
    mpc.terminal_set = xf
    return mpc


class OutputMPCConfig(ControllerConfig):
    """Output MPC (paper §II-B): Kalman filter with disturbance states, optimal target selection and
    tracking MPC. Measured channels come from ``sensors.channels``."""

    type: Literal["output_mpc"] = "output_mpc"
    horizon: PositiveInt = Field(20, description="prediction horizon in control steps (see horizon_s)")
    horizon_s: Optional[PositiveFloat] = Field(
        None, description="prediction horizon in seconds; overrides horizon: N = ceil(horizon_s / ctrl_dt_s)")
    Q: Weight = 10.0
    R: Weight = 1.0
    terminal_cost: Union[Literal["dare"], PositiveFloat] = "dare"
    terminal_scale: PositiveFloat = 1.0
    tracked: list[str] = Field(default_factory=lambda: ["x", "y", "z", "alpha"],
                               description="outputs the target selector puts on the reference")
    disturbance_model: Literal["wind_force", "position_offset", "none"] = Field(
        "wind_force", description="wind_force: d = (Fx, Fy) in N on the vehicle (physical); "
                                  "position_offset: the paper's offset on x, y; none: no disturbance states")
    kalman_Q: Weight = Field(1.0, description="process noise covariance (diagonal) over states and d_x, d_y")
    kalman_R: Weight = Field(1.0, description="measurement noise covariance (diagonal) by channel")
    solver: str = "daqp"
    soft_weight: PositiveFloat = 1e6

    _q = field_validator("Q")(classmethod(lambda cls, v: _check_weight(v, STATES)))
    _r = field_validator("R")(classmethod(lambda cls, v: _check_weight(v, INPUTS)))
    _kq = field_validator("kalman_Q")(classmethod(lambda cls, v: _check_weight(v, AUGMENTED)))

    @field_validator("tracked")
    @classmethod
    def _tracked(cls, v):
        for n in v:
            if n not in STATES:
                raise ValueError(f"unknown state {n!r}; known: {', '.join(STATES.names)}")
        return v


def _build_output_mpc(cfg: OutputMPCConfig, ctx: DesignContext) -> Controller:
    from quadpend.controllers.disturbance_model import AugmentedModel, disturbance_input, disturbance_output, output_matrix
    from quadpend.controllers.estimators import KalmanEstimator
    from quadpend.controllers.output_mpc import OutputMPC
    from quadpend.controllers.targets import TargetSelector

    model = _hover_model(cfg, ctx)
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
    aug_names = STATES.names + AUGMENTED.names[16:16 + nd]
    Qnamed = weight_matrix(cfg.kalman_Q, Layout(aug_names, "state")) if isinstance(cfg.kalman_Q, dict) else \
        float(cfg.kalman_Q) * np.eye(16 + nd)
    # motor-thrust states (with the lag model) follow the known applied inputs: (almost) no process
    # noise; 1e-12 N^2 keeps the Riccati solver's balancing away from an exactly zero block
    keep = list(range(16)) + list(range(model.n, model.n + nd))
    Qkf = np.diag(np.full(model.n + nd, 1e-12))
    Qkf[np.ix_(keep, keep)] = Qnamed
    Rkf = weight_matrix(cfg.kalman_R, Layout(ctx.channels, "channel"))
    est = KalmanEstimator(aug, Qkf, Rkf)

    Qm, Rm, gain, P = cost_design(cfg, model)
    names, b = ctx.constrained_states()
    idx = STATES.indices(names)
    qp = PredictionQP(model.A, model.B, Qm, Rm, P, horizon_steps(cfg, ctx.ctrl_dt_s), gain.K, ctx.u_lower_N,
                      ctx.u_upper_N, idx, -b, b, soft_weight=cfg.soft_weight, solver=cfg.solver)
    H = np.zeros((len(cfg.tracked), model.n))
    for i, n in enumerate(cfg.tracked):
        H[i, STATES.index(n)] = 1.0
    # tracked outputs' disturbance offsets: the rows of C_d of the tracked channels (0 if unmeasured)
    Hd = np.array([Cd[ctx.channels.index(n)] if n in ctx.channels else np.zeros(nd) for n in cfg.tracked]).reshape(len(cfg.tracked), nd)
    ots = TargetSelector(model.A, model.B, Bd, H, Hd, ctx.u_lower_N, ctx.u_upper_N, idx, -b, b)
    unit = "N" if cfg.disturbance_model == "wind_force" else "m"
    pipeline = ctx.pipeline(LinearModel(aug.Aa, aug.Ba, ctx.ctrl_dt_s), cfg.compensate_latency, model.n + nd)
    return OutputMPC(est, ots, qp, STATES.indices(cfg.tracked), ctx.u_lower_N, ctx.u_upper_N, -b, b, unit, pipeline,
                     cfg.max_yaw_error_rad)


class AdaptiveMPCConfig(ControllerConfig):
    """Adaptive MPC on the scenario's circle reference (paper §II-C): the prediction model is the
    C-frame linearisation about the current (R, Omega), rotor thrusts as inputs, cached on a grid."""

    type: Literal["adaptive_mpc"] = "adaptive_mpc"
    horizon: PositiveInt = Field(20, description="prediction horizon in control steps (see horizon_s)")
    horizon_s: Optional[PositiveFloat] = Field(
        None, description="prediction horizon in seconds; overrides horizon: N = ceil(horizon_s / ctrl_dt_s)")
    Q: Weight = 15.0
    R: Weight = 0.8
    terminal_cost: Union[Literal["dare"], PositiveFloat] = Field(
        "dare", description="'dare': per (R, Omega) design the DARE of its (A, B, Q, R), the LQR cost-to-go, so "
                            "N = 20 steps suffice at 10-100 Hz; p: P = p I (the paper: 20 I, which needs a horizon "
                            "of ~2 s: it falls at 50 Hz with N = 20)")
    adaptive: bool = Field(True, description="false: keep the model of the initial (R, Omega)")
    quantum_R_m: PositiveFloat = 0.01
    quantum_omega_radps: PositiveFloat = 0.005
    precompute: bool = Field(False, description="build every (R, Omega) design the schedule visits at start-up, "
                                                "so no control step pays for a re-linearisation")
    solver: str = "daqp"
    latency_predictor: Literal["linear", "nonlinear"] = Field(
        "linear", description="advance the state through the commands in flight with the current design's "
                              "linear model, or with the nonlinear model (RK4; at 10 Hz with one period of "
                              "latency the linear one falls from Omega ~ 3.3-3.7 rad/s, the nonlinear one "
                              "holds up to 4.17 rad/s; ~4 ms per step at 10 Hz instead of 0.2 ms)")

    _q = field_validator("Q")(classmethod(lambda cls, v: _check_weight(v, STATES)))
    _r = field_validator("R")(classmethod(lambda cls, v: _check_weight(v, INPUTS)))


def _build_adaptive(cfg: AdaptiveMPCConfig, ctx: DesignContext) -> Controller:
    from quadpend.controllers.adaptive_mpc import AdaptiveCircleMPC
    from quadpend.core import schedule

    if ctx.circle is None:
        raise ValueError("adaptive_mpc needs a circle reference (references.circle)")
    c = ctx.circle
    t0 = max(0.0, c.start_s)
    initial = (float(schedule.evaluate(c.radius_m, 0.0)), float(schedule.evaluate(c.omega_radps, t0)) if c.start_s <= 0 else 0.0)
    Qm, Rm = weight_matrix(cfg.Q, STATES), weight_matrix(cfg.R, INPUTS)
    N = horizon_steps(cfg, ctx.ctrl_dt_s)
    ctrl = AdaptiveCircleMPC(ctx.params, ctx.ctrl_dt_s, Qm, Rm, cfg.terminal_cost, N,
                             PassThroughEstimator(ctx.channels), cfg.adaptive,
                             (cfg.quantum_R_m, cfg.quantum_omega_radps), initial, ctx.max_pendulum_angle_deg, cfg.solver,
                             ctx.u_lower_N, ctx.u_upper_N, ctx.motor_lag(cfg.model_motor_lag),
                             ctx.latency_steps if cfg.compensate_latency else 0, cfg.latency_predictor,
                             ctx.u_initial_N)
    ctrl.design(*initial)  # build the first model now: errors surface at build time
    if cfg.adaptive:  # every circle of the schedule must have a nominal inside the band (sampled + breakpoints)
        t = [np.linspace(0.0, ctx.duration_s, 41)]
        for sch in (c.radius_m, c.omega_radps):
            if hasattr(sch, "ramp"):
                t.append([sch.ramp.t0_s, sch.ramp.t1_s])
            elif hasattr(sch, "steps"):
                t.append([ts for ts, _ in sch.steps])
        t = np.clip(np.unique(np.concatenate(t + [[c.start_s]])), 0.0, ctx.duration_s)
        Rs = np.broadcast_to(schedule.evaluate(c.radius_m, t), t.shape)
        Oms = np.broadcast_to(schedule.evaluate(c.omega_radps, t), t.shape) * (t >= c.start_s)
        for key in sorted({ctrl._key(float(R_), float(O_)) for R_, O_ in zip(Rs, Oms)}):
            ctrl.check(key[0] * cfg.quantum_R_m, key[1] * cfg.quantum_omega_radps)
    if cfg.precompute and cfg.adaptive:
        t = np.arange(0.0, ctx.duration_s + ctx.ctrl_dt_s, ctx.ctrl_dt_s)
        Rs = schedule.evaluate(c.radius_m, t)
        Oms = schedule.evaluate(c.omega_radps, t) * (t >= c.start_s)
        for R_, Om_ in zip(np.atleast_1d(Rs), np.atleast_1d(Oms)):
            ctrl.design(float(R_), float(Om_))
    return ctrl


@dataclass(frozen=True)
class Entry:
    config: type[ControllerConfig]
    build: Callable[[ControllerConfig, DesignContext], Controller]


REGISTRY: dict[str, Entry] = {
    "lqr": Entry(LQRConfig, _build_lqr),
    "saturated_lqr": Entry(SaturatedLQRConfig, _build_lqr),
    "mpc": Entry(MPCConfig, _build_mpc),
    "output_mpc": Entry(OutputMPCConfig, _build_output_mpc),
    "adaptive_mpc": Entry(AdaptiveMPCConfig, _build_adaptive),
}


class UnknownControllerError(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


def get(name: str) -> Entry:
    try:
        return REGISTRY[name]
    except KeyError:
        raise UnknownControllerError(
            f"unknown controller {name!r}; available: {', '.join(sorted(REGISTRY))}"
        ) from None


def register(name: str, config: type[ControllerConfig], build: Callable) -> None:
    """Add a controller type (its config must have ``type: Literal[name]``)."""
    REGISTRY[name] = Entry(config, build)


def build(cfg: ControllerConfig, ctx: DesignContext) -> Controller:
    return get(cfg.type).build(cfg, ctx)  # type: ignore[attr-defined]


__all__ = ["REGISTRY", "register", "get", "build", "ControllerConfig", "LQRConfig", "SaturatedLQRConfig", "MPCConfig", "OutputMPCConfig", "AdaptiveMPCConfig"]
