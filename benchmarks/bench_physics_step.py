"""Physics step chosen by accuracy: RK4 and implicitfast at 1, 2, 5 and 10 ms against a 0.5 ms RK4
reference on the shipped scenarios (issue: physics step by accuracy).

For every scenario and (integrator, step) it reports the end-state error against the reference run
(largest |difference| of the positions and angles r x beta s y gamma z alpha, m and rad; and of the
rates, m/s and rad/s), whether the status matches, and how many of the metrics the scenario's
``expect:`` block checks change at their reported precision (6 decimals, what
``scripts/regen_expect.py`` writes), and whether the ``expect:`` checks still pass. Then, per
(integrator, step), the speed goals of the issue, medians in the same run: a 20 s regulation-MPC
episode with recording (goal >= 400x real time) and the 20 s LQR episode without recording against
MuJoCo alone stepping the same physics (goal <= 1.1x).

The physics step is the scenario's own ``timing.physics_dt_s``. A scenario cannot choose the
integrator (the MJCF says RK4), so for implicitfast the benchmark switches a private copy of the
compiled model (``opt.integrator``, and the motor filter to the one ``plant.model.motor_dyntype``
picks for that integrator) after the build; nothing outside this script changes. Scenarios with
random disturbances or sensor noise draw their samples per physics step or per control step from
seeded streams: a different step can change the realisation, so their end-state errors measure more
than the integration error (they are marked ``*``).

The recommendation printed at the end is, per integrator, the coarsest step whose end-state error
(positions and angles) stays below 1e-6 on every deterministic scenario, with every status and
``expect:`` check unchanged and no checked metric of a deterministic scenario changed at 3
significant digits (times read off the step grid, ``settling_time_s`` and ``recovery_time_s``: by no
more than one step). This script does not change the default.

    python benchmarks/bench_physics_step.py [--scenarios lqr_hover paper/fig14_adaptive_circle ...]
                                            [--quick] [--repeats 5] [--no-speed] [--save]

``--save`` writes the per-scenario table, the summary per (integrator, step) with the recommendation
in its notes, and the speed table to ``docs/data/bench_physics_step_*.json`` (the docs' benchmarks page).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
from machine import command, load, machine, save, sig  # benchmarks/machine.py

from quadpend.core.layout import STATES
from quadpend.core.params import make_params
from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build, run
from quadpend.plant.model import motor_dyntype
from quadpend.sim.metrics import check_expect, compute_metrics, lookup
from quadpend.sim.recording import save_recording
from quadpend.sim.scenario import load_scenario, scenario_from_dict
from quadpend.sim.score import score

REF_DT_S = 0.0005
STEPS_S = (0.001, 0.002, 0.005, 0.01)
INTEGRATORS = {"RK4": mujoco.mjtIntegrator.mjINT_RK4, "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
POSE = STATES.indices(["r", "x", "beta", "s", "y", "gamma", "z", "alpha"])
RATES = STATES.indices(["rdot", "xdot", "betadot", "sdot", "ydot", "gammadot", "zdot", "alphadot"])
QUICK = [
    "lqr_hover",
    "lqr_saturated",
    "circle_physical_rig",
    "paper/fig4_mpc_outside_xf",
    "paper/fig5_lqr_inside_xf",
    "paper/fig11_output_mpc",
    "paper/fig14_adaptive_circle",
]


def shipped() -> list[str]:
    root = scenarios_dir()
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))


def scenario_dict(name: str, dt_s: float) -> dict:
    d = load_scenario(scenarios_dir() / f"{name}.yaml").model_dump(mode="json")
    d["timing"]["physics_dt_s"] = dt_s
    rec = d.setdefault("recording", {})
    if rec.get("rate_hz") and rec["rate_hz"] > 1.0 / dt_s:  # the recording decimates the trajectory
        rec["rate_hz"] = 1.0 / dt_s  # (metrics use every physics step), so this changes no result
    return d


def use_integrator(setup, integrator: str) -> None:
    """Switch ``setup``'s plant to a private copy of its model running ``integrator``."""
    plant = setup.plant
    if plant.model.opt.integrator == INTEGRATORS[integrator]:
        return
    m = copy.copy(plant.model)  # the compiled model is cached and shared: never change it in place
    m.opt.integrator = INTEGRATORS[integrator]
    lag = m.actuator_dyntype != mujoco.mjtDyn.mjDYN_NONE
    m.actuator_dyntype[lag] = motor_dyntype(m.opt.integrator)
    plant.model, plant.data = m, mujoco.MjData(m)


def simulate(d: dict, integrator: str, name: str):
    setup = build(scenario_from_dict(d), name)
    use_integrator(setup, integrator)
    tr = run(setup)
    return setup, tr, score(setup, tr)


def stochastic(d: dict) -> bool:
    """Random disturbances (gusts: anything with a standard deviation), sensor noise or dropout (seeded,
    but drawn per step, so another step draws another realisation); constant wind windows are not."""
    sens = d.get("sensors") or {}
    std = sens.get("noise_std") or 0.0
    noisy = any(float(v) > 0 for v in (std.values() if isinstance(std, dict) else [std]))
    gusty = any(any("std" in k for k in dist) for dist in d.get("disturbances") or [])
    return gusty or noisy or float(sens.get("dropout_prob") or 0.0) > 0


#: Metrics read off the physics-step grid (a time at which something first holds): their resolution is
#: the step itself, so they are compared to within one coarse step instead of to 3 significant digits.
TIME_METRICS = ("settling_time_s", "recovery_time_s")


def _changed(key: str, got, want, dt_s: float) -> bool:
    if isinstance(want, float) and isinstance(got, float) and any(t in key for t in TIME_METRICS):
        return abs(got - want) > dt_s + 1e-9
    return _sig(got) != _sig(want)


def expected_values(scn, metrics: dict) -> dict:
    out = {}
    for key in scn.expect:
        try:
            v = lookup(metrics, key)
        except (KeyError, IndexError, ValueError):
            continue
        out[key] = round(v, 6) if isinstance(v, float) else v
    return out


def _sig(v, digits: int = 3):
    """``v`` at ``digits`` significant digits (the precision the README reports metrics at)."""
    if not isinstance(v, float) or v == 0 or not math.isfinite(v):
        return v
    return round(v, digits - 1 - math.floor(math.log10(abs(v))))


def accuracy(names: list[str]) -> list[dict]:
    rows = []
    for name in names:
        t0 = time.perf_counter()
        try:
            d_ref = scenario_dict(name, REF_DT_S)
            ref_setup, ref, m_ref = simulate(d_ref, "RK4", name)
        except Exception as e:  # noqa: BLE001 - report and go on
            print(f"  {name}: reference failed: {e}", file=sys.stderr)
            continue
        v_ref = expected_values(ref_setup.scenario, m_ref)
        rnd = stochastic(d_ref)
        for integ in INTEGRATORS:
            for dt in STEPS_S:
                row = {"scenario": name, "integrator": integ, "dt_s": dt, "stochastic": rnd}
                try:
                    setup, tr, m = simulate(scenario_dict(name, dt), integ, name)
                except Exception as e:  # noqa: BLE001 - e.g. a control period that is not a multiple
                    row["error"] = str(e).splitlines()[0][:60]
                    rows.append(row)
                    continue
                same_end = tr.status == ref.status and math.isclose(tr.t_s[-1], ref.t_s[-1], abs_tol=1e-9)
                dx = tr.x_true[-1] - ref.x_true[-1]
                dx[STATES.index("alpha")] = math.remainder(dx[STATES.index("alpha")], 2 * math.pi)
                # the whole trajectory at the common instants (every physics step of the coarse run)
                k = np.rint(tr.t_s / REF_DT_S).astype(int)
                ok = k < len(ref.t_s)
                dX = tr.x_true[ok][:, POSE] - ref.x_true[k[ok]][:, POSE]
                ia = POSE.index(STATES.index("alpha"))
                dX[:, ia] = np.remainder(dX[:, ia] + np.pi, 2 * np.pi) - np.pi
                v = expected_values(setup.scenario, m)
                changed = [k_ for k_ in v_ref if v.get(k_) != v_ref[k_]]
                rel = [
                    abs(v[k_] - v_ref[k_]) / max(abs(v_ref[k_]), 1e-12)
                    for k_ in v_ref
                    if isinstance(v_ref[k_], float) and isinstance(v.get(k_), float)
                ]
                changed_sig = [k_ for k_ in v_ref if _changed(k_, v.get(k_), v_ref[k_], dt)]
                row.update(
                    status=tr.status,
                    status_ref=ref.status,
                    same_end=same_end,
                    pose_err=float(np.abs(dx[POSE]).max()) if same_end else math.nan,
                    rate_err=float(np.abs(dx[RATES]).max()) if same_end else math.nan,
                    traj_err=float(np.abs(dX).max()),
                    metric_rel=max(rel, default=0.0),
                    n_metrics=len(v_ref),
                    changed=changed,
                    changed_sig=changed_sig,
                    expect_ok=not check_expect(m, setup.scenario.expect),
                )
                rows.append(row)
        print(f"  {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return rows


SCENARIO_COLUMNS = [
    "scenario",
    "random draws per step",
    "integrator",
    "step [ms]",
    "end error, positions and angles [m, rad]",
    "trajectory error [m, rad]",
    "end error, rates [m/s, rad/s]",
    "metrics changed at 6 decimals",
    "at 3 significant digits",
    "checked metrics",
    "largest relative metric change",
    "expect checks",
    "note",
]
SUMMARY_COLUMNS = [
    "integrator",
    "step [ms]",
    "worst end error [m, rad]",
    "worst trajectory error [m, rad]",
    "scenarios with a metric changed at 6 decimals",
    "at 3 significant digits",
    "deterministic scenarios",
    "worst relative metric change",
    "expect checks failed",
    "other status",
    "not runnable",
]
SPEED_COLUMNS = [
    "integrator",
    "step [ms]",
    "physics alone, CPU [x real time]",
    "LQR, no recording, CPU [x real time]",
    "LQR / physics [x]",
    "MPC + .rrd, wall [x real time]",
]


def scenario_rows(rows: list[dict]) -> list[list]:
    """The per-scenario table as data (one row per scenario, integrator and step)."""
    out = []
    for r in rows:
        head = [r["scenario"], "yes" if r["stochastic"] else "no", r["integrator"], sig(r["dt_s"] * 1e3)]
        if "error" in r:
            out.append([*head, *[None] * 8, f"n/a: {r['error']}"])
            continue
        note = [] if r["same_end"] else [f"status {r['status']} vs {r['status_ref']}"]
        if r["changed_sig"]:
            note.append("3 sig: " + ", ".join(r["changed_sig"][:3]))
        out.append(
            [
                *head,
                sig(r["pose_err"], 2),
                sig(r["traj_err"], 2),
                sig(r["rate_err"], 2),
                len(r["changed"]),
                len(r["changed_sig"]),
                r["n_metrics"],
                sig(r["metric_rel"], 2),
                "ok" if r["expect_ok"] else "FAIL",
                "; ".join(note) or None,
            ]
        )
    return out


def print_accuracy(rows: list[dict]) -> tuple[list[list], dict[str, float | None]]:
    """Prints the per-scenario table and the summary; returns the summary rows and, per integrator,
    the coarsest step that meets the criteria (s, None: none)."""
    print(
        f"\nError against RK4 at {REF_DT_S * 1e3:g} ms. end: largest |difference| of the final positions and "
        f"angles (m, rad); traj: the same over the whole run (at the coarse run's steps); rates: final rates "
        f"(m/s, rad/s); metrics: of the metrics the scenario's expect: block checks, how many change at 6 "
        f"decimals / at 3 significant digits (times read off the step grid: by more than one step), and the largest relative change; * = random disturbances, "
        f"noise or dropout drawn per step (their errors are a different realisation, not integration error)"
    )
    print(
        f"{'scenario':40s} {'integrator':12s} {'dt':>5s} {'end':>9s} {'traj':>9s} {'rates':>9s} "
        f"{'6 dec':>5s} {'3 sig':>5s} {'of':>3s} {'rel':>8s} {'expect':>6s}"
    )
    for r in rows:
        tag = r["scenario"] + ("*" if r["stochastic"] else "")
        if "error" in r:
            print(f"{tag:40s} {r['integrator']:12s} {r['dt_s'] * 1e3:3g}ms  n/a: {r['error']}")
            continue
        st = "" if r["same_end"] else f"  status {r['status']} vs {r['status_ref']}"
        print(
            f"{tag:40s} {r['integrator']:12s} {r['dt_s'] * 1e3:3g}ms {r['pose_err']:9.1e} {r['traj_err']:9.1e} "
            f"{r['rate_err']:9.1e} {len(r['changed']):5d} {len(r['changed_sig']):5d} {r['n_metrics']:3d} "
            f"{r['metric_rel']:8.1e} {'ok' if r['expect_ok'] else 'FAIL':>6s}{st}"
            + (f"  3 sig: {', '.join(r['changed_sig'][:3])}" if r["changed_sig"] else "")
        )
    print(
        "\nSummary per (integrator, step) over the deterministic scenarios: worst end and trajectory error; "
        "scenarios with a metric changed at 6 decimals / at 3 significant digits; worst relative metric "
        "change; over all scenarios: failed expect checks, other status"
    )
    best, summary = {}, []
    for integ in INTEGRATORS:
        for dt in STEPS_S:
            sel = [r for r in rows if r["integrator"] == integ and r["dt_s"] == dt and "error" not in r]
            if not sel:
                continue
            det = [r for r in sel if not r["stochastic"]]
            end = max((r["pose_err"] for r in det), default=math.nan)
            traj = max((r["traj_err"] for r in det), default=math.nan)
            rel = max((r["metric_rel"] for r in det), default=math.nan)
            n6 = sum(bool(r["changed"]) for r in det)
            n3 = sum(bool(r["changed_sig"]) for r in det)
            n_fail = sum(not r["expect_ok"] for r in sel)
            n_status = sum(not r["same_end"] for r in sel)
            n_na = sum(1 for r in rows if r["integrator"] == integ and r["dt_s"] == dt and "error" in r)
            print(
                f"  {integ:12s} {dt * 1e3:3g} ms: end {end:8.1e}  traj {traj:8.1e}  changed {n6:2d} / {n3:2d} of "
                f"{len(det)}  rel {rel:8.1e}  expect failed {n_fail}  other status {n_status}"
                + (f"  (n/a: {n_na})" if n_na else "")
            )
            summary.append(
                [integ, sig(dt * 1e3), sig(end, 2), sig(traj, 2), n6, n3, len(det), sig(rel, 2), n_fail, n_status, n_na]
            )
            if end < 1e-6 and n3 == 0 and n_status == 0 and n_na == 0 and n_fail == 0:
                best[integ] = max(best.get(integ, 0.0), dt)
    for integ in INTEGRATORS:
        b = best.get(integ)
        print(
            f"Coarsest {integ} step with end-state error < 1e-6 on every deterministic scenario, no metric changed at "
            f"3 significant digits, every expect check passing: " + ("none" if b is None else f"{b * 1e3:g} ms")
        )
    return summary, {integ: best.get(integ) for integ in INTEGRATORS}


def _physics_only(setup) -> float:
    plant = setup.plant
    plant.reset(setup.x0)
    plant.set_thrust(np.full(4, setup.params.hover_thrust_N))
    n = setup.n_ctrl * setup.steps_per_ctrl
    t = time.thread_time()
    mujoco.mj_step(plant.model, plant.data, nstep=n)
    return time.thread_time() - t


def speed_table(repeats: int) -> list[list]:
    mpc = {
        "name": "bench_mpc",
        "timing": {"duration_s": 20.0},
        "x0": {"beta": 0.1, "s": 0.05, "y": 0.12, "z": 0.1, "alpha": 0.12, "r": 0.01, "x": 0.2},
        "constraints": {"r": 0.25, "s": 0.25, "beta": 0.5, "gamma": 0.5, "xdot": 4.0, "ydot": 4.0, "zdot": 4.0},
        "controller": {"type": "mpc"},
    }
    lqr = {"name": "bench", "x0": {"r": 0.01, "x": 0.2}, "timing": {"duration_s": 20.0}}
    print(
        f"\nSpeed, 20 s episodes, medians of {repeats} (physics alone and LQR: the thread's CPU time, which a "
        f"shared machine's descheduling does not inflate; MPC + .rrd: wall time); real-time factor = simulated "
        f"/ measured time; goals: "
        f"MPC + .rrd >= 400x, LQR without recording <= 1.1x the physics alone"
    )
    print(
        f"{'integrator':12s} {'dt':>6s} {'physics alone':>14s} {'LQR, no rec':>12s} {'LQR/physics':>12s} "
        f"{'MPC + .rrd':>11s}"
    )
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        for integ in INTEGRATORS:
            for dt in (0.001, 0.002, 0.005, 0.01):
                s_lqr = build(scenario_from_dict({**lqr, "timing": {**lqr["timing"], "physics_dt_s": dt}}))
                s_mpc = build(scenario_from_dict({**mpc, "timing": {**mpc["timing"], "physics_dt_s": dt}}))
                use_integrator(s_lqr, integ)
                use_integrator(s_mpc, integ)
                run(s_lqr)  # warm up (first calls; the recording's start-up)
                tr = run(s_mpc)
                save_recording(Path(tmp) / "w.rrd", tr, "bench", compute_metrics(tr), s_mpc.geometry)
                base, w_lqr, w_mpc = [], [], []
                for _ in range(repeats):  # interleaved, so a busy machine shows up in all three
                    base.append(_physics_only(s_lqr))
                    t = time.thread_time()
                    run(s_lqr)
                    w_lqr.append(time.thread_time() - t)
                    t = time.perf_counter()  # wall time: the recording is written by rerun's own threads
                    tr = run(s_mpc)
                    save_recording(Path(tmp) / "b.rrd", tr, "bench", compute_metrics(tr), s_mpc.geometry)
                    w_mpc.append(time.perf_counter() - t)
                b, l, mm = (statistics.median(v) for v in (base, w_lqr, w_mpc))
                print(f"{integ:12s} {dt * 1e3:4g}ms {20 / b:13.0f}x {20 / l:11.0f}x {l / b:11.2f}x {20 / mm:10.0f}x")
                table.append([integ, sig(dt * 1e3), sig(20 / b, 3), sig(20 / l, 3), sig(l / b, 3), sig(20 / mm, 3)])
    return table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", nargs="*", help="shipped scenario names (default: all shipped)")
    ap.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK)}")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--no-accuracy", action="store_true")
    ap.add_argument("--json", help="also write the accuracy rows to this file")
    ap.add_argument(
        "--save",
        action="store_true",
        help="write the tables to docs/data/bench_physics_step_scenarios.json, _accuracy.json and _speed.json "
        "(those that ran)",
    )
    a = ap.parse_args()
    load_start = load()
    print(f"machine: {machine()}")
    names = a.scenarios or (QUICK if a.quick else shipped())
    if not a.no_accuracy:
        t0 = time.perf_counter()
        rows = accuracy(names)
        summary, best = print_accuracy(rows)
        if a.json:
            Path(a.json).write_text(json.dumps(rows, indent=1, default=float))
        if a.save:
            default_dt = make_params("paper").timestep_s  # the shipped default physics step
            rk4 = [r for r in summary if r[0] == "RK4"]
            at_default = next((r for r in rk4 if math.isclose(r[1], default_dt * 1e3)), None)
            notes = {
                "scenarios": len({r["scenario"] for r in rows}),
                "shipped_scenarios": len(shipped()),
                "scope": "all shipped" if set(names) >= set(shipped()) else "quick set" if a.quick else "chosen",
                "deterministic_scenarios": len({r["scenario"] for r in rows if not r["stochastic"]}),
                "reference_step_ms": REF_DT_S * 1e3,
                "default_step_ms": sig(default_dt * 1e3),
                "minutes": sig((time.perf_counter() - t0) / 60, 2),
                "load_start": load_start,
                "load_end": load(),
            }
            for integ, b in best.items():
                notes[f"coarsest_{integ}_ms"] = "none" if b is None else sig(b * 1e3)
            if at_default is not None:
                notes["default_worst_end_error"] = at_default[2]
                notes["default_changed_3_sig"] = at_default[5]
            b = best.get("RK4")
            notes["default_is_coarsest_rk4"] = "yes" if b is not None and math.isclose(b, default_dt) else "no"
            save("physics_step_scenarios", SCENARIO_COLUMNS, scenario_rows(rows), command(), notes)
            save("physics_step_accuracy", SUMMARY_COLUMNS, summary, command(), notes)
    if not a.no_speed:
        load_speed = load()
        speed = speed_table(a.repeats)
        if a.save:
            save(
                "physics_step_speed",
                SPEED_COLUMNS,
                speed,
                command(),
                {"repeats": a.repeats, "load_start": load_speed, "load_end": load()},
            )


if __name__ == "__main__":
    main()
