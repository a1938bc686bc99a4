"""Adaptive MPC cost per control step (issue 6): re-linearisation (cache misses) plus the solve, over
the 40 s Fig 14 ramp, median and p95; and the cost of one cache miss. Goal: <= 1 ms median.
The scenario as shipped (the paper's P = 20 I at 10 Hz), then the default DARE terminal cost at
10 and 50 Hz (a DARE per design).

    python benchmarks/bench_adaptive.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build, run
from quadpend.sim.scenario import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    path = scenarios_dir() / "paper/fig14_adaptive_circle.yaml"
    med, p95, miss, hit_rate = [], [], [], []
    for _ in range(a.repeats):
        setup = build(load_scenario(path), str(path))  # a fresh cache each time
        tr = run(setup)
        assert tr.status == "ok", tr.message
        step = tr.info["relin_ms"] + tr.info["solve_ms"]
        med.append(float(np.median(step)))
        p95.append(float(np.percentile(step, 95)))
        misses = tr.info["relin_ms"][tr.info["cache_hit"] == 0]
        miss.append(float(np.median(misses)))
        hit_rate.append(float(np.mean(tr.info["cache_hit"])))
    m = statistics.median(med)
    print(f"Fig 14 ramp (Omega 0.5 -> 1.2 rad/s, 400 steps), medians of {a.repeats} runs:")
    print(f"  per step, re-linearisation + solve: median {m:.3f} ms, p95 {statistics.median(p95):.1f} ms "
          f"(goal median <= 1 ms: {'ok' if m <= 1 else 'MISS'})")
    print(f"  cache hit rate {statistics.median(hit_rate):.0%}; one miss (nominal + linearise + ZOH + LQR + QP build): "
          f"{statistics.median(miss):.1f} ms")
    # with every design of the schedule built at start-up (controller.precompute: true)
    import time

    from quadpend.sim.scenario import scenario_from_dict

    d = load_scenario(path).model_dump(mode="json")
    d["controller"]["precompute"] = True
    scn = scenario_from_dict(d)
    t0 = time.perf_counter()
    setup = build(scn)
    t_build = time.perf_counter() - t0
    tr = run(setup)
    step = tr.info["relin_ms"] + tr.info["solve_ms"]
    print(f"  precompute: true -> {len(setup.controller.cache)} designs built in {t_build:.1f} s; per step median "
          f"{np.median(step):.3f} ms, p95 {np.percentile(step, 95):.3f} ms, max {step.max():.3f} ms")
    # the default terminal cost (the DARE of each design) at 10 and 50 Hz, one run each
    for dt in (0.1, 0.02):
        d = load_scenario(path).model_dump(mode="json")
        d["controller"]["terminal_cost"] = "dare"
        d["timing"]["ctrl_dt_s"] = dt
        setup = build(scenario_from_dict(d))
        tr = run(setup)
        step = tr.info["relin_ms"] + tr.info["solve_ms"]
        misses = tr.info["relin_ms"][tr.info["cache_hit"] == 0]
        late = tr.tc_s >= 10.0
        rms = float(np.sqrt(np.mean(tr.info["radial_error_m"][late] ** 2)))
        print(f"  terminal_cost: dare at {1 / dt:.0f} Hz ({len(step)} steps): {tr.status}, per step median "
              f"{np.median(step):.3f} ms, p95 {np.percentile(step, 95):.1f} ms; one miss {np.median(misses):.1f} ms; "
              f"radial RMS after 10 s {rms * 1e3:.1f} mm")


if __name__ == "__main__":
    main()
