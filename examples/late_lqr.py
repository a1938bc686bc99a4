"""A deliberately degraded controller for ``quadpend bench compare``: the paper's LQR answering one
control period late (it returns the command it computed at the previous instant), as a controller
whose compute misses its deadline would.

    PYTHONPATH=examples quadpend bench lqr --out runs/base
    PYTHONPATH=examples quadpend bench lqr=late_lqr:LateLQR --out runs/new
    quadpend bench compare runs/base/v1/scorecard.json runs/new/v1/scorecard.json   # exit 1: worse
"""

from __future__ import annotations

import numpy as np

import quadpend
from quadpend.controllers import registry
from quadpend.controllers.config import ControllerConfig
from quadpend.core.interface import Command


class LateLQRConfig(ControllerConfig):
    """No fields: the paper's LQR weights (Q = 10 I, R = 0.1 I)."""


@quadpend.register(config=LateLQRConfig)
class LateLQR:
    """The shipped LQR (same design context), its command held back by one control period."""

    def __init__(self, config: LateLQRConfig, context: quadpend.DesignContext):
        self.inner = registry.build(registry.validate({"type": "lqr", "Q": 10.0, "R": 0.1}), context)
        self.last_N = np.zeros(4)

    def reset(self) -> None:
        self.inner.reset()
        self.last_N = np.zeros(4)  # rotor-thrust deviations from hover, N

    def step(self, meas, ref) -> Command:
        u_N, self.last_N = self.last_N, self.inner.step(meas, ref).u_N
        return Command(u_N)
