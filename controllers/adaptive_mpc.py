"""Adaptive MPC on a circle of time-varying radius and rate (paper §II-C), rotor thrusts as inputs.

Every step the controller takes (R, Omega, theta) from the reference, maps the state into frame C,
and regulates the deviation from the nominal circle with an MPC whose prediction matrices belong
to the current (R, Omega). Designs are cached on a grid: a cache miss solves the nominal, linearises,
discretises, solves the DARE and builds the QP (~2-3 ms on the fast path below, ~24 ms by the original
construction, which :meth:`AdaptiveCircleMPC.reference_design` keeps); a hit costs only the solve.
By default (``design_grid="interpolate"``) the designs sit on the nodes of a coarse grid (0.01 m x
0.05 rad/s) and the command is the bilinear interpolation of the nodes' commands
(:mod:`quadpend.controllers.design.grid`: 15 designs for Fig 14 instead of 141, and closer to the
exact per-step design than the former nearest-point design); ``"nearest"`` is the former behaviour
(the design at the nearest point of the fine ``quantum`` grid), ``"exact"`` a design at exactly
(R, Omega) whenever it changes (the reference of the error measurement). The non-adaptive variant
keeps the model and nominal of the initial (R, Omega).

Per design (one grid point):

* the model is the C-frame deviation model (16 states, inputs = rotor thrusts minus the nominal
  thrusts), with ``motor_lag`` the 4 rotor thrusts ``f1..f4`` appended (20 states, relative to the
  nominal thrusts; :func:`quadpend.controllers.models.actuation.with_motor_lag`);
* the input bounds are the scenario's band moved to the nominal: per rotor the admissible absolute
  thrust is ``hover + [u_lower, u_upper]``, so the QP bounds are
  ``(hover + u_lower - T_nom, hover + u_upper - T_nom)``; a nominal outside the band raises
  :class:`~quadpend.controllers.models.circle.CircleError`;
* the terminal weight is ``P = p I`` (the paper: 20 I) or, for ``terminal="dare"``, the DARE solution
  of that design's (A, B, Q, R), i.e. the LQR cost-to-go: the horizon then only has to cover the
  steps on which the band is active, which keeps fast control rates (short horizons in seconds) stable.

The commands in flight (``latency_steps``) and the modelled motor thrusts live in one
:class:`~quadpend.controllers.models.actuation.CommandPipeline` in hover-deviation coordinates (what the plant is
sent); each step the measured state is predicted through the pending commands with the nonlinear
model of :mod:`quadpend.controllers.models.nonlinear` in the world frame
(:func:`~quadpend.controllers.models.nonlinear.advance`: RK4, substeps <= 10 ms, the motor lag
integrated exactly) and then mapped into C at the phase the command lands (``predictor="nonlinear"``,
the default), or its deviation with the current design's model, shifted to its nominal
(``u - (T_nom - hover)``) (``predictor="linear"``). The linear prediction's error grows with the
deviation and with the inputs in flight: at R = 0.5 m, Omega = 3.5 rad/s (10 Hz), from a deviation
that is linear to 2 % it is 10 % of the predicted change once the pending command is ~0.3 N off the
nominal thrusts (mostly the roll and yaw rates: the vehicle turns at Omega while it leans 32 deg, and
the body-rate coupling is quadratic in the rate deviations one 0.1 s period of such a command
makes). At 10 Hz with one period of latency and the 15 ms motor lag the linear prediction falls from
the 2 cm push from Omega = 3.6 (R = 0.1 m), 3.3 (0.2 m), 2.8 (0.5 m), 2.6 (1 m) and 2.3 rad/s (2 m)
on the physical preset; the nonlinear one balances R = 0.1-1 m up to 4.0 rad/s (median step 0.66 ms
against 0.13 ms at 10 Hz, 0.39 against 0.07 ms at 50 Hz). Without latency the two are the same.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import ClassVar, Literal, cast

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
import scipy.sparse
from pydantic import Field, PositiveFloat

import quadpend.controllers.models.nonlinear as nlm
from quadpend.controllers.config import InputWeight, PredictiveDesign, StateWeight
from quadpend.controllers.design.context import DesignContext, horizon_steps, pad_states, weight_matrix
from quadpend.controllers.design.gains import dlqr
from quadpend.controllers.design.grid import DesignGrid
from quadpend.controllers.models.actuation import MOTOR_STATES, CommandPipeline, with_motor_lag
from quadpend.controllers.models.circle import (
    CircleError,
    Nominal,
    linearize_C,
    nominal,
    nominal_and_linearization,
    world_to_C_point,
)
from quadpend.controllers.models.linear import LinearModel, zoh
from quadpend.controllers.qp.condensed import PredictionQP, QPSolution, solver_settings
from quadpend.controllers.registry import register
from quadpend.core import schedule
from quadpend.core.interface import Command, Diagnostic, Measurement, PassThroughEstimator, ReferenceSample
from quadpend.core.layout import INPUTS, STATES
from quadpend.core.params import QuadParams
from quadpend.core.rotations import wrap_angle

_I = {n: STATES.index(n) for n in STATES.names}


# ---- the per-design work, fast --------------------------------------------------------------------
# Measured (cProfile on the Fig 14 run, one BLAS thread): a design cost ~24 ms, of which the nominal
# (scipy's hybr, ~28 scalar derivative_C calls) and the linearisation (40 scalar calls) took ~20 ms,
# the DARE (scipy's QZ-based solver, even with P = 20 I: the gain pre-stabilises the QP) ~2 ms and
# the QP's condensing ~3 ms. With OpenBLAS's default threads on the loaded 2-core machine the same
# design took 130-190 ms: scipy's expm and triangular solve and any product above OpenBLAS's threading
# threshold (m n k > 2^18) woke worker threads that then spun against the main thread.
# The fast path: the nominal by Newton on batched residuals whose last iteration already holds the
# linearisation's 40 points (circle.nominal_and_linearization), the ZOH and the DARE in numpy (Taylor
# scaling and squaring; the structure-preserving doubling algorithm), and the condensing with what
# does not change between designs (block Toeplitz index, stacked weights, solver options) computed
# once per controller and every product split per stage below the threading threshold.
# :meth:`AdaptiveCircleMPC.reference_design` keeps the original path (tests and the benchmark compare).


def zoh_numpy(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`quadpend.controllers.models.linear.zoh` (the block matrix exponential of
    ``[[A, B], [0, 0]] dt_s``) by scaling and squaring a degree-18 Taylor polynomial in numpy: within
    1e-13 (relative) of scipy's ``expm`` here, and it spares scipy's LAPACK, whose threads made one
    20 x 20 ``expm`` cost 10-20 ms on the loaded 2-core machine (26 us with one thread)."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * dt_s, B * dt_s
    norm = float(np.max(np.sum(np.abs(M), axis=0)))
    s = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0  # |M / 2^s| <= 1/4
    X = M / 2.0**s
    I = np.eye(n + m)
    E = I + X / 18.0
    for k in range(17, 0, -1):  # Horner: I + X (I + X/2 (I + ... (I + X/18)))
        E = I + (X @ E) / k
    for _ in range(s):
        E = E @ E
    return E[:n, :n], E[:n, n:]


def dare_doubling(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, tol: float = 1e-15, max_iter: int = 60
) -> np.ndarray | None:
    """Stabilising solution P (n, n) of ``P = A'PA - A'PB (R + B'PB)^-1 B'PA + Q`` by the
    structure-preserving doubling algorithm (Chu, Fan, Lin & Wang 2004: ``H_k -> P`` quadratically,
    ~8-12 iterations of a few n x n products here); None when it does not converge (the caller falls
    back to scipy). Measured against ``scipy.linalg.solve_discrete_are`` on the circle designs:
    <= 1e-12 relative."""
    n = A.shape[0]
    G = B @ np.linalg.solve(R, B.T)
    H, Ak, I = np.array(Q, float), np.array(A, float), np.eye(n)
    last = np.inf
    for _ in range(max_iter):
        V = np.linalg.solve(I + G @ H, np.hstack([Ak, G]))  # (I + G H)^-1 [A_k, G_k]
        V1, V2 = V[:, :n], V[:, n:]
        H_next = H + Ak.T @ H @ V1
        G = G + Ak @ V2 @ Ak.T
        Ak = Ak @ V1
        if not np.all(np.isfinite(H_next)):
            return None
        change = np.max(np.abs(H_next - H)) / np.max(np.abs(H_next))
        H = H_next
        if change <= tol or (change <= 1e-12 and change >= last):  # converged, or at its round-off floor
            return (H + H.T) / 2
        last = change
    return None


class CondensingStructure:
    """What the condensed, pre-stabilised QP of :class:`~quadpend.controllers.qp.condensed.PredictionQP` shares
    between the designs of one controller (only A, B, K and, for the DARE terminal cost, P change):
    the block lower-triangular Toeplitz index of ``Z``, the stacked stage weights, the solver options
    and an identity. Builds :class:`CircleQP` instances (no state constraints, no terminal set)."""

    def __init__(self, n: int, m: int, N: int, Q: np.ndarray, R: np.ndarray, solver: str):
        # the solver's options and sparse-backend choice as PredictionQP makes them (once a trivial
        # PredictionQP as the template: 3 ms, and 60 ms when OpenBLAS threads contended)
        self.n, self.m, self.N, self.solver = n, m, N, solver
        self.options, self.sparse = solver_settings(solver)
        k, j = np.meshgrid(np.arange(N + 1), np.arange(N), indexing="ij")
        self.toeplitz = np.where(j < k, k - 1 - j, N)  # Z block (k, j) = A_K^(k-1-j) B, else the zero block N
        self.Qs = np.repeat(np.asarray(Q, float)[None], N + 1, axis=0)  # the last one is replaced by P
        self.R = np.asarray(R, float)
        self.eye_v = np.eye(N * m)
        self.lb = np.full(N * m, -np.inf)

    def build(self, A, B, P, K, u_lower, u_upper) -> CircleQP:
        return CircleQP(self, A, B, P, K, u_lower, u_upper)


class CircleQP(PredictionQP):
    """:class:`~quadpend.controllers.qp.condensed.PredictionQP` for ``(A, B, Q, R, P, N, K, u_lower, u_upper)``
    without state constraints or terminal set, built with batched products from a
    :class:`CondensingStructure` (~0.5-1 ms instead of ~3 ms): the same attributes, the same
    :meth:`solve`; equal to the original construction to round-off (tests/test_adaptive.py)."""

    def __init__(self, st: CondensingStructure, A, B, P, K, u_lower, u_upper):  # no super().__init__: all set here
        n, m, N = st.n, st.m, st.N
        self.n, self.m, self.N, self.K = n, m, N, np.asarray(K, float)
        self.solver, self.options = st.solver, dict(st.options)
        AK = A - B @ self.K
        Ak = np.empty((N + 1, n, n))
        Ak[0] = np.eye(n)
        for k in range(1, N + 1):
            Ak[k] = AK @ Ak[k - 1]
        AkB = np.zeros((N + 1, n, m))
        AkB[:N] = Ak[:N] @ B
        Z3 = AkB[st.toeplitz].transpose(0, 2, 1, 3).reshape(N + 1, n, N * m)  # x_k = A_K^k x0 + Z_k V
        T = Ak.reshape((N + 1) * n, n)
        Mv = st.eye_v - (self.K @ Z3[:N]).reshape(N * m, N * m)  # U = Mv V + Mx x0
        Mx = -(self.K @ Ak[:N]).reshape(N * m, n)
        Qs = st.Qs.copy()
        Qs[N] = P
        # Z' Qbar Z + Mv' Rbar Mv and Z' Qbar T + Mv' Rbar Mx as sums of per-stage products: each
        # product stays below OpenBLAS's threading threshold (the one 80 x 336 x 80 product took
        # 25-50 ms on the loaded 2-core machine with its default threads, the stacked ones 0.13 ms)
        Zt = Z3.transpose(0, 2, 1)
        Mv3 = Mv.reshape(N, m, N * m)
        Mvt = Mv3.transpose(0, 2, 1)
        Hv = (Zt @ (Qs @ Z3)).sum(axis=0) + (Mvt @ (st.R @ Mv3)).sum(axis=0)
        Fv = (Zt @ (Qs @ Ak)).sum(axis=0) + (Mvt @ (st.R @ Mx.reshape(N, m, n))).sum(axis=0)
        self._T, self._Mv, self._Mx = T, Mv, Mx
        self._AkB = AkB  # Z is rebuilt from these (N + 1, n, m) blocks when states() needs it
        self.state_idx = np.asarray((), dtype=int)
        self.soft, self.n_con = True, 0
        self.nv, self.nc, self.nt = N * m, 0, 0
        self.H = Hv + Hv.T
        self._W = np.vstack([-Mx, Mx])
        self.lb = st.lb
        self._hf = None
        # whitening, as PredictionQP: H = L L', z = L^-T w
        Lv = np.linalg.cholesky(self.H)
        Linv, info = scipy.linalg.lapack.dtrtri(Lv, lower=1)  # (scipy's triangular solve: 5-20 ms there)
        if info != 0:
            raise np.linalg.LinAlgError(f"dtrtri failed ({info})")
        self._LinvT = Linv.T
        self._Fw = Linv @ (2 * Fv)
        self._qw_const = np.zeros(N * m)
        MvL = (Mv.reshape(N, m, N * m) @ self._LinvT).reshape(N * m, N * m)  # per stage (see above)
        self._Gw = np.vstack([MvL, -MvL])
        self._Iw = st.eye_v
        self._Gws = scipy.sparse.csc_matrix(self._Gw) if st.sparse else None
        self._Iws = scipy.sparse.identity(N * m, format="csc") if st.sparse else None
        self._toeplitz = st.toeplitz
        # the interior shortcut in two products of x0 (see solve): the unconstrained optimum's inputs
        # U = (Mx - Mv L^-T Fw) x0 and its decision vector z = -L^-T Fw x0
        self._Zint = -(self._LinvT @ self._Fw)
        Kint = Mx + Mv @ self._Zint
        self._Sint = np.vstack([Kint, -Kint])
        self.set_bounds(u_lower, u_upper)
        if hasattr(self, "native_backend"):  # the setup-once backend, as PredictionQP sets it up
            self.native_backend()

    def set_bounds(self, u_lower, u_upper, x_lower=None, x_upper=None) -> None:
        super().set_bounds(u_lower, u_upper, x_lower, x_upper)
        self._h_int = self._h0 + 1e-12  # the rows [U <= ub; -U <= -lb] of the interior test

    def solve(self, x0: np.ndarray, interior_shortcut: bool | None = None) -> QPSolution:
        """:meth:`PredictionQP.solve`, with the interior shortcut's test ``G z <= h`` at the
        unconstrained optimum written as what it is, the band on ``U = Kint x0`` (one 160 x 16 product
        instead of five products up to 160 x 80: the adaptive MPC solves 1-4 QPs per step, most of
        them interior); a constrained step goes to the backend as before."""
        if interior_shortcut is False or (interior_shortcut is None and not self.interior_shortcut):
            return super().solve(x0, interior_shortcut=False)
        t0 = time.perf_counter()
        x0 = np.asarray(x0, float)
        V = self._Sint @ x0
        if not (self._h_int >= V).all():
            sol = super().solve(x0, interior_shortcut=False)
            return dataclasses.replace(sol, solve_s=time.perf_counter() - t0)
        be = self.__dict__.get("_native")
        if be is not None:
            be.forget()  # the next constrained step does not follow this one's solution
        z = self._Zint @ x0
        U = V[: self.nv].reshape(self.N, self.m)
        return QPSolution(U[0], U, z[self.nv :], True, time.perf_counter() - t0, z, True, "interior")

    # Two matrices only states() and residuals() read, rebuilt on demand: they are 45 % of a design's
    # memory (0.3 of 0.7 MB; the Fig 14 run keeps 141 designs). PredictionQP's are attributes, so
    # each has a setter, which refuses (as a property without one would)
    @property
    def _Z(self) -> np.ndarray:
        N, n, m = self.N, self.n, self.m
        return self._AkB[self._toeplitz].transpose(0, 2, 1, 3).reshape((N + 1) * n, N * m)

    @_Z.setter
    def _Z(self, value: np.ndarray) -> None:
        raise AttributeError("CircleQP._Z is rebuilt from its blocks on demand: it cannot be assigned")

    @property
    def G(self) -> np.ndarray:
        return np.vstack([self._Mv, -self._Mv])

    @G.setter
    def G(self, value: np.ndarray) -> None:
        raise AttributeError("CircleQP.G is rebuilt from its blocks on demand: it cannot be assigned")


@dataclass(frozen=True)
class Design:
    """One cached design: the nominal, the discrete deviation model (n = 16 or 20), the LQR gain,
    the terminal weight, the QP and its input bounds (deviations from the nominal thrusts, N)."""

    nom: Nominal
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    P: np.ndarray
    qp: PredictionQP
    lo: np.ndarray
    hi: np.ndarray


#: How the adaptive MPC gets the law of the current (R, Omega) (``design_grid``):
#: ``interpolate``: the bilinear interpolation of the commands of designs at the nodes of a coarse grid
#: (:mod:`quadpend.controllers.design.grid`); ``nearest``: the design at the nearest point of the fine
#: ``quantum`` grid (the former default); ``exact``: a design at exactly (R, Omega) whenever it changes
#: (the measurement's reference: a design on almost every step of a ramp).
DESIGN_GRIDS = ("interpolate", "nearest", "exact")
#: Default node spacing of ``interpolate`` (m, rad/s), chosen from the measured command error against
#: exact per-step designs on the same states (benchmarks/bench_adaptive.py, tests/test_design_grid.py),
#: every node's law acting about the interpolated nominal: the error is second order (/4 per halving)
#: and at 0.05 rad/s 4-50x below that of the former default (``nearest`` on the 0.01 m x 0.005 rad/s
#: quantum grid, the design of the shipped goldens) on every circle measured; 0.1 rad/s would still be
#: no worse than it, 0.2 rad/s is (Fig 14 2.6e-3 N). In Omega, max error (N) at 0.05 rad/s: Fig 14
#: 1.5e-4 (nearest 2.0e-3), circle_physical_rig 8.3e-4 (nearest at its 0.02 rad/s quantum: 4.2e-2),
#: R = 0.5 m, Omega 2 -> 3.5 rad/s at 50 Hz 3.6e-4 (nearest 6.2e-3). In R the sensitivity grows with
#: Omega: at Omega = 4.15 rad/s, R = 0.105 m (10 Hz) 7.3e-3 / 1.3e-3 / 4.6e-4 N at 0.04 / 0.02 /
#: 0.01 m (nearest 5.8e-2), at R = 0.505 m, Omega = 3.8 rad/s (50 Hz) 2.1e-3 / 4.3e-4 / 1.4e-4
#: (nearest 1.1e-1); R keeps 0.01 m (a constant radius at a whole centimetre is a node).
GRID_R_M, GRID_OMEGA_RADPS = 0.01, 0.05
#: The coarsest node spacing a scenario may ask for (m, rad/s): the command error grows with the square
#: of the spacing, and a spacing beyond the circle itself interpolates towards hover.
MAX_GRID = 0.5


class AdaptiveCircleMPC:
    """Diagnostics per step: ``euler_C`` (yaw, pitch, roll in C, rad), ``p_nominal_m``,
    ``p_actual_m`` (radial pendulum offset in C), ``radial_error_m``, ``altitude_error_m``,
    ``relin_ms`` (0 on a cache hit), ``solve_ms``, ``cache_hit``, ``qp_failed``, ``qp_interior``,
    ``omega_model_radps``, ``n_designs`` (see :attr:`diagnostics`).

    Args:
        Q, R: (16, 16), (4, 4) stage weights (Q is padded with zeros on the motor states).
        terminal: ``"dare"`` or p (P = p I on the 16 states).
        u_lower, u_upper: (4,) the scenario's thrust band, deviations from hover (N); default the
            parameters' limits.
        motor_lag: design on the 20-state model with the motor lag ``params.motor_tau_s``.
        latency_steps: control periods between computing a command and its reaching the motors.
        predictor: how the state is advanced through the commands in flight: ``"nonlinear"`` (the
            numpy model, world frame) or ``"linear"`` (the current design's model).
        design_grid: one of :data:`DESIGN_GRIDS`; ``grid``: (m, rad/s) node spacing of ``interpolate``;
            ``quantum``: (m, rad/s) the grid of ``nearest`` (and of the non-adaptive variant); where a
            node of ``interpolate`` has no admissible circle, the exact design at (R, Omega) is used.
    """

    diagnostics: ClassVar[dict[str, Diagnostic]] = {
        "euler_C": Diagnostic(
            "rad", "vector", ("yaw_C", "pitch_C", "roll_C"), description="attitude in the rotating frame C"
        ),
        "p_nominal_m": Diagnostic("m", description="radial pendulum offset of the nominal circle"),
        "p_actual_m": Diagnostic("m", description="radial pendulum offset in C"),
        "radial_error_m": Diagnostic("m", description="distance from the axis minus the reference radius"),
        "altitude_error_m": Diagnostic("m", description="z minus the reference altitude"),
        "relin_ms": Diagnostic("ms", description="re-linearisation time (0 on a cache hit)"),
        "solve_ms": Diagnostic("ms", description="QP solve time (the sum over the designs in use)"),
        "cache_hit": Diagnostic(description="1: every (R, Omega) design in use came from the cache"),
        "qp_failed": Diagnostic(description="1: a QP failed"),
        "qp_interior": Diagnostic(description="1: the unconstrained optimum was feasible (every design in use)"),
        "omega_model_radps": Diagnostic("rad/s", description="the Omega of the design in use"),
        "n_designs": Diagnostic(description="designs whose commands were interpolated (1: one design)"),
    }

    #: how a new design is built: "fast" (~1 ms) or "reference" (the original construction, ~24 ms:
    #: scipy's hybr nominal, one scalar derivative_C per difference, scipy's DARE, PredictionQP)
    design_path: Literal["fast", "reference"] = "fast"

    def __init__(
        self,
        params: QuadParams,
        dt_s: float,
        Q: np.ndarray,
        R: np.ndarray,
        terminal,
        horizon: int,
        estimator: PassThroughEstimator,
        adaptive: bool = True,
        quantum: tuple[float, float] = (0.01, 0.005),
        initial: tuple[float, float] = (0.0, 0.0),
        max_pendulum_angle_deg: float = 50.0,
        solver: str = "daqp",
        u_lower=None,
        u_upper=None,
        motor_lag: bool = False,
        latency_steps: int = 0,
        predictor: str = "nonlinear",
        u_initial=None,
        design_grid: str = "interpolate",
        grid: tuple[float, float] = (GRID_R_M, GRID_OMEGA_RADPS),
    ):
        self.params, self.dt_s, self.N = params, dt_s, horizon
        self.motor_lag = bool(motor_lag)
        if self.motor_lag and not params.motor_tau_s > 0:
            raise ValueError("motor_lag needs params.motor_tau_s > 0")
        self.n = STATES.size + (len(MOTOR_STATES) if self.motor_lag else 0)
        self.Q, self.R = pad_states(np.asarray(Q, float), self.n), np.asarray(R, float)
        if isinstance(terminal, str):
            if terminal != "dare":
                raise ValueError(f"terminal must be 'dare' or a number, got {terminal!r}")
            self.terminal: Literal["dare"] | float = "dare"
        else:
            self.terminal = float(terminal)
        if predictor not in ("linear", "nonlinear"):
            raise ValueError(f"predictor must be 'linear' or 'nonlinear', got {predictor!r}")
        if design_grid not in DESIGN_GRIDS:
            raise ValueError(f"design_grid must be one of {', '.join(DESIGN_GRIDS)}, got {design_grid!r}")
        self.predictor = predictor
        self.design_grid = design_grid
        self.grid = DesignGrid(*grid)
        self.estimator = estimator
        self.adaptive = adaptive
        self.quantum = quantum
        self.initial = initial
        self.max_angle = max_pendulum_angle_deg
        self.solver = solver
        # designs by key: (i, j) a point of the quantum grid, ("node", i, j) a node of ``grid``,
        # ("exact",) the last exact design (design_grid "exact" keeps one)
        self.cache: dict[tuple, Design] = {}
        # per key: the nominal and the continuous (A, B) about it (computed together; the build-time
        # checks fill it, the designs reuse them), or the CircleError of a point without a circle
        self._nominals: dict[tuple, tuple[Nominal, np.ndarray, np.ndarray] | CircleError] = {}
        self._exact_point: tuple[float, float] | None = None
        # per design's QP (by id): the thrusts (bytes) of the operating point its bounds are about now
        self._bounds_about: dict[int, bytes | None] = {}
        self._structure = CondensingStructure(self.n, INPUTS.size, horizon, self.Q, self.R, solver)
        self.hover = params.hover_thrust_N
        self.u_lower = np.full(4, params.input_lower_N) if u_lower is None else np.asarray(u_lower, float)
        self.u_upper = np.full(4, params.input_upper_N) if u_upper is None else np.asarray(u_upper, float)
        self.thrust_limits_N = (self.hover + self.u_lower, self.hover + self.u_upper)  # absolute, per rotor
        # the commands in flight and the modelled motor thrusts, in hover-deviation coordinates (the
        # motor lag is the same for every design: f does not depend on x)
        self.pipeline = CommandPipeline.queue_only(
            dt_s, params.motor_tau_s if self.motor_lag else 0.0, latency_steps, self.u_lower, self.u_upper, u_initial
        )

    def reset(self) -> None:
        self.estimator.reset()
        self.pipeline.reset()
        for design in self.cache.values():  # the cached designs stay; their warm starts do not
            design.qp.reset()

    def _key(self, R: float, Om: float) -> tuple[int, int]:
        return round(R / self.quantum[0]), round(Om / self.quantum[1])

    def _point(self, key: tuple) -> tuple[float, float]:
        """(R, Omega) of a quantum-grid key ``(i, j)`` or a node key ``("node", i, j)``."""
        if key[0] == "node":
            return self.grid.point(key[1:])
        return key[0] * self.quantum[0], key[1] * self.quantum[1]

    def check(self, R: float, Om: float) -> Nominal:
        """The nominal of (R, Omega) at the grid point the controller would use (for ``interpolate``:
        every node around it, or the point itself where a node has no circle); raises :class:`CircleError` when it
        does not exist or its rotor thrusts leave the scenario's band."""
        if self.design_grid == "interpolate":
            keys = self._node_keys(R, Om)
            if keys is not None:
                return self._grid_nominal(keys[0][0])[0]
        if self.design_grid in ("exact", "interpolate"):  # interpolate: a node has no circle; the point's own
            return self._nominal(R, Om)
        return self._grid_nominal(self._key(R, Om))[0]

    def _grid_nominal(self, key: tuple) -> tuple[Nominal, np.ndarray, np.ndarray]:
        """(nominal, continuous A, B) at the grid point ``key``, cached (so is a CircleError: raised
        again on every later call)."""
        out = self._nominals.get(key)
        if out is None:
            R, Om = self._point(key)
            try:
                out = nominal_and_linearization(self.params, R, Om, 0.0, self.max_angle)
                self._check_band(out[0], R, Om)
            except CircleError as e:
                out = e
            self._nominals[key] = out
        if isinstance(out, CircleError):
            raise CircleError(str(out))
        return out

    def _node_keys(self, R: float, Om: float) -> list[tuple[tuple, float]] | None:
        """The grid nodes around (R, Omega) with their weights, or None when one of them has no
        admissible circle (no equilibrium, or a nominal outside the band: the controller then uses the
        exact design at (R, Omega))."""
        keys = [(("node", *node), w) for node, w in self.grid.nodes(R, Om)]
        for key, _ in keys:
            try:
                self._grid_nominal(key)
            except CircleError:
                return None
        return keys

    def _nominal(self, R: float, Om: float, method: str = "newton") -> Nominal:
        return self._check_band(nominal(self.params, R, Om, 0.0, self.max_angle, method=method), R, Om)

    def _check_band(self, nom: Nominal, R: float, Om: float) -> Nominal:
        lo_abs, hi_abs = self.thrust_limits_N
        if np.any(nom.thrust_N <= lo_abs) or np.any(nom.thrust_N >= hi_abs):
            raise CircleError(
                f"the circle R = {R:g} m, Omega = {Om:g} rad/s needs rotor thrusts {np.round(nom.thrust_N, 4).tolist()} N, "
                f"outside the actuator band hover + [{self.u_lower.min():.4g}, {self.u_upper.max():.4g}] N = "
                f"[{lo_abs.max():.4g}, {hi_abs.min():.4g}] N per rotor (actuators:)"
            )
        return nom

    def _cached(self, key: tuple) -> tuple[Design, bool]:
        """(design at the grid point ``key``, cache hit), built now on a miss."""
        d = self.cache.get(key)
        if d is not None:
            return d, True
        if self.design_path == "reference":
            d = self.reference_design(*self._point(key))
        else:
            d = self._fast_design(*self._grid_nominal(key))
        self.cache[key] = d
        return d, False

    def design(self, R: float, Om: float) -> tuple[Design, bool]:
        """(design, cache hit) for the point of the quantum grid nearest (R, Omega), from the cache or
        built now."""
        return self._cached(self._key(R, Om))

    def designs(self, R: float, Om: float) -> tuple[list[tuple[Design, float]], bool]:
        """The designs whose commands are combined at (R, Omega), with their weights (summing to 1),
        and whether all came from the cache; by ``design_grid``."""
        if self.design_grid == "interpolate":
            keys = self._node_keys(R, Om)
            if keys is not None:
                out, hit = [], True
                for key, w in keys:
                    d, h = self._cached(key)
                    out.append((d, w))
                    hit = hit and h
                return out, hit
        if self.design_grid in ("exact", "interpolate"):  # interpolate: where a node around (R, Omega) has
            hit = self._exact_point == (R, Om)  # no admissible circle, the exact design there
            if not hit:
                old = self.cache.pop(("exact",), None)
                if old is not None:
                    self._bounds_about.pop(id(old.qp), None)
                nom, A, B = nominal_and_linearization(self.params, R, Om, 0.0, self.max_angle)
                self._check_band(nom, R, Om)
                self.cache[("exact",)] = (
                    self.reference_design(R, Om) if self.design_path == "reference" else self._fast_design(nom, A, B)
                )
                self._exact_point = (R, Om)
            return [(self.cache[("exact",)], 1.0)], hit
        d, hit = self.design(R, Om)
        return [(d, 1.0)], hit

    def _discrete(self, A: np.ndarray, B: np.ndarray, exp=zoh) -> tuple[np.ndarray, np.ndarray]:
        """The design model at the control period: (A, B) continuous, with the motor lag if modelled."""
        if self.motor_lag:
            lag = with_motor_lag(LinearModel(A, B), self.params.motor_tau_s)
            A, B = lag.A, lag.B
        return exp(A, B, self.dt_s)

    def _bounds(self, nom: Nominal) -> tuple[np.ndarray, np.ndarray]:
        return self.hover + self.u_lower - nom.thrust_N, self.hover + self.u_upper - nom.thrust_N

    def _fast_design(self, nom: Nominal, A: np.ndarray | None = None, B: np.ndarray | None = None) -> Design:
        """The design of ``nom`` (~1-2 ms) from its continuous (A, B) (default: batched linearisation),
        the DARE by doubling, the shared condensing."""
        if A is None:
            A, B = linearize_C(self.params, nom)
        assert B is not None  # given with A
        Ad, Bd = self._discrete(A, B, zoh_numpy)
        P_lqr = dare_doubling(Ad, Bd, self.Q, self.R)
        if P_lqr is None:  # not converged: scipy's solver
            P_lqr = scipy.linalg.solve_discrete_are(Ad, Bd, self.Q, self.R)
        K = np.linalg.solve(self.R + Bd.T @ P_lqr @ Bd, Bd.T @ P_lqr @ Ad)
        P = P_lqr if self.terminal == "dare" else pad_states(self.terminal * np.eye(STATES.size), self.n)
        lo, hi = self._bounds(nom)
        return Design(nom, Ad, Bd, K, P, self._structure.build(Ad, Bd, P, K, lo, hi), lo, hi)

    def reference_design(self, R: float, Om: float) -> Design:
        """The design at exactly (R, Omega) by the original construction, from scratch (~24 ms: scipy's
        hybr nominal, one scalar derivative_C call per difference, scipy's DARE, PredictionQP); the
        baseline the fast path is tested and benchmarked against. Not cached."""
        nom = self._nominal(R, Om, method="hybr")
        Ad, Bd = self._discrete(*linearize_C(self.params, nom, batched=False))
        gain = dlqr(LinearModel(Ad, Bd, self.dt_s), self.Q, self.R)
        P = gain.P if self.terminal == "dare" else pad_states(self.terminal * np.eye(STATES.size), self.n)
        lo, hi = self._bounds(nom)
        qp = PredictionQP(Ad, Bd, self.Q, self.R, P, self.N, gain.K, lo, hi, solver=self.solver)
        return Design(nom, Ad, Bd, gain.K, P, qp, lo, hi)

    @staticmethod
    def _operating_point(designs: list[tuple[Design, float]]) -> Nominal:
        """The weighted nominal of the designs in use: state, thrusts and (R, Omega)."""
        n0 = designs[0][0].nom
        return dataclasses.replace(
            n0,
            R=sum(w * d.nom.R for d, w in designs),
            Omega=sum(w * d.nom.Omega for d, w in designs),
            x=cast(np.ndarray, sum(w * d.nom.x for d, w in designs)),  # (not the start 0: designs is not empty)
            thrust_N=cast(np.ndarray, sum(w * d.nom.thrust_N for d, w in designs)),
        )

    def _use_bounds(self, d: Design, nom: Nominal) -> None:
        """Set design ``d``'s QP bounds to the band about ``nom``'s thrusts (its own, unless it is
        interpolated about an operating point), if they are not set so already."""
        key = None if nom is d.nom else nom.thrust_N.tobytes()
        if self._bounds_about.get(id(d.qp)) != key:  # (None: about its own nominal, as built)
            lo, hi = (d.lo, d.hi) if nom is d.nom else self._bounds(nom)
            d.qp.set_bounds(lo, hi)
            self._bounds_about[id(d.qp)] = key

    def _deviation(self, xc: np.ndarray, R: float, z_ref: float, nom: Nominal) -> np.ndarray:
        """(16,) deviation of the C-frame state ``xc`` from the nominal ``nom`` (position about the
        reference radius and altitude, yaw wrapped)."""
        e = xc - nom.x
        e[_I["z"]] = xc[_I["z"]] - z_ref
        e[_I["x"]] = xc[_I["x"]] - (R if self.adaptive else nom.R)
        e[_I["alpha"]] = wrap_angle(e[_I["alpha"]])
        return e

    def _predict_world(self, x: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World state and motor thrusts (hover deviations) after the pending commands, on the nonlinear
        model (:func:`quadpend.controllers.models.nonlinear.advance`: RK4, substeps <= 10 ms, the motor
        lag integrated exactly)."""
        for u in self.pipeline.pending:
            x, f_next = nlm.advance(self.params, x, f if self.motor_lag else None, u, self.dt_s)
            if self.motor_lag:
                assert f_next is not None  # advance returns the thrusts it was given
                f = f_next
        return x, f

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        x = self.estimator.update(meas)
        ex = ref.extras
        R, Om, th = ex.get("radius_m", 0.0), ex.get("omega_radps", 0.0), ex.get("theta_rad", 0.0)
        z_ref = ref.x_ref[_I["z"]]
        t0 = time.perf_counter()
        if self.adaptive:
            designs, hit = self.designs(R, Om)
        else:
            d0, hit = self.design(*self.initial)
            designs = [(d0, 1.0)]
        relin = 0.0 if hit else time.perf_counter() - t0
        Om_model = Om if self.adaptive else self.initial[1]
        f = self.pipeline.augment(np.zeros(STATES.size))[STATES.size :]  # modelled motor thrusts now (hover deviations)
        xc = world_to_C_point(x, th, Om)
        nonlinear = self.predictor == "nonlinear" and self.pipeline.L
        if nonlinear:  # the state when the new command lands, the same for every design
            x_p, f_p = self._predict_world(x, f)
            xc_p = world_to_C_point(x_p, th + Om * self.dt_s * self.pipeline.L, Om)
        u = np.zeros(INPUTS.size)
        p_nom, solve_s, failed, interior = 0.0, 0.0, False, True
        # Between grid nodes every node's law acts about one operating point, the interpolated nominal
        # (state and thrusts: second-order close to the exact one), with the band about its thrusts.
        # About its own nominal each node would see a first-order deviation and answer with a
        # first-order correction; those cancel in the weighted sum only while no node meets the band
        # (an audit found 23 mm of altitude offset on the paper's +-0.1 N band).
        op = self._operating_point(designs) if len(designs) > 1 else None

        def about(nom: Nominal):
            """(input origin du in hover-deviation coordinates, the deviation from ``nom``, the pending
            commands relative to du): what every design acting about ``nom`` shares."""
            du = nom.thrust_N - self.hover
            e = self._deviation(xc_p if nonlinear else xc, R, z_ref, nom)
            if self.motor_lag:  # the modelled motor thrusts, relative to this nominal
                e = np.concatenate([e, (f_p if nonlinear else f) - du])
            return du, e, [] if nonlinear else [u_h - du for u_h in self.pipeline.pending]

        shared = about(op) if op is not None else None  # between nodes: one operating point for all
        for d, w in designs:  # the commands of the designs in use, combined with their weights
            nom = d.nom if op is None else op
            self._use_bounds(d, nom)
            du, e, pending = shared or about(nom)
            for v in pending:  # to the instant the new command reaches the motors (linear predictor)
                e = d.A @ e + d.B @ v
            sol = d.qp.solve(e)
            u += w * (sol.u0 + du)
            p_nom += w * nom.p0_m
            solve_s += sol.solve_s
            failed, interior = failed or not sol.ok, interior and sol.interior
        u = np.clip(u, self.u_lower, self.u_upper)  # the QP's bounds are the band; clip its round-off
        self.pipeline.push(u)
        return Command(
            u,
            x_hat=x,
            info={
                "euler_C": np.array([xc[_I["alpha"]], xc[_I["beta"]], xc[_I["gamma"]]]),
                "p_nominal_m": p_nom,
                "p_actual_m": xc[_I["r"]],
                "radial_error_m": xc[_I["x"]] - R,
                "altitude_error_m": xc[_I["z"]] - z_ref,
                "relin_ms": relin * 1e3,
                "solve_ms": solve_s * 1e3,
                "cache_hit": float(hit),
                "qp_failed": float(failed),
                "qp_interior": float(interior),
                "omega_model_radps": Om_model,
                "n_designs": float(len(designs)),
            },
        )


class AdaptiveMPCConfig(PredictiveDesign):
    """Adaptive MPC on the scenario's circle reference (paper §II-C): the prediction model is the
    C-frame linearisation about the current (R, Omega), rotor thrusts as inputs, cached on a grid."""

    type: Literal["adaptive_mpc"] = "adaptive_mpc"
    Q: StateWeight = 15.0
    """state weight: a number (times the identity) or {state: weight, scale: rest}"""
    R: InputWeight = 0.8
    """input weight: a number (times the identity) or {u1..u4: weight, scale: rest}"""
    terminal_cost: Literal["dare"] | PositiveFloat = Field(
        "dare",
        description="'dare': per (R, Omega) design the DARE of its (A, B, Q, R), the LQR cost-to-go, so "
        "N = 20 steps suffice at 10-100 Hz; p: P = p I (the paper: 20 I, which needs a horizon "
        "of ~2 s: it falls at 50 Hz with N = 20)",
    )
    adaptive: bool = Field(True, description="false: keep the model of the initial (R, Omega)")
    design_grid: Literal["interpolate", "nearest", "exact"] = Field(
        "interpolate",
        description="'interpolate': designs at the nodes of the grid grid_R_m x grid_omega_radps, "
        "built when first needed, and the command interpolated (bilinear) between the "
        "nodes' commands; 'nearest': the design at the nearest point of the quantum grid "
        "(a new design every 0.005 rad/s); 'exact': a design at exactly (R, Omega) "
        "whenever it changes (the reference the interpolation error is measured against)",
    )
    grid_R_m: PositiveFloat = Field(
        GRID_R_M,
        le=MAX_GRID,
        description="node spacing in R of design_grid: interpolate, m (at most 0.5: the error grows with its square)",
    )
    grid_omega_radps: PositiveFloat = Field(
        GRID_OMEGA_RADPS,
        le=MAX_GRID,
        description="node spacing in Omega of design_grid: interpolate, rad/s, at "
        "most 0.5 (measured command error against exact designs: see "
        "benchmarks/bench_adaptive.py)",
    )
    quantum_R_m: PositiveFloat = Field(
        0.01,
        description="grid of design_grid: nearest (and of the non-adaptive "
        "design, and where a node of the interpolation grid has no "
        "admissible circle), m",
    )
    quantum_omega_radps: PositiveFloat = Field(0.005, description="the same in Omega, rad/s")
    precompute: bool = Field(
        False,
        description="build every (R, Omega) design the schedule visits at start-up, "
        "so no control step pays for a re-linearisation (~1-2 ms each)",
    )
    latency_predictor: Literal["nonlinear", "linear"] = Field(
        "nonlinear",
        description="advance the state through the commands in flight with the nonlinear model (RK4), "
        "or with the current design's linear model (at 10 Hz with one period of latency "
        "and a 15 ms motor lag the linear one falls from Omega = 2.3-3.6 rad/s, by radius; "
        "the nonlinear one holds up to 4.0 rad/s; median step 0.66 ms instead of 0.13 ms "
        "at 10 Hz)",
    )


def _schedule_times(c, duration_s: float) -> np.ndarray:
    """Sample times covering a circle schedule: 41 over the run plus every ramp/step breakpoint."""
    t: list[np.ndarray | list[float]] = [np.linspace(0.0, duration_s, 41)]
    for sch in (c.radius_m, c.omega_radps):
        if hasattr(sch, "ramp"):
            t.append([sch.ramp.t0_s, sch.ramp.t1_s])
        elif hasattr(sch, "steps"):
            t.append([ts for ts, _ in sch.steps])
    return np.clip(np.unique(np.concatenate([*t, [c.start_s]])), 0.0, duration_s)


@register("adaptive_mpc", config=AdaptiveMPCConfig)
def build_adaptive_mpc(cfg: AdaptiveMPCConfig, ctx: DesignContext) -> AdaptiveCircleMPC:
    if ctx.circle is None:
        raise ValueError("adaptive_mpc needs a circle reference (references.circle)")
    c = ctx.circle
    t0 = max(0.0, c.start_s)
    initial = (
        float(schedule.evaluate(c.radius_m, 0.0)),
        float(schedule.evaluate(c.omega_radps, t0)) if c.start_s <= 0 else 0.0,
    )
    Qm, Rm = weight_matrix(cfg.Q, STATES), weight_matrix(cfg.R, INPUTS)
    ctrl = AdaptiveCircleMPC(
        ctx.params,
        ctx.ctrl_dt_s,
        Qm,
        Rm,
        cfg.terminal_cost,
        horizon_steps(cfg, ctx.ctrl_dt_s),
        PassThroughEstimator(ctx.channels),
        cfg.adaptive,
        (cfg.quantum_R_m, cfg.quantum_omega_radps),
        initial,
        ctx.max_pendulum_angle_deg,
        cfg.solver,
        ctx.u_lower_N,
        ctx.u_upper_N,
        ctx.motor_lag(cfg.model_motor_lag),
        ctx.latency_steps if cfg.compensate_latency else 0,
        cfg.latency_predictor,
        ctx.u_initial_N,
        cfg.design_grid,
        (cfg.grid_R_m, cfg.grid_omega_radps),
    )
    # build the first model(s) now: errors surface at build time
    ctrl.designs(*initial) if cfg.adaptive else ctrl.design(*initial)
    if cfg.adaptive:  # every circle of the schedule must have a nominal inside the band (sampled + breakpoints)
        t = _schedule_times(c, ctx.duration_s)
        Rs = np.broadcast_to(schedule.evaluate(c.radius_m, t), t.shape)
        Oms = np.broadcast_to(schedule.evaluate(c.omega_radps, t), t.shape) * (t >= c.start_s)
        if cfg.design_grid == "nearest":  # one check per quantum point
            for key in sorted({ctrl._key(float(R_), float(O_)) for R_, O_ in zip(Rs, Oms)}):
                ctrl.check(key[0] * cfg.quantum_R_m, key[1] * cfg.quantum_omega_radps)
        else:  # interpolate: the nodes around each sample (their nominals are reused by the designs)
            for R_, O_ in sorted({(float(R_), float(O_)) for R_, O_ in zip(Rs, Oms)}):
                ctrl.check(R_, O_)
    if cfg.precompute and cfg.adaptive and cfg.design_grid != "exact":  # exact keeps one design: nothing to precompute
        t = np.arange(0.0, ctx.duration_s + ctx.ctrl_dt_s, ctx.ctrl_dt_s)
        Rs = np.broadcast_to(schedule.evaluate(c.radius_m, t), t.shape)
        Oms = schedule.evaluate(c.omega_radps, t) * (t >= c.start_s)
        for R_, Om_ in zip(np.atleast_1d(Rs), np.atleast_1d(Oms)):
            ctrl.designs(float(R_), float(Om_))
    return ctrl
