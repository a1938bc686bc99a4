"""Measure a run's peak memory per physics step, control step and recorded sample: the constants
of ``quadpend.sim.budget`` (the run-size cap) come from here.

    python scripts/measure_memory.py            # ~2 minutes on 2 cores

Each case runs in a fresh process: a short warm-up run first (imports, model compile, Rerun), then
the measured run, saved with its recording; the peak resident memory it adds over what was
resident before it is read from Linux's ``/proc/self/status`` (VmHWM, reset first through
``/proc/self/clear_refs``). Three families of cases separate the three costs (physics steps at a slow control
rate without recording; the same with a recording; control at a high rate), and each constant is
the largest per-item cost measured, which ``sim/budget.py`` rounds up by about 25 %.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CHILD = textwrap.dedent("""
    import gc, json, resource, sys, tempfile, quadpend

    def rss_kB():  # resident now (not the peak: start-up peaks would hide a small run)
        with open("/proc/self/status") as f:
            return next(int(ln.split()[1]) for ln in f if ln.startswith("VmRSS:"))

    d, record = json.loads(sys.argv[1]), sys.argv[2] == "1"
    with tempfile.TemporaryDirectory() as out:
        warm = quadpend.simulate({**d, "timing": {**d["timing"], "duration_s": 0.2}})
        if record:
            warm.save(out + "/warm")
        del warm
        gc.collect()
        base = rss_kB()
        with open("/proc/self/clear_refs", "w") as f:  # reset the peak (VmHWM) to what is resident now
            f.write("5")
        res = quadpend.simulate(d)
        if record:
            res.save(out)
        with open("/proc/self/status") as f:
            peak = next(int(ln.split()[1]) for ln in f if ln.startswith("VmHWM:"))
    print(json.dumps({"bytes": (peak - base) * 1024, "status": res.status, "n_phys": len(res.t_s),
                      "n_ctrl": len(res.trajectory.tc_s), "spr": res.setup.steps_per_record}))
""")


def measure(scenario: dict, record: bool) -> dict:
    """Peak resident bytes a run of ``scenario`` adds in a fresh process (with its recording saved
    if ``record``), with its sizes: ``{"bytes", "status", "n_phys", "n_ctrl", "n_rec"}``."""
    p = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(scenario), "1" if record else "0"],
        capture_output=True,
        text=True,
        timeout=900,
        check=True,
    )
    got = json.loads(p.stdout.strip().splitlines()[-1])
    got["n_rec"] = (got["n_phys"] - 1) // got["spr"] + 1 if record else 0
    return got


def _fig11() -> dict:
    import yaml

    d = yaml.safe_load((REPO / "scenarios/paper/fig11_output_mpc_realistic_noise.yaml").read_text())
    d.pop("expect", None)
    return d


def cases() -> list[tuple[str, str, dict, bool]]:
    """(family, label, scenario, record)."""
    lqr = {"name": "mem", "controller": {"type": "lqr"}, "x0": {"x": 0.05}}
    out = []
    for dur in (100.0, 400.0):
        out.append(("physics", f"lqr 10 Hz, {dur:g} s", {**lqr, "timing": {"duration_s": dur}}, False))
        out.append(
            (
                "recorded",
                f"lqr 10 Hz, {dur:g} s, 500 Hz recording",
                {**lqr, "timing": {"duration_s": dur}, "recording": {"rate_hz": 500}},
                True,
            )
        )
    out.append(("control", "lqr 500 Hz, 100 s", {**lqr, "timing": {"duration_s": 100.0, "ctrl_dt_s": 0.002}}, False))
    out.append(
        (
            "control",
            "mpc 100 Hz, 100 s",
            {**lqr, "controller": {"type": "mpc", "horizon": 10}, "timing": {"duration_s": 100.0, "ctrl_dt_s": 0.01}},
            False,
        )
    )
    out.append(
        (
            "control",
            "output_mpc 100 Hz, 100 s",
            {**_fig11(), "name": "mem", "timing": {"duration_s": 100.0, "ctrl_dt_s": 0.01}},
            False,
        )
    )
    return out


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args(argv)
    rows, per = [], {"physics": [], "recorded": [], "control": []}
    for family, label, scn, record in cases():
        got = measure(scn, record)
        if family == "physics":
            cost = got["bytes"] / got["n_phys"]
        elif family == "recorded":
            cost = (got["bytes"] - max(per["physics"]) * got["n_phys"]) / got["n_rec"]
        else:
            cost = (got["bytes"] - max(per["physics"]) * got["n_phys"]) / got["n_ctrl"]
        per[family].append(cost)
        rows.append((label, got["status"], got["n_phys"], got["n_ctrl"], got["n_rec"], got["bytes"] / 2**20, cost))
        print(
            f"{label:32s} {got['status']:4s} {got['n_phys']:>8d} physics {got['n_ctrl']:>7d} control "
            f"{got['n_rec']:>7d} recorded  {got['bytes'] / 2**20:8.1f} MB  {cost:7.0f} B per {family} item",
            flush=True,
        )
    from quadpend.sim import budget

    for family, const in (
        ("physics", budget.BYTES_PER_PHYSICS_STEP),
        ("control", budget.BYTES_PER_CONTROL_STEP),
        ("recorded", budget.BYTES_PER_RECORDED_SAMPLE),
    ):
        print(
            f"{family:9s} measured at most {max(per[family]):6.0f} B; sim/budget.py uses {const} B "
            f"({const / max(per[family]):.2f}x)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
