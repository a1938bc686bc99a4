"""Sweep engine scaling (issue 8): the same 64-run sweep serially, on a 1-worker and on a 2-worker
dask LocalCluster, in one run. Prints wall times, the 2-vs-1 speed-up (goal >= 1.6x on 2 cores) and
the engine's per-run overhead against serial execution (cluster start-up reported separately).
``--save`` writes the table to ``docs/data/bench_sweep.json`` (the docs' benchmarks page).

    python benchmarks/bench_sweep.py [--runs 64] [--duration 10] [--save]
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

from machine import command, load, machine, save, sig  # benchmarks/machine.py

from quadpend.apps import sweep

COLUMNS = ["engine", "runs per task", "wall [s]", "start-up [s]", "per run [ms]", "overhead per run [ms]"]


def spec(n_runs: int) -> sweep.SweepSpec:
    return sweep.SweepSpec(
        name="bench",
        base={},
        random=sweep.RandomSpec(
            n=n_runs,
            seed=0,
            vary_seed=True,
            axes={"x0.r": sweep.RandomAxis(uniform=(-0.03, 0.03)), "x0.x": sweep.RandomAxis(uniform=(-0.5, 0.5))},
        ),
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--save", action="store_true", help="write the table to docs/data/bench_sweep.json")
    a = ap.parse_args()
    load_start = load()
    base = {
        "name": "bench",
        "timing": {"duration_s": a.duration},
        "controller": {"type": "mpc"},
        "constraints": {"r": 0.25, "s": 0.25, "beta": 0.5, "gamma": 0.5},
    }
    runs = sweep.expand(spec(a.runs), base)
    times = {}
    with tempfile.TemporaryDirectory() as d:
        sweep.run_batch([runs[0].model_dump()])  # warm up this process (imports, model compile)
        t = time.perf_counter()
        sweep.execute(runs, sweep.Results(Path(d) / "serial"), workers=0)
        times["serial (in process)"] = (time.perf_counter() - t, 0.0)
        from dask.distributed import Client, LocalCluster

        for nw in (1, 2):
            t0 = time.perf_counter()
            cluster = LocalCluster(
                n_workers=nw,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0",
                worker_dashboard_address="127.0.0.1:0",
                silence_logs=logging.ERROR,
            )
            addr = cluster.scheduler_address
            start = time.perf_counter() - t0
            t = time.perf_counter()
            sweep.execute(runs, sweep.Results(Path(d) / f"dask{nw}"), scheduler=addr)
            times[f"dask, {nw} worker{'s' if nw > 1 else ''}"] = (time.perf_counter() - t, start)
            Client(addr).close()
            cluster.close()
    ser = times["serial (in process)"][0]
    print(f"{a.runs} runs of a {a.duration:g} s regulation-MPC episode; machine: {machine()}")
    print(
        f"{'engine':24s} {'runs/task':>9s} {'wall [s]':>9s} {'start-up [s]':>13s} {'per run [ms]':>13s} "
        f"{'overhead/run [ms]':>18s}"
    )
    rows = []
    for k, (w, s) in times.items():
        nw = 2 if "2 workers" in k else 1
        # the engine's cost per run against the serial loop: worker-seconds spent beyond the serial time
        over = (w * nw - ser) / a.runs * 1e3 if "dask" in k else None
        batch = sweep.default_batch_size(a.runs, nw)  # what execute() picks for this engine
        rows.append([k, batch, sig(w, 3), sig(s, 3) if "dask" in k else None, sig(w / a.runs * 1e3, 3), sig(over, 2)])
        print(
            f"{k:24s} {batch:9d} {w:9.2f} {s:13.2f} {w / a.runs * 1e3:13.1f} "
            + (f"{over:18.1f}" if over is not None else " " * 18)
        )
    sp = times["dask, 1 worker"][0] / times["dask, 2 workers"][0]
    status = "met" if sp >= 1.6 else "missed"
    print(f"speed-up 2 vs 1 workers: {sp:.2f}x (goal >= 1.6x: {status})")
    if a.save:
        save(
            "sweep",
            COLUMNS,
            rows,
            command(),
            {
                "runs": a.runs,
                "duration_s": a.duration,
                "load_start": load_start,
                "load_end": load(),
                "speedup_2_vs_1": sig(sp, 3),
                "speedup_goal": ">= 1.6x on 2 cores",
                "speedup_goal_status": status,
            },
        )


if __name__ == "__main__":
    main()
