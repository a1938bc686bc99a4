"""Robustness scorecards: controllers x perturbation levels x seeds, run on the sweep engine.

Spec (YAML; shipped specs live in ``robustness/``)::

    name: paper_controllers
    description: one line
    base: paper/fig4_mpc_outside_xf      # the common plant, start state, duration, sensors: a shipped
                                         # scenario name, a path (relative to the spec) or a mapping
    set: {model.preset: physical}        # dotted overrides on the base, for every controller
    controllers:                         # label -> what replaces the base's controller
      lqr: {controller: {type: lqr, Q: 10, R: 0.1}}
      mine: {controller: {type: "my_pkg.ctrl:MyController", gain: 2}}         # a plug-in
      output_mpc: {scenario: paper/fig11_output_mpc, take: [controller, sensors]}  # sections of a scenario
    seeds: 20                            # scenario seed 0..19 (sensor noise, turbulence), or a list
    x0_jitter: {r: 0.005, x: 0.05}       # optional: x0 += U(-a, a) per seed (the same draw for every
                                         #   controller and level: paired comparisons)
    axes:                                # one axis at a time, the others at the base's values
      mass: {path: model.plant_scale.vehicle_mass_kg, levels: {"x0.7": 0.7, "x1": null, "x1.3": 1.3}}
      latency: {path: timing.latency_steps, levels: {none: 0, "1 step": 1}}
      rotor_1: {levels: {"100%": {faults: []}, "70%": {faults: [{type: rotor_loss, rotor: 1,
                                                                 effectiveness: 0.7, at_s: 0.0}]}}}
    success: {status: ok, final_abs_error.x: {max: 0.05}}   # the expect: syntax; default {status: ok}

A level is a value at the axis' ``path`` (``null``: the base's value), or (without ``path``) a
mapping of dotted overrides. Every
(controller, axis, level, seed) is one resolved, schema-validated scenario; runs that resolve to the
same scenario (the nominal level of every axis) run once and count in each cell. Runs are keyed by
the hash of their resolved scenario, as in a sweep, so re-running skips what is finished.

Outputs, under ``OUT/<name>/``: ``results.parquet`` (the sweep engine's table, one row per distinct
run), ``scorecard.md``, ``scorecard.parquet`` and ``scorecard.png`` (``scorecard_quick.*`` with
``--quick``). Per (controller, axis, level): runs, successes, the success rate with its 95 % Wilson
score interval, and over the successful runs the median settling time, median and worst peak
pendulum angle and median RMS position error (a fallen run has none of these).
"""

from __future__ import annotations

import copy
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, NonNegativeInt, PositiveInt, field_validator, model_validator

from quadpend.apps.cells import (
    RUN_STATUSES,
    jitter_draw,
    jittered_x0,
    median,
    plot_rate_heatmap,
    succeeded,
    wilson_interval,
)
from quadpend.apps.sweep import (
    FOLDER_NAME,
    MAX_SWEEP_RUNS,
    FolderName,
    Results,
    Run,
    SweepError,
    _hash,
    execute,
    load_base,
)
from quadpend.core.layout import STATES
from quadpend.core.paths import robustness_dir
from quadpend.core.schema import Strict
from quadpend.pipeline import resolve_named
from quadpend.sim.metrics import KNOWN_METRICS
from quadpend.sim.overrides import apply_overrides
from quadpend.sim.scenario import (
    MAX_SEED,
    ExpectValue,
    Scenario,
    ScenarioError,
    line_of,
    read_yaml,
    scenario_from_dict,
    validate_mapping,
)
from quadpend.sim.setup import build

#: most seeds a spec may ask for per cell
MAX_SEEDS = 10_000


# ---- spec ----------------------------------------------------------------------------------------
def _label(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


class Axis(Strict):
    """One perturbation: levels given as values at ``path``, or as mappings of dotted overrides.

    A value ``null`` leaves ``path`` at the base's value: the unperturbed run, the same scenario as
    the other axes' nominal levels, so it runs once (``plant_scale: {m: 1.0}`` would be another hash).
    """

    description: str = ""
    """one line for the scorecard"""
    path: str | None = Field(None, description="dotted scenario path the levels set")
    levels: list[Any] | dict[str, Any]
    """the levels: values at path, or {label: {dotted.path: value}}"""
    nominal: str | None = Field(None, description="label of the unperturbed level (marked in the tables)")

    @model_validator(mode="after")
    def _levels(self):
        if not self.levels:
            raise ValueError("an axis needs at least one level")
        if self.path is None:
            if isinstance(self.levels, list):
                raise ValueError("a list of levels needs a path; without one, give {label: {dotted.path: value}}")
            for lab, ov in self.levels.items():
                if not isinstance(ov, dict):
                    raise ValueError(f"level {lab!r}: without a path each level is a mapping {{dotted.path: value}}")
                if not ov:
                    raise ValueError(
                        f"level {lab!r} is empty: give {{dotted.path: value}}, or a path and null "
                        "for the unperturbed level"
                    )
        if self.path is not None:
            paths = [self.path]
        else:
            assert isinstance(self.levels, dict)  # (a list of levels needs a path: refused above)
            paths = [k for ov in self.levels.values() for k in ov]
        if any(str(k).split(".")[0].split("[")[0] == "seed" for k in paths):
            raise ValueError("the seed is the spec's seeds: (every level runs on every seed); it is not an axis")
        labels = [lab for lab, _ in self.cases()]
        if len(set(labels)) != len(labels):
            raise ValueError(f"level labels repeat: {labels}")
        if self.nominal is not None and self.nominal not in labels:
            raise ValueError(f"nominal {self.nominal!r} is not a level; levels: {', '.join(labels)}")
        return self

    def cases(self) -> list[tuple[str, dict[str, Any]]]:
        """(label, {dotted path: value}) of every level, in order."""
        items = [(_label(v), v) for v in self.levels] if isinstance(self.levels, list) else list(self.levels.items())
        return [
            (str(lab), ({} if v is None else {self.path: v}) if self.path is not None else dict(v)) for lab, v in items
        ]


class ControllerEntry(Strict):
    """What one compared controller changes in the base: sections of another scenario (``take``;
    default all of it), then a ``controller`` section, then dotted ``set`` overrides."""

    description: str = ""
    """one line for the scorecard"""
    scenario: str | dict | None = Field(None, description="a shipped name, a path or a mapping")
    take: list[str] | None = Field(None, description="top-level sections of `scenario` to use")
    controller: dict[str, Any] | None = None
    """the controller config (type and fields)"""
    set: dict[str, Any] = Field(default_factory=dict)
    """dotted overrides applied to the base for this controller"""

    @model_validator(mode="after")
    def _consistent(self):
        if self.take is not None:
            if self.scenario is None:
                raise ValueError("take: needs a scenario: to take the sections from")
            unknown = [t for t in self.take if t not in Scenario.model_fields]
            if unknown:
                raise ValueError(f"unknown section(s) {unknown}; known: {', '.join(Scenario.model_fields)}")
        if self.scenario is None and self.controller is None and not self.set:
            raise ValueError("give a controller:, a scenario: or set: overrides")
        return self


def _run_ok() -> dict[str, ExpectValue]:
    """The default success criterion: the run ended ``ok``."""
    return {"status": "ok"}


class RobustnessSpec(Strict):
    name: FolderName = ""
    """the folder under --out; default: the file's name"""
    description: str = ""
    """one line"""
    base: str | dict
    """the scenario every run starts from"""
    set: dict[str, Any] = Field(default_factory=dict, description="dotted overrides on the base")
    controllers: dict[str, ControllerEntry]
    """label -> a controller entry (its config, scenario sections, overrides)"""
    seeds: (
        Annotated[int, Field(strict=True, ge=1, le=MAX_SEEDS)]
        | list[Annotated[int, Field(strict=True, ge=0, le=MAX_SEED)]]
    ) = Field(20, description="n (seeds 0..n-1) or a list")
    x0_jitter: dict[str, Annotated[float, Field(gt=0.0, le=10.0)]] = Field(
        default_factory=dict, description="x0 += U(-a, a) per seed (a <= 10, SI units)"
    )
    jitter_seed: NonNegativeInt = 0
    """seed of the x0 jitter draws"""
    axes: dict[str, Axis]
    """label -> a perturbation axis (one axis at a time)"""
    success: dict[str, ExpectValue] = Field(default_factory=_run_ok)
    """what counts as a success: expect-style bounds on each run's metrics"""
    settling_state: str = Field("x", description="the state whose settling time the scorecard reports")
    quick_seeds: PositiveInt = Field(3, description="seeds under --quick (the first ones)")
    batch_size: PositiveInt | None = Field(None, description="runs per dask task (default: automatic)")

    @field_validator("controllers", "axes")
    @classmethod
    def _labels(cls, d):
        if not d:
            raise ValueError("give at least one")
        for k in d:
            if not FOLDER_NAME.fullmatch(k):
                raise ValueError(f"label {k!r}: letters, digits, _ . - only")
        return d

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, v):
        if isinstance(v, list) and (not v or len(set(v)) != len(v) or len(v) > MAX_SEEDS):
            raise ValueError(f"a list of seeds must be non-empty, not repeat and hold at most {MAX_SEEDS}")
        return v

    @field_validator("x0_jitter")
    @classmethod
    def _jitter(cls, d):
        return STATES.known(d)

    @field_validator("settling_state")
    @classmethod
    def _state(cls, v):
        STATES.known([v])
        return v

    @field_validator("success")
    @classmethod
    def _success(cls, d):
        for k in d:
            if k.split(".")[0] not in KNOWN_METRICS:
                raise ValueError(f"unknown metric {k!r}; known: {', '.join(KNOWN_METRICS)}")
        status = d.get("status", "ok")
        if status not in RUN_STATUSES:
            raise ValueError(f"status {status!r} is not a run status; known: {', '.join(RUN_STATUSES)}")
        if status != "ok":
            raise ValueError("success needs status: ok (a run that fell or diverged never succeeds)")
        return {"status": "ok", **d}  # always part of success, given or not

    def seed_list(self, quick: bool = False) -> list[int]:
        seeds = list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)
        return seeds[: self.quick_seeds] if quick else seeds


@dataclass(frozen=True)
class Cell:
    """One scorecard entry: a controller at one level of one axis (over all seeds)."""

    controller: str
    axis: str
    level: str


@dataclass
class Plan:
    """A loaded spec: the distinct runs to execute and which (cell, seed) each one serves."""

    spec: RobustnessSpec
    source: str
    seeds: list[int]
    runs: list[Run]
    members: dict[Cell, list[tuple[int, str]]] = field(default_factory=dict)  # cell -> [(seed, run_id)]
    quick: bool = False

    @property
    def n_cell_runs(self) -> int:
        return sum(len(m) for m in self.members.values())


def resolve_spec(arg: str | Path) -> Path:
    """A path, or the name of a shipped robustness spec (``paper_controllers``)."""
    return resolve_named(arg, robustness_dir(), "robustness spec (see robustness/)")


def load_spec(path: str | Path, quick: bool = False) -> Plan:
    """Read a robustness spec and resolve every (controller, axis, level, seed) into a validated run.
    Errors are one-line :class:`ScenarioError` naming the spec file, its line and the field."""
    src, p = str(path), Path(path)
    data, text = read_yaml(p)
    spec = validate_mapping(RobustnessSpec, data, src, text, "robustness spec")
    if not spec.name:
        spec = spec.model_copy(update={"name": p.stem if FOLDER_NAME.fullmatch(p.stem) else "robustness"})

    def fail(where: tuple, message: str):
        raise ScenarioError(src, ".".join(str(w) for w in where), message, line_of(where, text)) from None

    base = load_base(spec.base, p, "base")
    try:
        apply_overrides(base, spec.set)
    except KeyError as e:
        fail(("set",), f"unknown path ({e.args[0]})")
    seeds = spec.seed_list(quick)
    n_cells = len(spec.controllers) * sum(len(a.cases()) for a in spec.axes.values())
    if n_cells * len(seeds) > MAX_SWEEP_RUNS:  # from the spec's arithmetic, before anything is resolved
        fail(
            ("seeds",),
            f"the spec expands to {n_cells * len(seeds)} runs ({len(spec.controllers)} controllers x "
            f"{n_cells // len(spec.controllers)} levels x {len(seeds)} seeds); at most {MAX_SWEEP_RUNS} per spec",
        )
    jitter = {s: _jitter(spec, s) for s in seeds}
    plan = Plan(spec, src, seeds, [], {}, quick)
    seen: set[str] = set()
    for label, entry in spec.controllers.items():
        where = ("controllers", label)
        ctrl_base = copy.deepcopy(base)
        if entry.scenario is not None:
            other = load_base(entry.scenario, p, f"controllers.{label}.scenario")
            for section in entry.take if entry.take is not None else list(other):
                ctrl_base[section] = other[section]
        if entry.controller is not None:
            ctrl_base["controller"] = dict(entry.controller)
        try:
            apply_overrides(ctrl_base, entry.set)
        except KeyError as e:
            fail((*where, "set"), f"unknown path ({e.args[0]})")
        ctrl_base["name"] = label
        for axis_name, axis in spec.axes.items():
            for k, (level, overrides) in enumerate(axis.cases()):
                lw = ("axes", axis_name, "levels", level if isinstance(axis.levels, dict) else k)
                d = copy.deepcopy(ctrl_base)
                try:
                    apply_overrides(d, overrides)
                except KeyError as e:
                    fail(lw, f"unknown path ({e.args[0]})")
                members = plan.members.setdefault(Cell(label, axis_name, level), [])
                for seed in seeds:
                    ds = copy.deepcopy(d)
                    ds["seed"] = seed
                    jittered_x0(ds, jitter[seed])
                    try:
                        scn = scenario_from_dict(ds, src)
                        if seed == seeds[0]:  # each cell is built once (the seed changes no size or design)
                            build(scn, src)
                    except ScenarioError as e:
                        fail(lw, f"controller {label}: {e.field + ': ' if e.field else ''}{e.message}")
                    resolved = scn.model_dump(mode="json")
                    rid = _hash(resolved)
                    members.append((seed, rid))
                    if rid not in seen:
                        seen.add(rid)
                        plan.runs.append(
                            Run(
                                run_id=rid,
                                axes={"controller": label, "axis": axis_name, "level": level, "seed": seed},
                                scenario=resolved,
                            )
                        )
    return plan


def _jitter(spec: RobustnessSpec, seed: int) -> dict[str, float]:
    """The x0 offsets of one seed: its own stream, the same for every controller and level."""
    return jitter_draw(spec.x0_jitter, spec.jitter_seed, seed)


# ---- scoring -------------------------------------------------------------------------------------
def scorecard(plan: Plan, rows: list[dict]) -> list[dict]:
    """One record per (axis, level, controller), in spec order.

    ``balanced`` counts the runs with status ``ok`` (whatever the other success criteria say).
    ``n`` counts the runs that executed (a run whose row has status ``error`` could not be simulated
    and is counted under ``errors``, not as a failure; ``missing`` ones have not run yet). The medians
    and the worst peak are over the successful runs; the settling median over those that settled
    (``settled`` of them).
    """
    by_id = {r["run_id"]: r for r in rows}
    st = f"settling_time_s.{plan.spec.settling_state}"
    out = []
    order = [
        Cell(c, a, lev) for a, ax in plan.spec.axes.items() for lev, _ in ax.cases() for c in plan.spec.controllers
    ]
    for cell in order:
        members = plan.members[cell]
        got = [by_id.get(rid) for _, rid in members]
        done = [r for r in got if r is not None]
        valid = [r for r in done if r.get("status") != "error"]
        ok = [r for r in valid if succeeded(r, plan.spec.success)]
        n, k = len(valid), len(ok)
        lo, hi = wilson_interval(k, n)
        settle = [r.get(st) for r in ok if isinstance(r.get(st), (int, float))]
        peaks = [r.get("peak_pendulum_angle_deg") for r in ok]
        out.append(
            {
                "controller": cell.controller,
                "axis": cell.axis,
                "level": cell.level,
                "nominal": plan.spec.axes[cell.axis].nominal == cell.level,
                "n": n,
                "balanced": sum(r.get("status") == "ok" for r in valid),
                "successes": k,
                "errors": len(done) - n,
                "missing": len(got) - len(done),
                "success_rate": k / n if n else None,
                "ci95_low": lo if n else None,
                "ci95_high": hi if n else None,
                "settled": len(settle),
                "settling_time_s_median": median(settle),
                "peak_pendulum_angle_deg_median": median(peaks),
                "peak_pendulum_angle_deg_max": max((float(x) for x in peaks if x is not None), default=None),
                "rms_tracking_error_m_median": median(r.get("rms_tracking_error_m") for r in ok),
            }
        )
    return out


# ---- outputs -------------------------------------------------------------------------------------
def _f(v, spec: str) -> str:
    return "–" if v is None else format(v, spec)


def _pct(v) -> str:
    return "–" if v is None else f"{100 * v:.0f}"


def _success_cell(r: dict) -> str:
    if not r["n"]:
        return "–"
    return f"{_pct(r['success_rate'])} % [{_pct(r['ci95_low'])}–{_pct(r['ci95_high'])}]"


def _criteria(success: dict) -> str:
    parts = []
    for k, v in success.items():
        if isinstance(v, (str, bool)):
            parts.append(f"`{k}` = {v}")
        else:
            b = [f"≥ {v.min:g}" if v.min is not None else "", f"≤ {v.max:g}" if v.max is not None else ""]
            parts.append(f"`{k}` {' and '.join(x for x in b if x)}")
    return ", ".join(parts)


def success_matrix_markdown(plan: Plan, card: list[dict], what: str = "success") -> str:
    """One row per (axis, level), one column per controller: the success rate [95 % CI] in %
    (``what="balanced"``: the share of runs that stayed up, in %)."""
    ctrls = list(plan.spec.controllers)
    idx = {(r["controller"], r["axis"], r["level"]): r for r in card}

    def cell(r):
        if what == "success":
            return _success_cell(r)
        return _pct(r["balanced"] / r["n"]) if r["n"] else "–"

    lines = ["| axis | level | " + " | ".join(ctrls) + " |", "|---|---|" + "---|" * len(ctrls)]
    for axis_name, axis in plan.spec.axes.items():
        for level, _ in axis.cases():
            mark = " (nominal)" if axis.nominal == level else ""
            lines.append(
                f"| {axis_name} | {level}{mark} | " + " | ".join(cell(idx[(c, axis_name, level)]) for c in ctrls) + " |"
            )
    return "\n".join(lines)


DETAIL_HEAD = (
    "| axis | level | controller | runs | balanced | success | success [95 % CI] | settling "
    "{state} median [s] (settled) | peak pendulum median / worst [°] | RMS error median [m] | errors |"
)


def details_markdown(plan: Plan, card: list[dict]) -> str:
    lines = [DETAIL_HEAD.format(state=plan.spec.settling_state), "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in card:
        lines.append(
            f"| {r['axis']} | {r['level']} | {r['controller']} | {r['n']} | {r['balanced']} | {r['successes']} | "
            f"{_success_cell(r)} | "
            f"{_f(r['settling_time_s_median'], '.2f')} ({r['settled']}) | "
            f"{_f(r['peak_pendulum_angle_deg_median'], '.1f')} / {_f(r['peak_pendulum_angle_deg_max'], '.1f')} | "
            f"{_f(r['rms_tracking_error_m_median'], '.4f')} | {r['errors']} |"
        )
    return "\n".join(lines)


def scorecard_markdown(plan: Plan, card: list[dict]) -> str:
    s = plan.spec
    n_err = sum(r["errors"] for r in card)
    n_miss = sum(r["missing"] for r in card)
    n_levels = sum(len(a.cases()) for a in s.axes.values())
    quick = " (--quick)" if plan.quick else ""
    intro = (
        f"{len(s.controllers)} controllers × {n_levels} levels (one axis at a time) × {len(plan.seeds)} seeds"
        f"{quick}: {plan.n_cell_runs} cell runs, {len(plan.runs)} distinct (runs that resolve to the same "
        f"scenario, such as the nominal levels, run once). Success: {_criteria(s.success)}. The interval is the "
        "95 % Wilson score interval; the medians and the worst peak are over the successful runs only (a "
        "fallen run has no settling time), the settling median over those that settled (count in brackets); "
        "*balanced*: runs that stayed up (status ok), whatever the other criteria."
    )
    head = [f"# Robustness scorecard: {s.name}", ""]
    if s.description:
        head += [" ".join(s.description.split()), ""]
    head += [intro]
    if s.x0_jitter:
        offsets = ", ".join(f"{k} (a = {v:g})" for k, v in s.x0_jitter.items())
        head += [
            "",
            (
                f"Initial state per seed: the base x0 plus U(−a, a) on {offsets}, the same draw for every "
                "controller and level."
            ),
        ]
    if n_err or n_miss:
        head += [
            "",
            (
                f"**Incomplete:** {n_err} runs could not execute (status `error`, see results.parquet) and "
                f"{n_miss} have not run; they are not counted."
            ),
        ]
    body = [
        "",
        "## Success rate, % [95 % CI]",
        "",
        success_matrix_markdown(plan, card),
        "",
        "## Balanced (stayed up for the whole run), %",
        "",
        success_matrix_markdown(plan, card, "balanced"),
        "",
        "## Details",
        "",
        details_markdown(plan, card),
        "",
    ]
    return "\n".join(head + body)


def write_parquet(card: list[dict], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = {
        "controller": pa.string(),
        "axis": pa.string(),
        "level": pa.string(),
        "nominal": pa.bool_(),
        "n": pa.int64(),
        "balanced": pa.int64(),
        "successes": pa.int64(),
        "errors": pa.int64(),
        "missing": pa.int64(),
        "settled": pa.int64(),
    }
    cols = list(card[0]) if card else list(types)
    table = pa.table({c: pa.array([r.get(c) for r in card], type=types.get(c, pa.float64())) for c in cols})
    from quadpend.core import fsio

    with fsio.replacing(path, ".parquet") as tmp:
        pq.write_table(table, tmp)


def plot_heatmap(plan: Plan, card: list[dict], path: Path) -> None:
    """Success rate as a heat-map: controllers (rows) x levels (columns) grouped by axis, each cell
    annotated with its rate in %; cells without runs are grey."""
    rate = {(r["controller"], r["axis"], r["level"]): r["success_rate"] for r in card}
    groups = [(a, [lev for lev, _ in ax.cases()]) for a, ax in plan.spec.axes.items()]
    title = f"{plan.spec.name}: success rate in % over {len(plan.seeds)} seeds per cell"
    plot_rate_heatmap(list(plan.spec.controllers), groups, rate, title, path)


def write_scorecard(plan: Plan, card: list[dict], folder: Path) -> dict[str, Path]:
    """``scorecard.{md,parquet,png}`` (``scorecard_quick.*`` for a --quick plan) in ``folder``."""
    from quadpend.core import fsio

    folder = fsio.out_folder(folder)
    stem = "scorecard_quick" if plan.quick else "scorecard"
    paths = {"md": folder / f"{stem}.md", "parquet": folder / f"{stem}.parquet", "png": folder / f"{stem}.png"}
    fsio.write_text(paths["md"], scorecard_markdown(plan, card))
    write_parquet(card, paths["parquet"])
    plot_heatmap(plan, card, paths["png"])
    return paths


# ---- command -------------------------------------------------------------------------------------
def main(
    spec: str,
    out: str = "runs/robustness",
    workers: int | None = None,
    scheduler: str | None = None,
    retry_errors: bool = False,
    quick: bool = False,
    quiet: bool = False,
    batched: bool = True,
) -> int:
    """``quadpend robustness SPEC``: run what is not yet in ``OUT/<name>/results.parquet`` and write
    the scorecard there (``batched``: runs that share a model step their physics together, see
    :func:`~quadpend.apps.sweep.execute`; the results are the same). Returns the exit code (0; 1 when runs ended with status error, which the
    scorecard leaves out; 130 when interrupted: the scorecard then covers what finished). Raises :class:`ScenarioError` for a bad spec and :class:`SweepError` for an
    unreachable scheduler (both one line: the CLI prints them and exits 2)."""
    plan = load_spec(resolve_spec(spec), quick=quick)
    from quadpend.core import fsio

    try:
        folder = fsio.out_folder(out, plan.spec.name)
    except fsio.OutputError as e:
        raise SweepError(str(e)) from None
    results = Results(folder)
    done = results.done_ids(retry_errors)
    todo = sum(r.run_id not in done for r in plan.runs)
    where = scheduler or ("serial" if workers == 0 else f"local cluster, {workers or 'all'} workers")
    print(
        f"{plan.spec.name}: {len(plan.members)} cells × {len(plan.seeds)} seeds = {plan.n_cell_runs} runs "
        f"({len(plan.runs)} distinct), {len(plan.runs) - todo} already done, {todo} to run ({where})",
        flush=True,
    )
    from tqdm import tqdm

    code = 0
    with tqdm(total=todo, desc=plan.spec.name, unit="run", disable=True if quiet else None) as bar:
        try:
            execute(
                plan.runs,
                results,
                plan.spec.batch_size,
                scheduler,
                workers,
                progress=bar.update,
                retry_errors=retry_errors,
                batched=batched,
            )
        except KeyboardInterrupt:
            code = 130
    card = scorecard(plan, results.rows)
    paths = write_scorecard(plan, card, folder)
    print(success_matrix_markdown(plan, card))
    ids = {r.run_id for r in plan.runs}  # distinct runs (cells may share one)
    errors = sum(1 for r in results.rows if r["run_id"] in ids and r.get("status") == "error")
    print(f"wrote {paths['md']}, {paths['parquet']}, {paths['png']}; results: {results.path}")
    if errors:  # runs that produced no result: the scorecard leaves them out; exit 1 (as quadpend run)
        print(
            f"{errors} of {len(ids)} distinct runs have status error (not counted; see {results.path}; "
            f"--retry-errors runs them again)",
            file=sys.stderr,
        )
    return code or (1 if errors else 0)


def _cli(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m quadpend.apps.robustness", description=__doc__.split("\n")[0])
    ap.add_argument("spec", help="robustness YAML or the name of a shipped spec (robustness/)")
    ap.add_argument("--out", default="runs/robustness", help="results and scorecard go to OUT/<name>/")
    ap.add_argument("--workers", type=int, default=None, help="local workers (default: one per core; 0: serial)")
    ap.add_argument("--scheduler", default=None, help="tcp://HOST:PORT of an existing dask scheduler")
    ap.add_argument("--retry-errors", action="store_true", help="run again the runs whose row has status error")
    ap.add_argument("--quick", action="store_true", help="only the first quick_seeds seeds (default 3)")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        return main(a.spec, a.out, a.workers, a.scheduler, a.retry_errors, a.quick, a.quiet)
    except (ScenarioError, SweepError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(_cli())
