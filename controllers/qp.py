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
only forms the vectors ``q = F x0`` and ``h = h0 + W x0`` and calls the solver through qpsolvers.

:class:`SparseQP` is the same problem in the sparse form (for OSQP and the other sparse backends,
and as the tests' independent reference). It carries a condensed DAQP :class:`PredictionQP` that
answers when its backend fails; :attr:`QPSolution.backend` says which one did.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass

# osqp's Python wrapper probes for its CUDA and MKL algebras (two failed imports, ~0.35 ms) in every
# OSQP() that qpsolvers creates, unless this variable names the algebra. A user's own choice wins.
os.environ.setdefault("OSQP_ALGEBRA_BACKEND", "builtin")

import numpy as np  # noqa: E402
import qpsolvers  # noqa: E402
import scipy.sparse as sp  # noqa: E402

#: Default options per backend (accuracy matters: the first input must match a reference to 1e-5).
SOLVER_OPTIONS: dict[str, dict] = {
    "daqp": {},
    # OSQP: tight tolerances instead of polishing (its polish step prints to stdout on every call);
    # measured first-input error vs the reference: 3e-7. Warm start off (see solvers.md).
    "osqp": {"eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": False, "max_iter": 20000, "warm_starting": False,
             "rho": 1.0},  # rho = 1 (default 0.1): ~1.5x fewer ADMM iterations on constrained QPs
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
    return QPSolution(u0, np.tile(u0, (N, 1)), np.full(n_slack, np.nan), False, dt, backend="saturated_lqr",
                      fell_back=True)


def _init_common(qp, B, N: int, K, solver: str, solver_options: dict | None) -> tuple[int, int]:
    """Checks and fields shared by both formulations; returns (n, m)."""
    if N < 1:
        raise ValueError(f"horizon must be >= 1, got {N}")
    if solver not in qpsolvers.available_solvers:
        raise ValueError(f"QP solver {solver!r} is not installed; available: {', '.join(qpsolvers.available_solvers)}")
    n, m = B.shape
    qp.n, qp.m, qp.N, qp.K = n, m, N, np.asarray(K, float)
    qp.solver = solver
    qp.options = {**SOLVER_OPTIONS.get(solver, {}), **(solver_options or {})}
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

    def __init__(self, A, B, Q, R, P, N: int, K, u_lower, u_upper, state_idx=(), x_lower=None, x_upper=None,
                 terminal=None, soft_weight: float = 1e6, soft_quadratic: float = 1.0, solver: str = "daqp",
                 solver_options: dict | None = None, soft: bool = True):
        n, m = _init_common(self, B, N, K, solver, solver_options)
        AK = A - B @ self.K
        # prediction x_k = T_k x0 + Z_k V, k = 0..N
        T = np.zeros(((N + 1) * n, n))
        Z = np.zeros(((N + 1) * n, N * m))
        T[:n] = np.eye(n)
        Ak = [np.eye(n)]
        for k in range(1, N + 1):
            Ak.append(AK @ Ak[-1])
            T[k * n:(k + 1) * n] = Ak[k]
        for k in range(1, N + 1):
            for j in range(k):
                Z[k * n:(k + 1) * n, j * m:(j + 1) * m] = Ak[k - 1 - j] @ B
        Kbar = np.kron(np.eye(N), self.K)
        Mv = np.eye(N * m) - Kbar @ Z[:N * n]  # U = Mv V + Mx x0
        Mx = -Kbar @ T[:N * n]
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
        H[:N * m, :N * m] = 2 * (Hv + Hv.T) / 2
        H[N * m:, N * m:] = soft_quadratic * np.eye(nc + nt)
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
            ZN, TN = Z[N * n:], T[N * n:]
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
        Lv = np.linalg.cholesky(H[:N * m, :N * m])
        Linv_v = np.linalg.solve(Lv, np.eye(N * m))
        s_inv = 1.0 / np.sqrt(soft_quadratic)
        self._LinvT = sp.block_diag([Linv_v.T, s_inv * np.eye(nc + nt)]).toarray() if nc + nt else Linv_v.T
        Linv = self._LinvT.T
        self._Fw = Linv @ F
        self._qw_const = Linv @ q_const
        self._Gw = self.G @ self._LinvT
        self._Iw = np.eye(nz)
        self._Gws = sp.csc_matrix(self._Gw) if solver in SPARSE_SOLVERS else None
        self._Iws = sp.identity(nz, format="csc") if solver in SPARSE_SOLVERS else None
        self.set_bounds(u_lower, u_upper, x_lower, x_upper)

    # ---- per-call data -------------------------------------------------------------------
    def set_bounds(self, u_lower, u_upper, x_lower=None, x_upper=None) -> None:
        """Replace the input bounds (m,) and state bounds (n_c,) used by later solves."""
        N = self.N
        self.u_lower, self.u_upper = np.asarray(u_lower, float), np.asarray(u_upper, float)
        parts = [np.tile(self.u_upper, N), -np.tile(self.u_lower, N)]
        if self.n_con:
            self.x_lower = np.asarray(x_lower, float)
            self.x_upper = np.asarray(x_upper, float)
            parts += [np.tile(self.x_upper, N), -np.tile(self.x_lower, N)]
        if self._hf is not None:
            parts.append(self._hf)
        self._h0 = np.concatenate(parts)

    def inputs(self, z: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """(N, m) input sequence for decision vector ``z``."""
        return (self._Mv @ z[:self.nv] + self._Mx @ x0).reshape(self.N, self.m)

    def states(self, z: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """(N+1, n) predicted states."""
        return (self._T @ x0 + self._Z @ z[:self.nv]).reshape(self.N + 1, self.n)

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
            w_try[self.nv:] = 0.0
            if np.all(self._Gw @ w_try <= h + 1e-12):
                w = w_try
        interior = w is not None
        if w is None:
            if self._Gws is not None:
                prob = qpsolvers.Problem(self._Iws, q, self._Gws, h, lb=self.lb)
            else:
                prob = qpsolvers.Problem(self._Iw, q, self._Gw, h, lb=self.lb)
            w = solve_safely(prob, self.solver, self.options)
        dt = time.perf_counter() - t0
        if w is None:
            return fallback_solution(self.K, x0, self.u_lower, self.u_upper, self.N, self.nc + self.nt, dt)
        z = self._LinvT @ w
        U = self.inputs(z, x0)
        return QPSolution(U[0], U, z[self.nv:], True, dt, z, interior, "interior" if interior else self.solver)

    def residuals(self, z: np.ndarray, x0: np.ndarray) -> float:
        """Largest violation of ``G z <= h`` and ``z >= lb`` (0 when feasible)."""
        h = self._h0 + self._W @ x0
        return float(max(np.max(self.G @ z - h, initial=0.0), np.max(self.lb - z, initial=0.0)))


def _sparse(M, rel: float = 1e-14) -> sp.csc_matrix:
    """``M`` as CSC without explicit zeros or round-off entries (|m| < rel * max|M|): a dense block
    stored whole (or a discretised B with 1e-18 cross terms) would triple the solver's KKT system."""
    M = sp.csc_matrix(M, dtype=float, copy=True)
    if M.nnz:
        M.data[np.abs(M.data) < rel * np.abs(M.data).max()] = 0.0
    M.eliminate_zeros()
    return M


#: SparseQP's own OSQP settings, on top of ``SOLVER_OPTIONS["osqp"]`` (a caller's options override
#: both): a budget. ADMM needs 100-300 iterations on most constrained states of this plant (2-5 ms),
#: but thousands where the band is active along much of the horizon (median iterations: ~250 with 5
#: of the 80 input bounds active, ~1800 with 30, ~4000 with 43; no OSQP setting of scaling, rho,
#: alpha or adaptive rho changes that much), and it never converges on the softened (exact-penalty)
#: QP in time. A solve that gives up hands over to the condensed DAQP fallback (< 1 ms). ``time_limit`` is wall
#: time in seconds (osqp >= 1.0), the bound that holds on a loaded machine; ``max_iter`` the one
#: that does not depend on it.
SPARSE_OSQP_OPTIONS: dict = {"max_iter": 4000, "time_limit": 3e-3}
#: ... and for the softened QP a short try: OSQP does not converge on its exact penalty (weight 1e6)
#: in any budget that fits a control period. The weight clips OSQP's cost scaling at 1e-4, so ADMM
#: sees an LP: after 20000 iterations (~0.5 s) 46 of the 200 (hard-feasible) test states report
#: "solved", and 115 of the 200 first inputs are off by more than 1e-5 N.
SPARSE_OSQP_SOFT_OPTIONS: dict = {"time_limit": 1e-3}
#: An OSQP "solved" is accepted when its own residuals, recomputed in the problem's units, meet
#: this many times OSQP's tolerance ``eps_abs + eps_rel * scale``, with the stationarity residual taken on
#: the inputs and states only and its scale leaving out the linear cost. OSQP's own relative dual
#: tolerance scales with ``|q|_inf``, i.e. with the 1e6 exact-penalty weight of the softened QP: there
#: "solved" could leave the first input wrong by 1e-2 N.
SPARSE_CHECK_FACTOR = 10.0


class SparseQP:
    """The same MPC problem as :class:`PredictionQP`, in the sparse (non-condensed) form that suits
    operator-splitting and interior-point backends (OSQP, Clarabel, ...), and that serves the tests
    as an independent formulation.

    Variables ``y = [u_0..u_{N-1} (N m); x_1..x_N (N n); eps (n_c); eps_f]`` with the dynamics as
    equality constraints ``x_{k+1} = A x_k + B u_k`` (x_0 given). Same arguments as PredictionQP
    (``K`` is only used for the failure fallbacks), plus ``fallback``: the backend of the condensed
    :class:`PredictionQP` (same data and softening) that answers when this backend fails; ``"auto"``:
    DAQP for the sparse backends (OSQP, Clarabel, ...), none for the dense ones (quadprog, DAQP: the
    tests' independent reference); None: straight to the saturated LQR ``clip(-K x0)``.

    Like :class:`PredictionQP` it first tries the unconstrained optimum, here the finite-horizon
    Riccati feedback ``u_k = -K_k x_k`` (exact for any terminal weight ``P``), and calls the backend
    only when that violates a constraint.

    With ``solver="osqp"`` the solver is set up (and its KKT matrix factorised) once through osqp's
    own API, with the budget of ``SPARSE_OSQP_OPTIONS``; a solve only updates the bounds ``A x0`` of
    the first equality rows (qpsolvers would set up and factorise a new solver on every call). A
    solve counts as failed (and the fallback answers) when OSQP's status is not "solved" (max_iter /
    time_limit reached, inaccurate, infeasible, ...), when its output is not finite, or when the
    solution fails the residual check of ``SPARSE_CHECK_FACTOR``. A hard QP that is infeasible for DAQP too is
    reported with ``ok=False`` (the "hard first" softening then moves on to the softened QP).
    """

    interior_shortcut = True

    def __init__(self, A, B, Q, R, P, N: int, K, u_lower, u_upper, state_idx=(), x_lower=None, x_upper=None,
                 terminal=None, soft_weight: float = 1e6, soft_quadratic: float = 1.0, solver: str = "osqp",
                 solver_options: dict | None = None, soft: bool = True, fallback: str | None = "auto"):
        n, m = _init_common(self, B, N, K, solver, solver_options)
        if solver == "osqp":
            self.options = {**SOLVER_OPTIONS["osqp"], **SPARSE_OSQP_OPTIONS,
                            **(SPARSE_OSQP_SOFT_OPTIONS if soft else {}), **(solver_options or {})}
        self.A, self.B = np.asarray(A, float), np.asarray(B, float)
        self.Q, self.R, self.P = (np.asarray(M, float) for M in (Q, R, P))
        self.terminal, self.soft_weight, self.soft_quadratic = terminal, float(soft_weight), float(soft_quadratic)
        self.state_idx = np.asarray(state_idx, dtype=int)
        n_con = self.state_idx.size
        nc = n_con if soft else 0
        nt = 1 if (terminal is not None and soft) else 0
        self.nu, self.nxv, self.nc, self.nt, self.n_con, self.soft = N * m, N * n, nc, nt, n_con, soft
        Qs, Rs, Ps, As, Bs = (_sparse(M) for M in (Q, R, P, A, B))
        blocks = [2 * Rs] * N + [2 * Qs] * (N - 1) + [2 * Ps] + ([soft_quadratic * sp.identity(nc + nt)] if nc + nt else [])
        H = sp.block_diag(blocks, format="csc")
        self._H_full = H  # for the residual check
        # OSQP reads only the upper triangle (given a full P it converts on every call)
        self.H = sp.triu(H, format="csc") if solver == "osqp" else H
        self._q = np.concatenate([np.zeros(N * m + N * n), np.full(nc + nt, float(soft_weight))])
        # equality: x_1 - B u_0 = A x0 ; x_{k+1} - A x_k - B u_k = 0
        eye_N = sp.identity(N, format="csc")
        Aeq = sp.hstack([sp.kron(eye_N, -Bs), sp.identity(N * n) - sp.kron(sp.eye(N, k=-1), As),
                         sp.csc_matrix((N * n, nc + nt))], format="csc")
        self.Aeq = _sparse(Aeq)  # kron(I, B) comes back as dense BSR blocks: drop their stored zeros
        # inequalities: soft state bounds (two rows per bound, relaxed by the state's slack), terminal polytope
        rows_G = []
        if n_con and soft:
            sel = sp.csc_matrix((np.ones(n_con), (np.arange(n_con), self.state_idx)), shape=(n_con, n))
            Sx = sp.kron(eye_N, sel)  # (N n_con, N n): x_k[idx], k = 1..N
            Es = sp.kron(np.ones((N, 1)), sp.identity(n_con))
            zu, zt = sp.csc_matrix((N * n_con, N * m)), sp.csc_matrix((N * n_con, nt))
            rows_G += [sp.hstack([zu, Sx, -Es, zt]), sp.hstack([zu, -Sx, -Es, zt])]
        self._hf = None
        if terminal is not None:
            Hf, hf = (np.asarray(a, float) for a in terminal)
            cols = [sp.csc_matrix((Hf.shape[0], N * m + (N - 1) * n)), _sparse(Hf), sp.csc_matrix((Hf.shape[0], nc))]
            if nt:
                cols.append(-np.ones((Hf.shape[0], 1)))
            rows_G.append(sp.hstack(cols))
            self._Hf, self._hf = Hf, hf
        self.G = sp.vstack(rows_G, format="csc") if rows_G else None
        if solver not in SPARSE_SOLVERS:  # dense backends (quadprog, daqp) take arrays
            self.H, self.Aeq = self.H.toarray(), self.Aeq.toarray()
            self.G = None if self.G is None else self.G.toarray()
        # The unconstrained optimum is linear in x0: finite-horizon Riccati feedback u_k = -K_k x_k.
        # Its inputs and states as matrices of x0, for the interior shortcut.
        Pk, gains = np.asarray(P, float), []
        for _ in range(N):
            Kk = np.linalg.solve(R + self.B.T @ Pk @ self.B, self.B.T @ Pk @ self.A)
            Pk = Q + self.A.T @ Pk @ (self.A - self.B @ Kk)
            Pk = (Pk + Pk.T) / 2
            gains.append(Kk)
        Phi, Mu, Mx = np.eye(n), [], []
        for Kk in gains[::-1]:  # K_0 .. K_{N-1}
            Mu.append(-Kk @ Phi)
            Phi = (self.A - self.B @ Kk) @ Phi
            Mx.append(Phi)
        self._Mu, self._Mx = np.vstack(Mu), np.vstack(Mx)  # (N m, n), (N n, n)
        # The condensed problem for a failed solve: built now, so that no control step pays for it.
        if fallback == "auto":
            fallback = "daqp" if solver in SPARSE_SOLVERS and "daqp" in qpsolvers.available_solvers else None
        self.fallback_qp = None
        if fallback is not None:
            self.fallback_qp = PredictionQP(A, B, Q, R, P, N, K, u_lower, u_upper, state_idx, x_lower, x_upper,
                                            terminal=terminal, soft_weight=soft_weight,
                                            soft_quadratic=soft_quadratic, solver=fallback, soft=soft)
        self._osqp = self._osqp_rows = None
        self.last_info = None  # OSQP's info of the last backend call (status, iter, run_time, ...)
        self.set_bounds(u_lower, u_upper, x_lower, x_upper)

    def __getstate__(self):  # the OSQP workspace does not pickle: rebuilt on load
        state = self.__dict__.copy()
        state["_osqp"] = state["_osqp_rows"] = state["last_info"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        if self.solver == "osqp":
            self._setup_osqp()

    def set_bounds(self, u_lower, u_upper, x_lower=None, x_upper=None) -> None:
        N, m, n = self.N, self.m, self.n
        self.u_lower, self.u_upper = np.asarray(u_lower, float), np.asarray(u_upper, float)
        ny = self.H.shape[0]
        lb, ub = np.full(ny, -np.inf), np.full(ny, np.inf)
        lb[:N * m], ub[:N * m] = np.tile(self.u_lower, N), np.tile(self.u_upper, N)
        lb[N * m + N * n:] = 0.0
        h = []
        self.x_lower = self.x_upper = None
        if self.n_con:
            xl, xu = np.asarray(x_lower, float), np.asarray(x_upper, float)
            self.x_lower, self.x_upper = xl, xu
            if self.soft:
                h += [np.tile(xu, N), np.tile(-xl, N)]
            else:
                for k in range(1, N + 1):
                    cols = N * m + (k - 1) * n + self.state_idx
                    lb[cols], ub[cols] = xl, xu
        if self._hf is not None:
            h.append(self._hf)
        self.lb, self.ub = lb, ub
        self._h = np.concatenate(h) if h else None
        if self.fallback_qp is not None:
            self.fallback_qp.set_bounds(u_lower, u_upper, x_lower, x_upper)
        if self.solver == "osqp":
            self._setup_osqp()

    # ---- OSQP through its own API -------------------------------------------------------------
    def _setup_osqp(self) -> None:
        """``l <= C y <= u`` with ``C = [G; Aeq; I_box]`` (box rows only for variables with a finite
        bound: qpsolvers adds the whole identity), set up once; a solve updates ``l``, ``u``."""
        import osqp

        box = np.flatnonzero(np.isfinite(self.lb) | np.isfinite(self.ub))
        n_g = 0 if self.G is None else self.G.shape[0]
        neq = self.Aeq.shape[0]
        if self._osqp is None or not np.array_equal(box, self._osqp_rows):
            rows = ([self.G] if n_g else []) + [self.Aeq, sp.identity(self.H.shape[0], format="csc")[box]]
            self._C = sp.vstack(rows, format="csc")
            self._CT = self._C.T.tocsr()
            self._osqp, self._osqp_rows = None, box
        self._l = np.concatenate([np.full(n_g, -np.inf), np.zeros(neq), self.lb[box]])
        self._u = np.concatenate([self._h if n_g else np.zeros(0), np.zeros(neq), self.ub[box]])
        self._eq0 = n_g
        if self._osqp is None:
            solver = osqp.OSQP()
            solver.setup(P=self.H, q=self._q, A=self._C, l=self._l, u=self._u,
                         **{"verbose": False, **self.options})
            self._osqp = solver
        else:
            self._osqp.update(l=self._l, u=self._u)

    def _solve_osqp(self, x0: np.ndarray) -> np.ndarray | None:
        """OSQP's solution, or None when it failed (see the class docstring)."""
        import osqp

        l, u = self._l.copy(), self._u.copy()
        e = slice(self._eq0, self._eq0 + self.n)
        l[e] = u[e] = self.A @ x0
        try:
            self._osqp.update(l=l, u=u)
            res = self._osqp.solve()
        except Exception:  # noqa: BLE001 - a backend crash must not end the control loop
            self.last_info = None
            return None
        self.last_info = res.info
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED or res.x is None:
            return None
        y, lam = res.x, res.y
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(lam))):
            return None
        eps_abs, eps_rel = float(self.options.get("eps_abs", 1e-3)), float(self.options.get("eps_rel", 1e-3))
        Cy = self._C @ y
        fin_l, fin_u = np.isfinite(l), np.isfinite(u)
        scale_p = max(np.max(np.abs(Cy)), np.max(np.abs(l[fin_l]), initial=0.0), np.max(np.abs(u[fin_u]), initial=0.0))
        viol = max(np.max(l[fin_l] - Cy[fin_l], initial=0.0), np.max(Cy[fin_u] - u[fin_u], initial=0.0))
        if viol > SPARSE_CHECK_FACTOR * (eps_abs + eps_rel * scale_p):
            return None
        k = self.nu + self.nxv  # stationarity on the inputs and states (their linear cost is 0)
        Hy, Cl = self._H_full @ y, self._CT @ lam
        r = np.max(np.abs(Hy[:k] + Cl[:k]))
        if r > SPARSE_CHECK_FACTOR * (eps_abs + eps_rel * max(np.max(np.abs(Hy[:k])), np.max(np.abs(Cl[:k])))):
            return None
        return y

    # ---- per-call --------------------------------------------------------------------------------
    def problem(self, x0: np.ndarray) -> qpsolvers.Problem:
        beq = np.zeros(self.N * self.n)
        beq[:self.n] = self.A @ x0
        return qpsolvers.Problem(self.H, self._q, self.G, self._h, self.Aeq, beq, self.lb, self.ub)

    def unconstrained(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The minimiser without constraints: inputs (N, m) and states x_1..x_N (N, n)."""
        return (self._Mu @ x0).reshape(self.N, self.m), (self._Mx @ x0).reshape(self.N, self.n)

    def _feasible(self, U: np.ndarray, X: np.ndarray, tol: float = 1e-12) -> bool:
        if np.any(U > self.u_upper + tol) or np.any(U < self.u_lower - tol):
            return False
        if self.n_con:
            Xc = X[:, self.state_idx]
            if np.any(Xc > self.x_upper + tol) or np.any(Xc < self.x_lower - tol):
                return False
        return self._hf is None or bool(np.all(self._Hf @ X[-1] <= self._hf + tol))

    def solve(self, x0: np.ndarray, interior_shortcut: bool | None = None) -> QPSolution:
        """Solve for ``x0``; never raises for a solver failure. When the backend fails, the condensed
        fallback answers (``ok=True``, ``fell_back=True``, ``backend`` its name); when that fails
        too (a hard QP that is infeasible), the saturated LQR (``ok=False``)."""
        x0 = np.asarray(x0, float)
        if interior_shortcut is None:
            interior_shortcut = self.interior_shortcut
        t0 = time.perf_counter()
        if interior_shortcut:
            U, X = self.unconstrained(x0)
            if self._feasible(U, X):
                y = np.concatenate([U.ravel(), X.ravel(), np.zeros(self.nc + self.nt)])
                return QPSolution(U[0], U, y[self.nu + self.nxv:], True, time.perf_counter() - t0, y, True,
                                  "interior")
        if self._osqp is not None:
            y = self._solve_osqp(x0)
        else:
            y = solve_safely(self.problem(x0), self.solver, self.options)
        if y is not None:
            U = y[:self.nu].reshape(self.N, self.m)
            return QPSolution(U[0], U, y[self.nu + self.nxv:], True, time.perf_counter() - t0, y,
                              backend=self.solver)
        if self.fallback_qp is not None:
            sol = self.fallback_qp.solve(x0, interior_shortcut=False)
            if sol.ok:
                # y = [U; X; slacks] of the condensed solution (same decision, same layout)
                Xp = self.fallback_qp.states(sol.z, x0)[1:]
                y = np.concatenate([sol.U.ravel(), Xp.ravel(), sol.z[self.fallback_qp.nv:]])
                return QPSolution(sol.u0, sol.U, sol.slack, True, time.perf_counter() - t0, y,
                                  backend=self.fallback_qp.solver, fell_back=True)
        return fallback_solution(self.K, x0, self.u_lower, self.u_upper, self.N, self.nc + self.nt,
                                 time.perf_counter() - t0)

    def states(self, y: np.ndarray, x0: np.ndarray) -> np.ndarray:
        return np.vstack([x0, y[self.nu:self.nu + self.nxv].reshape(self.N, self.n)])
