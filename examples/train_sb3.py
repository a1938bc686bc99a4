"""Train a PPO policy (stable-baselines3) on ``quadpend/Balance-v0`` and score it against the shipped
regulation MPC and LQR with ``quadpend.envs.evaluate`` -- the same metrics as ``quadpend run``.

The rollouts come from quadpend's native vector env (``quadpend.envs.make_vec``: N envs whose
physics is stepped in one ``mujoco.rollout`` call per step), seen by stable-baselines3 through the
small ``SB3VecEnv`` adapter below (SB3 resets a finished env at once and hands its last observation
back in ``info["terminal_observation"]``; quadpend's vector env resets it on the next step, so the
adapter resets it right away through ``reset_mask``: the same draws). ``--envs 0`` trains on one
``QuadpendEnv``, as this example did before.

Not part of the test run. Needs the optional extra:  pip install -e ".[rl]"

    python examples/train_sb3.py [--steps 200000] [--envs 8] [--out runs/rl]

Prints (and writes to OUT/results.md) the training throughput and one row per controller on the
shipped ``lqr_hover`` start.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import quadpend
import quadpend.envs as E

BALANCE = {"r": (-0.02, 0.02), "s": (-0.02, 0.02), "x": (-0.2, 0.2), "y": (-0.2, 0.2)}
REWARD = {"Q": 1.0, "R": 0.1, "alive": 1.0}
ROW = "| {name} | {status} | {settle} | {peak:.2f} | {final:.4f} | {rms:.3f} | {sat:.1f} |"
#: PPO's rollout per update, over all envs (as the single-env setup's n_steps)
ROLLOUT_STEPS = 2048


def sb3_vec_env(venv):
    """quadpend's :class:`~quadpend.envs.QuadpendVectorEnv` as a stable-baselines3 ``VecEnv``."""
    from stable_baselines3.common.vec_env import VecEnv

    class SB3VecEnv(VecEnv):
        def __init__(self, venv):
            self.venv = venv
            super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

        def reset(self):
            seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
            obs, _ = self.venv.reset(seed=seeds)
            self._reset_seeds()
            return obs

        def step_async(self, actions):
            self._actions = np.asarray(actions, float)

        def step_wait(self):
            obs, rewards, term, trunc, _ = self.venv.step(self._actions)
            dones = term | trunc
            infos = [{} for _ in range(self.num_envs)]
            if dones.any():  # SB3's same-step reset: the last observation goes in the info
                for i in np.flatnonzero(dones).tolist():
                    infos[i]["terminal_observation"] = obs[i].copy()
                    infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                fresh, _ = self.venv.reset(options={"reset_mask": dones})
                obs[dones] = fresh[dones]
            return obs, rewards.astype(np.float32), dones, infos

        def close(self):
            self.venv.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.venv.envs[i], attr_name) for i in self._get_indices(indices)]

        def set_attr(self, attr_name, value, indices=None):
            for i in self._get_indices(indices):
                setattr(self.venv.envs[i], attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(self.venv.envs[i], method_name)(*args, **kwargs) for i in self._get_indices(indices)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False for _ in self._get_indices(indices)]

    return SB3VecEnv(venv)


def row(name: str, m: dict) -> str:
    settle = m["settling_time_s"].get("x")
    return ROW.format(
        name=name,
        status=m["status"],
        settle="-" if settle is None else f"{settle:.2f}",
        peak=m["peak_pendulum_angle_deg"],
        final=m["final_abs_error"].get("x", float("nan")),
        rms=m["rms_tracking_error_m"] or float("nan"),
        sat=100 * (m["saturated_fraction"] or 0.0),
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--envs", type=int, default=8, help="envs of the native vector env (0: one QuadpendEnv)")
    ap.add_argument("--out", default="runs/rl")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-eval", action="store_true", help="train only (throughput measurements)")
    a = ap.parse_args()
    import importlib.util
    import sys

    if importlib.util.find_spec("stable_baselines3") is None:
        print(
            'stable-baselines3 is not installed: pip install -e ".[rl]" (CPU torch first: see pyproject)',
            file=sys.stderr,
        )
        return 1
    from stable_baselines3 import PPO

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.envs:
        env = sb3_vec_env(E.make_vec("lqr_hover", a.envs, randomize=BALANCE, reward_weights=REWARD))
        n_steps = max(1, ROLLOUT_STEPS // a.envs)
    else:
        env, n_steps = E.QuadpendEnv("lqr_hover", randomize=BALANCE, reward_weights=REWARD), ROLLOUT_STEPS
    model = PPO("MlpPolicy", env, seed=a.seed, n_steps=n_steps, batch_size=256, gamma=0.99, verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=a.steps)
    train_s = time.perf_counter() - t0
    done = model.num_timesteps
    what = f"{a.envs} envs (quadpend.envs.make_vec)" if a.envs else "one QuadpendEnv"
    print(f"PPO on {what}: {done} env steps in {train_s:.1f} s = {done / train_s:.0f} steps/s")
    model.save(out / "ppo_balance")
    if a.no_eval:
        return 0

    ppo = E.evaluate(
        lambda obs, info: model.predict(obs, deterministic=True)[0], "lqr_hover", out=out / "ppo", record=True
    )
    mpc = quadpend.simulate("lqr_hover", controller={"type": "mpc", "Q": 10.0, "R": 0.1})
    lqr = quadpend.simulate("lqr_hover")
    lines = [
        f"PPO, {done} env steps on {what} ({train_s / 60:.1f} min on this machine, {done / train_s:.0f} "
        f"steps/s), seed {a.seed}; all from the lqr_hover start (r = 0.01 m, x = 0.2 m), paper preset",
        "",
        "| controller | status | settle x [s] | peak pendulum [deg] | final abs x [m] | RMS tracking [m] | saturated % |",
        "|---|---|---|---|---|---|---|",
        row("PPO (stable-baselines3)", ppo.metrics),
        row("regulation MPC (N = 20)", mpc.metrics),
        row("LQR", lqr.metrics),
    ]
    text = "\n".join(lines)
    print(text)
    (out / "results.md").write_text(text + "\n")
    np.save(out / "ppo_x.npy", ppo.state("x"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
