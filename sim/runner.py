"""Closed loop: a scenario becomes a plant, sensors, disturbances, a reference and a controller;
the controller runs every ``ctrl_dt_s`` and its command is held (ZOH) over the physics substeps."""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import mujoco
import numpy as np

from quadpend.controllers import registry
from quadpend.core.interface import Controller
from quadpend.controllers.design import DesignContext
from quadpend.plant.disturbances import DisturbanceSum, Gusts, StepDisturbance, WindWindows
from quadpend.core.layout import STATES, UnknownNameError
from quadpend.plant.mapping import states_from_mujoco
from quadpend.core.params import ParameterError, QuadParams, make_params
from quadpend.plant.plant import Plant
from quadpend.plant.references import Reference
from quadpend.sim.scenario import Gust, Scenario, ScenarioError, Step, Wind
from quadpend.plant.sensors import SensorSuite
from quadpend.sim.trajectory import Trajectory


@dataclass
class Setup:
    """Everything built from one scenario, ready to :func:`run`."""

    scenario: Scenario
    source: str
    params: QuadParams
    plant: Plant
    sensors: SensorSuite
    disturbances: DisturbanceSum
    reference: Reference
    controller: Controller
    context: DesignContext
    x0: np.ndarray
    u_initial_N: np.ndarray  # (4,) thrust deviation held before t = 0 (queue and motors start with it)
    steps_per_ctrl: int
    steps_per_record: int
    n_ctrl: int


def _band(scn: Scenario, params: QuadParams) -> tuple[np.ndarray, np.ndarray]:
    a = scn.actuators
    lo, hi = params.input_lower_N, params.input_upper_N
    if a.band_N is not None:
        lo, hi = -a.band_N, a.band_N
    lo = a.lower_N if a.lower_N is not None else lo
    hi = a.upper_N if a.upper_N is not None else hi
    # never beyond the physical limits
    return np.full(4, max(lo, params.input_lower_N)), np.full(4, min(hi, params.input_upper_N))


def _sensors(scn: Scenario, rng: np.random.Generator) -> SensorSuite:
    s = scn.sensors
    names = s.channel_names()
    if isinstance(s.noise_std, dict):
        std = np.array([s.noise_std.get(n, 0.0) for n in names])
    else:
        std = np.full(len(names), float(s.noise_std))
    bias = np.array([s.bias.get(n, 0.0) for n in names])
    return SensorSuite(names, std, bias, s.dropout_prob, rng)


def _disturbances(scn: Scenario, rngs: list[np.random.Generator]) -> DisturbanceSum:
    parts = []
    for d, rng in zip(scn.disturbances, rngs):
        if isinstance(d, Wind):
            parts.append(WindWindows(d.force_N.array(), d.torque_Nm.array(), d.windows))
        elif isinstance(d, Step):
            parts.append(StepDisturbance(d.force_N.array(), d.torque_Nm.array(), d.at_s, d.until_s))
        elif isinstance(d, Gust):
            parts.append(Gusts(d.std_N.array(), d.tau_s, d.mean_N.array(), d.start_s, d.stop_s, rng))
    return DisturbanceSum(parts)


def wind_windows(scn: Scenario) -> list[tuple[float, float, np.ndarray]]:
    """(t0, t1, force_W) of every constant-wind window of a scenario (for the wind metrics)."""
    return [(a, b, d.force_N.array()) for d in scn.disturbances if isinstance(d, Wind) for a, b in d.windows]


def score(setup: "Setup", tr: Trajectory) -> dict:
    """The metrics of a run of ``setup`` (constraints, reference steps, wind windows and the circle
    schedule from its scenario, gravity from its parameters)."""
    from quadpend.sim.metrics import compute_metrics

    scn = setup.scenario
    m = compute_metrics(tr, scn.constraints, setup.reference.step_times(), wind_windows(scn),
                        scn.metrics.settling_fraction, scn.metrics.settling_floor,
                        circle=scn.references.circle, params=setup.params)
    xf = getattr(setup.controller, "terminal_set", None)
    if xf is not None:
        m["x0_in_xf"] = xf.contains(setup.x0)
    return m


def _check_circle(scn: Scenario, params: QuadParams, source: str, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reject circles without an equilibrium (pendulum or thrust limits) anywhere on the schedule;
    return the initial state (on the nominal circle if ``start_on_circle``) and the thrust deviation
    held before t = 0 (the nominal thrusts on the circle, else hover)."""
    from quadpend.controllers.circle import C_to_world, CircleError, nominal
    from quadpend.core import schedule

    c = scn.references.circle
    t = np.linspace(0.0, scn.timing.duration_s, 41)
    Rs, Oms = schedule.evaluate(c.radius_m, t), schedule.evaluate(c.omega_radps, t) * (t >= c.start_s)
    try:
        for R, Om in sorted({(float(R), float(Om)) for R, Om in zip(Rs, Oms)}, key=lambda p: (p[1], p[0])):
            nominal(params, R, Om, 0.0, scn.termination.max_pendulum_angle_deg)
    except CircleError as e:
        raise ScenarioError(source, "references.circle", str(e)) from None
    if not c.start_on_circle:
        return x0, np.zeros(4)
    Om0 = float(Oms[0]) if c.start_s <= 0 else 0.0
    nom = nominal(params, float(Rs[0]), Om0, 0.0, scn.termination.max_pendulum_angle_deg)
    xc = nom.x + x0
    xc[STATES.index("z")] += float(schedule.evaluate(c.altitude_m, 0.0))
    return C_to_world(xc, 0.0, Om0), np.asarray(nom.thrust_N, float) - params.hover_thrust_N


def build(scn: Scenario, source: str = "<scenario>") -> Setup:
    """Assemble a scenario; raises :class:`ScenarioError` naming the field when it cannot be built."""
    try:
        params = make_params(scn.model.preset, **scn.model.overrides)
        if scn.timing.physics_dt_s:
            params = params.replace(timestep_s=scn.timing.physics_dt_s)
    except ParameterError as e:
        named = [k for k in scn.model.overrides if str(e).startswith(k)]
        field = "model.preset" if "preset" in str(e) else (f"model.overrides.{named[0]}" if named else "model.overrides")
        raise ScenarioError(source, field, str(e)) from None
    if 0 < params.motor_tau_s < params.timestep_s:
        # RK4 integrates act' = (u - act)/tau stably only for tau > ~dt/2.8; below one step it is no lag
        raise ScenarioError(source, "model.overrides.motor_tau_s",
                            f"{params.motor_tau_s:g} s is shorter than the physics step {params.timestep_s:g} s "
                            "(use 0 for no lag, or a lag of at least one step)")
    if params.motor_tau_s > 1.0:
        raise ScenarioError(source, "model.overrides.motor_tau_s",
                            f"{params.motor_tau_s:g} s is not a rotor's time constant (at most 1 s; hardware: ~0.015 s)")
    try:
        spc = scn.steps_per_ctrl(params.timestep_s)
    except ValueError as e:
        raise ScenarioError(source, "timing.ctrl_dt_s", str(e)) from None
    try:
        spr = scn.steps_per_record(params.timestep_s)
    except ValueError as e:
        raise ScenarioError(source, "recording.rate_hz", str(e)) from None

    # One generator from the seed; each random component gets its own child stream, spawned in a
    # fixed order, so adding a gust does not change the sensor noise.
    root = np.random.default_rng(scn.seed)
    sensor_rng, *dist_rngs = root.spawn(1 + len(scn.disturbances))

    x0 = STATES.vector(scn.x0)
    u_initial = np.zeros(4)
    circle = scn.references.circle
    if circle is not None:
        x0, u_initial = _check_circle(scn, params, source, x0)
    plant = Plant(params)
    try:
        plant.map.to_mujoco(x0)
    except ValueError as e:
        raise ScenarioError(source, "x0", str(e)) from None
    lo, hi = _band(scn, params)
    if not (np.all(lo < 0) and np.all(hi > 0)):
        raise ScenarioError(source, "actuators", f"thrust band [{lo[0]}, {hi[0]}] N must contain hover (0)")
    sensors = _sensors(scn, sensor_rng)
    ctx = DesignContext(params, scn.timing.ctrl_dt_s, lo, hi, sensors.names, dict(scn.constraints), circle,
                        scn.termination.max_pendulum_angle_deg, scn.timing.duration_s, scn.timing.latency_steps,
                        u_initial)
    try:
        controller = registry.build(scn.controller, ctx)
    except np.linalg.LinAlgError as e:  # e.g. a Riccati equation without a solution at this period
        raise ScenarioError(source, "controller", f"the design failed ({e}) at timing.ctrl_dt_s = "
                            f"{scn.timing.ctrl_dt_s:g} s; check the control period and the weights") from None
    except (ValueError, UnknownNameError) as e:  # UnknownNameError: e.g. kalman_Q naming d_x without disturbance states
        raise ScenarioError(source, "controller", str(e)) from None
    refs = scn.references
    setpoints = [(sp.at_s, {k: v for k, v in sp.model_dump().items() if k != "at_s" and v is not None})
                 for sp in refs.setpoints]
    reference = Reference(setpoints, refs.circle, scn.timing.duration_s)
    n_ctrl = max(1, round(scn.timing.duration_s / scn.timing.ctrl_dt_s))
    disturbances = _disturbances(scn, dist_rngs)
    disturbances.bind(plant.dt_s)
    return Setup(scn, source, params, plant, sensors, disturbances, reference, controller,
                 ctx, x0, u_initial, spc, spr, n_ctrl)


def run(setup: Setup, progress=None) -> Trajectory:
    """Run the closed loop. Never raises for a failing run: the status says what happened
    (``ok``, ``fell``, ``diverged``, ``error``, ``interrupted``) and the arrays hold what was simulated.

    Args:
        progress: optional callable ``progress(k, n_ctrl)`` called after each control step.
    """
    scn, plant, params = setup.scenario, setup.plant, setup.params
    spc, spr, K = setup.steps_per_ctrl, setup.steps_per_record, setup.n_ctrl
    T = K * spc + 1  # the true state at every physics step
    nq, nv = plant.model.nq, plant.model.nv
    ny = len(setup.sensors.names)
    dt_ctrl = scn.timing.ctrl_dt_s
    dt_rec = plant.dt_s

    # (qpos, qvel) of every physics step, written by one mj_getState call per step (cheaper than two
    # array copies: the per-step loop costs ~5 % over stepping in chunks)
    qstate = np.empty((T, nq + nv))
    spec_qv = int(mujoco.mjtState.mjSTATE_QPOS) | int(mujoco.mjtState.mjSTATE_QVEL)
    get_state = mujoco.mj_getState
    model = plant.model
    force = np.zeros((T, 3))
    torque = np.zeros((T, 3))
    tc = np.arange(K) * dt_ctrl
    Y = np.full((K, ny), np.nan)
    valid = np.zeros((K, ny), bool)
    x_ref = np.full((K, 16), np.nan)
    x_hat = np.full((K, 16), np.nan)
    u_cmd = np.full((K, 4), np.nan)
    u_app = np.full((K, 4), np.nan)
    thrust = np.full((K, 4), np.nan)
    compute = np.full(K, np.nan)
    infos: list[dict] = []

    hover = params.hover_thrust_N
    lo, hi = setup.context.u_lower_N, setup.context.u_upper_N
    cos_fall = math.cos(math.radians(scn.termination.max_pendulum_angle_deg))
    bounds = [(STATES.index(n), b) for n, b in scn.termination.max_abs.items()]
    pend_id = plant.model.body("pendulum").id
    data = plant.data
    latency = deque([setup.u_initial_N.copy() for _ in range(scn.timing.latency_steps)])
    dist = setup.disturbances
    F = Tq = np.zeros(3)
    disturbed = dist.active
    change = 0  # next physics step at which the wrench may change
    mj_step = mujoco.mj_step  # one physics step (Plant.step's keyword call costs ~1 us more per step)

    plant.reset(setup.x0, hover + setup.u_initial_N)
    setup.sensors.reset()
    dist.reset()
    setup.controller.reset()
    get_state(model, data, qstate[0], spec_qv)
    n_rec, k_done = 1, 0
    status, message = "ok", ""
    wall0 = time.perf_counter()
    try:
        for k in range(K):
            t = k * dt_ctrl
            x = plant.state()
            if not np.all(np.isfinite(x)):
                status, message = "diverged", f"non-finite state at t = {t:.2f} s"
                break
            out = [STATES.names[i] for i, b in bounds if abs(x[i]) > b]
            if out:
                status, message = "diverged", f"{out[0]} beyond its bound at t = {t:.2f} s"
                break
            meas = setup.sensors.measure(t, x)
            ref = setup.reference.at(t)
            c0 = time.perf_counter()
            try:
                cmd = setup.controller.step(meas, ref)
            except Exception as e:  # a controller bug ends the run, and the run keeps its data
                status, message = "error", f"controller raised {type(e).__name__} at t = {t:.2f} s: {e}"
                break
            compute[k] = time.perf_counter() - c0
            u = np.asarray(cmd.u_N, float)
            if u.shape != (4,) or not np.all(np.isfinite(u)):
                status, message = "error", f"controller returned a non-finite or mis-shaped command at t = {t:.2f} s"
                break
            Y[k], valid[k], x_ref[k], u_cmd[k] = meas.y, meas.valid, ref.x_ref, u
            xh = cmd.info.get("x_hat")
            if xh is not None:
                x_hat[k] = xh
            infos.append(cmd.info)
            latency.append(u)
            ua = np.clip(latency.popleft(), lo, hi)
            u_app[k] = ua
            thrust[k] = hover + ua
            plant.set_thrust(thrust[k])
            # physics steps k*spc .. (k+1)*spc - 1; disturbances are evaluated per physics step (integer
            # counter, never per record sample) and the true state is kept at every step, so neither the
            # physics nor the metrics depend on the recording rate (the recorder decimates)
            for n in range(k * spc, (k + 1) * spc):
                if disturbed:
                    if n >= change:
                        F, Tq, change = dist.segment(n)
                        plant.set_wrench(F, Tq)
                    force[n], torque[n] = F, Tq
                mj_step(model, data)
                get_state(model, data, qstate[n + 1], spec_qv)
            n_rec = (k + 1) * spc + 1
            k_done = k + 1
            if progress is not None:
                progress(k_done, K)
            if data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number or not np.all(np.isfinite(data.qacc)):
                status, message = "diverged", f"MuJoCo reported bad accelerations at t = {data.time:.2f} s"
                break
            if data.xmat[pend_id, 8] < cos_fall:
                status, message = "fell", f"pendulum beyond {scn.termination.max_pendulum_angle_deg:g} deg at t = {data.time:.2f} s"
                break
    except KeyboardInterrupt:
        status, message = "interrupted", f"interrupted at t = {k_done * dt_ctrl:.2f} s"
    wall = time.perf_counter() - wall0

    qpos, qvel = np.ascontiguousarray(qstate[:n_rec, :nq]), np.ascontiguousarray(qstate[:n_rec, nq:])
    x_true = states_from_mujoco(plant.map, qpos, qvel)
    sl = slice(0, k_done)
    return Trajectory(
        name=scn.name, ctrl_dt_s=dt_ctrl, steps_per_record=spr, pendulum_length_m=params.pendulum_length_m,
        u_lower_N=lo, u_upper_N=hi, t_s=np.arange(n_rec) * dt_rec, x_true=x_true, qpos=qpos, qvel=qvel,
        force_W=force[:n_rec], torque_W=torque[:n_rec], tc_s=tc[sl], meas_names=setup.sensors.names,
        y=Y[sl], valid=valid[sl], x_ref=x_ref[sl], x_hat=x_hat[sl], u_cmd_N=u_cmd[sl], u_applied_N=u_app[sl],
        thrust_N=thrust[sl], compute_s=compute[sl], info=_stack_info(infos[:k_done], k_done),
        status=status, message=message, wall_s=wall,
    )


def _stack_info(infos: list[dict], K: int) -> dict[str, np.ndarray]:
    keys = {k for d in infos for k in d if k != "x_hat"}
    out = {}
    for key in sorted(keys):
        vals = [d.get(key) for d in infos]
        shape = next(np.shape(v) for v in vals if v is not None)
        arr = np.full((K,) + shape, np.nan)
        for i, v in enumerate(vals):
            if v is not None:
                arr[i] = v
        out[key] = arr
    return out
