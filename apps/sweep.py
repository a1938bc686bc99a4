"""Sweeps and Monte Carlo: a base scenario plus axes over any scenario field, run on dask.distributed.

Spec (YAML)::

    name: horizon_study
    description: one line
    base: paper/fig4_mpc_outside_xf      # a shipped scenario name or a path (relative to the spec)
    grid:                                # Cartesian product
      controller.horizon: [3, 5, 10, 20]
      controller.terminal_cost: [dare, 1.0]
    zip:                                 # advanced together (equal lengths), crossed with the grid
      x0.r: [0.01, 0.02]
      x0.x: [0.2, 0.1]
    random:                              # seeded samples, crossed with the grid
      n: 100
      seed: 0
      axes: {x0.r: {uniform: [-0.05, 0.05]}, x0.rdot: {normal: [0.0, 0.1]}}
    repeat: 3                            # Monte Carlo: seed = base seed + 0..K-1

Paths address scenario fields with dots and list indices (``disturbances[0].force_N.x``). Every
resolved run is validated by the scenario schema; an unknown path is an error that names it.
Each run is keyed by a hash of its resolved scenario, so re-running a sweep skips finished runs.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
from pydantic import AfterValidator, ConfigDict, Field, PositiveInt, field_validator, model_validator

from quadpend.core.schema import RefuseBool
from quadpend.pipeline import resolve_scenario
from quadpend.sim.batch import default_threads
from quadpend.sim.overrides import apply_overrides, path_problem
from quadpend.sim.scenario import (
    ScenarioError,
    line_of,
    load_scenario,
    read_text,
    read_yaml,
    scenario_from_dict,
    validate_mapping,
    with_line,
)
from quadpend.sim.setup import check_timing

if TYPE_CHECKING:
    from distributed import Future


class RandomAxis(RefuseBool):
    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True)
    uniform: tuple[float, float] | None = None
    """[low, high]: uniform samples"""
    normal: tuple[float, float] | None = None
    """[mean, std]: normal samples"""

    @model_validator(mode="after")
    def _one(self):
        if (self.uniform is None) == (self.normal is None):
            raise ValueError("give exactly one of uniform: [low, high] or normal: [mean, std]")
        bounds = self.uniform or self.normal
        assert bounds is not None  # exactly one (checked above)
        a, b = bounds
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ValueError(f"the bounds must be finite numbers, got [{a}, {b}]")
        if self.uniform is not None and not a <= b:
            raise ValueError(f"uniform: [low, high] needs low <= high, got [{a}, {b}]")
        if not math.isfinite(b - a) or not math.isfinite(abs(a) + abs(b)):
            raise ValueError(f"the bounds [{a}, {b}] are too far apart to sample (their difference overflows)")
        if self.normal is not None and not b >= 0:
            raise ValueError(f"normal: [mean, std] needs std >= 0, got {b}")
        return self


class RandomSpec(RefuseBool):
    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True)
    n: Annotated[int, Field(strict=True, ge=1)]
    """number of samples"""
    seed: Annotated[int, Field(strict=True, ge=0, le=2**32 - 1)] = 0
    """seed of the samples (0 .. 2**32 - 1)"""
    axes: dict[str, RandomAxis]
    """dotted path -> its distribution"""
    vary_seed: bool = Field(False, description="each sample also gets its own scenario seed (sensor noise, gusts)")


#: A folder name a spec may give its results (under ``--out``): no separators, no ``.``/``..``, not absolute.
FOLDER_NAME = re.compile(r"[A-Za-z0-9][\w.\-]{0,99}")


def folder_name(v: str) -> str:
    """``v`` if it is a folder name (:data:`FOLDER_NAME`) or empty, else ValueError (for a spec's ``name``)."""
    if v and not FOLDER_NAME.fullmatch(v):
        raise ValueError(
            "name is a folder name: 1 to 100 letters, digits, _ . - starting with a letter or digit (no path separators)"
        )
    return v


FolderName = Annotated[str, AfterValidator(folder_name)]


#: the most runs one sweep (or robustness spec) may expand to: each resolved run is held in memory
#: (~20 kB) and validated (~0.5 ms) before the first starts; split a larger study into several specs
#: (given one name, they share a results table)
MAX_SWEEP_RUNS = 20_000


class SweepSpec(RefuseBool):
    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True)
    name: FolderName = ""
    """the folder under --out for its results; default: the file's name"""
    description: str = ""
    """one line"""
    base: str | dict
    """the scenario every run starts from: a shipped name, a path (relative to the spec) or a scenario"""
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    """dotted path -> values: the Cartesian product"""
    zip: dict[str, list[Any]] = Field(default_factory=dict)
    """dotted path -> values, advanced together (equal lengths), crossed with the grid"""
    random: RandomSpec | None = None
    """seeded random samples, crossed with the grid"""
    repeat: Annotated[int, Field(strict=True, ge=1)] = 1
    """Monte Carlo: each combination repeated with seed = base seed + 0..K-1"""
    batch_size: PositiveInt | None = Field(default=None, description="runs per dask task (default: automatic)")

    @field_validator("grid")
    @classmethod
    def _nonempty(cls, g):
        for k, v in g.items():
            if not v:
                raise ValueError(f"axis {k!r} is empty")
        return g

    @model_validator(mode="after")
    def _paths(self):
        for k in [*self.grid, *self.zip, *(self.random.axes if self.random else {})]:
            problem = path_problem(k)
            if problem:
                raise ValueError(f"axis {problem}")
        return self

    @model_validator(mode="after")
    def _size(self):
        """The run count, from the spec's arithmetic, before anything is expanded."""
        n, parts = 1, []
        for k, v in self.grid.items():
            n *= len(v)
            parts.append(f"grid {k}: {len(v)}")
        if self.zip:
            n *= len(next(iter(self.zip.values())))
            parts.append(f"zip: {len(next(iter(self.zip.values())))}")
        if self.random is not None:
            n *= self.random.n
            parts.append(f"random.n: {self.random.n}")
        n *= self.repeat
        if self.repeat > 1:
            parts.append(f"repeat: {self.repeat}")
        if n > MAX_SWEEP_RUNS:
            raise ValueError(
                f"the sweep expands to {n:.4g} runs ({' x '.join(parts)}); at most {MAX_SWEEP_RUNS} "
                "per spec (split the study into several specs; one name shares a results table)"
            )
        return self

    @field_validator("zip")
    @classmethod
    def _same_length(cls, z):
        lengths = {k: len(v) for k, v in z.items()}
        if len(set(lengths.values())) > 1:
            raise ValueError(
                "zip axes must have equal lengths, got " + ", ".join(f"{k}: {n}" for k, n in lengths.items())
            )
        for k, v in z.items():
            if not v:
                raise ValueError(f"axis {k!r} is empty")
        return z


class Run(RefuseBool):
    """One resolved run: its axis values, its scenario (as data) and its hash. With ``policy``
    (``package.module:function``), the policy drives the scenario through
    :func:`quadpend.envs.evaluate` (``actions``: its convention) in place of the scenario's controller."""

    run_id: str
    axes: dict[str, Any]
    scenario: dict
    policy: str | None = None
    actions: str = "scaled"


def _hash(d: dict) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def load_spec(path: str | Path) -> tuple[SweepSpec, list[Run]]:
    """Read a sweep spec and expand it into validated runs; errors are one-line ScenarioErrors."""
    src = str(path)
    p = Path(path)
    data, text = read_yaml(p)
    spec = validate_mapping(SweepSpec, data, src, text, "sweep spec")
    base = load_base(spec.base, p, "base")
    if not spec.name:
        spec.name = p.stem if FOLDER_NAME.fullmatch(p.stem) else "sweep"
    return spec, expand(spec, base, src)


def load_base(base: str | dict, spec_path: str | Path, field: str = "base") -> dict:
    """The resolved data (``model_dump(mode="json")``) of a spec's base scenario: a shipped name, a
    path (relative to the spec's folder first) or an inline mapping. Errors name the spec and ``field``."""
    src, p = str(spec_path), Path(spec_path)
    if isinstance(base, str):
        base_path = Path(base)
        if not base_path.is_absolute() and (p.parent / base_path).exists():
            base_path = p.parent / base_path
        try:
            base_scn = load_scenario(resolve_scenario(str(base_path) if base_path.exists() else base))
        except ScenarioError as e:  # named where the spec points at it (the file's own error inside)
            raise with_line(ScenarioError(src, field, str(e))) from None
    else:
        base_scn = scenario_from_dict(base, f"{src}: {field}")
    return base_scn.model_dump(mode="json")


def expand(spec: SweepSpec, base: dict, src: str = "<sweep>") -> list[Run]:
    """Every (grid x zip x random x repeat) combination, validated."""
    grid_keys = list(spec.grid)
    grid = list(itertools.product(*spec.grid.values())) if grid_keys else [()]
    zkeys = list(spec.zip)
    zrows = list(zip(*spec.zip.values())) if zkeys else [()]
    rand: list[dict[str, float]] = [{}]
    if spec.random:
        rng = np.random.default_rng(spec.random.seed)
        rand = []
        for i in range(spec.random.n):
            row: dict[str, float] = {"seed": int(spec.random.seed * 100000 + i)} if spec.random.vary_seed else {}
            for k, ax in spec.random.axes.items():
                if ax.uniform:
                    row[k] = float(rng.uniform(*ax.uniform))
                else:
                    assert ax.normal is not None  # exactly one of uniform, normal (RandomAxis)
                    row[k] = float(rng.normal(*ax.normal))
            rand.append(row)
    runs, seen = [], set()
    for g in grid:
        for z in zrows:
            for r in rand:
                for rep in range(spec.repeat):
                    axes = {**dict(zip(grid_keys, g)), **dict(zip(zkeys, z)), **r}
                    if spec.repeat > 1:
                        axes["repeat"] = rep
                    d = _copy(base)
                    try:
                        apply_overrides(d, {k: v for k, v in axes.items() if k != "repeat"})
                    except KeyError as e:
                        raise ScenarioError(src, str(e.args[0]).split(":")[0], f"unknown path ({e.args[0]})") from None
                    if spec.repeat > 1:
                        d["seed"] = int(base.get("seed", 0)) + rep
                    try:
                        scn = scenario_from_dict(d, src)
                        check_timing(scn, src)  # what build would refuse before running: bad input, exit 2
                    except ScenarioError as e:
                        raise _axis_error(spec, src, e, axes) from None
                    resolved = scn.model_dump(mode="json")
                    rid = _hash(resolved)
                    if rid in seen:
                        continue
                    seen.add(rid)
                    runs.append(Run(run_id=rid, axes=axes, scenario=resolved))
    if not runs:
        raise ScenarioError(src, "", "the sweep has no runs")
    return runs


def _copy(o: Any) -> Any:
    """A copy of plain data (dicts, lists, scalars: what ``model_dump(mode="json")`` gives), ~3x
    faster than ``copy.deepcopy``."""
    if type(o) is dict:
        return {k: _copy(v) for k, v in o.items()}
    if type(o) is list:
        return [_copy(v) for v in o]
    return copy.deepcopy(o) if isinstance(o, (dict, list, set)) else o


def _axis_error(spec: SweepSpec, src: str, e: ScenarioError, axes: dict) -> ScenarioError:
    """A run's error named where the spec sets it: the axis whose path the error's field is on (its
    line in the spec), else the field; the axis values of the run appended."""
    field = e.field or ""
    hit = next(
        (k for k in axes if k != "repeat" and (field == k or field.startswith(k + ".") or k.startswith(field + "."))),
        None,
    )
    if hit is None:
        return ScenarioError(src, field, f"{e.message} (from axis values {axes})")
    section = ("grid",) if hit in spec.grid else ("zip",) if hit in spec.zip else ("random", "axes")
    try:
        line = line_of((*section, hit), read_text(Path(src), src))
    except (ScenarioError, OSError, ValueError):
        line = None
    return ScenarioError(src, ".".join((*section, hit)), f"{e.message} (from axis values {axes})", line)


# ---- execution -----------------------------------------------------------------------------------
def _flatten(prefix: str, obj: Any, out: dict) -> None:
    """Nested metrics as dotted columns, the same paths as ``expect:`` (lists of records indexed:
    ``wind_windows.0.end_error_m``); other lists as JSON text."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            _flatten(f"{prefix}.{k}" if prefix else k, v, out)
    elif isinstance(obj, list) and obj and all(isinstance(v, dict) for v in obj):
        for i, v in enumerate(obj):
            _flatten(f"{prefix}.{i}", v, out)
    elif isinstance(obj, list):
        out[prefix] = json.dumps(obj)
    else:
        out[prefix] = obj


def run_batch(
    batch: list[dict], record_dir: str | None = None, nthread: int | None = 1, batched: bool = True
) -> list[dict]:
    """Run several resolved scenarios (one dask task). A failing run is a row with status ``error``
    and its message; Ctrl-C raises :class:`BatchInterrupted` with the rows finished before it.
    Workers reuse compiled models (cached per process).

    ``batched``: the runs that share a model's sizes run together
    (:func:`quadpend.pipeline.simulate_many`: controllers one by one, physics in one rollout call per
    period with ``nthread`` worker threads), in groups of at most :data:`BATCH_GROUP` runs; each row is
    the one the run alone gives. Else one run at a time."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # as on a dask worker (one BLAS thread): the same digits either way
        return _run_batch(batch, record_dir, nthread, batched)


def _run_batch(batch: list[dict], record_dir: str | None, nthread: int | None, batched: bool) -> list[dict]:
    from quadpend.pipeline import simulate, simulate_many

    rows: list[dict] = []
    try:
        policies = [item for item in batch if item.get("policy")]
        batch = [item for item in batch if not item.get("policy")]
        for item in policies:  # a policy steps its env one run at a time
            rows.append(_run_one(item, record_dir, _policy_simulate(item)))
        if not batched:
            for item in batch:
                rows.append(_run_one(item, record_dir, simulate))
            return rows
        for i in range(0, len(batch), BATCH_GROUP):
            group = batch[i : i + BATCH_GROUP]
            t0 = time.perf_counter()
            scns: list[Any] = []
            for item in group:
                try:
                    scns.append(scenario_from_dict(item["scenario"], f"run {item['run_id']}"))
                except Exception as e:  # noqa: BLE001 - its row says why; the others run
                    scns.append(e)
            ok = [j for j, s in enumerate(scns) if not isinstance(s, Exception)]
            results: list[Any] = list(scns)
            for j, res in zip(ok, simulate_many([scns[j] for j in ok], nthread=nthread)):
                results[j] = res
            wall = (time.perf_counter() - t0) / len(group)
            rows.extend(_row(item, res, record_dir, wall) for item, res in zip(group, results))
    except KeyboardInterrupt:
        raise BatchInterrupted(rows) from None
    return rows


#: the most runs :func:`run_batch` steps together (a dask task holds at most default_batch_size's 25)
BATCH_GROUP = 32


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C during a batch: ``rows`` holds the runs it finished (the interrupted one is not among them)."""

    def __init__(self, rows: list[dict]):
        super().__init__(rows)  # in args, so that it pickles back from a dask worker
        self.rows = rows


def _policy_simulate(item: dict):
    """``simulate(scenario)`` for a policy run: the policy through :func:`quadpend.envs.evaluate`."""

    def simulate(scn):
        from quadpend.envs import evaluate, load_policy

        return evaluate(load_policy(item["policy"]), scn, actions=item.get("actions", "scaled"))

    return simulate


def _run_one(item: dict, record_dir: str | None, simulate) -> dict:
    """One run as a results row (status ``error`` with the message if it cannot execute)."""
    t0 = time.perf_counter()
    try:
        res = simulate(scenario_from_dict(item["scenario"], f"run {item['run_id']}"))
    except (Exception, SystemExit) as e:  # noqa: BLE001 - one bad run must not abort the sweep (nor exit it)
        res = e if isinstance(e, Exception) else RuntimeError(f"it raised SystemExit({e.code!r})")
    return _row(item, res, record_dir, time.perf_counter() - t0)


def _row(item: dict, res, record_dir: str | None, wall_s: float) -> dict:
    """A run's results row from its Result (or the exception that stopped it: status ``error``)."""
    row = {
        "run_id": item["run_id"],
        **{
            f"axis:{k}": v if not isinstance(v, (dict, list)) else json.dumps(v, sort_keys=True)
            for k, v in item["axes"].items()
        },
    }
    try:
        if isinstance(res, Exception):
            raise res
        if res.status == "interrupted":  # Ctrl-C inside the run: not a result, and not saved as one
            raise KeyboardInterrupt
        m = {k: v for k, v in res.metrics.items() if k not in ("scenario", "source", "seed", "expect")}
        if record_dir:
            res.save(record_dir, item["run_id"], metrics_file=False)
        flat: dict = {}
        _flatten("", m, flat)
        row.update(flat)
    except Exception as e:  # noqa: BLE001 - one bad run must not abort the sweep
        row.update(status="error", message=f"{type(e).__name__}: {e}")
    row["run_wall_s"] = wall_s
    return row


#: the largest results table a sweep reads back to resume (Parquet or CSV), bytes
MAX_RESULTS_BYTES = 512 * 1024 * 1024
_RUN_ID = re.compile(r"[0-9a-f]{16}")


class Results:
    """The results table of a sweep: ``results.parquet`` (pyarrow) or ``results.csv`` in ``folder``
    (refused if it, or the table, is a link), read back to resume. Each finished batch is merged into
    the table under the folder's lock and the table replaced atomically: two sweeps writing one
    folder at once keep every finished row of both."""

    def __init__(self, folder: Path):
        from quadpend.core import fsio

        try:
            self.folder = fsio.out_folder(folder, what="results folder")
        except fsio.OutputError as e:
            raise SweepError(str(e)) from None
        try:
            import pyarrow  # noqa: F401

            self.path = self.folder / "results.parquet"
        except ImportError:
            self.path = self.folder / "results.csv"
        self.rows: list[dict] = self._read()

    def _read(self) -> list[dict]:
        """The rows of the table on disk (none if there is none); a table that cannot be read, or
        whose rows lack a run id, is a SweepError (before any run: nothing is lost)."""
        p = self.path
        if p.is_symlink():
            raise SweepError(
                f"the results table {p} is a symbolic link; move it away (quadpend does not read "
                "or write through links)"
            )
        if not p.exists():
            return []
        if not p.is_file():
            raise SweepError(f"the results table {p} is not a file; move it away to start afresh")
        size = p.stat().st_size
        if size > MAX_RESULTS_BYTES:
            raise SweepError(
                f"the results table {p} is {size / 2**20:.0f} MB; at most {MAX_RESULTS_BYTES // 2**20} MB "
                "(move it away, or split the sweep)"
            )
        try:
            if p.suffix == ".parquet":
                import pyarrow.parquet as pq

                rows = pq.read_table(p).to_pylist()
            else:
                rows = self._rows_of_csv(p)
        except Exception as e:  # noqa: BLE001 - a damaged table is bad input: say so in one line
            raise SweepError(
                f"cannot read the results table {p} ({type(e).__name__}: "
                f"{' '.join(str(e).split())[:200]}); move it away to start afresh"
            ) from None
        for i, r in enumerate(rows):
            rid = r.get("run_id")
            if not (isinstance(rid, str) and _RUN_ID.fullmatch(rid)):
                raise SweepError(
                    f"the results table {p}: row {i + 1} has {'no run_id' if rid is None else f'run_id {rid!r}'}"
                    " (16 hex digits, as quadpend writes); move the table away to start afresh"
                )
        return rows

    @staticmethod
    def _rows_of_csv(p: Path) -> list[dict]:
        import csv

        with p.open(newline="", encoding="utf-8") as f:
            return [{k: _parse(v) for k, v in r.items()} for r in csv.DictReader(f)]

    def done_ids(self, retry_errors: bool = False) -> set[str]:
        """Runs already in the table; with ``retry_errors``, not those with status ``error`` (a run
        that could not execute, e.g. on a worker missing a plugin, runs again)."""
        return {
            r["run_id"]
            for r in self.rows
            if r.get("status") != "interrupted" and not (retry_errors and r.get("status") == "error")
        }

    def add(self, rows: list[dict]) -> None:
        """Add finished rows (replacing an earlier row of the same run): under the folder's lock, the
        table on disk (which another process may have grown) is read, merged and replaced."""
        from quadpend.core import fsio

        with fsio.locked(self.folder):
            disk = self._read()
            new = {r["run_id"] for r in rows}
            known = {r["run_id"] for r in disk}
            mine = [r for r in self.rows if r["run_id"] not in known and r["run_id"] not in new]
            self.rows = [r for r in disk if r["run_id"] not in new] + mine + list(rows)
            self.write()

    def write(self) -> None:
        """Replace the table on disk with :attr:`rows` (atomically; take the lock around it: :meth:`add`)."""
        from quadpend.core import fsio

        cols = sorted({k for r in self.rows for k in r}, key=lambda k: (not k.startswith(("run_id", "axis:")), k))
        with fsio.replacing(self.path, self.path.suffix) as tmp:
            if self.path.suffix == ".parquet":
                import pyarrow as pa
                import pyarrow.parquet as pq

                columns = {}
                for c in cols:
                    vals = [r.get(c) for r in self.rows]
                    t = _type(vals)
                    if t == pa.string():  # mixed columns (e.g. 'dare' and 1.0) are stored as text
                        vals = [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in vals]
                    columns[c] = pa.array(vals, type=t)
                pq.write_table(pa.table(columns), tmp)
            else:
                import csv

                with tmp.open("w", newline="", encoding="utf-8") as f:
                    w = csv.DictWriter(f, fieldnames=cols)
                    w.writeheader()
                    for r in self.rows:
                        w.writerow({c: "" if r.get(c) is None else r.get(c) for c in cols})


def load_results(path: str | Path):
    """A sweep's or a robustness scorecard's results table as a pandas DataFrame: ``path`` is the
    table (``results.parquet`` or ``results.csv``) or the folder holding it (``OUT/<name>/``). One
    row per run: ``run_id``, ``axis:<path>`` columns with the run's axis values, then its metrics as
    dotted columns (``settling_time_s.x``, ``status``, ...). Needs pandas (``pip install pandas``)."""
    p = Path(path)
    if p.is_dir():
        found = [p / n for n in ("results.parquet", "results.csv") if (p / n).is_file()]
        if not found:
            raise FileNotFoundError(f"{p}: no results.parquet or results.csv (is it a sweep's folder?)")
        p = found[0]
    try:
        import pandas as pd
    except ImportError:
        raise ImportError("load_results needs pandas: pip install pandas") from None
    if p.suffix == ".parquet":
        return pd.read_parquet(p)
    return pd.DataFrame(Results._rows_of_csv(p))


def _type(vals):
    import pyarrow as pa

    kinds = {type(v) for v in vals if v is not None}
    if kinds <= {bool}:
        return pa.bool_()
    if kinds <= {int}:
        return pa.int64()
    if kinds <= {int, float}:
        return pa.float64()
    return pa.string()


def _parse(v: str):
    if v == "":
        return None
    for conv in (int, float):
        try:
            return conv(v)
        except ValueError:
            pass
    if v in ("True", "False"):
        return v == "True"
    return v


def default_batch_size(n_runs: int, n_workers: int) -> int:
    """Small runs are batched (the per-task overhead is ~2 ms): ~4 tasks per worker, at most 25 runs."""
    return max(1, min(25, math.ceil(n_runs / (4 * max(1, n_workers)))))


class SweepError(RuntimeError):
    """The sweep cannot run (e.g. an unreachable scheduler); the message names the cause."""


def execute(
    runs: list[Run],
    results: Results,
    batch_size: int | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    record_dir: str | None = None,
    progress=None,
    retry_errors: bool = False,
    batched: bool = True,
) -> int:
    """Run the runs not yet in ``results`` on dask (a local cluster unless ``scheduler`` is given;
    ``workers=0`` runs serially in this process). Rows are saved as each batch finishes, so an
    interruption loses nothing finished. Returns the number of runs executed.

    ``batched``: a batch's runs that share a model's sizes step their physics together
    (:func:`run_batch`), with the cores shared out: all of them serially, one thread per local
    worker, one on an existing cluster's workers."""
    import os

    done = results.done_ids(retry_errors)
    todo = [r for r in runs if r.run_id not in done]
    if record_dir:  # what an earlier, killed run of this sweep left half-written
        from quadpend.core import fsio

        with fsio.locked(Path(record_dir)):
            fsio.remove_stale_temporaries(Path(record_dir))
    if not todo:
        return 0
    items = [r.model_dump() for r in todo]
    if workers == 0 and not scheduler:
        bs = batch_size or default_batch_size(len(items), 1)
        for i in range(0, len(items), bs):
            try:
                rows = run_batch(items[i : i + bs], record_dir, default_threads(), batched)
            except BatchInterrupted as e:  # keep what the batch finished, then stop
                results.add(e.rows)
                raise KeyboardInterrupt from None
            results.add(rows)
            if progress:
                progress(len(rows))
        return len(items)

    import logging

    import dask
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        check_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout="5s")
        except (OSError, TimeoutError, ValueError, TypeError) as e:  # (TypeError: TLS without its settings)
            raise SweepError(
                f"cannot reach the dask scheduler at {scheduler}: {' '.join(str(e).split())[:200]}"
            ) from None
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    else:
        n_workers = workers or os.cpu_count() or 1
        # a worker that dies (a run called os._exit) fails its task at once, not after three more
        # workers died of it: the batch is then split, so that only the killing run is lost
        dask.config.set({"distributed.scheduler.allowed-failures": 0})
        cluster = LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            worker_dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
    bs = batch_size or default_batch_size(len(items), n_workers)
    batches = [items[i : i + bs] for i in range(0, len(items), bs)]
    finished = False
    futures: list[Future] | None  # released in the finally clause
    batch_of: dict[Any, list[dict]] = {}
    ac: Any = None
    try:
        threads = max(1, (os.cpu_count() or 1) // n_workers) if cluster is not None else 1
        futures = [client.submit(run_batch, b, record_dir, threads, batched, pure=False) for b in batches]
        batch_of.update(zip(futures, batches))
        ac = as_completed(futures)
        for fut in ac:
            try:
                rows = fut.result()
            except BatchInterrupted as e:  # a worker saw the Ctrl-C: keep what its batch finished
                results.add(e.rows)
                raise KeyboardInterrupt from None
            except Exception as e:  # noqa: BLE001 - a worker died (a run called os._exit, crashed the process)
                batch = batch_of.pop(fut)
                if len(batch) > 1:  # each run of the batch again on its own: only the one that kills fails
                    for item in batch:
                        f = client.submit(run_batch, [item], record_dir, threads, batched, pure=False)
                        batch_of[f] = [item]
                        ac.add(f)
                    continue
                why = f"its worker died running it ({type(e).__name__}: {' '.join(str(e).split())[:200]})"
                rows = [_row(batch[0], RuntimeError(why), None, 0.0)]
            results.add(rows)
            if progress:
                progress(len(rows))
        finished = True
    finally:
        futures = fut = ac = None  # release the futures while the client still runs (not from __del__ later)
        batch_of.clear()
        _shutdown(client, cluster, quiet_workers=finished)
    return len(items)


#: how long a dask scheduler has to answer a connection, s
SCHEDULER_TIMEOUT_S = 5.0


def check_scheduler(address: str, timeout_s: float = SCHEDULER_TIMEOUT_S) -> None:
    """:class:`SweepError` unless ``address`` is ``tcp://HOST:PORT`` (or ``tls://``) of something that
    answers as a dask scheduler within ``timeout_s``: a scheduler sends its handshake as soon as it
    accepts a connection (a listener that never answers would hang dask's client for good)."""
    import socket
    from urllib.parse import urlparse

    if not isinstance(address, str) or len(address) > 300:
        raise SweepError("--scheduler: an address such as tcp://HOST:8786 (at most 300 characters)")
    try:
        u = urlparse(address)
        host, port = u.hostname, u.port
    except ValueError as e:
        raise SweepError(f"--scheduler {address!r}: not an address such as tcp://HOST:8786 ({e})") from None
    if u.scheme not in ("tcp", "tls") or not host or not port or u.path not in ("", "/"):
        raise SweepError(f"--scheduler {address!r}: not an address such as tcp://HOST:8786")
    if u.scheme == "tls":
        import dask.config

        if not dask.config.get("distributed.comm.tls.ca-file", None):
            raise SweepError(
                f"--scheduler {address}: a TLS scheduler needs dask's TLS settings (distributed.comm.tls.ca-file "
                "and the client's certificate and key in your dask configuration)"
            )
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except (OSError, ValueError) as e:  # (ValueError: an IDNA label too long)
        raise SweepError(f"cannot reach the dask scheduler at {address}: {getattr(e, 'strerror', None) or e}") from None
    try:
        if u.scheme == "tcp" and not _dask_handshake(sock, timeout_s):
            raise SweepError(
                f"{address}: something accepts connections there but does not answer as a dask "
                f"scheduler within {timeout_s:g} s"
            )
    finally:
        sock.close()


def _dask_handshake(sock, timeout_s: float) -> bool:
    """Whether ``sock`` delivers a dask comm message within ``timeout_s``: an 8-byte little-endian size
    (at most 1 MiB: a handshake is ~60 bytes; garbage would make dask allocate what it claims), then
    that many bytes: a frame count and the frames' lengths that add up."""
    import time as _time

    deadline = _time.monotonic() + timeout_s

    def read(n: int) -> bytes:
        buf = b""
        while len(buf) < n and _time.monotonic() < deadline:
            sock.settimeout(max(0.01, deadline - _time.monotonic()))
            try:
                chunk = sock.recv(n - len(buf))
            except OSError:
                return buf
            if not chunk:
                return buf
            buf += chunk
        return buf

    head = read(8)
    if len(head) < 8:
        return False
    size = int.from_bytes(head, "little")
    if not 16 <= size <= 2**20:
        return False
    body = read(size)
    if len(body) < size:
        return False
    count = int.from_bytes(body[:8], "little")
    if not 1 <= count <= 64 or 8 + 8 * count > size:
        return False
    lengths = [int.from_bytes(body[8 + 8 * i : 16 + 8 * i], "little") for i in range(count)]
    return sum(lengths) == size - 8 - 8 * count


def _quiet_dask_logs() -> dict[str, int]:
    """Raise this process' ``distributed`` loggers to CRITICAL; returns their previous levels."""
    import logging

    names = ["distributed"] + [n for n in logging.root.manager.loggerDict if n.startswith("distributed.")]
    old = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL)
    return old


def _shutdown(client, cluster, quiet_workers: bool) -> None:
    """Close the client, then our local cluster (an existing cluster is left running).

    The shutdown is silenced: in ``distributed`` a worker heartbeat or a client message in flight
    when the scheduler closes is logged as an ERROR with a traceback ("Failed to communicate with
    scheduler during heartbeat", dask/distributed#8382) although every result has arrived. Once the
    sweep has finished, the local workers' loggers are raised to CRITICAL (``client.run``, on their
    event loop) and so are this process' (scheduler and client) for the close; errors *during* a
    sweep still print, and failed tasks reach the driver through their futures anyway.
    """
    import logging

    if cluster is not None and quiet_workers:
        try:
            client.run(_quiet_dask_logs)
        except Exception:  # noqa: BLE001 - best effort: a worker that is already gone needs no silencing
            pass
    old = _quiet_dask_logs()
    try:
        client.close()
        if cluster is not None:
            cluster.close()
    finally:
        for name, level in old.items():
            logging.getLogger(name).setLevel(level)


def summary(rows: list[dict], axes: list[str]) -> str:
    """A terminal table: per combination of the grid/zip axes, runs, success rate, medians."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(f"axis:{a}") for a in axes), []).append(r)
    head = [*axes, "runs", "ok %", "fell", "error", "median settle x [s]", "median peak pend [deg]"]
    lines = [head]

    def med(vals):
        v = [x for x in vals if isinstance(x, (int, float)) and x is not None]
        return f"{np.median(v):.3g}" if v else "-"

    def order(k):
        return tuple((0, float(x), "") if isinstance(x, (int, float)) else (1, 0.0, str(x)) for x in k)

    for key in sorted(groups, key=order):
        g = groups[key]
        st = [r.get("status") for r in g]
        lines.append(
            [
                *[str(k) for k in key],
                str(len(g)),
                f"{100 * st.count('ok') / len(g):.0f}",
                str(st.count("fell")),
                str(st.count("error")),
                med(r.get("settling_time_s.x") for r in g),
                med(r.get("peak_pendulum_angle_deg") for r in g),
            ]
        )
    widths = [max(len(str(row[i])) for row in lines) for i in range(len(head))]
    return "\n".join("  ".join(str(c).ljust(w) for c, w in zip(row, widths)) for row in lines)
