"""The MPC problem of :class:`~quadpend.controllers.qp.condensed.PredictionQP` in the sparse (non-condensed)
form, for OSQP and the other sparse backends and as the tests' independent formulation. It carries a
condensed DAQP :class:`~quadpend.controllers.qp.condensed.PredictionQP` that answers when its backend fails;
:attr:`~quadpend.controllers.qp.condensed.QPSolution.backend` says which one did. ``solver="osqp"`` runs OSQP
through its own API on the pre-stabilised, whitened sparse form of :mod:`quadpend.controllers.qp.osqp`
(warm-started, an iteration budget, a certified polish)."""

from __future__ import annotations

import time

import numpy as np
import qpsolvers
import scipy.sparse as sp

from quadpend.controllers.qp.backends import qpsolvers_name
from quadpend.controllers.qp.condensed import (
    SPARSE_SOLVERS,
    PredictionQP,
    QPSolution,
    _init_common,
    fallback_solution,
    solve_safely,
)
from quadpend.controllers.qp.osqp import OSQP_SETTINGS, OsqpMPC, riccati_gains, sparse_without_roundoff

_sparse = sparse_without_roundoff


#: SparseQP's OSQP budget, on top of :data:`~quadpend.controllers.qp.osqp.OSQP_SETTINGS` (a caller's
#: options override both): ``max_iter`` is the whole iteration budget of a solve, spent in chunks with
#: a certified polish after each (:mod:`~quadpend.controllers.qp.osqp`); a solve that spends it
#: without a certified active set hands over to the condensed DAQP fallback. Iterations, not wall
#: time, so that a solve (and an episode) does not depend on the machine's load. On 101 of the hard
#: starts of ``benchmarks/bench_qp.py`` the DAQP fallback answered 1.7 % of the constrained steps with
#: 300 iterations (worst step 8 ms), 1.6 % with 500 (13 ms), 1.2 % with 1000 (23 ms), 0.9 % with 2000
#: (44 ms): the first constrained step of an episode (no warm start) needs a median of 150.
SPARSE_OSQP_OPTIONS: dict = {"max_iter": 300}
#: ... and for the softened QP a shorter one: "hard first" calls it only on hard-infeasible steps,
#: cold, where OSQP rarely finds the active set of the exact penalty (see
#: :data:`~quadpend.controllers.qp.osqp.SURROGATE_WEIGHT`) and DAQP answers.
SPARSE_OSQP_SOFT_OPTIONS: dict = {"max_iter": 200}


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

    With ``solver="osqp"`` OSQP is set up (and its KKT matrix factorised) once per design through
    osqp's own API, on the Riccati-pre-stabilised, whitened sparse form of
    :class:`~quadpend.controllers.qp.osqp.OsqpMPC` (not this class's ``H``, ``Aeq``, ``G``, which the
    other sparse backends get); a solve only updates the bounds, warm-starts from the previous
    step's shifted iterate (``warm_start``; None: on for the hard QP, off for the softened one, which
    "hard first" calls only when the hard one fails and which the controller does not reset) and runs
    ADMM in chunks of an iteration budget (``SPARSE_OSQP_OPTIONS``), polishing each chunk's active set
    on the condensed problem. A solve counts as failed (and the condensed DAQP fallback answers, cold)
    when no polished answer passes the KKT certificate within the budget, when OSQP reports
    infeasibility or crashes. A hard QP that is infeasible for DAQP too is reported with ``ok=False``
    (the "hard first" softening then moves on to the softened QP). Deterministic: no wall-time limit.
    """

    interior_shortcut = True
    # set by _init_common (shared with PredictionQP)
    n: int
    m: int
    N: int
    K: np.ndarray  # (m, n)
    solver: str
    options: dict  # the backend's
    fallback_qp: PredictionQP | None
    _osqp: OsqpMPC | None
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
        solver: str = "osqp",
        solver_options: dict | None = None,
        soft: bool = True,
        fallback: str | None = "auto",
        warm_start: bool | None = None,
    ):
        n, m = _init_common(self, B, N, K, solver, solver_options)
        if solver == "osqp":
            self.options = {
                **OSQP_SETTINGS,
                **SPARSE_OSQP_OPTIONS,
                **(SPARSE_OSQP_SOFT_OPTIONS if soft else {}),
                **(solver_options or {}),
            }
        self.warm_start = (not soft) if warm_start is None else bool(warm_start)
        self.A, self.B = np.asarray(A, float), np.asarray(B, float)
        self.Q, self.R, self.P = (np.asarray(M, float) for M in (Q, R, P))
        self.terminal, self.soft_weight, self.soft_quadratic = terminal, float(soft_weight), float(soft_quadratic)
        self.state_idx = np.asarray(state_idx, dtype=int)
        n_con = self.state_idx.size
        nc = n_con if soft else 0
        nt = 1 if (terminal is not None and soft) else 0
        self.nu, self.nxv, self.nc, self.nt, self.n_con, self.soft = N * m, N * n, nc, nt, n_con, soft
        Qs, Rs, Ps, As, Bs = (_sparse(M) for M in (Q, R, P, A, B))
        blocks = (
            [2 * Rs] * N + [2 * Qs] * (N - 1) + [2 * Ps] + ([soft_quadratic * sp.identity(nc + nt)] if nc + nt else [])
        )
        self.H = sp.block_diag(blocks, format="csc")  # (osqp: only its shape; OsqpMPC builds its own)
        self._q = np.concatenate([np.zeros(N * m + N * n), np.full(nc + nt, float(soft_weight))])
        # equality: x_1 - B u_0 = A x0 ; x_{k+1} - A x_k - B u_k = 0
        eye_N = sp.identity(N, format="csc")
        Aeq = sp.hstack(
            [sp.kron(eye_N, -Bs), sp.identity(N * n) - sp.kron(sp.eye(N, k=-1), As), sp.csc_matrix((N * n, nc + nt))],
            format="csc",
        )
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
        if qpsolvers_name(solver) not in SPARSE_SOLVERS:  # dense backends (quadprog, daqp) take arrays
            self.H, self.Aeq = self.H.toarray(), self.Aeq.toarray()
            self.G = None if self.G is None else self.G.toarray()
        # The unconstrained optimum is linear in x0: finite-horizon Riccati feedback u_k = -K_k x_k.
        # Its inputs and states as matrices of x0, for the interior shortcut.
        riccati = riccati_gains(self.A, self.B, self.Q, self.R, self.P, N)  # (K_k, S_k), k = 0..N-1
        Phi, Mu, Mx = np.eye(n), [], []
        for Kk in riccati[0]:
            Mu.append(-Kk @ Phi)
            Phi = (self.A - self.B @ Kk) @ Phi
            Mx.append(Phi)
        self._Mu, self._Mx = np.vstack(Mu), np.vstack(Mx)  # (N m, n), (N n, n)
        # The condensed problem for a failed solve: built now, so that no control step pays for it.
        if fallback == "auto":
            fallback = (
                "daqp" if qpsolvers_name(solver) in SPARSE_SOLVERS and "daqp" in qpsolvers.available_solvers else None
            )
        self.fallback_qp = None
        if fallback is not None:
            self.fallback_qp = PredictionQP(
                A,
                B,
                Q,
                R,
                P,
                N,
                K,
                u_lower,
                u_upper,
                state_idx,
                x_lower,
                x_upper,
                terminal=terminal,
                soft_weight=soft_weight,
                soft_quadratic=soft_quadratic,
                solver=fallback,
                soft=soft,
            )
        self._osqp = None
        self.set_bounds(u_lower, u_upper, x_lower, x_upper)
        if solver == "osqp":
            # the condensed data the polish runs on: the fallback's, or the same problem built for it
            cond = self.fallback_qp or PredictionQP(
                A,
                B,
                Q,
                R,
                P,
                N,
                K,
                u_lower,
                u_upper,
                state_idx,
                x_lower,
                x_upper,
                terminal=terminal,
                soft_weight=soft_weight,
                soft_quadratic=soft_quadratic,
                solver="daqp",
                soft=soft,
            )
            self._osqp = OsqpMPC(
                self.A,
                self.B,
                self.Q,
                self.R,
                self.P,
                N,
                self.state_idx,
                terminal,
                soft,
                self.soft_weight,
                self.soft_quadratic,
                cond,
                self.options,
                warm_start=self.warm_start,
                riccati=riccati,
            )

    @property
    def last_info(self):
        """OSQP's info of the last backend call (status, iter: total iterations, polishes, certified,
        rho_updates, ...), None before one."""
        return None if self._osqp is None else self._osqp.last_info

    def reset(self) -> None:
        """Forget the warm starts (OSQP's shifted iterate and adaptive rho, the DAQP fallback's active
        set): the next episode repeats the first one bit for bit."""
        if self._osqp is not None:
            self._osqp.reset()
        if self.fallback_qp is not None:
            self.fallback_qp.reset()

    def set_bounds(self, u_lower, u_upper, x_lower=None, x_upper=None) -> None:
        N, m, n = self.N, self.m, self.n
        self.u_lower, self.u_upper = np.asarray(u_lower, float), np.asarray(u_upper, float)
        ny = self.H.shape[0]
        lb, ub = np.full(ny, -np.inf), np.full(ny, np.inf)
        lb[: N * m], ub[: N * m] = np.tile(self.u_lower, N), np.tile(self.u_upper, N)
        lb[N * m + N * n :] = 0.0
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
        if self._osqp is not None:
            if self._osqp.cond is not self.fallback_qp:
                self._osqp.cond.set_bounds(u_lower, u_upper, x_lower, x_upper)
            self._osqp.set_bounds(u_lower, u_upper, x_lower, x_upper)

    # ---- OSQP through its own API -------------------------------------------------------------
    def _solve_osqp(self, x0: np.ndarray) -> np.ndarray | None:
        """OSQP's certified solution in this class's layout ``[U; X; slacks]``, or None."""
        assert self._osqp is not None  # called with OSQP only
        w = self._osqp.solve(x0)
        if w is None:
            return None
        cond = self._osqp.cond
        z = cond._LinvT @ w
        return np.concatenate([cond.inputs(z, x0).ravel(), cond.states(z, x0)[1:].ravel(), z[cond.nv :]])

    # ---- per-call --------------------------------------------------------------------------------
    def problem(self, x0: np.ndarray) -> qpsolvers.Problem:
        beq = np.zeros(self.N * self.n)
        beq[: self.n] = self.A @ x0
        return qpsolvers.Problem(self.H, self._q, self.G, self._h, self.Aeq, beq, self.lb, self.ub)

    def unconstrained(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The minimiser without constraints: inputs (N, m) and states x_1..x_N (N, n)."""
        return (self._Mu @ x0).reshape(self.N, self.m), (self._Mx @ x0).reshape(self.N, self.n)

    def _feasible(self, U: np.ndarray, X: np.ndarray, tol: float = 1e-12) -> bool:
        if np.any(self.u_upper + tol < U) or np.any(self.u_lower - tol > U):
            return False
        if self.n_con:
            Xc = X[:, self.state_idx]
            assert self.x_lower is not None and self.x_upper is not None  # set with the constrained states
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
        y: np.ndarray | None  # [U; X; slacks], None when the backend failed
        if interior_shortcut:
            U, X = self.unconstrained(x0)
            if self._feasible(U, X):
                if self._osqp is not None:
                    self._osqp.forget()  # the next constrained step starts from the unconstrained optimum
                y = np.concatenate([U.ravel(), X.ravel(), np.zeros(self.nc + self.nt)])
                return QPSolution(U[0], U, y[self.nu + self.nxv :], True, time.perf_counter() - t0, y, True, "interior")
        if self._osqp is not None:
            y = self._solve_osqp(x0)
        else:
            y = solve_safely(self.problem(x0), qpsolvers_name(self.solver), self.options)
        if y is not None:
            U = y[: self.nu].reshape(self.N, self.m)
            return QPSolution(U[0], U, y[self.nu + self.nxv :], True, time.perf_counter() - t0, y, backend=self.solver)
        if self.fallback_qp is not None:
            self.fallback_qp.reset()  # cold: its last solve was not necessarily the last step's
            sol = self.fallback_qp.solve(x0, interior_shortcut=False)
            if sol.ok:
                assert sol.z is not None  # an ok solution has its decision vector
                # y = [U; X; slacks] of the condensed solution (same decision, same layout)
                Xp = self.fallback_qp.states(sol.z, x0)[1:]
                y = np.concatenate([sol.U.ravel(), Xp.ravel(), sol.z[self.fallback_qp.nv :]])
                return QPSolution(
                    sol.u0,
                    sol.U,
                    sol.slack,
                    True,
                    time.perf_counter() - t0,
                    y,
                    backend=self.fallback_qp.solver,
                    fell_back=True,
                )
        return fallback_solution(
            self.K, x0, self.u_lower, self.u_upper, self.N, self.nc + self.nt, time.perf_counter() - t0
        )

    def states(self, y: np.ndarray, x0: np.ndarray) -> np.ndarray:
        return np.vstack([x0, y[self.nu : self.nu + self.nxv].reshape(self.N, self.n)])
