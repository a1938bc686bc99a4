"""The shared prediction/QP builder for every MPC variant: condensed and pre-stabilised.

Inputs are parametrised as ``u_k = v_k - K x_k`` with a stabilising gain ``K`` (the LQR gain by
default), so the prediction runs on ``A_K = A - B K``. The optimisation problem is unchanged (the map
V <-> U is a bijection) but the condensed Hessian stays well conditioned: with the DARE terminal cost
it is block diagonal, ``cond(H) ~ 1e3`` instead of ~1e12 for the naive condensed form on this
unstable plant (see ``../shared/notes/solvers.md``).

Decision vector ``z = [V (N m); eps (n_c); eps_f (0 or 1)]``. State box constraints on chosen states
for k = 1..N are softened with one l-infinity slack per constrained state (``eps_i >= 0``, penalty
``rho * eps_i + sigma/2 eps_i^2``: an exact penalty when rho exceeds the constraints' multipliers),
the optional terminal polytope ``H_f x_N <= h_f`` with one more slack. Input constraints are hard and
always feasible (u = 0 lies inside the band), so every QP has a solution.

Everything that does not depend on the current state is built once; :meth:`PredictionQP.solve`
only forms the vectors ``q = F x0`` and ``h = h0 + W x0`` and calls the solver: the default ``daqp``
through DAQP's own workspace, set up once with the active set warm-started from the previous step
(:mod:`quadpend.controllers.qp.backends`: constrained steps ~4x faster than through qpsolvers,
which rebuilds the workspace on every call), the other names through qpsolvers (``qpsolvers:daqp``
is the former path).

:class:`~quadpend.controllers.qp.sparse.SparseQP` (its own module) is the same problem in the
sparse form (for OSQP and the other sparse backends, and as the tests' independent reference).
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass
from typing import Protocol

# osqp's Python wrapper probes for its CUDA and MKL algebras (two failed imports, ~0.35 ms) in every
# OSQP() that qpsolvers creates, unless this variable names the algebra. A user's own choice wins.
os.environ.setdefault("OSQP_ALGEBRA_BACKEND", "builtin")

import numpy as np
import qpsolvers
import scipy.sparse as sp

from quadpend.controllers.qp.backends import (
    CONDENSED_BACKENDS,
    check_solver,
    condensed_row_src,
    qpsolvers_name,
)

#: Default options per backend (accuracy matters: the first input must match a reference to 1e-5).
SOLVER_OPTIONS: dict[str, dict] = {
    "daqp": {},  # DAQP's defaults (primal_tol 1e-6 on the whitened rows): first input within 1e-6 N of the reference
    # OSQP: tight tolerances instead of polishing (its polish step prints to stdout on every call);
    # measured first-input error vs the reference: 3e-7. Warm start off (see solvers.md).
    "osqp": {
        "eps_abs": 1e-7,
        "eps_rel": 1e-7,
        "polishing": False,
        "max_iter": 20000,
        "warm_starting": False,
        "rho": 1.0,
    },  # rho = 1 (default 0.1): ~1.5x fewer ADMM iterations on constrained QPs
    "quadprog": {},
    "proxqp": {"eps_abs": 1e-9},
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "piqp": {},
    "highs": {},
}
SPARSE_SOLVERS = {"osqp", "clarabel", "piqp", "highs", "proxqp"}


@dataclass(frozen=True)
class QPSolution:
    """Result of one MPC solve.

    Attributes:
        u0: (m,) first input (deviation from the linearisation point), N.
        U: (N, m) the whole input sequence.
        slack: (n_c,) state-constraint slacks (their units: those of the states), then the terminal slack.
        ok: whether the solver returned a solution (False: ``u0`` is the saturated fallback ``-K x0``).
        solve_s: wall time of the solve (vector updates, shortcut test and backend), s.
        z: the decision vector (None on failure).
        interior: True when the unconstrained optimum was feasible, hence the solution, and the
            backend was not called (the interior shortcut).
        backend: what produced ``u0``: the solver's name (``"osqp"``, ``"daqp"``, ...), ``"interior"``
            (the shortcut) or ``"saturated_lqr"`` (the last-resort ``clip(-K x0)``, ``ok=False``).
        fell_back: True when the configured backend failed and ``u0`` comes from a fallback (the
            condensed DAQP problem of a :class:`SparseQP`, or the saturated LQR).
    """

    u0: np.ndarray
    U: np.ndarray
    slack: np.ndarray
    ok: bool
    solve_s: float
    z: np.ndarray | None = None
    interior: bool = False
    backend: str = ""
    fell_back: bool = False


class MPCProblem(Protocol):
    """What a controller solves every step: :class:`PredictionQP`, :class:`~quadpend.controllers.qp.sparse.SparseQP`
    or :class:`~quadpend.controllers.qp.tinympc.TinyMPCQP`."""

    interior_shortcut: bool

    def reset(self) -> None: ...

    def solve(self, x0: np.ndarray, interior_shortcut: bool | None = None) -> QPSolution: ...


def solve_safely(prob: qpsolvers.Problem, solver: str, options: dict) -> np.ndarray | None:
    """The backend's solution, or None when it fails, crashes or returns non-finite values (a failed
    step is reported in the result, never raised, so the control loop goes on)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(prob, solver=solver, **options)
    except Exception:  # noqa: BLE001 - a backend crash must not end the control loop
        return None
    if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
        return None
    return sol.x


def fallback_solution(K: np.ndarray, x0: np.ndarray, u_lower, u_upper, N: int, n_slack: int, dt: float) -> QPSolution:
    """The saturated LQR input ``clip(-K x0)``, flagged ``ok=False``."""
    u0 = np.clip(-K @ x0, u_lower, u_upper)
    return QPSolution(
        u0, np.tile(u0, (N, 1)), np.full(n_slack, np.nan), False, dt, backend="saturated_lqr", fell_back=True
    )


def solver_settings(solver: str, solver_options: dict | None = None) -> tuple[dict, bool]:
    """(the options a QP passes to backend ``solver``: the defaults above updated by ``solver_options``,
    whether it takes the sparse constraint matrix); raises ValueError for an unknown solver."""
    check_solver(solver)
    name = qpsolvers_name(solver)
    return {**SOLVER_OPTIONS.get(name, {}), **(solver_options or {})}, name in SPARSE_SOLVERS


def _init_common(qp, B, N: int, K, solver: str, solver_options: dict | None) -> tuple[int, int]:
    """Checks and fields shared by both formulations; returns (n, m)."""
    if N < 1:
        raise ValueError(f"horizon must be >= 1, got {N}")
    qp.options, _ = solver_settings(solver, solver_options)
    n, m = B.shape
    qp.n, qp.m, qp.N, qp.K = n, m, N, np.asarray(K, float)
    qp.solver = solver
    return n, m


class PredictionQP:
    """Condensed MPC QP for ``x+ = A x + B u`` with cost ``sum_{k<N} x'Qx + u'Ru + x_N' P x_N``.

    Args:
        A, B: (n, n), (n, m) discrete model.
        Q, R, P: stage and terminal weights.
        N: horizon (steps).
        K: (m, n) pre-stabilising gain (``u = v - K x``).
        u_lower, u_upper: (m,) input bounds (deviations), applied at k = 0..N-1.
        state_idx: indices of box-constrained states; ``x_lower``, ``x_upper`` their (n_c,) bounds,
            applied at k = 1..N (x_0 is given and cannot be changed by the inputs).
        terminal: optional (H_f (p, n), h_f (p,)) polytope for x_N.
        soft_weight: rho, the linear (exact) penalty per unit of slack; soft_quadratic: sigma.
        solver: a qpsolvers backend name.
    """

    # set by _init_common (shared with SparseQP)
    n: int
    m: int
    N: int
    K: np.ndarray  # (m, n)
    solver: str
    options: dict  # the backend's
    # (n_c,) state bounds, None without constrained states (set_bounds)
    x_lower: np.ndarray | None
    x_upper: np.ndarray | None

    def __init__(
        self,
        A,
        B,
        Q,
        R,
        P,
        N: int,
        K,
        u_lower,
        u_upper,
        state_idx=(),
        x_lower=None,
        x_upper=None,
        terminal=None,
        soft_weight: float = 1e6,
        soft_quadratic: float = 1.0,
        solver: str = "daqp",
        solver_options: dict | None = None,
        soft: bool = True,
    ):
        n, m = _init_common(self, B, N, K, solver, solver_options)
        AK = A - B @ self.K
        # prediction x_k = T_k x0 + Z_k V, k = 0..N
        T = np.zeros(((N + 1) * n, n))
        Z = np.zeros(((N + 1) * n, N * m))
        T[:n] = np.eye(n)
        Ak = [np.eye(n)]
        for k in range(1, N + 1):
            Ak.append(AK @ Ak[-1])
            T[k * n : (k + 1) * n] = Ak[k]
        for k in range(1, N + 1):
            for j in range(k):
                Z[k * n : (k + 1) * n, j * m : (j + 1) * m] = Ak[k - 1 - j] @ B
        Kbar = np.kron(np.eye(N), self.K)
        Mv = np.eye(N * m) - Kbar @ Z[: N * n]  # U = Mv V + Mx x0
        Mx = -Kbar @ T[: N * n]
        Qbar = sp.block_diag([Q] * N + [P]).toarray()
        Rbar = np.kron(np.eye(N), R)
        Hv = Z.T @ Qbar @ Z + Mv.T @ Rbar @ Mv
        Fv = Z.T @ Qbar @ T + Mv.T @ Rbar @ Mx
        self._T, self._Z, self._Mv, self._Mx = T, Z, Mv, Mx

        self.state_idx = np.asarray(state_idx, dtype=int)
        self.soft = soft
        n_con = self.state_idx.size  # constrained states
        nc = n_con if soft else 0  # their slacks
        nt = 0 if terminal is None or not soft else 1
        nz = N * m + nc + nt
        self.nv, self.nc, self.nt = N * m, nc, nt
        H = np.zeros((nz, nz))
        H[: N * m, : N * m] = 2 * (Hv + Hv.T) / 2
        H[N * m :, N * m :] = soft_quadratic * np.eye(nc + nt)
        self.H = H
        F = np.vstack([2 * Fv, np.zeros((nc + nt, n))])  # q = F x0 + q_const
        q_const = np.concatenate([np.zeros(N * m), np.full(nc + nt, float(soft_weight))])

        # inequalities G z <= h0 + W x0 (bounds enter h0 and are replaceable per call)
        rows_G, rows_W = [], []
        zeros_s = np.zeros((N * m, nc + nt))
        rows_G += [np.hstack([Mv, zeros_s]), np.hstack([-Mv, zeros_s])]
        rows_W += [-Mx, Mx]
        self.n_con = n_con
        if n_con:
            sel = np.concatenate([(k * n + self.state_idx) for k in range(1, N + 1)])
            Zs, Ts = Z[sel], T[sel]
            E = np.kron(np.ones((N, 1)), np.eye(nc))  # the slack of state i relaxes all its rows
            S = np.hstack([E, np.zeros((N * n_con, nt))]) if soft else np.zeros((N * n_con, 0))
            rows_G += [np.hstack([Zs, -S]), np.hstack([-Zs, -S])]
            rows_W += [-Ts, Ts]
        self._hf = None
        if terminal is not None:
            Hf, hf = (np.asarray(a, float) for a in terminal)
            ZN, TN = Z[N * n :], T[N * n :]
            cols = [Hf @ ZN, np.zeros((Hf.shape[0], nc))] + ([-np.ones((Hf.shape[0], 1))] if soft else [])
            rows_G.append(np.hstack(cols))
            rows_W.append(-Hf @ TN)
            self._hf = hf
        self.G = np.vstack(rows_G)
        self._W = np.vstack(rows_W)
        self.lb = np.concatenate([np.full(N * m, -np.inf), np.zeros(nc + nt)])

        # Whitening: with H = L L' (L block diagonal: chol(Hv), sqrt(sigma) I) and z = L^-T w, the QP
        # becomes min 1/2 |w|^2 + (L^-1 q)' w  s.t.  (G L^-T) w <= h,  w_slack >= 0. The identity
        # Hessian spares the solver its per-call factorisation and constraint transform (DAQP: 4x).
        Lv = np.linalg.cholesky(H[: N * m, : N * m])
        Linv_v = np.linalg.solve(Lv, np.eye(N * m))
        s_inv = 1.0 / np.sqrt(soft_quadratic)
        self._LinvT = sp.block_diag([Linv_v.T, s_inv * np.eye(nc + nt)]).toarray() if nc + nt else Linv_v.T
        Linv = self._LinvT.T
        self._Fw = Linv @ F
        self._qw_const = Linv @ q_const
        self._Gw = self.G @ self._LinvT
        self._Iw = np.eye(nz)
        self._Gws = sp.csc_matrix(self._Gw) if qpsolvers_name(solver) in SPARSE_SOLVERS else None
        self._Iws = sp.identity(nz, format="csc") if qpsolvers_name(solver) in SPARSE_SOLVERS else None
        self.set_bounds(u_lower, u_upper, x_lower, x_upper)
        self.native_backend()  # set up now, so that no control step pays for it

    # ---- the backend ---------------------------------------------------------------------------
    #: warm-start the native backend from the previous step's solution (False: every solve cold)
    warm_start = True

    def native_backend(self):
        """The setup-once backend for a name of ``CONDENSED_BACKENDS`` (None: through qpsolvers),
        created on the first solve that needs it (subclasses that build their own data, e.g. the
        adaptive MPC's ``CircleQP``, get one too)."""
        cls = CONDENSED_BACKENDS.get(self.solver)
        if cls is None:
            return None
        be = self.__dict__.get("_native")
        if be is None:
            n_terminal = self._Gw.shape[0] - 2 * self.N * (self.m + self.n_con)  # rows of H_f x_N <= h_f
            row_src = condensed_row_src(self.N, self.m, self.n_con, n_terminal)
            be = cls(self._Gw, self.lb, row_src, self.options, warm_start=self.warm_start)
            self._native = be
        return be

    def reset(self) -> None:
        """Forget the warm start (a new episode must not depend on the last one's solves)."""
        be = self.__dict__.get("_native")
        if be is not None:
            be.reset()

    def __getstate__(self):  # a native workspace does not pickle: rebuilt on the first solve
        state = self.__dict__.copy()
        state.pop("_native", None)
        return state

    # ---- per-call data -------------------------------------------------------------------
    def set_bounds(self, u_lower, u_upper, x_lower=None, x_upper=None) -> None:
        """Replace the input bounds (m,) and state bounds (n_c,) used by later solves."""
        N = self.N
        self.u_lower, self.u_upper = np.asarray(u_lower, float), np.asarray(u_upper, float)
        parts = [np.tile(self.u_upper, N), -np.tile(self.u_lower, N)]
        self.x_lower = self.x_upper = None  # (none without constrained states)
        if self.n_con:
            self.x_lower = np.asarray(x_lower, float)
            self.x_upper = np.asarray(x_upper, float)
            parts += [np.tile(self.x_upper, N), -np.tile(self.x_lower, N)]
        if self._hf is not None:
            parts.append(self._hf)
        self._h0 = np.concatenate(parts)

    def inputs(self, z: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """(N, m) input sequence for decision vector ``z``."""
        return (self._Mv @ z[: self.nv] + self._Mx @ x0).reshape(self.N, self.m)

    def states(self, z: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """(N+1, n) predicted states."""
        return (self._T @ x0 + self._Z @ z[: self.nv]).reshape(self.N + 1, self.n)

    interior_shortcut = True

    def solve(self, x0: np.ndarray, interior_shortcut: bool | None = None) -> QPSolution:
        """Solve for ``x0``; never raises for a solver failure (returns ``ok=False`` and a fallback).

        ``interior_shortcut``: first test the unconstrained minimiser (slacks at 0) for feasibility;
        when it is feasible it is the exact optimum of the convex QP and the backend is not called.
        """
        x0 = np.asarray(x0, float)
        if interior_shortcut is None:
            interior_shortcut = self.interior_shortcut
        t0 = time.perf_counter()
        q = self._Fw @ x0 + self._qw_const
        h = self._h0 + self._W @ x0
        w = None
        if interior_shortcut:
            w_try = -q
            w_try[self.nv :] = 0.0
            if np.all(self._Gw @ w_try <= h + 1e-12):
                w = w_try
        interior = w is not None
        backend = self.native_backend()
        if w is None and backend is not None:
            try:
                w = backend.solve(q, h)
            except Exception:  # noqa: BLE001 - a backend crash must not end the control loop
                w = None
        elif w is None:
            if self._Gws is not None:
                prob = qpsolvers.Problem(self._Iws, q, self._Gws, h, lb=self.lb)
            else:
                prob = qpsolvers.Problem(self._Iw, q, self._Gw, h, lb=self.lb)
            w = solve_safely(prob, qpsolvers_name(self.solver), self.options)
        elif backend is not None:
            backend.forget()  # the next constrained step does not follow this one's solution
        dt = time.perf_counter() - t0
        if w is None:
            return fallback_solution(self.K, x0, self.u_lower, self.u_upper, self.N, self.nc + self.nt, dt)
        z = self._LinvT @ w
        U = self.inputs(z, x0)
        return QPSolution(U[0], U, z[self.nv :], True, dt, z, interior, "interior" if interior else self.solver)

    def residuals(self, z: np.ndarray, x0: np.ndarray) -> float:
        """Largest violation of ``G z <= h`` and ``z >= lb`` (0 when feasible)."""
        h = self._h0 + self._W @ x0
        return float(max(np.max(self.G @ z - h, initial=0.0), np.max(self.lb - z, initial=0.0)))
