"""The NMPC's optimal control problem: its weights and limits (:class:`OCP`, numpy) and its
multiple-shooting transcription as an NLP (:class:`Transcription`, CasADi), which IPOPT solves to
convergence (:mod:`quadpend.controllers.nlp.ipopt`). The real-time iteration
(:mod:`quadpend.controllers.nlp.rti`) solves the same problem, linearised once per step.

The problem, with ``xi_k`` the model state (16, or 20 with the motor thrusts), ``v_k`` the commanded
thrust deviations from hover (4, N) and ``F`` the model's step over one control period::

    min   sum_{k<N} xi_k' Q xi_k + v_k' R v_k  +  xi_N' P xi_N  +  rho 1'eps + sigma/2 |eps|^2
    s.t.  xi_0 = x0,   xi_{k+1} = F(xi_k, v_k)                         (the shooting gaps)
          u_lower <= v_k <= u_upper                                    (k = 0..N-1, hard)
          -b - eps <= S xi_k <= b + eps,   eps >= 0                    (k = 1..N, softened)

``S`` selects the scenario's constrained states and ``b`` their bounds. As in the linear MPC
(:class:`~quadpend.controllers.qp.condensed.PredictionQP`), one slack per constrained state bounds its
violation over the horizon and the penalty is linear in the slacks (``rho |eps|_1``): an exact
penalty, so the solution is the hard-constrained one whenever that exists and ``rho`` exceeds the
constraints' multipliers, and a problem whose state constraints cannot be met still has a solution;
``sigma`` keeps it strictly convex. The cost is the paper's, with the linear MPC's DARE terminal weight.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from quadpend.controllers.models.symbolic import SymbolicModel


@dataclass(frozen=True)
class OCP:
    """The problem's numbers (numpy; the states' units and N).

    Attributes:
        N: horizon, control steps.
        Q, R, P: (nx, nx), (4, 4), (nx, nx) stage, input and terminal weights.
        u_lower, u_upper: (4,) thrust deviations from hover the inputs stay within, N.
        con_idx: indices (into the model state) of the constrained states; con_bound: (nc,) their
            bounds, ``|xi_i| <= b_i``.
        soft_weight: rho, per unit of slack; soft_quadratic: sigma.
    """

    N: int
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    con_idx: tuple[int, ...] = ()
    con_bound: np.ndarray = field(default_factory=lambda: np.zeros(0))
    soft_weight: float = 1e6
    soft_quadratic: float = 1.0

    @property
    def nc(self) -> int:
        return len(self.con_idx)

    def cost(self, X: np.ndarray, V: np.ndarray, eps: np.ndarray | None = None) -> float:
        """The cost of states X (N+1, nx), inputs V (N, 4) and slacks eps (nc,) (None: none)."""
        c = float(np.einsum("ki,ij,kj->", X[:-1], self.Q, X[:-1]) + np.einsum("ki,ij,kj->", V, self.R, V))
        c += float(X[-1] @ self.P @ X[-1])
        if eps is not None and eps.size:
            c += self.soft_weight * float(eps.sum()) + 0.5 * self.soft_quadratic * float(eps @ eps)
        return c

    def violation(self, X: np.ndarray) -> np.ndarray:
        """(nc,) the largest violation of each state bound over stages 1..N (0 where met)."""
        if not self.nc:
            return np.zeros(0)
        return np.maximum(np.abs(X[1:, list(self.con_idx)]) - self.con_bound, 0.0).max(axis=0)


@dataclass
class Plan:
    """A solution of the :class:`OCP` (or the guess it started from, when ``ok`` is False).

    Attributes:
        X: (N+1, nx) states, V: (N, 4) inputs (thrust deviations, N), eps: (nc,) slacks.
        ok: the solver returned a usable solution.
        status: the solver's word for how it ended (IPOPT's return status; the RTI's DAQP exit flag).
        iterations: SQP iterations (RTI) or IPOPT iterations.
        model_s: time spent evaluating the model and its derivatives outside the solver, s (the RTI's
            linearisation); solver_s: time in the solver (the RTI's QP: condensing and DAQP; IPOPT: all), s.
        qp_iterations: DAQP's active-set iterations, summed (0 for IPOPT).
        step_N: the largest change of an input the last iteration made, N (RTI).
    """

    X: np.ndarray
    V: np.ndarray
    eps: np.ndarray
    ok: bool
    status: str
    iterations: int
    model_s: float = 0.0
    solver_s: float = 0.0
    qp_iterations: int = 0
    step_N: float = 0.0


class Transcription:
    """:class:`OCP` by multiple shooting on a :class:`~quadpend.controllers.models.symbolic.SymbolicModel`,
    as a CasADi NLP ``min f(z) s.t. lbg <= g(z) <= ubg, lbx <= z <= ubx``.

    ``z = [xi_0; ...; xi_N; v_0; ...; v_{N-1}; eps]``; ``g`` = the gaps ``F(xi_k, v_k) - xi_{k+1}``
    (k = 0..N-1, equal to 0), then ``S xi_k - eps <= b`` and ``S xi_k + eps >= -b`` (k = 1..N).

    Attributes:
        z, f, g: CasADi SX symbol and expressions; lbg, ubg: (ng,) bounds of g; nz, ng: their sizes.
    """

    def __init__(self, model: SymbolicModel, ocp: OCP):
        self.model, self.ocp = model, ocp
        N, nx, nu, nc = ocp.N, model.nx, model.nu, ocp.nc
        self.N, self.nx, self.nu, self.nc = N, nx, nu, nc
        self.nz = nx * (N + 1) + nu * N + nc
        z = ca.SX.sym("z", self.nz)
        X = ca.reshape(z[: nx * (N + 1)], nx, N + 1)  # column k: xi_k
        V = ca.reshape(z[nx * (N + 1) : nx * (N + 1) + nu * N], nu, N)
        eps = z[self.nz - nc :]
        gaps = model.F.map(N)(X[:, :N], V) - X[:, 1:]
        rows = [ca.reshape(gaps, -1, 1)]
        b = np.asarray(ocp.con_bound, float)
        if nc:
            SX_ = ca.reshape(X[list(ocp.con_idx), 1:], -1, 1)  # (nc N,), stage by stage
            E = ca.repmat(eps, N, 1)
            rows += [SX_ - E, SX_ + E]
        self.g = ca.vertcat(*rows)
        self.ng = self.g.shape[0]
        cost = ca.sum2(ca.sum1(X[:, :N] * ca.mtimes(ca.DM(ocp.Q), X[:, :N])))
        cost += ca.sum2(ca.sum1(V * ca.mtimes(ca.DM(ocp.R), V)))
        cost += ca.dot(X[:, N], ca.mtimes(ca.DM(ocp.P), X[:, N]))
        if nc:
            cost += ocp.soft_weight * ca.sum1(eps) + 0.5 * ocp.soft_quadratic * ca.dot(eps, eps)
        self.z, self.f = z, cost
        inf = np.inf
        self.lbg = np.concatenate([np.zeros(nx * N), np.full(nc * N, -inf), np.tile(-b, N)])
        self.ubg = np.concatenate([np.zeros(nx * N), np.tile(b, N), np.full(nc * N, inf)])
        self._lbx = np.concatenate([np.full(nx * (N + 1), -inf), np.tile(ocp.u_lower, N), np.zeros(nc)])
        self._ubx = np.concatenate([np.full(nx * (N + 1), inf), np.tile(ocp.u_upper, N), np.full(nc, inf)])

    def bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lbx, ubx) (nz,) with ``xi_0`` fixed to ``x0`` (nx,)."""
        lbx, ubx = self._lbx.copy(), self._ubx.copy()
        lbx[: self.nx] = ubx[: self.nx] = x0
        return lbx, ubx

    def pack(self, X: np.ndarray, V: np.ndarray, eps: np.ndarray | None = None) -> np.ndarray:
        """``z`` from states X (N+1, nx), inputs V (N, 4) and slacks eps (nc,) (None: zero)."""
        eps = np.zeros(self.nc) if eps is None else np.asarray(eps, float)
        return np.concatenate([np.asarray(X, float).ravel(), np.asarray(V, float).ravel(), eps])

    def unpack(self, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X (N+1, nx), V (N, 4), eps (nc,)) of ``z``."""
        z = np.asarray(z, float).ravel()
        N, nx, nu = self.N, self.nx, self.nu
        nX = nx * (N + 1)
        return z[:nX].reshape(N + 1, nx), z[nX : nX + nu * N].reshape(N, nu), z[nX + nu * N :]
