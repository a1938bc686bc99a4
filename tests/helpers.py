"""Shared test helpers: write scenarios to temp files and run the real CLI in a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def write_yaml(tmp_path: Path, data: dict | str, name: str = "scn.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return p


def cli(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """Run ``python -m quadpend.apps.cli ARGS`` (the same entry point as the ``quadpend`` script)."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "quadpend.apps.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=kw.get("cwd", REPO))


def run_paper(name: str, seed: int | None = None):
    """Build and run a shipped paper scenario in process (with another noise ``seed`` if given):
    (trajectory, metrics)."""
    from quadpend.core.paths import scenarios_dir
    from quadpend.sim.runner import build, run, score
    from quadpend.sim.scenario import load_scenario

    path = scenarios_dir() / f"paper/{name}.yaml"
    scn = load_scenario(path)
    if seed is not None:
        scn = scn.model_copy(update={"seed": seed})
    setup = build(scn, str(path))
    tr = run(setup)
    return tr, score(setup, tr)
