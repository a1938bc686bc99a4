"""The NMPC's converged reference: the multiple-shooting NLP of
:class:`~quadpend.controllers.nlp.ocp.Transcription` solved by IPOPT (bundled with CasADi's wheels,
MUMPS as its linear solver) to its tolerance at every step, warm-started from the previous solution
shifted one stage (primal only)."""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from quadpend.controllers.models.symbolic import SymbolicModel
from quadpend.controllers.nlp.ocp import OCP, Plan, Transcription

#: IPOPT's return statuses that leave a usable solution
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


class IpoptSolver:
    """IPOPT on the :class:`~quadpend.controllers.nlp.ocp.OCP` (``tol``: IPOPT's convergence
    tolerance; ``max_iter``: its iteration limit per step)."""

    def __init__(self, model: SymbolicModel, ocp: OCP, tol: float = 1e-8, max_iter: int = 200):
        self.tr = Transcription(model, ocp)
        opts: dict[str, Any] = {
            "ipopt": {"print_level": 0, "sb": "yes", "tol": tol, "max_iter": max_iter},
            "print_time": False,
            "error_on_fail": False,
        }
        tr = self.tr
        self._solver = ca.nlpsol("nmpc", "ipopt", {"x": tr.z, "f": tr.f, "g": tr.g}, opts)

    def solve(self, x0: np.ndarray, X: np.ndarray, V: np.ndarray, eps: np.ndarray | None = None) -> Plan:
        """IPOPT from the guess (X (N+1, nx), V (N, 4), eps (nc,)) with ``xi_0 = x0`` (nx,)."""
        tr = self.tr
        lbx, ubx = tr.bounds(x0)
        z0 = np.clip(tr.pack(X, V, None if eps is None else np.maximum(eps, 0.0)), lbx, ubx)
        t0 = time.perf_counter()
        try:
            sol = self._solver(x0=z0, lbx=lbx, ubx=ubx, lbg=tr.lbg, ubg=tr.ubg)
            stats = self._solver.stats()
        except RuntimeError as e:  # (an evaluation error that IPOPT could not recover from)
            return Plan(X, V, np.zeros(tr.nc), False, f"IPOPT raised: {e}"[:200], 0, 0.0, time.perf_counter() - t0)
        dt = time.perf_counter() - t0
        status = str(stats.get("return_status", "unknown"))
        Xs, Vs, es = tr.unpack(sol["x"])
        ok = status in CONVERGED and bool(np.all(np.isfinite(Vs)))
        if not ok:
            return Plan(X, V, np.zeros(tr.nc), False, status, int(stats.get("iter_count", 0)), 0.0, dt)
        return Plan(Xs, Vs, es, True, status, int(stats.get("iter_count", 0)), 0.0, dt)
