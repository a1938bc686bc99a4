"""The quick benchmarks still run (their numbers are not checked here: performance goals live in the
benchmarks themselves, and this machine is shared) and print every row they promise."""

import subprocess
import sys

import pytest

from helpers import REPO

#: shorter timed runs where a benchmark has them (the numbers are not checked here)
EXTRA = {"bench_env.py": ["--steps", "10"]}


@pytest.mark.parametrize(
    "script, rows",
    [
        (
            "bench_closed_loop.py",
            [
                "physics only (baseline)",
                "LQR's physics, replayed",
                "LQR, run only",
                "LQR, run + metrics + .rrd",
                "LQR at 100 Hz, run only",
                "MPC, run + metrics + .rrd",
            ],
        ),
        (
            "bench_env.py",
            [
                "runner (baseline)",
                "env ",
                "vector x2 (per env)",
                "sync x8 (baseline)",
                "native x8 ",
                "bare rollout x8 @ 10 Hz (baseline)",
                "native x8 @ 10 Hz",
                "native x8 @ 50 Hz",
            ],
        ),
        ("bench_mpc.py", ["daqp, condensed (default)", "osqp, sparse, hard first", "20 s regulation-MPC episode"]),
    ],
)
def test_a_quick_benchmark_runs_and_prints_its_rows(script, rows):
    out = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / script), "--repeats", "1", *EXTRA.get(script, [])],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "machine: " in out.stdout
    for row in rows:
        assert any(line.startswith(row) for line in out.stdout.splitlines()), (row, out.stdout)
