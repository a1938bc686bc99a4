"""quadpend: a MuJoCo physics-in-the-loop testbed for a quadrotor balancing an inverted pendulum.

The public API (imported lazily, so ``import quadpend.core.layout`` stays light)::

    quadpend.simulate(scenario, controller=None, *, seed=None, overrides=None, record=None) -> Result
    quadpend.load_scenario(name_path_or_dict, *, seed=None, overrides=None) -> Scenario
    @quadpend.register(name, config=MyConfig)   # a controller of your own, usable from YAML
    quadpend.ControllerConfig, Command, Measurement, ReferenceSample, Diagnostic, DesignContext
    quadpend.STATES, quadpend.INPUTS            # the named state and input layouts
    quadpend.make_controller(config, scenario)  # a controller object from a config, designed for a scenario
    quadpend.mix(collective_N, torque_B_Nm, params) -> (4,) rotor thrusts (unmix: back)
    quadpend.load_results(path) -> pandas.DataFrame   # a sweep's or scorecard's results table
"""

from __future__ import annotations

import importlib

_API = {
    "simulate": "quadpend.pipeline",
    "load_scenario": "quadpend.pipeline",
    "Result": "quadpend.pipeline",
    "resolve_scenario": "quadpend.pipeline",
    "ScenarioError": "quadpend.sim.scenario",
    "Scenario": "quadpend.sim.scenario",
    "register": "quadpend.controllers.registry",
    "ControllerConfig": "quadpend.controllers.config",
    "HoverDesign": "quadpend.controllers.config",
    "DesignContext": "quadpend.controllers.design.context",
    "Command": "quadpend.core.interface",
    "Measurement": "quadpend.core.interface",
    "ReferenceSample": "quadpend.core.interface",
    "Diagnostic": "quadpend.core.interface",
    "Controller": "quadpend.core.interface",
    "STATES": "quadpend.core.layout",
    "INPUTS": "quadpend.core.layout",
    "Trajectory": "quadpend.sim.trajectory",
    "mix": "quadpend.controllers.models.mixer",
    "unmix": "quadpend.controllers.models.mixer",
    "make_controller": "quadpend.pipeline",
    "load_results": "quadpend.apps.sweep",
}
__all__ = sorted(_API)  # noqa: PLE0605 - the names are the keys of _API, resolved lazily by __getattr__


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'quadpend' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
