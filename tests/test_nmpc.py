"""The NMPC controller (issue 28) on the real MuJoCo plant: it balances the paper's start with the
linear MPC's first input to the size of the linearisation error, agrees with its IPOPT reference,
keeps the front end's yaw frame, latency prediction and motor lag, never lets a failed solve end a
run, is deterministic, is refused with one line when CasADi is missing or its config is wrong, and
takes part in the robustness scorecard."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from helpers import PAPER_BOUNDS, PAPER_X0, REPO, cli_in_process, write_yaml
from quadpend.controllers.models.frames import rotate_pairs
from quadpend.core.layout import STATES
from quadpend.pipeline import build, run, simulate
from quadpend.sim.metrics import compute_metrics
from quadpend.sim.scenario import scenario_from_dict

S = STATES.index
FIG5_X0 = {"r": 0.01, "x": 0.2}  # the paper's start inside X_f (fig5_*): nearly linear


def _scenario(controller: dict, **extra) -> dict:
    base = {
        "name": "nmpc_test",
        "model": {"preset": "paper"},
        "timing": {"duration_s": 10.0},
        "x0": PAPER_X0,
        "constraints": PAPER_BOUNDS,
        "controller": controller,
    }
    return {**base, **extra}


def _first_input(controller: dict, **extra) -> np.ndarray:
    setup = build(scenario_from_dict(_scenario(controller, **{"timing": {"duration_s": 0.1}, **extra})))
    return run(setup).u_cmd_N[0]


# ---- where it does not matter: the linear MPC's answer ---------------------------------------------
@pytest.fixture(scope="module")
def paper_runs():
    return {c: simulate(_scenario({"type": c})) for c in ("mpc", "nmpc")}


def test_the_nmpc_balances_the_paper_start_like_the_linear_mpc(paper_runs):
    mpc, nmpc = paper_runs["mpc"], paper_runs["nmpc"]
    assert nmpc.status == "ok" and nmpc.trajectory.info["solve_failed"].sum() == 0
    u = nmpc.trajectory.u_cmd_N
    assert np.abs(u).max() <= 0.1 + 1e-9  # the paper's band, as the linear MPC
    m, n = mpc.metrics, nmpc.metrics
    assert n["max_constraint_violation"] == 0.0
    assert abs(n["settling_time_s"]["x"] - m["settling_time_s"]["x"]) < 0.5
    assert abs(n["peak_pendulum_angle_deg"] - m["peak_pendulum_angle_deg"]) < 0.5
    # the first inputs differ by what the linear model gets wrong over the horizon (docs: nmpc)
    gap = np.abs(nmpc.trajectory.u_cmd_N[0] - mpc.trajectory.u_cmd_N[0]).max()
    assert 1e-4 < gap < 0.01, gap


def test_near_hover_the_first_input_is_the_linear_mpcs_to_second_order():
    """From the start inside X_f scaled down by 1000 the two first inputs agree to 1e-4 of their size,
    and their difference is second order in the start's size (10x the start: ~100x the gap): what
    the linear model drops. At full size the NMPC lowers the collective thrust to ease the balancing
    (the pendulum feels g + z''), which the linear model cannot see (docs: nmpc)."""
    gaps = {}
    for scale in (0.001, 0.01):
        extra = {"x0": {k: v * scale for k, v in FIG5_X0.items()}}
        u_mpc = _first_input({"type": "mpc"}, **extra)
        gaps[scale] = np.abs(_first_input({"type": "nmpc"}, **extra) - u_mpc).max()
        if scale == 0.001:
            assert gaps[scale] < 1e-2 * np.abs(u_mpc).max(), (gaps, u_mpc)
    assert 50 < gaps[0.01] / gaps[0.001] < 200, gaps


def test_rti_and_ipopt_agree_along_the_paper_run():
    """The first 2 s of the paper's run with IPOPT, and the RTI from the same states: the first inputs
    agree to a few mN once the RTI has a plan to shift."""
    scn = _scenario({"type": "nmpc", "mode": "ipopt"}, timing={"duration_s": 2.0})
    ipopt = simulate(scn)
    rti = simulate({**scn, "controller": {"type": "nmpc"}})
    assert ipopt.status == rti.status == "ok" and ipopt.trajectory.info["solve_failed"].sum() == 0
    gap = np.abs(ipopt.trajectory.u_cmd_N - rti.trajectory.u_cmd_N).max(axis=1)
    assert gap[0] < 1e-5  # the first step iterates to convergence (warmup_iterations)
    assert gap.max() < 0.02, gap.max()
    cost = ipopt.trajectory.info["cost"]
    assert np.all(np.isfinite(cost)) and cost[0] > cost[-1] > 0


# ---- the front end: yaw frame, latency, motor lag ---------------------------------------------------
def test_the_response_is_the_same_at_any_heading():
    """The paper's start turned by 2.5 rad about the vertical, the reference heading with it: the error
    in the yaw frame evolves as at heading 0 (the model's heading enters only through the frame)."""
    psi = 2.5
    x0 = STATES.vector(PAPER_X0)
    turned = rotate_pairs(x0, -psi)  # the world vector of a yaw-frame state at heading psi
    turned[S("alpha")] += psi
    runs = {}
    for label, start, alpha_ref in (("0", x0, 0.0), ("psi", turned, psi)):
        scn = _scenario(
            {"type": "nmpc"},
            timing={"duration_s": 4.0},
            x0=STATES.as_dict(start),
            references={"setpoints": [{"at_s": 0.0, "alpha": alpha_ref}]},
        )
        runs[label] = run(build(scenario_from_dict(scn)))
    e0 = runs["0"].x_hat - runs["0"].x_ref
    ep = np.array(
        [rotate_pairs(d, a) for d, a in zip(runs["psi"].x_hat - runs["psi"].x_ref, runs["psi"].x_hat[:, S("alpha")])]
    )
    e0r = np.array([rotate_pairs(d, a) for d, a in zip(e0, runs["0"].x_hat[:, S("alpha")])])
    ep[:, S("alpha")] = (ep[:, S("alpha")] + math.pi) % (2 * math.pi) - math.pi
    assert np.abs(ep - e0r).max() < 1e-6
    assert np.abs(runs["psi"].u_cmd_N - runs["0"].u_cmd_N).max() < 1e-6


def test_a_turned_frame_carries_the_plan_over_unchanged():
    """A heading setpoint step turns the frame the plan is expressed in; the shifted plan is the same
    trajectory in the world (the linearisation depends on the heading within the frame)."""
    from quadpend.controllers.models.frames import rotate_pairs_rows

    setup = build(
        scenario_from_dict(
            _scenario(
                {"type": "nmpc"}, timing={"duration_s": 1.0}, references={"setpoints": [{"at_s": 0.5, "alpha": 1.0}]}
            )
        )
    )
    c = setup.controller
    seen = []
    real = c._shifted

    def spy():
        old = (c._plan, c._heading_rad, c.front.heading_rad)
        out = real()
        seen.append((old, out))
        return out

    c._shifted = spy
    run(setup)
    turned = [(old, out) for old, out in seen if out is not None and abs(old[2] - old[1]) > 0.1]
    assert turned, "the setpoint step should turn the frame"
    for (plan, psi_old, psi_new), (Xs, _, _) in turned:

        def world(X, psi):
            W = rotate_pairs_rows(X, -psi)
            W[:, S("alpha")] += psi
            return W

        assert np.abs(world(plan[0][1:], psi_old) - world(Xs[:-1], psi_new)).max() < 1e-9


@pytest.mark.parametrize("latency", [1, 2])
def test_latency_is_predicted_on_the_nmpc_model(latency):
    """With the 15 ms motor lag and commands in flight: the prediction to the instant the command lands
    is what keeps it up (blind to the delay, it falls or rings)."""
    extra = {
        "model": {"preset": "physical", "overrides": {"motor_tau_s": 0.015}},
        "timing": {"duration_s": 8.0, "latency_steps": latency},
    }
    seen = simulate(_scenario({"type": "nmpc"}, **extra))
    blind = simulate(_scenario({"type": "nmpc", "compensate_latency": False}, **extra))
    assert seen.status == "ok" and seen.metrics["final_abs_error"]["x"] < 0.01
    assert (
        blind.status != "ok" or blind.metrics["peak_pendulum_angle_deg"] > seen.metrics["peak_pendulum_angle_deg"] + 1
    )


def test_the_motor_lag_is_in_the_model_and_its_substeps():
    setup = build(
        scenario_from_dict(
            _scenario({"type": "nmpc"}, model={"preset": "physical", "overrides": {"motor_tau_s": 0.015}})
        )
    )
    rti = setup.controller.solver.rti
    assert rti.nx == 20 and rti.model.motor_lag and rti.model.n_sub == 2  # 0.1 s in substeps <= 4 tau
    fast = build(
        scenario_from_dict(
            _scenario(
                {"type": "nmpc"},
                timing={"duration_s": 1.0, "ctrl_dt_s": 0.02},
                model={"preset": "physical", "overrides": {"motor_tau_s": 0.015}},
            )
        )
    )
    assert fast.controller.solver.rti.model.n_sub == 1
    plain = build(scenario_from_dict(_scenario({"type": "nmpc", "substeps": 3})))
    assert plain.controller.solver.rti.nx == 16 and plain.controller.solver.rti.model.n_sub == 3


MOCAP_NOISE = dict.fromkeys(("r", "s", "x", "y", "z"), 2e-4) | dict.fromkeys(("alpha", "beta", "gamma"), 4e-4)


def _turned_start(heading: float, seed: int, preset: str, rate_hz: int, latency: int, lag: bool) -> dict:
    """The paper's start turned to ``heading`` (rad), everyday motion-capture noise under ``seed``."""
    return _scenario(
        {"type": "nmpc"},  # N = 20 at both rates (0.4 s at 50 Hz: the DARE terminal weight does the rest)
        seed=seed,
        model={"preset": preset, "overrides": {"motor_tau_s": 0.015 if lag else 0.0}},
        timing={"duration_s": 6.0, "ctrl_dt_s": 1.0 / rate_hz, "latency_steps": latency},
        x0={**PAPER_X0, "alpha": heading + PAPER_X0["alpha"]},
        references={"setpoints": [{"at_s": 0.0, "alpha": heading}]},
        sensors={"noise_std": MOCAP_NOISE},
    )


def _settles(res) -> bool:
    return (
        res.status == "ok"
        and res.metrics["final_abs_error"]["x"] < 0.05
        and res.metrics["peak_pendulum_angle_deg"] < 30
    )


@settings(
    max_examples=6,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    phases=[Phase.explicit, Phase.reuse, Phase.generate],  # (no shrinking: each example is a closed loop)
)
@given(
    heading=st.floats(-math.pi, math.pi),
    latency=st.integers(0, 1),
    corner=st.sampled_from([("physical", 10), ("physical", 50), ("paper", 50)]),
    lag=st.booleans(),
    seed=st.integers(0, 1000),
)
def test_the_envelope_balances(heading, latency, corner, lag, seed):
    """The paper's start at any heading, 0-1 periods of latency, with or without the motor lag, sensor
    noise of everyday motion capture under another seed, on the physical preset at 10 or 50 Hz or on
    the paper's band at 50 Hz: the NMPC balances and settles, and wherever the linear MPC balances,
    it does not swing the pendulum further. (The paper's band at 10 Hz, the hardest corner, is
    measured at 12 headings in ``docs/data/nmpc.json``'s ``envelope`` and tested below.)"""
    (preset, rate_hz) = corner
    scn = _turned_start(heading, seed, preset, rate_hz, latency, lag)
    res, mpc = simulate(scn), simulate({**scn, "controller": {"type": "mpc"}})
    assert _settles(res), (res.status, res.trajectory.message, res.metrics["final_abs_error"]["x"])
    if mpc.status == "ok":
        assert res.metrics["peak_pendulum_angle_deg"] <= mpc.metrics["peak_pendulum_angle_deg"] + 1.0


@settings(
    max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow], phases=[Phase.explicit, Phase.generate]
)
@given(heading=st.floats(-math.pi, math.pi), lag=st.booleans(), seed=st.integers(0, 1000))
def test_the_paper_band_at_10_hz_without_latency_settles(heading, lag, seed):
    """On the paper's band at its 10 Hz without latency the NMPC balances and settles from the turned
    start at any heading, with or without the motor lag. (Not claimed here: that it never swings
    further than the linear MPC. With the lag, at 2.09 rad under seed 434, the single Gauss-Newton
    step lags the optimum during the first 0.2 s and the pendulum peaks at 21.7 deg against the linear
    MPC's 13.6 and IPOPT's 12.6; ``sqp_iterations: 3`` gives 12.8: the study's ``envelope`` table.)"""
    res = simulate(_turned_start(heading, seed, "paper", 10, 0, lag))
    assert _settles(res), (res.status, res.trajectory.message, res.metrics["final_abs_error"]["x"])


@pytest.mark.parametrize("heading", [math.pi / 3, 5 * math.pi / 6])
def test_one_period_late_on_the_paper_band_the_nmpc_stays_up_where_the_linear_mpc_falls(heading):
    """The paper's band at 10 Hz with one period of latency (0.1 s of dead time on +-0.1 N) is the
    edge of the envelope (docs/data/nmpc.json, ``envelope``: at seed 434 the linear MPC stays up at 8
    of 12 headings, the NMPC at 12, and settles at 10). At these headings the linear MPC falls and the
    NMPC balances and settles."""
    scn = _turned_start(heading, 434, "paper", 10, 1, False)
    res, mpc = simulate(scn), simulate({**scn, "controller": {"type": "mpc"}})
    assert mpc.status == "fell"
    assert _settles(res), (res.status, res.metrics["final_abs_error"]["x"], res.metrics["peak_pendulum_angle_deg"])


def test_the_envelope_table_is_what_the_runs_give():
    """Two cells of the study's envelope table, run again at the study's own headings (-pi + k pi/6):
    1.57 rad one period late (both stay up; the NMPC ends 0.2 m off: not settled) and 2.09 rad (the
    linear MPC falls; the NMPC stays up, 4.6 m off). The second is at the edge, where the outcome is
    chaotic: 2 pi/3, which differs from -pi + 10 pi/6 in its last bit (4e-16 rad), ends 1.4 m off."""
    doc = json.loads((REPO / "docs" / "data" / "nmpc.json").read_text())
    cases = {(c["latency_steps"], c["motor_tau_s"], c["heading_rad"]): c for c in doc["envelope"]["cases"]}
    for k in (9, 10):
        heading = -math.pi + k * math.pi / 6
        want = cases[(1, 0.0, float(f"{heading:.4g}"))]
        scn = _turned_start(heading, 434, "paper", 10, 1, False)
        for ctype in ("mpc", "nmpc"):
            res = simulate({**scn, "controller": {"type": ctype}})
            assert res.status == want[ctype]["status"]
            assert res.metrics["final_abs_error"]["x"] == pytest.approx(want[ctype]["x_m"], rel=1e-3)
        assert not _settles(res)


# ---- limits ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("limits, upper", [("band", 0.5), ("rotors", None)])
def test_thrust_limits_are_the_band_or_the_rotors(limits, upper):
    scn = _scenario({"type": "nmpc", "thrust_limits": limits}, model={"preset": "physical"}, actuators={"band_N": 0.5})
    setup = build(scenario_from_dict(scn))
    ocp, p = setup.controller.ocp, setup.params
    want = upper if upper is not None else p.thrust_max_N - p.hover_thrust_N
    assert ocp.u_upper == pytest.approx(np.full(4, want))
    assert np.all(ocp.u_lower < 0)


# ---- failures, determinism ----------------------------------------------------------------------
def test_a_failed_solve_falls_back_and_the_run_goes_on():
    """IPOPT limited to 1 iteration fails at every step: the saturated LQR's input is sent, the run
    is not ended by it and the diagnostics say so."""
    res = simulate(_scenario({"type": "nmpc", "mode": "ipopt", "ipopt_max_iter": 1}, timing={"duration_s": 1.0}))
    tr = res.trajectory
    assert res.status in ("ok", "fell", "diverged") and tr.t_s[-1] > 0
    assert np.all(tr.info["solve_failed"] == 1.0) and np.all(tr.info["fallback"] == 2.0)
    assert np.all(np.isnan(tr.info["cost"]))
    setup = build(scenario_from_dict(_scenario({"type": "nmpc"})))
    x0 = STATES.vector(PAPER_X0)
    K, ocp = setup.controller.K, setup.controller.ocp
    assert tr.u_cmd_N[0] == pytest.approx(np.clip(-K @ x0, ocp.u_lower, ocp.u_upper))


def test_one_seed_gives_one_result(tmp_path):
    scn = _scenario({"type": "nmpc"}, timing={"duration_s": 3.0}, sensors={"noise_std": {"x": 1e-3, "r": 1e-3}}, seed=4)
    a, b = (run(build(scenario_from_dict(scn))) for _ in range(2))
    assert np.array_equal(a.x_true, b.x_true) and np.array_equal(a.u_cmd_N, b.u_cmd_N)
    timing = {"solve_ms", "model_ms", "qp_ms"}
    for key in a.info:
        if key not in timing:
            assert np.array_equal(a.info[key], b.info[key], equal_nan=True), key
    ma, mb = compute_metrics(a), compute_metrics(b)
    assert ma["peak_pendulum_angle_deg"] == mb["peak_pendulum_angle_deg"]


# ---- configuration -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "change, field, words",
    [
        ({"mode": "fast"}, "controller.mode", "sqp_rti"),
        ({"substeps": 0}, "controller.substeps", "greater than 0"),
        ({"solver": "osqp"}, "controller.solver", "daqp"),
        ({"model_coupling": False}, "controller.model_coupling", ""),
        ({"thrust_limit": "band"}, "controller.thrust_limit", "Extra inputs"),
    ],
)
def test_bad_config_is_one_line_naming_file_line_and_field(tmp_path, capsys, change, field, words):
    path = write_yaml(tmp_path, {"timing": {"duration_s": 1.0}, "controller": {"type": "nmpc", **change}})
    r = cli_in_process(capsys, "run", str(path), "--out", str(tmp_path / "out"))
    err = r.stderr.strip()
    assert r.returncode == 2 and len(err.splitlines()) == 1 and "Traceback" not in r.stderr, err
    assert f"{path}:" in err and field in err and words in err, err


#: a subprocess in which ``import casadi`` fails, as on a machine without the [nmpc] extra
_NO_CASADI = textwrap.dedent(
    """
    import importlib.abc, sys
    class NoCasadi(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "casadi" or name.startswith("casadi."):
                raise ImportError("No module named 'casadi' (hidden by the test)")
            return None
    sys.meta_path.insert(0, NoCasadi())
    """
)


def _without_casadi(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", _NO_CASADI + textwrap.dedent(code), *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
    )


def test_without_casadi_the_package_works_and_nmpc_is_one_line_naming_the_extra(tmp_path):
    path = write_yaml(tmp_path, "name: n\ntiming:\n  duration_s: 1.0\ncontroller:\n  type: nmpc\n")
    r = _without_casadi(
        """
        import sys
        import quadpend
        from quadpend.controllers import registry
        assert "casadi" not in sys.modules
        assert "nmpc" in registry.available()
        res = quadpend.simulate({"timing": {"duration_s": 0.5}, "x0": {"r": 0.01}, "controller": {"type": "mpc"}})
        assert res.status == "ok" and "casadi" not in sys.modules
        from quadpend.apps.cli import main
        sys.exit(main(["run", sys.argv[1], "--no-record", "--out", sys.argv[2]]))
        """,
        str(path),
        str(tmp_path / "out"),
    )
    err = r.stderr.strip()
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert f"{path}:5: controller.type" in err and "pip install 'quadpend[nmpc]'" in err, err


def test_without_casadi_the_shipped_bench_suite_runs_and_the_nmpc_is_not_supported(tmp_path):
    """bench/v1 designs the nmpc: without CasADi that design is kept unchecked, every other target is
    scored, and the nmpc is "not supported" with the extra named (found by the NMPC audit: the suite
    once refused to load)."""
    r = _without_casadi(
        """
        import sys
        from quadpend.apps.cli import main
        sys.exit(main(["bench", "lqr", "nmpc", "--quick", "--workers", "0", "--quiet", "--out", sys.argv[1]]))
        """,
        str(tmp_path),
    )
    assert r.returncode == 0, r.stderr
    import json

    doc = json.loads((tmp_path / "v1" / "scorecard_quick.json").read_text())
    nmpc = [x for x in doc["results"] if x["target"] == "nmpc"]
    assert nmpc and all(not x["supported"] and "quadpend[nmpc]" in x["reason"] for x in nmpc)
    assert any(x["supported"] for x in doc["results"] if x["target"] == "lqr")


def test_a_prediction_that_leaves_the_models_domain_hovers_instead_of_a_nan_command():
    """Two periods of latency and the motor lag from a 0.3 rad pitch (the NMPC audit's case): the
    commands in flight, predicted on the nonlinear model, leave the pendulum's domain; the NMPC sends
    hover (fallback 3) and the run ends as the physics decides (it falls), not with status error."""
    import quadpend

    res = quadpend.simulate(
        {
            "model": {"preset": "physical", "overrides": {"motor_tau_s": 0.015}},
            "timing": {"duration_s": 3.0, "latency_steps": 2},
            "x0": {"beta": 0.3},
            "constraints": {"r": 0.25, "s": 0.25, "beta": 0.5, "gamma": 0.5, "xdot": 4.0, "ydot": 4.0, "zdot": 4.0},
            "controller": {"type": "nmpc", "horizon": 20, "Q": 10.0, "R": 0.1},
        }
    )
    assert res.status in ("ok", "fell", "diverged"), res.trajectory.message  # (was: error at t = 1.90 s)
    assert res.trajectory.info["fallback"].max() == 3.0
    u = res.trajectory.u_cmd_N
    assert len(u) > 5 and np.all(np.isfinite(u))


def test_the_blocker_really_hides_casadi():
    r = _without_casadi("import casadi")
    assert r.returncode != 0 and "hidden by the test" in r.stderr


# ---- the robustness scorecard --------------------------------------------------------------------
def test_the_nmpc_takes_part_in_a_robustness_scorecard(tmp_path):
    import pyarrow.parquet as pq

    from quadpend.apps import robustness as rb

    spec = write_yaml(
        tmp_path,
        {
            "name": "nmpc_small",
            "description": "the NMPC beside the linear MPC, one axis, two seeds",
            "base": {
                "model": {"preset": "physical"},
                "timing": {"duration_s": 4.0},
                "x0": {"beta": 0.1, "r": 0.01, "x": 0.2},
                "constraints": PAPER_BOUNDS,
            },
            "controllers": {"mpc": {"controller": {"type": "mpc"}}, "nmpc": {"controller": {"type": "nmpc"}}},
            "seeds": 2,
            "axes": {"latency": {"path": "timing.latency_steps", "levels": {"0": 0, "1 step": 1}, "nominal": "0"}},
        },
        "nmpc_small.yaml",
    )
    assert rb.main(str(spec), str(tmp_path / "out"), workers=0, quiet=True) == 0
    card = pq.read_table(tmp_path / "out" / "nmpc_small" / "scorecard.parquet").to_pylist()
    rows = [r for r in card if r["controller"] == "nmpc"]
    assert len(rows) == 2 and all(r["n"] == 2 and r["success_rate"] == 1.0 for r in rows), rows
    md = (tmp_path / "out" / "nmpc_small" / "scorecard.md").read_text()
    assert "nmpc" in md


# ---- where it matters: the shipped scenarios against the linear MPC ------------------------------
def _shipped(name: str) -> dict:
    import yaml

    return yaml.safe_load((REPO / "scenarios" / "nmpc" / f"{name}.yaml").read_text())


def _as_linear_mpc(scn: dict) -> dict:
    """The same scenario with the linear MPC and the NMPC's weights, horizon and yaw limit."""
    keep = {k: v for k, v in scn["controller"].items() if k in ("horizon", "Q", "R", "max_yaw_error_rad")}
    return {**scn, "controller": {"type": "mpc", **keep}, "expect": {}}


def test_the_aggressive_turn_fells_the_linear_mpc_and_not_the_nmpc():
    scn = _shipped("aggressive_turn")
    nmpc, mpc = simulate(scn), simulate(_as_linear_mpc(scn))
    assert nmpc.ok and nmpc.metrics["final_abs_error"]["x"] < 0.01
    assert mpc.status in ("fell", "diverged"), mpc.status


def test_from_a_large_pitch_the_nmpc_swings_the_pendulum_less_and_settles():
    scn = _shipped("large_pitch")
    nmpc, mpc = simulate(scn), simulate(_as_linear_mpc(scn))
    assert nmpc.ok and mpc.status == "ok"
    assert nmpc.metrics["peak_pendulum_angle_deg"] < 0.5 * mpc.metrics["peak_pendulum_angle_deg"]
    assert nmpc.metrics["settling_time_s"]["x"] is not None and mpc.metrics["settling_time_s"]["x"] is None


def test_one_period_late_on_the_paper_band_the_linear_mpc_falls_and_the_nmpc_settles():
    scn = _shipped("one_period_late")
    nmpc, mpc = simulate(scn), simulate(_as_linear_mpc(scn))
    assert mpc.status == "fell"
    assert nmpc.ok and nmpc.metrics["settling_time_s"]["x"] is not None
    assert nmpc.metrics["final_abs_error"]["x"] < 0.01


@pytest.mark.parametrize(
    "variant",
    [
        {"seed": 1, "sensors": {"noise_std": MOCAP_NOISE}},
        {"timing": {"duration_s": 10.0, "latency_steps": 1}},
        {"model": {"preset": "physical", "overrides": {"motor_tau_s": 0.015}}},
        "heading",
    ],
    ids=["noise", "latency", "motor lag", "heading"],
)
def test_the_aggressive_turn_balances_across_its_envelope(variant):
    scn = _shipped("aggressive_turn")
    if variant == "heading":  # the whole run turned by 1 rad about the vertical
        psi = 1.0
        sp = scn["references"]["setpoints"][0]
        scn = {
            **scn,
            "x0": {"alpha": psi},
            "references": {
                "setpoints": [
                    {"at_s": 0.0, "alpha": psi},
                    {
                        "at_s": sp["at_s"],
                        "x": sp["x"] * math.cos(psi),
                        "y": sp["x"] * math.sin(psi),
                        "alpha": sp["alpha"] + psi,
                    },
                ]
            },
        }
    else:
        scn = {**scn, **variant}
    res = simulate({**scn, "expect": {}})
    assert res.status == "ok", (variant, res.trajectory.message)
    assert res.metrics["peak_pendulum_angle_deg"] < 40 and res.metrics["final_abs_error"]["x"] < 0.01


@pytest.mark.slow
def test_the_nmpc_study_the_docs_quote_is_what_the_runs_give_now():
    """docs/data/nmpc.json (the NMPC page's tables) regenerated and compared, timings aside: the runs
    are seeded and the solvers deterministic, so a difference is a change in behaviour or stale data
    (python scripts/nmpc_study.py)."""
    p = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "nmpc_study.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert p.returncode == 0, p.stdout + p.stderr[-2000:]


def test_the_nmpc_page_quotes_only_the_data():
    """Every table and number of docs/explanation/nmpc.md renders from docs/data (a missing key fails)."""
    from quadpend.apps import docgen

    page = (REPO / "docs" / "explanation" / "nmpc.md").read_text()
    out = docgen.render(page, where="nmpc.md")
    for key in (
        "side_by_side",
        "rti_vs_ipopt",
        "basin",
        "envelope",
        "substeps.one_step",
        "substeps.lag_latency",
        "first_input.scaling",
    ):
        assert f"{{{{ table: nmpc.{key} }}}}" in page, key
    assert "{{" not in out and "| aggressive_turn | linear MPC |" in out
