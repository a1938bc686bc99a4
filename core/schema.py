"""The strict schema base every scenario section and component config builds on."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict


class Strict(BaseModel):
    """Frozen, unknown keys rejected; NaN and inf are never a valid setting (an open-ended interval
    uses ``null``)."""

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
