"""Adaptive MPC cost (issue: the Fig 14 episode at >= 100x real time without ``precompute``).

1. One new (R, Omega) design by the fast path against the original construction
   (``AdaptiveCircleMPC.reference_design``), interleaved blocks on the same grid points.
2. The Fig 14 episode as a user runs it, ``quadpend.simulate`` (load, build, run, score: a fresh
   setup and design cache every repeat, no ``precompute``), with the default ``design_grid:
   interpolate`` and with the former default ``nearest``, against the floor, the run alone with
   every design built beforehand (the former default's, and the interpolation's), all interleaved in
   the same loop: medians of ``--repeats``, real-time factors and ratios to the floor. Then where the
   floor's time goes (controller step vs runner + physics, from the runner's own ``compute_s``).
3. The interpolation error bound: the command difference against exact per-step designs
   (``design_grid: exact``) *on the same states* (:class:`~quadpend.controllers.design.grid.CommandComparison`:
   the exact controller flies, the others are stepped on its measurements), max and rms over whole
   episodes, for node spacings 0.2 .. 0.025 rad/s and the former default, on Fig 14, the physical rig
   (50 Hz, latency, motor lag, Omega to 4.17 rad/s), R = 0.5 m at 50 Hz and an R ramp; the ratio per
   halving (second order: ~4). And the closed-loop effect on Fig 14: commands and checked metrics of
   whole episodes, interpolate / nearest against exact.

    python benchmarks/bench_adaptive.py [--repeats 5] [--skip-reference] [--skip-error]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import quadpend
from quadpend.controllers.adaptive_mpc import AdaptiveMPCConfig
from quadpend.controllers.design.grid import CommandComparison
from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build, run
from quadpend.sim.scenario import load_scenario, scenario_from_dict

FIG14 = "paper/fig14_adaptive_circle"
DEFAULT = AdaptiveMPCConfig()  # what a scenario without the new fields gets: what section 2 measures
SPACINGS = (0.2, 0.1, 0.05, 0.025)  # rad/s, halvings


def shipped(name: str) -> dict:
    return load_scenario(scenarios_dir() / f"{name}.yaml").model_dump(mode="json")


def _circle(preset, dt, R, Om, dur, **ctrl) -> dict:
    return {
        "model": {"preset": preset},
        "timing": {"duration_s": dur, "ctrl_dt_s": dt},
        "x0": {"r": 0.02},
        "references": {"circle": {"radius_m": R, "omega_radps": Om, "altitude_m": 1.0, "start_on_circle": True}},
        "controller": {"type": "adaptive_mpc", **ctrl},
    }


#: the circles of the error table: (name, scenario data, spacing varied: "omega" or "R")
ERROR_CASES = (
    ("fig14 (paper, 10 Hz, R 2 m, Omega 0.5-1.2)", lambda: shipped(FIG14), "omega"),
    ("circle_physical_rig (50 Hz, latency, lag, Omega 1-4.17)", lambda: shipped("circle_physical_rig"), "omega"),
    (
        "physical, 50 Hz, R 0.5 m, Omega 2-3.5",
        lambda: _circle("physical", 0.02, 0.5, {"ramp": {"start": 2.0, "end": 3.5, "t0_s": 1.0, "t1_s": 9.0}}, 10.0),
        "omega",
    ),
    (
        "paper, 10 Hz, R ramp 1-2 m, Omega 1",
        lambda: _circle(
            "paper", 0.1, {"ramp": {"start": 1.0, "end": 2.0, "t0_s": 2.0, "t1_s": 18.0}}, 1.0, 20.0, terminal_cost=20.0
        ),
        "R",
    ),
)
R_SPACINGS = (0.5, 0.25, 0.125, 0.0625)  # m (the R-ramp case)


def with_controller(d: dict, **ctrl) -> dict:
    d = {**d, "controller": {**d["controller"], **ctrl}, "recording": {**d.get("recording", {}), "enabled": False}}
    d.pop("expect", None)
    return d


def fig14_setup(variant: str):
    """A fresh Setup of Fig 14: ``default`` (the shipped scenario as is), ``nearest`` (the former
    default), ``floor`` / ``floor_nearest`` (every design built beforehand: ``precompute``)."""
    d = shipped(FIG14)
    ctrl = {
        "default": {},
        "nearest": {"design_grid": "nearest"},
        "floor": {"precompute": True},
        "floor_nearest": {"precompute": True, "design_grid": "nearest"},
    }[variant]
    d["controller"].update(ctrl)
    return build(scenario_from_dict(d))


# ---- 1. one design ----------------------------------------------------------------------------------
def design_costs(n_points: int = 30, rounds: int = 2) -> tuple[list[float], list[float]]:
    """(fast, reference) wall times (s) of one new design at ``n_points`` quantum-grid points of the
    Fig 14 schedule: blocks of fast designs and of original constructions, alternating ``rounds``
    times (not point by point: scipy's threaded LAPACK in the original construction leaves OpenBLAS
    threads spinning into whatever runs next)."""
    c = fig14_setup("nearest").controller
    keys = sorted({c._key(2.0, float(Om)) for Om in np.linspace(0.5, 1.2, n_points)})
    fast, ref = [], []
    for _ in range(rounds):
        for key in keys:
            c.cache.pop(key, None)
            c._nominals.pop(key, None)
            t = time.perf_counter()
            c.design(*c._point(key))
            fast.append(time.perf_counter() - t)
        for key in keys:
            t = time.perf_counter()
            c.reference_design(*c._point(key))
            ref.append(time.perf_counter() - t)
    return fast, ref


def _ms(v) -> str:
    return f"median {statistics.median(v) * 1e3:.2f} ms (min {min(v) * 1e3:.2f}, p95 {np.percentile(v, 95) * 1e3:.2f})"


# ---- 2. the episode ----------------------------------------------------------------------------------
def fig14_speed(repeats: int) -> dict:
    """Interleaved medians (s) of simulate (default, nearest) and of the floors; prints the table."""
    floors = {v: fig14_setup(v) for v in ("floor", "floor_nearest")}
    quadpend.simulate(FIG14)  # imports and first-call costs out of the way
    T: dict[str, list[float]] = {
        k: []
        for k in (
            "simulate, interpolate (default)",
            "simulate, nearest (before)",
            "floor: run, nearest, all designs prebuilt",
            "floor: run, interpolate, all nodes prebuilt",
        )
    }
    keys = list(T)
    res = {}
    for _ in range(repeats):
        t = time.perf_counter()
        res["default"] = quadpend.simulate(FIG14)
        T[keys[0]].append(time.perf_counter() - t)
        t = time.perf_counter()
        res["nearest"] = quadpend.simulate(FIG14, overrides={"controller.design_grid": "nearest"})
        T[keys[1]].append(time.perf_counter() - t)
        for k, v in zip(keys[2:], ("floor_nearest", "floor")):
            t = time.perf_counter()
            res[v] = run(floors[v])
            T[k].append(time.perf_counter() - t)
    med = {k: statistics.median(v) for k, v in T.items()}
    base = med[keys[2]]
    n_default = len(res["default"].setup.controller.cache)
    n_nearest = len(res["nearest"].setup.controller.cache)
    print(f"Fig 14 episode (40 s simulated), medians of {repeats}, interleaved, same run:")
    print("| case | wall | real time | vs floor (nearest, prebuilt) | designs |")
    print("|---|---|---|---|---|")
    for k, n in zip(keys, (n_default, n_nearest, n_nearest, n_default)):
        print(f"| {k} | {med[k]:.3f} s | {40 / med[k]:.0f}x | {med[k] / base:.2f}x | {n} |")
    rt = 40 / med[keys[0]]
    print(
        f"goal: quadpend.simulate >= 100x real time without precompute: {rt:.0f}x -> {'met' if rt >= 100 else 'MISSED'} "
        f"(before, the former default in the same run: {40 / med[keys[1]]:.0f}x)"
    )
    # where the floor goes: the controller's own step time (the runner's compute_s) vs the rest
    for v, k in (("floor_nearest", keys[2]), ("floor", keys[3])):
        ctrl_s = float(np.sum(res[v].compute_s))
        print(
            f"  {k}: controller steps {ctrl_s * 1e3:.0f} ms ({ctrl_s / med[k]:.0%}; {ctrl_s / len(res[v].compute_s) * 1e3:.3f} ms "
            f"a step), runner + physics + trajectory {(med[k] - ctrl_s) * 1e3:.0f} ms"
        )
    m0, m1 = res["default"].metrics, res["nearest"].metrics
    print(
        f"  metrics, default vs nearest: peak angle {m0['peak_pendulum_angle_deg']:.4f} vs "
        f"{m1['peak_pendulum_angle_deg']:.4f} deg, radial RMS {m0['controller']['radial_error_m']['rms']:.6f} vs "
        f"{m1['controller']['radial_error_m']['rms']:.6f} m, altitude RMS {m0['controller']['altitude_error_m']['rms']:.6f} "
        f"vs {m1['controller']['altitude_error_m']['rms']:.6f} m; expect failures {m0['expect']['failures']} / "
        f"{m1['expect']['failures']}"
    )
    return med


def reference_episode(skip: bool) -> None:
    if skip:
        return
    import quadpend.controllers.adaptive_mpc as am

    res = quadpend.simulate(FIG14, overrides={"controller.design_grid": "nearest"})
    am.AdaptiveCircleMPC.design_path = "reference"
    try:
        t = time.perf_counter()
        ref_res = quadpend.simulate(FIG14, overrides={"controller.design_grid": "nearest"})
        t_ref = time.perf_counter() - t
    finally:
        am.AdaptiveCircleMPC.design_path = "fast"
    du = np.abs(res.trajectory.u_cmd_N - ref_res.trajectory.u_cmd_N).max()
    print(
        f"  original construction (nearest): quadpend.simulate {t_ref:.2f} s = {40 / t_ref:.1f}x; largest command "
        f"difference to the fast path over the episode {du:.1e} N (bound 1e-6 N)"
    )


# ---- 3. the error bound ------------------------------------------------------------------------------
def same_state_errors(d: dict, candidates: list[dict]) -> list[tuple[float, float, int]]:
    """(max, rms of the per-step max-rotor command difference (N), designs built) of each candidate
    controller block against exact per-step designs, on the exact controller's states."""
    setup = build(scenario_from_dict(with_controller(d, design_grid="exact")))
    cands = [build(scenario_from_dict(with_controller(d, **c))).controller for c in candidates]
    setup.controller = CommandComparison(setup.controller, *cands)
    tr = run(setup)
    assert tr.status == "ok", tr.message
    out = []
    for i, c in enumerate(cands):
        du = setup.controller.difference(i)
        out.append((float(du.max()), float(np.sqrt(np.mean(du**2))), len(c.cache)))
    return out


def error_table() -> None:
    print(
        "\nInterpolation error: command difference against exact per-step designs on the same states "
        "(max / rms over the episode, N; designs built), ratio of max per halving:"
    )
    print("| circle | spacing | max | rms | ratio | designs |")
    print("|---|---|---|---|---|---|")
    for name, data, axis in ERROR_CASES:
        d = data()
        sp = SPACINGS if axis == "omega" else R_SPACINGS
        field = "grid_omega_radps" if axis == "omega" else "grid_R_m"
        unit = "rad/s" if axis == "omega" else "m"
        cands = [{"design_grid": "interpolate", field: h} for h in sp] + [{"design_grid": "nearest"}]
        rows = same_state_errors(d, cands)
        prev = None
        q = d["controller"].get(
            "quantum_omega_radps" if axis == "omega" else "quantum_R_m",
            DEFAULT.quantum_omega_radps if axis == "omega" else DEFAULT.quantum_R_m,
        )
        for h, (mx, rms, n) in zip([*list(sp), None], rows):
            default = h == (DEFAULT.grid_omega_radps if axis == "omega" else DEFAULT.grid_R_m)
            label = (
                f"nearest ({q:g} {unit} quantum, before)"
                if h is None
                else f"{h:g} {unit}" + (" (default)" if default else "")
            )
            ratio = f"{prev / mx:.1f}" if prev and h is not None and mx > 0 else ""
            print(f"| {name} | {label} | {mx:.2e} | {rms:.2e} | {ratio} | {n} |")
            prev = mx if h is not None else prev


def closed_loop_effect() -> None:
    """Whole episodes, each flying its own law: commands and checked metrics against exact designs."""
    res = {
        g: quadpend.simulate(FIG14, overrides={"controller.design_grid": g})
        for g in ("exact", "interpolate", "nearest")
    }
    ex = res["exact"]
    print("\nFig 14, whole episodes each flying its own law (closed loop):")
    for g in ("interpolate", "nearest"):
        du = np.abs(res[g].trajectory.u_cmd_N - ex.trajectory.u_cmd_N).max(axis=1)
        m, me = res[g].metrics, ex.metrics
        print(
            f"  {g} vs exact: commands max {du.max():.2e} N, rms {np.sqrt(np.mean(du**2)):.2e} N; peak angle "
            f"{m['peak_pendulum_angle_deg']:.4f} vs {me['peak_pendulum_angle_deg']:.4f} deg, radial RMS "
            f"{m['controller']['radial_error_m']['rms']:.6f} vs {me['controller']['radial_error_m']['rms']:.6f} m, "
            f"altitude RMS {m['controller']['altitude_error_m']['rms']:.6f} vs "
            f"{me['controller']['altitude_error_m']['rms']:.6f} m"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--skip-reference", action="store_true", help="skip the episode by the original construction")
    ap.add_argument("--skip-error", action="store_true", help="skip the error table (~1 min)")
    a = ap.parse_args()
    print(
        f"default: design_grid {DEFAULT.design_grid}, nodes every {DEFAULT.grid_R_m:g} m x "
        f"{DEFAULT.grid_omega_radps:g} rad/s"
    )
    fast, ref = design_costs()
    mf, mr = statistics.median(fast) * 1e3, statistics.median(ref) * 1e3
    print(
        f"One new (R, Omega) design, {len(fast) // 2} grid points of the Fig 14 schedule, two alternating blocks each:"
    )
    print(f"  fast path {_ms(fast)}; original construction {_ms(ref)}; ratio of medians {mr / mf:.1f}x")
    fig14_speed(a.repeats)
    reference_episode(a.skip_reference)
    if not a.skip_error:
        error_table()
        closed_loop_effect()


if __name__ == "__main__":
    main()
