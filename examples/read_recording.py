"""Read a quadpend recording (.rrd) back in Python with Rerun's own chunk API.

    python examples/read_recording.py [FILE.rrd] [--out FOLDER]

With no file it simulates ``lqr_hover`` first and saves it under FOLDER (default: a temporary folder).
Prints the recording's entities, the true x against the reference, and the run's status from the
metrics stored in the recording.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

# --8<-- [start:read]
from rerun.chunk import RrdReader


def entities(path) -> list[str]:
    """Every entity path in the recording."""
    return sorted(RrdReader(str(path)).store().schema().entity_paths())


def series(path, entity: str, column: str = "Scalars:scalars") -> tuple[np.ndarray, np.ndarray]:
    """(t_s, values) of a time series entity, e.g. "/states/x/true"; values (n,) or (n, k)."""
    t, v = [], []
    for chunk in RrdReader(str(path)).store().stream().filter(is_static=False):
        if chunk.entity_path == entity:
            rb = chunk.to_record_batch()
            t += [d.total_seconds() for d in rb.column("sim_time").to_pylist()]  # sim_time is a duration
            v += rb.column(column).to_pylist()
    order = np.argsort(t, kind="stable")
    values = np.array(v, dtype=float)[order]
    return np.array(t)[order], values[:, 0] if values.ndim == 2 and values.shape[1] == 1 else values


def text(path, entity: str) -> str:
    """The text of a static text entity: "/meta/scenario" (the scenario's YAML) or "/meta/metrics"."""
    for chunk in RrdReader(str(path)).store().stream():
        if chunk.entity_path == entity:
            return chunk.to_record_batch().column("TextDocument:text").to_pylist()[-1][0]  # last row, one text
    raise KeyError(f"{entity}: not in {path}")


# --8<-- [end:read]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rrd", nargs="?", help="a recording; default: simulate lqr_hover first")
    ap.add_argument("--out", help="where to save the simulated run (default: a temporary folder)")
    a = ap.parse_args(argv)
    rrd = a.rrd
    if rrd is None:
        import quadpend

        out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="quadpend-"))
        rrd = quadpend.simulate("lqr_hover").save(out).rrd_path
    # --8<-- [start:use]
    print(len(entities(rrd)), "entities, e.g.", [e for e in entities(rrd) if e.startswith("/states/x")])
    t, x = series(rrd, "/states/x/true")  # the true x, at the recording rate
    tc, x_ref = series(rrd, "/states/x/ref")  # the reference, at the control instants
    print(f"x: {len(t)} samples over {t[-1]:.1f} s, from {x[0]:.3f} m to {x[-1]:.4f} m")
    print(f"x ref: {len(tc)} samples, the last {x_ref[-1]:.1f} m")
    _, u = series(rrd, "/inputs/applied")  # (K, 4) the thrust deviations applied, N
    print("largest applied thrust deviation:", np.abs(u).max(), "N")
    metrics = json.loads(text(rrd, "/meta/metrics"))
    print("status:", metrics["status"], "| settling time of x:", metrics["settling_time_s"]["x"], "s")
    # --8<-- [end:use]


if __name__ == "__main__":
    main()
