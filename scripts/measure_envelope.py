"""Measure the operating envelope of the hover controllers on the MuJoCo plant.

For each controller (lqr, saturated_lqr, mpc on a regulation case; output_mpc on
fig11_output_mpc_realistic_noise, 3 seeds) over presets {paper, physical} x control rates
{10, 50, 100 Hz} x latency {0..3 steps} x motor lag {0, 15, 30 ms}: does it balance? Writes the
tables to docs/explanation/envelope.md (and prints them) and the data to apps/envelope.json (read by quadpend.apps.envelope).

    python scripts/measure_envelope.py [--out docs/explanation/envelope.md] [--json apps/envelope.json] [--workers N]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core per worker
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from quadpend.apps import envelope as E  # noqa: E402  (the project installed: pip install -e .)

COMMAND = "python scripts/measure_envelope.py"


def _run(ctrl, preset, rate, lat, tau_ms, seed) -> tuple[bool, str, dict]:
    m = E.run_case(E.measured_case(ctrl, preset, rate, lat, tau_ms / 1000.0, seed))
    ok, why = E.verdict(ctrl, m)
    fx = (m.get("final_abs_error") or {}).get("x")
    ww = m.get("wind_windows") or []
    summary = {
        "status": m.get("status"),
        "message": m.get("message", ""),
        "final_x_m": fx,
        "wind2_end_m": ww[1]["end_error_m"] if len(ww) > 1 else None,
        "peak_deg": m.get("peak_pendulum_angle_deg"),
        "wall_s": m.get("wall_time_s"),
    }
    return ok, why, summary


def _cell(cell: tuple) -> list[tuple[tuple, bool, str, dict]]:
    """One (controller, preset, rate, lag) cell: latencies upward until the first that fails on any
    seed (the envelope counts only unbroken survival, so the rest need not run)."""
    ctrl, preset, rate, tau_ms = cell
    seeds = E.seeds(ctrl)
    out = []
    for lat in E.latencies(rate):
        all_ok = True
        for s in seeds:
            ok, why, summary = _run(ctrl, preset, rate, lat, tau_ms, s)
            out.append(((ctrl, preset, rate, lat, tau_ms, s), ok, why, summary))
            all_ok = all_ok and ok
        if not all_ok:
            break
    return out


def _jobs() -> list[tuple]:
    cells = [(c, p, r, t) for c in E.CONTROLLERS for p in E.PRESETS for r in E.RATES_HZ for t in E.MOTOR_TAUS_MS]
    # longest first (output MPC, high rate) so the pool ends together
    return sorted(cells, key=lambda j: (-(j[0] == "output_mpc"), -j[2]))


def _cell_text(lat: int | None, rate: int) -> str:
    if lat is None:
        return "—"
    top = "≥ " if lat == E.latencies(rate)[-1] else ""  # survived the whole measured range
    return f"{top}{lat} ({top}{lat * 1000 // rate} ms)"


def _markdown(results, details, wall_s: float, workers: int, load: str) -> str:
    now = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    lines = [
        "# Operating envelope of the hover controllers",
        "",
        f"Measured {now} in {wall_s:.0f} s wall time ({workers} worker processes on {os.cpu_count()} cores, "
        f"load average {load} at the start; {len(details)} MuJoCo runs). Regenerate with:",
        "",
        "```bash",
        f"{COMMAND} --out docs/explanation/envelope.md",
        "```",
        "",
        "Each cell is the largest command latency (whole control periods, and in ms) such that every "
        "latency from 0 up to it balances; `—`: not even latency 0. The same numbers are data in "
        "`apps/envelope.json`, read by `quadpend.apps.envelope.within(controller, preset, rate_hz, latency_steps, "
        "motor_tau_s)`.",
        "",
        "* **lqr, saturated_lqr, mpc** (default tunings, Q = 10 I, R = 0.1 I): "
        f"{E.REGULATION_DURATION_S:g} s from each of "
        + "; ".join(", ".join(f"{k} = {v:g}" for k, v in x0.items()) for x0 in E.REGULATION_STARTS)
        + " (m) at heading "
        f"alpha0 = {E.REGULATION_HEADING_RAD:g} rad (= the yaw setpoint), then an x step of "
        f"{E.REGULATION_STEP['x']:g} m at {E.REGULATION_STEP['at_s']:g} s. Survives: status `ok` and "
        "final |x - x_ref| < 1 cm from every start.",
        "* **output_mpc**: `scenarios/paper/fig11_output_mpc_realistic_noise.yaml` (its tuning, sensors "
        "and noise, 0.1 N wind in [1, 2] s and [10, 15] s, 1 m x step at 5 s, 20 s) on seeds "
        f"{', '.join(map(str, E.OUTPUT_MPC_SEEDS))}. Survives: on every seed status `ok`, final "
        "|x - x_ref| < 1 cm and the error at the end of the second wind window < 1 cm (offset-free).",
        "* Grid: presets `paper` (±0.1 N band, κ = 1 m) and `physical` (0.2–3.8 N per rotor, "
        "κ = 0.0169); control rates 10 / 50 / 100 Hz (physics 2 ms); latency up to 200 ms "
        f"({', '.join(map(str, E.LATENCIES))} steps where <= 200 ms; each cell stops at its first failure; `≥`: the whole range survived) "
        "(`timing.latency_steps`, compensated: the controllers predict through the commands in flight); "
        "motor lag `model.overrides.motor_tau_s` 0 / 15 / 30 ms (modelled by the controllers, their default).",
        "",
    ]
    for ctrl in E.CONTROLLERS:
        lines += [f"## {ctrl}", "", "| preset | rate | lag 0 ms | lag 15 ms | lag 30 ms |", "|---|---|---|---|---|"]
        for preset in E.PRESETS:
            for rate in E.RATES_HZ:
                cells = [
                    _cell_text(E.max_surviving(results[(ctrl, preset, rate, tau)]), rate) for tau in E.MOTOR_TAUS_MS
                ]
                lines.append(f"| {preset} | {rate} Hz | " + " | ".join(cells) + " |")
        lines.append("")
    # why cells stop where they stop
    lines += [
        "## Where the cells end",
        "",
        "The first failing latency of each cell, with the failing run (for output_mpc "
        "the lowest failing seed, and how many of the seeds fail).",
        "",
        "| controller | preset | rate | lag | first failing latency | seed | why |",
        "|---|---|---|---|---|---|---|",
    ]
    for (ctrl, preset, rate, tau), surv in sorted(
        results.items(), key=lambda kv: (E.CONTROLLERS.index(kv[0][0]), *kv[0][1:])
    ):
        fails = [lat for lat in sorted(surv) if not surv[lat]]
        if not fails:
            continue
        lat = fails[0]
        bad = [
            (s, why)
            for (c, p, r, la, t, s), (ok, why, _) in sorted(details.items())
            if (c, p, r, la, t) == (ctrl, preset, rate, lat, tau) and not ok
        ]
        seed, why = bad[0]
        extra = ""
        nseed = f"{seed} ({len(bad)} of {len(E.seeds(ctrl))} fail)"
        lines.append(
            f"| {ctrl} | {preset} | {rate} Hz | {tau} ms | {lat} ({lat * 1000 // rate} ms) | {nseed} | {why}{extra} |"
        )
    lines.append("")
    # the margin of the passing regulation cells at latency 0: the 1 cm final-error criterion is tight
    lines += [
        "## Final x error at latency 0 (regulation controllers, lag 0 / 15 / 30 ms)",
        "",
        f"The x step leaves {E.REGULATION_DURATION_S - E.REGULATION_STEP['at_s']:g} s to settle 0.5 m within 1 cm.",
        "",
        "| controller | preset | rate | final \\|x − x_ref\\| [mm] |",
        "|---|---|---|---|",
    ]
    for ctrl in E.REGULATION_CONTROLLERS:
        for preset in E.PRESETS:
            for rate in E.RATES_HZ:
                vals = []
                for tau in E.MOTOR_TAUS_MS:
                    fx = details[(ctrl, preset, rate, 0, tau, 0)][2]["final_x_m"]
                    vals.append("—" if fx is None else f"{1e3 * fx:.2f}")
                lines.append(f"| {ctrl} | {preset} | {rate} Hz | {' / '.join(vals)} |")
    lines.append("")
    lines += [
        "## Notes (checked by hand when the script was written, 2026-12-15; not re-measured by it)",
        "",
        "* The controllers' `horizon` is in steps, so the shipped output-MPC tuning (horizon 20) looks "
        "0.2 s ahead at 100 Hz against 2 s at 10 Hz. On `paper` (±0.1 N) at 100 Hz with 30 ms lag it "
        "falls 2–3 s after the 1 m step (rotors on the band 70–80 % of the steps); with horizon 50 "
        "seeds 1 and 2 of that cell pass at latency 0 (horizon 100 too, at ~10x the compute).",
        "* Recording rate never enters: runs are not recorded (`recording.enabled: false`, rate = the "
        "control rate); `tests/test_envelope_property.py` samples other recording rates.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        default=str(ROOT / "docs/explanation/envelope.md"),
        help="markdown tables (default docs/explanation/envelope.md)",
    )
    ap.add_argument(
        "--json", default=str(E.JSON_PATH), help="the data quadpend.apps.envelope reads (default apps/envelope.json)"
    )
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    a = ap.parse_args(argv)

    jobs = _jobs()
    load = " / ".join(f"{v:.1f}" for v in os.getloadavg())
    t0 = time.perf_counter()
    details: dict[tuple, tuple[bool, str, dict]] = {}
    done = 0
    with ProcessPoolExecutor(max_workers=max(1, a.workers)) as pool:
        futs = [pool.submit(_cell, j) for j in jobs]
        for f in as_completed(futs):
            for job, ok, why, summary in f.result():
                details[job] = (ok, why, summary)
            done += 1
            print(
                f"  {done}/{len(jobs)} cells, {len(details)} runs, {time.perf_counter() - t0:.0f} s",
                file=sys.stderr,
                flush=True,
            )
    wall = time.perf_counter() - t0

    results: dict[tuple, dict[int, bool]] = {}
    for (ctrl, preset, rate, lat, tau, _seed), (ok, _, _) in details.items():
        cell = results.setdefault((ctrl, preset, rate, tau), {})
        cell[lat] = cell.get(lat, True) and ok  # every seed must pass
    Path(a.json).write_text(E.to_json(results))
    md = _markdown(results, details, wall, a.workers, load)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(md)
    print(md)
    print(f"wrote {a.out} and {a.json} in {wall:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
