"""From a scenario to a :class:`Setup`: each section builds its own component (parameters, plant,
sensors, disturbances, reference, controller); errors name the field that cannot be built."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from quadpend.controllers import registry
from quadpend.controllers.design.context import DesignContext
from quadpend.core.interface import Controller, declared_diagnostics
from quadpend.core.layout import STATES, UnknownNameError
from quadpend.core.params import ParameterError, QuadParams, make_params
from quadpend.plant.disturbances import DisturbanceSum
from quadpend.plant.faults import FaultContext, FaultSet
from quadpend.plant.plant import Plant
from quadpend.plant.references import Reference
from quadpend.plant.sensors import SensorSuite
from quadpend.sim import budget
from quadpend.sim.scenario import Scenario, ScenarioError, with_line


@dataclass
class Setup:
    """Everything built from one scenario, ready to :func:`run`."""

    scenario: Scenario
    source: str
    params: QuadParams  # what the controllers design on (the nominal parameters)
    plant: Plant  # the truth plant: its own parameters in ``plant.params`` (they differ under model mismatch)
    sensors: SensorSuite
    disturbances: DisturbanceSum
    faults: FaultSet
    reference: Reference
    controller: Controller
    context: DesignContext
    x0: np.ndarray
    u_initial_N: np.ndarray  # (4,) thrust deviation held before t = 0 (queue and motors start with it)
    steps_per_ctrl: int
    steps_per_record: int
    n_ctrl: int

    @property
    def geometry(self) -> dict[str, float]:
        """What the recording's 3D scene needs, from the truth plant: arm length, pendulum length
        (pivot to centre of mass), the visual rod's length (the MJCF's ``pendulum_rod`` capsule:
        1.15 m, so the tip is not at 2 L) and the pivot's height above the vehicle's centre of mass, m."""
        p = self.plant.params
        rod_half_m = float(self.plant.model.geom("pendulum_rod").size[1])  # capsule: radius, half-length
        return {
            "arm_length_m": p.arm_length_m,
            "pendulum_length_m": p.pendulum_length_m,
            "rod_length_m": 2.0 * rod_half_m,
            "pivot_offset_m": p.pivot_offset_m,
        }


def _check_circle(scn: Scenario, params: QuadParams, source: str, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reject circles without an equilibrium (pendulum or thrust limits) anywhere on the schedule;
    return the initial state (on the nominal circle if ``start_on_circle``) and the thrust deviation
    held before t = 0 (the nominal thrusts on the circle, else hover)."""
    from quadpend.controllers.models.circle import C_to_world, CircleError, nominal
    from quadpend.core import schedule

    c = scn.references.circle
    assert c is not None  # the caller's check
    t = np.linspace(0.0, scn.timing.duration_s, 41)
    Rs, Oms = schedule.evaluate(c.radius_m, t), schedule.evaluate(c.omega_radps, t) * (t >= c.start_s)
    assert isinstance(Rs, np.ndarray)  # at the 41 times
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


def scenario_params(scn: Scenario, source: str = "<scenario>") -> QuadParams:
    """The plant parameters of a scenario (preset, overrides, physics step); errors name the field."""
    key = (scn.model.preset, tuple(sorted(scn.model.overrides.items())), scn.timing.physics_dt_s)
    try:
        return _params_of(key)
    except (ParameterError, TypeError) as e:
        named = [k for k in scn.model.overrides if str(e).startswith(k)]
        field = (
            "model.preset" if "preset" in str(e) else (f"model.overrides.{named[0]}" if named else "model.overrides")
        )
        raise ScenarioError(source, field, str(e)) from None


@functools.lru_cache(maxsize=256)
def _params_of(key: tuple) -> QuadParams:
    """The parameters of (preset, overrides, physics step): a sweep's runs share a few (QuadParams is frozen)."""
    preset, overrides, physics_dt_s = key
    params = make_params(preset, **dict(overrides))
    if physics_dt_s:
        params = params.replace(timestep_s=physics_dt_s)
    return params


def check_timing(scn: Scenario, source: str = "<scenario>") -> tuple[QuadParams, int, int, int]:
    """The checks of a scenario's parameters and timing that need no model or controller built (a
    sweep runs them on every run before any starts): (parameters, physics steps per control period,
    control periods, physics steps per recorded sample); errors are ScenarioErrors naming the field."""
    params = scenario_params(scn, source)
    if 0 < params.motor_tau_s < params.timestep_s:
        # RK4 integrates act' = (u - act)/tau stably only for tau > ~dt/2.8; below one step it is no lag
        raise ScenarioError(
            source,
            "model.overrides.motor_tau_s",
            f"{params.motor_tau_s:g} s is shorter than the physics step {params.timestep_s:g} s "
            "(use 0 for no lag, or a lag of at least one step)",
        )
    if params.motor_tau_s > 1.0:
        raise ScenarioError(
            source,
            "model.overrides.motor_tau_s",
            f"{params.motor_tau_s:g} s is not a rotor's time constant (at most 1 s; hardware: ~0.015 s)",
        )
    try:
        spc = scn.steps_per_ctrl(params.timestep_s)
    except ValueError as e:
        raise ScenarioError(source, "timing.ctrl_dt_s", str(e)) from None
    try:
        n_ctrl = scn.n_ctrl()
    except ValueError as e:
        raise ScenarioError(source, "timing.duration_s", str(e)) from None
    n_steps = n_ctrl * spc
    try:
        spr = scn.steps_per_record(params.timestep_s)
    except ValueError as e:
        raise ScenarioError(source, "recording.rate_hz", str(e)) from None
    n_rec = n_steps // spr + 1 if scn.recording.enabled else 0
    problem = budget.size_problem(n_steps + 1, n_ctrl, n_rec)
    if problem:  # named where the memory goes: the recording if it fits without, else the control rate, else the length
        if n_rec and budget.size_problem(n_steps + 1, n_ctrl, 0) is None:
            field = "recording.rate_hz"
        elif n_ctrl > 1 and budget.size_problem(n_steps + 1, 1, n_rec) is None and spc < 10:
            field = "timing.ctrl_dt_s"
        else:
            field = "timing.duration_s"
        raise ScenarioError(source, field, problem)
    return params, spc, n_ctrl, spr


def plant_params(scn: Scenario, nominal: QuadParams, source: str = "<scenario>") -> QuadParams:
    """The truth plant's parameters: ``nominal`` with ``model.plant_scale`` and ``model.plant_overrides``
    applied (model mismatch). The thrust limits stay the motors' own, so a plant too heavy for them
    is built anyway (it sinks, as a real one would)."""
    m = scn.model
    if not (m.plant_scale or m.plant_overrides):
        return nominal
    changes: dict = {}
    for k, f in m.plant_scale.items():
        v = getattr(nominal, k)
        if (np.asarray(v) == 0).all():
            raise ScenarioError(
                source,
                f"model.plant_scale.{k}",
                f"the nominal value is 0, which no factor changes; set it under model.plant_overrides.{k}",
            )
        changes[k] = tuple(f * x for x in v) if isinstance(v, tuple) else f * v
    for k, v in m.plant_overrides.items():
        n = len(getattr(nominal, k)) if isinstance(getattr(nominal, k), tuple) else None
        if n is not None:
            v = [v] * n if not isinstance(v, list) else v
            if len(v) != n:
                raise ScenarioError(source, f"model.plant_overrides.{k}", f"needs {n} values, got {len(v)}")
            v = tuple(v)
        elif isinstance(v, list):
            raise ScenarioError(source, f"model.plant_overrides.{k}", "is one number, not a list")
        if k in changes:
            raise ScenarioError(source, f"model.plant_overrides.{k}", "is also in model.plant_scale; give one")
        changes[k] = v
    try:
        return nominal.replace(hover_check=False, **changes)
    except (ParameterError, TypeError) as e:
        raise ScenarioError(source, _plant_field(m, str(e)), str(e)) from None


def _plant_field(m, message: str) -> str:
    """The plant section (and field) a parameter error is about."""
    named = [k for k in list(m.plant_scale) + list(m.plant_overrides) if k in message.split(" ")[0]]
    if named:
        return f"model.{'plant_scale' if named[0] in m.plant_scale else 'plant_overrides'}.{named[0]}"
    if m.plant_scale and m.plant_overrides:
        return "model"
    return "model.plant_scale" if m.plant_scale else "model.plant_overrides"


def build(scn: Scenario, source: str = "<scenario>", controller=None) -> Setup:
    """Assemble a scenario; raises :class:`ScenarioError` naming the field (and, for a file, its
    line) when it cannot be built.

    ``controller``: None (the scenario's ``controller:``), a config (replaces it), a controller object
    (``reset``/``step``), or a callable ``factory(DesignContext) -> Controller``."""
    try:
        return _build(scn, source, controller)
    except ScenarioError as e:
        raise with_line(e) from None


def _build(scn: Scenario, source: str, controller) -> Setup:
    params, spc, n_ctrl, spr = check_timing(scn, source)

    # One generator from the seed; each random component gets its own child stream, spawned in a
    # fixed order, so adding a gust does not change the sensor noise.
    root = np.random.default_rng(scn.seed)
    sensor_rng, *dist_rngs = root.spawn(1 + len(scn.disturbances))

    x0 = STATES.vector(scn.x0)
    u_initial = np.zeros(4)
    circle = scn.references.circle
    if circle is not None:
        if params.pivot_offset_m:
            raise ScenarioError(
                source,
                "model.overrides.pivot_offset_m",
                "the circle's design models put the pivot at the centre of mass; offset only the "
                "truth plant (model.plant_overrides.pivot_offset_m)",
            )
        x0, u_initial = _check_circle(scn, params, source, x0)
    truth = plant_params(scn, params, source)
    if 0 < truth.motor_tau_s < truth.timestep_s:
        raise ScenarioError(
            source,
            "model.plant_overrides.motor_tau_s",
            f"{truth.motor_tau_s:g} s is shorter than the physics step {truth.timestep_s:g} s",
        )
    try:
        plant = Plant(truth, private_model=any(f.stage == "actuator" for f in scn.faults))
    except ValueError as e:  # MuJoCo's compiler rejects the model (e.g. a mass below mjMINVAL)
        where = "model.overrides" if truth is params else _plant_field(scn.model, "")
        raise ScenarioError(source, where, f"MuJoCo cannot compile the model: {e}") from None
    try:
        plant.map.to_mujoco(x0)
    except (ValueError, ArithmeticError) as e:  # ArithmeticError: e.g. a pendulum 1e154 m long
        raise ScenarioError(source, "x0", str(e)) from None
    lo, hi = scn.actuators.band(params)
    if not (np.all(lo < 0) and np.all(hi > 0)):
        raise ScenarioError(source, "actuators", f"thrust band [{lo[0]}, {hi[0]}] N must contain hover (0)")
    sensors = scn.sensors.build(sensor_rng)
    ctx = DesignContext(
        params,
        scn.timing.ctrl_dt_s,
        lo,
        hi,
        sensors.names,
        dict(scn.constraints),
        circle,
        scn.termination.max_pendulum_angle_deg,
        scn.timing.duration_s,
        scn.timing.latency_steps,
        u_initial,
        scn.name,
    )
    try:
        controller = _controller(scn, ctx, controller)
    except np.linalg.LinAlgError as e:  # e.g. a Riccati equation without a solution at this period
        raise ScenarioError(
            source,
            "controller",
            f"the design failed ({e}) at timing.ctrl_dt_s = "
            f"{scn.timing.ctrl_dt_s:g} s; check the control period and the weights",
        ) from None
    except (ValueError, UnknownNameError) as e:  # UnknownNameError: e.g. kalman_Q naming d_x without disturbance states
        raise ScenarioError(source, "controller", str(e)) from None
    except Exception as e:  # noqa: BLE001 - a user's controller that fails to construct is bad input too
        raise ScenarioError(source, "controller", f"building it raised {type(e).__name__}: {e}") from None
    if not (callable(getattr(controller, "step", None)) and callable(getattr(controller, "reset", None))):
        raise ScenarioError(
            source,
            "controller",
            f"the factory returned {type(controller).__name__}, not a "
            f"controller (an object with reset() and step(meas, ref))",
        )
    try:
        declared_diagnostics(controller)
    except TypeError as e:
        raise ScenarioError(source, "controller", str(e)) from None
    reference = scn.references.build(scn.timing.duration_s)
    disturbances = DisturbanceSum([d.build(rng) for d, rng in zip(scn.disturbances, dist_rngs)])
    disturbances.bind(plant.dt_s)
    faults = _faults(
        scn,
        source,
        FaultContext(
            plant.dt_s,
            scn.timing.ctrl_dt_s,
            sensors.names,
            (truth.thrust_min_N, truth.thrust_max_N),
            truth.rotor_thrust_gain,
        ),
    )
    return Setup(
        scn,
        source,
        params,
        plant,
        sensors,
        disturbances,
        faults,
        reference,
        controller,
        ctx,
        x0,
        u_initial,
        spc,
        spr,
        n_ctrl,
    )


def _faults(scn: Scenario, source: str, ctx: FaultContext) -> FaultSet:
    """The scenario's faults; one that cannot act here (e.g. on a channel not measured) names its entry."""
    for i, f in enumerate(scn.faults):
        try:
            f.check(ctx)
        except ValueError as e:
            raise ScenarioError(source, f"faults[{i}]", str(e)) from None
        dt_s, instants = (
            (ctx.physics_dt_s, "physics step") if f.stage == "actuator" else (ctx.ctrl_dt_s, "control instant")
        )
        first, end = f.steps(dt_s)
        if f.until_s is not None and first >= end:
            raise ScenarioError(
                source,
                f"faults[{i}].until_s",
                f"the window [{f.at_s:g}, {f.until_s:g}) s holds no {instants} (one every {dt_s:g} s): "
                f"the fault would never act",
            )
        if getattr(f, "latency_steps", 0) * scn.timing.ctrl_dt_s >= scn.timing.duration_s:
            raise ScenarioError(
                source, f"faults[{i}].latency_steps", "is not shorter than the run: no command would act"
            )
    return FaultSet(list(scn.faults), ctx, scn.timing.duration_s)


def _controller(scn: Scenario, ctx: DesignContext, override) -> Controller:
    if override is None:
        return registry.build(scn.controller, ctx)
    if isinstance(override, registry.ControllerConfig):
        return registry.build(registry.validate(override), ctx)
    if hasattr(override, "step") and hasattr(override, "reset"):
        return override
    if callable(override):
        return override(ctx)
    raise TypeError(
        f"controller: expected a config, a controller (reset/step) or a factory(context), got {type(override).__name__}"
    )
