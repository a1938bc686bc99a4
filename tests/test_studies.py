"""Studies over many runs. The whole studies behind the README's numbers run on a real dask
LocalCluster under `pytest -m slow` (~1 min on 2 cores); the default run checks the same properties
on the first runs of the same shipped specs (same run ids, seeds and starts), serially in process."""

import numpy as np
import pytest

from helpers import cli
from quadpend.apps import sweep
from quadpend.core.paths import sweeps_dir


def _rows(tmp_path, name):
    r = cli("sweep", name, "--out", str(tmp_path), "--workers", "2", "--quiet", timeout=1200)
    assert r.returncode == 0, r.stdout + r.stderr
    return sweep.Results(tmp_path / name).rows


def _first_rows(tmp_path, name, n):
    """The first ``n`` runs of the shipped sweep ``name``, executed serially in this process."""
    _, runs = sweep.load_spec(sweeps_dir() / f"{name}.yaml")
    results = sweep.Results(tmp_path / name)
    assert sweep.execute(runs[:n], results, workers=0) == n
    return sweep.Results(tmp_path / name).rows


def _check_fig11(rows, n):
    assert len(rows) == n and all(r["status"] == "ok" for r in rows)
    ok = [
        all(
            r[f"wind_windows.{i}.recovery_time_s"] is not None
            and r[f"wind_windows.{i}.end_error_m"] < 0.01
            and r[f"wind_windows.{i}.peak_error_m"] > 0.01
            for i in (0, 1)
        )
        for r in rows
    ]
    assert sum(ok) >= 0.9 * n
    assert max(r["wind_windows.0.end_error_m"] for r in rows) < 0.015
    assert all(r["final_abs_error.x"] < 0.01 for r in rows)


def _check_monte_carlo(rows, n):
    assert len(rows) == n
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) >= 0.9 * n
    settle = [r["settling_time_s.r"] for r in ok if r["settling_time_s.r"] is not None]
    assert np.median(settle) < 3.0


@pytest.mark.slow
def test_fig11_gust_rejection_over_50_noise_seeds(tmp_path):
    """The acceptance pinned for seed 0 of fig11_output_mpc (back below 1 cm inside the 1 s gust and
    the 5 s wind) holds for 47 of 50 seeds; the others end the gust at 1.0-1.2 cm."""
    _check_fig11(_rows(tmp_path, "fig11_seeds"), 50)


def test_fig11_gust_rejection_over_the_first_5_noise_seeds(tmp_path):
    """The same acceptance on the first 5 seeds of the `fig11_seeds` sweep (all 5 meet it)."""
    _check_fig11(_first_rows(tmp_path, "fig11_seeds", 5), 5)


@pytest.mark.slow
def test_monte_carlo_regulation(tmp_path):
    """100 random starts around the paper's state with motion-capture noise: >= 90 % balance."""
    _check_monte_carlo(_rows(tmp_path, "monte_carlo"), 100)


def test_monte_carlo_regulation_first_10_runs(tmp_path):
    """The first 10 of the `monte_carlo` sweep's random starts: >= 90 % balance, median settling < 3 s."""
    _check_monte_carlo(_first_rows(tmp_path, "monte_carlo", 10), 10)


@pytest.mark.slow
def test_the_studies_the_docs_quote_are_what_the_sweeps_give_now():
    """docs/data/studies.json (rendered into the claims page) is regenerated and compared: the runs are
    seeded, so any difference is a change in behaviour (or stale data: python scripts/studies.py)."""
    import subprocess
    import sys

    from helpers import REPO

    p = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "studies.py"), "--check"], capture_output=True, text=True, timeout=1800
    )
    assert p.returncode == 0, p.stdout + p.stderr
