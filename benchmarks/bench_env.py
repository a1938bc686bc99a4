"""Gymnasium env cost per control period against the bare runner, measured in the same run (issue 15).

The same 10 s LQR episode (``lqr_hover``, 100 control periods at 10 Hz, 50 physics steps each):
    runner      ``quadpend.pipeline.run`` with the shipped LQR controller (the baseline)
    env         ``QuadpendEnv.step`` driven by the same LQR as a policy (actions scaled to [-1, 1])
    vector x2   ``gymnasium.vector.SyncVectorEnv`` of two such envs (per env and period)
Prints medians over repeats, env steps per second, and the ratio to the runner (goal: <= 1.3x).

    python benchmarks/bench_env.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
from machine import machine  # benchmarks/machine.py

import quadpend.envs as E
from quadpend.pipeline import build, load_scenario, run

SCENARIO = "lqr_hover"


def _policy(setup):
    pol = E.controller_policy(setup.controller)
    lo, hi = setup.context.u_lower_N, setup.context.u_upper_N
    return lambda obs, info: 2.0 * (pol(obs, info).u_N - lo) / (hi - lo) - 1.0  # a Command's thrusts, N


def runner_s(setup) -> float:
    t = time.perf_counter()
    tr = run(setup)
    assert tr.status == "ok"
    return time.perf_counter() - t


def env_s(env, policy) -> float:
    t = time.perf_counter()
    obs, info = env.reset()
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(policy(obs, info))
        done = term or trunc
    assert info["status"] == "ok"
    return time.perf_counter() - t


def _one(infos: dict, i: int) -> dict:
    """Env ``i``'s info out of a vector env's stacked infos (a nested dict is stacked per key)."""
    return {k: (_one(v, i) if isinstance(v, dict) else v[i]) for k, v in infos.items() if not k.startswith("_")}


def vector_s(venv, policies, n_steps: int) -> float:
    t = time.perf_counter()
    obs, infos = venv.reset(seed=[0, 1])
    for _ in range(n_steps):
        acts = np.stack([p(o, _one(infos, i)) for i, (p, o) in enumerate(zip(policies, obs))])
        obs, _, _, _, infos = venv.step(acts)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    scn = load_scenario(SCENARIO)
    setup = build(scn)
    K = setup.n_ctrl
    env = E.QuadpendEnv(SCENARIO)
    policy = _policy(setup)
    envs = [lambda: E.QuadpendEnv(SCENARIO) for _ in range(2)]
    venv = gym.vector.SyncVectorEnv(envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    vpols = [_policy(build(scn)) for _ in range(2)]
    runner_s(setup), env_s(env, policy), vector_s(venv, vpols, K - 1)  # warm up
    res = {"runner (baseline)": [], "env": [], "vector x2 (per env)": []}
    for _ in range(a.repeats):
        res["runner (baseline)"].append(runner_s(setup) / K)
        res["env"].append(env_s(env, policy) / K)
        res["vector x2 (per env)"].append(vector_s(venv, vpols, K - 1) / (2 * (K - 1)))
    venv.close()
    base = statistics.median(res["runner (baseline)"])
    print(
        f"{SCENARIO}: {K} control periods of {scn.timing.ctrl_dt_s:g} s, {a.repeats} repeats, medians; "
        f"machine: {machine()}"
    )
    print(f"{'case':22s} {'us / period':>12s} {'steps/s':>9s} {'vs runner':>10s}  goal")
    for k, v in res.items():
        med = statistics.median(v)
        goal = "" if k.startswith("runner") else ("<= 1.3x " + ("ok" if med / base <= 1.3 else "MISS"))
        print(f"{k:22s} {med * 1e6:12.0f} {1 / med:9.0f} {med / base:9.2f}x  {goal}")


if __name__ == "__main__":
    main()
