"""Fingerprints of runs, to show that a refactor changed no trajectory: a sha256 of every array of
each run's trajectory (true states, commands, thrusts, estimates, diagnostics) for every shipped
scenario and a grid of envelope cases (every controller, preset and rate, with latency and lag).

    python scripts/fingerprint.py runs/before.json         # before the change
    python scripts/fingerprint.py runs/after.json --compare runs/before.json   # exit 1 on any difference

Timing fields (compute time, wall time) are left out: they are the only part of a run that is not
deterministic.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ARRAYS = (
    "t_s",
    "x_true",
    "qpos",
    "qvel",
    "force_W",
    "torque_W",
    "y",
    "valid",
    "x_ref",
    "x_hat",
    "u_cmd_N",
    "u_applied_N",
    "thrust_cmd_N",
    "thrust_N",
)


def cases() -> list[tuple[str, object]]:
    """(label, scenario name or dict)."""
    from quadpend.apps import envelope as E
    from quadpend.core.paths import scenarios_dir

    root = scenarios_dir()
    out: list[tuple[str, object]] = [
        (p.relative_to(root).with_suffix("").as_posix(), p.relative_to(root).with_suffix("").as_posix())
        for p in sorted(root.rglob("*.yaml"))
    ]
    for controller in E.CONTROLLERS:
        for preset in E.PRESETS:
            for rate in E.RATES_HZ:
                for tau_ms, latency in ((0, 0), (15, 1)):
                    label = f"envelope/{controller}/{preset}/{rate}Hz/lag{tau_ms}/lat{latency}"
                    if controller == "output_mpc":
                        d = E.output_mpc_case(preset, rate, latency, tau_ms / 1e3, 0, duration_s=6.0)
                    else:
                        d = E.regulation_case(controller, preset, rate, latency, tau_ms / 1e3, duration_s=6.0)
                    out.append((label, d))
    return out


def fingerprint(case: tuple[str, object]) -> tuple[str, dict]:
    import numpy as np

    import quadpend

    label, scn = case
    res = quadpend.simulate(scn)
    tr = res.trajectory
    digest = {}
    for name in ARRAYS:
        a = np.ascontiguousarray(getattr(tr, name))
        digest[name] = hashlib.sha256(str(a.shape).encode() + a.tobytes()).hexdigest()[:16]
    for key, a in sorted(tr.info.items()):
        if key not in ("solve_ms", "relin_ms", "model_ms", "qp_ms"):  # (timings)
            a = np.ascontiguousarray(a)
            digest[f"info:{key}"] = hashlib.sha256(str(a.shape).encode() + a.tobytes()).hexdigest()[:16]
    digest["status"] = f"{tr.status}: {tr.message}"
    return label, digest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", help="JSON file to write")
    ap.add_argument("--compare", default=None, help="an earlier JSON: exit 1 on any difference")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    with ProcessPoolExecutor(a.workers) as pool:
        got = dict(pool.map(fingerprint, cases()))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
    print(f"{len(got)} runs fingerprinted -> {a.out}")
    if not a.compare:
        return 0
    old = json.loads(Path(a.compare).read_text())
    diff = sorted(k for k in set(old) | set(got) if old.get(k) != got.get(k))
    for k in diff:
        fields = sorted(
            f for f in set(old.get(k, {})) | set(got.get(k, {})) if old.get(k, {}).get(f) != got.get(k, {}).get(f)
        )
        print(f"DIFFERS {k}: {', '.join(fields)}")
    print(f"{len(got) - len(diff)} of {len(set(old) | set(got))} runs bit-identical")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
