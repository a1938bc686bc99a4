"""Shared test helpers: write scenarios to temp files and run the real CLI in a subprocess (or its
entry point in process)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]


def rerun_exe() -> str:
    """The ``rerun`` CLI of this interpreter's environment (found whether or not the venv is activated:
    never through PATH)."""
    exe = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    assert exe.exists(), f"rerun-sdk's CLI is not installed beside {sys.executable}"
    return str(exe)


def write_yaml(tmp_path: Path, data: dict | str, name: str = "scn.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return p


def cli(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """Run ``python -m quadpend ARGS`` (the same entry point as the ``quadpend`` script)."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run(
        [sys.executable, "-m", "quadpend", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=kw.get("cwd", REPO),
    )


def cli_in_process(capsys, *args: str) -> subprocess.CompletedProcess:
    """``quadpend ARGS`` through the same entry point (:func:`quadpend.apps.cli.main`) in this process:
    no interpreter start-up. The exit code is ``main``'s return value (or argparse's ``SystemExit``),
    stdout and stderr are what it printed. An exception that ``main`` lets escape (what would be a
    traceback in a subprocess) fails the test. Each behaviour class keeps a real subprocess test too."""
    from quadpend.apps.cli import main

    capsys.readouterr()  # drop what the test printed before
    try:
        code = main(list(args))
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(["quadpend", *args], code, out, err)


def run_paper(name: str, seed: int | None = None):
    """Build and run a shipped paper scenario in process (with another noise ``seed`` if given):
    (trajectory, metrics)."""
    from quadpend.pipeline import simulate

    res = simulate(f"paper/{name}", seed=seed)
    return res.trajectory, res.metrics


def synthetic(
    t_s,
    x_true,
    x_ref,
    ctrl_dt_s: float,
    L: float = 0.565,
    u_applied_N=None,
    band_N: float = 1.0,
    info=None,
    u_cmd_N=None,
):
    """A trajectory without a plant or controller (for metrics with hand-computed answers): record-rate
    ``x_true`` (T, 16) at ``t_s`` (T,), control-rate ``x_ref`` (K, 16), commands ``u_applied_N`` (K, 4)
    (default 0) inside a symmetric band of ``band_N`` (``u_cmd_N``: the commands before clipping, default
    the applied ones), diagnostics ``info`` (name -> (K,) or (K, m))."""
    import numpy as np

    from quadpend.sim.trajectory import Trajectory

    K, T = x_ref.shape[0], t_s.size
    u = np.zeros((K, 4)) if u_applied_N is None else np.asarray(u_applied_N, float)
    return Trajectory(
        name="synthetic",
        ctrl_dt_s=ctrl_dt_s,
        steps_per_record=1,
        pendulum_length_m=L,
        u_lower_N=np.full(4, -band_N),
        u_upper_N=np.full(4, band_N),
        t_s=t_s,
        x_true=x_true,
        qpos=np.zeros((T, 1)),
        qvel=np.zeros((T, 1)),
        force_W=np.zeros((T, 3)),
        torque_W=np.zeros((T, 3)),
        tc_s=np.arange(K) * ctrl_dt_s,
        meas_names=(),
        y=np.zeros((K, 0)),
        valid=np.zeros((K, 0), bool),
        x_ref=x_ref,
        x_hat=np.full((K, 16), np.nan),
        u_cmd_N=u if u_cmd_N is None else np.asarray(u_cmd_N, float),
        u_applied_N=u,
        thrust_cmd_N=u + 1.0,
        thrust_N=np.ones((T, 4)),
        compute_s=np.zeros(K),
        info=dict(info or {}),
        wall_s=1.0,
    )


# ---- the MPC tests' design: the paper's bounds and start (shared by test_mpc, test_osqp_path, test_qp_backends)
def _spread():
    from quadpend.core.layout import STATES

    return STATES.vector(
        {
            **PAPER_BOUNDS,
            "x": 1,
            "y": 1,
            "z": 1,
            "alpha": 0.5,
            "rdot": 0.5,
            "sdot": 0.5,
            "betadot": 1,
            "gammadot": 1,
            "alphadot": 1,
        }
    )


PAPER_BOUNDS = {"r": 0.25, "s": 0.25, "beta": 0.5, "gamma": 0.5, "xdot": 4.0, "ydot": 4.0, "zdot": 4.0}
PAPER_X0 = {"beta": 0.1, "s": 0.05, "y": 0.12, "z": 0.1, "alpha": 0.12, "r": 0.01, "x": 0.2}
SPREAD = _spread()  # per-state spread of the accuracy states (the constraint box, and comparable for the rest)
U_TOL = 1e-5  # first-input agreement required of every backend


def world_to_yaw_by_hand(x_W: dict[str, float], psi: float) -> dict[str, float]:
    """The 16-state's planar quantities in the frame turned by ``psi`` about world z, written out:
    a world vector v becomes Rz(-psi) v. Position and velocity are world vectors; the pendulum's
    world offset is (r, -s) (``s`` is measured along -y), so (r, -s) is the vector that turns."""
    c, s = math.cos(psi), math.sin(psi)
    rz_minus = np.array([[c, s], [-s, c]])  # Rz(-psi)
    out = dict(x_W)
    for a, b in (("x", "y"), ("xdot", "ydot")):
        out[a], out[b] = rz_minus @ np.array([x_W[a], x_W[b]])
    for a, b in (("r", "s"), ("rdot", "sdot")):
        wx, wy = rz_minus @ np.array([x_W[a], -x_W[b]])  # the world vector (r, -s), turned
        out[a], out[b] = wx, -wy  # and read back as (r, s)
    return out
