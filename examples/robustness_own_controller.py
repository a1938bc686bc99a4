"""A robustness scorecard of your own controller: the LQR with integral action on the altitude
(examples/own_controller.py) beside the shipped LQR, against mass errors and a weak rotor.

    python examples/robustness_own_controller.py --out runs/robustness_own [--quick]

Writes OUT/integral_vs_lqr.yaml and the scorecard under OUT/integral_vs_lqr/ (scorecard.md, .png,
.parquet and results.parquet; scorecard_quick.* with --quick). Needs pandas to print the rates.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd

HERE = Path(__file__).resolve().parent  # holds own_controller.py

SPEC = """\
name: integral_vs_lqr
description: an LQR with integral action on altitude against the shipped LQR
base:
  model: {preset: physical}
  timing: {duration_s: 10.0}
  x0: {r: 0.01, x: 0.2}
  sensors:
    channels: full_state
    noise_std: {r: 2.0e-4, s: 2.0e-4, x: 2.0e-4, y: 2.0e-4, z: 2.0e-4}
controllers:
  lqr: {controller: {type: lqr}}
  integral_lqr: {controller: {type: "own_controller:IntegralLQR", integral_weight: 10.0}}
seeds: 5                       # noise seeds 0..4 per cell
quick_seeds: 2                 # --quick: seeds 0 and 1
x0_jitter: {r: 0.01, x: 0.05}  # the start differs per seed, the same for every controller
axes:
  mass:
    path: model.plant_scale.vehicle_mass_kg
    levels: {"x0.7": 0.7, "x1": null, "x1.3": 1.3}   # null: the base's value
    nominal: "x1"
  rotor_1:
    levels:
      "100%": {faults: []}
      "90%": {faults: [{type: rotor_loss, rotor: 1, effectiveness: 0.9}]}
    nominal: "100%"
success:
  status: ok
  final_abs_error.x: {max: 0.25}
  final_abs_error.y: {max: 0.25}
  final_abs_error.z: {max: 0.25}
"""


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/robustness_own", help="folder for every file written")
    ap.add_argument("--quick", action="store_true", help="only the spec's quick_seeds")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = out / "integral_vs_lqr.yaml"
    spec.write_text(SPEC)

    # own_controller must be importable by its name: its folder goes on PYTHONPATH
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")]))}
    cmd = [sys.executable, "-m", "quadpend", "robustness", str(spec), "--out", str(out), "--workers", "0"]
    subprocess.run([*cmd, "--quick"] if a.quick else cmd, env=env, check=True)

    stem = "scorecard_quick" if a.quick else "scorecard"
    card = pd.read_parquet(out / "integral_vs_lqr" / f"{stem}.parquet")
    rates = card.pivot_table(index=["axis", "level"], columns="controller", values="success_rate", sort=False)
    print(rates)


if __name__ == "__main__":
    main()
