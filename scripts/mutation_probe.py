"""Mutation probe: plant small, realistic bugs one at a time in the metrics, the schema validators,
the yaw frame, the cost design and the QP builder, run the default tests of those modules, and count
how many planted bugs the tests catch (a test goes red). Writes docs/data/mutation.json, whose score
the contributing page shows.

    python scripts/mutation_probe.py            # every mutant (~1 min each on 2 cores)
    python scripts/mutation_probe.py --list     # the mutants, without running anything
    python scripts/mutation_probe.py --only settling_one_sample_late   # (updates its row in the file)

Each mutant is a replacement of one exact piece of source (found exactly once, or the probe stops:
a drifted mutant is a bug of the probe), planted at import by scripts/mutation_plugin.py in the test
processes: nothing on disk changes (the probe can run beside other work). Tests that run quadpend
in a subprocess of their own see the unmutated code.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "data" / "mutation.json"

#: the default-run test files that cover the probed modules
TESTS = [
    "tests/test_metrics_exact.py",
    "tests/test_metrics_reference.py",
    "tests/test_validators.py",
    "tests/test_conventions.py",
    "tests/test_mpc.py",
    "tests/test_sets.py",
]


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    what: str


MUTANTS = [
    Mutant(
        "settling_one_sample_late",
        "sim/metrics.py",
        "    return float(t[last + 1] - t[0])\n\n\ndef _segment_metrics(",
        "    return float(t[min(last + 2, e.size - 1)] - t[0])\n\n\ndef _segment_metrics(",
        "a settling time one sample late",
    ),
    Mutant(
        "settling_band_strict",
        "sim/metrics.py",
        "outside = np.nonzero(~(np.abs(e) <= band))[0]",
        "outside = np.nonzero(~(np.abs(e) < band))[0]",
        "the band's boundary sample counted outside",
    ),
    Mutant(
        "rms_drops_z",
        "sim/metrics.py",
        'pos = STATES.indices(["x", "y", "z"])\n    err = X[ci]',
        'pos = STATES.indices(["x", "y"])\n    err = X[ci]',
        "the RMS tracking error silently drops a coordinate",
    ),
    Mutant(
        "overshoot_wrong_sign",
        "sim/metrics.py",
        "beyond = -np.sign(e0[i]) * e",
        "beyond = np.sign(e0[i]) * e",
        "overshoot measured on the starting side",
    ),
    Mutant(
        "total_variation_of_commands",
        "sim/metrics.py",
        'm["input_total_variation_N"] = float(np.sum(np.abs(np.diff(tr.u_applied_N, axis=0))))',
        'm["input_total_variation_N"] = float(np.sum(np.abs(np.diff(tr.u_cmd_N, axis=0))))',
        "input total variation of the commands, not the applied inputs",
    ),
    Mutant(
        "saturated_needs_both_sides",
        "sim/metrics.py",
        "sat = np.any((tr.u_applied_N <= tr.u_lower_N + tol) | (tr.u_applied_N >= tr.u_upper_N - tol), axis=1)",
        "sat = np.any((tr.u_applied_N >= tr.u_upper_N - tol), axis=1)",
        "a rotor on the lower band not counted as saturated",
    ),
    Mutant(
        "noise_std_negative_allowed",
        "sim/scenario.py",
        "noise_std: NonNegativeFloat | dict[str, NonNegativeFloat] = Field(",
        "noise_std: float | dict[str, float] = Field(",
        "a removed validator: negative sensor noise accepted",
    ),
    Mutant(
        "dropout_one_allowed",
        "sim/scenario.py",
        "dropout_prob: float = Field(default=0.0, ge=0.0, lt=1.0)",
        "dropout_prob: float = Field(default=0.0, ge=0.0, le=1.0)",
        "a dropout probability of 1 accepted",
    ),
    Mutant(
        "lower_band_positive_allowed",
        "sim/scenario.py",
        "if self.lower_N is not None and self.lower_N >= 0:",
        "if self.lower_N is not None and self.lower_N > 1e9:",
        "an inverted thrust band accepted",
    ),
    Mutant(
        "latency_not_negative_removed",
        "sim/scenario.py",
        "    latency_steps: NonNegativeInt = Field(",
        "    latency_steps: int = Field(",
        "a negative latency accepted",
    ),
    Mutant(
        "pendulum_pair_sign",
        "controllers/models/frames.py",
        '("r", "s", -1),',
        '("r", "s", 1),',
        "the pendulum pair turned like a position",
    ),
    Mutant(
        "yaw_error_unwrapped",
        "controllers/models/frames.py",
        "e[ALPHA] = clip_yaw(wrap_angle(e[ALPHA]), max_yaw_error_rad)",
        "e[ALPHA] = clip_yaw(e[ALPHA], max_yaw_error_rad)",
        "the yaw error not wrapped to (-pi, pi]",
    ),
    Mutant(
        "terminal_scale_ignored",
        "controllers/design/context.py",
        'return Q, R, gain, getattr(cfg, "terminal_scale", 1.0) * P',
        "return Q, R, gain, P",
        "the terminal weight's scale ignored",
    ),
    Mutant(
        "terminal_weight_is_Q",
        "controllers/design/context.py",
        'P = gain.P if tc == "dare" else',
        'P = Q if tc == "dare" else',
        "a wrong terminal weight (Q for the DARE P)",
    ),
    Mutant(
        "prediction_off_by_one",
        "controllers/qp/condensed.py",
        "Z[k * n : (k + 1) * n, j * m : (j + 1) * m] = Ak[k - 1 - j] @ B",
        "Z[k * n : (k + 1) * n, j * m : (j + 1) * m] = Ak[max(k - 2 - j, 0)] @ B",
        "the input-to-state prediction off by one step",
    ),
    Mutant(
        "state_constraint_one_sided",
        "controllers/qp/condensed.py",
        "rows_G += [np.hstack([Zs, -S]), np.hstack([-Zs, -S])]\n            rows_W += [-Ts, Ts]",
        "rows_G += [np.hstack([Zs, -S])]\n            rows_W += [-Ts]",
        "the state constraints' lower side dropped",
    ),
]


def _run_tests(timeout_s: float, mutant: Mutant | None = None) -> tuple[bool, str, float]:
    """(caught, first failing test, seconds) of the probe's test files, with ``mutant`` planted by
    scripts/mutation_plugin.py at import (nothing on disk changes)."""
    t0 = time.perf_counter()
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO / "scripts"), env.get("PYTHONPATH", "")) if p)
    env.pop("QUADPEND_MUTANT", None)
    if mutant is not None:
        env["QUADPEND_MUTANT"] = json.dumps({"path": mutant.path, "old": mutant.old, "new": mutant.new})
    try:
        p = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-p", "mutation_plugin",
             "-n", "2", *TESTS],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=env,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        return True, "(timed out)", time.perf_counter() - t0
    failed = next((ln.split()[1] for ln in p.stdout.splitlines() if ln.startswith(("FAILED", "ERROR"))), "")
    return p.returncode != 0, failed, time.perf_counter() - t0


def probe(mutant: Mutant, timeout_s: float) -> dict:
    text = (REPO / mutant.path).read_text()
    if text.count(mutant.old) != 1:
        raise SystemExit(f"{mutant.name}: its source is found {text.count(mutant.old)} times in {mutant.path}")
    caught, failed, seconds = _run_tests(timeout_s, mutant)
    return {
        "name": mutant.name,
        "module": mutant.path,
        "bug": mutant.what,
        "caught": caught,
        "by": failed,
        "seconds": round(seconds, 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--list", action="store_true", help="list the mutants")
    ap.add_argument("--only", nargs="*", help="run only these mutants (by name)")
    ap.add_argument("--timeout", type=float, default=900, help="seconds per mutant's test run")
    ap.add_argument("--no-save", action="store_true", help="do not write docs/data/mutation.json")
    a = ap.parse_args(argv)
    chosen = [m for m in MUTANTS if not a.only or m.name in a.only]
    if a.list:
        for m in chosen:
            found = (REPO / m.path).read_text().count(m.old)
            print(f"{m.name:32s} {m.path:32s} {m.what}" + ("" if found == 1 else f"  (source found {found} times!)"))
        return 0
    base_ok = not _run_tests(a.timeout)[0]
    if not base_ok:
        print("the probe's tests fail on the unmutated tree: fix them first", file=sys.stderr)
        return 2
    rows = []
    for m in chosen:
        r = probe(m, a.timeout)
        rows.append(r)
        print(
            f"{'caught' if r['caught'] else 'MISSED':7s} {m.name:32s} {r['by'] or '-'} ({r['seconds']} s)", flush=True
        )
    caught = sum(r["caught"] for r in rows)
    print(f"{caught} of {len(rows)} planted bugs caught ({100 * caught / len(rows):.0f} %)")
    if not a.no_save and a.only and OUT.exists():  # re-probed mutants replace their rows
        by_name = {r["name"]: r for r in json.loads(OUT.read_text())["mutants"]} | {r["name"]: r for r in rows}
        rows = [by_name[m.name] for m in MUTANTS if m.name in by_name]
        caught = sum(r["caught"] for r in rows)
    if not a.no_save and (not a.only or OUT.exists()):
        OUT.parent.mkdir(parents=True, exist_ok=True)
        doc = {
            "caught": caught,
            "planted": len(rows),
            "score_pct": round(100 * caught / len(rows)),
            "tests": TESTS,
            "mutants": rows,
            "command": "python scripts/mutation_probe.py",
        }
        OUT.write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {OUT}")
    return 0 if caught == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
