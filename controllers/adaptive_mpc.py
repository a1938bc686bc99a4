"""Adaptive MPC on a circle of time-varying radius and rate (paper §II-C), rotor thrusts as inputs.

Every step the controller takes (R, Omega, theta) from the reference, maps the state into frame C,
and regulates the deviation from the nominal circle with an MPC whose prediction matrices belong
to the current (R, Omega). Linearisations are cached on a (R, Omega) grid (``quantum``): a cache
miss solves the nominal, linearises, discretises and builds the QP (~tens of ms); a hit costs only
the solve. The non-adaptive variant keeps the model and nominal of the initial (R, Omega).

Per design (one grid point):

* the model is the C-frame deviation model (16 states, inputs = rotor thrusts minus the nominal
  thrusts), with ``motor_lag`` the 4 rotor thrusts ``f1..f4`` appended (20 states, relative to the
  nominal thrusts; :func:`quadpend.controllers.actuation.with_motor_lag`);
* the input bounds are the scenario's band moved to the nominal: per rotor the admissible absolute
  thrust is ``hover + [u_lower, u_upper]``, so the QP bounds are
  ``(hover + u_lower - T_nom, hover + u_upper - T_nom)``; a nominal outside the band raises
  :class:`~quadpend.controllers.circle.CircleError`;
* the terminal weight is ``P = p I`` (the paper: 20 I) or, for ``terminal="dare"``, the DARE solution
  of that design's (A, B, Q, R), i.e. the LQR cost-to-go: the horizon then only has to cover the
  steps on which the band is active, which keeps fast control rates (short horizons in seconds) stable.

The commands in flight (``latency_steps``) and the modelled motor thrusts live in one
:class:`~quadpend.controllers.actuation.CommandPipeline` in hover-deviation coordinates (what the plant is
sent); each step the measured deviation is predicted through the pending commands with the current
design's model, shifted to its nominal (``u - (T_nom - hover)``) (``predictor="linear"``), or with the
nonlinear model of :mod:`quadpend.controllers.nonlinear_model` in the world frame (RK4, substeps <= 10 ms, the
motor lag integrated alongside) and then mapped into C at the phase the command lands
(``predictor="nonlinear"``). The linear prediction's error grows with the deviation (at R = 0.5 m,
Omega = 3.8 rad/s, a 2 cm pendulum offset predicted 0.1 s ahead: 1e-3 linear, 2e-8 nonlinear); at
10 Hz with one period of latency the linear prediction falls from Omega = 3.3 (R = 0.5 m), 3.6
(1 m), 3.7 (0.1 m) and 2.6 rad/s (2 m) on the physical preset, the nonlinear one balances all of
them up to 4.17 rad/s (a step costs ~4 ms instead of 0.2 ms at 10 Hz, 1.1 ms at 50 Hz). At 50 and
100 Hz the two agree.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from typing import Literal, Union

import numpy as np
from pydantic import Field, PositiveFloat

import quadpend.controllers.nonlinear_model as nlm
from quadpend.controllers.actuation import MOTOR_STATES, CommandPipeline, with_motor_lag
from quadpend.controllers.circle import CircleError, Nominal, linearize_C, nominal, world_to_C
from quadpend.controllers.config import InputWeight, PredictiveDesign, StateWeight
from quadpend.controllers.design import DesignContext, horizon_steps, pad_states, weight_matrix
from quadpend.controllers.linear_model import LinearModel, zoh
from quadpend.controllers.lqr import dlqr
from quadpend.controllers.qp import PredictionQP
from quadpend.controllers.registry import register
from quadpend.core import schedule
from quadpend.core.interface import Command, Diagnostic, Measurement, PassThroughEstimator, ReferenceSample
from quadpend.core.layout import INPUTS, STATES
from quadpend.core.params import QuadParams
from quadpend.core.rotations import wrap_angle

_I = {n: STATES.index(n) for n in STATES.names}


@dataclass(frozen=True)
class Design:
    """One cached design: the nominal, the discrete deviation model (n = 16 or 20), the LQR gain,
    the terminal weight, the QP and its input bounds (deviations from the nominal thrusts, N)."""

    nom: Nominal
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    P: np.ndarray
    qp: PredictionQP
    lo: np.ndarray
    hi: np.ndarray


class AdaptiveCircleMPC:
    """Diagnostics per step: ``euler_C`` (yaw, pitch, roll in C, rad), ``p_nominal_m``,
    ``p_actual_m`` (radial pendulum offset in C), ``radial_error_m``, ``altitude_error_m``,
    ``relin_ms`` (0 on a cache hit), ``solve_ms``, ``cache_hit``, ``qp_failed``, ``qp_interior``,
    ``omega_model_radps`` (see :attr:`diagnostics`).

    Args:
        Q, R: (16, 16), (4, 4) stage weights (Q is padded with zeros on the motor states).
        terminal: ``"dare"`` or p (P = p I on the 16 states).
        u_lower, u_upper: (4,) the scenario's thrust band, deviations from hover (N); default the
            parameters' limits.
        motor_lag: design on the 20-state model with the motor lag ``params.motor_tau_s``.
        latency_steps: control periods between computing a command and its reaching the motors.
        predictor: how the state is advanced through the commands in flight: ``"linear"`` (the
            current design's model) or ``"nonlinear"`` (the numpy model, world frame).
    """

    diagnostics = {
        "euler_C": Diagnostic("rad", "vector", ("yaw_C", "pitch_C", "roll_C"), description="attitude in the rotating frame C"),
        "p_nominal_m": Diagnostic("m", description="radial pendulum offset of the nominal circle"),
        "p_actual_m": Diagnostic("m", description="radial pendulum offset in C"),
        "radial_error_m": Diagnostic("m", description="distance from the axis minus the reference radius"),
        "altitude_error_m": Diagnostic("m", description="z minus the reference altitude"),
        "relin_ms": Diagnostic("ms", description="re-linearisation time (0 on a cache hit)"),
        "solve_ms": Diagnostic("ms", description="QP solve time"),
        "cache_hit": Diagnostic(description="1: the (R, Omega) design came from the cache"),
        "qp_failed": Diagnostic(description="1: the QP failed"),
        "qp_interior": Diagnostic(description="1: the unconstrained optimum was feasible"),
        "omega_model_radps": Diagnostic("rad/s", description="the Omega of the design in use"),
    }

    def __init__(self, params: QuadParams, dt_s: float, Q: np.ndarray, R: np.ndarray, terminal,
                 horizon: int, estimator: PassThroughEstimator, adaptive: bool = True,
                 quantum: tuple[float, float] = (0.01, 0.005), initial: tuple[float, float] = (0.0, 0.0),
                 max_pendulum_angle_deg: float = 50.0, solver: str = "daqp",
                 u_lower=None, u_upper=None, motor_lag: bool = False, latency_steps: int = 0,
                 predictor: str = "linear", u_initial=None):
        self.params, self.dt_s, self.N = params, dt_s, horizon
        self.motor_lag = bool(motor_lag)
        if self.motor_lag and not params.motor_tau_s > 0:
            raise ValueError("motor_lag needs params.motor_tau_s > 0")
        self.n = STATES.size + (len(MOTOR_STATES) if self.motor_lag else 0)
        self.Q, self.R = pad_states(np.asarray(Q, float), self.n), np.asarray(R, float)
        if isinstance(terminal, str):
            if terminal != "dare":
                raise ValueError(f"terminal must be 'dare' or a number, got {terminal!r}")
            self.terminal = "dare"
        else:
            self.terminal = float(terminal)
        if predictor not in ("linear", "nonlinear"):
            raise ValueError(f"predictor must be 'linear' or 'nonlinear', got {predictor!r}")
        self.predictor = predictor
        self.estimator = estimator
        self.adaptive = adaptive
        self.quantum = quantum
        self.initial = initial
        self.max_angle = max_pendulum_angle_deg
        self.solver = solver
        self.cache: dict[tuple[int, int], Design] = {}
        self.hover = params.hover_thrust_N
        self.u_lower = np.full(4, params.input_lower_N) if u_lower is None else np.asarray(u_lower, float)
        self.u_upper = np.full(4, params.input_upper_N) if u_upper is None else np.asarray(u_upper, float)
        self.thrust_limits_N = (self.hover + self.u_lower, self.hover + self.u_upper)  # absolute, per rotor
        # the commands in flight and the modelled motor thrusts, in hover-deviation coordinates (the
        # motor lag is the same for every design: f does not depend on x)
        self.pipeline = CommandPipeline.queue_only(dt_s, params.motor_tau_s if self.motor_lag else 0.0,
                                                   latency_steps, self.u_lower, self.u_upper, u_initial)

    def reset(self) -> None:
        self.estimator.reset()
        self.pipeline.reset()

    def _key(self, R: float, Om: float) -> tuple[int, int]:
        return round(R / self.quantum[0]), round(Om / self.quantum[1])

    def check(self, R: float, Om: float) -> Nominal:
        """The nominal of (R, Omega) at the grid point the controller would use; raises
        :class:`CircleError` when it does not exist or its rotor thrusts leave the scenario's band."""
        key = self._key(R, Om)
        return self._nominal(key[0] * self.quantum[0], key[1] * self.quantum[1])

    def _nominal(self, R: float, Om: float) -> Nominal:
        nom = nominal(self.params, R, Om, 0.0, self.max_angle)
        lo_abs, hi_abs = self.thrust_limits_N
        if np.any(nom.thrust_N <= lo_abs) or np.any(nom.thrust_N >= hi_abs):
            raise CircleError(
                f"the circle R = {R:g} m, Omega = {Om:g} rad/s needs rotor thrusts {np.round(nom.thrust_N, 4).tolist()} N, "
                f"outside the actuator band hover + [{self.u_lower.min():.4g}, {self.u_upper.max():.4g}] N = "
                f"[{lo_abs.max():.4g}, {hi_abs.min():.4g}] N per rotor (actuators:)")
        return nom

    def design(self, R: float, Om: float) -> tuple[Design, bool]:
        """(design, cache hit) for the grid point nearest (R, Omega), from the cache or built now."""
        key = self._key(R, Om)
        hit = key in self.cache
        if not hit:
            nom = self._nominal(key[0] * self.quantum[0], key[1] * self.quantum[1])
            A, B = linearize_C(self.params, nom)
            if self.motor_lag:
                lag = with_motor_lag(LinearModel(A, B), self.params.motor_tau_s)
                A, B = lag.A, lag.B
            Ad, Bd = zoh(A, B, self.dt_s)
            gain = dlqr(LinearModel(Ad, Bd, self.dt_s), self.Q, self.R)
            P = gain.P if self.terminal == "dare" else pad_states(self.terminal * np.eye(STATES.size), self.n)
            lo = self.hover + self.u_lower - nom.thrust_N
            hi = self.hover + self.u_upper - nom.thrust_N
            qp = PredictionQP(Ad, Bd, self.Q, self.R, P, self.N, gain.K, lo, hi, solver=self.solver)
            self.cache[key] = Design(nom, Ad, Bd, gain.K, P, qp, lo, hi)
        return self.cache[key], hit

    def _error(self, x: np.ndarray, theta: float, Om: float, R: float, z_ref: float, nom: Nominal):
        """(C-frame state (16,), deviation from the design's nominal (16,)) of the world state ``x``."""
        xc = world_to_C(x, theta, Om)
        e = xc - nom.x
        e[_I["z"]] = xc[_I["z"]] - z_ref
        e[_I["x"]] = xc[_I["x"]] - (R if self.adaptive else nom.R)
        e[_I["alpha"]] = wrap_angle(e[_I["alpha"]])
        return xc, e

    def _predict_world(self, x: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World state and motor thrusts (hover deviations) after the pending commands, by RK4 on
        the nonlinear model (substeps <= 10 ms; the motor lag ``f' = (u - f) / tau`` alongside)."""
        p, tau, hover = self.params, self.params.motor_tau_s, self.hover
        n_sub = max(1, math.ceil(self.dt_s / 0.01 - 1e-9))
        h = self.dt_s / n_sub

        def d(x_, f_, u):
            if self.motor_lag:
                return nlm.derivative(p, x_, hover + f_), (u - f_) / tau
            return nlm.derivative(p, x_, hover + u), f_

        for u in self.pipeline.pending:
            for _ in range(n_sub):
                k1 = d(x, f, u)
                k2 = d(x + h / 2 * k1[0], f + h / 2 * k1[1], u)
                k3 = d(x + h / 2 * k2[0], f + h / 2 * k2[1], u)
                k4 = d(x + h * k3[0], f + h * k3[1], u)
                x = x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                if self.motor_lag:
                    f = f + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        return x, f

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        x = self.estimator.update(meas)
        ex = ref.extras
        R, Om, th = ex.get("radius_m", 0.0), ex.get("omega_radps", 0.0), ex.get("theta_rad", 0.0)
        z_ref = ref.x_ref[_I["z"]]
        t0 = time.perf_counter()
        d, hit = self.design(R, Om) if self.adaptive else self.design(*self.initial)
        relin = 0.0 if hit else time.perf_counter() - t0
        nom = d.nom
        Om_model = Om if self.adaptive else self.initial[1]
        du = nom.thrust_N - self.hover  # this design's input origin in hover-deviation coordinates
        f = self.pipeline.augment(np.zeros(STATES.size))[STATES.size:]  # modelled motor thrusts now (hover deviations)
        xc, e = self._error(x, th, Om, R, z_ref, nom)
        if self.predictor == "nonlinear" and self.pipeline.L:
            x_p, f = self._predict_world(x, f)
            e = self._error(x_p, th + Om * self.dt_s * self.pipeline.L, Om, R, z_ref, nom)[1]
            if self.motor_lag:
                e = np.concatenate([e, f - du])
        else:
            if self.motor_lag:  # the modelled motor thrusts, relative to this design's nominal
                e = np.concatenate([e, f - du])
            for u_h in self.pipeline.pending:  # to the instant the new command reaches the motors
                e = d.A @ e + d.B @ (u_h - du)
        sol = d.qp.solve(e)
        u = np.clip(sol.u0 + du, self.u_lower, self.u_upper)  # the QP's bounds are the band; clip its round-off
        self.pipeline.push(u)
        return Command(u, x_hat=x, info={
            "euler_C": np.array([xc[_I["alpha"]], xc[_I["beta"]], xc[_I["gamma"]]]),
            "p_nominal_m": nom.p0_m, "p_actual_m": xc[_I["r"]], "radial_error_m": xc[_I["x"]] - R,
            "altitude_error_m": xc[_I["z"]] - z_ref, "relin_ms": relin * 1e3, "solve_ms": sol.solve_s * 1e3,
            "cache_hit": float(hit), "qp_failed": float(not sol.ok), "qp_interior": float(sol.interior),
            "omega_model_radps": Om_model,
        })


class AdaptiveMPCConfig(PredictiveDesign):
    """Adaptive MPC on the scenario's circle reference (paper §II-C): the prediction model is the
    C-frame linearisation about the current (R, Omega), rotor thrusts as inputs, cached on a grid."""

    type: Literal["adaptive_mpc"] = "adaptive_mpc"
    Q: StateWeight = 15.0
    R: InputWeight = 0.8
    terminal_cost: Union[Literal["dare"], PositiveFloat] = Field(
        "dare", description="'dare': per (R, Omega) design the DARE of its (A, B, Q, R), the LQR cost-to-go, so "
                            "N = 20 steps suffice at 10-100 Hz; p: P = p I (the paper: 20 I, which needs a horizon "
                            "of ~2 s: it falls at 50 Hz with N = 20)")
    adaptive: bool = Field(True, description="false: keep the model of the initial (R, Omega)")
    quantum_R_m: PositiveFloat = 0.01
    quantum_omega_radps: PositiveFloat = 0.005
    precompute: bool = Field(False, description="build every (R, Omega) design the schedule visits at start-up, "
                                                "so no control step pays for a re-linearisation")
    latency_predictor: Literal["linear", "nonlinear"] = Field(
        "linear", description="advance the state through the commands in flight with the current design's "
                              "linear model, or with the nonlinear model (RK4; at 10 Hz with one period of "
                              "latency the linear one falls from Omega ~ 3.3-3.7 rad/s, the nonlinear one "
                              "holds up to 4.17 rad/s; ~4 ms per step at 10 Hz instead of 0.2 ms)")


def _schedule_times(c, duration_s: float) -> np.ndarray:
    """Sample times covering a circle schedule: 41 over the run plus every ramp/step breakpoint."""
    t = [np.linspace(0.0, duration_s, 41)]
    for sch in (c.radius_m, c.omega_radps):
        if hasattr(sch, "ramp"):
            t.append([sch.ramp.t0_s, sch.ramp.t1_s])
        elif hasattr(sch, "steps"):
            t.append([ts for ts, _ in sch.steps])
    return np.clip(np.unique(np.concatenate(t + [[c.start_s]])), 0.0, duration_s)


@register("adaptive_mpc", config=AdaptiveMPCConfig)
def build_adaptive_mpc(cfg: AdaptiveMPCConfig, ctx: DesignContext) -> AdaptiveCircleMPC:
    if ctx.circle is None:
        raise ValueError("adaptive_mpc needs a circle reference (references.circle)")
    c = ctx.circle
    t0 = max(0.0, c.start_s)
    initial = (float(schedule.evaluate(c.radius_m, 0.0)), float(schedule.evaluate(c.omega_radps, t0)) if c.start_s <= 0 else 0.0)
    Qm, Rm = weight_matrix(cfg.Q, STATES), weight_matrix(cfg.R, INPUTS)
    ctrl = AdaptiveCircleMPC(ctx.params, ctx.ctrl_dt_s, Qm, Rm, cfg.terminal_cost, horizon_steps(cfg, ctx.ctrl_dt_s),
                             PassThroughEstimator(ctx.channels), cfg.adaptive,
                             (cfg.quantum_R_m, cfg.quantum_omega_radps), initial, ctx.max_pendulum_angle_deg, cfg.solver,
                             ctx.u_lower_N, ctx.u_upper_N, ctx.motor_lag(cfg.model_motor_lag),
                             ctx.latency_steps if cfg.compensate_latency else 0, cfg.latency_predictor,
                             ctx.u_initial_N)
    ctrl.design(*initial)  # build the first model now: errors surface at build time
    if cfg.adaptive:  # every circle of the schedule must have a nominal inside the band (sampled + breakpoints)
        t = _schedule_times(c, ctx.duration_s)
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
