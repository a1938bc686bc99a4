"""The Gymnasium environment (issue 15): the API checker, seeding, vector envs, the same numbers as
``quadpend run``, rendering."""

import ctypes.util
import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import quadpend
import quadpend.envs as E
from helpers import cli

VOLATILE = ("wall_time_s", "real_time_factor", "compute_ms", "deadline_misses")


def _stable(m: dict) -> dict:
    """The deterministic fields of a metrics document (timings vary run to run, also solve_ms)."""
    out = {k: v for k, v in m.items() if k not in VOLATILE}
    if "controller" in out:
        out["controller"] = {k: v for k, v in out["controller"].items() if not k.endswith("_ms")}
    return out


#: the one warning Gymnasium's checker may give a quadpend env, and why it is right: an observation
#: is what the sensors read (positions, angles and rates with noise), which has no finite bound
EXPECTED_CHECKER_WARNINGS = (
    "A Box observation space maximum value is infinity",
    "A Box observation space minimum value is -infinity",
)
QUADPEND_IDS = sorted(i for i in gym.registry if i.startswith("quadpend/"))


@pytest.mark.parametrize("env_id", QUADPEND_IDS)
def test_env_checker_passes_on_every_registered_task_without_an_unexpected_warning(env_id):
    import warnings

    from gymnasium.utils.env_checker import check_env

    assert len(QUADPEND_IDS) >= 2
    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    unexpected = [str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED_CHECKER_WARNINGS)]
    assert not unexpected, unexpected


def test_same_seed_same_episode_bit_for_bit():
    def episode(seed):
        env = gym.make("quadpend/Balance-v0")
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs]
        for _ in range(15):
            obs, r, term, trunc, info = env.step(env.action_space.sample() * 0.1)
            out.append(np.r_[obs, r, info["x_true"]])
            if term or trunc:
                break
        return np.concatenate(out)

    a, b, c = episode(3), episode(3), episode(4)
    assert np.array_equal(a, b) and (a.shape != c.shape or not np.array_equal(a, c))


def test_noise_streams_follow_the_seed():
    env = E.QuadpendEnv("lqr_noisy_gusts")
    o1, _ = env.reset(seed=1)
    o1b, _ = env.reset(seed=1)
    o2, _ = env.reset(seed=2)
    assert np.array_equal(o1, o1b) and not np.array_equal(o1, o2)


def test_the_shipped_lqr_as_a_policy_reproduces_quadpend_run(tmp_path):
    p = cli("run", "lqr_hover", "--out", str(tmp_path / "cli"))
    assert p.returncode == 0, p.stderr
    ref = quadpend.simulate("lqr_hover")
    res = E.evaluate(
        E.controller_policy(ref.setup.controller), "lqr_hover", actions="newtons", out=tmp_path / "env", record=True
    )
    assert res.status == "ok"
    assert np.array_equal(res.trajectory.x_true, ref.trajectory.x_true)  # the same code path: bit for bit
    scaled = E.evaluate(
        lambda obs, info: (
            2
            * (E.controller_policy(ref.setup.controller)(obs, info).u_N - res.setup.context.u_lower_N)
            / (res.setup.context.u_upper_N - res.setup.context.u_lower_N)
            - 1
        ),
        "lqr_hover",
    )
    assert np.max(np.abs(scaled.trajectory.x_true - ref.trajectory.x_true)) < 1e-9  # through the [-1, 1] scaling
    cli_m = json.loads((tmp_path / "cli" / "lqr_hover.metrics.json").read_text())
    env_m = json.loads((tmp_path / "env" / "lqr_hover.metrics.json").read_text())
    assert json.dumps(_stable(cli_m)) == json.dumps(_stable(env_m))  # every deterministic field, same source
    from rerun.chunk import RrdReader  # the env's recording holds the run, read back with rerun's own API

    paths = set(RrdReader(str(tmp_path / "env" / "lqr_hover.rrd")).store().schema().entity_paths())
    assert {"/states/x/true", "/states/r/true", "/inputs/applied"} <= paths, sorted(paths)


def test_a_random_policy_falls_and_is_terminated_with_a_penalty():
    env = E.QuadpendEnv("lqr_hover")
    env.reset(seed=0)
    rewards, term = [], False
    for _ in range(100):
        _, r, term, trunc, info = env.step(np.ones(4) * np.array([1, -1, 1, -1]))
        rewards.append(r)
        if term or trunc:
            break
    assert term and info["status"] in ("fell", "diverged") and all(r <= 0 for r in rewards)


def test_truncation_at_the_scenario_duration():
    env = E.QuadpendEnv({"timing": {"duration_s": 0.5}})
    env.reset(seed=0)
    hover = -2 * env.lo / (env.hi - env.lo) - 1  # the action that is a zero thrust deviation
    n, trunc = 0, False
    while not trunc:
        _, _, term, trunc, _ = env.step(hover)
        n += 1
        assert not term
    assert n == 5


@pytest.mark.parametrize("vector", ["sync", "async"])
def test_vector_envs(vector):
    make = [lambda: gym.make("quadpend/Balance-v0") for _ in range(4)]
    venv = gym.vector.SyncVectorEnv(make) if vector == "sync" else gym.vector.AsyncVectorEnv(make)
    try:
        obs, _ = venv.reset(seed=[0, 1, 2, 3])
        assert obs.shape == (4, 16) and len({o.tobytes() for o in obs}) == 4  # seeded starts differ
        for _ in range(3):
            obs, r, _term, _trunc, _ = venv.step(np.zeros((4, 4)))
        assert obs.shape == (4, 16) and r.shape == (4,)
    finally:
        venv.close()


def test_rgb_array_render():
    # a floor under the vehicle (the frame's lower rows are lit, grey), and the vehicle in view: its red
    # and blue rotors (saturated pixels) inside the frame, not at its edges
    code = (
        "import quadpend.envs as E, numpy as np; env = E.QuadpendEnv('lqr_hover', render_mode='rgb_array', width=160,"
        " height=120); env.reset(seed=0); img = env.render().astype(int); r, g, b = img[..., 0], img[..., 1], img[..., 2];"
        " rotor = ((r > 150) & (g < 120) & (b < 120)) | ((b > 150) & (r < 120)); ys, xs = np.nonzero(rotor);"
        " floor = img[-10:].mean(axis=(0, 1));"
        " print(img.shape, int(ys.size > 4 and 5 < ys.min() and ys.max() < 115 and 5 < xs.min() and xs.max() < 155),"
        " int(floor.min() > 60 and np.ptp(floor) < 40))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
    )
    if out.returncode and ("EGL" in out.stderr or "OpenGL" in out.stderr or "gl" in out.stderr.lower()):
        pytest.skip(f"no OpenGL context here (install libegl1 / libosmesa6): {out.stderr.strip().splitlines()[-1]}")
    assert out.stdout.split() == ["(120,", "160,", "3)", "1", "1"], out.stderr[-1500:]


def test_rerun_render_writes_a_recording(tmp_path):
    import rerun as rr  # noqa: F401

    path = tmp_path / "env.rrd"
    env = E.QuadpendEnv("lqr_hover", render_mode="rerun", rerun_path=path)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(4))
    env.close()
    from rerun.chunk import RrdReader

    store = RrdReader(str(path)).store()
    paths = set(store.schema().entity_paths())
    assert {"/world/vehicle", "/states/x/true", "/states/r/true"} <= paths
    x = [
        v
        for c in store.stream().filter(is_static=False)
        if c.entity_path == "/states/x/true"
        for v in c.to_record_batch().column("Scalars:scalars").to_pylist()
    ]
    assert (
        len(x) == 6 and x[-1][0]
    )  # the reset and five steps == pytest.approx(env.setup.plant.state()[quadpend.STATES.index("x")])


# ---- what an independent audit of the env broke (each now a test) ------------------------------
def test_invalid_actions_raise_and_a_nan_policy_ends_evaluate_with_an_error():
    env = E.QuadpendEnv("lqr_hover")
    env.reset(seed=0)
    for bad in (np.full(4, np.nan), np.zeros(3), np.zeros((1, 4)), None):
        with pytest.raises((ValueError, TypeError)):
            env.step(bad)
    res = E.evaluate(lambda o, i: np.full(4, np.nan) if i["t_s"] >= 0.5 else np.zeros(4), "lqr_hover")
    assert res.status == "error" and "not" in res.trajectory.message and res.trajectory.tc_s.size == 5


def test_step_after_the_end_raises_and_a_start_beyond_a_bound_terminates_at_once():
    env = E.QuadpendEnv({"timing": {"duration_s": 0.2}})
    env.reset(seed=0)
    env.step(env.hover_action)
    *_, trunc, _ = env.step(env.hover_action)
    assert trunc
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.hover_action)
    env = E.QuadpendEnv("lqr_hover", overrides={"termination.max_abs": {"x": 0.1}})
    obs, info = env.reset(seed=0)
    assert obs.shape == (16,) and info["status"] == "diverged"
    _, _, term, trunc, _ = env.step(env.hover_action)
    assert term and not trunc


def test_unseeded_envs_get_their_own_noise():
    a, b = E.QuadpendEnv("lqr_noisy_gusts"), E.QuadpendEnv("lqr_noisy_gusts")
    assert not np.array_equal(a.reset()[0], b.reset()[0])


def test_the_final_observation_is_measured_not_the_true_state():
    env = E.QuadpendEnv("lqr_noisy_gusts", overrides={"timing.duration_s": 0.3})
    env.reset(seed=0)
    trunc = False
    while not trunc:
        obs, _, term, trunc, info = env.step(env.hover_action)
        assert not term
    assert not np.allclose(obs, env.setup.sensors.clean(info["x_true"]), atol=1e-6)


def test_hover_action_is_zero_thrust_deviation_on_an_asymmetric_band():
    env = E.QuadpendEnv("lqr_noisy_gusts")
    env.reset(seed=0)
    env.step(env.hover_action)
    assert np.allclose(env.episode.u_app[0], 0.0, atol=1e-12) and not np.allclose(env.hover_action, 0.0)


@pytest.mark.parametrize("name, duration", [("paper/fig14_adaptive_circle", 3.0), ("paper/fig11_output_mpc", 6.0)])
def test_controller_policy_reproduces_simulate_with_its_diagnostics(name, duration):
    over = {"timing.duration_s": duration}
    ref = quadpend.simulate(name, overrides=over)
    ctrl = quadpend.simulate(name, overrides=over).setup.controller  # a fresh controller of the same design
    res = E.evaluate(E.controller_policy(ctrl), name, overrides=over)
    assert np.array_equal(res.trajectory.x_true, ref.trajectory.x_true)
    assert _stable(res.metrics) == _stable(ref.metrics)  # the diagnostics too (d_hat metrics, expect verdict)
    assert res.ok == ref.ok


def test_the_registered_tasks_pay_for_balancing_not_for_falling():
    def ret(policy_name):
        env = gym.make("quadpend/Track-v0", overrides={"timing.duration_s": 6.0}).unwrapped
        obs, info = env.reset(seed=0)
        pol = E.controller_policy(
            quadpend.simulate("paper/fig11_output_mpc", overrides={"timing.duration_s": 0.1}).setup.controller
        )
        total, done = 0.0, False
        while not done:
            u = pol(obs, info).u_N if policy_name == "mpc" else np.zeros(4)
            obs, r, term, trunc, info = env.step_newtons(u)
            total, done = total + r, term or trunc
        return total, term

    (mpc, mpc_fell), (zero, zero_fell) = ret("mpc"), ret("zero")
    assert not mpc_fell and zero_fell and mpc > zero


def test_rendering_needs_a_context_and_rerun_a_path():
    with pytest.raises(ValueError, match="rerun_path"):
        E.QuadpendEnv("lqr_hover", render_mode="rerun")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "PYOPENGL_PLATFORM")}
    code = "import quadpend.envs as E; e = E.QuadpendEnv('lqr_hover', render_mode='rgb_array'); e.reset(seed=0); e.render()"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 1 and "MUJOCO_GL=egl" in out.stderr, out.stderr[-1000:]


@pytest.mark.parametrize("gl", ["osmesa", "glfw"])
def test_a_backend_without_its_library_says_what_to_install(gl):
    """MUJOCO_GL=osmesa without libOSMesa (PyOpenGL's NullFunctionError) or glfw without a display (MuJoCo's
    FatalError): one RuntimeError naming the backend and what to install, not the library's own error."""
    if gl == "osmesa" and ctypes.util.find_library("OSMesa"):
        pytest.skip("libOSMesa is installed here")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM")}
    code = "import quadpend.envs as E; e = E.QuadpendEnv('lqr_hover', render_mode='rgb_array'); e.reset(seed=0); e.render()"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**env, "MUJOCO_GL": gl})
    last = out.stderr.strip().splitlines()[-1]
    assert out.returncode == 1 and last.startswith(
        "RuntimeError: render_mode='rgb_array': no OpenGL context with " + gl
    ), last
    assert "libosmesa6" in last and "libegl1" in last


def test_step_before_any_reset_says_so():
    env = E.QuadpendEnv("lqr_hover")
    with pytest.raises(RuntimeError, match="no episode has started: call reset"):
        env.step(env.hover_action)


def test_reset_options_are_checked_and_an_observed_reference_is_appended():
    env = E.QuadpendEnv("paper/fig14_adaptive_circle", observe_reference=True)
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"bad": 1})
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape == (16 + 16 + 3,)
    assert np.array_equal(obs[16:32], info["x_ref"])


# ---- where a user points the env next: rate, latency, motor lag, preset, heading, noise, seed --------
ENVELOPE = [
    (
        "lqr, 50 Hz, latency 2, 15 ms lag, physical",
        {
            "model": {"preset": "physical", "overrides": {"motor_tau_s": 0.015}},
            "timing": {"duration_s": 2.0, "ctrl_dt_s": 0.02, "latency_steps": 2},
            "controller": {"type": "lqr"},
        },
    ),
    (
        "mpc at a 2.5 rad heading, 20 Hz",
        {
            "timing": {"duration_s": 2.0, "ctrl_dt_s": 0.05},
            "x0": {"alpha": 2.5, "x": 0.1, "r": 0.01},
            "references": {"setpoints": [{"at_s": 0.0, "alpha": 2.5}]},
            "controller": {"type": "mpc", "horizon": 10},
            "constraints": {"r": 0.25},
        },
    ),
    (
        "lqr, noisy gusts, 100 Hz recording",
        {
            "timing": {"duration_s": 2.0},
            "seed": 7,
            "recording": {"rate_hz": 100.0},
            "sensors": {"noise_std": 0.001},
            "disturbances": [{"type": "gust", "std_N": {"x": 0.02, "y": 0.02}}],
        },
    ),
]


@pytest.mark.parametrize("label, scn", ENVELOPE, ids=[e[0] for e in ENVELOPE])
def test_controller_policy_reproduces_simulate_off_the_shipped_scenarios(label, scn):
    ref = quadpend.simulate(scn)
    res = E.evaluate(E.controller_policy(quadpend.simulate(scn).setup.controller), scn)
    assert ref.status == res.status == "ok", (ref.trajectory.message, res.trajectory.message)
    assert np.array_equal(res.trajectory.x_true, ref.trajectory.x_true)
    assert _stable(res.metrics) == _stable(ref.metrics)


def test_evaluate_records_the_seed_it_ran_with(tmp_path):
    """``evaluate(..., seed=s)`` equals ``simulate(seed=s)`` and says so in its metrics and scenario."""
    from quadpend.pipeline import build

    policy = E.controller_policy(build(quadpend.load_scenario("lqr_noisy_gusts")).controller)
    res = E.evaluate(policy, "lqr_noisy_gusts", seed=3, out=tmp_path)
    ref = quadpend.simulate("lqr_noisy_gusts", seed=3)
    assert np.array_equal(res.trajectory.x_true, ref.trajectory.x_true)
    assert res.metrics["seed"] == 3 == res.scenario.seed
    assert json.loads((tmp_path / "lqr_noisy_gusts.metrics.json").read_text())["seed"] == 3


@pytest.mark.parametrize("case", ["fall", "blow_up"])
def test_the_last_step_returns_the_state_and_time_the_episode_ended_at(case):
    """A fall or a blow-up ends the episode inside a control period: the last step's observation, info
    and reward describe the trajectory's last state and time, not MuJoCo's state at the end of the period
    (an audit found r 0.452 for 0.434, t 0.4 for 0.384 and rewards of -inf after a blow-up)."""
    over = (
        {"x0": {"r": 0.2, "x": 0.2}}
        if case == "fall"
        else {"disturbances": [{"type": "step", "at_s": 0.503, "force_N": {"x": 1e12}}], "x0": {"r": 0.01}}
    )
    env = E.QuadpendEnv({"model": {"preset": "paper"}, "timing": {"duration_s": 3.0}, **over})
    obs, info = env.reset(seed=0)
    terminated = False
    while not terminated:
        obs, reward, terminated, truncated, info = env.step(env.hover_action)
        assert not truncated
    tr = env.trajectory()
    assert info["status"] == ("fell" if case == "fall" else "diverged") and tr.t_s[-1] < info["t_s"] + 1e-12
    assert info["t_s"] == pytest.approx(tr.t_s[-1], abs=1e-12) and 0 < tr.t_s[-1] % 0.1 < 0.1 - 1e-9
    np.testing.assert_allclose(info["x_true"], tr.x_true[-1], atol=1e-12)
    assert np.isfinite(obs).all() and np.isfinite(reward)


@pytest.mark.parametrize("given", ["lqr", {"type": "lqr"}, "config"])
def test_controller_policy_takes_a_config_and_reproduces_the_run(given):
    import quadpend
    from quadpend.controllers import registry

    if given == "config":
        given = registry.validate({"type": "lqr"})
    res = E.evaluate(E.controller_policy(given, "lqr_hover"), "lqr_hover")
    ref = quadpend.simulate("lqr_hover")
    assert res.status == "ok" and np.array_equal(res.trajectory.x_true, ref.trajectory.x_true)


def test_controller_policy_refuses_what_is_neither_a_controller_nor_a_config():
    with pytest.raises(TypeError, match="controller_policy takes a controller"):
        E.controller_policy(42)
