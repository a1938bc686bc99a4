"""The trends the paper reads off its weight studies (Figs 7-10), checked on the MuJoCo runs of the
shipped scenarios."""

import itertools

import numpy as np
import pytest

from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build, run
from quadpend.sim.metrics import compute_metrics
from quadpend.sim.scenario import load_scenario


def _study(prefix: str) -> list[tuple[float, dict]]:
    out = []
    for path in scenarios_dir().glob(f"paper/{prefix}*.yaml"):
        scn = load_scenario(path)
        setup = build(scn, str(path))
        tr = run(setup)
        value = float(path.stem.split("_")[1][1:])
        out.append((value, compute_metrics(tr, scn.constraints)))
    assert len(out) == 5
    return sorted(out, key=lambda p: p[0])


@pytest.fixture(scope="module")
def fig7():
    return _study("fig7_q")


@pytest.fixture(scope="module")
def fig8():
    return _study("fig8_p")


@pytest.fixture(scope="module")
def fig9():
    return _study("fig9_r")


def test_fig7_small_state_cost_overshoots_more_and_large_cost_saturates(fig7):
    # x no longer overshoots at all once the errors are turned into the yaw frame (its 12 %..3 % came
    # from the start yaw of 0.12 rad mixing y into x); the trend shows on y and z
    over = [m["overshoot_pct"]["y"] for _, m in fig7]
    assert all(a > b for a, b in itertools.pairwise(over)), over
    over_z = [m["overshoot_pct"]["z"] for _, m in fig7]
    assert over_z[0] > 10 * over_z[1] and over_z[-1] < 0.01, over_z
    assert all(m["overshoot_pct"]["x"] < 0.1 for _, m in fig7)
    settle = {q: m["settling_time_s"]["x"] for q, m in fig7}
    assert abs(settle[100.0] - settle[10.0]) <= 0.05  # beyond q ~ 1 the input band caps the gain
    assert all(m["status"] == "ok" for _, m in fig7)


def test_fig8_larger_terminal_weight_settles_faster(fig8):
    settle = [m["settling_time_s"]["x"] for _, m in fig8]
    assert all(a >= b for a, b in itertools.pairwise(settle)), settle
    assert settle[0] - settle[-1] > 2.0


def test_fig10_small_input_weight_gives_jumpier_inputs(fig9):
    tv = [m["input_total_variation_N"] for _, m in fig9]
    assert all(a > b for a, b in itertools.pairwise(tv)), tv
    assert np.all([m["status"] == "ok" for _, m in fig9])
