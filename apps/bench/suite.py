"""A bench suite: tasks of seeded cells with a success criterion and the metrics that matter.

Shipped suites live in ``bench/`` (``bench/v1.yaml``); a suite file may come from a stranger, so it
is read with ``safe_load`` into this schema, every scenario it names is resolved and validated, and
its size is computed and capped before anything runs. Its *digest* is the SHA-256 of its canonical
content: the validated suite with every scenario it names resolved (so an edit of a shipped scenario
that a task uses changes it), and it is what makes two scorecards comparable.
"""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, NonNegativeInt, PositiveInt, ValidationError, field_validator, model_validator

from quadpend.apps.sweep import FOLDER_NAME, MAX_SWEEP_RUNS, FolderName, load_base
from quadpend.controllers import registry
from quadpend.controllers.config import MissingExtraError
from quadpend.core.layout import STATES
from quadpend.core.paths import bench_dir
from quadpend.core.schema import Strict
from quadpend.pipeline import resolve_named
from quadpend.sim.metrics import KNOWN_METRICS
from quadpend.sim.overrides import apply_overrides
from quadpend.sim.scenario import (
    MAX_SEED,
    ExpectValue,
    ScenarioError,
    line_of,
    read_yaml,
    scenario_from_dict,
    validate_mapping,
)

#: most seeds one cell may ask for
MAX_SEEDS = 1000
#: most tasks and cells per task of one suite
MAX_TASKS, MAX_CELLS = 50, 100
#: the largest --seed-offset (a listed seed is at most MAX_SEED - this, so every shifted seed is a seed)
MAX_SEED_OFFSET = 10**12

Seeds = (
    Annotated[int, Field(strict=True, ge=1, le=MAX_SEEDS)]
    | list[Annotated[int, Field(strict=True, ge=0, le=MAX_SEED - MAX_SEED_OFFSET)]]
)
Jitter = dict[str, Annotated[float, Field(ge=0.0, le=10.0)]]
#: a design: a controller mapping ``{type: ..., ...}``, or ``{scenario: NAME}`` (that scenario's controller)
Design = dict[str, Any]


def _run_ok() -> dict[str, ExpectValue]:
    return {"status": "ok"}


def _labels(d: dict, dots: bool = True) -> dict:
    for k in d:
        if not FOLDER_NAME.fullmatch(k) or (not dots and "." in k):
            allowed = "_ . -" if dots else "_ -"
            raise ValueError(f"label {k!r}: 1 to 100 letters, digits, {allowed} starting with a letter or digit")
    return d


def _designs(d: dict) -> dict:
    for name, v in d.items():
        if not isinstance(v, dict) or not v:
            raise ValueError(f"design {name!r}: a controller mapping {{type: ...}} or {{scenario: NAME}}")
        if "scenario" in v and set(v) != {"scenario"}:
            raise ValueError(f"design {name!r}: {{scenario: NAME}} takes no other keys")
        if "scenario" not in v and "type" not in v:
            raise ValueError(f"design {name!r}: give its type (or scenario: NAME for that scenario's controller)")
    return d


def _seed_list(seeds: int | list[int]) -> list[int]:
    return list(range(seeds)) if isinstance(seeds, int) else list(seeds)


def _check_seeds(v):
    if isinstance(v, list) and (not v or len(set(v)) != len(v) or len(v) > MAX_SEEDS):
        raise ValueError(f"a list of seeds must be non-empty, not repeat and hold at most {MAX_SEEDS}")
    return v


class CellSpec(Strict):
    """One cell of a task: the task's base (or its own), with dotted overrides."""

    description: str = ""
    """one line for the scorecard"""
    base: str | dict | None = Field(None, description="this cell's own scenario (default: the task's base)")
    set: dict[str, Any] = Field(default_factory=dict, description="dotted overrides on the base")
    seeds: Seeds | None = Field(None, description="this cell's seeds (default: the task's)")
    x0_jitter: Jitter | None = Field(None, description="this cell's x0 jitter (default: the task's; {} for none)")
    designs: dict[str, Design] = Field(default_factory=dict, description="shipped-controller designs for this cell")

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, v):
        return _check_seeds(v)

    @field_validator("x0_jitter")
    @classmethod
    def _jit(cls, d):
        return d if d is None else STATES.known(d)

    @field_validator("designs")
    @classmethod
    def _des(cls, d):
        return _designs(d)


class TaskSpec(Strict):
    """A task: cells of seeded runs, what counts as a success, which metrics matter."""

    description: str = ""
    """one line for the scorecard"""
    base: str | dict
    """the scenario its cells start from (a shipped name, a path relative to the suite, or a mapping);
    the target replaces its controller"""
    set: dict[str, Any] = Field(default_factory=dict, description="dotted overrides on the base")
    cells: dict[str, CellSpec]
    """label -> a cell"""
    seeds: Seeds = Field(10, description="n (seeds 0..n-1) or a list, per cell")
    quick_seeds: PositiveInt = Field(2, description="seeds per cell under --quick (the first ones)")
    x0_jitter: Jitter = Field(default_factory=dict, description="x0 += U(-a, a) per seed (SI units)")
    jitter_seed: NonNegativeInt = 0
    """seed of the x0 jitter draws (the same for every target: paired comparisons)"""
    success: dict[str, ExpectValue] = Field(default_factory=_run_ok)
    """what counts as a success: expect-style bounds on each run's metrics (always with status ok)"""
    metrics: dict[str, Literal["lower", "higher"]] = Field(default_factory=dict)
    """metric path -> which way is better: medians reported, changes tested by `bench compare`"""
    pass_rate: Annotated[float, Field(gt=0.0, le=1.0)] = 0.9
    """the task is met when its success rate over all its cells reaches this"""
    designs: dict[str, Design] = Field(default_factory=dict, description="shipped-controller designs for this task")

    @field_validator("cells")
    @classmethod
    def _cells(cls, d):
        return _labels(_nonempty(d, MAX_CELLS))

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, v):
        return _check_seeds(v)

    @field_validator("x0_jitter")
    @classmethod
    def _jit(cls, d):
        return STATES.known(d)

    @field_validator("designs")
    @classmethod
    def _des(cls, d):
        return _designs(d)

    @field_validator("success")
    @classmethod
    def _success(cls, d):
        for k in d:
            if k.split(".")[0] not in KNOWN_METRICS:
                raise ValueError(f"unknown metric {k!r}; known: {', '.join(KNOWN_METRICS)}")
        if d.get("status", "ok") != "ok":
            raise ValueError("success needs status: ok (a run that fell or diverged never succeeds)")
        return {"status": "ok", **d}

    @field_validator("metrics")
    @classmethod
    def _metrics(cls, d):
        for k in d:
            if k.split(".")[0] not in KNOWN_METRICS or k.split(".")[0] in ("status", "message", "events"):
                raise ValueError(f"{k!r} is not a numeric metric; known: {', '.join(KNOWN_METRICS)}")
        return d


def _nonempty(d: dict, most: int) -> dict:
    if not d:
        raise ValueError("give at least one")
    if len(d) > most:
        raise ValueError(f"at most {most}, got {len(d)}")
    return d


class ComputeSpec(Strict):
    """Where the compute task times each target: the first of ``cells`` (``task.cell``) whose task
    the target supports, at the cell's start state and first seed, with the LQR timed on the same cell."""

    cells: list[str] = Field(min_length=1, max_length=10)
    """``task.cell`` in order of preference"""
    repeats: Annotated[int, Field(ge=1, le=50)] = 3
    """episodes per target (interleaved with the LQR's)"""
    quick_repeats: Annotated[int, Field(ge=1, le=50)] = 1
    """episodes per target under --quick"""


class Suite(Strict):
    """A versioned bench suite (``bench/v1.yaml``)."""

    name: Annotated[FolderName, Field(min_length=1)]
    """the suite's name (the folder under --out); scorecards of one name and digest are comparable"""
    version: PositiveInt
    """bumped whenever a task changes what it measures"""
    description: str = ""
    """one paragraph"""
    designs: dict[str, Design] = Field(default_factory=dict)
    """shipped controller name -> the design a bench of that name runs (tasks and cells may override)"""
    tasks: dict[str, TaskSpec]
    """label -> a task"""
    compute: ComputeSpec
    """where the compute task times each target"""

    @field_validator("tasks")
    @classmethod
    def _tasks(cls, d):
        return _labels(_nonempty(d, MAX_TASKS), dots=False)  # (compute names a cell as task.cell)

    @field_validator("designs")
    @classmethod
    def _des(cls, d):
        return _designs(d)

    @model_validator(mode="after")
    def _compute_cells(self):
        for ref in self.compute.cells:
            task, _, cell = ref.partition(".")
            if task not in self.tasks or cell not in self.tasks[task].cells:
                known = ", ".join(f"{t}.{c}" for t, ts in self.tasks.items() for c in ts.cells)
                raise ValueError(f"compute.cells: {ref!r} is not a task.cell; known: {known}")
        return self


class Cell:
    """A resolved cell: its scenario data (controller still the base's), seeds and jitter."""

    def __init__(self, task: str, label: str, scenario: dict, seeds: list[int], jitter: dict, designs: dict):
        self.task, self.label, self.scenario, self.seeds, self.jitter = task, label, scenario, seeds, jitter
        self.designs = designs  # name -> resolved controller mapping (cell > task > suite)


class LoadedSuite:
    """A validated suite with every cell resolved (``cells[task]`` in order) and its digest."""

    def __init__(self, suite: Suite, source: str, text: str, cells: dict[str, list[Cell]], digest: str):
        self.suite, self.source, self.text, self.cells, self.digest = suite, source, text, cells, digest

    @property
    def name(self) -> str:
        return self.suite.name

    def n_runs(self) -> int:
        """Runs one target takes (every cell's seeds)."""
        return sum(len(c.seeds) for cs in self.cells.values() for c in cs)

    def fail(self, where: tuple, message: str) -> ScenarioError:
        return ScenarioError(self.source, ".".join(str(w) for w in where), message, line_of(where, self.text))


def resolve_suite(arg: str | Path) -> Path:
    """A path, or the name of a shipped suite (``v1``)."""
    return resolve_named(arg, bench_dir(), "bench suite (see bench/)")


def load_suite(path: str | Path, quick: bool = False, seed_offset: int = 0) -> LoadedSuite:
    """Read and resolve a suite. ``quick``: each task's first ``quick_seeds`` seeds per cell;
    ``seed_offset``: every seed shifted by it (another seed set, e.g. to check that ``compare``
    flags no more often than its level). Errors are one-line :class:`ScenarioError` naming the file,
    its line and the field."""
    src, p = str(path), Path(path)
    data, text = read_yaml(p)
    suite = validate_mapping(Suite, data, src, text, "bench suite")
    if not 0 <= seed_offset <= MAX_SEED_OFFSET:
        raise ScenarioError(src, "", f"--seed-offset {seed_offset}: a whole number from 0 to {MAX_SEED_OFFSET}")

    def fail(where: tuple, message: str):
        raise ScenarioError(src, ".".join(str(w) for w in where), message, line_of(where, text)) from None

    # the size first, from the spec's arithmetic (before any scenario is resolved)
    total = 0
    for task in suite.tasks.values():
        for cell in task.cells.values():
            n = len(_seed_list(cell.seeds if cell.seeds is not None else task.seeds))
            total += min(n, task.quick_seeds) if quick else n
    if total > MAX_SWEEP_RUNS:
        fail(("tasks",), f"the suite expands to {total} runs per target; at most {MAX_SWEEP_RUNS}")
    base_cache: dict[str, dict] = {}

    def base_of(ref: str | dict, where: tuple) -> dict:
        key = json.dumps(ref, sort_keys=True, default=str)
        if key not in base_cache:
            base_cache[key] = load_base(ref, p, ".".join(str(w) for w in where))
        return copy.deepcopy(base_cache[key])

    def design_of(v: dict, where: tuple) -> dict:
        d = dict(base_of(v["scenario"], where)["controller"]) if "scenario" in v else dict(v)
        name = where[-1]
        if d.get("type") != name:
            fail(where, f"the design of {name!r} has type {d.get('type')!r}: a design is of its own controller")
        if name in registry.available():  # (one of a controller not registered here is kept unchecked)
            try:
                registry.validate(d)
            except ValidationError as e:
                errs = e.errors()
                if any(isinstance((x.get("ctx") or {}).get("error"), MissingExtraError) for x in errs):
                    return d  # its optional dependency is not installed: not supported here, not an error
                x = errs[0]
                loc = ".".join(str(p) for p in x["loc"])
                fail(where, f"{loc + ': ' if loc else ''}{x['msg'].removeprefix('Value error, ')}")
            except (ValueError, registry.UnknownControllerError) as e:
                fail(where, " ".join(str(e).strip("'\"").split()))
        return d

    designs = {k: design_of(v, ("designs", k)) for k, v in suite.designs.items()}
    cells: dict[str, list[Cell]] = {}
    for tname, task in suite.tasks.items():
        tw = ("tasks", tname)
        tdesigns = {**designs, **{k: design_of(v, (*tw, "designs", k)) for k, v in task.designs.items()}}
        out: list[Cell] = []
        for cname, cell in task.cells.items():
            cw = (*tw, "cells", cname)
            d = base_of(cell.base, (*cw, "base")) if cell.base is not None else base_of(task.base, (*tw, "base"))
            for section, ov in ((tw, task.set), (cw, cell.set)):
                try:
                    apply_overrides(d, ov)
                except KeyError as e:
                    fail((*section, "set"), f"unknown path ({e.args[0]})")
            d.pop("expect", None)  # the task's success criterion is what counts, not the scenario's own checks
            d["name"] = f"{tname}.{cname}"
            seeds = _seed_list(cell.seeds if cell.seeds is not None else task.seeds)
            seeds = [s + seed_offset for s in (seeds[: task.quick_seeds] if quick else seeds)]
            jitter = task.x0_jitter if cell.x0_jitter is None else cell.x0_jitter
            try:  # the cell as its base's controller would run it: a bad override is the suite's error,
                scenario_from_dict(dict(d, seed=seeds[0] if seeds else 0), src)  # not "not supported"
            except ScenarioError as e:
                fail((*cw, "set") if cell.set else (*tw, "set"), f"{e.field + ': ' if e.field else ''}{e.message}")
            cdesigns = {**tdesigns, **{k: design_of(v, (*cw, "designs", k)) for k, v in cell.designs.items()}}
            out.append(Cell(tname, cname, d, seeds, dict(jitter), cdesigns))
        cells[tname] = out
    return LoadedSuite(suite, src, text, cells, _digest(suite, cells))


def _digest(suite: Suite, cells: dict[str, list[Cell]]) -> str:
    """SHA-256 of the canonical content: the validated suite and every resolved cell (its scenario
    without a controller, its designs, jitter); the seeds are the suite's (not --quick's or an
    offset's: those are recorded in the scorecard beside the digest)."""
    doc = {
        "suite": suite.model_dump(mode="json"),
        "cells": {
            t: [
                {
                    "label": c.label,
                    "scenario": {k: v for k, v in c.scenario.items() if k not in ("controller", "seed")},
                    "designs": c.designs,
                    "jitter": c.jitter,
                }
                for c in cs
            ]
            for t, cs in cells.items()
        },
    }
    return "sha256:" + hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()
