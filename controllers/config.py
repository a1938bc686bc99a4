"""Controller configs: the base every controller's config extends (user controllers included), and
the fields the shipped hover designs share, defined once.

A config is a frozen pydantic model with ``extra="forbid"``: a misspelt YAML key is an error that
names it, never a silently unused attribute.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    AfterValidator,
    BeforeValidator,
    ConfigDict,
    Field,
    PositiveFloat,
    PositiveInt,
    StrictBool,
    field_validator,
)

from quadpend.core.layout import INPUTS, STATES, Layout
from quadpend.core.schema import RefuseBool

#: A diagonal weight: a scalar (times identity), or {name: value} with an optional ``scale`` entry
#: for the unnamed diagonal (see :func:`quadpend.controllers.design.context.weight_matrix`).
Weight = float | dict[str, float]
#: The 16 states and the two wind-force disturbance states of the output MPC's Kalman filter.
AUGMENTED = Layout((*STATES.names, "d_x", "d_y"), "state or disturbance")


def check_weight(w: Weight, layout: Layout) -> Weight:
    """``w`` if it is >= 0 and names only entries of ``layout`` (or ``scale``); else ValueError."""
    if isinstance(w, dict):
        for k, v in w.items():
            if k != "scale" and k not in layout:
                raise ValueError(f"unknown {layout.kind} {k!r}; known: scale, {', '.join(layout.names)}")
            if v < 0:
                raise ValueError(f"weight {k!r} must be >= 0, got {v}")
    elif w < 0:
        raise ValueError(f"weight must be >= 0, got {w}")
    return w


def no_bool_weight(w):
    """The raw weight, unless it (or an entry of it) is a boolean, which pydantic's lax mode would take
    as 1 or 0."""
    entries = w.items() if isinstance(w, dict) else [(None, w)]
    for k, v in entries:
        if isinstance(v, bool):
            what = "weight" if k is None else f"weight {k!r}"
            raise ValueError(f"{what} must be a number, not the boolean {str(v).lower()}")
    return w


StateWeight = Annotated[Weight, BeforeValidator(no_bool_weight), AfterValidator(lambda w: check_weight(w, STATES))]
InputWeight = Annotated[Weight, BeforeValidator(no_bool_weight), AfterValidator(lambda w: check_weight(w, INPUTS))]
AugmentedWeight = Annotated[
    Weight, BeforeValidator(no_bool_weight), AfterValidator(lambda w: check_weight(w, AUGMENTED))
]


class MissingExtraError(ValueError):
    """A controller whose optional dependency is not installed (its message names the extra): raised
    by its config's validation, so that a scenario naming it is a one-line error, and a bench suite
    that designs it keeps the design unchecked (the task is then not supported here)."""


class ControllerConfig(RefuseBool):
    """Base of every controller config. ``type`` names the controller: a registered name
    (``lqr``), ``package.module:Class``, or the name of a ``quadpend.controllers`` entry point."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, use_attribute_docstrings=True)
    type: str = Field("", description="the controller (filled in from the registry when empty)")


class HoverDesign(ControllerConfig):
    """Fields of the shipped designs on the hover model (LQR, MPC, output MPC, adaptive MPC)."""

    Q: StateWeight = 10.0
    """state weight: a number (times the identity) or {state: weight, scale: rest}"""
    R: InputWeight = 0.1
    """input weight: a number (times the identity) or {u1..u4: weight, scale: rest}"""
    model_coupling: bool = Field(True, description="design on the hover model with pendulum-mass coupling")
    model_motor_lag: StrictBool | None = Field(
        None,
        description="design on the model with the motor lag (4 rotor-thrust states, open-loop "
        "tracked from the commands); default: on when the plant has motor_tau_s > 0",
    )
    compensate_latency: StrictBool = Field(
        True,
        description="predict the state through the commands in flight (timing.latency_steps) and "
        "feed the estimator the applied inputs; false: a design blind to the delay",
    )
    max_yaw_error_rad: PositiveFloat = Field(
        0.5,
        description="the yaw error the design acts on is limited to +-this (rad), so a large turn runs at a "
        "bounded yaw rate: the hover model assumes a slow heading change (turns of 2-3 rad while "
        "translating made aggressive tunings fall)",
    )


#: The longest prediction horizon, in control steps (the condensed QP has 4 N variables and N^2 blocks).
MAX_HORIZON_STEPS = 500


class PredictiveDesign(HoverDesign):
    """The fields every shipped MPC shares: horizon, terminal weight, QP backend."""

    horizon: PositiveInt = Field(
        20, le=MAX_HORIZON_STEPS, description="prediction horizon in control steps (see horizon_s)"
    )
    horizon_s: PositiveFloat | None = Field(
        None, description="prediction horizon in seconds; overrides horizon: N = ceil(horizon_s / ctrl_dt_s)"
    )
    terminal_cost: Literal["dare"] | PositiveFloat = Field(
        "dare", description="'dare' (the LQR cost-to-go) or p for P = p I"
    )
    terminal_scale: PositiveFloat = Field(1.0, description="beta: the terminal weight is beta * P (paper §III)")
    solver: str = Field(
        "daqp",
        description="QP backend: daqp (DAQP's own workspace, set up once, warm-started; "
        "the default), osqp (sparse form, set up once), piqp_native, "
        "proxqp_native, tinympc, qpsolvers:NAME or any qpsolvers name "
        "(quadprog, piqp, proxqp, ...: through qpsolvers)",
    )

    @field_validator("solver")
    @classmethod
    def _solver(cls, v):
        from quadpend.controllers.qp.backends import check_solver

        try:
            return check_solver(v)
        except ImportError as e:  # a known backend whose package is missing: the message names the extra
            raise ValueError(str(e)) from e
