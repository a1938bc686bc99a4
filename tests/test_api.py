"""The public API's helpers for newcomers: make_controller, load_results (the mixer: test_mixer.py)."""

from __future__ import annotations

import numpy as np
import pytest

import quadpend
from helpers import write_yaml

SHORT = {"name": "short", "timing": {"duration_s": 0.5}, "x0": {"r": 0.01, "x": 0.1}}


def test_make_controller_builds_what_a_run_of_that_scenario_builds():
    """The controller from make_controller, driven by simulate, gives the run of the scenario with
    that config, bit for bit."""
    cfg = {"type": "mpc", "horizon": 5}
    ctrl = quadpend.make_controller(cfg, {**SHORT, "model": {"preset": "physical"}})
    by_object = quadpend.simulate({**SHORT, "model": {"preset": "physical"}}, controller=ctrl)
    by_config = quadpend.simulate({**SHORT, "model": {"preset": "physical"}}, controller=cfg)
    assert type(ctrl).__name__ == "RegulationMPC"
    assert np.array_equal(by_object.trajectory.x_true, by_config.trajectory.x_true)
    with pytest.raises(quadpend.ScenarioError, match="controller"):
        quadpend.make_controller({"type": "mpc", "horizn": 5}, SHORT)
    with pytest.raises(TypeError, match="make_controller takes a config"):
        quadpend.make_controller(3.0, SHORT)


def test_load_results_reads_a_sweep_as_a_dataframe(tmp_path, capsys):
    from helpers import cli_in_process

    spec = write_yaml(tmp_path, {"name": "tiny", "base": SHORT, "grid": {"x0.x": [0.05, 0.1]}})
    assert cli_in_process(capsys, "sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "0").returncode == 0
    df = quadpend.load_results(tmp_path / "o" / "tiny")
    assert len(df) == 2 and set(df["axis:x0.x"]) == {0.05, 0.1} and set(df["status"]) == {"ok"}
    assert df.equals(quadpend.load_results(tmp_path / "o" / "tiny" / "results.parquet"))
    with pytest.raises(FileNotFoundError, match=r"no results\.parquet"):
        quadpend.load_results(tmp_path)
