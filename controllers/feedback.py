"""The front end every hover state-feedback controller shares: from a measurement and a setpoint to
the error its design acts on, and back to the queue of commands in flight.

Per step: the full-state measurement (``PassThroughEstimator``) minus the setpoint, turned into the
yaw frame of the current heading with the yaw error wrapped and limited (:func:`quadpend.controllers.models.frames.yaw_error`),
the modelled motor thrusts appended when the design includes the motor lag, and that state predicted
through the commands still in flight to the instant the new command reaches the motors
(:class:`quadpend.controllers.models.actuation.CommandPipeline`). ``commit`` queues the command that was sent.

:class:`NonlinearFeedback` is the same front end for a controller whose model has the heading in its
dynamics (the NMPC): its state is in the frame of the (limited) reference heading, and the commands in
flight are predicted on that controller's own nonlinear step.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from quadpend.controllers.models.actuation import CommandPipeline
from quadpend.controllers.models.frames import ALPHA, reference_heading_frame, yaw_error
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
        return x_hat, self.predict(e)

    def predict(self, e: np.ndarray) -> np.ndarray:
        """The error ``e`` (n,) predicted through the commands in flight on the design model (a
        controller with its own model overrides this: the NMPC predicts on the nonlinear one)."""
        return self.pipeline.predict(e)

    def commit(self, u_N: np.ndarray) -> None:
        """Queue the command that was sent (deviations, N)."""
        self.pipeline.push(u_N)


class NonlinearFeedback(HoverFeedback):
    """:class:`HoverFeedback` for a model with the heading in its dynamics.

    The error is expressed in the frame of the reference heading (as limited by ``max_yaw_error_rad``:
    :func:`~quadpend.controllers.models.frames.reference_heading_frame`), where the vehicle's heading
    is the yaw error itself, and predicted through the commands in flight with ``step(x, u) -> x+``
    (the controller's own discrete model: (n,), (4,) -> (n,)). After :meth:`error`, ``heading_rad``
    is that frame's heading in the world (rad): what a controller needs to carry a plan from one
    step's frame into the next.
    """

    def __init__(
        self,
        estimator: PassThroughEstimator,
        pipeline: CommandPipeline,
        max_yaw_error_rad: float,
        step: Callable[[np.ndarray, np.ndarray], np.ndarray],
    ):
        super().__init__(estimator, pipeline, max_yaw_error_rad)
        self.step = step
        self.heading_rad = 0.0
        self._e_alpha = 0.0

    def error(self, meas: Measurement, ref: ReferenceSample) -> tuple[np.ndarray, np.ndarray]:
        """(x_hat (16,) world frame, error (n,) in the frame of the reference heading, predicted)."""
        x_hat, e = super().error(meas, ref)
        self.heading_rad = float(x_hat[ALPHA]) - self._e_alpha
        return x_hat, e

    def predict(self, e: np.ndarray) -> np.ndarray:
        self._e_alpha = float(e[ALPHA])
        x = reference_heading_frame(e)
        for u in self.pipeline.pending:
            x = self.step(x, u)
        return x
