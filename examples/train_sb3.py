"""Train a PPO policy (stable-baselines3) on ``quadpend/Balance-v0`` and score it against the shipped
regulation MPC and LQR with ``quadpend.envs.evaluate`` -- the same metrics as ``quadpend run``.

Not part of the test run. Needs the optional extra:  pip install -e ".[rl]"

    python examples/train_sb3.py [--steps 200000] [--out runs/rl]

Prints (and writes to OUT/results.md) one row per controller on the shipped ``lqr_hover`` start.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import quadpend
import quadpend.envs as E

BALANCE = {"r": (-0.02, 0.02), "s": (-0.02, 0.02), "x": (-0.2, 0.2), "y": (-0.2, 0.2)}
ROW = "| {name} | {status} | {settle} | {peak:.2f} | {final:.4f} | {rms:.3f} | {sat:.1f} |"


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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--out", default="runs/rl")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    from stable_baselines3 import PPO

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    env = E.QuadpendEnv("lqr_hover", randomize=BALANCE, reward_weights={"Q": 1.0, "R": 0.1, "alive": 1.0})
    model = PPO("MlpPolicy", env, seed=a.seed, n_steps=2048, batch_size=256, gamma=0.99, verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=a.steps)
    train_s = time.perf_counter() - t0
    model.save(out / "ppo_balance")

    ppo = E.evaluate(lambda obs, info: model.predict(obs, deterministic=True)[0], "lqr_hover", out=out, record=True)
    mpc = quadpend.simulate("lqr_hover", controller={"type": "mpc", "Q": 10.0, "R": 0.1})
    lqr = quadpend.simulate("lqr_hover")
    lines = [
        f"PPO, {a.steps} env steps ({train_s / 60:.1f} min on this machine), seed {a.seed}; "
        "all from the lqr_hover start (r = 0.01 m, x = 0.2 m), paper preset",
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


if __name__ == "__main__":
    main()
