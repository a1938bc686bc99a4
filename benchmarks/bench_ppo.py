"""PPO's training throughput (stable-baselines3, ``examples/train_sb3.py``'s setup) on one
``QuadpendEnv`` (as the example trained before) against quadpend's native vector env of N envs, the
same total rollout (2048 steps per update), measured in the same run, interleaved repeats, medians.
Needs the optional ``rl`` extra (``pip install torch==2.13.0 && pip install stable-baselines3``).

    python benchmarks/bench_ppo.py [--steps 16384] [--envs 8] [--repeats 1] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

from machine import machine  # benchmarks/machine.py

import quadpend.envs as E


def _example():
    """examples/train_sb3.py as a module (its setup and SB3 adapter), loaded from its file."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "examples" / "train_sb3.py"
    spec = importlib.util.spec_from_file_location("train_sb3", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


T = _example()


def steps_per_s(n_envs: int, steps: int) -> float:
    from stable_baselines3 import PPO

    if n_envs:
        env = T.sb3_vec_env(E.make_vec("lqr_hover", n_envs, randomize=T.BALANCE, reward_weights=T.REWARD))
        n_steps = T.ROLLOUT_STEPS // n_envs
    else:
        env, n_steps = E.QuadpendEnv("lqr_hover", randomize=T.BALANCE, reward_weights=T.REWARD), T.ROLLOUT_STEPS
    model = PPO("MlpPolicy", env, seed=0, n_steps=n_steps, batch_size=256, gamma=0.99, verbose=0)
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    return model.num_timesteps / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=16384)
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    import torch

    load0 = os.getloadavg()[0]
    got: dict[str, list[float]] = {"single": [], "vector": []}
    for _ in range(a.repeats):
        got["single"].append(steps_per_s(0, a.steps))
        got["vector"].append(steps_per_s(a.envs, a.steps))
    load1 = os.getloadavg()[0]
    single, vector = statistics.median(got["single"]), statistics.median(got["vector"])
    print(
        f"PPO, {a.steps} env steps per run, {a.repeats} repeat(s), medians; torch {torch.__version__} "
        f"({torch.get_num_threads()} threads); machine: {machine()}; load average {load0:.1f} -> {load1:.1f}"
    )
    print(f"one QuadpendEnv (before)       {single:8.0f} steps/s")
    print(f"make_vec, {a.envs} envs (after)      {vector:8.0f} steps/s  {vector / single:.2f}x")
    if a.out:
        doc = {
            "command": "python benchmarks/bench_ppo.py " + " ".join(sys.argv[1:]),
            "machine": machine(),
            "load_average_1min": {"start": round(load0, 2), "end": round(load1, 2)},
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
            "steps": a.steps,
            "envs": a.envs,
            "repeats": a.repeats,
            "date": time.strftime("%Y-%m-%d"),
            "single_steps_per_s": single,
            "vector_steps_per_s": vector,
            "speedup": vector / single,
        }
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
