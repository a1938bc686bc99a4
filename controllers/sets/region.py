"""Region of attraction X_N of MPC with the terminal constraint x_N in X_f (the paper's Algorithm 2),
on 2-D slices: a grid classified by feasibility, and the exact slice as a polygon.

The initial states for which the MPC problem is feasible form a polytope in (x0, V) space,
``{(x0, V): G V <= h0 + W x0, |E x0| <= b}`` (V the pre-stabilised input sequence, see
:class:`quadpend.controllers.qp.condensed.PredictionQP`). Its intersection with a plane ``x0 = x_base + a e_i + b e_j``
is a convex polygon, found from LP support points in many directions: vertices, not pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from quadpend.controllers.qp.condensed import PredictionQP


@dataclass
class FeasibleSet:
    """``{(x0, V): G V - W x0 <= h0, Ex x0 <= ex}`` of an MPC problem with hard constraints."""

    G: np.ndarray
    W: np.ndarray
    h0: np.ndarray
    Ex: np.ndarray
    ex: np.ndarray

    qp: PredictionQP | None = None

    @classmethod
    def from_qp(cls, qp: PredictionQP, state_idx, bounds) -> FeasibleSet:
        if qp.soft:
            raise ValueError("X_N needs the hard-constrained problem (PredictionQP(..., soft=False))")
        n = qp.n
        E = np.eye(n)[list(state_idx)]
        b = np.asarray(bounds, float)
        return cls(qp.G, qp._W, qp._h0, np.vstack([E, -E]), np.concatenate([b, b]), qp)

    def feasible_qp(self, x0: np.ndarray) -> bool:
        """The same test by solving the hard MPC QP (DAQP, ~50x faster than the LP; used for grids)."""
        if np.any(self.Ex @ x0 > self.ex + 1e-12):
            return False
        if self.qp is None:
            raise ValueError("feasible_qp needs the MPC QP: build the set with FeasibleSet.from_qp")
        return self.qp.solve(x0).ok

    def feasible(self, x0: np.ndarray) -> bool:
        """Is the MPC problem feasible from ``x0`` (an LP feasibility test, HiGHS)?"""
        if np.any(self.Ex @ x0 > self.ex + 1e-12):
            return False
        res = linprog(
            np.zeros(self.G.shape[1]), A_ub=self.G, b_ub=self.h0 + self.W @ x0, bounds=(None, None), method="highs"
        )
        return res.status == 0

    def slice_polygon(self, x_base: np.ndarray, i: int, j: int, n_dir: int = 64) -> np.ndarray:
        """Vertices (k, 2), counter-clockwise, of the feasible set's slice through ``x_base`` spanned
        by states ``i`` and ``j``; empty if ``x_base`` lies outside every feasible slice point."""
        nv = self.G.shape[1]
        Wij = self.W[:, [i, j]]
        # variables (a, b, V): G V - W_ij (a, b) <= h0 + W x_base
        A_ub = np.vstack([np.hstack([-Wij, self.G]), np.hstack([self.Ex[:, [i, j]], np.zeros((self.Ex.shape[0], nv))])])
        b_ub = np.concatenate([self.h0 + self.W @ x_base, self.ex - self.Ex @ x_base])
        pts = []
        for th in np.linspace(0, 2 * np.pi, n_dir, endpoint=False):
            c = np.zeros(2 + nv)
            c[:2] = -np.cos(th), -np.sin(th)
            res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=(None, None), method="highs")
            if res.status == 2:
                return np.zeros((0, 2))
            if res.status != 0:
                raise ValueError(f"support LP failed: {res.message}")
            pts.append(res.x[:2])
        return _convex_hull(np.array(pts))


def _convex_hull(P: np.ndarray) -> np.ndarray:
    """Counter-clockwise hull (Andrew's monotone chain), collinear points dropped."""
    P = np.unique(np.round(P, 12), axis=0)
    if len(P) < 3:
        return P

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[np.ndarray] = []
    upper: list[np.ndarray] = []
    for p in P:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 1e-14:
            lower.pop()
        lower.append(p)
    for p in P[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 1e-14:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def point_in_polygon(poly: np.ndarray, p: np.ndarray, margin: float = 0.0) -> bool:
    """Whether ``p`` is inside the convex CCW polygon by at least ``margin`` (distance to each edge)."""
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        e = b - a
        nrm = np.array([e[1], -e[0]]) / np.linalg.norm(e)  # outward normal of a CCW polygon
        if (p - a) @ nrm > -margin:
            return False
    return True
