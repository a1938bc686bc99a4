"""The lockstep bridge's cost (issue 29): loopback round trips, and a whole episode over the bridge
against the in-process LQR, measured in the same run.

    round trip   one control instant as the runner pays it over the bridge: ExternalController.step
                 (encode the MEASUREMENT, send, wait, read and check the COMMAND), against the C
                 reference client (examples/bridge_lqr.c, compiled here with cc) and against the
                 Python reference server (quadpend.bridge, a shipped LQR in it)
    floor        the machine's own loopback TCP round trip, both ends C (benchmarks/loopback_pingpong.c,
                 the MEASUREMENT and COMMAND frames' sizes, TCP_NODELAY): no quadpend code at all, so
                 what no bridge on this machine can beat (on a VM, mostly the wake-up of an idle core)
    episode      lqr_hover (10 s, 100 control periods, 50 physics steps each): the shipped LQR in
                 process, and the C LQR over the bridge; real-time factor = simulated / wall time

Goals: a round-trip median <= 50 us, and the bridge episode >= 50 % of the in-process episode's
real-time factor. Prints medians over repeats and the ratios.

    python benchmarks/bench_bridge.py [--repeats 5] [--round-trips 5000] [--save]

``--save`` writes ``docs/data/bench_bridge.json`` (the benchmarks page renders it).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from machine import command, machine, save  # benchmarks/machine.py

from quadpend.bridge import gains_text
from quadpend.controllers import registry
from quadpend.pipeline import build, load_scenario, make_controller, run

REPO = Path(__file__).resolve().parents[1]
SCENARIO = "lqr_hover"
RTT_GOAL_US = 50.0
RTF_GOAL = 0.5


def start(cmd: list[str]) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    line: list[str] = []
    t = threading.Thread(target=lambda: line.append(p.stdout.readline()), daemon=True)
    t.start()
    t.join(60)
    if not line or "listening on" not in line[0]:
        p.kill()
        raise SystemExit(f"{cmd[0]} did not start")
    return p, line[0].split()[-1]


def compile_c(folder: Path) -> str | None:
    cc = shutil.which("cc")
    if cc is None:
        return None
    exe = folder / "bridge_lqr"
    src = REPO / "examples" / "bridge_lqr.c"
    subprocess.run([cc, "-O2", "-ffp-contract=off", "-o", str(exe), str(src), "-lm"], check=True)
    return str(exe)


def floor_us(folder: Path, n: int) -> tuple[float, float] | None:
    """(median, p99) of the C-to-C loopback ping-pong, us (None without cc)."""
    cc = shutil.which("cc")
    if cc is None:
        return None
    exe = folder / "loopback_pingpong"
    subprocess.run([cc, "-O2", "-o", str(exe), str(REPO / "benchmarks" / "loopback_pingpong.c")], check=True)
    setup = build(load_scenario(SCENARIO))
    up = 8 + 8 + 4 + 4 + 8 + 8 * (2 * len(setup.sensors.names) + 16)  # about a MEASUREMENT frame's bytes
    out = subprocess.run([str(exe), str(n), str(up), "56"], capture_output=True, text=True, check=True).stdout.split()
    return float(out[1]), float(out[3])


def round_trips_us(address: str, n: int) -> np.ndarray:
    """Wall time of ``n`` ExternalController.step calls at the first instant of lqr_hover, us."""
    setup = build(load_scenario(SCENARIO))
    ctrl = make_controller({"type": "external", "address": address, "timeout_s": 10.0}, SCENARIO)
    from quadpend.sim.runner import Episode

    ep = Episode(setup)
    meas, ref = ep.observe()
    ctrl.reset()
    perf = time.perf_counter
    out = np.empty(n)
    for i in range(n):
        if ctrl.k >= 1000:  # (the controller's step counter is echoed; a new episode every 1000)
            ctrl.reset()
        t = perf()
        ctrl.step(meas, ref)
        out[i] = perf() - t
    ctrl.close()
    return out * 1e6


def episode_rtf(setup) -> float:
    tr = run(setup)
    assert tr.status == "ok", tr.message
    return (tr.t_s[-1]) / tr.wall_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--round-trips", type=int, default=5000)
    ap.add_argument("--save", action="store_true", help="write docs/data/bench_bridge.json")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    scn = load_scenario(SCENARIO)
    with tempfile.TemporaryDirectory() as tmp:
        gains = Path(tmp) / "lqr_hover.gains.txt"
        gains.write_text(gains_text(build(scn)))
        exe = compile_c(Path(tmp))
        procs = []
        try:
            servers = {}
            if exe:
                p, addr = start([exe, str(gains), "127.0.0.1:0"])
                procs.append(p)
                servers["C client (bridge_lqr.c)"] = addr
            p, addr = start(
                [sys.executable, "-m", "quadpend.bridge", "serve", "--controller", "lqr", "--address", "127.0.0.1:0"]
            )
            procs.append(p)
            servers["Python server (quadpend.bridge, lqr)"] = addr
            print(f"\nround trip, one ExternalController.step ({args.round_trips} in a row), us:")
            medians = {}
            table = []
            for name, addr in servers.items():
                us = round_trips_us(addr, args.round_trips)
                medians[name] = float(np.median(us))
                table.append([name, float(np.median(us)), float(np.percentile(us, 99)), float(us.max())])
                print(f"{name:42s} median {np.median(us):7.1f}  p99 {np.percentile(us, 99):7.1f}  max {us.max():8.1f}")
            floor = floor_us(Path(tmp), args.round_trips)
            if floor:
                print(f"{'floor: C to C loopback, no quadpend':42s} median {floor[0]:7.1f}  p99 {floor[1]:7.1f}")
                table.append(["floor: C to C loopback, no quadpend", floor[0], floor[1], None])
            c_addr = next(iter(servers.values()))
            inproc, bridged = [], []
            for _ in range(args.repeats):  # interleaved: both see the same machine load
                inproc.append(episode_rtf(build(scn)))
                cfg = registry.validate({"type": "external", "address": c_addr, "timeout_s": 10.0})
                ext = scn.model_copy(update={"controller": cfg})
                setup = build(ext)
                bridged.append(episode_rtf(setup))
                setup.controller.close()
            rtf_in, rtf_br = statistics.median(inproc), statistics.median(bridged)
            first = next(iter(servers))
            print(f"\nepisode {SCENARIO} (10 s simulated), real-time factor, median of {args.repeats}:")
            print(f"{'in-process LQR':42s} {rtf_in:8.1f}")
            print(f"{first + ' over the bridge':42s} {rtf_br:8.1f}")
            ratio = rtf_br / rtf_in
            rtt = medians[first]
            print(
                f"\nratios: round-trip median / goal {RTT_GOAL_US:g} us = {rtt / RTT_GOAL_US:.2f} "
                f"({'meets' if rtt <= RTT_GOAL_US else 'misses'} the goal); bridge RTF / in-process RTF = "
                f"{ratio:.2f} (goal >= {RTF_GOAL:g}: {'meets' if ratio >= RTF_GOAL else 'misses'})"
                + (f"; round trip / the machine's floor = {rtt / floor[0]:.1f}" if floor else "")
            )
            if args.save:
                save(
                    "bridge",
                    ["round trip", "median [us]", "p99 [us]", "max [us]"],
                    table,
                    command(),
                    notes={
                        "rtt_median_us": rtt,
                        "rtt_goal_us": RTT_GOAL_US,
                        "rtf_in_process": rtf_in,
                        "rtf_bridge": rtf_br,
                        "rtf_ratio": ratio,
                        "rtf_goal": RTF_GOAL,
                        "floor_median_us": floor[0] if floor else None,
                    },
                )
        finally:
            for p in procs:
                p.kill()
                p.wait()


if __name__ == "__main__":
    main()
