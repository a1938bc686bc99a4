"""The MPC problem through TinyMPC's own MPC-structured API (``pip install tinympc``, the ``bench``
extra): a peer of the QP backends, with the same constructor and :meth:`solve` as
:class:`~quadpend.controllers.qp.condensed.PredictionQP`.

TinyMPC solves its own problem, not exactly ours: ADMM on ``x_0..x_N`` with a diagonal ``Q``, ``R``,
hard box bounds on the states and inputs, and its cached infinite-horizon Riccati solution of the
rho-augmented weights ``Q + rho I``, ``R + rho I`` as the terminal cost (not the DARE ``P`` of
``Q``, ``R``). Soft state constraints and a terminal set are not in its API: the state bounds are
hard here (every state of the 200-state set is hard-feasible) and ``terminal`` is refused. So its
first input differs from the reference by more than its ADMM tolerance; the benchmark reports by
how much.

``tinympc`` 0.0.8 pins ``scipy<1.12`` (Python < 3.13), which would downgrade the project's scipy
and numpy: install it with ``pip install --no-deps tinympc`` (it builds from source, ~2 min).
"""

from __future__ import annotations

import time

import numpy as np

from quadpend.controllers.qp.backends import require
from quadpend.controllers.qp.condensed import QPSolution, fallback_solution

#: TinyMPC's settings here (its defaults: tolerances 1e-3, 1000 iterations). Measured on 10 states of
#: the 200-state set: with rho 1, 10 or 100 and tolerances 1e-7 to 1e-3 it converged on 1 of 10
#: within 5000 iterations (rho 100, 1e-3: first input 7e-5 N off); the input band active along the
#: horizon of this unstable plant is the case where ADMM is slow (as for OSQP).
TINYMPC_OPTIONS: dict = {"abs_pri_tol": 1e-5, "abs_dua_tol": 1e-5, "max_iter": 1000}
TINYMPC_RHO = 100.0


class TinyMPCQP:
    """Same arguments as :class:`~quadpend.controllers.qp.condensed.PredictionQP` (``P`` and ``soft`` are not
    used, see the module docstring); ``solve(x0)`` sets ``x0`` and runs TinyMPC's ADMM, warm-started
    by TinyMPC itself from its previous iterates."""

    interior_shortcut = True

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
        solver: str = "tinympc",
        solver_options: dict | None = None,
        soft: bool = True,
        rho: float = TINYMPC_RHO,
    ):
        tinympc = require("tinympc", "tinympc")
        if terminal is not None:
            raise ValueError("tinympc: a terminal set is not in TinyMPC's API")
        Q, R = np.asarray(Q, float), np.asarray(R, float)
        if not (np.allclose(Q, np.diag(np.diag(Q))) and np.allclose(R, np.diag(np.diag(R)))):
            raise ValueError("tinympc: Q and R must be diagonal")
        self.A, self.B = np.asarray(A, float), np.asarray(B, float)
        self.n, self.m = self.B.shape
        self.N, self.K, self.solver = N, np.asarray(K, float), solver
        self.u_lower, self.u_upper = np.asarray(u_lower, float), np.asarray(u_upper, float)
        self.state_idx = np.asarray(state_idx, int)
        self.nc, self.nt = 0, 0
        x_min, x_max = np.full(self.n, -1e17), np.full(self.n, 1e17)
        if self.state_idx.size:
            x_min[self.state_idx], x_max[self.state_idx] = x_lower, x_upper
        self._x_min, self._x_max = x_min, x_max

        def make():
            mpc = tinympc.TinyMPC()
            mpc.setup(
                self.A,
                self.B,
                Q,
                R,
                N + 1,
                rho=rho,
                x_min=x_min,
                x_max=x_max,
                u_min=self.u_lower,
                u_max=self.u_upper,
                **{**TINYMPC_OPTIONS, **(solver_options or {})},
            )
            return mpc

        self._make = make
        self._mpc = make()
        self.last_info: dict = {}

    def reset(self) -> None:
        """A fresh solver: TinyMPC warm-starts from its own previous iterates and has no reset."""
        self._mpc = self._make()

    def solve(self, x0: np.ndarray, interior_shortcut: bool | None = None) -> QPSolution:
        """TinyMPC's first input for ``x0`` (N); ``ok=False`` and the saturated LQR when it does not
        converge. (No interior shortcut: TinyMPC's unconstrained optimum is not our Riccati one.)"""
        x0 = np.asarray(x0, float)
        t0 = time.perf_counter()
        try:
            self._mpc.set_x0(x0)
            out = self._mpc.solve()
            sol = self._mpc._solver.solution
            solved, iters = bool(sol.solved), int(sol.iter)
        except Exception:  # noqa: BLE001 - a backend crash must not end the control loop
            out, solved, iters = None, False, -1
        dt = time.perf_counter() - t0
        self.last_info = {"solved": solved, "iterations": iters}
        if out is None or not solved or not np.all(np.isfinite(out["controls"])):
            return fallback_solution(self.K, x0, self.u_lower, self.u_upper, self.N, 0, dt)
        U = np.asarray(out["controls_all"], float)
        return QPSolution(U[0].copy(), U, np.zeros(0), True, dt, None, False, self.solver)
