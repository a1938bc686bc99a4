"""Batched physics (issue 30): ``run_many`` steps many closed loops' physics in one ``mujoco.rollout``
call per period, the controllers one by one; every trajectory must be bit for bit the serial
``run`` of its setup, statuses and messages too, whatever ends the runs and wherever."""

import numpy as np
import pytest

import quadpend
from quadpend.pipeline import build, load_scenario, run
from quadpend.sim import batch as B
from quadpend.sim.runner import Episode
from quadpend.sim.scenario import scenario_from_dict

ARRAYS = ("t_s", "x_true", "qpos", "qvel", "force_W", "torque_W", "y", "valid", "x_ref", "x_hat", "u_cmd_N",
          "u_applied_N", "thrust_cmd_N", "thrust_N")  # fmt: skip
PAPER = {"model": {"preset": "paper"}}

#: runs that end in every way a run ends, on different model sizes, with runs of steps of every length
CASES = {
    "lqr ok": {"timing": {"duration_s": 2.0}},
    "lqr falls": {**PAPER, "x0": {"r": 0.2, "x": 0.2}, "timing": {"duration_s": 3.0}},
    "bad accelerations inside a period": {
        **PAPER,
        "x0": {"r": 0.01},
        "timing": {"duration_s": 1.0},
        "disturbances": [{"type": "step", "at_s": 0.503, "force_N": {"x": 1e12}}],
    },
    "x beyond its bound": {"x0": {"x": 0.2}, "timing": {"duration_s": 2.0}, "termination": {"max_abs": {"x": 0.21}}},
    "mpc, noisy gusts (runs of every length)": {
        "controller": {"type": "mpc", "horizon": 5},
        "seed": 3,
        "timing": {"duration_s": 1.5},
        "sensors": {"noise_std": 0.001},
        "disturbances": [{"type": "gust", "std_N": {"x": 0.02, "y": 0.02}}],
    },
    "50 Hz, latency 2, 15 ms lag, physical (another model size)": {
        "model": {"preset": "physical", "overrides": {"motor_tau_s": 0.015}},
        "timing": {"duration_s": 1.0, "ctrl_dt_s": 0.02, "latency_steps": 2},
    },
    "rotor fault at 0.55 s (a private model, a change inside a period)": {
        "model": {"preset": "physical"},
        "timing": {"duration_s": 1.5},
        "faults": [{"type": "rotor_loss", "rotor": 1, "effectiveness": 0.8, "at_s": 0.55}],
    },
    "dryden turbulence": {
        "model": {"preset": "physical"},
        "timing": {"duration_s": 1.0},
        "disturbances": [{"type": "dryden", "severity": "moderate"}],
    },
}


def same(a, b) -> bool:
    """Bit for bit, NaNs included."""
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def assert_same_trajectory(got, want, label=""):
    for name in ARRAYS:
        assert same(getattr(got, name), getattr(want, name)), (label, name)
    assert sorted(got.info) == sorted(want.info), label
    for key in got.info:
        if key not in ("solve_ms", "relin_ms"):
            assert same(got.info[key], want.info[key]), (label, key)
    assert (got.status, got.message) == (want.status, want.message), label


def _setups(cases):
    return [build(load_scenario(c)) for c in cases]


@pytest.mark.parametrize("nthread", [1, 2])
def test_run_many_is_run_bit_for_bit(nthread):
    cases = list(CASES.values())
    serial = [run(s) for s in _setups(cases)]
    physics = B.BatchPhysics(nthread)
    batched = B.run_many(_setups(cases), physics=physics)
    for label, got, want in zip(CASES, batched, serial):
        assert_same_trajectory(got, want, label)
    assert physics.calls > 0
    assert {t.status for t in serial} >= {"ok", "fell", "diverged"}  # the envelope of endings is covered
    physics.close()


@pytest.mark.parametrize("step", [0, 25, 48, 49])
def test_a_warning_on_any_step_of_a_period_ends_the_batched_run_where_the_serial_one_ends(step):
    """The vehicle coasts at 1 km/s (2 m a physics step) towards MuJoCo's 1e10 m limit on qpos, which
    it crosses at ``step``: the warning lands there (49: the last step of the first period, which a
    rollout's shared worker MjData hides; only the probe step shows it). The planted bug of reading
    the rollout without its probe row moves the end of the step-49 run to t = 0.1 s: red."""
    scn = {**PAPER, "timing": {"duration_s": 1.0}, "termination": {"max_abs": {}},
           "x0": {"x": 1e10 - 2.0 * (step - 0.5), "xdot": 1000.0}}  # fmt: skip
    want = run(build(load_scenario(scn)))
    assert want.status == "diverged" and want.message == f"MuJoCo reported bad positions at t = {step * 0.002:g} s"
    others = [build(load_scenario(CASES["lqr ok"])) for _ in range(2)]  # a batch of three
    got = B.run_many([build(load_scenario(scn)), *others], nthread=2)[0]
    assert_same_trajectory(got, want, step)


def test_groups_split_by_model_size_and_memory():
    setups = _setups([CASES["lqr ok"], CASES["50 Hz, latency 2, 15 ms lag, physical (another model size)"]] * 2)
    assert B.groups(setups) == [[0, 2], [1, 3]]
    one = B.budget.run_bytes(setups[0].n_ctrl * setups[0].steps_per_ctrl + 1, setups[0].n_ctrl)
    assert B.groups(setups, max_bytes=one) == [[0], [2], [1], [3]]  # one run at a time fits


def test_a_bug_inside_one_period_ends_only_that_run(monkeypatch):
    """A disturbance model that raises in one run: that run ends as error, as run() ends it (the same
    trajectory, status and message); the others of the batch are the serial runs."""
    cases = [CASES["lqr ok"], CASES["mpc, noisy gusts (runs of every length)"], CASES["lqr ok"]]
    serial = [run(s) for s in _setups(cases)]
    dist_type = type(_setups(cases[1:2])[0].disturbances)
    orig = dist_type.segment

    def broken(self, n, v_W):
        if n >= 400:
            raise RuntimeError("injected disturbance bug")
        return orig(self, n, v_W)

    monkeypatch.setattr(dist_type, "segment", broken)
    broken_alone = run(_setups(cases[1:2])[0])
    got = B.run_many(_setups(cases), nthread=2)
    assert_same_trajectory(got[0], serial[0])
    assert_same_trajectory(got[2], serial[2])
    assert_same_trajectory(got[1], broken_alone)
    assert got[1].status == "error" and "injected disturbance bug" in got[1].message


def test_an_interrupt_ends_every_run_of_the_batch_where_it_stands(monkeypatch):
    setups = _setups([CASES["lqr ok"]] * 3)
    calls = []
    orig = B.BatchPhysics._rollout_group

    def interrupted(self, *a):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return orig(self, *a)

    monkeypatch.setattr(B.BatchPhysics, "_rollout_group", interrupted)
    eps = []
    monkeypatch.setattr(B, "Episode", lambda s: eps.append(Episode(s)) or eps[-1])
    with pytest.raises(KeyboardInterrupt):
        B.run_many(setups, nthread=2)
    for ep in eps:
        assert ep.status == "interrupted" and ep.k == 3 and len(ep.infos) == 3
        assert ep.state().tolist() == ep.setup.plant.state().tolist() == ep.trajectory().x_true[-1].tolist()


def _deterministic(d: dict) -> dict:
    """A metrics document or a results row without its timings (wall time, compute time, solve ms)."""
    return {
        k: (_deterministic(v) if isinstance(v, dict) else v)
        for k, v in d.items()
        if not any(t in k for t in ("wall", "real_time", "_ms", "deadline"))
    }


def test_simulate_many_is_simulate():
    cases = [CASES["lqr ok"], {"timing": {"duration_s": -1.0}}, CASES["lqr falls"]]
    got = quadpend.pipeline.simulate_many(cases, nthread=2)
    assert isinstance(got[1], quadpend.ScenarioError)
    for c, res in zip([cases[0], cases[2]], [got[0], got[2]]):
        ref = quadpend.simulate(c)
        assert_same_trajectory(res.trajectory, ref.trajectory)
        assert _deterministic(res.metrics) == _deterministic(ref.metrics)


def test_sweep_batches_give_the_rows_of_runs_alone():
    from quadpend.apps import sweep

    cases = [*CASES.values(), {"timing": {"duration_s": 0.3}, "disturbances": [{"type": "nope"}]}]
    items = []
    for i, c in enumerate(cases):
        try:
            scn = scenario_from_dict(c).model_dump(mode="json")
        except quadpend.ScenarioError:
            scn = {**scenario_from_dict({}).model_dump(mode="json"), "disturbances": [{"type": "nope"}]}
        items.append({"run_id": f"{i:016x}", "axes": {"i": i}, "scenario": scn})
    alone = sweep.run_batch(items, batched=False)
    together = sweep.run_batch(items, nthread=2, batched=True)
    assert [_deterministic(r) for r in together] == [_deterministic(r) for r in alone]
    assert together[-1]["status"] == "error" and {r["status"] for r in together[:-1]} >= {"ok", "fell", "diverged"}
