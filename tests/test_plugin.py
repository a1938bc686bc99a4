"""Bring your own controller (issue 14): a controller package written outside the repository, in a
temporary directory, found from YAML as ``module:Class`` and as a ``quadpend.controllers`` entry point,
run from the Python API, from ``quadpend run`` and in a sweep on a real local dask cluster."""

import json
import re

import numpy as np
import pytest

from helpers import REPO, cli, write_yaml


def readme_block(section: str, lang: str = "python") -> str:
    """The first ``lang`` code block of a README section (so the README's examples are what is tested)."""
    text = (REPO / "README.md").read_text()
    body = text[text.index(f"## {section}\n") :]
    body = body[: body.index("\n## ", 3)] if "\n## " in body[3:] else body
    return re.search(rf"```{lang}\n(.*?)```", body, re.S).group(1)


# The docs' "your own controller" example (examples/own_controller.py), as a user would write it.
USER_MODULE = (REPO / "examples" / "own_controller.py").read_text()

SCENARIO = {
    "name": "byo",
    "timing": {"duration_s": 6.0},
    "x0": {"r": 0.01, "x": 0.2},
    "controller": {"type": "mylab.ctrl:IntegralLQR", "q": 10.0, "r": 0.1, "integral_weight": 0.0},
}


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    """A package ``mylab`` outside the repository plus an installed-distribution record
    (``.dist-info`` with ``entry_points.txt``) that declares it under ``quadpend.controllers``."""
    root = tmp_path_factory.mktemp("site")
    pkg = root / "mylab"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "ctrl.py").write_text(USER_MODULE)
    info = root / "mylab-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mylab\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[quadpend.controllers]\nintegral_lqr = mylab.ctrl:IntegralLQR\n")
    # another installed distribution whose entry points are broken: they must not hide the good one
    broken = root / "broken-0.1.dist-info"
    broken.mkdir()
    (broken / "METADATA").write_text("Metadata-Version: 2.1\nName: broken\nVersion: 0.1\n")
    (broken / "entry_points.txt").write_text(
        "[quadpend.controllers]\nmissing = mylab.nonexistent:Thing\n"
        "malformed = not a reference\nplain = mylab.ctrl:np\n"
    )
    return root


@pytest.fixture
def on_path(plugin, monkeypatch):
    monkeypatch.syspath_prepend(str(plugin))
    monkeypatch.setenv("PYTHONPATH", str(plugin))
    return plugin


def test_python_api_runs_a_module_class_controller(on_path):
    import quadpend

    res = quadpend.simulate(SCENARIO)
    assert res.status == "ok", res.trajectory.message
    assert abs(res.metrics["final_abs_error"]["x"]) < 5e-3 and res.metrics["settling_time_s"]["x"] < 6.0
    assert res.scenario.controller.type == "mylab.ctrl:IntegralLQR"
    # the declared diagnostic reaches the trajectory with its declaration; the estimate is recorded
    assert res.trajectory.diagnostics["effort_N"].unit == "N"
    assert np.all(res.trajectory.info["effort_N"] >= 0)
    assert np.allclose(res.trajectory.estimate("x"), res.trajectory.y[:, res.trajectory.meas_names.index("x")])


def test_the_same_design_matches_the_shipped_lqr(on_path):
    """The user's LQR (same weights, no coupling difference: both use the default hover model) gives
    the shipped LQR's trajectory: the plug-in path changes nothing."""
    import quadpend

    mine = quadpend.simulate(SCENARIO)
    shipped = quadpend.simulate({**SCENARIO, "controller": {"type": "lqr", "Q": 10.0, "R": 0.1}})
    assert np.max(np.abs(mine.trajectory.x_true - shipped.trajectory.x_true)) < 1e-9


def test_python_api_takes_an_object_a_config_or_a_factory(on_path):
    from mylab.ctrl import IntegralLQR, IntegralLQRConfig

    import quadpend

    base = {k: v for k, v in SCENARIO.items() if k != "controller"}
    by_cfg = quadpend.simulate(base, controller=IntegralLQRConfig(r=0.1, integral_weight=0.0))
    by_factory = quadpend.simulate(
        base, controller=lambda ctx: IntegralLQR(IntegralLQRConfig(r=0.1, integral_weight=0.0), ctx)
    )
    assert by_cfg.status == by_factory.status == "ok"
    assert np.array_equal(by_cfg.trajectory.x_true, by_factory.trajectory.x_true)
    # a config replaces the scenario's controller (so a saved run says what ran); an object or a
    # factory cannot be written into YAML, so the metrics name it instead
    assert by_cfg.scenario.controller.type == "integral_lqr" and "controller_override" not in by_cfg.metrics
    assert by_factory.scenario.controller.type == "lqr"
    assert by_factory.metrics["controller_override"] == "mylab.ctrl.IntegralLQR"


def test_cli_runs_it_by_module_path_and_by_entry_point(on_path, tmp_path):
    for name, ctype in (("by_module", "mylab.ctrl:IntegralLQR"), ("by_entry_point", "integral_lqr")):
        scn = write_yaml(
            tmp_path,
            {**SCENARIO, "name": name, "controller": {**SCENARIO["controller"], "type": ctype}},
            f"{name}.yaml",
        )
        p = cli("run", str(scn), "--out", str(tmp_path / "out"))
        assert p.returncode == 0, p.stderr
        m = json.loads((tmp_path / "out" / f"{name}.metrics.json").read_text())
        assert m["status"] == "ok" and (tmp_path / "out" / f"{name}.rrd").stat().st_size > 0


def test_sweep_workers_import_it(on_path, tmp_path):
    spec = write_yaml(
        tmp_path,
        {
            "name": "byo_sweep",
            "base": {**SCENARIO, "controller": {"type": "integral_lqr", "integral_weight": 0.0}},
            "grid": {"controller.r": [0.1, 1.0]},
        },
        "sweep.yaml",
    )
    p = cli("sweep", str(spec), "--out", str(tmp_path / "sw"), "--workers", "2", timeout=600)
    assert p.returncode == 0, p.stderr
    import pyarrow.parquet as pq

    rows = pq.read_table(tmp_path / "sw" / "byo_sweep" / "results.parquet").to_pylist()
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows), rows
    assert {r["axis:controller.r"] for r in rows} == {0.1, 1.0}


@pytest.mark.parametrize(
    "ctype, words",
    [
        ("os:system", "standard-library"),
        ("mylab.ctrl:np", "not registered"),
        ("mylab.ctrl:Nope", "no such name"),
        ("no_such_pkg.mod:X", "cannot import"),
        ("mylab.ctrl:Us er", "expected package.module:Name"),
        ("nope", "available: adaptive_mpc"),
    ],
)
def test_bad_controller_types_exit_2_naming_them(on_path, tmp_path, ctype, words):
    scn = write_yaml(tmp_path, {**SCENARIO, "controller": {"type": ctype}})
    p = cli("run", str(scn), "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert words in p.stderr and "controller" in p.stderr
    assert not (tmp_path / "out").exists()


def test_a_typo_in_the_users_config_names_the_field(on_path, tmp_path):
    scn = write_yaml(tmp_path, {**SCENARIO, "controller": {**SCENARIO["controller"], "rr": 1.0}})
    p = cli("run", str(scn), "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and "controller.rr" in p.stderr and ":" in p.stderr.split("controller.rr")[0]


def test_registering_another_definition_under_a_taken_name_fails():
    import quadpend
    from quadpend.controllers import registry

    registry.get("lqr")
    with pytest.raises(ValueError, match="already registered"):
        quadpend.register("lqr", config=quadpend.ControllerConfig)(lambda cfg, ctx: None)
    with pytest.raises(TypeError, match="ControllerConfig"):
        quadpend.register("x", config=dict)


def test_the_readme_api_example_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(readme_block("In Python"), "README.md: In Python", "exec"), scope)
    res, mpc5 = scope["res"], scope["mpc5"]
    assert res.ok and (tmp_path / "runs" / "fig4_mpc_outside_xf.rrd").exists()
    assert res.metrics["settling_time_s"]["x"] > 0 and scope["x"].shape == res.t_s.shape
    assert mpc5.scenario.controller.horizon == 5 and mpc5.scenario.seed == 3
    assert scope["lqr"].scenario.controller.type == "saturated_lqr"


@pytest.mark.parametrize(
    "name, words",
    [("missing", "failed to load"), ("malformed", "failed to load"), ("plain", "not a registered controller")],
)
def test_a_broken_entry_point_is_reported_by_name_and_hides_nothing(on_path, tmp_path, name, words):
    scn = write_yaml(tmp_path, {**SCENARIO, "controller": {"type": name}})
    p = cli("run", str(scn), "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and "Traceback" not in p.stderr and words in p.stderr, p.stderr
