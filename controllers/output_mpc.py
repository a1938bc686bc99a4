"""Output MPC with disturbance estimation and optimal target selection (paper §II-B, eqs. 15-18).

Each step: the Kalman filter estimates (x, d) from the measurements and the previous input; the
target selector finds (x_r, u_r) that put the tracked outputs on the reference given d_hat; the
shared QP builder then solves the tracking problem (18) in deviations ``x - x_r``, ``u - u_r`` with
the constraints shifted accordingly.
"""

from __future__ import annotations

import numpy as np

from controllers.base import Command, Measurement, ReferenceSample
from controllers.estimators import KalmanEstimator
from controllers.mpc import SLACK_ACTIVE
from controllers.qp import PredictionQP
from controllers.targets import TargetSelector


class OutputMPC:
    """Offset-free tracking MPC on estimated states. Diagnostics: ``x_hat`` (16,), ``d_hat`` (n_d,),
    ``x_target`` (16,), ``u_target`` (4,), ``ots_infeasible``, ``solve_ms``, ``slack_max``,
    ``slack_active``, ``qp_failed``."""

    def __init__(self, estimator: KalmanEstimator, targets: TargetSelector, qp: PredictionQP,
                 tracked_idx: list[int], u_lower: np.ndarray, u_upper: np.ndarray,
                 x_lower: np.ndarray, x_upper: np.ndarray, d_unit: str):
        self.estimator, self.targets, self.qp = estimator, targets, qp
        self.tracked_idx = np.asarray(tracked_idx, int)
        self.u_lower, self.u_upper = u_lower, u_upper
        self.x_lower, self.x_upper = x_lower, x_upper
        self.d_key = f"d_hat_{d_unit}"
        self.reset()

    def reset(self) -> None:
        self.estimator.reset()
        self._u_prev = np.zeros(len(self.u_lower))

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        x_hat, d_hat = self.estimator.update(meas, self._u_prev)
        tgt = self.targets.solve(d_hat, ref.x_ref[self.tracked_idx])
        idx = self.qp.state_idx
        self.qp.set_bounds(self.u_lower - tgt.u_r, self.u_upper - tgt.u_r,
                           self.x_lower - tgt.x_r[idx], self.x_upper - tgt.x_r[idx])
        sol = self.qp.solve(x_hat - tgt.x_r)
        u = np.clip(tgt.u_r + sol.u0, self.u_lower, self.u_upper)
        self._u_prev = u
        slack = float(np.max(sol.slack)) if sol.slack.size and sol.ok else 0.0
        return Command(u, {
            "x_hat": x_hat, self.d_key: d_hat, "x_target": tgt.x_r, "u_target": tgt.u_r,
            "ots_infeasible": float(not tgt.feasible), "solve_ms": sol.solve_s * 1e3,
            "slack_max": slack, "slack_active": float(slack > SLACK_ACTIVE), "qp_failed": float(not sol.ok),
        })
