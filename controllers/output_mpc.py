"""Output MPC with disturbance estimation and optimal target selection (paper §II-B, eqs. 15-18).

Each step: the Kalman filter estimates (x, d) from the measurements and the previous input; the
target selector finds (x_r, u_r) that put the tracked outputs on the reference given d_hat; the
shared QP builder then solves the tracking problem (18) in deviations ``x - x_r``, ``u - u_r`` with
the constraints shifted accordingly.
"""

from __future__ import annotations

import numpy as np

from quadpend.controllers.actuation import CommandPipeline
from quadpend.core.interface import Command, Measurement, ReferenceSample
from quadpend.controllers.estimators import KalmanEstimator
from quadpend.controllers.frames import ALPHA, clip_yaw, rotate_pairs, wrap_angle
from quadpend.controllers.mpc import SLACK_ACTIVE
from quadpend.controllers.qp import PredictionQP
from quadpend.controllers.targets import TargetSelector


class OutputMPC:
    """Offset-free tracking MPC on estimated states. Diagnostics: ``x_hat`` (16,), ``d_hat`` (n_d,),
    ``x_target`` (16,), ``u_target`` (4,), ``ots_infeasible``, ``solve_ms``, ``slack_max``,
    ``slack_active``, ``qp_failed`` (estimates and targets reported in the world frame).

    The filter, the target selection and the QP work in the yaw frame of the filter's heading (see
    :class:`~quadpend.controllers.estimators.KalmanEstimator`); the reference is turned into it and its yaw
    taken the short way round, at most ``max_yaw_error_rad`` ahead of the estimate. With latency, the filter is told the input the plant applied and the
    estimate is predicted through the commands in flight (``pipeline``, on the augmented model, the
    disturbance held constant) before target selection and the QP.
    """

    def __init__(self, estimator: KalmanEstimator, targets: TargetSelector, qp: PredictionQP,
                 tracked_idx: list[int], u_lower: np.ndarray, u_upper: np.ndarray,
                 x_lower: np.ndarray, x_upper: np.ndarray, d_unit: str, pipeline: CommandPipeline,
                 max_yaw_error_rad: float = np.inf):
        self.estimator, self.targets, self.qp = estimator, targets, qp
        self.tracked_idx = np.asarray(tracked_idx, int)
        self.u_lower, self.u_upper = u_lower, u_upper
        self.x_lower, self.x_upper = x_lower, x_upper
        self.d_key = f"d_hat_{d_unit}"
        self.pipeline = pipeline
        self.max_yaw_error_rad = max_yaw_error_rad
        self.n = estimator.n
        self.reset()

    def reset(self) -> None:
        self.estimator.reset()
        self.pipeline.reset()

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        est = self.estimator
        x_now, d_now = est.update(meas, self.pipeline.applied)
        psi = est.psi
        xa = self.pipeline.predict(np.concatenate([x_now, d_now]))
        x_hat, d_hat = xa[:self.n], xa[self.n:]
        r = rotate_pairs(ref.x_ref, psi)
        r[ALPHA] = x_hat[ALPHA] - clip_yaw(wrap_angle(x_hat[ALPHA] - ref.x_ref[ALPHA]), self.max_yaw_error_rad)
        tgt = self.targets.solve(d_hat, r[self.tracked_idx])
        idx = self.qp.state_idx
        self.qp.set_bounds(self.u_lower - tgt.u_r, self.u_upper - tgt.u_r,
                           self.x_lower - tgt.x_r[idx], self.x_upper - tgt.x_r[idx])
        sol = self.qp.solve(x_hat - tgt.x_r)
        u = np.clip(tgt.u_r + sol.u0, self.u_lower, self.u_upper)
        self.pipeline.push(u)
        slack = float(np.max(sol.slack)) if sol.slack.size and sol.ok else 0.0
        d_world = rotate_pairs(d_now, -psi, [(0, 1, 1)]) if d_now.size == 2 else d_now
        return Command(u, {
            "x_hat": rotate_pairs(x_now[:16], -psi), self.d_key: d_world,
            "x_target": rotate_pairs(tgt.x_r[:16], -psi), "u_target": tgt.u_r,
            "ots_infeasible": float(not tgt.feasible), "solve_ms": sol.solve_s * 1e3,
            "slack_max": slack, "slack_active": float(slack > SLACK_ACTIVE), "qp_failed": float(not sol.ok),
        })
