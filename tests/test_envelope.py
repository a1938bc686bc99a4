"""The testbed is right where a user points it next, not only where the shipped scenarios go: any
heading, yaw turns across +-pi, latency, motor lag, any recording rate (issue: the operating envelope).

Everything runs the real MuJoCo plant through the real runner."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import world_to_yaw_by_hand
from quadpend.controllers.models.frames import wrap_angle
from quadpend.core.layout import STATES
from quadpend.core.params import make_params
from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build, run, score
from quadpend.plant.model import build_spec, motor_dyntype, thrust_actuator_ids
from quadpend.sim.scenario import load_scenario, scenario_from_dict

ALPHA = STATES.index("alpha")
X0 = {"r": 0.01, "s": -0.008, "x": 0.2, "y": -0.1, "xdot": 0.05, "sdot": 0.02}
NOISE_FREE_OUTPUT_MPC = {
    "type": "output_mpc",
    "Q": {"scale": 10.0, "x": 300.0, "y": 300.0},
    "R": 1.0,
    "kalman_Q": {"scale": 1.0e-6, "d_x": 1.0e-3, "d_y": 1.0e-3},
    "kalman_R": 1.0e-6,
}
CHANNELS = ["r", "s", "x", "y", "z", "alpha", "beta", "gamma", "betadot", "gammadot"]
TIMING_FIELDS = ("wall_time_s", "real_time_factor", "compute_ms", "deadline_misses")


def _go(d: dict):
    setup = build(scenario_from_dict(d))
    tr = run(setup)
    return tr, score(setup, tr)


def _paper(name: str, **sections) -> dict:
    d = yaml.safe_load((scenarios_dir() / f"paper/{name}.yaml").read_text())
    for k, v in sections.items():
        d[k] = {**d.get(k, {}), **v} if isinstance(v, dict) else v
    d.pop("expect", None)
    return d


def _rotated_case(controller: dict, heading: float) -> dict:
    """A run at ``heading``: the yaw-0 case turned about world z by ``heading`` (initial state,
    setpoint and wind)."""
    x0 = STATES.vector(world_to_yaw_by_hand(STATES.as_dict(STATES.vector(X0)), -heading))  # turned by +heading
    x0[ALPHA] += heading
    c, s = math.cos(heading), math.sin(heading)
    d = {
        "timing": {"duration_s": 4.0},
        "controller": controller,
        "x0": STATES.as_dict(x0),
        "references": {"setpoints": [{"at_s": 2.0, "x": 0.3 * c - 0.2 * s, "y": 0.3 * s + 0.2 * c, "alpha": heading}]},
        "disturbances": [{"type": "wind", "force_N": {"x": 0.02 * c, "y": 0.02 * s}, "windows": [[0.5, 1.5]]}],
    }
    d["references"]["setpoints"].insert(0, {"at_s": 0.0, "alpha": heading})
    if controller["type"] == "output_mpc":
        d["sensors"] = {"channels": CHANNELS}
    return d


_CACHE: dict[str, np.ndarray] = {}


@pytest.mark.parametrize(
    "controller",
    [{"type": "lqr"}, {"type": "saturated_lqr"}, {"type": "mpc"}, NOISE_FREE_OUTPUT_MPC],
    ids=lambda c: c["type"],
)
@settings(
    max_examples=4,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(heading=st.floats(-math.pi, math.pi))
def test_a_run_at_any_heading_is_the_yaw0_run_rotated(controller, heading):
    """Without noise the run at heading a is the run at heading 0 turned by a, to 1e-6 (the world-
    frame errors of the yaw-0 design made the loop unstable beyond |a| = 0.19 rad)."""
    key = controller["type"]
    if key not in _CACHE:
        tr0, m0 = _go(_rotated_case(controller, 0.0))
        assert m0["status"] == "ok", m0["message"]
        _CACHE[key] = tr0.x_true
    tr, m = _go(_rotated_case(controller, heading))
    assert m["status"] == "ok", m["message"]
    back = np.array([STATES.vector(world_to_yaw_by_hand(STATES.as_dict(x), heading)) for x in tr.x_true])
    back[:, ALPHA] = [wrap_angle(a - heading) for a in back[:, ALPHA]]
    assert np.abs(back - _CACHE[key]).max() < 1e-6


@pytest.mark.parametrize("ctrl", ["lqr", "mpc"])
def test_a_turn_across_pi_takes_the_short_way(ctrl):
    tr, m = _go(
        {
            "timing": {"duration_s": 8.0},
            "controller": {"type": ctrl},
            "x0": {"alpha": 3.0, "x": 0.1},
            "references": {"setpoints": [{"at_s": 0.0, "alpha": 3.0}, {"at_s": 1.0, "alpha": -3.0}]},
        }
    )
    assert m["status"] == "ok"
    a = tr.state("alpha")
    swept = np.array([wrap_angle(v - 3.0) for v in a])
    short = 2 * math.pi - 6.0  # +0.283 rad through +-pi, not -6.0 rad back through 0
    assert swept.min() > -0.05 and swept.max() < short + 0.05
    assert abs(wrap_angle(a[-1] + 3.0)) < 1e-3 and abs(tr.state("x")[-1]) < 0.02


@pytest.mark.parametrize("yaw", [-3.1, -1.5, 1.0, 2.5, math.pi])
@pytest.mark.parametrize("ctrl", [{"type": "lqr"}, {"type": "mpc"}, "output_mpc"], ids=["lqr", "mpc", "output_mpc"])
def test_yaw_setpoints_anywhere_balance_and_settle_x(ctrl, yaw):
    """A yaw setpoint anywhere in (-pi, pi] and an x step after it: balanced, x and yaw settled."""
    refs = {"setpoints": [{"at_s": 0.5, "alpha": yaw}, {"at_s": 6.0, "x": 0.5}]}
    if ctrl == "output_mpc":
        d = _paper("fig11_output_mpc_realistic_noise", references=refs, timing={"duration_s": 14.0})
        d["disturbances"] = []
    else:
        d = {"timing": {"duration_s": 14.0}, "controller": ctrl, "x0": {"r": 0.01}, "references": refs}
    tr, m = _go(d)
    assert m["status"] == "ok", m["message"]
    assert abs(wrap_angle(tr.state("alpha")[-1] - yaw)) < 5e-3
    assert abs(tr.state("x")[-1] - 0.5) < 5e-3 and abs(tr.state("y")[-1]) < 5e-3


def test_physics_and_metrics_do_not_depend_on_the_recording_rate():
    """The same seeded gust run recorded at 10 / 50 / 100 / 500 Hz (it ended at x = -0.110 / +0.232 /
    +0.031 m when the gusts were sampled at the record rate): identical trajectories and metrics."""
    path = scenarios_dir() / "lqr_noisy_gusts.yaml"
    runs = []
    for hz in (10, 50, 100, 500):
        scn = load_scenario(path)
        scn = scn.model_copy(update={"recording": scn.recording.model_copy(update={"rate_hz": hz})})
        setup = build(scn, str(path))
        tr = run(setup)
        assert setup.steps_per_record == round(500 / hz)
        m = {k: v for k, v in score(setup, tr).items() if k not in TIMING_FIELDS}
        runs.append((tr, json.dumps(m, sort_keys=True)))
    tr0, m0 = runs[0]
    for tr, m in runs[1:]:
        assert np.abs(tr.x_true - tr0.x_true).max() <= 1e-9 and m == m0


def test_wind_window_edges_apply_at_the_physics_steps_they_contain():
    """Edges off the record grid (1.001 s) and float sums (0.1 + 0.2) land on the right physics step."""
    tr, _ = _go(
        {
            "timing": {"duration_s": 1.0},
            "recording": {"rate_hz": 10},
            "disturbances": [{"type": "wind", "force_N": {"x": 0.01}, "windows": [[0.1 + 0.2, 0.501]]}],
        }
    )
    n_on = np.nonzero(tr.force_W[:, 0])[0]
    dt = 0.002
    assert n_on[0] == 150 and n_on[-1] == 250  # steps starting at 0.300 s .. 0.500 s (0.501 is inside step 250)
    assert n_on.size == 101 and np.all(tr.force_W[n_on, 0] == 0.01)
    assert math.isclose(tr.t_s[n_on[0]], 0.3, abs_tol=1e-12) and tr.t_s[1] == pytest.approx(dt)


@pytest.mark.parametrize("integrator", ["RK4", "implicitfast"])
def test_motor_lag_time_constant_is_motor_tau(integrator):
    """A thrust command step: the rotor thrust follows 1 - exp(-t/tau) with tau = motor_tau_s within
    1 % under the shipped integrator (RK4; FILTEREXACT there behaved like 16.1 ms for 15 ms) and under
    implicitfast."""
    tau = 0.015
    spec = build_spec(make_params("physical", motor_tau_s=tau))
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    for i in range(1, 5):  # what build_spec picks for that integrator
        spec.actuator(f"thrust_{i}").dyntype = motor_dyntype(spec.option.integrator)
    model = spec.compile()
    data = mujoco.MjData(model)
    act = thrust_actuator_ids(model)
    data.ctrl[act] = 1.0
    t, f = [], []
    for _ in range(40):
        mujoco.mj_step(model, data)
        t.append(data.time)
        f.append(data.act[0])
    tau_eff = -np.array(t) / np.log(1.0 - np.array(f))
    assert np.all(np.abs(tau_eff / tau - 1) < 0.01), tau_eff


@pytest.mark.parametrize("ctrl_dt, latency", [(0.1, 1), (0.02, 1), (0.02, 2), (0.02, 3)])
@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_output_mpc_survives_latency_offset_free(preset, ctrl_dt, latency):
    """Latency-aware output MPC (filter fed the applied inputs, state predicted through the commands
    in flight): balances, rejects the 5 s wind offset-free, and d_hat is unbiased to < 10 mN."""
    d = _paper(
        "fig11_output_mpc_realistic_noise",
        model={"preset": preset},
        timing={"ctrl_dt_s": ctrl_dt, "latency_steps": latency},
    )
    tr, m = _go(d)
    assert m["status"] == "ok", m["message"]
    late = (tr.tc_s >= 12.0) & (tr.tc_s < 15.0)  # the second wind window, once the estimate settled
    bias = np.abs(tr.info["d_hat_N"][late, :2].mean(axis=0) - 0.1).max()
    assert bias < 0.010, bias
    assert m["wind_windows"][1]["end_error_m"] < 0.01
    assert m["final_abs_error"]["x"] < 0.01 and m["final_abs_error"]["y"] < 0.01


def test_blind_output_mpc_falls_with_latency():
    """The control case: the same loop without latency compensation falls (what the issue measured)."""
    d = _paper("fig11_output_mpc_realistic_noise", timing={"latency_steps": 1})
    d["controller"]["compensate_latency"] = False
    _, m = _go(d)
    assert m["status"] in ("fell", "diverged")


@pytest.mark.parametrize("name", ["fig4_mpc_outside_xf", "fig11_output_mpc", "fig11_output_mpc_realistic_noise"])
def test_shipped_tunings_survive_15ms_motor_lag(name):
    """With the lag model (default on when the plant has a lag) the shipped regulation and output-MPC
    tunings balance with 15 ms motor lag; designed without it they fall."""
    lag = {"overrides": {"motor_tau_s": 0.015}}
    _, m = _go(_paper(name, model=lag))
    assert m["status"] == "ok", m["message"]
    if name != "fig11_output_mpc":
        assert m["final_abs_error"]["x"] < 0.01
    d = _paper(name, model=lag)
    d["controller"]["model_motor_lag"] = False
    _, m_blind = _go(d)
    assert m_blind["status"] in ("fell", "diverged")


def test_motor_lag_model_needs_a_lagging_plant():
    from quadpend.sim.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="model_motor_lag"):
        build(scenario_from_dict({"controller": {"type": "lqr", "model_motor_lag": True}}))


AGGRESSIVE_MPC = {"type": "mpc", "horizon": 20, "Q": {"scale": 10.0, "x": 300.0, "y": 300.0}, "R": 1.0}


@pytest.mark.parametrize("yaw", [2.0, 3.0, -3.0])
@pytest.mark.parametrize("case", ["mpc", "output_mpc"])
def test_turning_while_translating_balances(case, yaw):
    """A yaw step of 2-3 rad together with a 1.4 m translation, on the aggressive tunings (x, y weighted
    300): balanced and settled, because the yaw error the design sees is limited (0.5 rad by default)
    and the turn runs at a bounded rate. Unlimited, the same runs fall (the audit's reproduction)."""
    if case == "mpc":
        d = {
            "model": {"preset": "paper"},
            "timing": {"duration_s": 14.0},
            "controller": dict(AGGRESSIVE_MPC),
            "references": {"setpoints": [{"at_s": 1.0, "x": 1.0, "y": -1.0, "alpha": yaw}]},
        }
    else:
        d = _paper("fig11_output_mpc_xy_yaw_step", timing={"duration_s": 16.0})
        d["references"]["setpoints"][0]["alpha"] = yaw
    tr, m = _go(d)
    assert m["status"] == "ok", m["message"]
    assert np.abs(tr.state("alphadot")).max() < 1.0
    assert abs(wrap_angle(tr.state("alpha")[-1] - yaw)) < 0.01
    d["controller"]["max_yaw_error_rad"] = 10.0
    _, m_free = _go(d)
    assert m_free["status"] == "fell"


def _shipped_balancing():
    out = []
    for p in sorted(scenarios_dir().rglob("*.yaml")):
        d = yaml.safe_load(p.read_text())
        ctrl = (d.get("controller") or {}).get("type", "lqr")
        if ctrl in ("mpc", "output_mpc") and (d.get("expect") or {}).get("status", "ok") == "ok":
            out.append(p)
    return out


@pytest.mark.parametrize("path", _shipped_balancing(), ids=lambda p: p.stem)
def test_every_shipped_mpc_scenario_balances_with_15ms_motor_lag(path):
    """Every shipped regulation and output-MPC scenario that balances as shipped still balances with
    15 ms of motor lag (designed on the lag model, the default when the plant lags)."""
    d = yaml.safe_load(path.read_text())
    d.pop("expect", None)
    d.setdefault("model", {}).setdefault("overrides", {})["motor_tau_s"] = 0.015
    _, m = _go(d)
    assert m["status"] == "ok", m["message"]
