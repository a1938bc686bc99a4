"""The compute task: a target's own step time, in thread CPU time, as a ratio to the LQR's.

Each target steps one episode of the suite's first compute cell it takes (that cell's start state
and first seed) ``repeats`` times after one untimed warm-up, interleaved with the LQR (the suite's
``lqr`` design) on the same cell in the same process, so that load on a shared machine slows both alike; the ratio is what to compare across machines. Thread CPU time
(``time.thread_time_ns``) counts only the controller's own work on this thread: a controller that
computes in another process (``type: external``) or on other threads is under-counted, and the
scorecard says it is thread CPU time. These numbers are timings: they are kept apart from the
deterministic part of the scorecard.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from quadpend.apps.bench.plan import BenchPlan
from quadpend.apps.bench.targets import Target


class _Timed:
    """A controller whose ``step`` is timed (thread CPU, ns); everything else is the controller's."""

    def __init__(self, inner: Any, times: list[int]):
        self._inner, self._times = inner, times

    def reset(self) -> None:
        self._inner.reset()

    def step(self, meas, ref):
        t0 = time.thread_time_ns()
        try:
            return self._inner.step(meas, ref)
        finally:
            self._times.append(time.thread_time_ns() - t0)

    def __getattr__(self, name: str):
        return getattr(self._inner, name)


def _controller_episode(scenario: dict) -> list[int]:
    from quadpend.sim.runner import run
    from quadpend.sim.scenario import scenario_from_dict
    from quadpend.sim.setup import build

    setup = build(scenario_from_dict(scenario, "<compute>"), "<compute>")
    times: list[int] = []
    setup.controller = _Timed(setup.controller, times)
    run(setup)
    return times


def _policy_episode(scenario: dict, ref: str, actions: str) -> list[int]:
    from quadpend.envs import evaluate, load_policy

    fn = load_policy(ref)
    times: list[int] = []

    def timed(obs, info):
        t0 = time.thread_time_ns()
        try:
            return fn(obs, info)
        finally:
            times.append(time.thread_time_ns() - t0)

    evaluate(timed, scenario, actions=actions)
    return times


def _stats(ns: list[int]) -> dict[str, float]:
    a = np.asarray(ns, dtype=float) / 1e6
    return {
        "median_ms": float(np.median(a)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
        "steps": len(ns),
    }


def measure(plan: BenchPlan, repeats: int | None = None) -> dict[str, Any]:
    """``{"clock", "repeats", "targets": {label: stats}}``: per target the cell it was timed on
    (``task``, ``cell``), its stats, the LQR's on that cell (``lqr``) and ``ratio_median``,
    ``ratio_p99`` against it; ``{"supported": False}`` when the target takes none of the cells."""
    spec = plan.suite.suite.compute
    n = repeats or (spec.quick_repeats if plan.quick else spec.repeats)
    by_ref = {f"{c.task}.{c.label}": c for cs in plan.suite.cells.values() for c in cs}
    jobs: dict[str, list[tuple[str, Callable[[], list[int]]]]] = {}  # cell ref -> [(label, episode)]
    where: dict[str, str] = {}
    for t in plan.targets:
        ref = next((r for r in spec.cells if (t.label, r.split(".")[0]) not in plan.unsupported), None)
        if ref is None:
            continue
        cell = by_ref[ref]
        base = dict(cell.scenario, seed=cell.seeds[0])
        jobs.setdefault(ref, [("\0lqr", _episode_of(_LQR, base, cell.designs))]).append(
            (t.label, _episode_of(t, base, cell.designs))
        )
        where[t.label] = ref
    times: dict[tuple[str, str], list[int]] = {(ref, lab): [] for ref, js in jobs.items() for lab, _ in js}
    failed: dict[str, str] = {}  # label -> why its episode could not be timed

    def timed(ref: str, label: str, ep: Callable[[], list[int]], keep: bool) -> None:
        if label in failed:
            return
        try:
            got = ep()
        except (Exception, SystemExit) as e:  # noqa: BLE001 - a target that breaks is not timed; the rest are
            failed[label] = f"{type(e).__name__}: {' '.join(str(e).split())[:200]}"
            return
        if keep:
            times[(ref, label)] += got

    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # as the runs (one BLAS thread)
        for rep in range(n + 1):  # a warm-up episode first (first-call costs: imports, caches), not kept;
            for ref, js in jobs.items():  # interleaved: a burst of load slows the LQR and the targets alike
                for label, ep in js:
                    timed(ref, label, ep, keep=rep > 0)
    targets: dict[str, Any] = {}
    for t in plan.targets:
        ref_ = where.get(t.label)
        if ref_ is None:
            targets[t.label] = {"supported": False}
            continue
        if t.label in failed or "\0lqr" in failed or not times[(ref_, t.label)]:
            why = failed.get(t.label) or failed.get("\0lqr", "no controller step was timed")
            task, _, cell_label = ref_.partition(".")
            targets[t.label] = {"supported": True, "error": why, "task": task, "cell": cell_label}
            continue
        lqr = _stats(times[(ref_, "\0lqr")])
        s: dict[str, Any] = dict(_stats(times[(ref_, t.label)]))
        task, _, cell_label = ref_.partition(".")
        s |= {
            "task": task,
            "cell": cell_label,
            "lqr": lqr,
            "ratio_median": s["median_ms"] / lqr["median_ms"] if lqr["median_ms"] > 0 else None,
            "ratio_p99": s["p99_ms"] / lqr["p99_ms"] if lqr["p99_ms"] > 0 else None,
        }
        targets[t.label] = s
    return {"clock": "thread CPU time", "repeats": n, "targets": targets}


_LQR = Target("lqr", "lqr", "shipped")


def _episode_of(t: Target, base: dict, designs: dict) -> Callable[[], list[int]]:
    if t.kind == "policy":
        assert t.policy is not None
        ref, actions = t.policy, t.actions
        return lambda: _policy_episode(base, ref, actions)
    scenario = dict(base, controller=t.controller_for(designs))
    return lambda: _controller_episode(scenario)
