"""The strict schema base every scenario section and component config builds on."""

from __future__ import annotations

import types
import typing
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError


def admits_bool(annotation: Any) -> bool:
    """Whether a field of this annotation takes a boolean: ``bool`` itself, a ``Literal`` of
    ``True``/``False``, ``Any``, or a union or ``Annotated`` of one of these."""
    if annotation is bool or annotation is Any:
        return True
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Literal:
        return any(isinstance(a, bool) for a in args)
    if origin in (typing.Union, types.UnionType, typing.Annotated):
        return any(admits_bool(a) for a in (args[:1] if origin is typing.Annotated else args))
    return False


def refuse_bool(cls: type[BaseModel], data: Any) -> Any:
    """The raw input of ``cls`` (a mapping), or a ValidationError naming each field given a boolean
    that takes none: pydantic's lax mode turns ``horizon: true`` (or YAML's ``yes``) into 1 and
    ``false`` into 0 silently. (A model validator, not a field one: pydantic refuses ``before``
    validators on a discriminated union's tag.)"""
    if not isinstance(data, dict):
        return data
    bad = [
        InitErrorDetails(
            type=PydanticCustomError(
                "bool_for_number",
                "a number or setting is needed here, not the boolean {value}",
                {"value": str(v).lower()},
            ),
            loc=(k,),
            input=v,
        )
        for k, v in data.items()
        if isinstance(v, bool) and k in cls.model_fields and not admits_bool(cls.model_fields[k].annotation)
    ]
    if bad:
        raise ValidationError.from_exception_data(cls.__name__, bad)
    return data


class RefuseBool(BaseModel):
    """A model that refuses a boolean where a field takes none (:func:`refuse_bool`): the base of
    every model a file from a stranger is validated into."""

    @model_validator(mode="before")
    @classmethod
    def _no_bool_for_numbers(cls, data: Any) -> Any:
        return refuse_bool(cls, data)


class Strict(RefuseBool):
    """Frozen, unknown keys rejected; NaN and inf are never a valid setting (an open-ended interval
    uses ``null``); a boolean is refused where the field takes none (:func:`refuse_bool`)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, use_attribute_docstrings=True)


class Vec3(Strict):
    """A world-frame vector by axis name (missing axes are 0)."""

    x: float = 0.0
    """x component (world frame)"""
    y: float = 0.0
    """y component (world frame)"""
    z: float = 0.0
    """z component (world frame, up)"""

    def array(self) -> np.ndarray:
        """(3,) in the order x, y, z."""
        return np.array([self.x, self.y, self.z])
