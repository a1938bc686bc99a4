"""Regenerate the golden bounds of scenarios' ``expect:`` blocks from fresh runs.

For every numeric bound already in a scenario's ``expect:`` block, the bound is re-derived from the
measured metric with the tolerance policy below; string/boolean expectations (``status: ok``) take
the measured value. Prints a diff-like report; ``--write`` rewrites the ``expect:`` block (the block
must be the last top-level section of the file, as in every shipped scenario).

    python scripts/regen_expect.py scenarios/paper/*.yaml            # report
    python scripts/regen_expect.py scenarios/paper/fig4_*.yaml --write

Policy: bounds in ``FIXED`` (limits such as the thrust band) are kept; a ``max`` becomes measured * (1 + REL) + ABS, a ``min`` measured * (1 - REL) - ABS (for a
metric at exactly 0 the bound stays 0), where ABS depends on the metric family.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import yaml

from quadpend.pipeline import simulate
from quadpend.sim.metrics import lookup

REL = 0.10
ABS = {
    "settling_time_s": 0.2,
    "steps": 0.2,
    "peak_pendulum_angle_deg": 0.5,
    "saturated_fraction": 0.005,
    "final_abs_error": 1e-3,
    "rms_tracking_error_m": 5e-3,
    "input_total_variation_N": 0.05,
    "overshoot_pct": 1.0,
    "max_abs_input_N": 1e-6,
}


#: Bounds that state a limit rather than a measurement (the thrust band, "never"): kept as written.
FIXED = {
    "max_abs_input_N",
    "max_constraint_violation",
    "controller.qp_failed.sum",
    "controller.ots_infeasible.sum",
    "controller.solve_failed.sum",
}


def _abs(path: str) -> float:
    return ABS.get(path.split(".")[0], 1e-6)


def regenerate(path: Path) -> tuple[dict, list[str]]:
    res = simulate(path)
    scn, m = res.scenario, res.metrics
    new, notes = {}, []
    for key, want in scn.expect.items():
        try:
            got = lookup(m, key)
        except (KeyError, IndexError, ValueError):
            notes.append(f"{key}: not in this run, kept")
            new[key] = want if isinstance(want, (str, bool)) else want.model_dump(exclude_none=True)
            continue
        if isinstance(want, (str, bool)):
            new[key] = got
        elif key in FIXED:
            new[key] = want.model_dump(exclude_none=True)
        elif got is None:
            new[key] = want.model_dump(exclude_none=True)
            notes.append(f"{key}: undefined in this run, kept")
        else:
            b = {}
            if want.min is not None:
                b["min"] = 0.0 if got == 0 else round(got * (1 - REL) - _abs(key), 6)
            if want.max is not None:
                b["max"] = 0.0 if got == 0 and want.max == 0 else round(got * (1 + REL) + _abs(key), 6)
            new[key] = b
        notes.append(
            f"{key}: measured {got!r} -> {new[key]!r} (was {want if isinstance(want, (str, bool)) else want.model_dump(exclude_none=True)})"
        )
    return new, notes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenarios", nargs="+", type=Path)
    ap.add_argument("--write", action="store_true")
    a = ap.parse_args(argv)
    for p in a.scenarios:
        new, notes = regenerate(p)
        print(f"== {p}")
        for n in notes:
            print("  " + n)
        if a.write:
            text = p.read_text()
            head = re.split(r"(?m)^expect:\s*$", text)[0]
            block = yaml.safe_dump({"expect": new}, sort_keys=False, default_flow_style=None, width=100)
            p.write_text(head.rstrip("\n") + "\n" + block)
            fails = simulate(p).failures  # the rewritten file must load and pass
            if fails:
                print("  rewritten file fails its own check: " + "; ".join(fails), file=sys.stderr)
                return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
