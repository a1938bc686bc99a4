"""Your own controller: an LQR with integral action on the altitude, registered with quadpend and run
from the Python API, from a scenario file with ``quadpend run`` and in a sweep.

    python examples/own_controller.py --out runs/own_controller [--duration 10]

Everything is written under OUT. The module is also importable as ``own_controller`` (put this folder
on PYTHONPATH): YAML names the class ``own_controller:IntegralLQR``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path
from typing import ClassVar

import numpy as np
import scipy.linalg
from pydantic import Field

import quadpend


# --8<-- [start:config]
class IntegralLQRConfig(quadpend.ControllerConfig):  # strict: a misspelt YAML key is an error
    q: float = Field(10.0, gt=0, description="state weight: Q = q I")
    r: float = Field(0.1, gt=0, description="input weight: R = r I")
    integral_weight: float = Field(10.0, ge=0, description="weight on the altitude error's integral (0: plain LQR)")


# --8<-- [end:config]


# --8<-- [start:controller]
@quadpend.register("integral_lqr", config=IntegralLQRConfig)
class IntegralLQR:
    diagnostics: ClassVar = {
        "effort_N": quadpend.Diagnostic("N", description="sum of |thrust deviations|"),
        "z_integral_ms": quadpend.Diagnostic("m*s", description="integral of the altitude error"),
    }

    def __init__(self, config: IntegralLQRConfig, context: quadpend.DesignContext):
        m = context.discrete_model()  # the hover model, ZOH at the scenario's control period
        self.dt = context.ctrl_dt_s
        self.iz = quadpend.STATES.index("z")
        # the augmented model: the 16 states and zeta, with zeta[k+1] = zeta[k] + dt * (z[k] - z_ref)
        n = m.n + (1 if config.integral_weight > 0 else 0)
        A, B = np.zeros((n, n)), np.zeros((n, m.m))
        A[: m.n, : m.n], B[: m.n] = m.A, m.B
        Q = config.q * np.eye(n)
        if n > m.n:
            A[m.n, m.n], A[m.n, self.iz] = 1.0, self.dt
            Q[m.n, m.n] = config.integral_weight
        R = config.r * np.eye(m.m)
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        self.K, self.k_int = K[:, : m.n], (K[:, m.n] if n > m.n else np.zeros(m.m))
        self.idx = [context.channels.index(name) for name in quadpend.STATES.names]  # needs full_state
        self.zeta = 0.0

    def reset(self):
        self.zeta = 0.0

    def step(self, meas, ref):
        x = meas.y[self.idx]  # measured channels -> the 16 states, by name
        e = x - ref.x_ref
        u = -self.K @ e - self.k_int * self.zeta  # rotor-thrust deviations from hover, N
        self.zeta += self.dt * e[self.iz]
        info = {"effort_N": float(np.abs(u).sum()), "z_integral_ms": self.zeta}
        return quadpend.Command(u, info, x_hat=x)


# --8<-- [end:controller]


def use_from_python(out: Path, duration_s: float) -> None:
    # --8<-- [start:api]
    base = {
        "name": "hover",
        "model": {"preset": "physical"},
        "timing": {"duration_s": duration_s},
        "x0": {"r": 0.01, "x": 0.2},
    }
    # with no integral action, the design is the shipped LQR's (the same Q = 10 I, R = 0.1 I)
    mine = quadpend.simulate(base, controller=IntegralLQRConfig(integral_weight=0.0))
    shipped = quadpend.simulate(base, controller={"type": "lqr", "Q": 10.0, "R": 0.1})
    print(
        "largest state difference to the shipped LQR:", np.abs(mine.trajectory.x_true - shipped.trajectory.x_true).max()
    )

    # a truth plant 30 % heavier than the design: the shipped LQR hovers below its setpoint
    heavier = {**base, "model": {"preset": "physical", "plant_scale": {"vehicle_mass_kg": 1.3}}}
    for label, ctrl in (("lqr", {"type": "lqr"}), ("integral_lqr", IntegralLQRConfig())):
        res = quadpend.simulate({**heavier, "name": f"heavier_{label}"}, controller=ctrl)
        print(f"{label}: {res.status}, final |z error| {res.metrics['final_abs_error']['z']:.4f} m")
        res.save(out / "api")  # <name>.rrd and <name>.metrics.json
    # --8<-- [end:api]


def use_from_yaml(out: Path, duration_s: float) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
    # --8<-- [start:yaml]
    (out / "integral_lqr.yaml").write_text(
        "name: integral_lqr\n"
        "model:\n"
        "  preset: physical\n"
        "  plant_scale: {vehicle_mass_kg: 1.3}\n"
        f"timing: {{duration_s: {duration_s}}}\n"
        "x0: {r: 0.01, x: 0.2}\n"
        'controller: {type: "own_controller:IntegralLQR", integral_weight: 10.0}\n'
    )
    quadpend_cli = [sys.executable, "-m", "quadpend"]  # the `quadpend` command of this environment
    subprocess.run([*quadpend_cli, "run", str(out / "integral_lqr.yaml"), "--out", str(out)], env=env, check=True)
    # --8<-- [end:yaml]


def use_in_a_sweep(out: Path, duration_s: float) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
    quadpend_cli = [sys.executable, "-m", "quadpend"]
    # --8<-- [start:sweep]
    (out / "integral_sweep.yaml").write_text(
        "name: integral_sweep\n"
        "base: integral_lqr.yaml\n"  # relative to the spec's folder
        "grid:\n"
        "  controller.integral_weight: [0.0, 1.0, 10.0]\n"
    )
    subprocess.run(
        [*quadpend_cli, "sweep", str(out / "integral_sweep.yaml"), "--out", str(out / "sweeps"), "--workers", "0"],
        env=env,
        check=True,
    )
    df = quadpend.load_results(out / "sweeps" / "integral_sweep")
    print(df[["axis:controller.integral_weight", "status", "final_abs_error.z"]])
    # --8<-- [end:sweep]


HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/own_controller", help="folder for every file written")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    use_from_python(out, a.duration)
    use_from_yaml(out, a.duration)
    use_in_a_sweep(out, a.duration)


if __name__ == "__main__":
    main()
