"""The native vector env (issue 30): ``make_vec`` steps N envs' physics in one rollout call; env i
must be, bit for bit, the single env reset with the same seed and given the same actions, under
Gymnasium's next-step autoreset, whatever ends its episodes and whenever."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.utils.passive_env_checker import data_shares_objects

import quadpend.envs as E

INFO_KEYS = ("x_true", "x_ref", "t_s", "u_applied_N", "valid", "status", "message")


def same(a, b) -> bool:
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


class NextStep:
    """N single envs driven as Gymnasium's vector envs drive theirs (next-step autoreset)."""

    def __init__(self, envs):
        self.envs, self.auto = envs, [False] * len(envs)

    def reset(self, seeds):
        self.auto = [False] * len(self.envs)
        return [e.reset(seed=s) for e, s in zip(self.envs, seeds)]

    def step(self, actions):
        out = []
        for i, (e, a) in enumerate(zip(self.envs, actions)):
            if self.auto[i]:
                obs, info = e.reset()
                out.append((obs, 0.0, False, False, info))
            else:
                out.append(e.step(a))
            self.auto[i] = out[-1][2] or out[-1][3]
        return out


def assert_matches(vec_out, single_out, step):
    obs, rew, term, trunc, infos = vec_out
    for i, (o, r, te, tr, info) in enumerate(single_out):
        where = (step, i)
        assert same(obs[i], o), where
        assert rew[i] == r or (np.isnan(rew[i]) and np.isnan(r)), (where, rew[i], r)
        assert (term[i], trunc[i]) == (te, tr), where
        for key in INFO_KEYS:
            assert infos[f"_{key}"][i], (where, key)
            v = infos[key][i]
            assert (v == info[key]) if isinstance(v, str) else same(v, info[key]), (where, key)
        for key, v in info["reference_extras"].items():
            assert infos["reference_extras"][key][i] == v, (where, key)


SCENARIOS = {
    "Balance-v0, 10 Hz": ("quadpend/Balance-v0", {}),
    "Balance-v0, 50 Hz, latency 2, 15 ms lag, physical": (
        "quadpend/Balance-v0",
        {
            "overrides": {
                "timing.ctrl_dt_s": 0.02,
                "timing.latency_steps": 2,
                "model.preset": "physical",
                "model.overrides": {"motor_tau_s": 0.015},
            }
        },
    ),
    "noisy gusts, 1 s episodes (truncations)": (
        "lqr_noisy_gusts",
        {"overrides": {"timing.duration_s": 1.0}, "randomize": {"r": (-0.01, 0.01)}},
    ),
    "circle reference, observed": ("paper/fig14_adaptive_circle", {"observe_reference": True}),
    "rotor fault at 0.35 s": (
        "lqr_hover",
        {
            "overrides": {
                "model.preset": "physical",
                "timing.duration_s": 2.0,
                "faults": [{"type": "rotor_loss", "rotor": 2, "effectiveness": 0.9, "at_s": 0.35}],
            },
            "randomize": {"x": (-0.1, 0.1)},
        },
    ),
}


@pytest.mark.parametrize("label", list(SCENARIOS))
@pytest.mark.parametrize("num_envs", [1, 3, 8])
def test_env_i_is_the_single_env_with_the_same_seed_bit_for_bit(label, num_envs):
    task, kw = SCENARIOS[label]
    n_steps = 45 if num_envs < 8 else 25
    venv = E.make_vec(task, num_envs, nthread=2, **kw)
    if task.startswith("quadpend/"):
        singles = [gym.make(task, **kw).unwrapped for _ in range(num_envs)]
    else:
        singles = [E.QuadpendEnv(task, **kw) for _ in range(num_envs)]
    ref = NextStep(singles)
    rng = np.random.default_rng(num_envs)
    obs, infos = venv.reset(seed=7)
    got = ref.reset([7 + i for i in range(num_envs)])
    assert_matches((obs, np.zeros(num_envs), np.zeros(num_envs, bool), np.zeros(num_envs, bool), infos),
                   [(o, 0.0, False, False, i) for o, i in got], "reset")  # fmt: skip
    ended = np.zeros(num_envs, int)
    for t in range(n_steps):
        # mostly hover-ish, with bursts that topple some envs at different steps
        a = (
            venv.hover_action
            + rng.normal(0, 0.05, (num_envs, 4))
            + (rng.random((num_envs, 1)) < 0.15) * rng.normal(0, 1.0, (num_envs, 4))
        )
        out = venv.step(a)
        assert_matches(out, ref.step(a), t)
        ended += out[2] | out[3]
    assert venv.observation_space.contains(out[0].astype(venv.observation_space.dtype))
    if label != "circle reference, observed":  # (the adaptive circle's start stays up at these actions)
        assert ended.sum() >= 1, "no episode ended: the test would not see an autoreset"
    venv.close()


def test_autoreset_is_next_step_and_documented():
    kw = dict(overrides={"timing.duration_s": 0.3}, randomize={"x": (-0.1, 0.1)})
    venv = E.make_vec("lqr_hover", 2, nthread=1, **kw)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert "next-step" in type(venv).__doc__
    venv.reset(seed=0)
    for _ in range(3):
        *_, term, trunc, _ = venv.step(venv.hover_action)
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, infos = venv.step(np.full((2, 4), 1.0))  # the action is ignored: a reset
    assert (rew == 0).all() and not term.any() and not trunc.any() and (infos["t_s"] == 0).all()
    fresh = E.QuadpendEnv("lqr_hover", **kw)
    first, _ = fresh.reset(seed=0)
    again, _ = fresh.reset()  # the unseeded reset that follows a seeded one: its generator continues
    assert same(obs[0], again) and not same(obs[0], first)
    venv.close()


def test_seeds_masks_and_misuse():
    venv = E.make_vec("quadpend/Balance-v0", 3, nthread=1)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(venv.hover_action)
    a, _ = venv.reset(seed=5)
    b, _ = venv.reset(seed=[5, 6, 7])
    c, _ = venv.reset(seed=[6, 6, 6])
    assert same(a, b) and same(c[0], c[2]) and not same(a[0], c[0]) and len({o.tobytes() for o in a}) == 3
    venv.step(venv.hover_action)
    before = venv.envs[1].episode.k
    obs, infos = venv.reset(seed=[None, 9, None], options={"reset_mask": np.array([False, True, False])})
    assert venv.envs[1].episode.k == 0 and venv.envs[0].episode.k == before == 1
    assert infos["_x_true"].tolist() == [False, True, False]
    assert same(obs[1], gym.make("quadpend/Balance-v0").unwrapped.reset(seed=9)[0])
    for bad in (np.zeros((2, 4)), np.full((3, 4), np.nan), np.zeros((3, 5))):
        with pytest.raises(ValueError):
            venv.step(bad)
    with pytest.raises(ValueError, match="one seed per env"):
        venv.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.zeros(3, bool)})
    with pytest.raises(ValueError, match="options"):
        venv.reset(options={"bad": 1})
    with pytest.raises(ValueError, match="num_envs"):
        E.make_vec("quadpend/Balance-v0", 0)
    venv.close()


def test_returned_data_is_fresh_and_gymnasium_builds_it():
    """What a learner keeps from a step is not overwritten by the next (Gymnasium's data-reuse check),
    and ``gymnasium.make_vec`` with the vector entry point builds the same env."""
    venv = gym.make_vec("quadpend/Balance-v0", 4, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, E.QuadpendVectorEnv)
    ours = E.make_vec("quadpend/Balance-v0", 4)
    o1, _ = venv.reset(seed=3)
    o2, _ = ours.reset(seed=3)
    assert data_equivalence(o1, o2, exact=True)
    s1 = venv.step(venv.unwrapped.hover_action)
    s2 = venv.step(venv.unwrapped.hover_action)
    assert not data_shares_objects(s1[0], s2[0]) and not data_shares_objects(s1[4], s2[4])
    assert not data_shares_objects(o1, s1[0])
    assert s1[0].shape == (4, 16) and s1[1].dtype == np.float64 and s1[2].dtype == np.bool_
    venv.close(), ours.close()


def test_gymnasium_vector_wrappers_work_on_it():
    venv = gym.wrappers.vector.RecordEpisodeStatistics(E.make_vec("lqr_hover", 2, overrides={"timing.duration_s": 0.2}))
    venv.reset(seed=0)
    for _ in range(2):
        *_, infos = venv.step(venv.unwrapped.hover_action)
    assert infos["_episode"].all() and (infos["episode"]["l"] == 2).all()
    venv.close()


def test_one_rollout_call_per_step_when_nothing_changes_inside_a_period():
    venv = E.make_vec("lqr_hover", 8, overrides={"x0": {}}, nthread=2)
    venv.reset(seed=0)
    for _ in range(10):
        venv.step(venv.hover_action)
    assert venv._physics.calls == 10
    venv.close()


def test_the_docs_page_is_current_and_its_numbers_come_from_the_benchmarks():
    import importlib.util
    import json

    from helpers import REPO

    spec = importlib.util.spec_from_file_location("vector_env_doc", REPO / "scripts" / "vector_env_doc.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--check"]) == 0, "docs/explanation/vector-env.md is stale: run python scripts/vector_env_doc.py"
    data = json.loads((REPO / "docs" / "data" / "bench_env.json").read_text())
    page = (REPO / "docs" / "explanation" / "vector-env.md").read_text()
    native = next(r for r in data["rows"] if r["case"] == f"native x{data['envs']}")
    assert f"{native['steps_per_s']:.0f}" in page and data["machine"].split(", load")[0] in page
