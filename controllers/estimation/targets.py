"""Optimal target selection (paper eq. 17): the steady state and input that put the tracked outputs on
their reference given the disturbance estimate, within the input and state constraints."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import qpsolvers


@dataclass(frozen=True)
class Target:
    """``x_r`` (n,), ``u_r`` (m,); ``feasible`` False when the reference cannot be reached within the
    constraints and the closest reachable target was used instead."""

    x_r: np.ndarray
    u_r: np.ndarray
    feasible: bool


class TargetSelector:
    """Solves, for ``d_hat`` and ``y_ref``::

        min 1/2 (u_r' Rs u_r + x_r' Qs x_r)
        s.t. (I - A) x_r - B u_r = B_d d_hat,   H x_r = y_ref - H_d d_hat,
             u_lower <= u_r <= u_upper,  x_lower <= x_r[idx] <= x_upper

    and, when that is infeasible (the reference or the disturbance cannot be held within the
    constraints), the closest feasible target: both equalities become a heavy penalty
    ``W (|(I - A) x_r - B u_r - B_d d_hat|^2 + |H x_r - (y_ref - H_d d_hat)|^2)`` under the same bounds.

    Args:
        H: (nt, n) tracked outputs (rows of C); Hd: (nt, nd) their disturbance offsets.
    """

    def __init__(
        self,
        A,
        B,
        Bd,
        H,
        Hd,
        u_lower,
        u_upper,
        state_idx=(),
        x_lower=(),
        x_upper=(),
        Rs=None,
        Qs=None,
        solver: str = "daqp",
        miss_weight: float = 1e6,
    ):
        n, m = B.shape
        self.n, self.m = n, m
        self.Bd, self.H, self.Hd = Bd, H, Hd
        Rs = np.eye(m) if Rs is None else Rs
        Qs = 1e-6 * np.eye(n) if Qs is None else Qs
        self.P = np.block([[Qs, np.zeros((n, m))], [np.zeros((m, n)), Rs]])
        self.Aeq_dyn = np.hstack([np.eye(n) - A, -B])
        self.Aeq_out = np.hstack([H, np.zeros((H.shape[0], m))])
        lb = np.full(n + m, -np.inf)
        ub = np.full(n + m, np.inf)
        lb[n:], ub[n:] = u_lower, u_upper
        idx = np.asarray(state_idx, int)
        lb[idx], ub[idx] = x_lower, x_upper
        self.lb, self.ub = lb, ub
        self.solver = solver
        self.miss_weight = miss_weight
        self._Aall = np.vstack([self.Aeq_dyn, self.Aeq_out])
        self._Pmiss = self.P + miss_weight * self._Aall.T @ self._Aall

    def solve(self, d_hat: np.ndarray, y_ref: np.ndarray) -> Target:
        beq = self.Bd @ d_hat
        yt = y_ref - self.Hd @ d_hat
        prob = qpsolvers.Problem(
            self.P,
            np.zeros(self.n + self.m),
            None,
            None,
            np.vstack([self.Aeq_dyn, self.Aeq_out]),
            np.concatenate([beq, yt]),
            self.lb,
            self.ub,
        )
        sol = qpsolvers.solve_problem(prob, solver=self.solver)
        if sol.found:
            assert sol.x is not None  # a found solution has its x
            return Target(sol.x[: self.n], sol.x[self.n :], True)
        q = -self.miss_weight * self._Aall.T @ np.concatenate([beq, yt])
        prob = qpsolvers.Problem(self._Pmiss, q, None, None, None, None, self.lb, self.ub)
        sol = qpsolvers.solve_problem(prob, solver=self.solver)
        if sol.found:
            assert sol.x is not None  # a found solution has its x
            return Target(sol.x[: self.n], sol.x[self.n :], False)
        return Target(np.zeros(self.n), np.zeros(self.m), False)  # nothing reachable: hover at the origin
