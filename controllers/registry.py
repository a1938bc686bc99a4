"""The controller registry: a plain dict from a scenario's ``controller.type`` to a config schema and
a factory ``build(config, DesignContext) -> Controller``. Register new controllers with
:func:`register`; an unknown name raises an error listing the available ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator

from controllers.base import Controller, PassThroughEstimator
from controllers.design import DesignContext, weight_matrix
from controllers.lqr import LQRController, dlqr
from sim.layout import INPUTS, STATES, Layout

Weight = Union[float, dict[str, float]]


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


def _build_lqr(cfg: LQRConfig, ctx: DesignContext) -> Controller:
    model = ctx.discrete_model(cfg.model_coupling)
    gain = dlqr(model, weight_matrix(cfg.Q, STATES), weight_matrix(cfg.R, INPUTS))
    est = PassThroughEstimator(ctx.channels)
    if isinstance(cfg, SaturatedLQRConfig):
        return LQRController(gain, est, (ctx.u_lower_N, ctx.u_upper_N), cfg.saturation)
    return LQRController(gain, est)


@dataclass(frozen=True)
class Entry:
    config: type[ControllerConfig]
    build: Callable[[ControllerConfig, DesignContext], Controller]


REGISTRY: dict[str, Entry] = {
    "lqr": Entry(LQRConfig, _build_lqr),
    "saturated_lqr": Entry(SaturatedLQRConfig, _build_lqr),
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


__all__ = ["REGISTRY", "register", "get", "build", "ControllerConfig", "LQRConfig", "SaturatedLQRConfig"]
