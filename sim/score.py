"""Scoring a run: the metrics of a :class:`~quadpend.sim.trajectory.Trajectory` from it and its
scenario alone (so a saved run can be re-scored without re-running it)."""

from __future__ import annotations

from quadpend.core.interface import HasTerminalSet
from quadpend.sim.metrics import compute_metrics
from quadpend.sim.scenario import Scenario
from quadpend.sim.trajectory import Trajectory


def score_trajectory(scn: Scenario, tr: Trajectory, params=None) -> dict:
    """The metrics of ``tr``, a run of ``scn``: constraints, reference steps, wind windows and the
    circle schedule from the scenario, gravity from its parameters (``params``: given, or derived)."""
    from quadpend.sim.setup import scenario_params

    params = params if params is not None else scenario_params(scn)
    step_times = scn.references.build(scn.timing.duration_s).step_times()
    windows = [w for d in scn.disturbances for w in d.constant_windows()]
    return compute_metrics(
        tr,
        scn.constraints,
        step_times,
        windows,
        scn.metrics.settling_fraction,
        scn.metrics.settling_floor,
        circle=scn.references.circle,
        params=params,
    )


def score(setup, tr: Trajectory) -> dict:
    """The metrics of a run of ``setup`` (a :class:`~quadpend.sim.setup.Setup`), plus ``x0_in_xf``
    when its controller has a terminal set."""
    m = score_trajectory(setup.scenario, tr, setup.params)
    ctrl = setup.controller
    if isinstance(ctrl, HasTerminalSet) and ctrl.terminal_set is not None:
        m["x0_in_xf"] = ctrl.terminal_set.contains(setup.x0)
    return m
