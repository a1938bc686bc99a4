"""The documented operating envelope (docs/explanation/envelope.md, data in apps/envelope.json, from
``python scripts/measure_envelope.py``) holds beyond the cases it was measured on: any heading, other
small offsets, any compatible recording rate, other noise seeds. Inside the envelope a run balances;
outside it the case is only recorded (``hypothesis`` event), never asserted to fall.

Runs are short (6 s; 12-14 s for the output MPC) and examples few per controller, so the file takes
about a minute on 2 cores; ``-m slow`` samples the combined commands more widely."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, assume, event, example, given, settings
from hypothesis import strategies as st

from quadpend.apps import envelope as E

DURATION_S = 6.0
# the output MPC with up to 200 ms of latency needs longer to bring the altitude back after the gust
# (10 Hz, latency 2: z still 13 cm off at 6 s); the envelope measured it over 20 s
OUTPUT_MPC_DURATION_S = 12.0
FINAL_BOUND_M = 0.05  # bounded error: position error at the end of the 6 s run
PEAK_BOUND_M = 0.6  # ... and over the run (the start is at most 0.28 m off)
YAW_BOUND_RAD = 0.05
FALL_DEG = 50.0


@st.composite
def cases(draw, controller: str) -> dict:
    rate = draw(st.sampled_from(E.RATES_HZ))
    spc = E.PHYSICS_HZ // rate  # physics steps per control period
    div = draw(st.sampled_from([d for d in range(1, spc + 1) if spc % d == 0]))
    return {
        "controller": controller,
        "preset": draw(st.sampled_from(E.PRESETS)),
        "rate_hz": rate,
        "record_hz": E.PHYSICS_HZ / div,  # a recording period that divides the control period
        "latency_steps": draw(st.integers(0, E.latencies(rate)[-1])),
        "motor_tau_s": draw(st.sampled_from([0.0, 0.015, 0.03])),
        "heading": draw(st.floats(-math.pi, math.pi, exclude_min=True)),
        "x0": {
            "r": draw(st.floats(-0.02, 0.02)),
            "s": draw(st.floats(-0.02, 0.02)),
            "x": draw(st.floats(-0.2, 0.2)),
            "y": draw(st.floats(-0.2, 0.2)),
        },
        "seed": draw(st.integers(0, 2**16)) if controller == "output_mpc" else 0,
    }


def _scenario(c: dict) -> dict:
    if c["controller"] == "output_mpc":
        # the measured tuning, sensors and noise; its first (1 s) wind window, no step
        return E.output_mpc_case(
            c["preset"],
            c["rate_hz"],
            c["latency_steps"],
            c["motor_tau_s"],
            c["seed"],
            duration_s=OUTPUT_MPC_DURATION_S,
            heading=c["heading"],
            x0=c["x0"],
            windows=[[1.0, 2.0]],
            setpoints=[],
            record_hz=c["record_hz"],
        )
    return E.regulation_case(
        c["controller"],
        c["preset"],
        c["rate_hz"],
        c["latency_steps"],
        c["motor_tau_s"],
        heading=c["heading"],
        x0=c["x0"],
        duration_s=DURATION_S,
        step=None,
        record_hz=c["record_hz"],
    )


def test_the_envelope_table_is_loaded_and_complete():
    cells = [(c, p, r, t) for c in E.CONTROLLERS for p in E.PRESETS for r in E.RATES_HZ for t in E.MOTOR_TAUS_MS]
    assert set(E.ENVELOPE) == set(cells), "apps/envelope.json is missing or stale: run scripts/measure_envelope.py"


def _check_inside(controller: str, c: dict) -> None:
    inside = E.within(controller, c["preset"], c["rate_hz"], c["latency_steps"], c["motor_tau_s"])
    cell = f"{c['preset']} {c['rate_hz']} Hz, lag {1e3 * c['motor_tau_s']:g} ms, latency {c['latency_steps']}"
    if not inside:
        event(f"outside the documented envelope: {cell}")
        assume(False)
    event(f"inside: {cell}")
    m = E.run_case(_scenario(c))
    assert m["status"] == "ok", (c, m["message"])
    assert m["peak_pendulum_angle_deg"] < FALL_DEG
    fe, pe = m["final_abs_error"], m["max_abs_error"]
    assert max(fe["x"], fe["y"], fe["z"]) < FINAL_BOUND_M, (c, fe)
    assert fe["alpha"] < YAW_BOUND_RAD, (c, fe)
    assert max(pe["x"], pe["y"], pe["z"]) < PEAK_BOUND_M, (c, pe)


SETTINGS = dict(
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow],
)


@pytest.mark.parametrize("controller", E.REGULATION_CONTROLLERS)
@settings(max_examples=6, **SETTINGS)
@given(data=st.data())
def test_inside_the_envelope_a_regulation_run_balances(controller, data):
    _check_inside(controller, data.draw(cases(controller), label="case"))


@settings(max_examples=5, **SETTINGS)
@given(c=cases("output_mpc"))
def test_inside_the_envelope_an_output_mpc_run_balances(c):
    _check_inside("output_mpc", c)


@pytest.mark.parametrize("preset", E.PRESETS)
@pytest.mark.parametrize("controller", E.CONTROLLERS)
def test_every_controller_survives_at_10hz_without_latency_or_lag(controller, preset):
    """The sanity anchor: the documented cell (10 Hz, latency 0, no lag) is inside, and the measured
    case (every seed for output_mpc) passes the envelope's criterion when re-run."""
    assert E.within(controller, preset, 10, 0, 0.0)
    for seed in E.seeds(controller):
        m = E.run_case(E.measured_case(controller, preset, 10, 0, 0.0, seed))
        ok, why = E.verdict(controller, m)
        assert ok, (seed, why)


def test_within_rejects_cases_outside_the_envelope():
    """The table is not vacuous: 10 Hz with 300 ms latency is outside for every controller,
    unmeasured rates, lags and latencies are outside, and the first documented failure really fails
    when re-run."""
    for c in E.CONTROLLERS:
        for p in E.PRESETS:
            assert not E.within(c, p, 10, 3, 0.0), (c, p)
    assert not E.within("lqr", "paper", 25, 0, 0.0)  # rate not measured
    assert not E.within("lqr", "paper", 50, 0, 0.02)  # lag not measured
    assert not E.within("lqr", "paper", 50, 11, 0.0)  # latency beyond the measured range (200 ms)
    assert not E.within("lqr", "paper", 50, -1, 0.0)
    assert not E.within("adaptive_mpc", "paper", 10, 0, 0.0)
    assert not E.within("lqr", "lab", 10, 0, 0.0)
    assert E.within("lqr", "paper", 50, 3, 0.015) == ((E.max_latency("lqr", "paper", 50, 0.015) or -1) >= 3)
    # the boundary is real: the first cell outside at latency max+1 fails the criterion on the plant
    ctrl, preset, rate, tau_ms = next(
        k
        for k in sorted(E.ENVELOPE)
        if k[0] != "output_mpc" and (E.ENVELOPE[k] is None or E.ENVELOPE[k] < E.latencies(k[2])[-1])
    )
    documented = E.ENVELOPE[(ctrl, preset, rate, tau_ms)]
    measured = E.latencies(rate)
    lat = measured[0] if documented is None else measured[measured.index(documented) + 1]
    verdicts = [
        E.verdict(ctrl, E.run_case(E.measured_case(ctrl, preset, rate, lat, tau_ms / 1000.0, seed)))
        for seed in E.seeds(ctrl)
    ]  # a cell ends where any of its starts fails
    assert not all(ok for ok, _ in verdicts), (ctrl, preset, rate, tau_ms, lat, verdicts)


# ---- a translation and a turn together (output MPC, physical preset) ------------------------------
# The measured case's tuning, sensors and noise, at any heading, with one command at 1 s, inside its
# 1 s wind window: a translation (x, y) of up to ~1 m together with a yaw turn of up to 2.5 rad, at
# every latency up to 200 ms at 10 and 50 Hz, with and without motor lag, on any noise seed. Before the
# output MPC predicted in the frame of the heading its command lands at and on the nonlinear model
# (controllers/estimation/propagation.py), 10 Hz with 200 ms fell: a (0.7, -0.7) m step on every seed, a 1 rad
# turn alone on three seeds of four, and the runs that balanced sank by up to 0.6 m.
COMBINED_DURATION_S = 14.0  # the 1 m step settles within ~6 s of the command
COMBINED_ALTITUDE_BOUND_M = 0.15  # measured <= 0.06 m (the hover-model filter let it sink 0.35-0.6 m)
COMBINED_PEAK_DEG = 25.0


@st.composite
def combined_commands(draw) -> dict:
    rate = draw(st.sampled_from([10, 50]))
    return {
        "rate_hz": rate,
        "latency_steps": draw(st.integers(0, E.latencies(rate)[-1])),  # up to 200 ms
        "motor_tau_s": draw(st.sampled_from([0.0, 0.015, 0.03])),
        "heading": draw(st.floats(-math.pi, math.pi, exclude_min=True)),
        "x": draw(st.floats(-0.7, 0.7)),
        "y": draw(st.floats(-0.7, 0.7)),  # |(x, y)| up to ~1 m
        "turn": draw(st.floats(-2.5, 2.5)),
        "seed": draw(st.integers(0, 2**16)),
    }


def _check_combined(c: dict) -> None:
    from quadpend.core.rotations import wrap_angle
    from quadpend.pipeline import simulate

    cell = f"physical {c['rate_hz']} Hz, lag {1e3 * c['motor_tau_s']:g} ms, latency {c['latency_steps']}"
    if not E.within("output_mpc", "physical", c["rate_hz"], c["latency_steps"], c["motor_tau_s"]):
        event(f"outside the documented envelope: {cell}")
        assume(False)
    event(f"inside: {cell}")
    target = {"x": c["x"], "y": c["y"], "alpha": c["heading"] + c["turn"]}
    d = E.output_mpc_case(
        "physical",
        c["rate_hz"],
        c["latency_steps"],
        c["motor_tau_s"],
        c["seed"],
        duration_s=COMBINED_DURATION_S,
        heading=c["heading"],
        windows=[[1.0, 2.0]],
        setpoints=[{"at_s": 1.0, **target}],
    )
    res = simulate(d)
    m, tr = res.metrics, res.trajectory
    assert m["status"] == "ok", (c, m["message"])
    assert m["peak_pendulum_angle_deg"] < COMBINED_PEAK_DEG, (c, m["peak_pendulum_angle_deg"])
    assert m["max_abs_error"]["z"] < COMBINED_ALTITUDE_BOUND_M, (c, m["max_abs_error"]["z"])
    fe = m["final_abs_error"]
    assert max(fe["x"], fe["y"], fe["z"]) < FINAL_BOUND_M, (c, fe)
    assert abs(wrap_angle(tr.state("alpha")[-1] - target["alpha"])) < YAW_BOUND_RAD, (c, fe)


# the issue's reproductions, always run: 10 Hz, 200 ms, a 1 m step with a 1 rad turn, a 1 m step
# with a 2.5 rad turn, and the (0.7, -0.7) m step, on seeds that fell
_ISSUE = [
    dict(rate_hz=10, latency_steps=2, motor_tau_s=0.0, heading=0.0, seed=s, **cmd)
    for s, cmd in (
        (1, {"x": 1.0, "y": 0.0, "turn": 1.0}),
        (2, {"x": 1.0, "y": 0.0, "turn": 2.5}),
        (0, {"x": 0.7, "y": -0.7, "turn": 0.0}),
    )
]


@settings(max_examples=5, **SETTINGS)
@example(c=_ISSUE[0]).via("the issue")
@example(c=_ISSUE[1]).via("the issue")
@example(c=_ISSUE[2]).via("the issue")
@given(c=combined_commands())
def test_inside_the_envelope_a_translation_and_a_turn_together_balance(c):
    _check_combined(c)


@pytest.mark.slow
@settings(max_examples=120, **SETTINGS)
@given(c=combined_commands())
def test_inside_the_envelope_a_translation_and_a_turn_together_balance_widely(c):
    _check_combined(c)
