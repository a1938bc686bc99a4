"""Train a PPO policy (stable-baselines3) on ``quadpend/Balance-v0`` and score it beside the shipped
LQR with ``quadpend.envs.evaluate`` -- the same metrics as ``quadpend run``.

Needs the optional extra (``pip install -e ".[rl]"``); without stable-baselines3 it says so and exits
with status 1 before doing anything.

    python examples/train_sb3.py --out runs/rl [--steps 200000] [--seed 0]

Writes OUT/ppo_balance.zip (the policy) and OUT/ppo/lqr_hover.metrics.json.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/rl", help="folder for every file written")
    ap.add_argument("--steps", type=int, default=200_000, help="environment steps to train for")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if importlib.util.find_spec("stable_baselines3") is None:
        print(
            'train_sb3: stable-baselines3 is not installed; install the extra: pip install -e ".[rl]"', file=sys.stderr
        )
        return 1

    import gymnasium as gym
    from stable_baselines3 import PPO

    import quadpend
    import quadpend.envs  # registers quadpend/Balance-v0

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make("quadpend/Balance-v0")  # lqr_hover from random starts; pays 1 per step survived
    model = PPO("MlpPolicy", env, seed=a.seed, verbose=0)
    model.learn(total_timesteps=a.steps)
    model.save(out / "ppo_balance")

    # score the policy on lqr_hover's own start, as quadpend run scores a controller
    ppo = quadpend.envs.evaluate(
        lambda obs, info: model.predict(obs, deterministic=True)[0], "lqr_hover", out=out / "ppo"
    )
    lqr = quadpend.simulate("lqr_hover")
    for name, res in (("ppo", ppo), ("lqr", lqr)):
        m = res.metrics
        print(
            f"{name}: {m['status']} after {m['sim_time_s']:.1f} s, peak pendulum {m['peak_pendulum_angle_deg']:.1f} deg"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
