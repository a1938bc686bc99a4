"""``quadpend bench TARGET... [--suite v1] [--quick] [--out DIR]``: score targets on a suite.

Runs what is not yet in ``OUT/<suite>/results.parquet`` on the sweep engine (a LocalCluster by
default, ``--workers 0`` serially, ``--scheduler`` an existing cluster; resumable: a re-run skips what
finished, and a target already scored on the same runs shares them), measures the compute task in
this process, and writes ``OUT/<suite>/scorecard.{json,md,html,png}`` (``scorecard_quick.*`` with
``--quick``, ``scorecard_offsetK.*`` with ``--seed-offset K``). Exit codes: 0 when the scorecard is written -- a run that ended with status ``error``
(the target raised, or returned no valid command) is a failure of its target, counted under
``error`` and said on stderr; 2 for a bad suite, target or output folder; 130 when interrupted
(the scorecard then covers what finished).
"""

from __future__ import annotations

import sys
import time
from typing import Any

from quadpend.apps.bench import compute, scorecard
from quadpend.apps.bench.plan import BenchPlan, make_plan
from quadpend.apps.bench.suite import load_suite, resolve_suite
from quadpend.apps.bench.targets import parse_targets
from quadpend.apps.sweep import Results, SweepError, execute


def plan_bench(
    targets: list[str], suite: str = "v1", quick: bool = False, seed_offset: int = 0, actions: str = "scaled"
) -> BenchPlan:
    """The plan of a bench (every run resolved, unsupported tasks found); raises ScenarioError or
    TargetError (one line) for a bad suite or target."""
    loaded = load_suite(resolve_suite(suite), quick=quick, seed_offset=seed_offset)
    return make_plan(loaded, parse_targets(targets, actions), quick, seed_offset)


def main(
    targets: list[str],
    suite: str = "v1",
    out: str = "runs/bench",
    quick: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_errors: bool = False,
    quiet: bool = False,
    seed_offset: int = 0,
    actions: str = "scaled",
    compute_repeats: int | None = None,
) -> int:
    t0 = time.perf_counter()
    plan = plan_bench(targets, suite, quick, seed_offset, actions)
    from quadpend.core import fsio

    try:
        folder = fsio.out_folder(out, plan.suite.name)
    except fsio.OutputError as e:
        raise SweepError(str(e)) from None
    results = Results(folder)
    done = results.done_ids(retry_errors)
    todo = sum(r.run_id not in done for r in plan.runs)
    where = scheduler or ("serial" if workers == 0 else f"local cluster, {workers or 'all'} workers")
    n_ns = len(plan.unsupported)
    print(
        f"bench {plan.suite.name}{' --quick' if quick else ''}: {len(plan.targets)} target(s) x "
        f"{len(plan.suite.suite.tasks)} tasks ({n_ns} not supported) = {plan.n_cell_runs} runs "
        f"({len(plan.runs)} distinct), {len(plan.runs) - todo} already done, {todo} to run ({where})",
        flush=True,
    )
    from tqdm import tqdm

    code = 0
    with tqdm(total=todo, desc=f"bench {plan.suite.name}", unit="run", disable=True if quiet else None) as bar:
        try:
            execute(plan.runs, results, None, scheduler, workers, progress=bar.update, retry_errors=retry_errors)
        except KeyboardInterrupt:
            code = 130
    doc = scorecard.build(plan, results.rows)
    timing: dict[str, Any] = {"wall_s": time.perf_counter() - t0}
    doc["timing"] = timing
    stem = "scorecard" + ("_quick" if quick else "") + (f"_offset{seed_offset}" if seed_offset else "")
    paths = scorecard.write(doc, folder, stem)  # first without the compute task: a target that takes
    if code == 0:  # this process down while it is timed (os._exit) leaves the scorecard of its runs
        timing["compute"] = compute.measure(plan, compute_repeats)
        timing["wall_s"] = time.perf_counter() - t0
        paths = scorecard.write(doc, folder, stem)
    for h in doc["headline"]:
        med, p99 = scorecard._compute_cells(doc, h["target"])
        print(
            f"  {h['target']}: {h['tasks_met']} of {h['tasks']} tasks met ({h['tasks_supported']} supported); "
            f"step time [ms] median {med}, p99 {p99}"
        )
    print(f"wrote {paths['json']}, {paths['md']}, {paths['html']} in {timing['wall_s']:.0f} s")
    ids = {r.run_id for r in plan.runs}
    errors = sum(1 for r in results.rows if r["run_id"] in ids and r.get("status") == "error")
    if errors:  # the target's failures (a worker without its package: --retry-errors once it has it)
        print(
            f"{errors} of {len(ids)} distinct runs have status error (counted as failures of their target; the "
            f"messages are in {results.path}; --retry-errors runs them again)",
            file=sys.stderr,
        )
    return code
