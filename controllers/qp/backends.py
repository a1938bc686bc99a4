"""Setup-once QP backends for the condensed, whitened MPC problem of
:class:`~quadpend.controllers.qp.condensed.PredictionQP`, beside qpsolvers (one adapter per class, as
qpsolvers' ``solvers/*_.py``).

The problem every adapter solves (``nz`` variables, ``p`` inequality rows, all matrices fixed per
design, the vectors affine in the state)::

    min 1/2 |w|^2 + q'w   s.t.   G w <= h,   w >= lb        (lb: -inf on the inputs, 0 on the slacks)

qpsolvers hands a backend the whole problem on every call (DAQP re-allocates its workspace and
re-derives the constraint transform, OSQP re-factorises); an adapter here is set up once and a solve
only updates ``q`` and ``h``. Names (the ``solver:`` field of an MPC config):

- ``daqp``: DAQP's ``daqp.Model`` workspace, in the least-distance form ``w' = w + q`` (then only the
  bounds change per step: an ``update(bupper=)`` costs half an ``update(f=, bupper=)``), its active
  set warm-started from the previous step's, shifted one stage. The default.
- ``piqp_native``: PIQP's ``DenseSolver`` (setup once, ``update(c=, h_u=)``; an interior-point
  method: no warm start).
- ``proxqp_native``: proxsuite's dense ``QP`` (``init`` once, ``update(g=, u=)``); cold starts, because
  ``WARM_START_WITH_PREVIOUS_RESULT`` segfaults in proxsuite 0.8.0 on this problem (see solvers.md).

``qpsolvers:NAME`` runs NAME through qpsolvers (``qpsolvers:daqp`` is the former default path); every
other qpsolvers name (``quadprog``, ``clarabel``, ``piqp``, ``proxqp``, ``highs``) does too. OSQP's
setup-once path is in :class:`~quadpend.controllers.qp.sparse.SparseQP` (the sparse form) and
TinyMPC's in :mod:`quadpend.controllers.qp.tinympc` (its own MPC-structured problem).

The peers are optional (``pip install -e ".[bench]"``): a missing package is an ImportError that
names the extra.
"""

from __future__ import annotations

import importlib

import numpy as np

#: The optional-dependency extra (pyproject.toml) that installs the peer backends.
EXTRA = "bench"


def require(module: str, backend: str, package: str | None = None):
    """``import module``, or an ImportError naming the backend, the package and the extra."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        pkg = package or module
        raise ImportError(
            f"QP backend {backend!r} needs the package {pkg!r}, which is not installed: "
            f"pip install -e '.[{EXTRA}]' (or pip install {pkg})"
        ) from e


class CondensedBackend:
    """Base adapter. ``G``: (p, nz) constraint rows; ``lb``: (nz,) lower bounds (-inf or finite);
    ``row_src``: (p,) for each row the index of the row one stage later (-1: none), for shifting a
    warm start; ``options``: backend settings. :meth:`solve` returns ``w`` (nz,) or None (failed)."""

    name = ""

    def __init__(
        self, G: np.ndarray, lb: np.ndarray, row_src: np.ndarray, options: dict | None = None, warm_start: bool = True
    ):
        self.G = np.ascontiguousarray(G, dtype=float)
        self.lb = np.asarray(lb, float)
        self.row_src = np.asarray(row_src, int)
        self.options = dict(options or {})
        self.warm_start = warm_start
        self.p, self.nz = self.G.shape
        self.last_info: dict = {}

    def forget(self) -> None:
        """The previous solution is no longer the last step's (an interior step came between)."""

    def reset(self) -> None:
        """A new episode: nothing of the earlier solves may carry over (default: :meth:`forget`)."""
        self.forget()

    def solve(self, q: np.ndarray, h: np.ndarray) -> np.ndarray | None:
        raise NotImplementedError


class DaqpBackend(CondensedBackend):
    """DAQP's workspace (``daqp.Model``), set up once. With ``w' = w + q`` the problem becomes the
    least-distance ``min 1/2|w'|^2 s.t. G w' <= h + G q, w' >= lb + q``: its cost never changes.
    Warm start: the active set of the previous solve, shifted one stage (rows of stage k+1 become
    those of stage k); a warm start DAQP rejects is retried cold."""

    name = "daqp"
    _ACTIVE, _LOWER = 1, 2  # DAQP's sense bits

    def __init__(self, G, lb, row_src, options=None, warm_start=True):
        super().__init__(G, lb, row_src, options, warm_start)
        daqp = require("daqp", self.name)
        self._daqp = daqp
        nz, p = self.nz, self.p
        self._simple = np.isfinite(self.lb)
        self._bu = np.concatenate([np.full(nz, 1e30), np.zeros(p)])
        self._bl = np.concatenate([np.where(self._simple, self.lb, -1e30), np.full(p, -1e30)])
        self._model = daqp.Model()
        flag = self._model.setup(np.eye(nz), np.zeros(nz), self.G, self._bu, self._bl)
        flag = flag[0] if isinstance(flag, tuple) else flag
        if flag < 0:
            raise RuntimeError(f"DAQP setup failed ({flag})")
        if self.options:
            self._model.settings = self.options
        self._q_simple = None
        self._lam = None
        self._cold = np.zeros(nz + p, dtype=np.int32)

    def forget(self) -> None:
        self._lam = None

    def _shifted_sense(self, lam: np.ndarray) -> np.ndarray:
        nz = self.nz
        sense = np.zeros(nz + self.p, dtype=np.int32)
        sense[:nz][(lam[:nz] != 0) & self._simple] = self._ACTIVE | self._LOWER
        act = lam[nz:] != 0
        src = self.row_src
        shifted = np.zeros(self.p, dtype=bool)
        has = src >= 0
        shifted[has] = act[src[has]]
        sense[nz:][shifted] = self._ACTIVE
        return sense

    def solve(self, q, h):
        nz = self.nz
        self._bu[nz:] = h + self.G @ q
        qs = q[self._simple]
        changed = self._q_simple is None or not np.array_equal(qs, self._q_simple)
        kw = {"bupper": self._bu}
        if changed:  # the slacks' linear cost is constant per design: usually set once
            self._bl[:nz][self._simple] = self.lb[self._simple] + qs
            self._q_simple = qs.copy()
            kw["blower"] = self._bl
        if not self.warm_start or self._lam is None:
            # cold, explicitly: DAQP's workspace would otherwise start from whatever active set an
            # earlier solve (another step, another episode) left in it
            kw["sense"] = self._cold
        else:
            kw["sense"] = self._shifted_sense(self._lam)
        self._model.update(**kw)
        wp, _, flag, info = self._model.solve()
        if flag == -6 and kw["sense"] is not self._cold:  # an overdetermined warm start: cold
            self._model.update(sense=self._cold)
            wp, _, flag, info = self._model.solve()
        self.last_info = {"exitflag": int(flag), "iterations": int(info.get("iterations", -1))}
        if flag != 1 or not np.all(np.isfinite(wp)):
            self._lam = None
            return None
        self._lam = np.array(info["lam"], float)
        return np.asarray(wp, float) - q


class PiqpBackend(CondensedBackend):
    """PIQP's dense interior-point solver, set up once; ``update(c=q, h_u=h)`` per solve."""

    name = "piqp_native"

    def __init__(self, G, lb, row_src, options=None, warm_start=True):
        super().__init__(G, lb, row_src, options, warm_start)
        self._piqp = require("piqp", self.name)
        self._setup()

    def _setup(self) -> None:
        piqp = self._piqp
        self._s = piqp.DenseSolver()
        for k, v in {"eps_abs": 1e-9, "eps_rel": 1e-9, **self.options}.items():
            setattr(self._s.settings, k, v)
        x_l = np.where(np.isfinite(self.lb), self.lb, -np.inf)
        self._s.setup(
            np.asfortranarray(np.eye(self.nz)),
            np.zeros(self.nz),
            None,
            None,
            np.asfortranarray(self.G),
            None,
            np.zeros(self.p),
            x_l,
            None,
        )

    def reset(self) -> None:
        """A fresh workspace (PIQP starts each solve from its previous iterate)."""
        self._setup()

    def solve(self, q, h):
        try:
            self._s.update(c=q, h_u=h)
            status = self._s.solve()
        except Exception:  # noqa: BLE001 - a backend crash must not end the control loop
            return None
        info = self._s.result.info
        self.last_info = {"status": str(status), "iterations": int(info.iter)}
        x = np.array(self._s.result.x, float)
        return x if status == self._piqp.PIQP_SOLVED and np.all(np.isfinite(x)) else None


class ProxqpBackend(CondensedBackend):
    """proxsuite's dense ProxQP, ``init`` once, ``update(g=q, u=h)`` per solve, cold start (its warm
    start from the previous result segfaults in proxsuite 0.8.0 here)."""

    name = "proxqp_native"
    _INF = 1e20

    def __init__(self, G, lb, row_src, options=None, warm_start=False):
        super().__init__(G, lb, row_src, options, warm_start=False)
        proxsuite = require("proxsuite", self.name)
        self._px = proxsuite.proxqp
        nz, p = self.nz, self.p
        self._s = self._px.dense.QP(nz, 0, p, True)
        # infeasibility thresholds far below their 1e-4 defaults: with those, ProxQP called 4 of 10
        # of the (always feasible) softened QPs of the hard starts "primal infeasible"
        for k, v in {
            "eps_abs": 1e-9,
            "eps_rel": 0.0,
            "eps_primal_inf": 1e-14,
            "eps_dual_inf": 1e-14,
            "verbose": False,
            **self.options,
        }.items():
            setattr(self._s.settings, k, v)
        self._s.settings.initial_guess = self._px.InitialGuess.NO_INITIAL_GUESS
        l_box = np.where(np.isfinite(self.lb), self.lb, -self._INF)
        self._s.init(
            np.eye(nz),
            np.zeros(nz),
            None,
            None,
            self.G,
            np.full(p, -self._INF),
            np.zeros(p),
            l_box,
            np.full(nz, self._INF),
        )

    def solve(self, q, h):
        try:
            self._s.update(g=q, u=h)
            self._s.solve()
        except Exception:  # noqa: BLE001
            return None
        r = self._s.results
        self.last_info = {"status": str(r.info.status), "iterations": int(r.info.iter)}
        x = np.array(r.x, float)
        return x if r.info.status == self._px.PROXQP_SOLVED and np.all(np.isfinite(x)) else None


#: Native condensed backends by name (a plain dict; an unknown name is a qpsolvers name or an error).
CONDENSED_BACKENDS: dict[str, type[CondensedBackend]] = {
    "daqp": DaqpBackend,
    "piqp_native": PiqpBackend,
    "proxqp_native": ProxqpBackend,
}
#: Backends with their own problem class (not the condensed data): name -> (module, package).
OWN_BACKENDS: dict[str, tuple[str, str]] = {"tinympc": ("tinympc", "tinympc")}
_PACKAGES = {
    "daqp": ("daqp", "daqp"),
    "piqp_native": ("piqp", "piqp"),
    "proxqp_native": ("proxsuite", "proxsuite"),
    **OWN_BACKENDS,
}
QPSOLVERS_PREFIX = "qpsolvers:"
#: qpsolvers backends the project knows (an uninstalled one is an ImportError naming the extra)
_QPSOLVERS_PEERS = {"daqp", "osqp", "quadprog", "piqp", "proxqp", "clarabel", "highs"}


def qpsolvers_name(solver: str) -> str:
    """The qpsolvers backend behind ``solver`` (``qpsolvers:daqp`` -> ``daqp``, ``piqp_native`` -> ``piqp``)."""
    if solver.startswith(QPSOLVERS_PREFIX):
        return solver[len(QPSOLVERS_PREFIX) :]
    return solver.removesuffix("_native")


def known_solvers() -> list[str]:
    import qpsolvers

    return sorted(
        set(CONDENSED_BACKENDS)
        | set(OWN_BACKENDS)
        | {"osqp"}
        | set(qpsolvers.available_solvers)
        | {QPSOLVERS_PREFIX + s for s in qpsolvers.available_solvers}
    )


def check_solver(solver: str) -> str:
    """``solver`` if it can run here; ValueError for an unknown name (listing the known ones),
    ImportError naming the extra for a known backend whose package is missing."""
    import qpsolvers

    if solver in _PACKAGES:
        module, package = _PACKAGES[solver]
        require(module, solver, package)
        return solver
    base = qpsolvers_name(solver) if solver.startswith(QPSOLVERS_PREFIX) else solver
    if base in qpsolvers.available_solvers:
        return solver
    if base in _QPSOLVERS_PEERS:
        raise ImportError(f"QP solver {base!r} is not installed: pip install -e '.[{EXTRA}]' (or pip install {base})")
    raise ValueError(f"QP solver {solver!r} is not known; available: {', '.join(known_solvers())}")


def condensed_row_src(N: int, m: int, n_con: int, n_terminal: int) -> np.ndarray:
    """For PredictionQP's rows ``[U <= ub (N m); -U <= -lb (N m); x <= xu (N n_con); -x <= -xl
    (N n_con); terminal (n_terminal)]``: the row of the same bound one stage later (-1 for the last
    stage and the terminal rows)."""
    src, off = [], 0
    for width in (m, m, n_con, n_con):
        idx = np.arange(off, off + N * width).reshape(N, width)
        sh = np.full_like(idx, -1)
        sh[:-1] = idx[1:]
        src.append(sh.ravel())
        off += N * width
    src.append(np.full(n_terminal, -1))
    return np.concatenate(src)
