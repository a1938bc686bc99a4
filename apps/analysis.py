"""Stability analysis of a scenario's MPC design: X_f (Algorithm 1) with a-posteriori checks, and
2-D slices of X_N (Algorithm 2: grid, exact polygon, empirical basin on the MuJoCo plant)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from quadpend.controllers.design.context import DesignContext, cost_design
from quadpend.controllers.qp.condensed import PredictionQP
from quadpend.controllers.sets.admissible import TerminalSet, aposteriori_checks, sample_set, terminal_set_for
from quadpend.controllers.sets.region import FeasibleSet, point_in_polygon
from quadpend.core.layout import STATES


@dataclass
class Design:
    """The linear design an MPC config implies: model, weights, LQR gain, constraint set."""

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    K: np.ndarray
    N: int
    u_lower: np.ndarray
    u_upper: np.ndarray
    state_names: list[str]
    state_bounds: np.ndarray

    @classmethod
    def from_context(cls, cfg, ctx: DesignContext) -> Design:
        model = ctx.discrete_model(cfg.model_coupling)
        Q, R, g, P = cost_design(cfg, model)
        names, bounds = ctx.constrained_states()
        return cls(
            model.A, model.B, Q, R, P, g.K, getattr(cfg, "horizon", 20), ctx.u_lower_N, ctx.u_upper_N, names, bounds
        )

    @property
    def A_K(self) -> np.ndarray:
        return self.A - self.B @ self.K

    def constraint_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """C (s, 16), b (s,) of ``|C x| <= b`` for u = -K x and the constrained states."""
        if not np.allclose(self.u_lower, -self.u_upper):
            raise ValueError("X_f needs a symmetric thrust band (|u_i| <= u_max)")
        E = np.eye(STATES.size)[STATES.indices(self.state_names)]
        return np.vstack([self.K, E]), np.concatenate([self.u_upper, self.state_bounds])

    def with_state_box(self, bound: float) -> Design:
        """The same design with every one of the 16 states bounded by ``|x_i| <= bound`` instead of
        the scenario's constraints (the inputs keep their band)."""
        return replace(self, state_names=list(STATES.names), state_bounds=np.full(STATES.size, float(bound)))

    def constraint_text(self) -> str:
        """The constraint set in words, e.g. ``|u_i| <= 0.1 N, |r| <= 0.25 m, |s| <= 0.25 m``."""
        from quadpend.core.layout import STATE_UNITS

        u = f"|u_i| <= {float(np.max(self.u_upper)):g} N"
        b = self.state_bounds
        if len(self.state_names) == STATES.size and np.allclose(b, b[0]):
            return f"{u}, |x_i| <= {b[0]:g} for all {STATES.size} states"
        return ", ".join([u] + [f"|{n}| <= {v:g} {STATE_UNITS[n]}" for n, v in zip(self.state_names, b)])

    def terminal_set(self, use_cache: bool = True) -> TerminalSet:
        self.constraint_rows()  # checks the band is symmetric
        return terminal_set_for(
            self.A_K,
            self.K,
            self.u_upper,
            STATES.indices(self.state_names),
            self.state_bounds,
            list(STATES.names),
            use_cache,
        )

    def feasible_set(self, xf: TerminalSet) -> FeasibleSet:
        idx = STATES.indices(self.state_names)
        qp = PredictionQP(
            self.A,
            self.B,
            self.Q,
            self.R,
            self.P,
            self.N,
            self.K,
            self.u_lower,
            self.u_upper,
            idx,
            -self.state_bounds,
            self.state_bounds,
            terminal=(xf.H, xf.h),
            soft=False,
        )
        return FeasibleSet.from_qp(qp, idx, self.state_bounds)

    def checks(self, xf: TerminalSet, rng: np.random.Generator, n: int = 400) -> dict:
        C, b = self.constraint_rows()
        pts = sample_set(xf, rng, n // 2, n // 2)
        return aposteriori_checks(xf, self.A_K, self.K, self.P, self.Q, self.R, C, b, pts)


PAPER_CODE_STATE_BOUND = 5.0  # the paper's code bounds every state by |x_i| <= 5 (its "320 inequalities")
CHECK_TOL = 1e-9  # a worst violation up to this is round-off: the property holds

# (key, what it checks) of the a-posteriori checks, each a worst violation: <= 0 means it holds
CHECKS = (
    ("invariance", "invariance, A_K x stays in X_f"),
    ("constraints", "admissibility, |u| <= u_max (u = -K x) and the state bounds"),
    ("lyapunov", "Lyapunov decrease, V_f(A_K x) - V_f(x) + l(x, -K x) <= 0"),
)


def check_verdicts(checks: dict, tol: float = CHECK_TOL) -> dict[str, bool]:
    """Whether each a-posteriori check holds: its worst violation is at most ``tol`` (round-off)
    -- for the Lyapunov decrease, relative to l(x, -K x)."""
    worst = {
        "invariance": checks["invariance"],
        "constraints": checks["constraints"],
        "lyapunov": checks["lyapunov_relative"],
    }
    return {k: bool(v <= tol) for k, v in worst.items()}


def describe_checks(checks: dict, tol: float = CHECK_TOL) -> list[str]:
    """The a-posteriori checks for a person: one line each, its verdict, then its worst violation
    (the largest amount by which a sampled point breaks the property; zero or negative means none
    does, and a positive value up to ``tol`` is round-off)."""
    ok = check_verdicts(checks, tol)
    head = (
        f"a-posteriori checks over {checks['n_points']} points of X_f (worst violation: <= 0 holds, "
        f"positive up to {tol:.0e} is round-off, above it fails):"
    )
    lines = [head]
    for key, what in CHECKS:
        v = f"{checks[key]:.2e}" + (f", relative to l {checks['lyapunov_relative']:.2e}" if key == "lyapunov" else "")
        lines.append(f"  {'holds' if ok[key] else 'FAILS'}  {what} (worst violation {v})")
    return lines


@dataclass
class Slice:
    """A 2-D slice of X_N through ``x_base`` along states ``names``."""

    names: tuple[str, str]
    a: np.ndarray  # (na,) grid values of names[0]
    b: np.ndarray  # (nb,)
    feasible: np.ndarray  # (na, nb) bool, grid classification
    polygon: np.ndarray | None = None  # (k, 2) exact slice vertices
    basin: np.ndarray | None = None  # (na, nb) bool, balanced on MuJoCo (NaN where not run)


def grid_axes(design: Design, names: tuple[str, str], poly: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Grid ranges: 20 % beyond the exact polygon, else the state bounds (or +-1)."""
    axes = []
    for k, name in enumerate(names):
        if poly is not None and len(poly):
            lo, hi = poly[:, k].min(), poly[:, k].max()
            pad = 0.2 * (hi - lo)
            axes.append(np.linspace(lo - pad, hi + pad, n))
        else:
            bnd = dict(zip(design.state_names, design.state_bounds)).get(name, 1.0)
            axes.append(np.linspace(-1.2 * bnd, 1.2 * bnd, n))
    return axes[0], axes[1]


def slice_xn(
    design: Design,
    xf: TerminalSet,
    names: tuple[str, str],
    x_base: np.ndarray,
    grid: int = 50,
    exact: bool = True,
    progress=None,
) -> Slice:
    fs = design.feasible_set(xf)
    i, j = STATES.index(names[0]), STATES.index(names[1])
    poly = fs.slice_polygon(x_base, i, j, 64) if exact else None
    a, b = grid_axes(design, names, poly, grid)
    feas = np.zeros((a.size, b.size), bool)
    for ia, va in enumerate(a):
        for ib, vb in enumerate(b):
            x = x_base.copy()
            x[i], x[j] = va, vb
            feas[ia, ib] = fs.feasible_qp(x)
        if progress:
            progress(ia + 1, a.size)
    return Slice(names, a, b, feas, poly)


def grid_disagreements(sl: Slice, margin_frac: float = 0.02) -> int:
    """Grid points whose classification contradicts the polygon, away from its boundary."""
    if sl.polygon is None or not len(sl.polygon):
        return 0
    span = max(np.ptp(sl.polygon[:, 0]), np.ptp(sl.polygon[:, 1]))
    bad = 0
    for ia, va in enumerate(sl.a):
        for ib, vb in enumerate(sl.b):
            p = np.array([va, vb])
            inside = point_in_polygon(sl.polygon, p, margin=margin_frac * span)
            outside = not point_in_polygon(sl.polygon, p, margin=-margin_frac * span)
            if (inside and not sl.feasible[ia, ib]) or (outside and sl.feasible[ia, ib]):
                bad += 1
    return bad


BALANCED_TOL_M = 0.01  # a basin run balanced: status ok and |r|, |s| back below 1 cm at the end


def basin(
    scn,
    names: tuple[str, str],
    a: np.ndarray,
    b: np.ndarray,
    x_base: np.ndarray,
    out_dir: Path,
    scheduler: str | None = None,
    workers: int | None = None,
    progress=None,
) -> np.ndarray:
    """Empirical basin on the MuJoCo plant, through the sweep engine (dask; ``workers=0`` serial):
    the scenario's closed loop from every grid point; True where it balanced. Resumable: the runs
    are kept in ``out_dir``/results.*."""
    from quadpend.apps import sweep

    base = scn.model_dump(mode="json")
    base["x0"] = {n: float(v) for n, v in zip(STATES.names, x_base) if v != 0.0}
    spec = sweep.SweepSpec(
        name="basin", base=base, grid={f"x0.{names[0]}": [float(v) for v in a], f"x0.{names[1]}": [float(v) for v in b]}
    )
    runs = sweep.expand(spec, base)
    results = sweep.Results(out_dir)
    sweep.execute(runs, results, None, scheduler, workers, progress=progress)
    by_id = {r["run_id"]: r for r in results.rows}
    out = np.zeros((a.size, b.size), bool)
    ia = {float(v): k for k, v in enumerate(a)}
    ib = {float(v): k for k, v in enumerate(b)}
    for run_ in runs:
        row = by_id.get(run_.run_id, {})
        ok = (
            row.get("status") == "ok"
            and max(abs(row.get("final_abs_error.r") or 1.0), abs(row.get("final_abs_error.s") or 1.0)) < BALANCED_TOL_M
        )
        out[ia[run_.axes[f"x0.{names[0]}"]], ib[run_.axes[f"x0.{names[1]}"]]] = ok
    return out


def plot_slice(sl: Slice, path: Path, title: str, keep: list | None = None) -> Path:
    """PNG of the slice in the shared figure style: grid classification, exact polygon and the
    MuJoCo basin (paper Fig 1). ``keep`` (a list) receives the figure object."""
    from quadpend.apps.figures import styled_figure
    from quadpend.core.layout import STATE_UNITS

    with styled_figure(path, title, keep=keep) as (_, axes):
        ax = axes[0]
        A, B = np.meshgrid(sl.a, sl.b, indexing="ij")
        ax.scatter(A[sl.feasible], B[sl.feasible], s=10, c="tab:green", label="MPC feasible (grid)")
        ax.scatter(A[~sl.feasible], B[~sl.feasible], s=10, c="tab:red", alpha=0.5, label="infeasible (grid)")
        if sl.basin is not None:
            ax.scatter(
                A[sl.basin],
                B[sl.basin],
                s=40,
                facecolors="none",
                edgecolors="k",
                linewidths=0.8,
                label="balanced on MuJoCo",
            )
        if sl.polygon is not None and len(sl.polygon):
            P = np.vstack([sl.polygon, sl.polygon[:1]])
            ax.plot(P[:, 0], P[:, 1], "b-", lw=2, label="exact slice of X_N (LP)")
        ax.set_xlabel(f"{sl.names[0]} [{STATE_UNITS[sl.names[0]]}]")
        ax.set_ylabel(f"{sl.names[1]} [{STATE_UNITS[sl.names[1]]}]")
        ax.legend(loc="upper right")
    return path


def log_slice(sl: Slice, path: Path, name: str) -> Path:
    """The slice as a Rerun recording (2-D points and the polygon)."""
    import rerun as rr

    rec = rr.RecordingStream("quadpend", recording_id=f"{name}-xn")
    rec.set_log_time_enabled(False)
    from quadpend.core import fsio

    staged = fsio.Staged(path, ".rrd")
    try:
        rec.save(str(staged.tmp))
        A, B = np.meshgrid(sl.a, sl.b, indexing="ij")
        pts = np.c_[A.ravel(), B.ravel()]
        colors = np.where(sl.feasible.ravel()[:, None], [[40, 170, 60]], [[210, 50, 50]])
        rec.log("xn/grid", rr.Points2D(pts, colors=colors, radii=0.003 * max(np.ptp(sl.a), np.ptp(sl.b))), static=True)
        if sl.polygon is not None and len(sl.polygon):
            rec.log(
                "xn/exact",
                rr.LineStrips2D([np.vstack([sl.polygon, sl.polygon[:1]])], colors=[[40, 80, 230]]),
                static=True,
            )
        if sl.basin is not None:
            rec.log(
                "xn/basin",
                rr.Points2D(pts[sl.basin.ravel()], colors=[[0, 0, 0]], radii=0.006 * max(np.ptp(sl.a), np.ptp(sl.b))),
                static=True,
            )
    except BaseException:
        rec.flush()
        rec.disconnect()
        staged.discard()
        raise
    rec.flush()
    rec.disconnect()
    return staged.commit()
