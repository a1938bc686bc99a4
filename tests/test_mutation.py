"""The mutation probe in the slow tier (``pytest -m slow``): every bug it plants in the metrics, the
validators, the yaw frame, the cost design and the condensed QP is caught by the default tests of
those modules. The mutants are planted at import in the probe's own test processes
(scripts/mutation_plugin.py): nothing on disk changes, so it may run beside other tests."""

from __future__ import annotations

import subprocess
import sys

import pytest

from helpers import REPO


@pytest.mark.slow
def test_every_planted_bug_is_caught_by_the_default_tests():
    p = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "mutation_probe.py"), "--no-save"],
        capture_output=True,
        text=True,
        timeout=3500,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    assert "planted bugs caught (100 %)" in p.stdout


def test_the_probe_lists_its_mutants_and_each_source_is_found_once():
    p = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "mutation_probe.py"), "--list"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0 and len(p.stdout.splitlines()) >= 16 and "times!)" not in p.stdout, p.stdout
