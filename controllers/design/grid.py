"""Designs on a coarse (R, Omega) grid and the adaptive MPC's command interpolated between them.

The adaptive MPC (:mod:`quadpend.controllers.adaptive_mpc`) needs, at every control step, the MPC law
of the current circle (R, Omega). Building it exactly costs a design (nominal, linearisation, ZOH,
DARE, condensing, QP workspace: ~2 ms); a ramp in Omega visits a new circle on almost every step.
With ``design_grid: interpolate`` the controller instead builds designs only at the nodes of a
coarse grid (spacing ``grid_R_m`` x ``grid_omega_radps``, lazily, when the schedule first comes near
them) and applies the bilinear interpolation of the nodes' commands::

    u(x; R, Omega) = sum_i w_i(R, Omega) [u_i(x) + T_nom,i]        (absolute rotor thrusts)

where node i's law ``u_i`` is its own exact MPC (its nominal, model, DARE and QP) evaluated at the
current state mapped into frame C at the *current* Omega, and ``w_i`` are the bilinear weights
(1 node when (R, Omega) lies on a node, 2 on an edge, 4 inside a cell). Why commands and not the QP
data: every node's QP is an exact design with its own setup-once DAQP workspace and warm start, so
a step costs one solve per node (1-2 on the shipped circles, ~0.02 ms interior) and never a new
QP setup; each node's command lies in the thrust band, so their convex combination does too (the
band is a box); and the command is smooth in (R, Omega) wherever the QP's active set does not
change (the nominal, A, B, K, P and the QP data all are), so the interpolation error is
second order in the spacing. Measured (``benchmarks/bench_adaptive.py``,
``tests/test_design_grid.py``) as the command difference against exact per-step designs on the same
states, see :class:`CommandComparison`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

#: A node weight within this of 0 or 1 (in units of the spacing) puts the point on the node.
ON_NODE = 1e-9


def _bracket(v: float, h: float) -> tuple[tuple[int, float], ...]:
    """Grid indices around ``v`` on the grid ``k h`` with their linear weights (summing to 1)."""
    s = v / h
    k = math.floor(s)
    f = s - k
    if f <= ON_NODE:
        return ((k, 1.0),)
    if f >= 1.0 - ON_NODE:
        return ((k + 1, 1.0),)
    return ((k, 1.0 - f), (k + 1, f))


@dataclass(frozen=True)
class DesignGrid:
    """The node grid ``(i spacing_R_m, j spacing_omega_radps)`` (m, rad/s)."""

    spacing_R_m: float
    spacing_omega_radps: float

    def __post_init__(self):
        if not (self.spacing_R_m > 0 and self.spacing_omega_radps > 0):
            raise ValueError(f"grid spacings must be > 0, got {self.spacing_R_m}, {self.spacing_omega_radps}")

    def nodes(self, R: float, Om: float) -> list[tuple[tuple[int, int], float]]:
        """The 1, 2 or 4 nodes ``(i, j)`` around (R m, Omega rad/s) with their bilinear weights
        (positive, summing to 1)."""
        return [
            ((i, j), wi * wj)
            for i, wi in _bracket(R, self.spacing_R_m)
            for j, wj in _bracket(Om, self.spacing_omega_radps)
        ]

    def point(self, node: tuple[int, int]) -> tuple[float, float]:
        """(R m, Omega rad/s) of a node."""
        return node[0] * self.spacing_R_m, node[1] * self.spacing_omega_radps


class CommandComparison:
    """A controller for measuring approximations: ``reference`` flies the loop; each of ``candidates``
    is stepped on the same measurements and references, with its commands in flight (latency queue,
    modelled motor thrusts) set to the reference's before every step, so all see the same state and
    only their laws differ. The candidates' commands are recorded, never applied.

    After a run: :attr:`u_reference` (K, 4), :meth:`u_candidate` (K, 4) and :meth:`difference` (K,)
    the largest per-rotor command difference of a candidate per step, N. Every controller needs a
    ``pipeline`` (:class:`~quadpend.controllers.models.actuation.CommandPipeline`), as the adaptive MPC has."""

    def __init__(self, reference, *candidates):
        self.reference, self.candidates = reference, candidates
        self.diagnostics = getattr(reference, "diagnostics", {})
        self._ref: list[np.ndarray] = []
        self._cand: list[list[np.ndarray]] = [[] for _ in candidates]

    def reset(self) -> None:
        self.reference.reset()
        self._ref.clear()
        for c, rec in zip(self.candidates, self._cand):
            c.reset()
            rec.clear()

    def step(self, meas, ref):
        for c, rec in zip(self.candidates, self._cand):
            c.pipeline = copy.deepcopy(self.reference.pipeline)
            rec.append(np.array(c.step(meas, ref).u_N, float))
        out = self.reference.step(meas, ref)
        self._ref.append(np.array(out.u_N, float))
        return out

    @property
    def u_reference(self) -> np.ndarray:
        return np.array(self._ref)

    def u_candidate(self, i: int = 0) -> np.ndarray:
        return np.array(self._cand[i])

    def difference(self, i: int = 0) -> np.ndarray:
        """(K,) max over the rotors of |u_candidate - u_reference| per control step of candidate i, N."""
        return np.abs(self.u_candidate(i) - self.u_reference).max(axis=1)
