"""The one pipeline: load -> build -> run -> score -> record.

The CLI, sweeps, the report, the golden-bound script and the tests all go through here; a notebook
uses the same three calls::

    import quadpend
    res = quadpend.simulate("paper/fig4_mpc_outside_xf")          # a shipped name, a path or a dict
    res.metrics["settling_time_s"]["x"], res.state("x")           # metrics; (T,) series by name
    res.save("runs/")                                             # <name>.rrd and <name>.metrics.json

Layer: above :mod:`quadpend.sim` (schema, setup, runner, score, recording); below the apps.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadpend.controllers import registry
from quadpend.controllers.config import ControllerConfig
from quadpend.core.paths import scenarios_dir, sweeps_dir
from quadpend.sim.metrics import check_expect
from quadpend.sim.overrides import apply_overrides
from quadpend.sim.runner import run
from quadpend.sim.scenario import MAX_SEED, Scenario, ScenarioError, scenario_from_dict
from quadpend.sim.scenario import load_scenario as _load_file
from quadpend.sim.score import score, score_trajectory
from quadpend.sim.setup import Setup, build
from quadpend.sim.trajectory import Trajectory

__all__ = [
    "Result",
    "ScenarioError",
    "Setup",
    "build",
    "load_scenario",
    "resolve_scenario",
    "resolve_sweep",
    "run",
    "score",
    "score_trajectory",
    "simulate",
    "simulate_many",
]


def resolve_named(arg: str | Path, folder: Path, what: str) -> Path:
    """A YAML path (``.yaml``/``.yml``: checked when read), or the name of a file shipped in ``folder``
    (no ``..``, not absolute: a name never leaves its folder). Anything else, e.g. ``/etc/passwd``, is
    a :class:`ScenarioError`."""
    p = Path(arg)
    if p.suffix in (".yaml", ".yml"):
        return p
    if not p.is_absolute() and ".." not in p.parts and str(arg).strip():
        shipped = folder / f"{arg}.yaml"
        if shipped.exists():
            return shipped
    from quadpend.core.suggest import did_you_mean

    names = (
        [f.relative_to(folder).with_suffix("").as_posix() for f in folder.rglob("*.yaml")] if folder.is_dir() else []
    )
    raise ScenarioError(str(arg), "", f"not a .yaml file and no shipped {what}{did_you_mean(str(arg), names)}")


def resolve_scenario(arg: str | Path) -> Path:
    """A path, or the name of a shipped scenario (``lqr_hover``, ``paper/fig3_horizon_n20``)."""
    return resolve_named(arg, scenarios_dir(), "scenario (see `quadpend list`)")


def resolve_sweep(arg: str | Path) -> Path:
    """A path, or the name of a shipped sweep spec (``horizon_study``)."""
    return resolve_named(arg, sweeps_dir(), "sweep (see sweeps/)")


def load_scenario(
    scenario: str | Path | Mapping | Scenario,
    *,
    seed: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    source: str | None = None,
) -> Scenario:
    """A validated :class:`Scenario` from a shipped name, a YAML path, a mapping or a Scenario.

    Args:
        seed: replaces the scenario's seed (sensor noise, gusts).
        overrides: ``{dotted path: value}`` (``"controller.horizon": 5``, ``"x0.r": 0.02``), applied to
            the scenario's data and re-validated, as a sweep axis would be.
        source: the name errors use (default: the path, or ``<scenario>``).
    Raises:
        ScenarioError: one line naming the file, line and field.
    """
    return _load(scenario, seed, overrides, source)[0]


def make_controller(config: Any, scenario: str | Path | Mapping | Scenario = "lqr_hover"):
    """A controller object (``reset``/``step``) built from ``config`` -- a :class:`ControllerConfig`,
    a ``{type: ..., ...}`` mapping, a type name or a registered class -- and designed for
    ``scenario`` (its parameters, control period, thrust band, sensors and latency), exactly as a run
    of that scenario with that controller would build it. Raises :class:`ScenarioError` naming
    ``controller`` for a config that does not validate or build."""
    scn, src = _load(scenario, None, None, None)
    cfg = _as_config(config)
    if cfg is None:
        raise TypeError(
            f"make_controller takes a config, a {{type: ...}} mapping, a type name or a registered "
            f"class, got {type(config).__name__}"
        )
    try:
        scn = scn.model_copy(update={"controller": registry.validate(cfg)})
    except (ValueError, registry.UnknownControllerError) as e:
        raise ScenarioError(src, "controller", str(e)) from None
    return build(scn, src).controller


def _as_config(controller) -> ControllerConfig | dict | None:
    """A controller given as a config, a ``{type: ...}`` mapping, a type name or a registered class,
    as the config that replaces the scenario's (None: an object, a factory, or nothing)."""
    if isinstance(controller, (ControllerConfig, Mapping)):
        return controller if isinstance(controller, ControllerConfig) else dict(controller)
    if isinstance(controller, str):
        return {"type": controller}
    if isinstance(controller, type):
        entry = registry.entry_of(controller)
        if entry is None:
            raise TypeError(
                f"controller={controller.__name__}: a class must be registered with @quadpend.register "
                "(or pass an instance, or a factory f(DesignContext))"
            )
        return {"type": entry.name}
    return None


def _load(scenario, seed, overrides, source) -> tuple[Scenario, str]:
    if seed is not None and (
        isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED
    ):
        raise TypeError(f"seed= takes an integer from 0 to 2**63 - 1, got {seed!r}")
    if overrides is not None and not isinstance(overrides, Mapping):
        raise TypeError(f"overrides= takes a mapping {{dotted path: value}}, got {type(overrides).__name__}")
    if not isinstance(scenario, (Scenario, Mapping, str, Path)):
        raise TypeError(
            f"scenario: a shipped name, a YAML path, a mapping or a Scenario, got {type(scenario).__name__}"
        )
    if isinstance(scenario, Scenario):
        scn, src = scenario, source or "<scenario>"
    elif isinstance(scenario, Mapping):
        scn, src = scenario_from_dict(dict(scenario), source or "<scenario>"), source or "<scenario>"
    else:
        path = resolve_scenario(scenario)
        scn, src = _load_file(path), source or str(path)
    if overrides:
        data = scn.model_dump(mode="json")
        try:
            apply_overrides(data, overrides)
        except KeyError as e:
            raise ScenarioError(src, str(e.args[0]).split(":")[0], f"unknown path ({e.args[0]})") from None
        scn = scenario_from_dict(data, src)
    if seed is not None:
        scn = scn.model_copy(update={"seed": int(seed)})
    return scn, src


@dataclass
class SavedRun:
    """Where :meth:`Result.save` wrote a run."""

    metrics_path: Path | None
    rrd_path: Path | None


@dataclass
class Result:
    """One simulated run: its scenario, what was built, the trajectory, and the metrics document
    (``{"scenario", "source", "seed", ...metrics..., "expect": {"checked", "failures"}}``)."""

    scenario: Scenario
    source: str
    setup: Setup
    trajectory: Trajectory
    metrics: dict = field(default_factory=dict)
    #: what went wrong streaming the run live (``simulate(live=...)``; "" when all was sent)
    live_error: str = ""

    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def status(self) -> str:
        """``ok``, ``fell``, ``diverged``, ``error`` or ``interrupted``."""
        return self.trajectory.status

    @property
    def failures(self) -> list[str]:
        """The scenario's ``expect:`` bounds this run fails (empty when it has none)."""
        return list(self.metrics["expect"]["failures"])

    @property
    def ok(self) -> bool:
        """The run finished (status ``ok``) and met every ``expect:`` bound."""
        return self.status == "ok" and not self.failures

    @property
    def t_s(self) -> np.ndarray:
        """(T,) time of every physics step, s."""
        return self.trajectory.t_s

    def state(self, name: str) -> np.ndarray:
        """(T,) the true series of one named state (``STATES``), SI units, at ``t_s``."""
        return self.trajectory.state(name)

    def save(
        self,
        out: str | Path,
        name: str | None = None,
        *,
        recording: bool = True,
        metrics_file: bool = True,
        live: str | None = None,
    ) -> SavedRun:
        """Write ``<out>/<name>.rrd`` (the Rerun recording) and ``<out>/<name>.metrics.json``; ``name``
        defaults to the scenario's name. Without ``recording``, an earlier ``<name>.rrd`` there is
        removed (the folder never pairs these metrics with another run's recording). ``live`` (a gRPC URL): also send the finished run to a viewer
        there (``simulate(live=...)`` streams it while it runs instead); raises
        :class:`~quadpend.sim.recording.LiveError` when nothing listens there."""
        from quadpend.core import fsio

        stem = name or self.name
        problem = fsio.name_problem(stem) if isinstance(stem, str) else "a run name is a text"
        if problem:
            raise ValueError(f"run name {stem!r}: {problem}")
        out = fsio.out_folder(out)
        staged: list[fsio.Staged] = []
        try:
            if recording:
                from quadpend.sim.recording import save_recording

                staged.append(fsio.Staged(out / f"{stem}.rrd", ".rrd"))
                save_recording(staged[-1].tmp, self.trajectory, self.scenario_yaml(), self.metrics, self.setup.geometry)
            if metrics_file:
                staged.append(fsio.Staged(out / f"{stem}.metrics.json"))
                staged[-1].tmp.write_text(json.dumps(self.metrics, indent=2) + "\n", encoding="utf-8")
            with fsio.locked(out):  # a second process saving the same name: each pair stays one run's
                paths = [s.commit() for s in staged]
                if metrics_file and not recording:  # an earlier run's recording is not this run's
                    fsio.remove_file(out / f"{stem}.rrd")
        except BaseException:
            for s in staged:
                s.discard()
            raise
        rpath = paths[0] if recording else None
        mpath = paths[-1] if metrics_file else None
        if live:  # after the files are saved: a viewer that is not there costs no file
            from quadpend.sim.recording import send_live

            send_live(live, self.trajectory, self.scenario_yaml(), self.metrics, self.setup.geometry)
        return SavedRun(mpath, rpath)

    def scenario_yaml(self) -> str:
        """The scenario that ran, as YAML (what the recording's ``meta/scenario`` shows)."""
        import yaml

        return yaml.safe_dump(self.scenario.model_dump(mode="json"), sort_keys=False)

    def __repr__(self) -> str:
        m = self.metrics
        settle = (m.get("settling_time_s") or {}).get("x")
        return (
            f"Result({self.name!r}, status={self.status!r}, settling_time_s.x={settle}, "
            f"peak_pendulum_angle_deg={m.get('peak_pendulum_angle_deg')}, failures={len(self.failures)})"
        )


def metrics_document(scn: Scenario, source: str, metrics: dict) -> dict:
    """The metrics of a run with what identifies it and the verdict of its ``expect:`` block."""
    failures = check_expect(metrics, scn.expect) if scn.expect else []
    return {
        "scenario": scn.name,
        "source": source,
        "seed": scn.seed,
        **metrics,
        "expect": {"checked": bool(scn.expect), "failures": failures},
    }


def simulate(
    scenario: str | Path | Mapping | Scenario,
    controller: Any = None,
    *,
    seed: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    record: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    source: str | None = None,
    live: str | None = None,
    realtime: bool = False,
) -> Result:
    """Load (see :func:`load_scenario`), build, run and score one scenario.

    Args:
        controller: None (the scenario's ``controller:``); a config, a ``{type: ..., ...}`` mapping, a
            type name or a registered class (each replaces the scenario's ``controller:``); a
            controller object with ``reset()``/``step(meas, ref)``; or a factory
            ``f(DesignContext) -> controller`` (those two are named in the metrics' ``controller_override``).
        record: a folder (``True``: ``runs/``): also :meth:`Result.save` the run there.
        source: the name errors and the metrics use for the scenario (default: its path).
        progress: ``progress(k, n)`` after each control step.
        live: a Rerun gRPC URL (``quadpend.sim.recording.DEFAULT_LIVE_URL``: a local ``rerun``): stream
            the run there while it is simulated, then the whole run (what ``save`` records). The
            stream only reads the plant: the physics and the metrics are the same without it.
        realtime: pace the live stream at real time (one simulated second per wall second).
    Never raises for a run that fails (the status and metrics say what happened); raises
    :class:`ScenarioError` for a scenario that cannot be loaded or built, and
    :class:`~quadpend.sim.recording.LiveError` (before anything runs) when nothing listens at ``live``.
    """
    if record is True:
        record = "runs"
    elif record is False:
        record = None
    elif record is not None and not isinstance(record, (str, Path)):
        raise TypeError(f"record= takes a folder (str or Path), got {type(record).__name__}")
    scn, src = _load(scenario, seed, overrides, source)
    config = _as_config(controller)
    if config is not None:  # a config replaces the scenario's: what ran is what is saved
        try:
            scn = scn.model_copy(update={"controller": registry.validate(config)})
        except (ValueError, registry.UnknownControllerError) as e:
            raise ScenarioError(src, "controller", str(e)) from None
        controller = None
    if realtime and not live:
        raise TypeError("realtime=True paces a live stream: pass live=URL too")
    setup = build(scn, src, controller)
    stream = None
    if live:
        from quadpend.sim.recording import LiveStream

        stream = LiveStream.for_setup(live, setup, setup.geometry, realtime=realtime)
        user_progress = progress

        def progress(k: int, n: int) -> None:
            stream.progress(k, n)
            if user_progress is not None:
                user_progress(k, n)

    try:
        tr = run(setup, progress=progress)
    except BaseException:
        if stream is not None:
            stream.close(timeout_s=1.0)
        raise
    doc = metrics_document(scn, src, score(setup, tr))
    if controller is not None:  # an object or a factory: the scenario's controller: section did not run
        doc["controller_override"] = f"{type(setup.controller).__module__}.{type(setup.controller).__qualname__}"
    result = Result(scn, src, setup, tr, doc)
    if stream is not None:
        result.live_error = stream.finish(tr, result.scenario_yaml(), doc)
    if record is not None:
        result.save(record)
    return result


def simulate_many(
    scenarios: Sequence[str | Path | Mapping | Scenario], *, nthread: int | None = None
) -> list[Result | Exception]:
    """:func:`simulate` of each scenario (each with its own ``controller:``), the runs that share a
    model's sizes stepped together: their controllers one by one, their physics in one
    ``mujoco.rollout`` call per period (:func:`quadpend.sim.batch.run_many`, ``nthread`` worker
    threads). Each :class:`Result` is the one :func:`simulate` gives, bit for bit (its wall time is
    the group's, shared); a scenario that cannot be loaded or built gives its exception in its place.
    A KeyboardInterrupt is raised (the runs end as ``interrupted``)."""
    from quadpend.sim.batch import groups, run_many

    out: list[Result | Exception | None] = [None] * len(scenarios)
    built: list[tuple[int, Scenario, str, Setup]] = []
    for i, sc in enumerate(scenarios):
        try:
            scn, src = _load(sc, None, None, None)
            built.append((i, scn, src, build(scn, src)))
        except Exception as e:  # noqa: BLE001 - one bad scenario must not stop the others
            out[i] = e
    for g in groups([b[3] for b in built]):
        members = [built[j] for j in g]
        trs = run_many([b[3] for b in members], nthread)
        for (i, scn, src, setup), tr in zip(members, trs):
            try:
                out[i] = Result(scn, src, setup, tr, metrics_document(scn, src, score(setup, tr)))
            except Exception as e:  # noqa: BLE001 - as simulate would raise it, for this run only
                out[i] = e
    results: list[Result | Exception] = []
    for r in out:
        assert r is not None  # every scenario gave its result or its exception
        results.append(r)
    return results
