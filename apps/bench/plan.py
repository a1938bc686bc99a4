"""Suite x targets -> the runs to execute (on the sweep engine) and which cell each one serves.

Every (target, task, cell, seed) is one resolved, schema-validated scenario with the target's
controller (or, for a policy, the scenario its policy drives). A cell is built once per target: a
build that refuses the target's controller (a state-feedback controller on partial sensors, an
adaptive MPC without a circle, a config the controller does not accept) makes the whole task **not
supported** for that target, with the reason, and nothing of that task runs for it. Anything else
that does not validate (a seed's jittered start outside the model, say) is the suite's error. Runs are keyed by the hash of what they run, as in a sweep, so
re-running skips what is finished and targets that resolve to one run share it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

from quadpend.apps.bench.suite import LoadedSuite
from quadpend.apps.bench.targets import Target, code_digest
from quadpend.apps.cells import jitter_draw, jittered_x0
from quadpend.apps.sweep import MAX_SWEEP_RUNS, Run, _hash
from quadpend.sim.scenario import ScenarioError, scenario_from_dict


@dataclass(frozen=True)
class CellKey:
    target: str
    task: str
    cell: str


@dataclass
class BenchPlan:
    """The runs of one bench and what each cell is made of."""

    suite: LoadedSuite
    targets: list[Target]
    quick: bool
    seed_offset: int
    runs: list[Run] = field(default_factory=list)
    members: dict[CellKey, list[tuple[int, str]]] = field(default_factory=dict)  # -> [(seed, run_id)]
    controllers: dict[CellKey, dict | None] = field(default_factory=dict)  # the controller each cell ran
    unsupported: dict[tuple[str, str], str] = field(default_factory=dict)  # (target, task) -> why

    @property
    def n_cell_runs(self) -> int:
        return sum(len(m) for m in self.members.values())


def make_plan(suite: LoadedSuite, targets: list[Target], quick: bool = False, seed_offset: int = 0) -> BenchPlan:
    """Resolve every target on every cell; a refused build marks the task not supported."""
    from quadpend.sim.setup import build

    n = len(targets) * suite.n_runs()
    if n > MAX_SWEEP_RUNS:
        raise suite.fail(
            ("tasks",), f"{len(targets)} targets x {suite.n_runs()} runs = {n} runs; at most {MAX_SWEEP_RUNS} per bench"
        )
    plan = BenchPlan(suite, targets, quick, seed_offset)
    seen: set[str] = set()
    _check_compute_cells(suite, build)
    for target in targets:
        code = code_digest(target)
        for task, cells in suite.cells.items():
            task_runs: list[Run] = []
            task_members: dict[CellKey, list[tuple[int, str]]] = {}
            why = None
            for cell in cells:
                key = CellKey(target.label, task, cell.label)
                ctrl = target.controller_for(cell.designs)
                d = copy.deepcopy(cell.scenario)
                if ctrl is not None:
                    d["controller"] = ctrl
                members = task_members.setdefault(key, [])
                plan.controllers[key] = ctrl
                for i, seed in enumerate(cell.seeds):
                    ds = copy.deepcopy(d)
                    ds["seed"] = seed
                    jittered_x0(ds, jitter_draw(cell.jitter, suite.suite.tasks[task].jitter_seed, seed))
                    try:
                        scn = scenario_from_dict(ds, f"{suite.source}: {task}.{cell.label}")
                        if i == 0:  # each cell is built once (the seed changes no size or design)
                            _check_supported(scn, target, build)
                    except ScenarioError as e:
                        if not e.field.startswith(("controller", "policy")):  # the suite's fault, not the target's
                            raise suite.fail(
                                ("tasks", task, "cells", cell.label),
                                f"seed {seed}: {e.field + ': ' if e.field else ''}{e.message}",
                            ) from None
                        why = f"cell {cell.label}: {e.field + ': ' if e.field else ''}{e.message}"
                        break
                    resolved = scn.model_dump(mode="json")
                    ident: dict[str, Any] = {"scenario": resolved, "code": code}
                    if target.kind == "policy":
                        ident |= {"policy": target.policy, "actions": target.actions}
                    rid = _hash(ident)
                    members.append((seed, rid))
                    task_runs.append(
                        Run(
                            run_id=rid,
                            axes={"target": target.label, "task": task, "cell": cell.label, "seed": seed},
                            scenario=resolved,
                            policy=target.policy,
                            actions=target.actions,
                        )
                    )
                if why:
                    break
            if why:
                plan.unsupported[(target.label, task)] = why
                continue
            plan.members.update(task_members)
            for r in task_runs:
                if r.run_id not in seen:
                    seen.add(r.run_id)
                    plan.runs.append(r)
    return plan


def _check_compute_cells(suite: LoadedSuite, build) -> None:
    """Every compute cell must take the LQR (the baseline the compute task is a ratio to): a suite
    error, found before anything runs."""
    by_ref = {f"{c.task}.{c.label}": c for cs in suite.cells.values() for c in cs}
    for i, ref in enumerate(suite.suite.compute.cells):
        c = by_ref[ref]
        d = dict(c.scenario, seed=c.seeds[0], controller=dict(c.designs.get("lqr") or {"type": "lqr"}))
        try:
            build(scenario_from_dict(d, suite.source), suite.source)
        except ScenarioError as e:
            raise suite.fail(
                ("compute", "cells", i), f"{ref}: the LQR baseline cannot run there ({e.field}: {e.message})"
            ) from None


def _check_supported(scn, target: Target, build) -> None:
    """Build the cell as its run will (a policy: the env it steps); ScenarioError when refused."""
    if target.kind == "policy":
        from quadpend.envs import QuadpendEnv

        try:
            QuadpendEnv(scn).close()
        except (ValueError, TypeError) as e:
            if isinstance(e, ScenarioError):
                raise
            raise ScenarioError("", "policy", str(e)) from None
        return
    build(scn, "")
