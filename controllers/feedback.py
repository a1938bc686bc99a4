"""The front end every hover state-feedback controller shares: from a measurement and a setpoint to
the error its design acts on, and back to the queue of commands in flight.

Per step: the full-state measurement (``PassThroughEstimator``) minus the setpoint, turned into the
yaw frame of the current heading with the yaw error wrapped and limited (:func:`quadpend.controllers.models.frames.yaw_error`),
the modelled motor thrusts appended when the design includes the motor lag, and that state predicted
through the commands still in flight to the instant the new command reaches the motors
(:class:`quadpend.controllers.models.actuation.CommandPipeline`). ``commit`` queues the command that was sent.
"""

from __future__ import annotations

import numpy as np

from quadpend.controllers.models.actuation import CommandPipeline
from quadpend.controllers.models.frames import yaw_error
from quadpend.core.interface import Measurement, PassThroughEstimator, ReferenceSample


class HoverFeedback:
    def __init__(self, estimator: PassThroughEstimator, pipeline: CommandPipeline, max_yaw_error_rad: float = np.inf):
        self.estimator = estimator
        self.pipeline = pipeline
        self.max_yaw_error_rad = max_yaw_error_rad

    @classmethod
    def for_design(cls, cfg, ctx, model) -> HoverFeedback:
        """The front of a :class:`~quadpend.controllers.config.HoverDesign` config on ``model`` (its
        discrete design model) in the :class:`~quadpend.controllers.design.context.DesignContext` ``ctx``."""
        return cls(
            PassThroughEstimator(ctx.channels), ctx.pipeline(model, cfg.compensate_latency), cfg.max_yaw_error_rad
        )

    def reset(self) -> None:
        self.estimator.reset()
        self.pipeline.reset()

    def error(self, meas: Measurement, ref: ReferenceSample) -> tuple[np.ndarray, np.ndarray]:
        """(x_hat (16,) world frame, error (n,) in the yaw frame, predicted to when the command lands)."""
        x_hat = self.estimator.update(meas)
        e = self.pipeline.augment(yaw_error(x_hat, ref.x_ref, self.max_yaw_error_rad))
        return x_hat, self.pipeline.predict(e)

    def commit(self, u_N: np.ndarray) -> None:
        """Queue the command that was sent (deviations, N)."""
        self.pipeline.push(u_N)
