"""``quadpend report``: re-run the paper's studies on the MuJoCo plant, regenerate every figure
(Figs 1-15) as a PNG with its plotted data beside it (``figN.npz``), and write ``report.md`` with one
row per claim of the paper: our measurement and a verdict.

Every figure is computed from runs made by this command; nothing is read from stored numbers.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadpend.apps.figures import mark_end, plot_run, styled_figure
from quadpend.core import fsio
from quadpend.core.interface import DISTURBANCE_ESTIMATE_N
from quadpend.core.layout import INPUTS, STATE_UNITS, STATES
from quadpend.pipeline import Result, simulate


@dataclass
class Report:
    out: Path
    quick: bool
    overrides: dict = field(default_factory=dict)  # {scenario name: {dotted path: value}}
    runs: dict[str, Result] = field(default_factory=dict)
    claims: list[dict] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    tables: list[tuple[str, list[str], list[list[str]]]] = field(default_factory=list)  # (title, header, rows)
    notes: list[tuple[str, str]] = field(default_factory=list)  # (title, markdown) sections after the tables
    keep_figures: bool = False  # keep the matplotlib figures in ``figure_objects`` (for tests)
    figure_objects: dict[int, object] = field(default_factory=dict)

    # ---- running ---------------------------------------------------------------------------
    def run(self, name: str) -> Result:
        """Simulate the shipped ``paper/<name>`` (with this report's overrides) and keep its recording."""
        if name not in self.runs:
            res = simulate(f"paper/{name}", overrides=self.overrides.get(name))
            res.save(self.out / "runs", recording=True, metrics_file=False)
            self.runs[name] = res
        return self.runs[name]

    def claim(self, figure: str, claim: str, result: str, holds: bool | None) -> None:
        self.claims.append(
            {
                "figure": figure,
                "claim": claim,
                "result": result,
                "verdict": "holds" if holds else ("differs" if holds is not None else "n/a"),
            }
        )

    def table(self, title: str, header: list[str], rows: list[list[str]]) -> None:
        """A detail table printed below the claims in report.md."""
        self.tables.append((title, header, rows))

    # ---- figures ---------------------------------------------------------------------------
    def figure(
        self,
        num: int,
        title: str,
        draw: Callable,
        nrows: int = 1,
        ncols: int = 1,
        projection=None,
        mosaic=None,
        mosaic_kw: dict | None = None,
        width_ratios=None,
        sharex: bool = False,
    ) -> dict:
        """``figNN.png`` in the shared style (``draw(axes)`` returns the plotted data) and ``figNN.npz``."""
        path = self.out / f"fig{num:02d}.png"
        kept: list | None = [] if self.keep_figures else None
        with styled_figure(
            path,
            f"Fig {num}: {title}",
            nrows=nrows,
            ncols=ncols,
            projection=projection,
            mosaic=mosaic,
            mosaic_kw=mosaic_kw,
            width_ratios=width_ratios,
            sharex=sharex,
            keep=kept,
        ) as (_, axes):
            data = draw(axes) or {}
        if kept:
            self.figure_objects[num] = kept[0]
        fsio.save_npz(self.out / f"fig{num:02d}.npz", **{k: np.asarray(v) for k, v in data.items()})
        self.figures.append(path.name)
        return data


def _series(ax, runs: list[tuple[str, Result]], state: str, every: int = 1):
    data = {}
    for label, r in runs:
        y = r.trajectory.state(state)
        plot_run(ax, r.trajectory.t_s[::every], y[::every], r, label)
        data[f"{label}:{state}"] = y
    ax.set_ylabel(f"{state} [{STATE_UNITS[state]}]")
    return data


def _inputs(axes, runs: list[tuple[str, Result]], names=INPUTS.names) -> dict:
    """One panel per rotor input (applied thrust deviation, zero-order hold), every run in each."""
    data = {}
    for ax, u in zip(axes, names):
        for label, r in runs:
            y = r.trajectory.command(u, applied=True)
            plot_run(ax, r.trajectory.tc_s, y, r, label, step=True, lw=1)
            data[f"{label}:{u}"] = y
        ax.set_ylabel(f"{u} [N]")
    return data


def _xyb(rep: Report, runs, axes, states=("r", "x", "beta"), legend: bool = True):
    data = {}
    for ax, s in zip(axes, states):
        data.update(_series(ax, runs, s))
    axes[-1].set_xlabel("t [s]")
    if legend:
        axes[0].legend(ncol=2)
    return data


def _focus(ax, t: np.ndarray, y: np.ndarray, t_from_s: float, unit: str) -> None:
    """Scale ``ax`` to the series after ``t_from_s`` when the start is much larger, and say so: the
    initial transient would otherwise hide the error the claim is about."""
    late = t >= t_from_s
    if not late.any() or not np.isfinite(y[late]).any():
        return
    lo, hi = np.nanmin(y[late]), np.nanmax(y[late])
    peak = y[np.nanargmax(np.abs(y))]
    span = max(hi - lo, 1e-12)
    if abs(peak) < 3 * max(abs(lo), abs(hi)):
        return
    ax.set_ylim(lo - 0.3 * span, hi + 0.3 * span)
    ax.text(
        0.99,
        0.95,
        f"from {t_from_s:g} s; start off scale (peak {peak:.0f} {unit})",
        transform=ax.transAxes,
        ha="right",
        va="top",
        fontsize="small",
    )


def _outcomes(label: str, runs: dict[int, Result]) -> str:
    """``{3: ok, 5: fell}`` as a sentence: ``N = 10, 20 balance; N = 3, 5 fall (at 0.8 s, 1.5 s)``."""
    ok = [k for k, r in runs.items() if r.status == "ok"]
    bad = {k: r for k, r in runs.items() if r.status != "ok"}
    parts = []
    if ok:
        parts.append(f"{label} = {', '.join(map(str, ok))} " + ("balances" if len(ok) == 1 else "balance"))
    by_status: dict[str, list[int]] = {}
    for k, r in bad.items():
        by_status.setdefault(r.status, []).append(k)
    for status, ks in by_status.items():
        when = ", ".join(f"{bad[k].trajectory.duration_s:.1f} s" for k in ks)
        parts.append(f"{label} = {', '.join(map(str, ks))} {status} (at {when})")
    return "; ".join(parts)


def _seconds(v) -> str:
    return "never" if v is None else f"{v:.2f} s"


def build_report(
    out: str | Path,
    quick: bool = False,
    overrides: dict | None = None,
    progress=print,
    keep_figures: bool = False,
    sections: list[str] | None = None,
) -> Report:
    """Run everything and write the figures and ``report.md`` into ``out``.

    ``keep_figures``: keep the matplotlib figure objects in ``Report.figure_objects`` (by figure
    number); ``sections``: only these of :data:`SECTIONS` (default all), e.g. ``["horizons"]``.
    """
    names = list(SECTIONS) if sections is None else list(sections)
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        raise ValueError(f"unknown report section(s) {', '.join(unknown)}; available: {', '.join(SECTIONS)}")
    out = fsio.out_folder(out)
    rep = Report(out, quick, overrides or {}, keep_figures=keep_figures)
    say = progress or (lambda *a: None)
    for name in names:
        SECTIONS[name](rep, say)
    write_markdown(rep)
    return rep


def _figs_stability(rep: Report, say) -> None:
    """Fig 1, 2: stability analysis."""
    out = rep.out
    quick = rep.quick
    say("X_f and X_N ...")
    from quadpend.apps import analysis

    r4 = rep.run("fig4_mpc_outside_xf")
    design = analysis.Design.from_context(r4.scenario.controller, r4.setup.context)
    xf = design.terminal_set()
    checks = design.checks(xf, np.random.default_rng(0), n=200 if quick else 1000)
    grid = 10 if quick else 30
    sl = analysis.slice_xn(design, xf, ("r", "rdot"), np.zeros(16), grid=grid, exact=True)
    sl.basin = analysis.basin(
        r4.scenario, ("r", "rdot"), sl.a, sl.b, np.zeros(16), out / "basin", workers=0 if quick else None
    )
    kept: list | None = [] if rep.keep_figures else None
    analysis.plot_slice(sl, out / "fig01.png", "Fig 1: X_N slice (r, rdot), exact polygon and MuJoCo basin", keep=kept)
    if kept:
        rep.figure_objects[1] = kept[0]
    fsio.save_npz(out / "fig01.npz", a=sl.a, b=sl.b, feasible=sl.feasible, polygon=sl.polygon, basin=sl.basin)
    rep.figures.append("fig01.png")
    assert sl.polygon is not None  # slice_xn(..., exact=True) computes it
    rep.claim(
        "Fig 1",
        "X_N: initial states steered into X_f in N = 20 steps (grid)",
        f"exact slice: {len(sl.polygon)} vertices; grid {sl.feasible.mean():.0%} feasible, "
        f"{analysis.grid_disagreements(sl)} disagreements; the MuJoCo basin is larger ({sl.basin.mean():.0%} of the grid)",
        True,
    )
    # the paper's 320 comes from its code, which bounds all 16 states by |x_i| <= 5 (and |u| <= 0.1 N)
    code = design.with_state_box(analysis.PAPER_CODE_STATE_BOUND)
    xf_code = code.terminal_set()
    for case, d_, set_ in (("the paper's stated constraints", design, xf), ("the paper's code", code, xf_code)):
        rep.claim(
            "§III-B",
            f"X_f has 320 inequalities (with {case}: {d_.constraint_text()})",
            f"{set_.n_before} at k* = {set_.k_star}, {set_.n_after} after redundancy removal",
            set_.n_before == 320,
        )

    def fig2(axes):
        ax = axes[0]
        pts = np.array(list(analysis.sample_set(xf, np.random.default_rng(2), 0, 1)))  # a facet point
        x = pts[0]
        dV, ell = [], []
        for _ in range(30):
            u = -design.K @ x
            xn = design.A_K @ x
            dV.append(xn @ design.P @ xn - x @ design.P @ x)
            ell.append(x @ design.Q @ x + u @ design.R @ u)
            x = xn
        k = np.arange(30)
        ax.plot(k, dV, "o-", label="V_f(f(x, Kx)) - V_f(x)")
        ax.plot(k, -np.array(ell), "x--", label="-l(x, Kx)")
        ax.set_xlabel("step k")
        ax.legend()
        return {"dV": dV, "minus_ell": -np.array(ell)}

    rep.figure(2, "Lyapunov decrease from a point on a facet of X_f", fig2)
    holds = analysis.check_verdicts(checks)
    rep.claim(
        "Fig 2",
        "V_f(f(x,u)) - V_f(x) <= -l(x,u) in X_f",
        f"worst violation over {checks['n_points']} points of X_f: of the decrease {checks['lyapunov_relative']:.1e} "
        f"(relative to l(x, Kx)), of invariance {checks['invariance']:.1e} (a property holds when its worst "
        f"violation is <= 0, or round-off up to {analysis.CHECK_TOL:.0e})",
        holds["lyapunov"] and holds["invariance"],
    )


def _fig_horizons(rep: Report, say) -> None:
    """Fig 3: horizons."""
    say("Fig 3 ...")
    Ns = (3, 5, 10, 20)
    dare = [(f"N={n}", rep.run(f"fig3_horizon_n{n}")) for n in Ns]
    weak = [(f"N={n}, P=I", rep.run(f"fig3_horizon_pI_n{n}")) for n in Ns]
    rep.figure(
        3,
        "horizons N: DARE terminal cost (left), P = I (right)",
        lambda ax: {**_xyb(rep, dare, ax[0::2]), **_xyb(rep, weak, ax[1::2])},
        nrows=3,
        ncols=2,
    )
    st = {n: r for n, (_, r) in zip(Ns, dare)}
    stw = {n: r for n, (_, r) in zip(Ns, weak)}
    rep.claim(
        "Fig 3",
        "N = 3, 5 unstable; N = 10, 20 stable",
        f"with the DARE P (the paper's setting): {_outcomes('N', st)}; with P = I: {_outcomes('N', stw)}",
        st[3].status != "ok" and st[5].status != "ok" and st[10].status == "ok" and st[20].status == "ok",
    )

    def outcome(r: Result) -> str:
        return "balances" if r.status == "ok" else f"{r.status} at {r.trajectory.duration_s:.1f} s"

    rep.table(
        "Fig 3: outcome by horizon",
        ["horizon N", "DARE terminal cost P (the paper's)", "P = I"],
        [[str(n), outcome(st[n]), outcome(stw[n])] for n in Ns],
    )


def _figs_outside_xf(rep: Report, say) -> None:
    """Fig 4-6."""
    r4 = rep.run("fig4_mpc_outside_xf")
    say("Figs 4-6 ...")
    l_same = rep.run("fig4_lqr_same_weights_outside_xf")
    l_tuned = rep.run("fig4_lqr_tuned_outside_xf")
    f4 = [("MPC", r4), ("sat. LQR, same weights", l_same), ("sat. LQR, R = 1 I", l_tuned)]

    # left: r, x, beta; right: the four rotor inputs (a 12-row grid: 4 rows per state, 3 per input)
    left, right = ("r", "x", "beta"), INPUTS.names
    mosaic = [[left[i // 4], right[i // 3]] for i in range(12)]

    def fig4(axes):
        d = _xyb(rep, f4, [axes[s] for s in left], legend=False)
        d.update(_inputs([axes[u] for u in right], f4))
        axes[right[0]].legend(loc="upper right")  # the inputs are quiet after 3 s: room for the legend
        axes[right[-1]].set_xlabel("t [s]")
        return d

    rep.figure(
        4,
        "MPC vs constrained LQR from outside X_f: states (left), rotor inputs (right)",
        fig4,
        mosaic=mosaic,
        sharex=True,
    )
    m_mpc, m_t = r4.metrics, l_tuned.metrics
    m_s = l_same.metrics

    def _settle(m):
        return m["settling_time_s"].get("x") if m["status"] == "ok" else None

    better = m_mpc["status"] == "ok" and (
        m_s["status"] != "ok"
        or (
            (_settle(m_s) or np.inf) > (_settle(m_mpc) or np.inf)
            and m_s["peak_pendulum_angle_deg"] > m_mpc["peak_pendulum_angle_deg"]
        )
    )
    rep.claim(
        "Fig 4",
        "MPC vastly better than constrained LQR outside X_f",
        f"same weights: LQR {m_s['status']} (x settles in {_seconds(_settle(m_s))}, peak {m_s['peak_pendulum_angle_deg']:.2f} deg), "
        f"MPC {m_mpc['status']} ({_seconds(_settle(m_mpc))}, {m_mpc['peak_pendulum_angle_deg']:.2f} deg); tuned LQR settles x in "
        f"{m_t['settling_time_s']['x']:.2f} s; better from this start, not vastly (see README)",
        better,
    )
    i5m, i5l = rep.run("fig5_mpc_inside_xf"), rep.run("fig5_lqr_inside_xf")
    rep.figure(
        5,
        "MPC vs constrained LQR from inside X_f",
        lambda ax: _xyb(rep, [("MPC", i5m), ("sat. LQR", i5l)], ax),
        nrows=3,
    )
    du = float(np.abs(i5m.trajectory.u_applied_N - i5l.trajectory.u_applied_N).max())
    rep.claim("Fig 5", "inside X_f, MPC = LQR", f"max input difference {du:.1e} N", du <= 1e-9)
    rep.figure(
        6,
        "convergence of r, rdot, x, xdot, beta (MPC from outside X_f)",
        lambda ax: _xyb(rep, [("MPC", r4)], ax, ("r", "rdot", "x", "xdot", "beta")),
        nrows=5,
    )


def _figs_weights(rep: Report, say) -> None:
    """Figs 7-10: weights."""
    say("Figs 7-10 ...")
    studies = {
        7: ("q", [0.01, 0.1, 1, 10, 100], "fig7_q"),
        8: ("p", [0.1, 1, 10, 100, 1000], "fig8_p"),
        9: ("r", [0.001, 0.01, 0.1, 1, 10], "fig9_r"),
    }
    res = {}
    for num, (sym, vals, prefix) in studies.items():
        runs = [(f"{sym}={v:g}", rep.run(f"{prefix}{v:g}")) for v in vals]
        res[num] = runs
        rep.figure(
            num, f"{ {7: 'Q', 8: 'P', 9: 'R'}[num] } = {sym} I", lambda ax, runs=runs: _xyb(rep, runs, ax), nrows=3
        )

    def fig10(axes):
        d = _inputs(axes, res[9], names=("u1",))
        axes[0].set_xlabel("t [s]")
        axes[0].legend()
        return d

    rep.figure(10, "rotor 1 input for R = r I (Q = P = I)", fig10)
    over = [r.metrics["overshoot_pct"]["y"] for _, r in res[7]]  # x does not overshoot (yaw-frame errors)
    rep.claim(
        "Fig 7",
        "small Q: longer settling, more overshoot; saturates near Q = 0.1 I",
        "y overshoot " + ", ".join(f"{o:.1f} %" for o in over) + " for q = 0.01 ... 100",
        all(a > b for a, b in itertools.pairwise(over)),
    )
    sp = [r.metrics["settling_time_s"]["x"] for _, r in res[8]]
    rep.claim(
        "Fig 8",
        "terminal weight P = p I changes the response",
        "x settles in " + ", ".join(f"{s:.2f} s" for s in sp) + " for p = 0.1 ... 1000",
        sp[0] > sp[-1],
    )
    tv = [r.metrics["input_total_variation_N"] for _, r in res[9]]
    rep.claim(
        "Figs 9-10",
        "small R: jumpy inputs; large R: smooth",
        "input total variation " + ", ".join(f"{v:.2f} N" for v in tv) + " for r = 0.001 ... 10",
        all(a > b for a, b in itertools.pairwise(tv)),
    )


def _figs_output_mpc(rep: Report, say) -> None:
    """Figs 11-13: output MPC."""
    say("Figs 11-13 ...")
    o = rep.run("fig11_output_mpc")
    o0 = rep.run("fig11_output_mpc_no_disturbance_model")

    def fig11(axes):
        d = {}
        for ax, s in zip(axes, ("x", "y")):
            for label, r in (("with wind model", o), ("no disturbance model", o0)):
                plot_run(ax, r.trajectory.t_s, r.trajectory.state(s), r, label)
                d[f"{label}:{s}"] = r.trajectory.state(s)
            ax.step(
                o.trajectory.tc_s,
                o.trajectory.x_ref[:, STATES.index(s)],
                "k--",
                where="post",
                lw=0.8,
                label="reference",
            )
            for a, b in ((1, 2), (10, 15)):
                ax.axvspan(a, b, color="0.9")
            ax.set_ylabel(f"{s} [m]")
        axes[0].legend()
        axes[-1].set_xlabel("t [s]")
        return d

    rep.figure(11, "output MPC: wind in the grey windows, x step at 5 s", fig11, nrows=2)

    def fig12(axes):
        d = o.trajectory.info[DISTURBANCE_ESTIMATE_N]
        tc = o.trajectory.tc_s
        kk = np.minimum(
            (tc / (o.trajectory.t_s[1] - o.trajectory.t_s[0]) + 1e-9).astype(int), o.trajectory.t_s.size - 1
        )
        for j, (ax, s) in enumerate(zip(axes, ("x", "y"))):
            plot_run(ax, tc, d[:, j], o, "estimate d_hat")
            ax.plot(tc, o.trajectory.force_W[kk, j], "k--", label="true force")
            ax.set_ylabel(f"F{s} [N]")
        axes[0].legend()
        axes[-1].set_xlabel("t [s]")
        return {"d_hat": d, "force": o.trajectory.force_W[kk, :2]}

    rep.figure(12, "disturbance estimate", fig12, nrows=2)

    def fig13(axes):
        xt = o.trajectory.info["x_target"]
        d = {}
        for ax, s in zip(axes, ("x", "beta", "gamma")):
            plot_run(ax, o.trajectory.tc_s, xt[:, STATES.index(s)], o, f"target {s}")
            ax.set_ylabel(f"{s} [{STATE_UNITS[s]}]")
            d[s] = xt[:, STATES.index(s)]
        axes[-1].set_xlabel("t [s]")
        return d

    rep.figure(13, "OTS targets x_ref", fig13, nrows=3)
    w = o.metrics["wind_windows"]
    on = rep.run("fig11_output_mpc_realistic_noise")
    wn = on.metrics["wind_windows"]
    step_settle = o.metrics["steps"][0]["settling_time_s"]["x"]
    rep.claim(
        "Fig 11",
        "output MPC rejects the wind and tracks the x step",
        f"1 s gust: peak {1e2 * w[0]['peak_error_m']:.1f} cm, back below 1 cm after {w[0]['recovery_time_s']:.2f} s; "
        f"5 s wind: after {w[1]['recovery_time_s']:.2f} s, ends at {1e3 * w[1]['end_error_m']:.1f} mm; "
        f"step ends within {1e3 * o.metrics['final_abs_error']['x']:.2f} mm; without the wind model "
        f"{o0.metrics['wind_windows'][1]['end_error_m']:.2f} m remain. With 10x the sensor noise (0.2 mm) the "
        f"robust tuning leaves {1e2 * wn[0]['end_error_m']:.1f} cm when the 1 s gust stops",
        all(x["recovery_time_s"] is not None and x["end_error_m"] < 0.01 for x in w)
        and o.metrics["final_abs_error"]["x"] < 0.01,
    )
    rep.claim(
        "Fig 12",
        "disturbance estimate settles in ~0.2 s vs ~3 s for the loop",
        f"d_hat within 10 % after {w[1]['d_hat_reach_s']:.1f} s vs {w[1]['recovery_time_s']:.2f} s for the position "
        f"to return below 1 cm and {step_settle:.1f} s for the x step to settle",
        w[1]["d_hat_reach_s"] <= 0.3 + 1e-9 and step_settle / w[1]["d_hat_reach_s"] >= 5,
    )
    rep.claim(
        "§II-B",
        "the paper's sensors make the augmented system observable (rank 18)",
        "rank 16 with the physical wind-force model: attitude beta, gamma must be measured",
        False,
    )


def _figs_circle(rep: Report, say) -> None:
    """Figs 14-15: adaptive circle."""
    say("Figs 14-15 ...")
    a = rep.run("fig14_adaptive_circle")
    fx = rep.run("fig14_nonadaptive_circle")

    # left: the 3-D paths (metres: the error is invisible at this scale); right: the errors, in mm
    errors = (
        ("radial_error_m", "radial error [mm]"),
        ("altitude_error_m", "height error [mm]"),
        ("pendulum_offset_error_m", "pendulum - p0 [mm]"),
    )
    mosaic = [["scene", key] for key, _ in errors]

    def fig14(axes):
        ax = axes["scene"]
        ref = a.trajectory.x_ref[:, STATES.indices(["x", "y", "z"])]
        pos = a.trajectory.qpos[:, :3]
        L = a.setup.params.pendulum_length_m
        X = a.trajectory.x_true
        r, s_ = X[:, STATES.index("r")], X[:, STATES.index("s")]  # s is along -y
        tip = pos + 2 * np.column_stack([r, -s_, np.sqrt(np.maximum(L**2 - r**2 - s_**2, 0))])
        ax.plot(*ref.T, "b-", lw=1, label="desired")
        ax.plot(*pos.T, color="0.3", lw=0.8, label="vehicle")
        ax.plot(*tip.T, color="m", lw=0.8, label="pendulum tip")
        mark_end(ax, a, *pos.T)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.set_box_aspect(None, zoom=0.85)  # keeps the z label inside the panel
        from matplotlib.ticker import MaxNLocator

        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):  # 5 ticks a side: the labels no longer overlap
            axis.set_major_locator(MaxNLocator(5))
        ax.tick_params(labelsize=8)
        ax.legend(loc="upper left")
        info = a.trajectory.info
        err = {
            "radial_error_m": info["radial_error_m"],
            "altitude_error_m": info["altitude_error_m"],
            "pendulum_offset_error_m": info["p_actual_m"] - info["p_nominal_m"],
        }
        for key, ylabel in errors:
            plot_run(axes[key], a.trajectory.tc_s, 1e3 * err[key], a)
            _focus(axes[key], a.trajectory.tc_s, 1e3 * err[key], 5.0, "mm")
            axes[key].set_ylabel(ylabel)
        axes[errors[-1][0]].set_xlabel("t [s]")
        return {"reference": ref, "vehicle": pos, "tip": tip, "t_ctrl_s": a.trajectory.tc_s, **err}

    rep.figure(
        14,
        "adaptive MPC on the circle, Omega 0.5 -> 1.2 rad/s",
        fig14,
        mosaic=mosaic,
        mosaic_kw={"scene": {"projection": "3d"}},
        width_ratios=(1.4, 1.0),
    )

    def fig15(axes):
        e = a.trajectory.info["euler_C"]
        for ax, (k, s) in zip(axes, enumerate(("yaw", "pitch", "roll"))):
            plot_run(ax, a.trajectory.tc_s, e[:, k], a)
            ax.set_ylabel(f"{s} in C [rad]")
        axes[-1].set_xlabel("t [s]")
        return {"euler_C": e}

    rep.figure(15, "Euler angles in the rotating frame C", fig15, nrows=3)
    late = a.trajectory.tc_s >= 10
    rad = float(np.sqrt(np.mean(a.trajectory.info["radial_error_m"][late] ** 2)))
    perr = float(np.abs(a.trajectory.info["p_actual_m"] - a.trajectory.info["p_nominal_m"])[late].max())
    rep.claim(
        "Fig 14",
        "adaptive MPC follows the circle as Omega increases; the pendulum moves inwards",
        f"{a.metrics['status']}; radial RMS {1e3 * rad:.1f} mm after 10 s, pendulum within {1e3 * perr:.1f} mm of p0(R, Omega); "
        f"fixed linearisation: {fx.metrics['status']} (radial RMS {fx.metrics['controller']['radial_error_m']['rms']:.2f} m)",
        a.metrics["status"] == "ok" and rad < 0.02,
    )
    pitch = a.trajectory.info["euler_C"][:, a.trajectory.diagnostics["euler_C"].names.index("pitch_C")]
    at6 = pitch[np.searchsorted(a.trajectory.tc_s, 6.0 - 1e-9)]  # at t = 6 s, whatever the control rate
    rep.claim(
        "Fig 15",
        "relative pitch decreases as Omega increases",
        f"{at6:.3f} rad at 6 s -> {pitch[-1]:.3f} rad at 40 s",
        pitch[-1] < at6,
    )


def _robustness(rep: Report, say) -> None:
    """The shipped robustness scorecard (``robustness/paper_controllers.yaml``, 20 seeds per cell: the
    README's table) under ``<out>/robustness/`` -- resumable, so a report into the same folder reuses
    the runs. Skipped by ``--quick``."""
    import contextlib
    import io
    import shutil

    from quadpend.apps import robustness
    from quadpend.apps.sweep import Results

    if rep.quick:
        rep.notes.append(("Robustness scorecard", "Skipped by `--quick`; run `quadpend robustness paper_controllers`."))
        return
    say("robustness: paper_controllers (1360 runs the first time; resumable)")
    folder = rep.out / "robustness"
    with contextlib.redirect_stdout(io.StringIO()):  # its table goes into report.md, not the terminal
        robustness.main("paper_controllers", str(folder), quiet=True)
    plan = robustness.load_spec(robustness.resolve_spec("paper_controllers"))
    card = robustness.scorecard(plan, Results(folder / plan.spec.name).rows)
    shutil.copyfile(folder / plan.spec.name / "scorecard.png", rep.out / "robustness.png")
    rep.figures.append("robustness.png")
    rep.notes.append(
        (
            f"Robustness scorecard: success rate, % [95 % Wilson interval], {len(plan.seeds)} seeds per "
            "cell (`quadpend robustness paper_controllers`; details in robustness/)",
            robustness.success_matrix_markdown(plan, card),
        )
    )


#: the leaderboard's targets: every shipped controller (and any registered later that the suite designs)
LEADERBOARD = ("lqr", "saturated_lqr", "mpc", "output_mpc", "adaptive_mpc")


def leaderboard_targets() -> list[str]:
    """:data:`LEADERBOARD`, plus every other registered controller the v1 suite has a design for
    (a controller added later, e.g. one needing an optional extra, joins when it is installed)."""
    from quadpend.apps.bench.suite import load_suite, resolve_suite
    from quadpend.controllers import registry

    designs = load_suite(resolve_suite("v1"), quick=True).suite.designs
    extra = [n for n in designs if n not in LEADERBOARD and n in registry.available()]
    return [*LEADERBOARD, *extra]


def leaderboard_rows(doc: dict) -> dict:
    """The leaderboard table (``{"columns", "rows"}``, docgen's table shape) of a bench scorecard:
    per target, tasks met, each task's success rate in % (– where not supported) and the compute
    ratio to the LQR."""
    tasks = [t["name"] for t in doc["tasks"]]
    res = {(r["target"], r["task"]): r for r in doc["results"]}
    comp = doc.get("timing", {}).get("compute", {}).get("targets", {})
    rows = []
    for h in doc["headline"]:
        c = comp.get(h["target"], {})
        row: list = [h["target"], f"{h['tasks_met']} of {h['tasks']}"]
        for t in tasks:
            r = res[(h["target"], t)]
            row.append("–" if not r["supported"] else f"{100 * r['success_rate']:.0f}{' ✓' if r['met'] else ''}")
        row.append("–" if c.get("ratio_median") is None else f"{c['ratio_median']:.2g}×")
        rows.append(row)
    return {
        "columns": ["target", "tasks met", *[f"{t} [%]" for t in tasks], "step time (× LQR)"],
        "rows": rows,
        "suite": doc["suite"],
        "quadpend": doc["quadpend"],
        "wall_s": doc.get("timing", {}).get("wall_s"),
    }


def write_leaderboard(out: Path, targets: list[str], quick: bool = False) -> dict:
    """Score ``targets`` on suite v1 under ``out/bench/`` (resumable) and write
    ``out/leaderboard.{md,html,png}`` (the scorecard) and ``out/leaderboard.json`` (the table the docs
    show, :func:`leaderboard_rows`); returns the table."""
    import contextlib
    import io

    from quadpend.apps.bench import command

    folder = out / "bench"
    with contextlib.redirect_stdout(io.StringIO()):
        command.main(targets, "v1", str(folder), quick=quick, quiet=True)
    stem = "scorecard_quick" if quick else "scorecard"
    doc = json.loads((folder / "v1" / f"{stem}.json").read_text())
    for ext in ("md", "html", "png"):
        fsio.write_bytes(out / f"leaderboard.{ext}", (folder / "v1" / f"{stem}.{ext}").read_bytes())
    table = leaderboard_rows(doc)
    fsio.write_text(out / "leaderboard.json", json.dumps(table, indent=1) + "\n")
    return table


def _bench(rep: Report, say) -> None:
    """The leaderboard (:func:`write_leaderboard`) of :func:`leaderboard_targets`. Skipped by
    ``--quick``, as the robustness scorecard."""
    if rep.quick:
        rep.notes.append(("Bench leaderboard", "Skipped by `--quick`; run `quadpend bench lqr mpc ... --quick`."))
        return
    targets = leaderboard_targets()
    say(f"bench: v1 leaderboard of {', '.join(targets)} (resumable)")
    table = write_leaderboard(rep.out, targets)
    rep.figures.append("leaderboard.png")
    head = "| " + " | ".join(table["columns"]) + " |\n|" + "---|" * len(table["columns"])
    body = "\n".join("| " + " | ".join(str(v) for v in r) + " |" for r in table["rows"])
    rep.notes.append(
        (
            "Bench leaderboard: suite v1, success rate per task in % (✓: met), compute as the step "
            "time's median over the LQR's (`quadpend bench`; leaderboard.html)",
            head + "\n" + body,
        )
    )


def _viewer_screenshot(rep: Report, say) -> None:
    """The real Rerun viewer on the Fig 14 recording, headless (``scripts/screenshot.py``; needs the
    system package ``mesa-vulkan-drivers``): ``rerun_viewer_fig14.png``, or a note why not."""
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "scripts" / "screenshot.py"  # a repository checkout only
    rrd = rep.out / "runs" / "fig14_adaptive_circle.rrd"
    if rep.quick or not rrd.exists() or not script.exists():
        why = "--quick" if rep.quick else ("no Fig 14 recording" if not rrd.exists() else "scripts/ not installed")
        rep.notes.append(("Viewer screenshot", f"Skipped ({why})."))
        return
    say("viewer screenshot: fig14_adaptive_circle.rrd")
    png = rep.out / "rerun_viewer_fig14.png"
    p = subprocess.run([sys.executable, str(script), str(rrd), str(png)], capture_output=True, text=True, timeout=600)
    if p.returncode in (0, 4) and png.exists():
        rep.figures.append(png.name)
    else:  # 3: this machine's viewer cannot render (see the README: mesa-vulkan-drivers)
        rep.notes.append(("Viewer screenshot", f"Skipped: {' '.join(p.stderr.split())[:300] or p.returncode}"))


SECTIONS = {
    "stability": _figs_stability,
    "horizons": _fig_horizons,
    "outside_xf": _figs_outside_xf,
    "weights": _figs_weights,
    "output_mpc": _figs_output_mpc,
    "circle": _figs_circle,
    "robustness": _robustness,
    "bench": _bench,
    "viewer": _viewer_screenshot,
}


DIFFERENCES = [
    (
        "sign of s",
        "s is the pendulum offset along -y (L times its tilt about +x), which makes the paper's model consistent with physical y and roll",
    ),
    (
        "wind model",
        "a force on the vehicle (+F/M on x'', -F/M on r''), not an offset on position; it needs the attitude measured",
    ),
    ("yaw coefficient", "the paper's yaw row implies kappa = 1 m; the physical preset uses 0.0169 N m/N"),
    ("exact p0", "the circle's pendulum offset is the exact root, not one fixed-point step"),
    (
        "Euler-rate matrix and rotor pairs",
        "eq. (2) and (4) are misprinted; we use the body-rate relation and the consistent rotor pairs",
    ),
]


def _row(cells: list[str]) -> str:
    """One markdown table row; a ``|`` inside a cell (``|x_i| <= 5``) is escaped."""
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


def write_markdown(rep: Report) -> Path:
    lines = [
        "# quadpend report: the paper's claims on the MuJoCo plant",
        "",
        f"Generated by `quadpend report{' --quick' if rep.quick else ''}`. Every number below comes from runs made by this command "
        f"(recordings in `runs/`, figure data in `figNN.npz`).",
        "",
        "| figure | paper claim | our result on MuJoCo | verdict |",
        "|---|---|---|---|",
    ]
    for c in rep.claims:
        lines.append(_row([c["figure"], c["claim"], c["result"], c["verdict"]]))
    for title, header, rows in rep.tables:
        lines += ["", f"## {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += [_row(row) for row in rows]
    for title, text in rep.notes:
        lines += ["", f"## {title}", "", text]
    lines += ["", "## Where we deliberately differ from the paper", ""]
    lines += [f"- **{k}**: {v}." for k, v in DIFFERENCES]
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in rep.figures]
    p = rep.out / "report.md"
    fsio.write_text(p, "\n".join(lines) + "\n")
    fsio.write_text(rep.out / "claims.json", json.dumps(rep.claims, indent=2))
    return p
