"""Robustness scorecards (``quadpend.apps.robustness``): the Wilson interval, spec errors, resume, a
scorecard with a failing and a passing level, its Parquet/markdown/PNG outputs, and one real
LocalCluster with 2 workers against the serial run."""

import math
import os
import re
import subprocess
import sys

import pytest

from helpers import REPO, write_yaml
from quadpend.apps import robustness as rb
from quadpend.apps.sweep import Results
from quadpend.core.paths import robustness_dir
from quadpend.sim.scenario import ScenarioError

# one xdist worker runs this module's tests (`--dist loadgroup`), so the `serial` scorecard
# is computed once, not once per worker
pytestmark = pytest.mark.xdist_group("robustness")


# ---- the Wilson score interval ------------------------------------------------------------------
@pytest.mark.parametrize(
    "k, n, lo, hi",
    [
        # 0/n: [0, z^2 / (n + z^2)] in closed form; 10/20: 0.5 -+ z sqrt(1/80 + z^2/1600) / (1 + z^2/20)
        # (published tables give 0/20: [0, 0.161], 10/20: [0.299, 0.701]; scipy's binomtest agrees to 1e-5)
        (0, 20, 0.0, 0.161125),
        (20, 20, 0.838875, 1.0),
        (10, 20, 0.299298, 0.700702),
        (19, 20, 0.763869, 0.991119),
        (1, 3, 0.061492, 0.792340),
        (0, 1, 0.0, 0.793451),
    ],
)
def test_wilson_known_values(k, n, lo, hi):
    got = rb.wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-6)


def test_wilson_matches_scipy_and_brackets_the_rate():
    stats = pytest.importorskip("scipy.stats")
    for n in (1, 2, 5, 20, 37):
        for k in range(n + 1):
            ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
            lo, hi = rb.wilson_interval(k, n)
            assert (lo, hi) == pytest.approx((ci.low, ci.high), abs=1e-12)
            assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_edge_cases():
    assert rb.wilson_interval(0, 0) == (0.0, 1.0)  # no runs: uninformative
    assert rb.wilson_interval(0, 20)[0] == 0.0 and rb.wilson_interval(20, 20)[1] == 1.0  # exact ends
    with pytest.raises(ValueError):
        rb.wilson_interval(3, 2)


# ---- spec errors --------------------------------------------------------------------------------
BASE = {
    "timing": {"duration_s": 2.0},
    "x0": {"r": 0.01, "x": 0.1},
    "constraints": {"r": 0.25, "beta": 0.5},
    "sensors": {"noise_std": 0.0002},
}


def _spec(tmp_path, **change):
    spec = {
        "name": "small",
        "description": "test",
        "base": BASE,
        "controllers": {
            "lqr": {"controller": {"type": "lqr"}},
            "sat": {"controller": {"type": "saturated_lqr", "saturation": "scale"}},
        },
        "seeds": 2,
        "quick_seeds": 1,
        "x0_jitter": {"r": 0.002},
        "axes": {
            "latency": {"path": "timing.latency_steps", "levels": {"0": None, "1": 1}, "nominal": "0"},
            # r = 0.15 m: outside the LQR's basin on the paper's +-0.1 N band, it falls every time
            "start": {"levels": {"small": {"x0.r": 0.01}, "outside": {"x0.r": 0.15}}, "nominal": "small"},
        },
        **change,
    }
    return write_yaml(tmp_path, spec, "spec.yaml")


def _line_of(path, needle):
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if needle in line)


@pytest.mark.parametrize(
    "change, field, needle",
    [
        ({"seedz": 3}, "seedz", "seedz"),
        (
            {"axes": {"lat": {"path": "timing.latency_steps", "levels": [0, 1], "nominl": "0"}}},
            "axes.lat.nominl",
            "nominl",
        ),
        ({"controllers": {"lqr": {"controler": {"type": "lqr"}}}}, "controllers.lqr.controler", "controler"),
        ({"success": {"settle_time.x": {"max": 1}}}, "success", "success:"),  # the message names the metric
        ({"x0_jitter": {"rr": 0.1}}, "x0_jitter", "x0_jitter"),
    ],
)
def test_bad_spec_names_file_line_and_field(tmp_path, change, field, needle):
    p = _spec(tmp_path, **change)
    with pytest.raises(ScenarioError) as e:
        rb.load_spec(p)
    assert str(e.value).startswith(f"{p}:{_line_of(p, needle)}: {field}: "), str(e.value)


def test_a_bad_level_names_its_line_and_the_scenario_field(tmp_path):
    p = _spec(tmp_path, axes={"mass": {"path": "model.plant_scale.vehicle_mass_kgg", "levels": {"heavy": 1.3}}})
    with pytest.raises(ScenarioError) as e:
        rb.load_spec(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}:{_line_of(p, 'heavy')}: axes.mass.levels.heavy: ") and "vehicle_mass_kgg" in msg
    p = _spec(tmp_path, axes={"lat": {"path": "timing.latency_steps", "levels": [0, 100]}})
    with pytest.raises(ScenarioError, match=r"axes\.lat\.levels\.1: controller lqr: timing: latency_steps = 100"):
        rb.load_spec(p)


def test_cli_exit_2_with_one_line(tmp_path):
    p = _spec(tmp_path, seedz=3)
    r = subprocess.run(
        [sys.executable, "-m", "quadpend", "robustness", str(p), "--out", str(tmp_path / "o"), "--workers", "0"],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
        env=dict(os.environ, PYTHONWARNINGS="ignore"),
    )
    assert r.returncode == 2 and "seedz" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_plan_shares_nominal_runs_and_pairs_the_jitter(tmp_path):
    plan = rb.load_spec(_spec(tmp_path))
    # 2 controllers x 4 levels x 2 seeds; the two nominal levels are one scenario
    assert plan.n_cell_runs == 16 and len(plan.runs) == 12
    nominal = plan.members[rb.Cell("lqr", "latency", "0")]
    assert nominal == plan.members[rb.Cell("lqr", "start", "small")]
    by_id = {r.run_id: r.scenario for r in plan.runs}
    r0 = {c: by_id[plan.members[c][0][1]]["x0"]["r"] for c in plan.members}
    assert len({round(v - (0.15 if c.level == "outside" else 0.01), 12) for c, v in r0.items()}) == 1  # same draw
    seeds = [by_id[rid]["x0"]["r"] for _, rid in nominal]
    assert seeds[0] != seeds[1] and all(abs(v - 0.01) <= 0.002 for v in seeds)
    assert [s for s, _ in nominal] == [0, 1] and [by_id[rid]["seed"] for _, rid in nominal] == [0, 1]


# ---- a scorecard, serially and on a real 2-worker LocalCluster ----------------------------------
def _parse_details(md: str) -> list[list[str]]:
    body = md.split("## Details", 1)[1]
    return [
        [c.strip() for c in line.strip("|").split("|")]
        for line in body.splitlines()
        if line.startswith("|") and not line.startswith("|---") and "controller" not in line
    ]


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robust")
    spec = _spec(tmp)
    code = rb.main(str(spec), str(tmp / "serial"), workers=0, quiet=True)
    assert code == 0
    return tmp, spec, tmp / "serial" / "small"


def test_scorecard_shows_a_failing_and_a_passing_level(serial):
    import pyarrow.parquet as pq

    _, _, folder = serial
    card = {
        (r["controller"], r["axis"], r["level"]): r for r in pq.read_table(folder / "scorecard.parquet").to_pylist()
    }
    assert len(card) == 8
    for c in ("lqr", "sat"):
        ok, bad = card[(c, "start", "small")], card[(c, "start", "outside")]
        assert (ok["n"], ok["successes"], ok["success_rate"]) == (2, 2, 1.0) and ok["nominal"]
        assert (bad["n"], bad["successes"], bad["success_rate"], bad["balanced"]) == (2, 0, 0.0, 0)
        assert bad["ci95_low"] == 0.0 and bad["ci95_high"] == pytest.approx(rb.wilson_interval(0, 2)[1])
        assert bad["settling_time_s_median"] is None and bad["peak_pendulum_angle_deg_median"] is None
        assert 0 < ok["peak_pendulum_angle_deg_median"] <= ok["peak_pendulum_angle_deg_max"] < 10
        assert ok["rms_tracking_error_m_median"] > 0
        assert card[(c, "latency", "0")] | {"axis": "start", "level": "small"} == ok  # the shared nominal runs
    md = (folder / "scorecard.md").read_text()
    assert "| start | outside | 0 % [0–66] | 0 % [0–66] |" in md
    assert "| start | small (nominal) | 100 % [34–100] | 100 % [34–100] |" in md


def test_parquet_equals_the_markdown_numbers(serial):
    import pyarrow.parquet as pq

    _, _, folder = serial
    rows = pq.read_table(folder / "scorecard.parquet").to_pylist()
    md_rows = _parse_details((folder / "scorecard.md").read_text())
    assert len(md_rows) == len(rows)

    def num(s):
        return None if s == "–" else float(s)

    for r, m in zip(rows, md_rows):
        axis, level, ctrl, n, bal, ok, rate, settle, peaks, rms, errors = m
        assert (axis, level, ctrl) == (r["axis"], r["level"], r["controller"])
        assert (int(n), int(bal), int(ok), int(errors)) == (r["n"], r["balanced"], r["successes"], r["errors"])
        pct, lo, hi = map(float, re.fullmatch(r"(\d+) % \[(\d+)–(\d+)\]", rate).groups())
        for got, want in ((pct, r["success_rate"]), (lo, r["ci95_low"]), (hi, r["ci95_high"])):
            assert got == pytest.approx(100 * want, abs=0.5)
        s_med, settled = re.fullmatch(r"(\S+) \((\d+)\)", settle).groups()
        assert int(settled) == r["settled"]
        for got, want, tol in (
            (num(s_med), r["settling_time_s_median"], 0.005),
            (num(peaks.split(" / ")[0]), r["peak_pendulum_angle_deg_median"], 0.05),
            (num(peaks.split(" / ")[1]), r["peak_pendulum_angle_deg_max"], 0.05),
            (num(rms), r["rms_tracking_error_m_median"], 5e-5),
        ):
            assert (got is None) == (want is None) and (got is None or abs(got - want) <= tol)


def test_png_is_a_real_png(serial):
    _, _, folder = serial
    data = (folder / "scorecard.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and 10_000 < len(data) < 2_000_000
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert 500 <= width <= 4000 and 200 <= height <= 3000
    assert sorted(p.name for p in folder.iterdir()) == [
        ".quadpend.lock",
        "results.parquet",
        "scorecard.md",
        "scorecard.parquet",
        "scorecard.png",
    ]


def test_resume_skips_finished_runs(serial, capsys):
    tmp, spec, folder = serial
    before = {r["run_id"]: r["run_wall_s"] for r in Results(folder).rows}
    assert rb.main(str(spec), str(tmp / "serial"), workers=0, quiet=True) == 0
    assert "12 already done, 0 to run" in capsys.readouterr().out
    assert {r["run_id"]: r["run_wall_s"] for r in Results(folder).rows} == before  # nothing re-ran
    # a quick run (first seed only) elsewhere, then the full one: only the second seed runs
    assert rb.main(str(spec), str(tmp / "resume"), workers=0, quick=True, quiet=True) == 0
    assert (tmp / "resume" / "small" / "scorecard_quick.md").exists()
    capsys.readouterr()
    assert rb.main(str(spec), str(tmp / "resume"), workers=0, quiet=True) == 0
    assert "6 already done, 6 to run" in capsys.readouterr().out


def test_local_cluster_gives_the_serial_scorecard(serial):
    import pyarrow.parquet as pq

    tmp, spec, folder = serial
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "quadpend",
            "robustness",
            str(spec),
            "--out",
            str(tmp / "dask"),
            "--workers",
            "2",
            "--quiet",
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
        env=dict(os.environ, PYTHONWARNINGS="ignore"),
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "local cluster, 2 workers" in r.stdout and "ERROR" not in r.stderr and "Traceback" not in r.stderr
    dask_card = pq.read_table(tmp / "dask" / "small" / "scorecard.parquet").to_pylist()
    assert dask_card == pq.read_table(folder / "scorecard.parquet").to_pylist()


# ---- shipped specs ------------------------------------------------------------------------------
@pytest.mark.parametrize("spec", sorted(robustness_dir().glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_specs_load(spec):
    plan = rb.load_spec(spec)
    assert plan.runs and plan.spec.description and plan.spec.name == spec.stem
    assert rb.resolve_spec(spec.stem) == spec


def test_paper_controllers_spec_compares_like_with_like():
    plan = rb.load_spec(rb.resolve_spec("paper_controllers"))
    s = plan.spec
    assert list(s.controllers) == ["lqr", "saturated_lqr", "mpc", "output_mpc"] and len(plan.seeds) == 20
    assert plan.n_cell_runs == 4 * 21 * 20 and len(plan.runs) == 4 * 17 * 20  # the nominal runs once
    first = {}
    for run in plan.runs:
        scn = run.scenario
        first.setdefault(run.axes["controller"], scn)
        assert scn["model"]["preset"] == "physical" and scn["timing"]["duration_s"] == 10.0
    assert {c: d["controller"]["type"] for c, d in first.items()} == {
        "lqr": "lqr",
        "saturated_lqr": "saturated_lqr",
        "mpc": "mpc",
        "output_mpc": "output_mpc",
    }
    assert first["output_mpc"]["sensors"]["channels"] != "full_state"  # its estimator's own sensors
    assert len({math.fsum(d["x0"].values()) for d in first.values()}) == 1  # same start (seed 0)


@pytest.mark.slow
def test_paper_controllers_quick_run(tmp_path):
    """The shipped spec's first 3 seeds (~250 runs, a few minutes on 2 cores): every nominal cell succeeds."""
    assert rb.main("paper_controllers", str(tmp_path), workers=2, quick=True, quiet=True) == 0
    import pyarrow.parquet as pq

    card = pq.read_table(tmp_path / "paper_controllers" / "scorecard_quick.parquet").to_pylist()
    assert all(r["success_rate"] == 1.0 for r in card if r["nominal"]) and not any(r["errors"] for r in card)


# ---- an independent audit's findings ------------------------------------------------------------
@pytest.mark.parametrize(
    "change, field",
    [
        ({"axes": {"p": {"levels": {"typo": {"model.preset": "paperr"}}}}}, "axes.p.levels.typo"),  # found by build
        (
            {"axes": {"s": {"levels": {"stuck": {"faults": [{"type": "rotor_stuck", "rotor": 1, "thrust_N": 500}]}}}}},
            "axes.s.levels.stuck",
        ),
        ({"axes": {"d": {"path": "timing.duration_s", "levels": [1e9]}}}, "axes.d.levels.0"),
        ({"axes": {"s": {"path": "seed", "levels": [1, 2]}}}, "axes.s"),
        ({"seeds": 10**12}, "seeds"),
        ({"seeds": True}, "seeds"),
        ({"x0_jitter": {"r": 1e300}}, "x0_jitter.r"),
        ({"success": {"status": "okk"}}, "success"),
        ({"axes": {"e": {"levels": {"none": {}}}}}, "axes.e"),
        ({"base": "/etc/passwd"}, "base"),
    ],
)
def test_what_quadpend_run_refuses_a_spec_refuses_at_load(tmp_path, change, field):
    p = _spec(tmp_path, **change)
    with pytest.raises(ScenarioError) as e:
        rb.load_spec(p)
    assert e.value.field == field or e.value.field.startswith(field + ".") or e.value.field.startswith(field + "["), (
        str(e.value)
    )
    assert e.value.line is not None, str(e.value)


def test_success_always_requires_the_run_to_stay_up(tmp_path):
    plan = rb.load_spec(_spec(tmp_path, success={}))
    assert plan.spec.success == {"status": "ok"}
    plan = rb.load_spec(_spec(tmp_path, success={"final_abs_error.x": {"max": 0.1}}))
    assert plan.spec.success["status"] == "ok"


def test_workers_below_zero_exit_2(tmp_path, capsys):
    from quadpend.apps import cli

    with pytest.raises(SystemExit) as e:
        cli.main(["robustness", str(_spec(tmp_path)), "--out", str(tmp_path / "o"), "--workers", "-1"])
    assert e.value.code == 2 and "number of local workers" in capsys.readouterr().err


def test_ctrl_c_inside_a_run_stops_and_the_run_runs_again_next_time(tmp_path):
    """A real SIGINT lands inside a (long) run: the command returns 130, the interrupted run is not
    saved as a result, and the next call runs it (and only what is missing)."""
    import signal

    p = _spec(
        tmp_path,
        base={**BASE, "timing": {"duration_s": 400.0}},
        seeds=1,
        axes={"latency": {"path": "timing.latency_steps", "levels": {"0": None}}},
        controllers={"lqr": {"controller": {"type": "lqr"}}, "sat": {"controller": {"type": "saturated_lqr"}}},
    )
    out = tmp_path / "o"
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, lambda *a: signal.raise_signal(signal.SIGINT))
        signal.setitimer(signal.ITIMER_REAL, 1.5)  # after the build: inside the first 400 s run (~2 s)
        code = rb.main(str(p), str(out), workers=0, quiet=True)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGINT, old)
    assert code == 130
    rows = Results(out / "small").rows
    assert all(r["status"] != "interrupted" for r in rows) and len(rows) < 2
    assert rb.main(str(p), str(out), workers=0, quiet=True) == 0
    rows = Results(out / "small").rows
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows)


def test_runs_that_end_as_error_are_left_out_and_exit_1(tmp_path, capsys, monkeypatch):
    """A run that produced no result (here every run: an injected model bug) is left out of the
    scorecard, counted once per distinct run, and the command exits 1 (as quadpend run does)."""
    from quadpend.sim.runner import Episode

    def broken(self, k, u):
        raise RuntimeError("model bug")

    monkeypatch.setattr(Episode, "_simulate", broken)
    spec = _spec(tmp_path)
    assert rb.main(str(spec), str(tmp_path / "out"), workers=0, quick=True, quiet=True) == 1
    err = capsys.readouterr().err
    rows = Results(tmp_path / "out" / "small").rows
    assert rows and all(r["status"] == "error" and "model bug" in r["message"] for r in rows)
    assert f"{len(rows)} of {len(rows)} distinct runs have status error" in err
