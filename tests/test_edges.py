"""The edges a stranger touches first (issue 25), tried as a stranger's files and folders would be:
links planted in ``--out``, two writers on one output, size bombs, crafted cache entries, plug-ins
from the standard library, a silent viewer, and bad values. Each case is exit 2 with one line (or,
for a planted link at a file's name, the link replaced and its target untouched), and nothing is
written outside ``--out``. The docs' limits page lists each class, its rule and its test here."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from helpers import REPO, cli, cli_in_process, write_yaml

SHORT = {"name": "short", "timing": {"duration_s": 0.5}, "x0": {"r": 0.01, "x": 0.1}}


def _exit2(p, *words):
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    for w in words:
        assert w in p.stderr, (w, p.stderr)


def _outside(tmp_path: Path) -> Path:
    victim = tmp_path / "outside" / "victim.txt"
    victim.parent.mkdir(parents=True, exist_ok=True)
    victim.write_text("precious\n")
    return victim


# ---- 1. links ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["short.metrics.json", "short.rrd"])
def test_a_link_planted_at_a_runs_file_is_replaced_not_followed(tmp_path, capsys, name):
    victim = _outside(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / name).symlink_to(victim)
    p = cli_in_process(capsys, "run", str(write_yaml(tmp_path, SHORT)), "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert victim.read_text() == "precious\n"
    assert not (out / name).is_symlink() and (out / name).stat().st_size > 100
    assert json.loads((out / "short.metrics.json").read_text())["status"] == "ok"


def test_an_out_folder_that_is_a_link_is_refused_before_anything_runs(tmp_path, capsys):
    (tmp_path / "real").mkdir()
    (tmp_path / "out").symlink_to(tmp_path / "real")
    _exit2(
        cli_in_process(capsys, "run", str(write_yaml(tmp_path, SHORT)), "--out", str(tmp_path / "out")),
        "is a symbolic link",
    )
    assert list((tmp_path / "real").iterdir()) == []


def test_the_api_refuses_a_linked_folder_too(tmp_path):
    import quadpend
    from quadpend.core.fsio import OutputError

    (tmp_path / "real").mkdir()
    (tmp_path / "out").symlink_to(tmp_path / "real")
    res = quadpend.simulate(SHORT)
    with pytest.raises(OutputError, match="symbolic link"):
        res.save(tmp_path / "out")
    assert list((tmp_path / "real").iterdir()) == []


SWEEP = {"name": "tiny", "base": SHORT, "grid": {"x0.x": [0.05, 0.1]}}


@pytest.mark.parametrize("plant", ["table", "old_tmp", "recordings", "sweep_folder"])
def test_links_in_a_sweeps_folder_are_never_followed(tmp_path, capsys, plant):
    victim = _outside(tmp_path)
    out = tmp_path / "out"
    folder = out / "tiny"
    folder.mkdir(parents=True)
    args = ["sweep", str(write_yaml(tmp_path, SWEEP, "tiny.yaml")), "--out", str(out), "--workers", "0", "--quiet"]
    if plant == "table":
        (folder / "results.parquet").symlink_to(victim)
        _exit2(cli_in_process(capsys, *args), "results.parquet", "symbolic link")
    elif plant == "old_tmp":  # the fixed temporary name of earlier versions
        (folder / "results.parquet.tmp").symlink_to(victim)
        assert cli_in_process(capsys, *args).returncode == 0
        assert len(__import__("pyarrow.parquet").parquet.read_table(folder / "results.parquet")) == 2
    elif plant == "recordings":
        (tmp_path / "elsewhere").mkdir()
        (folder / "recordings").symlink_to(tmp_path / "elsewhere")
        _exit2(cli_in_process(capsys, *args, "--record"), "recordings", "symbolic link")
        assert list((tmp_path / "elsewhere").iterdir()) == []
    else:
        folder.rmdir()
        (tmp_path / "elsewhere").mkdir()
        folder.symlink_to(tmp_path / "elsewhere")
        _exit2(cli_in_process(capsys, *args), "symbolic link")
        assert list((tmp_path / "elsewhere").iterdir()) == []
    assert victim.read_text() == "precious\n"


def test_a_folder_where_a_file_goes_is_refused_before_the_run(tmp_path, capsys):
    out = tmp_path / "out"
    (out / "short.rrd").mkdir(parents=True)
    _exit2(
        cli_in_process(capsys, "run", str(write_yaml(tmp_path, SHORT)), "--out", str(out)), "short.rrd", "is a folder"
    )
    assert not (out / "short.metrics.json").exists()


# ---- 2. two writers on one output -------------------------------------------------------------------
def _spawn(*args: str, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.Popen(
        [sys.executable, "-m", "quadpend", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_two_sweeps_of_one_name_on_one_folder_keep_every_row(tmp_path):
    """Two processes, each a sweep named ``shared`` with its own 6 runs, batch size 1, started together:
    both finish and the table holds all 12 rows (it kept 8 of 16 and one process crashed before)."""
    specs = []
    for i, xs in enumerate(([0.01, 0.02, 0.03, 0.04, 0.05, 0.06], [0.11, 0.12, 0.13, 0.14, 0.15, 0.16])):
        specs.append(
            write_yaml(
                tmp_path,
                {
                    "name": "shared",
                    "base": {**SHORT, "timing": {"duration_s": 0.3}},
                    "batch_size": 1,
                    "grid": {"x0.x": xs},
                },
                f"s{i}.yaml",
            )
        )
    procs = [_spawn("sweep", str(s), "--out", "out", "--workers", "0", "--quiet", cwd=tmp_path) for s in specs]
    for p in procs:
        _, err = p.communicate(timeout=240)
        assert p.returncode == 0, err
    import pyarrow.parquet as pq

    rows = pq.read_table(tmp_path / "out" / "shared" / "results.parquet").to_pylist()
    assert len(rows) == 12 and len({r["run_id"] for r in rows}) == 12
    assert sorted(r["axis:x0.x"] for r in rows) == pytest.approx(
        sorted([0.01 * k for k in range(1, 7)] + [0.1 + 0.01 * k for k in range(1, 7)])
    )


def _recorded_scenario(rrd: Path) -> dict:
    from rerun.chunk import RrdReader

    for chunk in RrdReader(str(rrd)).store().stream():
        if chunk.entity_path == "/meta/scenario":
            batch = chunk.to_record_batch()
            col = next(c for c in batch.schema.names if c.startswith("TextDocument:text"))
            text = batch.column(col).to_pylist()[0][0]
            return yaml.safe_load("\n".join(ln for ln in text.splitlines() if not ln.startswith("```")))
    raise AssertionError("no meta/scenario in the recording")


def test_two_runs_of_one_scenario_at_once_leave_a_pair_from_one_run(tmp_path):
    """Two seeds of one scenario saved to one folder at the same time, three times over: the metrics
    file and the recording always come from the same run (the seed in both agrees)."""
    scn = write_yaml(tmp_path, {**SHORT, "sensors": {"noise_std": 0.001}, "metrics": {"settling_floor": 0.01}})
    for _ in range(3):
        procs = [_spawn("run", str(scn), "--out", "out", "--seed", str(s), "--quiet", cwd=tmp_path) for s in (1, 2)]
        for p in procs:
            _, err = p.communicate(timeout=240)
            assert p.returncode == 0, err
        m = json.loads((tmp_path / "out" / "short.metrics.json").read_text())
        assert _recorded_scenario(tmp_path / "out" / "short.rrd")["seed"] == m["seed"] in (1, 2)
    leftovers = [p.name for p in (tmp_path / "out").iterdir() if ".tmp" in p.name]
    assert leftovers == []


# ---- 3. sizes before allocation ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "spec, words",
    [
        (
            {
                "grid": {
                    f"x0.{s}": [0.001 * i for i in range(24)] for s in ("x", "y", "z", "r", "s", "xdot", "ydot", "zdot")
                }
            },
            ["expands to 1.101e+11 runs", "at most 20000"],
        ),
        ({"repeat": 1000000000}, ["1e+09 runs"]),
        ({"repeat": 1e9}, ["repeat", "integer"]),
        ({"random": {"n": 1000000000, "axes": {"x0.x": {"uniform": [0, 0.1]}}}}, ["1e+09 runs"]),
        ({"grid": {"x0.x": [0.0] * 10001}}, ["a list of 10001 items", "at most 10000"]),
    ],
)
def test_a_sweep_too_big_is_refused_from_its_arithmetic_at_once(tmp_path, capsys, spec, words):
    t0 = time.perf_counter()
    p = cli_in_process(
        capsys,
        "sweep",
        str(write_yaml(tmp_path, {"name": "big", "base": SHORT, **spec})),
        "--out",
        str(tmp_path / "o"),
        "--workers",
        "0",
    )
    _exit2(p, *words)
    assert time.perf_counter() - t0 < 20 and not (tmp_path / "o").exists()


def test_a_robustness_spec_too_big_is_refused_before_it_is_resolved(tmp_path, capsys):
    spec = {
        "name": "big",
        "base": SHORT,
        "seeds": 10000,
        "controllers": {f"c{i}": {"controller": {"type": "lqr"}} for i in range(3)},
        "axes": {"m": {"path": "model.plant_scale.vehicle_mass_kg", "levels": [1.0, 1.1]}},
    }
    t0 = time.perf_counter()
    _exit2(
        cli_in_process(capsys, "robustness", str(write_yaml(tmp_path, spec)), "--out", str(tmp_path / "o")),
        "60000 runs",
        "at most 20000",
    )
    assert time.perf_counter() - t0 < 20


def _nested(depth: int) -> str:
    return "[" * depth + "1" + "]" * depth


@pytest.mark.parametrize("where", ["scenario", "base", "axis"])
def test_deep_nesting_is_one_line_not_a_recursion_error(tmp_path, capsys, where):
    if where == "scenario":
        text, cmd, line = f"name: deep\nx0: {_nested(500)}\n", "run", 2
    elif where == "base":
        text, cmd, line = f"name: deep\nbase: {{x0: {_nested(500)}}}\ngrid: {{x0.x: [0.1]}}\n", "sweep", 2
    else:
        text, cmd, line = f"name: deep\nbase: lqr_hover\ngrid: {{x0.x: [{_nested(500)}]}}\n", "sweep", 3
    f = tmp_path / "deep.yaml"
    f.write_text(text)
    _exit2(
        cli_in_process(capsys, cmd, str(f), "--out", str(tmp_path / "o")),
        "nested more than 32 levels",
        f"deep.yaml:{line}:",
    )


def test_a_huge_file_and_thousands_of_gusts_are_refused_at_once(tmp_path, capsys):
    big = tmp_path / "big.yaml"
    big.write_text("name: big\ndescription: " + "x" * (50 * 2**20) + "\n")
    _exit2(
        cli_in_process(capsys, "run", str(big), "--out", str(tmp_path / "o")),
        f"{big.stat().st_size} bytes",
        "at most 1048576",
    )
    gusts = [{"type": "gust", "std_N": {"x": 0.01}} for _ in range(20000)]
    _exit2(
        cli_in_process(
            capsys, "run", str(write_yaml(tmp_path, {**SHORT, "disturbances": gusts})), "--out", str(tmp_path / "o")
        ),
        "a list of 20000 items",
    )
    _exit2(
        cli_in_process(
            capsys,
            "run",
            str(write_yaml(tmp_path, {**SHORT, "disturbances": gusts[:65]})),
            "--out",
            str(tmp_path / "o"),
        ),
        "disturbances",
        "at most 64",
    )
    # (no wall-clock bound here: the machine is shared. The file is refused on its size before it is
    # read, the list by the composer's count before anything is built; the suite's timeout catches a hang)


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"timing": {"duration_s": 20000.0}}, "timing.duration_s"),  # 1e7 physics steps (13 GB)
        ({"timing": {"duration_s": 4000.0, "ctrl_dt_s": 0.002}}, "timing.ctrl_dt_s"),  # an MPC at every physics step
        (
            {"timing": {"duration_s": 6000.0}, "recording": {"rate_hz": 500}},
            "recording.rate_hz",
        ),  # 3e6 recorded samples
    ],
)
def test_a_run_too_big_for_memory_is_refused_naming_what_takes_it(changes, field, capsys, tmp_path):
    d = {**SHORT, **changes, "controller": {"type": "mpc", "horizon": 5}}
    _exit2(
        cli_in_process(capsys, "run", str(write_yaml(tmp_path, d)), "--out", str(tmp_path / "o")),
        f"{field}: the run would need about",
        "at most 6 GiB per run",
    )


def _script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("controller, ctrl_dt_s, rate_hz", [("lqr", 0.1, 500.0), ("output_mpc", 0.01, 50.0)])
def test_the_memory_estimate_bounds_what_a_run_takes(controller, ctrl_dt_s, rate_hz):
    """The caps are derived from measured bytes per step (scripts/measure_memory.py): here a run's
    peak resident memory (a fresh process, after a warm-up run) stays under the estimate, and the
    estimate is no more than 3x it."""
    from quadpend.sim import budget

    base = (
        {"controller": {"type": "lqr"}}
        if controller == "lqr"
        else yaml.safe_load((REPO / "scenarios/paper/fig11_output_mpc_realistic_noise.yaml").read_text())
    )
    d = {
        **base,
        "name": "mem",
        "timing": {"duration_s": 40.0, "ctrl_dt_s": ctrl_dt_s},
        "recording": {"rate_hz": rate_hz},
    }
    d.pop("expect", None)
    got = _script("measure_memory").measure(d, record=True)
    assert got["status"] == "ok"
    est = budget.run_bytes(got["n_phys"], got["n_ctrl"], got["n_rec"])
    assert got["bytes"] <= est <= 3 * got["bytes"], (got, est)


# ---- 4. plug-ins -------------------------------------------------------------------------------------
def test_every_top_level_stdlib_module_is_refused_and_never_imported():
    """By where a module lives (the interpreter's stdlib folders), not by a list of names: CPython's
    own ``test`` package (which starts a test suite when imported) is refused with every other."""
    code = textwrap.dedent("""
        import os, sys, sysconfig
        from quadpend.controllers import registry
        registry.get("lqr")  # the shipped controllers (and what they import) first
        names = set()
        for d in {sysconfig.get_paths()["stdlib"], sysconfig.get_paths()["platstdlib"]}:
            for n in os.listdir(d):
                stem = n.split(".")[0]
                is_module = n.endswith(".py") or os.path.isfile(os.path.join(d, n, "__init__.py"))
                if stem.isidentifier() and not stem.startswith("_") and is_module:
                    names.add(stem)
        lib = os.path.join(sysconfig.get_paths()["stdlib"], "lib-dynload")
        names |= {n.split(".")[0] for n in os.listdir(lib) if not n.startswith("_")}
        names |= {n for n in sys.builtin_module_names if not n.startswith("_")}
        before = set(sys.modules)
        bad = []
        for n in sorted(names):
            try:
                registry.get(f"{n}.sub:Ctrl")
                bad.append((n, "accepted"))
            except registry.UnknownControllerError as e:
                if "standard-library" not in str(e):
                    bad.append((n, str(e)))
        imported = sorted(m for m in set(sys.modules) - before if m.split(".")[0] in names)
        print(len(names), bad, imported)
    """)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/")
    assert p.returncode == 0, p.stderr
    count, rest = p.stdout.split(" ", 1)
    assert int(count) > 150 and rest.strip() == "[] []", p.stdout
    assert "test" in p.stdout or int(count) > 150


def test_the_stdlib_test_package_is_refused_from_a_scenario(tmp_path, capsys):
    _exit2(
        cli_in_process(
            capsys,
            "run",
            str(write_yaml(tmp_path, {**SHORT, "controller": {"type": "test.support:X"}})),
            "--out",
            str(tmp_path / "o"),
        ),
        "standard-library modules are not controllers",
    )
    assert "test.support" not in sys.modules


# ---- 5. the X_f cache ---------------------------------------------------------------------------------
def _entry(tmp_path: Path) -> tuple[Path, dict]:
    files = list((tmp_path / "sets").glob("xf-*.json"))
    assert len(files) == 1
    return files[0], json.loads(files[0].read_text())


CRAFTED = {
    "huge_claim": lambda d: {**d, "H": [[0.0] * 16] * 0, "h": [], "n_inequalities_after": 10**12},
    "wrong_shape": lambda d: {**d, "H": [row[:15] for row in d["H"]]},
    "nan": lambda d: {**d, "h": [float("nan"), *d["h"][1:]]},
    "strings": lambda d: {**d, "H": [["a"] * 16 for _ in d["H"]]},
    "empty": lambda d: {**d, "H": [], "h": [], "n_inequalities_after": 0},
    "bools": lambda d: {**d, "h": [True] * len(d["h"])},
    "negative_h": lambda d: {**d, "h": [-1.0] * len(d["h"]), "digest": d["digest"]},
    "tampered": lambda d: {**d, "h": [v * 2 for v in d["h"]]},  # well-formed, but the digest no longer matches
    "not_json": lambda d: "{" * 100000,
    "nested": lambda d: "[" * 100000 + "]" * 100000,
}


@pytest.fixture(scope="module")
def fig4_design():
    from quadpend.apps.analysis import Design
    from quadpend.pipeline import build, load_scenario

    scn = load_scenario("paper/fig4_mpc_outside_xf")
    setup = build(scn, "fig4")
    return Design.from_context(scn.controller, setup.context)


@pytest.mark.parametrize("kind", sorted(CRAFTED))
def test_a_crafted_cache_entry_is_recomputed(tmp_path, monkeypatch, fig4_design, kind):
    monkeypatch.setenv("QUADPEND_CACHE", str(tmp_path))
    first = fig4_design.terminal_set()
    entry, doc = _entry(tmp_path)
    bad = CRAFTED[kind](doc)
    entry.write_text(bad if isinstance(bad, str) else json.dumps(bad))
    again = fig4_design.terminal_set()
    assert again.info["cached"] is False and np.array_equal(again.H, first.H) and np.array_equal(again.h, first.h)
    assert fig4_design.terminal_set().info["cached"] is True  # the entry was rewritten intact


def test_a_cache_entry_that_is_a_link_or_a_cache_folder_that_is_a_file_costs_only_the_caching(
    tmp_path, monkeypatch, fig4_design
):
    monkeypatch.setenv("QUADPEND_CACHE", str(tmp_path))
    first = fig4_design.terminal_set()
    entry, _ = _entry(tmp_path)
    victim = _outside(tmp_path)
    entry.unlink()
    entry.symlink_to(victim)
    again = fig4_design.terminal_set()
    assert again.info["cached"] is False and victim.read_text() == "precious\n" and not entry.is_symlink()
    monkeypatch.setenv("QUADPEND_CACHE", str(victim))  # the cache folder's parent is a file
    third = fig4_design.terminal_set()
    assert np.array_equal(third.H, first.H) and "cache_error" in third.info and victim.read_text() == "precious\n"


def test_a_terabyte_npz_of_the_old_layout_is_never_read(tmp_path, monkeypatch, fig4_design):
    """Entries of the old layout (.npz with a header claiming terabytes) are ignored: the cache reads
    only its own checked JSON."""
    monkeypatch.setenv("QUADPEND_CACHE", str(tmp_path))
    fig4_design.terminal_set()
    entry, _ = _entry(tmp_path)
    npz = entry.with_suffix(".npz")
    header = b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000,), }"
    npz.write_bytes(header + b" " * (128 - len(header) - 1) + b"\n")
    assert fig4_design.terminal_set().info["cached"] is True


# ---- 6. the network ----------------------------------------------------------------------------------
def test_a_listener_that_never_answers_is_exit_2_within_seconds(tmp_path):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    port = srv.getsockname()[1]
    held = []
    stop = threading.Event()

    def accept():
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                pass

    t = threading.Thread(target=accept, daemon=True)
    t.start()
    try:
        t0 = time.perf_counter()
        p = cli(
            "run",
            str(write_yaml(tmp_path, SHORT)),
            "--connect",
            f"rerun+http://127.0.0.1:{port}/proxy",
            "--out",
            str(tmp_path / "o"),
            timeout=60,
        )
        _exit2(p, "does not answer as a Rerun gRPC server")
        assert time.perf_counter() - t0 < 30 and held
    finally:
        stop.set()
        srv.close()


@pytest.mark.parametrize("payload", [b"", bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])])  # silent; its SETTINGS, then silent
def test_a_viewer_that_answers_its_settings_and_then_nothing_is_exit_2(tmp_path, payload):
    srv, stop = _silent_listener(payload)
    try:
        t0 = time.perf_counter()
        p = cli(
            "run",
            str(write_yaml(tmp_path, SHORT)),
            "--connect",
            f"rerun+http://127.0.0.1:{srv.getsockname()[1]}/proxy",
            "--out",
            str(tmp_path / "o"),
            timeout=60,
        )
        _exit2(p, "does not answer as a Rerun gRPC server")
        assert time.perf_counter() - t0 < 30
    finally:
        stop.set()
        srv.close()


@pytest.mark.parametrize(
    "url, words",
    [
        ("", "--connect needs a URL"),
        ("  ", "--connect needs a URL"),
        ("http://x/proxy", "not a Rerun gRPC URL"),
        ("rerun+http://127.0.0.1:99999/proxy", "bad port"),
    ],
)
def test_bad_connect_urls(tmp_path, capsys, url, words):
    _exit2(
        cli_in_process(capsys, "run", str(write_yaml(tmp_path, SHORT)), "--connect", url, "--out", str(tmp_path / "o")),
        words,
    )


# ---- 7. bad values -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "spec, words",
    [
        ({"random": {"n": 3, "axes": {"x0.x": {"uniform": [float("nan"), 1.0]}}}}, ["finite"]),
        ({"random": {"n": 3, "axes": {"x0.x": {"normal": [0.0, float("inf")]}}}}, ["finite"]),
        ({"random": {"n": 3, "axes": {"x0.x": {"uniform": [1.0, 0.0]}}}}, ["low <= high"]),
        ({"random": {"n": 3, "axes": {"x0.x": {"uniform": [-1e308, 1e308]}}}}, ["too far apart"]),
        ({"random": {"n": 3, "seed": -1, "axes": {"x0.x": {"uniform": [0.0, 1.0]}}}}, ["random.seed"]),
        ({"random": {"n": 3, "seed": 10**30, "axes": {"x0.x": {"uniform": [0.0, 1.0]}}}}, ["random.seed"]),
        ({"grid": {"": [1, 2]}}, ["not a dotted path"]),
        ({"grid": {"x0..x": [1, 2]}}, ["not a dotted path"]),
        ({"name": "abc\n"}, ["name"]),
        ({"name": "../x"}, ["name"]),
    ],
)
def test_bad_sweep_values_exit_2(tmp_path, capsys, spec, words):
    d = {"name": "bad", "base": SHORT, "grid": {"x0.x": [0.1]}, **spec}
    p = cli_in_process(capsys, "sweep", str(write_yaml(tmp_path, d)), "--out", str(tmp_path / "o"), "--workers", "0")
    _exit2(p, *words)
    assert not (tmp_path / "o").exists()


def test_a_results_table_that_cannot_be_resumed_is_refused_before_any_run(tmp_path, capsys):
    import pyarrow as pa
    import pyarrow.parquet as pq

    spec = write_yaml(tmp_path, {"name": "t", "base": SHORT, "grid": {"x0.x": [0.1]}})
    folder = tmp_path / "o" / "t"
    folder.mkdir(parents=True)
    for table, words in (
        (pa.table({"status": ["ok"]}), "no run_id"),
        (pa.table({"run_id": ["zz"]}), "run_id 'zz'"),
        (pa.table({"run_id": [7]}), "run_id 7"),
    ):
        pq.write_table(table, folder / "results.parquet")
        t0 = time.perf_counter()
        _exit2(cli_in_process(capsys, "sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "0"), words)
        assert time.perf_counter() - t0 < 15
    (folder / "results.parquet").unlink()
    (folder / "results.parquet").mkdir()
    _exit2(cli_in_process(capsys, "sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "0"), "not a file")


@pytest.mark.parametrize(
    "text, words",
    [
        ("name: x\nseed: " + "9" * 5000 + "\n", ["scn.yaml:2: seed: invalid YAML: an integer of 5000 characters"]),
        ("name: x\ntiming:\n  duration_s: " + "9" * 5000 + "\n", ["scn.yaml:3: timing.duration_s"]),
        ("name: x\nseed: " + "9" * 4000 + "\n", ["seed"]),
        ("name: x\nx0: {x: " + "9" * 4000 + "}\n", ["x0.x"]),
        ('name: "a\\ud800b"\n', ["name", "unprintable"]),
        ('name: "abc\\n"\n', ["name", "unprintable"]),
        ('name: "abc\\0"\n', ["name"]),
        ("name: " + "a" * 101 + "\n", ["name", "at most 100"]),
        ("\ufeffname: bom\nx0: {x: 0.1}\ntiming: {duration_s: 0.2}\nfoo: 1\n", ["foo", "Extra inputs"]),
        ("name: x\ncontroller: !!python/object:os.system {}\n", ["invalid YAML"]),
        ("name: x\nrecording: {rate_hz: 333}\n", ["recording.rate_hz", "does not divide", "250 or 500 Hz"]),
    ],
)
def test_bad_scenario_values_exit_2(tmp_path, capsys, text, words):
    f = tmp_path / "scn.yaml"
    f.write_text(text, encoding="utf-8", errors="surrogatepass")
    _exit2(cli_in_process(capsys, "run", str(f), "--out", str(tmp_path / "o")), *words)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("stem", ["..", ".", "back\\slash", "a" * 240, "trailing ", "x\n", " "])
def test_a_file_name_that_cannot_name_a_run_asks_for_a_name(tmp_path, capsys, stem):
    f = tmp_path / f"{stem}.yaml"
    f.write_text(yaml.safe_dump({k: v for k, v in SHORT.items() if k != "name"}))
    _exit2(cli_in_process(capsys, "run", str(f), "--out", str(tmp_path / "o")), "give the scenario a name:")


@pytest.mark.parametrize(
    "out, words", [("a\0b", "NUL"), ("x" * 300, "at most 255"), ("/".join(["d"] * 2100), "at most 4096")]
)
def test_bad_out_paths(tmp_path, capsys, out, words):
    _exit2(cli_in_process(capsys, "run", str(write_yaml(tmp_path, SHORT)), "--out", out), words)


def test_analysis_and_report_outputs_that_are_files_or_odd_arguments(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    _exit2(
        cli_in_process(
            capsys,
            "analyze",
            "xn",
            "paper/fig4_mpc_outside_xf",
            "--slice",
            "r,rdot",
            "--grid",
            "3",
            "--out",
            str(blocker),
        ),
        "not a folder",
    )
    _exit2(cli_in_process(capsys, "report", "--quick", "--out", str(blocker)), "not a folder")
    for grid in ("0", "1", "-5", "100000", "1e3", "9" * 50):
        _exit2(
            cli_in_process(capsys, "analyze", "xn", "paper/fig4_mpc_outside_xf", "--slice", "r,rdot", "--grid", grid),
            "--grid",
            "from 2 to 200",
        )
    _exit2(
        cli_in_process(capsys, "analyze", "xn", "paper/fig4_mpc_outside_xf", "--slice", "r,r"), "two different states"
    )
    for args in (["run", "--bogus"], ["sweep"], ["run", "--workers", "3"], ["robustness", "x", "--workers", "-1"]):
        p = cli_in_process(capsys, *args)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "usage:" not in p.stderr, p.stderr


def test_matplotlib_writes_only_into_quadpends_cache(tmp_path):
    """A figure (here X_N's slice) with an empty HOME and QUADPEND_CACHE set: nothing appears in HOME."""
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("MPLCONFIGDIR", "XDG_CACHE_HOME", "XDG_CONFIG_HOME")}
    env.update(HOME=str(home), QUADPEND_CACHE=str(tmp_path / "cache"), PYTHONWARNINGS="ignore")
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "quadpend",
            "analyze",
            "xn",
            "paper/fig4_mpc_outside_xf",
            "--slice",
            "r,rdot",
            "--grid",
            "3",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    assert list(home.iterdir()) == [] and (tmp_path / "cache" / "matplotlib").is_dir()
    assert sorted(f.name for f in (tmp_path / "o").iterdir() if not f.name.startswith(".")) == [
        "fig4_mpc_outside_xf.xn_r_rdot.npz",
        "fig4_mpc_outside_xf.xn_r_rdot.png",
        "fig4_mpc_outside_xf.xn_r_rdot.rrd",
    ]


# ---- the recording rate ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "hz, ok",
    [(500.0, True), (250.0, True), (500 / 3, True), (12.5, True), (333.0, False), (7.0, False), (499.0, False)],
)
def test_a_recording_rate_must_divide_the_physics_rate(hz, ok):
    from quadpend.pipeline import build, load_scenario
    from quadpend.sim.scenario import ScenarioError

    scn = load_scenario({**SHORT, "recording": {"rate_hz": hz}})
    if ok:
        assert build(scn).steps_per_record == round(500 / hz)
    else:
        with pytest.raises(ScenarioError, match=r"recording\.rate_hz: .* does not divide the physics rate 500 Hz"):
            build(scn)


# ---- the table in the docs ---------------------------------------------------------------------------
def test_the_limits_page_names_real_tests():
    mod = _script("edges_table")
    assert mod.render().count("\n| ") >= 20  # (the page the docs build from it)
    here = Path(__file__).read_text()
    for _, _, tests in mod.rows():
        for t in (x.strip() for x in tests.split(",")):
            if "::" in t:
                path, name = t.split("::")
                assert f"def {name}(" in (REPO / path).read_text(), t
            else:
                assert f"def {t}(" in here, t


# ---- found by the independent audit (issue 25) ---------------------------------------------------------
def _silent_listener(payload: bytes = b""):
    """A loopback listener that accepts, sends ``payload`` (nothing: silent) and never answers again."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    held, stop = [], threading.Event()

    def accept():
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                conn = srv.accept()[0]
                held.append(conn)
                if payload:
                    conn.sendall(payload)
            except OSError:
                pass

    threading.Thread(target=accept, daemon=True).start()
    return srv, stop


@pytest.mark.parametrize(
    "address, payload, words",
    [
        (None, b"", "does not answer as a dask scheduler"),
        (None, b"\xff" * 64, "does not answer as a dask scheduler"),  # dask would try to allocate 8 EiB for it
        ("tcp://", b"", "not an address"),
        ("garbage", b"", "not an address"),
        ("tcp://127.0.0.1:1", b"", "cannot reach"),
        ("tcp://" + "a" * 400 + ":1", b"", "at most 300"),
    ],
)
def test_a_scheduler_that_is_not_one_is_exit_2_within_seconds(tmp_path, capsys, address, payload, words):
    srv, stop = _silent_listener(payload)
    try:
        addr = address or f"tcp://127.0.0.1:{srv.getsockname()[1]}"
        t0 = time.perf_counter()
        p = cli_in_process(
            capsys,
            "sweep",
            str(write_yaml(tmp_path, SWEEP)),
            "--out",
            str(tmp_path / "o"),
            "--scheduler",
            addr,
            "--quiet",
        )
        _exit2(p, words)
        assert time.perf_counter() - t0 < 20
    finally:
        stop.set()
        srv.close()


def test_too_many_workers_and_long_urls_and_fifos_are_one_line(tmp_path, capsys):
    spec = str(write_yaml(tmp_path, SWEEP))
    _exit2(cli_in_process(capsys, "sweep", spec, "--workers", "100000"), "4 per core")
    _exit2(cli_in_process(capsys, "run", spec, "--connect", "rerun+http://" + "a" * 100000 + "/proxy"), "at most 300")
    _exit2(
        cli_in_process(
            capsys,
            "run",
            spec,
            "--connect",
            "rerun+http://" + "a" * 100 + ".x:9876/proxy",
            "--out",
            str(tmp_path / "o"),
        ),
        "no Rerun viewer",
    )
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    t0 = time.perf_counter()
    _exit2(cli_in_process(capsys, "run", str(fifo), "--out", str(tmp_path / "o")), "not a regular file")
    _exit2(cli_in_process(capsys, "sweep", str(fifo), "--out", str(tmp_path / "o")), "not a regular file")
    big_map = "name: x\nx0:\n" + "".join(f"  k{i}: 0\n" for i in range(10001))
    (tmp_path / "map.yaml").write_text(big_map)
    _exit2(
        cli_in_process(capsys, "run", str(tmp_path / "map.yaml"), "--out", str(tmp_path / "o")),
        "a mapping of 10001 keys",
    )
    assert time.perf_counter() - t0 < 20


def test_a_fifo_or_folder_planted_at_a_runs_file_neither_hangs_nor_is_written_through(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "short.rrd")
    os.mkfifo(out / "short.metrics.json")
    p = cli_in_process(capsys, "run", str(write_yaml(tmp_path, SHORT)), "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert (out / "short.rrd").is_file() and (out / "short.metrics.json").is_file()


def test_a_link_planted_at_a_folders_lock_is_replaced_not_followed(tmp_path, capsys):
    victim = _outside(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / ".quadpend.lock").symlink_to(victim)
    p = cli_in_process(capsys, "run", str(write_yaml(tmp_path, SHORT)), "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert victim.read_text() == "precious\n" and not (out / ".quadpend.lock").is_symlink()


# ---- found by the second independent audit (audit 26) ------------------------------------------------
@pytest.mark.parametrize("form", ["{o}/sub/..", "{o}/./sub/..", "{o}/sub/../", "{o}/sub/../."])
def test_a_dotdot_after_a_link_cannot_step_past_the_link_check(tmp_path, capsys, form):
    outside = tmp_path / "outside"
    outside.mkdir()
    (tmp_path / "o").symlink_to(outside)
    out = form.format(o=tmp_path / "o")
    (outside / "sub").mkdir()  # (so the path exists either way)
    _exit2(cli_in_process(capsys, "run", str(write_yaml(tmp_path, SHORT)), "--out", out), "is a symbolic link")
    assert sorted(p.name for p in outside.iterdir()) == ["sub"]


def test_two_scenarios_of_one_name_in_one_run_are_refused_before_anything_runs(tmp_path, capsys):
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
    a = write_yaml(tmp_path / "a", {**SHORT, "name": "dup"})
    b = write_yaml(tmp_path / "b", {**SHORT, "name": "dup", "seed": 3})
    _exit2(cli_in_process(capsys, "run", str(a), str(b), "--out", str(tmp_path / "o")), "name 'dup'", str(a))
    assert not (tmp_path / "o").exists()


def test_no_record_removes_an_earlier_recording_of_that_name(tmp_path, capsys):
    path, out = write_yaml(tmp_path, SHORT), tmp_path / "o"
    assert cli_in_process(capsys, "run", str(path), "--out", str(out), "--seed", "1").returncode == 0
    assert (out / "short.rrd").exists()
    victim = _outside(tmp_path)
    p = cli_in_process(capsys, "run", str(path), "--out", str(out), "--seed", "2", "--no-record")
    assert p.returncode == 0, p.stderr
    assert not (out / "short.rrd").exists()
    assert json.loads((out / "short.metrics.json").read_text())["seed"] == 2
    (out / "short.rrd").symlink_to(victim)  # a link there: the link goes, never what it points at
    assert cli_in_process(capsys, "run", str(path), "--out", str(out), "--no-record").returncode == 0
    assert not (out / "short.rrd").is_symlink() and victim.read_text() == "precious\n"


def test_a_renamed_cache_entry_of_another_design_is_recomputed(tmp_path, monkeypatch, fig4_design):
    """fig9's set (another R: k* = 13, 220 rows) copied to fig4's entry with its key rewritten is
    well-formed and its digest holds, but its rows are not fig4's: recomputed, not served."""
    from quadpend.apps.analysis import Design
    from quadpend.pipeline import build, load_scenario

    monkeypatch.setenv("QUADPEND_CACHE", str(tmp_path))
    first = fig4_design.terminal_set()
    entry4, doc4 = _entry(tmp_path)
    entry4.unlink()
    scn9 = load_scenario("paper/fig9_r10")
    x9 = Design.from_context(scn9.controller, build(scn9, "fig9").context).terminal_set()
    assert (x9.k_star, x9.n_after) != (first.k_star, first.n_after)
    _, doc9 = _entry(tmp_path)
    entry4.write_text(json.dumps({**doc9, "key": doc4["key"]}))
    again = fig4_design.terminal_set()
    assert again.info["cached"] is False and (again.k_star, again.n_after) == (first.k_star, first.n_after)
    assert fig4_design.terminal_set().info["cached"] is True


def test_the_cache_check_passes_the_true_set_and_refuses_a_truncated_one(fig4_design):
    """(and one with repeated rows: the same set, but not what the redundancy removal writes, and
    its row count misreported -- found by the third audit)"""
    from quadpend.controllers.sets.admissible import TerminalSet, is_maximal_admissible_set

    xf = fig4_design.terminal_set()
    C, b = fig4_design.constraint_rows()
    A_K = fig4_design.A_K
    assert is_maximal_admissible_set(xf, A_K, C, b) == ""
    fewer = TerminalSet(xf.H, xf.h, xf.k_star - 3, 0, len(xf.h), 0.0)  # claims fewer prediction steps
    assert is_maximal_admissible_set(fewer, A_K, C, b)
    looser = TerminalSet(xf.H, xf.h * 1.5, xf.k_star, 0, len(xf.h), 0.0)
    assert is_maximal_admissible_set(looser, A_K, C, b)
    doubled = TerminalSet(np.vstack([xf.H, xf.H[:20]]), np.r_[xf.h, xf.h[:20]], xf.k_star, 0, len(xf.h) + 20, 0.0)
    assert "repeated" in is_maximal_admissible_set(doubled, A_K, C, b)
    permuted = TerminalSet(xf.H[::-1], xf.h[::-1], xf.k_star, 0, len(xf.h), 0.0)  # the same set, exactly
    assert is_maximal_admissible_set(permuted, A_K, C, b) == ""


@pytest.mark.parametrize(
    "text, words",
    [
        ("name: ck\n? [a, b]\n: 1\n", ":2: invalid YAML: a list as a mapping key"),
        ("name: ck\nx0:\n  ? {a: 1}\n  : 1\n", ":3: invalid YAML: a mapping as a mapping key"),
    ],
)
def test_a_complex_mapping_key_is_a_one_line_error(tmp_path, capsys, text, words):
    path = write_yaml(tmp_path, text)
    _exit2(cli_in_process(capsys, "run", str(path), "--out", str(tmp_path / "o")), words)
    (tmp_path / "sw").mkdir()
    spec = write_yaml(tmp_path / "sw", "name: s\nbase: lqr_hover\n? [x]\n: 1\n")
    _exit2(cli_in_process(capsys, "sweep", str(spec), "--out", str(tmp_path / "o")), "a list as a mapping key")


def test_a_tls_scheduler_without_dask_tls_settings_is_a_one_line_error(tmp_path, capsys):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    try:
        spec = write_yaml(tmp_path, {"name": "s", "base": "lqr_hover", "grid": {"x0.x": [0.1, 0.2]}})
        p = cli_in_process(
            capsys,
            "sweep",
            str(spec),
            "--out",
            str(tmp_path / "o"),
            "--scheduler",
            f"tls://127.0.0.1:{srv.getsockname()[1]}",
        )
        _exit2(p, "TLS", "ca-file")
    finally:
        srv.close()


def test_a_basin_grid_over_the_run_cap_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    from quadpend.apps import analysis

    def no_work(*a, **k):  # the refusal must come before the design or the grid is computed
        raise AssertionError("the X_N grid was computed before the run count was checked")

    monkeypatch.setattr(analysis, "slice_xn", no_work)
    monkeypatch.setattr(analysis.Design, "from_context", no_work)
    p = cli_in_process(
        capsys, "analyze", "xn", "paper/fig4_mpc_outside_xf", "--slice", "r,rdot", "--grid", "142", "--basin",
        "--out", str(tmp_path / "o"), "--workers", "0",
    )  # fmt: skip
    _exit2(p, "--grid 142 --basin", "20164", "--grid 141")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args", [["schema", "scenario"], ["list"], ["--help"], ["run", "--help"]])
def test_stdout_on_a_full_device_is_a_one_line_error(args):
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full here")
    with open("/dev/full", "w") as full:
        p = subprocess.run(
            [sys.executable, "-m", "quadpend", *args], stdout=full, stderr=subprocess.PIPE, text=True, timeout=120
        )
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr[-1500:]
    assert p.stderr.strip().splitlines() == ["quadpend: error: cannot write the output: No space left on device"]


@pytest.mark.parametrize("value, allowed", [("0", False), ("false", False), (" Off ", False), ("no", False),
                                            ("1", True), ("TRUE", True), ("yes", True)])  # fmt: skip
def test_the_import_switch_reads_the_usual_words(monkeypatch, value, allowed):
    from quadpend.controllers import registry

    monkeypatch.setenv("QUADPEND_IMPORT_CONTROLLERS", value)
    assert registry.imports_allowed() is allowed


def test_an_unknown_import_switch_value_is_refused_and_nothing_is_imported(tmp_path, monkeypatch):
    import quadpend

    pkg = tmp_path / "sidefx"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(f"open({str(tmp_path / 'ran')!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("QUADPEND_IMPORT_CONTROLLERS", "of")
    with pytest.raises(quadpend.ScenarioError, match="QUADPEND_IMPORT_CONTROLLERS='of'"):
        quadpend.simulate({**SHORT, "controller": {"type": "sidefx:C"}})
    assert not (tmp_path / "ran").exists()


def test_a_killed_writers_temporary_files_are_removed_on_resume_and_a_live_ones_kept(tmp_path):
    from quadpend.core import fsio

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = fsio._OWNER.split("-")[0]
    stale = tmp_path / f".abc.rrd.{host}-{dead.pid}.x1y2.tmp.rrd"
    live = tmp_path / f".abd.rrd.{host}-{os.getpid()}.z9.tmp.rrd"
    other = tmp_path / f".abe.rrd.0badc0de-{dead.pid}.q.tmp.rrd"  # another machine's: not ours to judge
    mine = tmp_path / "abc.rrd"
    for f in (stale, live, other, mine):
        f.write_text("x")
    assert fsio.remove_stale_temporaries(tmp_path) == 1
    assert not stale.exists() and live.exists() and other.exists() and mine.exists()
    with fsio.replacing(tmp_path / "new.txt") as tmp:  # a temporary file of this process carries its tag
        assert f"{host}-{os.getpid()}" in tmp.name and fsio._STALE.match(tmp.name)
        tmp.write_text("y")


def test_a_cache_root_or_matplotlib_folder_that_is_a_link_is_not_written_through(tmp_path, fig4_design):
    victim = _outside(tmp_path)
    root = tmp_path / "cache"
    root.mkdir()
    (root / "matplotlib").symlink_to(victim.parent)
    code = (
        "from quadpend.core import paths; import os; paths.use_cache_for_matplotlib(); "
        "print(os.environ['MPLCONFIGDIR'])"
    )
    env = {k: v for k, v in os.environ.items() if k != "MPLCONFIGDIR"} | {"QUADPEND_CACHE": str(root)}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 0 and str(root) not in p.stdout and "quadpend-matplotlib-" in p.stdout, p
    linked = tmp_path / "linkroot"
    linked.symlink_to(victim.parent)
    env["QUADPEND_CACHE"] = str(linked)
    code = (
        "from quadpend.apps.analysis import Design; from quadpend.pipeline import build, load_scenario; "
        "s = load_scenario('paper/fig4_mpc_outside_xf'); "
        "x = Design.from_context(s.controller, build(s, 'f').context).terminal_set(); print('cache_error' in x.info)"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0 and p.stdout.strip() == "True", p.stderr[-1500:]
    assert sorted(q.name for q in victim.parent.iterdir()) == ["victim.txt"]


def test_a_numerical_warning_does_not_precede_the_one_line_error(tmp_path):
    path = write_yaml(tmp_path, {**SHORT, "controller": {"type": "mpc", "Q": 1e300}})
    p = cli("run", str(path), "--out", str(tmp_path / "o"))
    assert p.returncode in (1, 2) and "Traceback" not in p.stderr, p.stderr
    assert "RuntimeWarning" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


@pytest.mark.parametrize(
    "text, field",
    [
        ("{name: big, timing: {duration_s: 0.2}, seed: BIG}", "seed"),
        ("name: big\nx0: {r: 0.01, x: BIG}", "x0.x"),
        ("name: big\ntiming: {duration_s: 0.2}\nseed: BIG", "seed"),
    ],
)
def test_a_huge_integer_in_a_one_line_mapping_names_its_own_field(tmp_path, capsys, text, field):
    path = write_yaml(tmp_path, text.replace("BIG", "9" * 5000))
    p = cli_in_process(capsys, "run", str(path), "--out", str(tmp_path / "o"))
    _exit2(p, f": {field}: invalid YAML: an integer of 5000 characters")
