"""The real-time iteration (SQP-RTI): one Gauss-Newton QP per control step on the
:class:`~quadpend.controllers.nlp.ocp.OCP`, linearised about the previous solution shifted by one
step (Diehl's real-time iteration; acados' ``SQP_RTI``).

Per iteration, about the guess ``(xi_bar, v_bar)``:

1. **Linearise** the shooting steps: ``F_k = F(xi_bar_k, v_bar_k)`` and its Jacobians ``A_k, B_k``, all
   stages in one call of a mapped CasADi function (the model's exact AD derivatives).
2. **Condense** the QP in the lifted form ``xi_{k+1} = A_k xi_k + B_k v_k + d_k``,
   ``d_k = F_k - A_k xi_bar_k - B_k v_bar_k`` (the QP's step closes the shooting gaps), with the inputs
   pre-stabilised by the LQR gain, ``v_k = w_k - K xi_k``: the dense Hessian in ``w`` then stays well
   conditioned on this unstable plant (the linear MPC's remedy, ``solvers.md``: cond ~1e3, not ~1e12).
   The cost is quadratic, so its Gauss-Newton Hessian is the cost's exact one. The products are
   batched per stage (small matrices): on a busy 2-core machine one large product through
   multi-threaded BLAS cost 10x more.
3. **Solve** the dense QP with DAQP (:class:`DaqpSolver`: the active set warm-started from the previous
   step's, shifted one stage). First without the state
   rows (``4 N`` variables, the input rows): when its solution meets every state bound, it is the
   solution of the whole problem (the slacks are then zero), exactly; otherwise the whole problem
   (``4 N + n_c`` variables, input and state rows) is solved. ``docs/explanation/nmpc.md`` has the
   measured alternatives (HPIPM, OSQP, qpOASES, PIQP, ... through CasADi on the sparse QP).
4. **Step**: the QP's trajectory is the new iterate (a full step, no globalisation: the RTI).

Where there is no previous solution to shift (a run's first step, or after a failure) the iterations
start from the saturated LQR's rollout and are globalised (``globalise=True``): each QP's answer is
followed on the nonlinear model with the LQR gain correcting the deviation from it (an iLQR-style
forward pass: the iterate has no shooting gaps), with the step halved until the cost with the exact
penalty on the state bounds decreases. Full Gauss-Newton steps from such a guess were seen to flip the
rotors between their limits and leave the pendulum's domain.

A failed QP (DAQP's exit flag, numbers that are not finite) is reported in the :class:`Plan`, never
raised: the controller falls back.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from quadpend.controllers.models.symbolic import SymbolicModel, feedback_rollout
from quadpend.controllers.nlp.ocp import OCP, Plan

_BIG = 1e30  # DAQP's "no bound"
_ACTIVE, _LOWER = 1, 2  # DAQP's sense bits
#: a state row counts as met by the reduced QP's solution within this (state units): DAQP's primal
#: tolerance on the rows is 1e-6
STATE_ROW_TOL = 1e-6


class DaqpSolver:
    """DAQP on dense QPs ``min 1/2 z'Hz + f'z s.t. bl <= [z; A z] <= bu`` whose matrices are all new at
    every solve, its active set warm-started from the previous solve's shifted by ``src`` (for each
    bound, the index of the bound one stage later; -1: none). ``daqp.solve`` per call: with new ``H``
    and ``A`` every step, a persistent ``daqp.Model``'s ``update`` measured 3-4x slower (0.19 against
    0.05 ms median on the paper's loop), as it refreshes the workspace it would otherwise reuse."""

    def __init__(self, src: np.ndarray, settings: dict | None = None):
        import daqp

        self._daqp = daqp
        self.src = np.asarray(src, int)
        self.settings = dict(settings or {})
        self._lam: np.ndarray | None = None
        self.status, self.iterations = 0, 0

    def forget(self) -> None:
        self._lam = None

    def _sense(self, shift: bool) -> np.ndarray:
        sense = np.zeros(self.src.size, dtype=np.int32)
        lam = self._lam
        if lam is None:
            return sense
        if shift:
            has = self.src >= 0
            shifted = np.zeros_like(lam)
            shifted[has] = lam[self.src[has]]
            lam = shifted
        sense[lam > 0] = _ACTIVE
        sense[lam < 0] = _ACTIVE | _LOWER
        return sense

    def solve(self, H, f, A, bu, bl, shift: bool) -> np.ndarray | None:
        """The solution ``z``, or None (then :attr:`status` says why: DAQP's exit flag, -100 a crash)."""
        try:
            z, _, flag, info = self._daqp.solve(H, f, A, bu, bl, self._sense(shift), **self.settings)
            if flag == -6 and self._lam is not None:  # an overdetermined warm start: cold
                z, _, flag, info = self._daqp.solve(H, f, A, bu, bl, np.zeros(self.src.size, np.int32), **self.settings)
        except Exception:  # noqa: BLE001 - a solver crash must not end the control loop
            self.status, self.iterations = -100, 0
            self.forget()
            return None
        self.status, self.iterations = int(flag), int(info.get("iterations", 0))
        z = np.asarray(z, float)
        if flag != 1 or not np.all(np.isfinite(z)):
            self.forget()
            return None
        self._lam = np.array(info["lam"], float)
        return z


def _stage_sources(N: int, widths: tuple[int, ...], offset: int = 0) -> list[np.ndarray]:
    """For blocks of ``N`` stages of the given widths (laid out block after block), the index of the
    same entry one stage later (-1 for the last stage)."""
    out = []
    for w in widths:
        idx = np.arange(offset, offset + N * w).reshape(N, w)
        sh = np.full_like(idx, -1)
        sh[:-1] = idx[1:]
        out.append(sh.ravel())
        offset += N * w
    return out


class RealTimeIteration:
    """SQP-RTI on ``ocp`` with the prediction model ``model``; ``K`` (4, nx) the pre-stabilising gain
    (the LQR gain of the hover model, the linear MPC's); ``daqp_settings``: DAQP's settings."""

    def __init__(self, model: SymbolicModel, ocp: OCP, K: np.ndarray, daqp_settings: dict | None = None):
        self.model, self.ocp = model, ocp
        self.K = np.asarray(K, float)
        N, nx, nu, nc = ocp.N, model.nx, model.nu, ocp.nc
        self.N, self.nx, self.nu, self.nc = N, nx, nu, nc
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        xn = model.F(x, u)
        stage = ca.Function("stage", [x, u], [xn, ca.jacobian(xn, x), ca.jacobian(xn, u)])
        self._stages = stage.map(N)
        self.nw = nw = N * nu
        self._E = np.zeros((N, nu, nw))  # w_k = E_k w
        for k in range(N):
            self._E[k, :, k * nu : (k + 1) * nu] = np.eye(nu)
        self._S = np.asarray(ocp.con_idx, int)
        self._b = np.tile(np.asarray(ocp.con_bound, float), N)
        self._Eeps = np.tile(np.eye(nc), (N, 1))
        self._lo, self._hi = np.tile(ocp.u_lower, N), np.tile(ocp.u_upper, N)
        # the reduced QP (inputs only): [w (nw); input rows (nw)]
        w_src = np.concatenate([np.arange(nu, nw), np.full(nu, -1)])
        self._inputs = DaqpSolver(np.concatenate([w_src, *_stage_sources(N, (nu,), nw)]), daqp_settings)
        # the whole QP: [w (nw); eps (nc); input rows (nw); upper state rows (N nc); lower state rows (N nc)]
        nz = nw + nc
        full_src = [w_src, np.arange(nw, nz), *_stage_sources(N, (nu, nc, nc), nz)]
        self._full = DaqpSolver(np.concatenate(full_src), daqp_settings)
        self.rollout = feedback_rollout(model, self.K, ocp.u_lower, ocp.u_upper, N)
        self.last_qp: tuple | None = None  # (H, f, A, bu, bl) of the last QP solved (tests, benchmarks)
        self.reduced_hits = 0  # steps whose reduced QP was the answer (for the benchmark)
        self._status, self._its = 0, 0

    def forget(self) -> None:
        """Start the next QP cold (a new episode, or after a failure)."""
        self._inputs.forget()
        self._full.forget()

    # ---- one iteration ---------------------------------------------------------------------------
    def linearise(self, X: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F (N, nx), A (N, nx, nx), B (N, nx, nu)) at the guess X (N+1, nx), V (N, 4)."""
        Fk, A, B = self._stages(X[:-1].T, V.T)
        N, nx, nu = self.N, self.nx, self.nu
        A = np.asarray(A).reshape(nx, N, nx).transpose(1, 0, 2)  # map puts the stages side by side
        B = np.asarray(B).reshape(nx, N, nu).transpose(1, 0, 2)
        return np.asarray(Fk).T, A, B

    def lqr_guess(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The saturated LQR's rollout from ``x0`` on the model: (X (N+1, nx), V (N, 4))."""
        zX, zV = np.zeros((self.nx, self.N + 1)), np.zeros((self.nu, self.N))
        X, V = self.rollout(x0, zX, zV)
        return np.asarray(X).T, np.asarray(V).T

    def penalised_cost(self, X: np.ndarray, V: np.ndarray) -> float:
        """The cost of a gap-free trajectory with the slacks it needs (the exact penalty)."""
        return self.ocp.cost(X, V, self.ocp.violation(X))

    #: the step lengths the globalised iterations try, longest first
    STEPS = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125)

    def _line_search(self, x0, X, V, Xq, Vq, J: float):
        """The first step length of :data:`STEPS` whose feedback rollout lowers the penalised cost ``J``
        of the gap-free iterate (X, V) towards the QP's answer (Xq, Vq): (X, V, J) or None."""
        for a in self.STEPS:
            Xr, Vr = X + a * (Xq - X), V + a * (Vq - V)
            Xs, Vs = self.rollout(x0, Xr.T, Vr.T)
            Xs, Vs = np.asarray(Xs).T, np.asarray(Vs).T
            if np.all(np.isfinite(Xs)):
                Js = self.penalised_cost(Xs, Vs)
                if Js < J:
                    return Xs, Vs, Js
        return None

    def iterate(
        self,
        x0: np.ndarray,
        X: np.ndarray,
        V: np.ndarray,
        iterations: int = 1,
        shift: bool = True,
        globalise: bool = False,
    ) -> Plan:
        """``iterations`` Gauss-Newton SQP steps from the guess (X (N+1, nx), V (N, 4)) with ``xi_0 = x0``
        (nx,); ``shift``: the guess is last step's solution shifted one stage (so is the active set);
        ``globalise``: a gap-free guess (a rollout) and line-searched steps (see the module docstring),
        which stop early once a step no longer lowers the cost."""
        J = np.inf
        if globalise:
            if np.all(np.isfinite(X)):
                J = self.penalised_cost(X, V)
            else:  # the rollout left the model's domain: linearise about the start held, take full steps
                X, V = np.tile(x0, (self.N + 1, 1)), np.zeros_like(V)  # until one rollout is finite
        lin_s = qp_s = 0.0
        step, its, eps = np.inf, 0, np.zeros(self.nc)
        for i in range(iterations):
            t0 = time.perf_counter()
            Fk, A, B = self.linearise(X, V)
            t1 = time.perf_counter()
            lin_s += t1 - t0
            if not (np.isfinite(Fk).all() and np.isfinite(A).all() and np.isfinite(B).all()):
                self.forget()  # e.g. a guess with the pendulum beyond its length (zeta^2 < 0)
                return Plan(X, V, eps, False, "the model is not finite at the guess", i, lin_s, qp_s, its, np.inf)
            res = self._qp(x0, X, V, Fk, A, B, shift and i == 0)
            qp_s += time.perf_counter() - t1
            if res is None:
                return Plan(X, V, eps, False, f"DAQP exit flag {self._status}", i, lin_s, qp_s, its, np.inf)
            X_new, V_new, eps = res
            its += self._its
            if globalise:
                t2 = time.perf_counter()
                found = self._line_search(x0, X, V, X_new, V_new, J)
                qp_s += time.perf_counter() - t2
                if found is not None:
                    X_new, V_new, J = found
                    eps = self.ocp.violation(X_new)
                elif np.isfinite(J):  # no step lowers the cost: (X, V) is as good as this gets
                    return Plan(X, V, self.ocp.violation(X), True, "optimal", i + 1, lin_s, qp_s, its, 0.0)
                # (else: no finite rollout yet, the full step)
            step = float(np.max(np.abs(V_new - V)))
            X, V = X_new, V_new
        return Plan(X, V, eps, True, "optimal", iterations, lin_s, qp_s, its, step)

    def condense(self, x0, A, B, d):
        """The condensed, pre-stabilised QP's pieces at a linearisation (A (N, nx, nx), B (N, nx, nu),
        gaps d (N, nx)) from ``x0``: (G, e) with ``xi_k = G_k w + e_k``, (U, u0) with
        ``v_k = U_k w + u0_k``, and the cost's Hessian Hw and gradient fw in ``w``."""
        N, nx, nu, nw = self.N, self.nx, self.nu, self.nw
        ocp, K = self.ocp, self.K
        Phi = A - B @ K  # (N, nx, nx), the pre-stabilised stages
        G = np.zeros((N + 1, nx, nw))  # xi_k = G_k w + e_k
        e = np.zeros((N + 1, nx))
        e[0] = x0
        for k in range(N):
            c = k * nu
            if c:
                G[k + 1, :, :c] = Phi[k] @ G[k, :, :c]
            G[k + 1, :, c : c + nu] = B[k]
            e[k + 1] = Phi[k] @ e[k] + d[k]
        U = self._E - K @ G[:N]  # v_k = U_k w + u0_k
        u0 = -e[:N] @ K.T
        QG = ocp.Q @ G[1:N]  # batched per stage (see the module docstring)
        RU = ocp.R @ U
        PG = ocp.P @ G[N]
        Gt, Ut = G[1:N].transpose(0, 2, 1), U.transpose(0, 2, 1)
        Hw = 2.0 * ((Gt @ QG).sum(axis=0) + (Ut @ RU).sum(axis=0) + G[N].T @ PG)
        Hw = 0.5 * (Hw + Hw.T)
        fw = 2.0 * (np.einsum("kia,ki->a", QG, e[1:N]) + np.einsum("kia,ki->a", RU, u0) + PG.T @ e[N])
        return G, e, U, u0, Hw, fw

    def _qp(self, x0, Xb, Vb, Fk, A, B, shift: bool):
        """The condensed, pre-stabilised QP at the linearisation; its solution (X, V, eps) or None."""
        N, nc, nw = self.N, self.nc, self.nw
        ocp = self.ocp
        d = Fk - np.einsum("kij,kj->ki", A, Xb[:-1]) - np.einsum("kij,kj->ki", B, Vb)
        G, e, U, u0, Hw, fw = self.condense(x0, A, B, d)
        Uf = U.reshape(-1, nw)
        lo_u, hi_u = self._lo - u0.ravel(), self._hi - u0.ravel()
        # the reduced QP: the inputs' rows only
        free = np.full(nw, _BIG)
        bu = np.concatenate([free, hi_u])
        bl = np.concatenate([-free, lo_u])
        w = self._inputs.solve(Hw, fw, Uf, bu, bl, shift)
        ws = self._inputs
        eps = np.zeros(nc)
        if w is None:
            self._status, self._its = ws.status, ws.iterations
            return None
        self._its = ws.iterations
        self.last_qp = (Hw, fw, Uf, bu, bl)
        if nc:
            C = G[1:, self._S, :].reshape(-1, nw)  # (N nc, nw): the constrained states of stages 1..N
            c0 = e[1:, self._S].ravel()
            met = np.all(np.abs(C @ w + c0) <= self._b + STATE_ROW_TOL)
            if met:
                self.reduced_hits += 1
                self._full.forget()  # (its warm start is stale now)
            else:
                nz = nw + nc
                H = np.zeros((nz, nz))
                H[:nw, :nw] = Hw
                H[nw:, nw:] = ocp.soft_quadratic * np.eye(nc)
                f = np.concatenate([fw, np.full(nc, ocp.soft_weight)])
                Am = np.vstack(
                    [np.hstack([Uf, np.zeros((nw, nc))]), np.hstack([C, -self._Eeps]), np.hstack([C, self._Eeps])]
                )
                inf = np.full(N * nc, _BIG)
                bu = np.concatenate([free, np.full(nc, _BIG), hi_u, self._b - c0, inf])
                bl = np.concatenate([-free, np.zeros(nc), lo_u, -inf, -self._b - c0])
                z = self._full.solve(H, f, Am, bu, bl, shift)
                self._its += self._full.iterations
                if z is None:
                    self._status = self._full.status
                    return None
                self.last_qp = (H, f, Am, bu, bl)
                w, eps = z[:nw], z[nw:]
        X = np.einsum("kia,a->ki", G, w) + e
        V = np.einsum("kia,a->ki", U, w) + u0
        return X, V, eps
