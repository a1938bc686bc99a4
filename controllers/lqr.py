"""LQR by the discrete algebraic Riccati equation, and the paper's "constrained" (saturated) LQR."""

from __future__ import annotations

from typing import Literal

import numpy as np

from quadpend.controllers.config import HoverDesign
from quadpend.controllers.design.context import DesignContext, cost_design, hover_design_model
from quadpend.controllers.design.gains import LQRGain
from quadpend.controllers.feedback import HoverFeedback
from quadpend.controllers.registry import register
from quadpend.core.interface import Command, Measurement, ReferenceSample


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

    def __init__(
        self,
        gain: LQRGain,
        front: HoverFeedback,
        band_N: tuple[np.ndarray, np.ndarray] | None = None,
        saturation: str = "clip",
    ):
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
    """clip each rotor to the band, or scale the whole command into it (keeps its direction)"""


@register("lqr", config=LQRConfig)
@register("saturated_lqr", config=SaturatedLQRConfig)
def build_lqr(cfg: LQRConfig | SaturatedLQRConfig, ctx: DesignContext) -> LQRController:
    model = hover_design_model(cfg, ctx)
    gain = cost_design(cfg, model)[2]
    front = HoverFeedback.for_design(cfg, ctx, model)
    if isinstance(cfg, SaturatedLQRConfig):
        return LQRController(gain, front, (ctx.u_lower_N, ctx.u_upper_N), cfg.saturation)
    return LQRController(gain, front)
