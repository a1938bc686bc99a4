"""Studies over many runs on a real dask LocalCluster (~25 s on 2 cores)."""

import numpy as np

from helpers import cli
from quadpend.apps import sweep


def _rows(tmp_path, name):
    r = cli("sweep", name, "--out", str(tmp_path), "--workers", "2", "--quiet", timeout=1200)
    assert r.returncode == 0, r.stdout + r.stderr
    return sweep.Results(tmp_path / name).rows


def test_fig11_gust_rejection_over_50_noise_seeds(tmp_path):
    """The acceptance pinned for seed 0 of fig11_output_mpc (back below 1 cm inside the 1 s gust and
    the 5 s wind) holds for 47 of 50 seeds; the others end the gust at 1.0-1.2 cm."""
    rows = _rows(tmp_path, "fig11_seeds")
    assert len(rows) == 50 and all(r["status"] == "ok" for r in rows)
    ok = [all(r[f"wind_windows.{i}.recovery_time_s"] is not None and r[f"wind_windows.{i}.end_error_m"] < 0.01
              and r[f"wind_windows.{i}.peak_error_m"] > 0.01 for i in (0, 1)) for r in rows]
    assert sum(ok) >= 45
    assert max(r["wind_windows.0.end_error_m"] for r in rows) < 0.015
    assert all(r["final_abs_error.x"] < 0.01 for r in rows)


def test_monte_carlo_regulation(tmp_path):
    """100 random starts around the paper's state with motion-capture noise: >= 90 % balance."""
    rows = _rows(tmp_path, "monte_carlo")
    assert len(rows) == 100
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) >= 90
    settle = [r["settling_time_s.r"] for r in ok if r["settling_time_s.r"] is not None]
    assert np.median(settle) < 3.0
