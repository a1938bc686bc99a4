"""LQR by the discrete algebraic Riccati equation, and the paper's "constrained" (saturated) LQR."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg

from quadpend.controllers.config import HoverDesign
from quadpend.controllers.design import DesignContext, cost_design, hover_design_model
from quadpend.controllers.feedback import HoverFeedback
from quadpend.controllers.linear_model import LinearModel
from quadpend.controllers.registry import register
from quadpend.core.interface import Command, Measurement, ReferenceSample


@dataclass(frozen=True)
class LQRGain:
    """``u = -K x`` with ``K`` (4, 16) and ``P`` (16, 16) the DARE solution (cost ``x' P x``)."""

    K: np.ndarray
    P: np.ndarray


def dlqr(model: LinearModel, Q: np.ndarray, R: np.ndarray) -> LQRGain:
    """Infinite-horizon discrete LQR for ``x+ = A x + B u`` with stage cost ``x'Qx + u'Ru``."""
    if model.dt_s is None:
        raise ValueError("dlqr needs a discrete model (see quadpend.controllers.linear_model.discretize)")
    A, B = model.A, model.B
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return LQRGain(K, P)


def saturate(u: np.ndarray, lower: np.ndarray, upper: np.ndarray, mode: str) -> np.ndarray:
    """Saturate ``u`` to [lower, upper]: ``clip`` per rotor, or ``scale`` the whole vector (keeps its
    direction; needs lower < 0 < upper)."""
    if mode == "clip":
        return np.clip(u, lower, upper)
    ratio = np.max(np.maximum(u / upper, u / lower))  # > 1 when outside the box
    return u / ratio if ratio > 1.0 else u


class LQRController:
    """State feedback ``u = -K e`` on the error ``e`` of :class:`~quadpend.controllers.feedback.HoverFeedback`
    (yaw frame, motor thrusts when modelled, predicted through the latency), optionally saturated."""

    def __init__(self, gain: LQRGain, front: HoverFeedback,
                 band_N: tuple[np.ndarray, np.ndarray] | None = None, saturation: str = "clip"):
        self.gain = gain
        self.front = front
        self.band_N = band_N
        self.saturation = saturation

    def reset(self) -> None:
        self.front.reset()

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        x_hat, e = self.front.error(meas, ref)
        u = -self.gain.K @ e
        if self.band_N is not None:
            u = saturate(u, self.band_N[0], self.band_N[1], self.saturation)
        self.front.commit(u)
        return Command(u, x_hat=x_hat)


class LQRConfig(HoverDesign):
    """Discrete LQR on the hover model; the runner clips its command to the thrust band."""

    type: Literal["lqr"] = "lqr"


class SaturatedLQRConfig(HoverDesign):
    """The paper's "constrained LQR": LQR whose command is saturated to the thrust band."""

    type: Literal["saturated_lqr"] = "saturated_lqr"
    saturation: Literal["clip", "scale"] = "clip"


@register("lqr", config=LQRConfig)
@register("saturated_lqr", config=SaturatedLQRConfig)
def build_lqr(cfg: LQRConfig | SaturatedLQRConfig, ctx: DesignContext) -> LQRController:
    model = hover_design_model(cfg, ctx)
    gain = cost_design(cfg, model)[2]
    front = HoverFeedback.for_design(cfg, ctx, model)
    if isinstance(cfg, SaturatedLQRConfig):
        return LQRController(gain, front, (ctx.u_lower_N, ctx.u_upper_N), cfg.saturation)
    return LQRController(gain, front)
