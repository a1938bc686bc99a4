"""The quick benchmarks still run (their numbers are not checked here: performance goals live in the
benchmarks themselves, and this machine is shared) and print every row they promise; ``--save``
writes what they print as data (to a temporary folder: the committed data is never overwritten by a
test); and the committed data the docs' benchmarks page renders (``docs/data/bench_*.json``) has a
table's shape, a machine and a date."""

import json
import math
import os
import re
import subprocess
import sys

import pytest

from helpers import REPO

#: shorter timed runs where a benchmark has them (the numbers are not checked here)
EXTRA = {
    "bench_env.py": ["--steps", "10"],
    "bench_suite.py": ["--targets", "lqr", "--quick-only"],
    "bench_nmpc.py": ["--steps", "30"],
}

DATA = REPO / "docs" / "data"

#: the data files the benchmarks in this repository write with ``--save`` (docs/explanation/benchmarks.md)
SAVED = {
    "bench_closed_loop.py": ["closed_loop"],
    "bench_mpc.py": ["mpc"],
    "bench_nmpc.py": ["nmpc", "nmpc_qp"],
    "bench_qp.py": ["qp", "qp_accuracy"],
    "bench_adaptive.py": ["adaptive", "adaptive_error", "adaptive_closed_loop"],
    "bench_sets.py": ["sets"],
    "bench_sweep.py": ["sweep"],
    "bench_physics_step.py": ["physics_step_scenarios", "physics_step_accuracy", "physics_step_speed"],
    "bench_suite.py": ["suite"],
    "bench_bridge.py": ["bridge"],
}
COMMITTED = sorted(name for names in SAVED.values() for name in names)
#: a cell that is a number typed as text with its unit (units belong in the column name)
NUMBER_WITH_UNIT = re.compile(r"^\s*[-+]?\d[\d.,e+-]*\s*(ms|s|us|µs|x|×|%|N|m|rad|deg)\s*$")


def check_table(doc: dict, where: str) -> None:
    cols, rows = doc["columns"], doc["rows"]
    assert isinstance(cols, list) and cols and all(isinstance(c, str) and c for c in cols), where
    assert isinstance(rows, list) and rows, f"{where}: no rows"
    for i, r in enumerate(rows):
        assert isinstance(r, list) and len(r) == len(cols), f"{where}: row {i} has {len(r)} cells, {len(cols)} columns"
        for v in r:
            assert v is None or isinstance(v, (str, int, float)), (where, i, v)
            assert not (isinstance(v, float) and not math.isfinite(v)), (where, i, v)
            assert not (isinstance(v, str) and NUMBER_WITH_UNIT.match(v)), (
                f"{where}: row {i}: {v!r} is a number as text"
            )
    assert isinstance(doc["machine"], str) and "cores" in doc["machine"] and "load average" in doc["machine"], where
    assert doc["machine"].startswith(doc["system"]), where
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", doc["date"]), (where, doc["date"])
    assert doc["command"].startswith("python benchmarks/bench_"), (where, doc["command"])
    assert isinstance(doc.get("notes", {}), dict), where


@pytest.mark.parametrize("name", COMMITTED)
def test_committed_benchmark_data_is_a_table_with_its_machine_and_date(name):
    path = DATA / f"bench_{name}.json"
    assert path.exists(), f"{path} missing: run the benchmark with --save (docs/explanation/benchmarks.md)"
    check_table(json.loads(path.read_text()), path.name)


def test_the_benchmarks_page_renders_every_committed_table():
    page = (REPO / "docs" / "explanation" / "benchmarks.md").read_text()
    for name in COMMITTED:
        assert f"{{{{ table: bench_{name} }}}}" in page, name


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
            "bench_bridge.py",
            ["C client (bridge_lqr.c)  ", "Python server (quadpend.bridge", "in-process LQR", "ratios: "],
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
        ("bench_suite.py", ["lqr "]),
        ("bench_mpc.py", ["daqp, condensed (default)", "osqp, sparse, hard first", "20 s regulation-MPC episode"]),
        (
            "bench_nmpc.py",
            ["linear MPC, DAQP (baseline)", "NMPC, SQP-RTI (default)", "NMPC, IPOPT (reference)", "ratios: ", "HPIPM"],
        ),
    ],
)
def test_a_quick_benchmark_runs_and_prints_its_rows(script, rows, tmp_path):
    """Those with ``--save`` also write their table, to ``QUADPEND_BENCH_DATA`` (a temporary folder)."""
    saves = SAVED.get(script, [])
    committed = {p: p.read_bytes() for p in DATA.glob("bench_*.json")}
    env = {**os.environ, "QUADPEND_BENCH_DATA": str(tmp_path)}
    out = subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / script),
            "--repeats",
            "1",
            *EXTRA.get(script, []),
            *(["--save"] if saves else []),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
        env=env,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "machine: " in out.stdout
    lines = out.stdout.splitlines()
    for row in rows:
        assert any(line.startswith(row) for line in lines), (row, out.stdout)
    for name in saves:
        doc = json.loads((tmp_path / f"bench_{name}.json").read_text())
        check_table(doc, name)
        assert "--repeats 1 " in doc["command"] and doc["command"].endswith(" --save")
        for r in doc["rows"]:  # the rows it printed
            assert any(line.startswith(r[0]) for line in lines), (r[0], out.stdout)
    assert {p: p.read_bytes() for p in DATA.glob("bench_*.json")} == committed, "a test overwrote the committed data"


def test_save_writes_numbers_refuses_ragged_rows_and_honours_the_data_folder(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    import machine
    import numpy as np

    monkeypatch.setenv("QUADPEND_BENCH_DATA", str(tmp_path))
    path = machine.save(
        "t", ["case", "time [ms]", "n"], [["a", np.float64(1.23456), np.int64(3)], ["b", float("nan"), 4]], "python x"
    )
    with open(path) as f:
        doc = json.load(f)
    assert path == str(tmp_path / "bench_t.json")
    assert doc["rows"] == [["a", 1.23456, 3], ["b", None, 4]]
    assert machine.sig(1.23456, 3) == 1.23 and machine.sig(0.000123456, 2) == 0.00012 and machine.sig(7) == 7
    with pytest.raises(ValueError, match="3 cells"):
        machine.save("t", ["case", "time [ms]", "n"], [["a", 1.0]], "python x")
