"""The example outputs the bench how-to shows, from real runs: ``quadpend bench lqr`` and
``quadpend bench lqr=late_lqr:LateLQR`` (examples/late_lqr.py: the LQR one period late) on suite v1,
then ``quadpend bench compare`` of the two. Writes ``docs/data/bench_example.json``.

    python scripts/bench_doc.py [--out docs/data/bench_example.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def quadpend(*args: str, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "quadpend", *args], capture_output=True, text=True, env=env, cwd=REPO, timeout=3600
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(REPO / "docs" / "data" / "bench_example.json"))
    a = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=str(REPO / "examples"), PYTHONWARNINGS="ignore")
    with tempfile.TemporaryDirectory() as tmp:
        base = quadpend("bench", "lqr", "--out", f"{tmp}/base", "--quiet", env=env)
        new = quadpend("bench", "lqr=late_lqr:LateLQR", "--out", f"{tmp}/new", "--quiet", env=env)
        for p in (base, new):
            if p.returncode:
                raise SystemExit(p.stderr)
        cmp = quadpend("bench", "compare", f"{tmp}/base/v1/scorecard.json", f"{tmp}/new/v1/scorecard.json", env=env)
        if cmp.returncode != 1:
            raise SystemExit(f"compare exited {cmp.returncode}, expected 1 (worse):\n{cmp.stdout}{cmp.stderr}")
    strip = lambda s: "\n".join(line for line in s.splitlines() if not line.startswith("wrote "))  # noqa: E731
    doc = {
        "command": "python scripts/bench_doc.py",
        "bench": strip(base.stdout.replace(tmp, "runs")),
        "compare": cmp.stdout.replace(tmp, "runs").rstrip(),
        "compare_exit": cmp.returncode,
    }
    Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(doc["bench"], doc["compare"], sep="\n\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
