"""A sweep, as a pandas DataFrame: how far from upright the saturated LQR and the MPC recover on the
paper's +-0.1 N band. Writes the spec, runs ``quadpend sweep`` on it, loads the results table with
``quadpend.load_results`` and plots the peak pendulum angle against the start offset.

    python examples/sweep_dataframe.py --out runs/sweep_dataframe [--offsets 0.02 0.08] [--duration 3]

Writes OUT/reach.yaml, the results under OUT/reach/ and the plot OUT/reach.png. Needs pandas
(the [test] or [parquet] extra).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt

import quadpend

OFFSETS = [0.02, 0.04, 0.06, 0.08, 0.10, 0.12]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/sweep_dataframe", help="folder for every file written")
    ap.add_argument("--offsets", type=float, nargs="+", default=OFFSETS, help="start offsets r, m")
    ap.add_argument("--duration", type=float, help="simulated seconds per run (default: the base's 12 s)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)

    # 1. the spec: the base scenario and two axes, 2 x len(offsets) runs
    spec = out / "reach.yaml"
    spec.write_text(
        "name: reach\n"
        "base: lqr_saturated\n"
        "grid:\n"
        "  controller.type: [saturated_lqr, mpc]\n"
        f"  x0.r: [{', '.join(str(r) for r in a.offsets)}]\n"
        + (f"  timing.duration_s: [{a.duration}]\n" if a.duration else "")
    )
    # 2. run it serially (--workers 0); a second run of the same command finds every run done
    subprocess.run(
        [sys.executable, "-m", "quadpend", "sweep", str(spec), "--out", str(out), "--workers", "0"], check=True
    )

    # 3. the results table, one row per run
    df = quadpend.load_results(out / "reach")
    table = df.pivot_table(index="axis:x0.r", columns="axis:controller.type", values="peak_pendulum_angle_deg")
    print(table.round(1))
    print(df.groupby("axis:controller.type")["status"].value_counts().unstack(fill_value=0))

    # 4. the plot: a line per controller, a cross where the run did not end ok
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for ctype, g in df.sort_values("axis:x0.r").groupby("axis:controller.type"):
        (line,) = ax.plot(g["axis:x0.r"], g["peak_pendulum_angle_deg"], "o-", label=ctype)
        bad = g[g["status"] != "ok"]
        ax.plot(bad["axis:x0.r"], bad["peak_pendulum_angle_deg"], "x", color=line.get_color(), markersize=10)
    ax.set_xlabel("start offset r [m]")
    ax.set_ylabel("peak pendulum angle [deg]")
    ax.set_title("x: the run did not end ok")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "reach.png", dpi=120)
    print("plot:", out / "reach.png")


if __name__ == "__main__":
    main()
