"""Sweeps on a real dask LocalCluster (2 worker processes) against serial runs (issue 8)."""

import json

import pytest

from helpers import cli, cli_in_process, write_yaml
from quadpend.apps import sweep
from quadpend.core.paths import sweeps_dir

# one xdist worker runs this module's tests (`--dist loadgroup`), so the `cluster_and_serial` fixture (two sweeps)
# is computed once, not once per worker
pytestmark = pytest.mark.xdist_group("sweep")

VOLATILE = ("wall_time_s", "real_time_factor", "compute_ms", "deadline_misses", "run_wall_s", "controller.solve_ms")


def _spec(tmp_path, **extra):
    spec = {
        "name": "small",
        "base": {
            "name": "b",
            "x0": {"r": 0.01, "x": 0.2},
            "timing": {"duration_s": 2.0},
            "constraints": {"r": 0.25, "beta": 0.5},
            "sensors": {"noise_std": 0.0005},
        },
        "grid": {"controller": [{"type": "lqr"}, {"type": "mpc", "horizon": 5}], "x0.r": [0.01, 0.03, 0.7]},
        "repeat": 2,
        **extra,
    }
    return write_yaml(tmp_path, spec, "sweep.yaml")


def _stable(rows):
    return sorted(({k: v for k, v in r.items() if not k.startswith(VOLATILE)} for r in rows), key=lambda r: r["run_id"])


@pytest.fixture(scope="module")
def cluster_and_serial(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    spec = _spec(tmp)
    # (the r = 0.7 runs cannot start: error rows, so the sweep exits 1 with every row kept)
    r = cli("sweep", str(spec), "--out", str(tmp / "dask"), "--workers", "2", timeout=600)
    assert r.returncode == 1 and "4 of 12 runs have status error" in r.stderr, r.stdout + r.stderr
    r2 = cli("sweep", str(spec), "--out", str(tmp / "serial"), "--workers", "0", timeout=600)
    assert r2.returncode == 1, r2.stdout + r2.stderr
    return tmp, spec, r, sweep.Results(tmp / "dask" / "small").rows, sweep.Results(tmp / "serial" / "small").rows


def test_rows_match_serial_runs_exactly(cluster_and_serial):
    _tmp, _spec, r, dask_rows, serial_rows = cluster_and_serial
    assert len(dask_rows) == len(serial_rows) == 2 * 3 * 2
    assert _stable(dask_rows) == _stable(serial_rows)
    axes = {(x["axis:controller"], x["axis:x0.r"], x["axis:repeat"]) for x in dask_rows}
    assert len(axes) == 12 and json.loads(sorted(axes)[0][0])["type"] in ("lqr", "mpc")
    assert "runs" in r.stdout and "ok %" in r.stdout


def test_a_failing_run_is_an_error_row(cluster_and_serial):
    _, _, _, rows, _ = cluster_and_serial
    bad = [x for x in rows if x["axis:x0.r"] == 0.7]
    assert len(bad) == 4 and all(x["status"] == "error" and "must be < L" in x["message"] for x in bad)
    assert all(x["status"] == "ok" for x in rows if x["axis:x0.r"] == 0.01)


def test_resume_skips_finished_runs(cluster_and_serial):
    tmp, spec, _, rows, _ = cluster_and_serial
    r = cli("sweep", str(spec), "--out", str(tmp / "dask"), "--workers", "2")
    assert r.returncode == 1 and "12 already done, 0 to run" in r.stdout  # (its error rows are still there)
    assert len(sweep.Results(tmp / "dask" / "small").rows) == len(rows)


def test_seeds_differ_across_repeats(cluster_and_serial):
    _, _, _, rows, _ = cluster_and_serial
    ok = [x for x in rows if x["status"] == "ok" and x["axis:x0.r"] == 0.03]
    by_rep = {}
    for x in ok:
        by_rep.setdefault(x["axis:repeat"], []).append(x["final_abs_error.x"])
    assert by_rep[0] != by_rep[1]


@pytest.mark.parametrize(
    "change, words",
    [
        ({"grid": {"controller.horzion": [3, 5]}}, "controller.horzion"),
        ({"grid": {"controller.horizon": []}}, "is empty"),
        ({"grid": {}, "zip": {"x0.r": [0.01, 0.02], "x0.x": [0.1]}}, "equal lengths"),
        ({"grid": {"disturbances[0].force_N.x": [0.1]}}, "disturbances[0].force_N.x"),
        # what only a build would refuse is refused before any run starts (an audit: these were error rows, exit 0)
        (
            {"grid": {"timing.duration_s": [1.0, 2.05]}},
            "sweep.yaml:{line}: grid.timing.duration_s: duration_s = 2.05 s",
        ),
        ({"grid": {"recording.rate_hz": [50, 1000]}}, "grid.recording.rate_hz: recording.rate_hz = 1000"),
    ],
)
def test_bad_specs_exit_2(tmp_path, capsys, change, words):
    p = _spec(tmp_path, **change)
    r = cli_in_process(capsys, "sweep", str(p), "--out", str(tmp_path / "o"), "--workers", "0")
    assert r.returncode == 2, r.stdout + r.stderr
    line = next(
        (i for i, t in enumerate(p.read_text().splitlines(), 1) if t.strip().startswith("timing.duration_s:")), None
    )
    words = words.replace("{line}", str(line))  # the axis's own line in the spec
    assert words in r.stderr and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_unreachable_scheduler_names_the_address(tmp_path):
    p = _spec(tmp_path)
    r = cli("sweep", str(p), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9")
    assert r.returncode == 2 and "tcp://127.0.0.1:9" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("spec", sorted(sweeps_dir().glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_sweeps_expand(spec):
    s, runs = sweep.load_spec(spec)
    assert runs and s.description


def test_record_keeps_a_recording_per_run(tmp_path):
    p = write_yaml(
        tmp_path,
        {"name": "rec", "base": {"timing": {"duration_s": 1.0}, "x0": {"r": 0.01}}, "grid": {"x0.x": [0.1, 0.2]}},
        "rec.yaml",
    )
    r = cli("sweep", str(p), "--out", str(tmp_path / "o"), "--workers", "0", "--record")
    assert r.returncode == 0, r.stderr
    rows = sweep.Results(tmp_path / "o" / "rec").rows
    files = sorted((tmp_path / "o" / "rec" / "recordings").glob("*.rrd"))
    assert len(files) == 2 and {f.stem for f in files} == {row["run_id"] for row in rows}


@pytest.mark.parametrize("name", ["../../escape", "/tmp/escape_abs", "..", "a/b", ".hidden"])
def test_a_sweep_name_that_is_a_path_is_refused(tmp_path, capsys, name):
    """A sweep file from a stranger cannot choose where its results go: ``name:`` is a folder name under
    ``--out`` (an audit wrote ``--out/../../escape/results.parquet``): exit 2 naming the line, nothing written."""
    from helpers import cli_in_process

    spec = tmp_path / "s.yaml"
    spec.write_text(f"name: '{name}'\nbase: lqr_hover\ngrid: {{x0.r: [0.01]}}\n")
    r = cli_in_process(capsys, "sweep", str(spec), "--workers", "0", "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "s.yaml:1: name: name is a folder name" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path.parent / "escape").exists()
