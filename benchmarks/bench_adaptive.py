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

    python benchmarks/bench_adaptive.py [--repeats 5] [--skip-reference] [--skip-error] [--save]

``--save`` writes the episode table (with the design cost and the goal in its notes), the error table
and the closed-loop table to ``docs/data/bench_adaptive*.json`` (the docs' benchmarks page).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from machine import command, load, machine, save, sig  # benchmarks/machine.py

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
def fig14_speed(repeats: int) -> tuple[list[list], dict]:
    """Interleaved medians (s) of simulate (default, nearest) and of the floors: prints the table and
    returns its rows and the numbers the docs quote."""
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
    sim_s = fig14_duration()
    designs = (
        len(res["default"].setup.controller.cache),
        len(res["nearest"].setup.controller.cache),
        len(floors["floor_nearest"].controller.cache),  # what the floor built beforehand (precompute)
        len(floors["floor"].controller.cache),
    )
    rows = [[k, sig(med[k], 3), sig(sim_s / med[k], 3), sig(med[k] / base, 3), n] for k, n in zip(keys, designs)]
    print(f"Fig 14 episode ({sim_s:g} s simulated), medians of {repeats}, interleaved, same run:")
    print("| case | wall | real time | vs floor (nearest, prebuilt) | designs |")
    print("|---|---|---|---|---|")
    for k, w, rt_k, vs, n in rows:
        print(f"| {k} | {w:.3f} s | {rt_k:.0f}x | {vs:.2f}x | {n} |")
    rt = sim_s / med[keys[0]]
    status = "met" if rt >= 100 else "missed"
    print(
        f"goal: quadpend.simulate >= 100x real time without precompute: {rt:.0f}x -> {status} "
        f"(before, the former default in the same run: {sim_s / med[keys[1]]:.0f}x)"
    )
    notes = {
        "episode_s": sim_s,
        "default_rtf": sig(rt, 3),
        "nearest_rtf": sig(sim_s / med[keys[1]], 3),
        "default_vs_nearest": sig(med[keys[1]] / med[keys[0]], 3),
        "floor_rtf": sig(sim_s / base, 3),
        "goal": "quadpend.simulate of Fig 14 at >= 100x real time without precompute",
        "goal_status": status,
    }
    # where the floor goes: the controller's own step time (the runner's compute_s) vs the rest
    for v, k in (("floor_nearest", keys[2]), ("floor", keys[3])):
        ctrl_s = float(np.sum(res[v].compute_s))
        print(
            f"  {k}: controller steps {ctrl_s * 1e3:.0f} ms ({ctrl_s / med[k]:.0%}; {ctrl_s / len(res[v].compute_s) * 1e3:.3f} ms "
            f"a step), runner + physics + trajectory {(med[k] - ctrl_s) * 1e3:.0f} ms"
        )
        notes[f"{v}_controller_ms"] = sig(ctrl_s * 1e3, 3)
        notes[f"{v}_controller_step_ms"] = sig(ctrl_s / len(res[v].compute_s) * 1e3, 3)
        notes[f"{v}_rest_ms"] = sig((med[k] - ctrl_s) * 1e3, 3)
    m0, m1 = res["default"].metrics, res["nearest"].metrics
    print(
        f"  metrics, default vs nearest: peak angle {m0['peak_pendulum_angle_deg']:.4f} vs "
        f"{m1['peak_pendulum_angle_deg']:.4f} deg, radial RMS {m0['controller']['radial_error_m']['rms']:.6f} vs "
        f"{m1['controller']['radial_error_m']['rms']:.6f} m, altitude RMS {m0['controller']['altitude_error_m']['rms']:.6f} "
        f"vs {m1['controller']['altitude_error_m']['rms']:.6f} m; expect failures {m0['expect']['failures']} / "
        f"{m1['expect']['failures']}"
    )
    notes["expect_failures_default"] = len(m0["expect"]["failures"])
    notes["expect_failures_nearest"] = len(m1["expect"]["failures"])
    return rows, notes


def fig14_duration() -> float:
    """Simulated seconds of the Fig 14 episode (its scenario's ``timing.duration_s``)."""
    return float(shipped(FIG14)["timing"]["duration_s"])


def reference_episode(skip: bool) -> dict:
    if skip:
        return {}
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
    sim_s = fig14_duration()
    print(
        f"  original construction (nearest): quadpend.simulate {t_ref:.2f} s = {sim_s / t_ref:.1f}x; largest command "
        f"difference to the fast path over the episode {du:.1e} N (bound 1e-6 N)"
    )
    return {
        "reference_s": sig(t_ref, 3),
        "reference_rtf": sig(sim_s / t_ref, 3),
        "reference_command_difference_N": sig(float(du), 2),
        "reference_bound_status": "met" if du <= 1e-6 else "missed",
    }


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


ERROR_COLUMNS = ["circle", "spacing", "max [N]", "rms [N]", "ratio of max per halving", "designs"]


def error_table() -> list[list]:
    print(
        "\nInterpolation error: command difference against exact per-step designs on the same states "
        "(max / rms over the episode, N; designs built), ratio of max per halving:"
    )
    print("| circle | spacing | max | rms | ratio | designs |")
    print("|---|---|---|---|---|---|")
    table = []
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
                else f"interpolated, every {h:g} {unit}" + (" (default)" if default else "")
            )
            ratio = prev / mx if prev and h is not None and mx > 0 else None
            print(f"| {name} | {label} | {mx:.2e} | {rms:.2e} | {'' if ratio is None else f'{ratio:.1f}'} | {n} |")
            table.append([name, label, sig(mx, 2), sig(rms, 2), sig(ratio, 2), n])
            prev = mx if h is not None else prev
    return table


CLOSED_LOOP_COLUMNS = [
    "design_grid",
    "commands vs exact: max [N]",
    "commands vs exact: rms [N]",
    "peak angle [deg]",
    "radial RMS [m]",
    "altitude RMS [mm]",
]


def closed_loop_effect() -> list[list]:
    """Whole episodes, each flying its own law: commands and checked metrics against exact designs."""
    res = {
        g: quadpend.simulate(FIG14, overrides={"controller.design_grid": g})
        for g in ("exact", "interpolate", "nearest")
    }
    ex = res["exact"]
    print("\nFig 14, whole episodes each flying its own law (closed loop):")
    print("| " + " | ".join(CLOSED_LOOP_COLUMNS) + " |")
    print("|" + "---|" * len(CLOSED_LOOP_COLUMNS))
    rows = []
    for g in ("exact", "interpolate", "nearest"):
        du = np.abs(res[g].trajectory.u_cmd_N - ex.trajectory.u_cmd_N).max(axis=1)
        m = res[g].metrics
        rows.append(
            [
                g,
                None if g == "exact" else sig(float(du.max()), 2),
                None if g == "exact" else sig(float(np.sqrt(np.mean(du**2))), 2),
                sig(m["peak_pendulum_angle_deg"], 5),
                sig(m["controller"]["radial_error_m"]["rms"], 4),
                sig(m["controller"]["altitude_error_m"]["rms"] * 1e3, 3),
            ]
        )
        print(
            "| " + " | ".join("" if v is None else f"{v:.5g}" if isinstance(v, float) else v for v in rows[-1]) + " |"
        )
    return rows


SPEED_COLUMNS = ["case", "wall [s]", "real-time factor [x]", "vs floor (nearest, prebuilt) [x]", "designs"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--skip-reference", action="store_true", help="skip the episode by the original construction")
    ap.add_argument("--skip-error", action="store_true", help="skip the error table (~1 min)")
    ap.add_argument(
        "--save",
        action="store_true",
        help="write the tables to docs/data/bench_adaptive.json (the episode), bench_adaptive_error.json and "
        "bench_adaptive_closed_loop.json (not with --skip-error)",
    )
    a = ap.parse_args()
    load_start = load()
    print(f"machine: {machine()}")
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
    rows, notes = fig14_speed(a.repeats)
    notes.update(reference_episode(a.skip_reference))
    errors = effect = None
    if not a.skip_error:
        errors = error_table()
        effect = closed_loop_effect()
    if a.save:
        notes = {
            "repeats": a.repeats,
            "load_start": load_start,
            "design_points": len(fast) // 2,
            "design_fast_ms": sig(mf, 3),
            "design_fast_p95_ms": sig(float(np.percentile(fast, 95)) * 1e3, 3),
            "design_reference_ms": sig(mr, 3),
            "design_ratio": sig(mr / mf, 3),
            "grid_R_m": DEFAULT.grid_R_m,
            "grid_omega_radps": DEFAULT.grid_omega_radps,
            **notes,
            "load_end": load(),
        }
        save("adaptive", SPEED_COLUMNS, rows, command(), notes)
        if errors is not None:
            save("adaptive_error", ERROR_COLUMNS, errors, command())
            save("adaptive_closed_loop", CLOSED_LOOP_COLUMNS, effect, command())


if __name__ == "__main__":
    main()
