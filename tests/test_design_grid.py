"""The adaptive MPC's interpolation between designs on a coarse (R, Omega) grid
(:mod:`quadpend.controllers.design.grid`, ``design_grid: interpolate``, the default): its measured error
bound against exact per-step designs on the same states (real plant, real solvers), second-order
refinement at cell midpoints, determinism, the fallback where a node has no circle, and that the
default is what ``benchmarks/bench_adaptive.py`` measures.

Measured (benchmarks/bench_adaptive.py; the bounds below leave ~1.4x): max command difference over the
episode against exact designs on the same states, at the default 0.05 rad/s, every node's law about the
interpolated nominal: Fig 14 1.5e-4 N (the former default ``nearest`` 2.0e-3 N), R = 0.5 m at 50 Hz
3.6e-4 N (nearest 6.2e-3 N), the physical rig 8.3e-4 N (nearest at its 0.02 rad/s quantum 4.2e-2 N).
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

import quadpend
from quadpend.controllers.adaptive_mpc import GRID_OMEGA_RADPS, GRID_R_M, AdaptiveMPCConfig
from quadpend.controllers.design.grid import CommandComparison, DesignGrid
from quadpend.controllers.models.circle import world_to_C, world_to_C_point
from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build, run
from quadpend.sim.scenario import load_scenario, scenario_from_dict

FIG14 = "paper/fig14_adaptive_circle"
BOUND_FIG14_N, BOUND_50HZ_N, BOUND_RIG_N = 2.1e-4, 5.0e-4, 1.2e-3


def _shipped(name: str) -> dict:
    return load_scenario(scenarios_dir() / f"{name}.yaml").model_dump(mode="json")


def _with(d: dict, **ctrl) -> dict:
    d = {**d, "controller": {**d["controller"], **ctrl}, "recording": {"enabled": False}}
    d.pop("expect", None)
    return d


def _circle(preset, dt, R, Om, dur, x0=None, **ctrl) -> dict:
    return {
        "model": {"preset": preset},
        "timing": {"duration_s": dur, "ctrl_dt_s": dt},
        "x0": {"r": 0.03} if x0 is None else x0,
        "references": {"circle": {"radius_m": R, "omega_radps": Om, "altitude_m": 1.0, "start_on_circle": True}},
        "controller": {"type": "adaptive_mpc", **ctrl},
        "recording": {"enabled": False},
    }


def same_state_errors(d: dict, *candidates: dict) -> list[np.ndarray]:
    """Per candidate controller block: (K,) max-rotor command difference (N) per control step against
    exact per-step designs, stepped on the exact controller's states."""
    setup = build(scenario_from_dict(_with(d, design_grid="exact")))
    cands = [build(scenario_from_dict(_with(d, **c))).controller for c in candidates]
    setup.controller = CommandComparison(setup.controller, *cands)
    tr = run(setup)
    assert tr.status == "ok", tr.message
    return [setup.controller.difference(i) for i in range(len(cands))]


# ---- the grid ---------------------------------------------------------------------------------------
def test_grid_nodes_and_bilinear_weights():
    g = DesignGrid(0.01, 0.05)
    assert g.nodes(2.0, 1.0) == [((200, 20), 1.0)]  # on a node: that node alone
    on_edge = g.nodes(2.0, 1.02)
    assert [k for k, _ in on_edge] == [(200, 20), (200, 21)]
    cell = g.nodes(1.003, 0.51)
    assert len(cell) == 4 and all(w > 0 for _, w in cell)
    for R, Om in [(2.0, 1.02), (1.003, 0.51), (0.0, 0.0), (0.1, 4.17)]:
        nodes = g.nodes(R, Om)
        w = np.array([w for _, w in nodes])
        pts = np.array([g.point(k) for k, _ in nodes])
        assert w.sum() == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(w @ pts, [R, Om], atol=1e-14)  # reproduces a linear function


def test_scalar_frame_map_equals_world_to_C():
    rng = np.random.default_rng(4)
    for x in rng.normal(size=(100, 16)) * 0.3:
        np.testing.assert_allclose(world_to_C_point(x, 0.7, 1.3), world_to_C(x, 0.7, 1.3), rtol=0, atol=1e-14)


# ---- the measured error bound ---------------------------------------------------------------------------
def test_on_a_node_the_interpolation_is_the_exact_design():
    d = _circle("paper", 0.1, 2.0, 1.0, 3.0, terminal_cost=20.0)
    (du,) = same_state_errors(d, {"design_grid": "interpolate"})
    assert np.all(du == 0.0)


def test_fig14_interpolation_error_bound_and_it_beats_the_former_default():
    """The whole Fig 14 episode: the default interpolation's commands on the exact controller's
    states are within the bound, and closer to exact than the former default (nearest on the fine
    quantum grid), with ~10x fewer designs."""
    interp, nearest = same_state_errors(_shipped(FIG14), {}, {"design_grid": "nearest"})
    assert interp.max() <= BOUND_FIG14_N  # measured 1.5e-4 N
    assert interp.max() < nearest.max()  # measured 2.0e-3 N: the rule that chose the default spacing
    assert np.sqrt(np.mean(interp**2)) <= 9e-5  # measured 6.2e-5 N
    assert interp.max() > 1e-5  # the interpolation is in use (Omega ramps between nodes)


def test_50hz_circle_interpolation_error_bound():
    d = _circle(
        "physical", 0.02, 0.5, {"ramp": {"start": 2.0, "end": 3.5, "t0_s": 1.0, "t1_s": 9.0}}, 10.0, x0={"r": 0.02}
    )
    (du,) = same_state_errors(d, {})
    assert du.max() <= BOUND_50HZ_N  # measured 3.6e-4 N


@pytest.mark.slow
def test_physical_rig_interpolation_error_bound():
    """50 Hz, one period of latency, 15 ms motor lag, Omega to 4.17 rad/s (the pendulum leans 46 deg)."""
    interp, nearest = same_state_errors(_shipped("circle_physical_rig"), {}, {"design_grid": "nearest"})
    assert interp.max() <= BOUND_RIG_N  # measured 8.3e-4 N
    assert interp.max() < nearest.max()  # nearest at the scenario's 0.02 rad/s quantum: 4.2e-2 N


def test_error_at_cell_midpoints_shrinks_second_order_with_the_spacing():
    """At the midpoint of a cell (the worst place for linear interpolation), halving the node spacing
    divides the command error by ~4 (measured 3.7-4.0); asserted >= 3 (first order would give 2). A
    5 mm push keeps the band inactive: where the QP's active set changes with Omega the law is only
    Lipschitz (from the 3 cm push of Fig 14, 0.2 -> 0.1 rad/s divides it by 2.7 only)."""
    errs = []
    for h in (0.2, 0.1, 0.05):
        d = _circle("paper", 0.1, 2.0, 1.0 + h / 2, 3.0, x0={"r": 0.005}, terminal_cost=20.0)
        (du,) = same_state_errors(d, {"grid_omega_radps": h})
        errs.append(du.max())
    assert errs[0] / errs[1] >= 3 and errs[1] / errs[2] >= 3, errs
    errs_R = []
    for h in (0.04, 0.02):  # in R (at Omega on a node)
        d = _circle("paper", 0.1, 1.0 + h / 2, 1.0, 3.0, x0={"r": 0.005}, terminal_cost=20.0)
        (du,) = same_state_errors(d, {"grid_R_m": h})
        errs_R.append(du.max())
    assert errs_R[0] / errs_R[1] >= 3, errs_R


# ---- behaviour -------------------------------------------------------------------------------------------
def test_interpolated_commands_stay_in_the_band_and_fig14_expectations_hold():
    res = quadpend.simulate(FIG14)
    assert res.ok, res.failures
    tr, c = res.trajectory, res.setup.controller
    assert c.design_grid == "interpolate" and len(c.cache) == 15  # nodes 0.5, 0.55, ..., 1.2 rad/s
    assert np.array_equal(tr.u_cmd_N, tr.u_applied_N)  # nothing clipped behind the controller's back
    assert np.all(tr.u_cmd_N >= -0.1 - 1e-12) and np.all(tr.u_cmd_N <= 0.1 + 1e-12)
    assert np.max(tr.info["n_designs"]) == 2 and np.sum(tr.info["cache_hit"] == 0) <= 15


def test_determinism_same_seed_and_reset_controller():
    a, b = quadpend.simulate(FIG14), quadpend.simulate(FIG14)
    assert np.array_equal(a.trajectory.u_cmd_N, b.trajectory.u_cmd_N)
    assert np.array_equal(a.trajectory.x_true, b.trajectory.x_true)
    for k in ("peak_pendulum_angle_deg",):
        assert a.metrics[k] == b.metrics[k]
    for k in ("radial_error_m", "altitude_error_m"):
        assert a.metrics["controller"][k] == b.metrics["controller"][k]
    # a reset controller (its designs cached, warm starts forgotten) repeats its episode bit for bit
    setup = a.setup
    again = run(setup)
    assert np.all(again.info["cache_hit"] == 1)
    assert np.array_equal(again.u_cmd_N, a.trajectory.u_cmd_N)
    assert np.array_equal(again.x_true, a.trajectory.x_true)


def test_a_node_without_a_circle_falls_back_to_the_exact_design():
    """R = 2 m, Omega = 2.72 rad/s (physical): the node at 2.75 rad/s would lean > 50 deg; the
    controller uses the exact design at the point instead."""
    setup = build(scenario_from_dict(_circle("physical", 0.02, 2.0, 2.72, 0.2, x0={})))
    tr = run(setup)
    assert tr.status == "ok" and np.all(tr.info["n_designs"] == 1)
    assert list(setup.controller.cache) == [("exact",)] and setup.controller._exact_point == (2.0, 2.72)


def test_at_the_band_edge_interpolation_flies_what_the_exact_design_flies():
    """Paper preset, R = 1.995 m, Omega = 1.405 rad/s: a node's nominal leaves the +-0.1 N band (the former
    fallback, the nearest quantum point, did too: the build was refused); the exact design at the point
    flies it like design_grid: exact (the audit's case)."""
    d = {
        "model": {"preset": "paper"},
        "timing": {"duration_s": 4.0},
        "x0": {"r": 0.01},
        "references": {"circle": {"radius_m": 1.995, "omega_radps": 1.405, "altitude_m": 1.0, "start_on_circle": True}},
        "controller": {"type": "adaptive_mpc", "Q": 15.0, "R": 0.8},
    }
    a = quadpend.simulate(d)
    b = quadpend.simulate(_with(d, design_grid="exact"))
    assert a.metrics["status"] == b.metrics["status"] == "ok"
    assert np.array_equal(a.trajectory.x_true, b.trajectory.x_true)


@pytest.mark.parametrize("R, Om", [(0.205, 3.775), (0.255, 3.525), (1.995, 1.375)])
def test_between_nodes_on_the_paper_band_the_interpolated_law_holds_the_circle(R, Om):
    """Inside a grid cell on the paper's +-0.1 N band, started exactly on the circle: every node's law
    acts about the interpolated nominal, so no node meets the band and the altitude stays within 1 mm of
    the exact design's (an audit measured 17-23 mm with each node about its own nominal, where the nodes'
    corrections were clipped before they could cancel; nearest, the former default, holds 4-61 mm)."""
    d = {
        "model": {"preset": "paper"},
        "timing": {"duration_s": 8.0},
        "references": {"circle": {"radius_m": R, "omega_radps": Om, "altitude_m": 1.0, "start_on_circle": True}},
        "controller": {"type": "adaptive_mpc", "Q": 15.0, "R": 0.8},
    }
    a, b = (
        quadpend.simulate(d).metrics["controller"],
        quadpend.simulate(_with(d, design_grid="exact")).metrics["controller"],
    )
    assert a["n_designs"]["max"] >= 2  # interpolated, not on a node
    assert abs(a["altitude_error_m"]["rms"] - b["altitude_error_m"]["rms"]) < 1e-3
    assert a["qp_interior"]["sum"] == b["qp_interior"]["sum"]


@pytest.mark.parametrize(
    "field, value", [("grid_R_m", 1e9), ("grid_omega_radps", 0.6), ("grid_R_m", 0.0), ("grid_omega_radps", -1.0)]
)
def test_a_grid_spacing_out_of_range_is_an_error_naming_it(field, value):
    from quadpend.sim.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=f"controller.{field}"):
        build(scenario_from_dict(_with(_shipped(FIG14), **{field: value})))


def test_precompute_and_reference_path_still_work_with_interpolation():
    d = _circle(
        "paper", 0.1, 2.0, {"ramp": {"start": 0.5, "end": 0.62, "t0_s": 0.5, "t1_s": 2.5}}, 3.0, terminal_cost=20.0
    )
    pre = build(scenario_from_dict(_with(d, precompute=True)))
    assert len(pre.controller.cache) == 4  # nodes 0.5, 0.55, 0.6, 0.65
    fast = run(pre)
    assert np.all(fast.info["cache_hit"] == 1)
    setup = build(scenario_from_dict(d))
    setup.controller.design_path = "reference"
    setup.controller.cache.clear()
    ref = run(setup)
    assert np.abs(fast.u_cmd_N - ref.u_cmd_N).max() <= 1e-6


def _bench():
    import sys

    folder = scenarios_dir().parent / "benchmarks"
    spec = importlib.util.spec_from_file_location("bench_adaptive", folder / "bench_adaptive.py")
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(folder))  # (its `from machine import ...`, as when it runs as a script)
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(folder))
    return mod


def test_the_benchmark_measures_the_default_path():
    bench = _bench()
    cfg = AdaptiveMPCConfig()
    assert cfg.design_grid == "interpolate" and (cfg.grid_R_m, cfg.grid_omega_radps) == (GRID_R_M, GRID_OMEGA_RADPS)
    assert cfg == bench.DEFAULT and GRID_OMEGA_RADPS in bench.SPACINGS
    # the shipped Fig 14 sets none of the new fields: simulate (what the benchmark times) flies the default
    import yaml

    raw = yaml.safe_load((scenarios_dir() / f"{FIG14}.yaml").read_text())["controller"]
    assert not {"design_grid", "grid_R_m", "grid_omega_radps", "precompute"} & set(raw)
    c = bench.fig14_setup("default").controller
    assert c.design_grid == "interpolate" and (c.grid.spacing_R_m, c.grid.spacing_omega_radps) == (
        GRID_R_M,
        GRID_OMEGA_RADPS,
    )
    assert len(c.cache) == 1  # not precomputed: only the first node, built at build time
    assert len(bench.fig14_setup("floor").controller.cache) == 15
