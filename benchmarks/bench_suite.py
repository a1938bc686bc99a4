"""``quadpend bench``'s budget (issue 27): the wall time of ``--quick`` and of the full v1 suite for
one target each, from an empty output folder (every run executed, the compute task included), on
the default local cluster (one worker per core), as a fraction of the budget (60 s and 15 min on 2
cores). The LQR is timed the same way in the same run, as the baseline the others are a ratio of.

    python benchmarks/bench_suite.py [--targets lqr mpc output_mpc adaptive_mpc] [--save]

``--save`` writes ``docs/data/bench_suite.json`` (the docs' bench page renders it).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import tempfile
import time
from pathlib import Path

from machine import command as command_line  # benchmarks/machine.py
from machine import machine, save

from quadpend.apps.bench import command
from quadpend.apps.bench.suite import load_suite, resolve_suite

BUDGET_S = {"quick": 60.0, "full": 15 * 60.0}


def _time(target: str, quick: bool, folder: Path, workers: int | None) -> float:
    t = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        code = command.main([target], "v1", str(folder), quick=quick, workers=workers, quiet=True)
    if code:
        raise SystemExit(f"quadpend bench {target} exited {code}")
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--targets", nargs="+", default=["lqr", "mpc", "output_mpc", "adaptive_mpc"])
    ap.add_argument("--workers", type=int, default=None, help="local workers (default: one per core)")
    ap.add_argument("--repeats", type=int, default=1, help="(one timing per target and mode; kept for the test runner)")
    ap.add_argument("--quick-only", action="store_true", help="only --quick (a test of this script)")
    ap.add_argument("--save", action="store_true", help="write docs/data/bench_suite.json")
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    runs = {m: load_suite(resolve_suite("v1"), quick=m == "quick").n_runs() for m in BUDGET_S}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for target in a.targets:
            row = {"target": target}
            for mode in BUDGET_S:
                if a.quick_only and mode == "full":
                    row["full_s"] = row["full_of_budget"] = float("nan")
                    continue
                s = _time(target, mode == "quick", Path(tmp) / f"{target}-{mode}", a.workers)
                row[f"{mode}_s"] = round(s, 1)
                row[f"{mode}_of_budget"] = round(s / BUDGET_S[mode], 3)
            rows.append(row)
    base = rows[0]
    for r in rows:
        r["full_vs_first"] = (
            round(r["full_s"] / base["full_s"], 2) if base["full_s"] == base["full_s"] else float("nan")
        )
    load1 = os.getloadavg()[0]
    print(
        f"bench v1 ({runs['quick']} runs per target with --quick, {runs['full']} full), from empty folders; "
        f"machine: {machine()}; load average {load0:.1f} at the start, {load1:.1f} at the end"
    )
    print(
        f"{'target':14s} {'--quick [s]':>12s} {'of 60 s':>8s} {'full [s]':>9s} {'of 15 min':>10s} {'vs ' + base['target']:>8s}"
    )
    for r in rows:
        print(
            f"{r['target']:14s} {r['quick_s']:12.1f} {r['quick_of_budget']:8.2f} {r['full_s']:9.1f} "
            f"{r['full_of_budget']:10.3f} {r['full_vs_first']:7.2f}x"
        )
    if a.save:
        save(
            "suite",
            ["target", "--quick [s]", "of 60 s", "full suite [s]", "of 15 min"],
            [[r["target"], r["quick_s"], r["quick_of_budget"], r["full_s"], r["full_of_budget"]] for r in rows],
            command_line(),
            notes={
                "runs_per_target": runs,
                "load_average_1min": {"start": round(load0, 2), "end": round(load1, 2)},
                "max_quick_s": max(r["quick_s"] for r in rows),
                "max_full_s": max(r["full_s"] for r in rows),
            },
        )


if __name__ == "__main__":
    main()
