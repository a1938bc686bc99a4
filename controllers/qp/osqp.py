"""OSQP on the MPC problem of :class:`~quadpend.controllers.qp.sparse.SparseQP`, set up once per
design through osqp's own API (private helpers of the ``osqp`` solver path).

Three things make OSQP answer this plant's constrained QPs in 5 ADMM iterations (median) instead of
~1400 (the 200 hard starts of ``benchmarks/bench_qp.py``; numbers in the README):

1. **The form OSQP sees.** Inputs are written ``u_k = L_k^-T w_k - K_k x_k`` with the
   finite-horizon Riccati gains ``K_k`` of the design's own ``P`` and ``2 (R + B'P_{k+1}B) = L_k L_k'``,
   so the cost is exactly ``1/2 |w|^2`` (plus a constant of ``x0``) for any terminal weight: the
   Hessian is ``I`` on ``w`` and 0 on the states, and the dynamics rows ``x_{k+1} = (A - B K_k) x_k
   + B L_k^-T w_k`` are the stabilised ones. (On the plain sparse form, Hessian blocks 2R = 0.2 ...
   2P ~ 1e5 and the unstable A, OSQP needed 4x more iterations warm, 3x more cold; on the condensed
   whitened form, 80 variables but dense rows, 25 instead of 20 us an iteration and 10x more cold.)
2. **Warm start** of primal and dual from the previous step's last iterate, shifted one stage
   (median 5 iterations on a constrained step, against 150 from the unconstrained optimum with zero
   duals), and a large initial rho (1000; see ``OSQP_SETTINGS``).
3. **Polish on the condensed problem.** OSQP runs with an iteration budget and no tolerance of its
   own (``eps`` 1e-12, never reached); at checkpoints its iterate's active set (OSQP's own polish
   rule: lower-active if ``z - l < -y``, upper-active if ``u - z < y``) is solved exactly on the
   condensed whitened problem of :class:`~quadpend.controllers.qp.condensed.PredictionQP` (``min 1/2|w|^2 +
   q'w, G w <= h``: a 10-30 row system instead of OSQP's own polish, which factorises a 750-row
   reduced KKT matrix: 0.8 ms), and the result is accepted only with a KKT certificate: primal
   feasible, active rows tight, multipliers non-negative (all to 1e-9). A certified answer is the
   QP's optimum to round-off, whatever OSQP's residuals were. OSQP's own ``polishing`` stays off (it
   also prints "Polishing not needed ..." to C stdout, whatever ``verbose`` says, when it finds no
   active constraint).

Everything is counted in iterations (no ``time_limit``, adaptive rho on an iteration interval), so a
solve depends only on its inputs and the warm start: episodes are bit-identical, and ``reset()``
forgets the warm start and restores the initial rho.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dposv as _dposv

#: OSQP settings of the path (a caller's ``solver_options`` override them; ``max_iter`` there is the
#: whole budget, spent in the chunks of ``CHECKPOINTS``). The initial rho matters most (101 hard
#: starts, 300-iteration budget: DAQP answered 34 % of the constrained steps from rho 0.1 or 1, 23 %
#: from 10, 8 % from 100, 1.6 % from 1000, 1.3 % from 1e4: adaptive rho raises it, but by one factor per
#: 50 iterations at most, and a failed solve restarts from it); with adaptive rho off 5.4 %. sigma
#: (1e-6), alpha (1.0-1.8), scaling (1-30), the adaptive-rho interval (25) and tolerance (2) and
#: ``check_termination`` (0) changed the constrained median by < 15 % and the fallback share by
#: < 1.5 points. ``adaptive_rho_interval`` must stay > 0: 0 makes osqp >= 1.0 time the interval
#: (non-deterministic).
OSQP_SETTINGS: dict = {
    "eps_abs": 1e-12,
    "eps_rel": 1e-12,
    "rho": 1000.0,
    "sigma": 1e-3,
    "alpha": 1.6,
    "adaptive_rho": True,
    "adaptive_rho_interval": 50,
    "adaptive_rho_tolerance": 5.0,
    "scaling": 10,
    "check_termination": 25,
    "polishing": False,
    "warm_starting": True,
    "verbose": False,
}
#: Cumulative iteration counts at which the iterate is polished (then every 100 up to the budget). A
#: polish costs ~2 iterations (35-60 us); the first at 5 iterations catches the warm-started steps.
CHECKPOINTS = (5, 15, 30, 50, 75, 100, 125, 150, 200, 250, 300, 400, 500, 600)
#: KKT certificate tolerance (relative to max(1, |h|) for the rows, to max(1, |mu|) for the multipliers).
CERT_TOL = 1e-9
_INF = 1e30  # osqp's OSQP_INFTY
#: The slack weight OSQP's ADMM sees in the softened QP (the polish and its certificate use the
#: design's own, 1e6 by default). With 1e6 OSQP's cost scaling hits its limit and ADMM sees an LP:
#: cold, within 500 iterations it found the active set of 6 of 80 hard-feasible states; with 1e3 (still
#: above the multipliers there, so the same active set) of 80 of 80. On hard-infeasible states (the
#: only ones "hard first" hands to the softened QP) it found it for none of 8 with any weight
#: 10..1e6 (32-70 active rows): there the DAQP fallback answers.
SURROGATE_WEIGHT = 1e3
_TINY = 1e-150  # warm-start entries below this are flushed to 0


def riccati_gains(A, B, Q, R, P, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Finite-horizon Riccati recursion from ``P_N = P``: gains ``K_k`` (N, m, n) and the input
    Hessians ``S_k = R + B'P_{k+1}B`` (N, m, m), k = 0..N-1, with the identity
    ``sum x'Qx + u'Ru + x_N'Px_N = x0'P_0x0 + sum (u_k + K_k x_k)' S_k (u_k + K_k x_k)``."""
    Pk, K, S = np.asarray(P, float), [], []
    for _ in range(N):
        Sk = R + B.T @ Pk @ B
        Kk = np.linalg.solve(Sk, B.T @ Pk @ A)
        Pk = Q + A.T @ Pk @ (A - B @ Kk)
        Pk = (Pk + Pk.T) / 2
        K.append(Kk)
        S.append((Sk + Sk.T) / 2)
    return np.array(K[::-1]), np.array(S[::-1])


def _subdiagonal(blocks: np.ndarray) -> sp.csr_matrix:
    """The (N r, N c) matrix with ``blocks[k]`` (r, c) at block row k, block column k - 1 (k >= 1)."""
    N, r, c = blocks.shape
    M = np.zeros((N * r, N * c))
    for k in range(1, N):
        M[k * r : (k + 1) * r, (k - 1) * c : k * c] = blocks[k]
    return sp.csr_matrix(M)


def sparse_without_roundoff(M, rel: float = 1e-14) -> sp.csc_matrix:
    """``M`` as CSC without explicit zeros or round-off entries (|m| < rel * max|M|): a dense block
    stored whole (or a discretised B with 1e-18 cross terms) would triple the solver's KKT system."""
    M = sp.csc_matrix(M, dtype=float, copy=True)
    if M.nnz:
        M.data[np.abs(M.data) < rel * np.abs(M.data).max()] = 0.0
    M.eliminate_zeros()
    return M


_csc = sparse_without_roundoff


class OsqpMPC:
    """OSQP set up once on the pre-stabilised, whitened sparse form of the MPC QP, polished and
    certified on ``cond`` (the condensed :class:`PredictionQP` of the same data and softening).

    Variables ``y = [w (N m); x_1..x_N (N n); eps (n_c); eps_f (0/1)]`` (slacks only when ``soft``).
    Rows ``l <= C y <= u``: dynamics (N n, equalities), inputs (N m), state bounds (hard: N n_c two-sided;
    soft: 2 N n_c one-sided, relaxed by the slack), terminal polytope, slack bounds ``eps >= 0``.
    :meth:`solve` returns the condensed whitened solution ``w`` (``cond``'s variables) or None.

    ``warm_start``: start from the previous solve's last iterate, shifted one stage (False: every
    solve from the unconstrained optimum with zero duals and the initial rho, so a solve depends on
    its ``x0`` alone: for an instance that is not reset between episodes, e.g. the softened QP of
    "hard first", which the controller calls only when the hard one fails).
    """

    _osqp: Any  # the osqp.OSQP workspace (osqp publishes no types); None until _setup, and when pickled
    _prev: tuple[np.ndarray, np.ndarray, np.ndarray] | None  # last certified (y, lam, x0), for the warm start

    def __init__(
        self,
        A,
        B,
        Q,
        R,
        P,
        N: int,
        state_idx,
        terminal,
        soft: bool,
        soft_weight: float,
        soft_quadratic: float,
        cond,
        options: dict | None = None,
        warm_start: bool = True,
        riccati: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        A, B = np.asarray(A, float), np.asarray(B, float)
        n, m = B.shape
        self.n, self.m, self.N, self.cond, self.soft = n, m, N, cond, soft
        opts = {**OSQP_SETTINGS, **(options or {})}
        self.budget = int(opts.pop("max_iter", CHECKPOINTS[-1]))
        opts["polishing"] = False  # ours (see the module docstring)
        opts["warm_starting"] = True  # the chunks continue from the iterate
        self.settings, self.warm = opts, warm_start
        self.rho0 = float(opts["rho"])
        idx = np.asarray(state_idx, int)
        nc = idx.size
        ns = (nc + (1 if terminal is not None else 0)) if soft else 0
        self.nc, self.ns = nc, ns
        # (K_k, S_k) of :func:`riccati_gains`: the caller's when it has them already
        K, S = riccati if riccati is not None else riccati_gains(A, B, np.asarray(Q, float), np.asarray(R, float), P, N)
        Lt = np.array([np.linalg.cholesky(2 * Sk).T for Sk in S])  # w_k = L_k' v_k
        Minv = np.array([np.linalg.inv(L) for L in Lt])  # v_k = L_k^-T w_k  (L_k' ^-1)
        self._K, self._Lt, self._M = K, Lt, Minv
        nw, nx = N * m, N * n
        self.nw, self.nx, self.nvar = nw, nx, nw + nx + ns
        AK = np.array([A - B @ Kk for Kk in K])
        # ---- matrices ---------------------------------------------------------------------------
        eye_N = sp.identity(N, format="csr")
        Eq_w = sp.block_diag([-B @ Mk for Mk in Minv])
        Eq_x = sp.identity(nx) - _subdiagonal(AK)
        Uw = sp.block_diag(list(Minv))
        Ux = -_subdiagonal(K)

        def zs(r):
            return sp.csr_matrix((r, ns))

        blocks = [sp.hstack([Eq_w, Eq_x, zs(nx)]), sp.hstack([Uw, Ux, zs(nw)])]
        # condensed rows of cond.G: [U <= ub; -U <= -lb; x <= xu; -x <= -xl; terminal] (+ slack bounds)
        p_c = cond.G.shape[0]
        off_ul, off_xu, off_xl = nw, 2 * nw, 2 * nw + N * nc
        off_t = 2 * nw + 2 * N * nc
        up = [np.full(nx, -1), np.arange(nw)]
        lo = [np.full(nx, -1), off_ul + np.arange(nw)]
        if nc:
            sel = sp.csr_matrix((np.ones(nc), (np.arange(nc), idx)), shape=(nc, n))
            Sx = sp.kron(eye_N, sel)
            r = np.arange(N * nc)
            if soft:
                Es = sp.hstack([sp.kron(np.ones((N, 1)), sp.identity(nc)), sp.csr_matrix((N * nc, ns - nc))])
                blocks += [
                    sp.hstack([sp.csr_matrix((N * nc, nw)), Sx, -Es]),
                    sp.hstack([sp.csr_matrix((N * nc, nw)), -Sx, -Es]),
                ]
                up += [off_xu + r, off_xl + r]
                lo += [np.full(N * nc, -1), np.full(N * nc, -1)]
            else:
                blocks.append(sp.hstack([sp.csr_matrix((N * nc, nw)), Sx, zs(N * nc)]))
                up.append(off_xu + r)
                lo.append(off_xl + r)
        self._hf = None
        if terminal is not None:
            Hf, hf = (np.asarray(a, float) for a in terminal)
            pt = Hf.shape[0]
            cols = [sp.csr_matrix((pt, nw + (N - 1) * n)), sp.csr_matrix(Hf)]
            if ns:
                cols.append(sp.hstack([sp.csr_matrix((pt, nc)), -np.ones((pt, 1))]))
            blocks.append(sp.hstack(cols))
            up.append(off_t + np.arange(pt))
            lo.append(np.full(pt, -1))
            self._hf = hf
        if ns:
            blocks.append(sp.hstack([sp.csr_matrix((ns, nw + nx)), sp.identity(ns)]))
            up.append(np.full(ns, -1))
            lo.append(p_c + np.arange(ns))
        self.C = _csc(sp.vstack(blocks, format="csc"))
        self._up, self._lo = np.concatenate(up)[nx:], np.concatenate(lo)[nx:]  # per inequality row
        self._has_up, self._has_lo = self._up >= 0, self._lo >= 0
        self.P = sp.block_diag(
            [sp.identity(nw), sp.csc_matrix((nx, nx)), float(soft_quadratic) * sp.identity(ns)]
            if ns
            else [sp.identity(nw), sp.csc_matrix((nx, nx))],
            format="csc",
        )
        self.q = np.concatenate([np.zeros(nw + nx), np.full(ns, min(float(soft_weight), SURROGATE_WEIGHT))])
        self._AK0, self._K0 = AK[0], K[0]
        # ---- the polish: cond's whitened rows, plus -w_slack <= 0 for the slack bounds -----------
        E = np.zeros((ns, cond._Gw.shape[1]))
        E[np.arange(ns), cond.nv + np.arange(ns)] = -1.0
        self._Gext = np.vstack([cond._Gw, E]) if ns else cond._Gw
        self._ns_pad = np.zeros(ns)
        # ---- warm starts ------------------------------------------------------------------------
        # unconstrained optimum: w = 0, x_k = Phi_k x0 (Riccati closed loop), duals 0
        Phi, X = np.eye(n), []
        for k in range(N):
            Phi = AK[k] @ Phi
            X.append(Phi)
        self._Xunc = np.vstack(X)  # (N n, n)
        self._shift = self._shift_matrix(A, B)
        rows = self.C.shape[0]
        src = np.full(rows, -1)
        stage_blocks = [(0, nx, n), (nx, nw, m)]  # (offset, size, per stage) of the staged row groups
        off = nx + nw
        if nc:
            for _ in range(2 if soft else 1):
                stage_blocks.append((off, N * nc, nc))
                off += N * nc
        for o, size, per in stage_blocks:
            src[o : o + size - per] = np.arange(o + per, o + size)
        src[off:] = np.arange(off, rows)  # terminal and slack rows: kept
        self._ysrc, self._ykeep = np.maximum(src, 0), (src >= 0).astype(float)
        self._osqp = None
        self.set_bounds_vectors(*self._template_bounds(cond.u_lower, cond.u_upper, cond.x_lower, cond.x_upper))
        self._setup()

    # ---- data ------------------------------------------------------------------------------------
    def _template_bounds(self, u_lower, u_upper, x_lower, x_upper):
        N, nx, nc, ns = self.N, self.nx, self.nc, self.ns
        l, u = [np.zeros(nx), np.tile(u_lower, N)], [np.zeros(nx), np.tile(u_upper, N)]
        if nc:
            xl, xu = np.asarray(x_lower, float), np.asarray(x_upper, float)
            if self.soft:
                l += [np.full(2 * N * nc, -_INF)]
                u += [np.tile(xu, N), np.tile(-xl, N)]
            else:
                l.append(np.tile(xl, N))
                u.append(np.tile(xu, N))
        if self._hf is not None:
            l.append(np.full(self._hf.size, -_INF))
            u.append(self._hf)
        if ns:
            l.append(np.zeros(ns))
            u.append(np.full(ns, _INF))
        return np.concatenate(l), np.concatenate(u)

    def set_bounds(self, u_lower, u_upper, x_lower=None, x_upper=None) -> None:
        self.set_bounds_vectors(*self._template_bounds(u_lower, u_upper, x_lower, x_upper))

    def set_bounds_vectors(self, l, u) -> None:
        self._l0, self._u0 = l, u

    def _bounds(self, x0):
        n, nx, m = self.n, self.nx, self.m
        l, u = self._l0.copy(), self._u0.copy()
        l[:n] = u[:n] = self._AK0 @ x0
        k0 = self._K0 @ x0
        l[nx : nx + m] += k0
        u[nx : nx + m] += k0
        return l, u

    def _shift_matrix(self, A, B) -> sp.csr_matrix:
        """The previous iterate shifted one stage, as a matrix of ``[y_prev (w, x); x0_prev]``: inputs
        ``u_k = L_k^-T w_k - K_k x_k`` move one stage earlier, the last one is the Riccati input
        ``-K_{N-1} x_N``; states likewise (``x_{N+1} = A x_N + B u``); w re-expressed at the new stages;
        slacks kept."""
        N, n, m, nw, nx = self.N, self.n, self.m, self.nw, self.nx
        K, M, Lt = self._K, self._M, self._Lt
        cols = np.eye(nw + nx + n)  # unit inputs, mapped column by column
        w = cols[:nw].reshape(N, m, -1)
        X = cols[nw : nw + nx].reshape(N, n, -1)
        x0 = cols[nw + nx :]
        Xf = np.concatenate([x0[None], X], axis=0)  # x_0..x_N
        U = np.einsum("kij,kjc->kic", M, w) - np.einsum("kij,kjc->kic", K, Xf[:N])
        U2 = np.concatenate([U[1:], -np.einsum("ij,jc->ic", K[-1], X[-1])[None]], axis=0)
        X2 = np.concatenate([X[1:], (A @ X[-1] + B @ U2[-1])[None]], axis=0)
        Xf2 = np.concatenate([X[:1], X2], axis=0)  # new x_0 (predicted) .. x_N
        w2 = np.einsum("kij,kjc->kic", Lt, U2 + np.einsum("kij,kjc->kic", K, Xf2[:N]))
        T = np.vstack([w2.reshape(nw, -1), X2.reshape(nx, -1)])
        return _csc(T).tocsr()

    # ---- OSQP ------------------------------------------------------------------------------------
    def _setup(self) -> None:
        import osqp

        l, u = self._bounds(np.zeros(self.n))
        s = osqp.OSQP()
        s.setup(P=sp.triu(self.P, format="csc"), q=self.q, A=self.C, l=l, u=u, **self.settings)
        # statuses after which another chunk may still find the active set (not: infeasible, failed)
        self._go_on = (osqp.SolverStatus.OSQP_MAX_ITER_REACHED, osqp.SolverStatus.OSQP_SOLVED)
        self._osqp, self._max_iter, self._rho_changed = s, None, False
        self._prev = None
        self.last_info = None

    def __getstate__(self):  # the OSQP workspace does not pickle: rebuilt on load
        state = self.__dict__.copy()
        state["_osqp"] = state["last_info"] = state["_prev"] = state["_go_on"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._setup()

    def reset(self) -> None:
        """Forget the warm start and restore the initial rho (adaptive rho carries over between
        solves): the next solve is the first one's."""
        self._prev = None
        if self._rho_changed:
            self._osqp.update_settings(rho=self.rho0)
            self._rho_changed = False

    def forget(self) -> None:
        """The previous solve is not the last step's (an interior step came between)."""
        self._prev = None

    def _start(self, x0):
        if self.warm and self._prev is not None:
            y, lam, x0p = self._prev
            ys = np.empty(self.nvar)
            ys[: self.nw + self.nx] = self._shift @ np.concatenate([y[: self.nw + self.nx], x0p])
            ys[self.nw + self.nx :] = y[self.nw + self.nx :]
            lam_s = lam[self._ysrc] * self._ykeep
            # flush values that would become subnormal in ADMM (solvers.md: ~40x slower iterations)
            ys[np.abs(ys) < _TINY] = 0.0
            lam_s[np.abs(lam_s) < _TINY] = 0.0
            return ys, lam_s
        y = np.zeros(self.nvar)
        y[self.nw : self.nw + self.nx] = self._Xunc @ x0
        lam = np.zeros(self.C.shape[0])
        return y, lam

    def _polish_data(self, x0):
        """(q, h) of ``cond``'s whitened problem at ``x0``, h with the slack rows: what every polish of
        one solve shares."""
        cond = self.cond
        q = cond._Fw @ x0 + cond._qw_const
        h = cond._h0 + cond._W @ x0
        return q, (np.concatenate([h, self._ns_pad]) if self.ns else h)

    def polish(self, x0, Cy, lam, l, u, data=None):
        """The exact optimum for the active set of OSQP's iterate (``Cy = C y``, duals ``lam``), in
        ``cond``'s whitened variables, if its KKT certificate holds (else None). ``data``: the solve's
        :meth:`_polish_data` (computed here when not given)."""
        ne = self.nx
        z, y = Cy[ne:], lam[ne:]
        rows = np.concatenate(
            [self._up[((u[ne:] - z) < y) & self._has_up], self._lo[((z - l[ne:]) < -y) & self._has_lo]]
        )
        q, h = data if data is not None else self._polish_data(x0)
        G = self._Gext
        if rows.size:
            GA = G[rows]
            _, mu, flag = _dposv(GA @ GA.T, -(h[rows] + GA @ q))
            if flag != 0:  # dependent active rows: least squares (the certificate decides)
                mu = np.linalg.lstsq(GA @ GA.T, -(h[rows] + GA @ q), rcond=None)[0]
            w = -q - GA.T @ mu
        else:
            mu, w = None, -q
        r = G @ w - h
        tol = CERT_TOL * max(1.0, float(np.max(np.abs(h))))
        if not r.max() <= tol:  # (also catches NaN)
            return None
        if mu is not None and not (
            np.max(np.abs(r[rows])) <= tol and mu.min() >= -CERT_TOL * max(1.0, float(np.max(np.abs(mu))))
        ):
            return None
        return w

    def solve(self, x0: np.ndarray):
        """``cond``'s whitened optimum ``w`` for ``x0``, or None (budget spent without a certified
        active set, OSQP infeasible/failed). ``last_info``: OSQP's info of the last chunk, with
        ``iter`` the total and ``polishes`` / ``certified`` added."""
        s = self._osqp
        if not self.warm:
            self.reset()
        l, u = self._bounds(x0)
        y0, lam0 = self._start(x0)
        w, total, polishes, info, res = None, 0, 0, None, None
        try:
            data = self._polish_data(x0)
            s.update(l=l, u=u)
            s.warm_start(x=y0, y=lam0)
            for stop in self._stops():
                if stop != self._max_iter:
                    s.update_settings(max_iter=stop)
                    self._max_iter = stop
                res = s.solve(raise_error=False)
                info = res.info
                total += info.iter
                self._rho_changed |= info.rho_updates > 0
                if res.x is None or not (np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.y))):
                    res = None
                    break
                polishes += 1
                w = self.polish(x0, self.C @ res.x, res.y, l, u, data)
                if w is not None or info.status_val not in self._go_on:
                    break
        except Exception:  # noqa: BLE001 - a backend crash must not end the control loop
            w, res = None, None
        if info is not None:
            info.iter, info.polishes, info.certified = total, polishes, w is not None
        if w is not None:  # the next step starts from this iterate, shifted
            assert res is not None  # w is the certified polish of this result's iterate
            self._prev = (res.x.copy(), res.y.copy(), np.array(x0, float))
        else:
            # not certified (budget spent, infeasible, failed): OSQP's iterate and its adapted rho
            # may be far off (after an infeasible QP the duals diverge and rho sits at a bound; kept,
            # they failed the next 46 steps from twice the paper's start): the next solve starts afresh
            self.reset()
        self.last_info = info
        return w

    def _stops(self):
        """Chunk lengths: CHECKPOINTS' increments, then 100 at a time, up to the budget."""
        done = 0
        for c in (*CHECKPOINTS, *range(CHECKPOINTS[-1] + 100, self.budget + 100, 100)):
            c = min(c, self.budget)
            if c > done:
                yield c - done
                done = c
            if done >= self.budget:
                return
