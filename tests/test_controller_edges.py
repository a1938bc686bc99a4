"""What a user's controller or policy may return, and what happens when it misbehaves (an audit of the
user journeys): the run ends with status ``error`` and keeps its data, the same way through
``quadpend.simulate``, ``evaluate`` and the CLI; what is recorded is what each step returned."""

from __future__ import annotations

import json

import numpy as np
import pytest

import quadpend
from helpers import cli_in_process, write_yaml
from quadpend.core.interface import Command
from quadpend.envs import controller_policy, evaluate
from quadpend.pipeline import build
from quadpend.sim.scenario import ScenarioError, scenario_from_dict

SHORT = {"x0": {"r": 0.01, "x": 0.1}, "timing": {"duration_s": 1.0}}


class Returning:
    """The shipped LQR's command, then ``make(command, k)`` of it."""

    def __init__(self, make):
        self.make, self.k, self.inner = make, 0, None

    def reset(self):
        self.k = 0
        self.inner.reset()

    def step(self, meas, ref):
        self.k += 1
        return self.make(self.inner.step(meas, ref), self.k)


def simulate_with(make, scenario=SHORT):
    ctrl = Returning(make)
    ctrl.inner = build(scenario_from_dict(scenario)).controller
    return quadpend.simulate(scenario, controller=ctrl)


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda c, k: Command(c.u_N + 0j), "complex"),
        (lambda c, k: Command(np.array([True, False, True, False])), "booleans"),
        (lambda c, k: Command(c.u_N, x_hat=np.array([0.5])), "x_hat has shape (1,)"),
    ],
)
def test_a_command_numpy_would_misread_ends_the_run_as_error(make, words):
    """A complex command (numpy drops the imaginary part with a warning), booleans (True would be 1 N)
    or an estimate numpy would broadcast are errors naming what is wrong, not runs that go on."""
    res = simulate_with(make)
    assert res.status == "error" and words in res.trajectory.message, res.trajectory.message
    assert res.trajectory.tc_s.size == 0 and res.metrics["status"] == "error"


@pytest.mark.parametrize("holder", ["list of 0-d arrays", "tuple of arrays", "memoryview"])
def test_diagnostics_are_recorded_as_each_step_returned_them(holder):
    """A controller that keeps one buffer and returns it each step inside a list, a tuple or a
    memoryview: every step is recorded with its own value, not the last step's."""
    buf = np.zeros(2)

    def make(c, k):
        buf[:] = k, -k
        value = {
            "list of 0-d arrays": [buf[0:1].reshape(()), buf[1:2].reshape(())],
            "tuple of arrays": (buf[0:1].reshape(()), buf[1:2].reshape(())),
            "memoryview": memoryview(buf),
        }[holder]
        return Command(c.u_N, {"v": value})

    tr = simulate_with(make).trajectory
    k = np.arange(1, tr.tc_s.size + 1, dtype=float)
    assert tr.status == "ok"
    np.testing.assert_array_equal(tr.info["v"].reshape(k.size, 2), np.column_stack([k, -k]))


def test_a_diagnostic_summary_counts_the_steps_it_summarises():
    def make(c, k):
        return Command(c.u_N, {"a": np.inf if k == 1 else (np.nan if k == 2 else 1.0), "never": np.nan})

    m = simulate_with(make).metrics["controller"]
    assert m["a"] == {"sum": 8.0, "max": 1.0, "rms": 1.0, "median": 1.0, "finite_steps": 8}
    assert m["never"] == {"sum": None, "max": None, "rms": None, "median": None, "finite_steps": 0}


# ---- evaluate: a policy is scored like a controller ---------------------------------------------
def test_a_raising_policy_ends_the_episode_as_error_with_its_data():
    def policy(obs, info):
        if info["t_s"] >= 0.5:
            raise RuntimeError("policy bug")
        return np.zeros(4)

    res = evaluate(policy, SHORT, actions="newtons")
    assert res.status == "error" and "policy raised RuntimeError at t = 0.50 s: policy bug" in res.trajectory.message
    assert res.trajectory.tc_s.size == 5 and res.metrics["status"] == "error"


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda c, k: Command(c.u_N, x_hat=np.array([0.5])), "Command.x_hat has shape (1,)"),
        (lambda c, k: Command(c.u_N, info=[1.0]), "Command.info is a list"),
        (lambda c, k: Command(c.u_N + 0j), "complex"),
    ],
)
def test_evaluate_checks_a_command_as_the_runner_does(make, words):
    inner = build(scenario_from_dict(SHORT)).controller
    policy = controller_policy(inner)
    res = evaluate(lambda obs, info: make(policy(obs, info), 0), SHORT)
    assert res.status == "error" and words in res.trajectory.message, res.trajectory.message


def test_controller_policy_and_simulate_agree_bit_for_bit():
    sim = quadpend.simulate(SHORT)
    ev = evaluate(controller_policy(build(scenario_from_dict(SHORT)).controller), SHORT)
    assert np.array_equal(sim.trajectory.x_true, ev.trajectory.x_true)


# ---- the CLI and the build ------------------------------------------------------------------------
def test_a_run_that_ends_as_error_exits_1_with_its_files_saved(tmp_path, capsys, monkeypatch):
    """A controller that raises is no result: ``quadpend run`` exits 1 (with or without --check), says
    which run on stderr, and keeps its recording and metrics."""
    scn = write_yaml(
        tmp_path,
        {
            "name": "broken",
            **SHORT,
            "controller": {"type": "lqr"},
            "disturbances": [{"type": "step", "force_N": {"x": 1.0}, "at_s": 0.5}],
        },
    )
    ok = cli_in_process(capsys, "run", str(scn), "--out", str(tmp_path / "ok"), "--no-record")
    assert ok.returncode == 0, ok.stderr
    import quadpend.plant.disturbances as D

    orig = D.DisturbanceSum.segment

    def broken(self, n, v_W=None):
        if n >= 250:  # the step's onset, 0.5 s
            raise RuntimeError("model bug")
        return orig(self, n, v_W)

    monkeypatch.setattr(D.DisturbanceSum, "segment", broken)
    out = cli_in_process(capsys, "run", str(scn), "--out", str(tmp_path / "bad"))
    assert out.returncode == 1 and "status error (data saved, see the lines above): broken" in out.stderr, out.stderr
    why = next(ln for ln in out.stderr.splitlines() if ln.startswith("broken: status error"))
    assert "at t = 0.5 s" in why and "RuntimeError" in why and "model bug" in why, (
        out.stderr
    )  # the cause, on the terminal
    m = json.loads((tmp_path / "bad" / "broken.metrics.json").read_text())
    assert m["status"] == "error" and "model bug" in m["message"] and (tmp_path / "bad" / "broken.rrd").stat().st_size


def test_a_factory_that_returns_no_controller_is_a_scenario_error():
    with pytest.raises(ScenarioError, match="controller: the factory returned NoneType, not a controller"):
        build(scenario_from_dict(SHORT), controller=lambda ctx: None)


def test_a_duration_off_the_control_grid_suggests_only_durations_that_run():
    with pytest.raises(ScenarioError, match=r"use 0\.1$"):
        build(scenario_from_dict({"timing": {"duration_s": 0.05}}))
    with pytest.raises(ScenarioError, match=r"use 1 or 1\.1$"):
        build(scenario_from_dict({"timing": {"duration_s": 1.05}}))
