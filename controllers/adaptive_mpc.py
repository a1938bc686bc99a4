"""Adaptive MPC on a circle of time-varying radius and rate (paper §II-C), rotor thrusts as inputs.

Every step the controller takes (R, Omega, theta) from the reference, maps the state into frame C,
and regulates the deviation from the nominal circle with an MPC whose prediction matrices belong
to the current (R, Omega). Linearisations are cached on a (R, Omega) grid (``quantum``): a cache
miss solves the nominal, linearises, discretises and builds the QP (~tens of ms); a hit costs only
the solve. The non-adaptive variant keeps the model and nominal of the initial (R, Omega).
"""

from __future__ import annotations

import math
import time

import numpy as np

from controllers.base import Command, Measurement, PassThroughEstimator, ReferenceSample
from controllers.circle import linearize_C, nominal, world_to_C, zoh
from controllers.lqr import dlqr
from controllers.linear_model import LinearModel
from controllers.qp import PredictionQP
from sim.layout import STATES
from sim.params import QuadParams

_I = {n: STATES.index(n) for n in STATES.names}


class AdaptiveCircleMPC:
    """Diagnostics per step: ``euler_C`` (yaw, pitch, roll in C, rad), ``p_nominal_m``,
    ``p_actual_m`` (radial pendulum offset in C), ``radial_error_m``, ``altitude_error_m``,
    ``relin_ms`` (0 on a cache hit), ``solve_ms``, ``cache_hit``, ``qp_failed``."""

    def __init__(self, params: QuadParams, dt_s: float, Q: np.ndarray, R: np.ndarray, P: np.ndarray,
                 horizon: int, estimator: PassThroughEstimator, adaptive: bool = True,
                 quantum: tuple[float, float] = (0.01, 0.005), initial: tuple[float, float] = (0.0, 0.0),
                 max_pendulum_angle_deg: float = 50.0, solver: str = "daqp"):
        self.params, self.dt_s, self.Q, self.R, self.P, self.N = params, dt_s, Q, R, P, horizon
        self.estimator = estimator
        self.adaptive = adaptive
        self.quantum = quantum
        self.initial = initial
        self.max_angle = max_pendulum_angle_deg
        self.solver = solver
        self.cache: dict[tuple[int, int], tuple] = {}
        self.hover = params.hover_thrust_N

    def reset(self) -> None:
        self.estimator.reset()

    def _key(self, R: float, Om: float) -> tuple[int, int]:
        return round(R / self.quantum[0]), round(Om / self.quantum[1])

    def design(self, R: float, Om: float):
        """(nominal, qp) for the grid point nearest (R, Omega), from the cache or built now."""
        key = self._key(R, Om)
        hit = key in self.cache
        if not hit:
            Rq, Oq = key[0] * self.quantum[0], key[1] * self.quantum[1]
            nom = nominal(self.params, Rq, Oq, 0.0, self.max_angle)
            A, B = linearize_C(self.params, nom)
            Ad, Bd = zoh(A, B, self.dt_s)
            K = dlqr(LinearModel(Ad, Bd, self.dt_s), self.Q, self.R).K
            lo = self.params.thrust_min_N - nom.thrust_N
            hi = self.params.thrust_max_N - nom.thrust_N
            qp = PredictionQP(Ad, Bd, self.Q, self.R, self.P, self.N, K, lo, hi, solver=self.solver)
            self.cache[key] = (nom, qp)
        return self.cache[key], hit

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        x = self.estimator.update(meas)
        ex = ref.extras
        R, Om, th = ex.get("radius_m", 0.0), ex.get("omega_radps", 0.0), ex.get("theta_rad", 0.0)
        z_ref = ref.x_ref[_I["z"]]
        t0 = time.perf_counter()
        (nom, qp), hit = self.design(R, Om) if self.adaptive else self.design(*self.initial)
        relin = 0.0 if hit else time.perf_counter() - t0
        Om_model = Om if self.adaptive else self.initial[1]
        xc = world_to_C(x, th, Om)
        e = xc - nom.x
        e[_I["z"]] = xc[_I["z"]] - z_ref
        e[_I["x"]] = xc[_I["x"]] - (R if self.adaptive else nom.R)
        e[_I["alpha"]] = math.remainder(e[_I["alpha"]], 2 * math.pi)
        sol = qp.solve(e)
        thrust = nom.thrust_N + sol.u0
        return Command(thrust - self.hover, {
            "x_hat": x, "euler_C": np.array([xc[_I["alpha"]], xc[_I["beta"]], xc[_I["gamma"]]]),
            "p_nominal_m": nom.p0_m, "p_actual_m": xc[_I["r"]], "radial_error_m": xc[_I["x"]] - R,
            "altitude_error_m": xc[_I["z"]] - z_ref, "relin_ms": relin * 1e3, "solve_ms": sol.solve_s * 1e3,
            "cache_hit": float(hit), "qp_failed": float(not sol.ok), "omega_model_radps": Om_model,
        })
