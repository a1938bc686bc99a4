"""Gymnasium env cost against the bare runner, and the vector env against Gymnasium's SyncVectorEnv,
crazyflow's CPU batch and its own bare batched physics, all measured in the same run (issues 15, 30).

Single env, the same 10 s LQR episode (``lqr_hover``, 100 control periods at 10 Hz, 50 physics steps each):
    runner      ``quadpend.pipeline.run`` with the shipped LQR controller (the baseline)
    env         ``QuadpendEnv.step`` driven by the same LQR as a policy (actions scaled to [-1, 1])
    vector x2   ``gymnasium.vector.SyncVectorEnv`` of two such envs (per env and period)
Vector envs, ``quadpend/Balance-v0`` (0.1 s control period, 2 ms RK4 physics), N envs, random actions
uniform in [-1, 1] (they fall within a few steps: autoresets included), steps/s over all envs:
    sync xN     ``gymnasium.vector.SyncVectorEnv`` of N ``QuadpendEnv`` (the baseline; goal: native >= 3x)
    native xN   ``quadpend.envs.make_vec`` (one ``mujoco.rollout`` call per step, ``nthread`` = the cores)
    crazyflow   crazyflow's ``ReachPosEnv`` batch of N worlds, 0.1 s / 2 ms (its default Euler), on the CPU,
                from its own venv (``--crazyflow PYTHON``; never a project dependency; goal: native >= it)
Overhead, N ``lqr_hover`` envs at rest upright, held at hover (no falls, no resets), at 10 Hz and 50 Hz:
    bare        the one rollout call a vector step makes, alone (N episodes' states, one period each)
    native      a whole vector step (goals: <= 1.2x bare at 10 Hz, <= 1.5x at 50 Hz)

Prints medians over interleaved repeats, the ratios against the baseline of each block, and the load
average (the machine is shared: ratios, not absolute numbers, are what carries over); ``--out FILE``
writes the same as JSON (``docs/data/bench_env.json`` is what docs/vector_env.md shows).

    python benchmarks/bench_env.py [--repeats 3] [--envs 8] [--crazyflow /path/to/venv/bin/python] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
from machine import machine  # benchmarks/machine.py

import quadpend.envs as E
from quadpend.pipeline import build, load_scenario, run
from quadpend.sim.batch import BatchPhysics

SCENARIO = "lqr_hover"
TASK = "quadpend/Balance-v0"
RATES_HZ = (10.0, 50.0)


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


# ---- vector envs ------------------------------------------------------------------------------------
def random_steps_s(venv, actions: np.ndarray) -> float:
    """Seconds per vector step over ``actions`` (n, N, 4), from where the env is (autoresets included)."""
    t = time.perf_counter()
    for a in actions:
        venv.step(a)
    return (time.perf_counter() - t) / len(actions)


class Crazyflow:
    """crazyflow's ReachPosEnv of N worlds in its own interpreter, kept alive (jitted once) and asked
    for timed runs of random steps over a pipe, so that its repeats interleave with ours."""

    CODE = r"""
import sys, time, json, numpy as np, jax
from crazyflow.envs import ReachPosEnv
n_envs = int(sys.argv[1])
env = ReachPosEnv(num_envs=n_envs, freq=10, device="cpu")   # 0.1 s control period; the sim at its 500 Hz
env.reset(seed=0)
for _ in range(5):
    env.step(env.action_space.sample())
print(json.dumps({"sim_hz": int(env.sim.freq), "substeps": int(env.n_substeps),
                  "integrator": str(env.sim.integrator), "dynamics": str(env.sim.dynamics)}), flush=True)
for line in sys.stdin:
    n = int(line)
    acts = [env.action_space.sample() for _ in range(n)]
    t = time.perf_counter()
    for a in acts:
        out = env.step(a)
    jax.block_until_ready(out[1])
    print((time.perf_counter() - t) / n, flush=True)
"""

    def __init__(self, python: str, n_envs: int):
        self.proc = subprocess.Popen(
            [python, "-I", "-c", self.CODE, str(n_envs)],  # isolated: not this repository's folders on its path
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            cwd=tempfile.gettempdir(),
        )
        line = "\n"
        while line and not line.startswith("{"):  # (its imports print notes, e.g. of a missing warp)
            line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"{python}: crazyflow did not start (is it installed in that venv?)")
        self.about = json.loads(line)

    def step_s(self, n_steps: int) -> float:
        self.proc.stdin.write(f"{n_steps}\n")
        self.proc.stdin.flush()
        return float(self.proc.stdout.readline())

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


def bare_rollout_s(venv, physics: BatchPhysics, n_calls: int) -> float:
    """Seconds per call of the one rollout a vector step makes: every env's episode, one period, from
    its current state with its current inputs (nothing else)."""
    eps = [e.episode for e in venv.envs]
    ep0, spc, N = eps[0], eps[0].spc, len(eps)
    models = [e.setup.plant.model for e in eps]
    nstate, ninput = ep0.full.shape[1], mujoco.mj_stateSize(models[0], ep0._spec_in)
    state0 = np.stack([e.full[e.n_rec - 1] for e in eps])
    inputs = np.empty((N, spc, ninput))
    for j, e in enumerate(eps):
        mujoco.mj_getState(models[j], e.setup.plant.data, inputs[j, 0], ep0._spec_in)
        inputs[j, 1:] = inputs[j, 0]
    state = np.empty((N, spc, nstate))
    sens = np.empty((N, spc, models[0].nsensordata))
    workers = [mujoco.MjData(models[0]) for _ in range(physics.nthread)]
    roll = physics._rollout
    t = time.perf_counter()
    for _ in range(n_calls):
        roll.rollout(models, workers, state0, inputs, control_spec=ep0._spec_in, skip_checks=True, nstep=spc,
                     state=state, sensordata=sens)  # fmt: skip
    return (time.perf_counter() - t) / n_calls


def hover_steps_s(venv, n_steps: int) -> float:
    """Seconds per vector step at the hover action (from a fresh reset: no falls, no resets)."""
    venv.reset(seed=0)
    a = venv.hover_action
    t = time.perf_counter()
    for _ in range(n_steps):
        venv.step(a)
    return (time.perf_counter() - t) / n_steps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--envs", type=int, default=8, help="envs in the vector blocks")
    ap.add_argument("--steps", type=int, default=60, help="vector steps per timed run")
    ap.add_argument("--crazyflow", default=None, help="python of a venv with crazyflow installed")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    # single env
    scn = load_scenario(SCENARIO)
    setup = build(scn)
    K = setup.n_ctrl
    env = E.QuadpendEnv(SCENARIO)
    policy = _policy(setup)
    envs = [lambda: E.QuadpendEnv(SCENARIO) for _ in range(2)]
    venv2 = gym.vector.SyncVectorEnv(envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    vpols = [_policy(build(scn)) for _ in range(2)]
    # vector blocks
    N = a.envs
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(TASK) for _ in range(N)])
    native = E.make_vec(TASK, N)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1.0, 1.0, (a.steps, N, 4))
    sync.reset(seed=0)
    native.reset(seed=0)
    cf = Crazyflow(a.crazyflow, N) if a.crazyflow else None
    # at rest upright (x0 = 0, no randomised start) the hover action holds: no falls, no resets
    still = {"x0": {}, "timing.duration_s": 3600.0}
    hover = {hz: E.make_vec(SCENARIO, N, overrides={**still, "timing.ctrl_dt_s": 1.0 / hz}) for hz in RATES_HZ}
    n_hover = {hz: max(10, int(a.steps * hz / 10.0)) for hz in RATES_HZ}
    # warm up
    runner_s(setup), env_s(env, policy), vector_s(venv2, vpols, K - 1)
    random_steps_s(sync, acts[:5]), random_steps_s(native, acts[:5])
    if cf:
        cf.step_s(5)
    for hz in RATES_HZ:
        hover_steps_s(hover[hz], 5), bare_rollout_s(hover[hz], hover[hz]._physics, 5)
    res: dict[str, list[float]] = {}

    def add(key: str, v: float) -> None:
        res.setdefault(key, []).append(v)

    for _ in range(a.repeats):
        add("runner (baseline)", runner_s(setup) / K)
        add("env", env_s(env, policy) / K)
        add("vector x2 (per env)", vector_s(venv2, vpols, K - 1) / (2 * (K - 1)))
        add("sync", random_steps_s(sync, acts))
        add("native", random_steps_s(native, acts))
        if cf:
            add("crazyflow", cf.step_s(a.steps))
        for hz in RATES_HZ:
            add(f"bare@{hz:g}", bare_rollout_s(hover[hz], hover[hz]._physics, n_hover[hz]))
            add(f"native@{hz:g}", hover_steps_s(hover[hz], n_hover[hz]))
    venv2.close(), sync.close(), native.close()
    for v in hover.values():
        v.close()
    if cf:
        cf.close()
    load1 = os.getloadavg()[0]
    med = {k: statistics.median(v) for k, v in res.items()}
    rows = []

    def row(block, case, sec_per, n_envs, base, goal=None, higher_is_better=False):
        ratio = (base / sec_per if higher_is_better else sec_per / base) if base else None
        met = None if goal is None or ratio is None else (ratio >= goal if higher_is_better else ratio <= goal)
        rows.append(
            {
                "block": block,
                "case": case,
                "us_per_step": sec_per * 1e6,
                "steps_per_s": n_envs / sec_per,
                "ratio": ratio,
                "goal": goal,
                "goal_is_min": higher_is_better,
                "met": met,
            }
        )

    b = med["runner (baseline)"]
    row("single", "runner (baseline)", b, 1, None)
    row("single", "env", med["env"], 1, b, 1.3)
    row("single", "vector x2 (per env)", med["vector x2 (per env)"], 1, b)
    s = med["sync"]
    row("vector", f"sync x{N} (baseline)", s, N, None)
    row("vector", f"native x{N}", med["native"], N, s, 3.0, higher_is_better=True)
    if cf:
        row("vector", f"crazyflow x{N}", med["crazyflow"], N, s, higher_is_better=True)
        rows.append(
            {
                "block": "vector",
                "case": f"native x{N} / crazyflow x{N}",
                "ratio": med["crazyflow"] / med["native"],
                "goal": 1.0,
                "goal_is_min": True,
                "met": med["crazyflow"] / med["native"] >= 1.0,
            }
        )
    for hz, goal in zip(RATES_HZ, (1.2, 1.5)):
        bare = med[f"bare@{hz:g}"]
        row(f"overhead {hz:g} Hz", f"bare rollout x{N} @ {hz:g} Hz (baseline)", bare, N, None)
        row(f"overhead {hz:g} Hz", f"native x{N} @ {hz:g} Hz", med[f"native@{hz:g}"], N, bare, goal)
    nthread = BatchPhysics().nthread
    doc = {
        "command": "python benchmarks/bench_env.py " + " ".join(sys.argv[1:]),
        "machine": machine(),
        "cpu_count": os.cpu_count(),
        "nthread": nthread,
        "load_average_1min": {"start": round(load0, 2), "end": round(load1, 2)},
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "gymnasium": gym.__version__,
        "repeats": a.repeats,
        "envs": N,
        "vector_steps_per_run": a.steps,
        "crazyflow": cf.about if cf else None,
        "date": time.strftime("%Y-%m-%d"),
        "rows": rows,
    }
    print(
        f"{SCENARIO} / {TASK}: {a.repeats} interleaved repeats, medians; {N} envs, nthread {nthread}; "
        f"machine: {machine()}; load average {load0:.1f} at the start, {load1:.1f} at the end"
    )
    if cf:
        print(f"crazyflow: {cf.about}")
    print(f"{'case':34s} {'us / step':>10s} {'steps/s':>9s} {'ratio':>8s}  goal")
    for r in rows:
        if "us_per_step" not in r:
            print(f"{r['case']:34s} {'':>10s} {'':>9s} {r['ratio']:7.2f}x  >= 1x {'ok' if r['met'] else 'MISS'}")
            continue
        ratio = "" if r["ratio"] is None else f"{r['ratio']:7.2f}x"
        goal = ""
        if r["goal"] is not None:
            goal = f"{'>=' if r['goal_is_min'] else '<='} {r['goal']:g}x {'ok' if r['met'] else 'MISS'}"
        print(f"{r['case']:34s} {r['us_per_step']:10.0f} {r['steps_per_s']:9.0f} {ratio:>8s}  {goal}")
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
