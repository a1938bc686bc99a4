"""A hand-written policy -- PD loops and the mixer -- flown as a Gymnasium policy and scored with
``quadpend.envs.evaluate`` beside the shipped LQR, in the same metrics ``quadpend run`` writes.

    python examples/pd_policy.py --out runs/pd_policy [--record] [--episodes 5]

Writes OUT/pd/lqr_hover.metrics.json and OUT/lqr/lqr_hover.metrics.json (and .rrd with --record).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
import scipy.signal

import quadpend
import quadpend.envs  # registers quadpend/Balance-v0 and quadpend/Track-v0
from quadpend.core.params import make_params

# both run lqr_hover at 50 Hz: a PD cascade needs a faster loop than the LQR's 10 Hz
SCENARIO = "lqr_hover"
OVERRIDES = {"timing.ctrl_dt_s": 0.02}

# --8<-- [start:gains]
P = make_params("paper")  # lqr_hover's parameters (the env's: env.unwrapped.setup.params)
G = P.g_mps2
W2 = G / P.pendulum_length_m  # the pendulum's unstable pole, squared: r'' = (g / L) r - a_x, 1/s^2

# 1. outer loop, for x (and y alike): the horizontal acceleration a_x from the pendulum offset r and the
#    position x, on the 4-state model r'' = W2 r - a_x, x'' = a_x; gains by pole placement at 1-2.5 rad/s
A = np.array([[0, 1, 0, 0], [W2, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]], float)
B = np.array([[0], [-1], [0], [1]], float)
K_OUT = scipy.signal.place_poles(A, B, [-1.0, -1.5, -2.0, -2.5]).gain_matrix[0]  # a = -K_OUT @ (r, r', x, x')

# 2. inner loop: tilt and yaw PD, natural frequency 12 rad/s, damping 0.7 (angular accelerations, 1/s^2)
WN, ZETA = 12.0, 0.7
KP_ATT, KD_ATT = WN**2, 2 * ZETA * WN
KP_Z, KD_Z = 4.0, 4.0  # altitude PD: 1/s^2, 1/s
# --8<-- [end:gains]


# --8<-- [start:policy]
def pd_policy(obs: np.ndarray, info: dict) -> np.ndarray:
    """Rotor-thrust deviations from hover (N) from the 16 measured states (Balance-v0, lqr_hover)."""
    x = dict(zip(info["channels"], obs))
    ref = dict(zip(quadpend.STATES.names, info["x_ref"]))
    e = {k: x[k] - ref[k] for k in ("x", "xdot", "y", "ydot", "z", "zdot", "alpha")}
    # 1. the horizontal accelerations wanted (y mirrors x: s'' = W2 s + a_y)
    a_x = -K_OUT @ [x["r"], x["rdot"], e["x"], e["xdot"]]
    a_y = -K_OUT @ [-x["s"], -x["sdot"], e["y"], e["ydot"]]
    # 2. the tilt that makes them (a_x = g beta, a_y = -g gamma), and the body torques of a PD on it
    beta_ref, gamma_ref = a_x / G, -a_y / G
    Ixx, Iyy, Izz = P.vehicle_inertia_kgm2
    torque_B_Nm = [
        Ixx * (KP_ATT * (gamma_ref - x["gamma"]) - KD_ATT * x["gammadot"]),  # roll
        Iyy * (KP_ATT * (beta_ref - x["beta"]) - KD_ATT * x["betadot"]),  # pitch
        Izz * (-KP_ATT * e["alpha"] - KD_ATT * x["alphadot"]),  # yaw
    ]
    collective_N = P.total_mass_kg * (G - KP_Z * e["z"] - KD_Z * e["zdot"])
    # 3. the mixer: four rotor thrusts; the action is their deviation from hover
    return quadpend.mix(collective_N, torque_B_Nm, P) - P.hover_thrust_N


# --8<-- [end:policy]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/pd_policy", help="folder for every file written")
    ap.add_argument("--record", action="store_true", help="also write a .rrd per scored run")
    ap.add_argument("--episodes", type=int, default=5, help="random-start Balance-v0 episodes to fly")
    a = ap.parse_args(argv)
    out = Path(a.out)

    # --8<-- [start:evaluate]
    pd_res = quadpend.envs.evaluate(
        pd_policy, SCENARIO, overrides=OVERRIDES, actions="newtons", out=out / "pd", record=a.record
    )
    lqr = quadpend.make_controller({"type": "lqr"}, quadpend.load_scenario(SCENARIO, overrides=OVERRIDES))
    lqr_res = quadpend.envs.evaluate(
        quadpend.envs.controller_policy(lqr), SCENARIO, overrides=OVERRIDES, out=out / "lqr", record=a.record
    )
    print("policy  status  sim time [s]  settle x [s]  peak pend [deg]  final |x| [m]")
    for label, res in (("pd", pd_res), ("lqr", lqr_res)):
        m = res.metrics
        print(
            f"{label:7} {m['status']:7} {m['sim_time_s']:<13.1f} {m['settling_time_s']['x'] or float('nan'):<13.2f} "
            f"{m['peak_pendulum_angle_deg']:<16.2f} {m['final_abs_error']['x']:.4f}"
        )
    # --8<-- [end:evaluate]

    # the same policy on the registered task, from random starts (seeded: the same five every time)
    env = gym.make("quadpend/Balance-v0", overrides=OVERRIDES)
    up = 0
    for seed in range(a.episodes):
        obs, info = env.reset(seed=seed)
        terminated = truncated = False
        while not (terminated or truncated):
            obs, _reward, terminated, truncated, info = env.unwrapped.step_newtons(pd_policy(obs, info))
        up += not terminated
    env.close()
    print(f"Balance-v0: {up} of {a.episodes} random starts kept the pendulum up")
    return 0 if pd_res.status == "ok" else 1


if __name__ == "__main__":
    raise SystemExit(main())
