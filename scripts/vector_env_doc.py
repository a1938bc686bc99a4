"""Write docs/explanation/vector-env.md: the vector env and batched runs, with every number read from the JSON
that the benchmarks write under docs/data/ (none typed by hand).

    python benchmarks/bench_env.py --crazyflow PY --out docs/data/bench_env.json   # the measurements
    python benchmarks/bench_scorecard.py --out docs/data/bench_scorecard.json
    python benchmarks/bench_ppo.py --out docs/data/bench_ppo.json
    python scripts/vector_env_doc.py            # rewrites docs/explanation/vector-env.md
    python scripts/vector_env_doc.py --check    # exit 1 if the page is stale (a test runs this)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "explanation" / "vector-env.md"
DATA = REPO / "docs" / "data"


def _load(name: str) -> dict | None:
    p = DATA / name
    return json.loads(p.read_text()) if p.exists() else None


def _measured(doc: dict) -> str:
    load = doc["load_average_1min"]
    return (
        f"Measured {doc['date']} with `{doc['command'].strip()}` on {doc['machine'].split(', load')[0]} "
        f"(1-minute load average {load['start']:g} at the start, {load['end']:g} at the end: the machine is "
        "shared, so the ratios, measured in one run, are what carries over)."
    )


def _goal(r: dict) -> str:
    if r.get("goal") is None:
        return ""
    sign = "≥" if r["goal_is_min"] else "≤"
    return f"{sign} {r['goal']:g}x: {'met' if r['met'] else '**not met**'}"


def env_table(doc: dict) -> list[str]:
    lines = [
        "| block | case | µs per step | steps/s (all envs) | ratio | goal |",
        "|---|---|---|---|---|---|",
    ]
    for r in doc["rows"]:
        us = f"{r['us_per_step']:.0f}" if "us_per_step" in r else ""
        sps = f"{r['steps_per_s']:.0f}" if "steps_per_s" in r else ""
        ratio = f"{r['ratio']:.2f}x" if r.get("ratio") is not None else "baseline"
        lines.append(f"| {r['block']} | {r['case']} | {us} | {sps} | {ratio} | {_goal(r)} |")
    return lines


def _row(doc: dict, case_start: str) -> dict:
    return next(r for r in doc["rows"] if r["case"].startswith(case_start))


def bounds(doc: dict) -> list[str]:
    """What 2 cores allow at best, from the measured rows."""
    n = doc["envs"]
    sync = _row(doc, f"sync x{n}")
    bare = _row(doc, f"bare rollout x{n} @ 10 Hz")
    native = _row(doc, f"native x{n}")
    out = [
        f"- **{n} envs against SyncVectorEnv:** a vector step that cost nothing but its batched physics would "
        f"take {bare['us_per_step']:.0f} µs here, {sync['us_per_step'] / bare['us_per_step']:.2f}x faster than "
        f"the SyncVectorEnv's {sync['us_per_step']:.0f} µs: that is the ceiling on {doc['cpu_count']} cores with "
        f"{doc['nthread']} rollout threads (the SyncVectorEnv's step is mostly the same RK4 physics, in one "
        f"thread). The native env reaches {native['ratio']:.2f}x. The 3x goal needs more cores, or cheaper physics "
        "(see the GPU note below), not less Python.",
    ]
    cf = next((r for r in doc["rows"] if r["case"].startswith(f"native x{n} / crazyflow")), None)
    if cf is not None:
        c = _row(doc, f"crazyflow x{n}")
        out.append(
            f"- **crazyflow:** its batch of {n} worlds integrates a {doc['crazyflow']['dynamics']} model with "
            f"{doc['crazyflow']['integrator']} steps at {doc['crazyflow']['sim_hz']} Hz in JAX; quadpend steps "
            f"MuJoCo's full rigid-body model with RK4 (four force evaluations a step) at the same 2 ms. Native / "
            f"crazyflow = {cf['ratio']:.2f}x ({native['steps_per_s']:.0f} against {c['steps_per_s']:.0f} steps/s)."
        )
    for hz in (10, 50):
        r = _row(doc, f"native x{n} @ {hz} Hz")
        b = _row(doc, f"bare rollout x{n} @ {hz} Hz")
        per_env = (r["us_per_step"] - b["us_per_step"]) / n
        out.append(
            f"- **Overhead at {hz} Hz:** {r['ratio']:.2f}x the bare batched physics ({_goal(r)}); the rest is "
            f"{per_env:.0f} µs per env and step of Python: each env's own command, latency queue, band, "
            "sensors (noise), reference, reward and info, plus the probe step (one physics step per batched "
            f"run: {100 / (500 / hz):.0f} % of a period's physics at {hz} Hz). At 50 Hz a period is only 10 "
            "physics steps, so that per-env share weighs five times more than at 10 Hz."
        )
    return out


def scorecard_table(doc: dict) -> list[str]:
    lines = [
        "| mode | one run at a time [s] | batched [s] | speedup |",
        "|---|---|---|---|",
    ]
    for r in doc["rows"]:
        lines.append(f"| {r['mode']} | {r['before_s']:.1f} | {r['after_s']:.1f} | {r['speedup']:.2f}x |")
    return lines


def render() -> str:
    env, card, ppo = _load("bench_env.json"), _load("bench_scorecard.json"), _load("bench_ppo.json")
    L: list[str] = [
        "# The vector env and batched runs",
        "",
        "Generated by `python scripts/vector_env_doc.py` from the JSON the benchmarks write under `docs/data/` "
        "(a test checks that this page is current). Issue 30: batched episodes.",
        "",
        "## Using it",
        "",
        "```python",
        "import quadpend.envs as E",
        "",  # (the block as ruff format writes it: the page is in ruff's scope)
        'venv = E.make_vec("quadpend/Balance-v0", 8)  # or gymnasium.make_vec(id, 8, vectorization_mode="vector_entry_point")',
        "obs, infos = venv.reset(seed=0)  # env i is seeded 0 + i, as Gymnasium's vector envs",
        "obs, rewards, terminated, truncated, infos = venv.step(actions)  # actions (8, 4) in [-1, 1]",
        "```",
        "",
        "`make_vec(task, num_envs, **kwargs)` takes a registered id (its keyword arguments, updated by `kwargs`) "
        "or a scenario, with the keyword arguments of `QuadpendEnv` (`randomize`, `reward_weights`, `overrides`, "
        "`observe_reference`) and `nthread` (the rollout's worker threads; default: one per core this process "
        "may use). It returns a `gymnasium.vector.VectorEnv`:",
        "",
        "| signal | shape, type | what |",
        "|---|---|---|",
        "| observations | (num_envs, n_obs) float64 | each env's sensors, as `QuadpendEnv` (SI units) |",
        "| actions | (num_envs, 4) in [-1, 1] | rotor-thrust deviations scaled over each env's band |",
        "| rewards | (num_envs,) float64 | `QuadpendEnv`'s reward |",
        "| terminated, truncated | (num_envs,) bool | fell or diverged; the scenario's duration is over |",
        "| infos | dict of arrays, each with a mask `_key` | `x_true` (num_envs, 16), `x_ref` (num_envs, 16), "
        "`t_s`, `u_applied_N` (num_envs, 4), `valid`, `status`, `message`, `reference_extras` (a dict of "
        "arrays: the circle's radius, rate and phase) |",
        "",
        "**Autoreset: next-step**, Gymnasium's default (`AutoresetMode.NEXT_STEP`, what `SyncVectorEnv` and "
        "`AsyncVectorEnv` do unless told otherwise; `metadata['autoreset_mode']` says so). The step on which env "
        "i terminates or truncates returns its last observation; on the next `step` env i ignores its action "
        "and is reset (unseeded: its generator continues), returning the reset observation and info with reward "
        "0 and terminated = truncated = False. `reset(options={'reset_mask': mask})` resets the masked envs "
        "only: that is how `examples/train_sb3.py` gives stable-baselines3 the same-step resets it expects "
        "(the last observation in `info['terminal_observation']`), with the same draws.",
        "",
        "Rendering is per env: `venv.envs[i]` is each env's `QuadpendEnv` (render a single env for video).",
        "",
        "## How one step advances every env's physics",
        "",
        "A batch is N episodes, not a second runner. `Episode.begin(u)` checks and records an env's command and "
        "returns its control period as a generator: it runs the latency queue, band, rotor limits, disturbances "
        "and faults, yields each run of physics steps over which MuJoCo's inputs are constant, and after the last "
        "one does the period's checks (fall, bounds, accelerations). `Episode.apply` (the serial runner and a "
        "single env) steps those runs on the episode's own `MjData`; `quadpend.sim.batch.BatchPhysics` takes the "
        "next run of every env, and the runs of at least four steps of models of one size and one length go to "
        "one `mujoco.rollout` call with `nthread` worker threads (shorter ones, e.g. under turbulence that changes "
        "every step, are stepped as the serial runner steps them). Without disturbances or faults that change "
        "inside a period, that is one call per step for all envs.",
        "",
        "The rollout runs on worker `MjData` shared by the envs, so MuJoCo's warning counters are not each "
        "env's. A rollout that meets a warning repeats the state it reached for the rest of its steps, so each "
        "run is asked for one physics step more (the probe): a probe row that repeats the run's last state (the "
        "time did not advance) means a warning in one of the run's own steps, and that run is stepped again "
        "alone on the env's own data, where the serial runner's own code finds the step and keeps MuJoCo's "
        "message. After a clean run the env's `MjData` is put at the run's last state.",
        "",
        "Bit for bit the same as N single envs with the same seeds and actions, and as the serial runner "
        "(tests: `tests/test_vector_env.py`, `tests/test_batch.py`): 1, 3 and 8 envs; 10 and 50 Hz; latency, "
        "motor lag and another model size; a rotor fault (a private model) and gusts that change inside a "
        "period; a circle reference; terminations and truncations at different steps and the resets after "
        "them; falls, bounds, MuJoCo warnings on any step of a period (also the last, which only the probe "
        "shows: the planted bug of reading without it moves the run's end, and the test goes red), a bug or an "
        "interrupt inside one run of a batch. `scripts/fingerprint.py`'s 87 runs stay bit-identical serially.",
        "",
        "## Batched runs: sweeps and the robustness scorecard",
        "",
        "`quadpend.pipeline.simulate_many(scenarios)` is `simulate` of each scenario, the runs of one model size "
        "in lockstep (`quadpend.sim.batch.run_many`): per control instant every run observes and its controller "
        "steps, one by one, then all their periods' physics is stepped batched. A sweep's or scorecard's dask "
        "task (`sweep.run_batch`) runs its runs so; `execute` shares the cores out (all of them serially, one "
        "rollout thread per local worker, as the workers already fill the cores). Each results row is the one "
        "the run alone gives (tested, timings aside); a run's wall time is its group's, shared.",
        "",
        "## Measured",
        "",
    ]
    if env:
        L += ["### Vector env", "", _measured(env), ""]
        L += env_table(env)
        L += [
            "",
            "*single*: one `lqr_hover` LQR episode, per control period, against `quadpend.pipeline.run`. *vector*: "
            f"`quadpend/Balance-v0`, {env['envs']} envs, random actions uniform in [-1, 1] (the envs fall within "
            "a few steps: autoresets included), steps per second over all envs, ratios against Gymnasium's "
            "`SyncVectorEnv` of the same envs. *overhead*: envs at rest upright held at hover (no resets), a "
            "whole vector step against the one rollout call it makes, alone.",
            "",
            "### What is not reached, and why",
            "",
        ]
        L += bounds(env)
        L += [""]
    else:
        L += ["(not measured yet: run `benchmarks/bench_env.py --out docs/data/bench_env.json`)", ""]
    if card:
        L += ["### The robustness scorecard", "", _measured(card), ""]
        L += scorecard_table(card)
        L += [
            "",
            f"`{card['spec']} --quick`: 4 controllers × 21 levels × 3 seeds, 204 distinct 10 s runs. Results "
            f"tables equal batched and one run at a time: {card['tables_equal']}. The scorecard's time goes mostly "
            "to designing each run's controller (QP condensing, Riccati equations: once per run, though a cell's "
            "seeds share one design) and to the MPCs' solves; the physics that batching shares is a minor part, "
            "and under the default local cluster the cores are already busy with one run each.",
            "",
        ]
    if ppo:
        L += [
            "### PPO (stable-baselines3)",
            "",
            _measured(ppo),
            "",
            "| training on | steps/s |",
            "|---|---|",
            f"| one `QuadpendEnv` (before) | {ppo['single_steps_per_s']:.0f} |",
            f"| `make_vec`, {ppo['envs']} envs (after) | {ppo['vector_steps_per_s']:.0f} ({ppo['speedup']:.2f}x) |",
            "",
            f"{ppo['steps']} env steps per run, 2048 per update, torch {ppo['torch']} on "
            f"{ppo['torch_threads']} threads: the updates (10 epochs of minibatches of 256) share the time with "
            "the rollouts.",
            "",
        ]
    L += [
        "## A GPU path (design note; nothing built)",
        "",
        "- **What would change.** MJX (JAX) or MuJoCo Warp step thousands of worlds of one model in lockstep on "
        "a GPU; the batch here becomes one device array per field. What stays per env today -- the latency "
        "queue, band, disturbances and faults per physics step, sensors, reward, the fall and bound checks -- "
        "would have to become array code on the device, or the GPU waits for the CPU at every period. RK4 is "
        "available in MJX; MuJoCo's warning counters are not (a diverged world shows as non-finite state, so "
        "the runner's message would come from the state instead).",
        "- **Controllers.** The learned policy runs on the device with the physics. The shipped controllers stay "
        "on the CPU (their inputs cross the bus once a period: 16 states in, 4 thrusts out, per env), or, for "
        "many envs, become batched: the LQR is one (num_envs, 16) × (16, 4) product; the condensed MPC's QP "
        "could be solved for all envs at once by a batched box-QP solver in JAX (ADMM or projected gradient "
        "with a fixed iteration count, warm-started), which gives up the exact active-set answer of DAQP.",
        "- **What testing it would need.** A float64 device (MJX defaults to float32: the envelope's tolerances "
        "were measured at float64), trajectories against the CPU runner to a stated tolerance rather than bit "
        "for bit (the device's reduction order differs), the same seeds giving the same noise (JAX's counter "
        "RNG instead of numpy's streams, so a new seeding contract), and a CI machine with a GPU, which this "
        "project's machines do not always have: the GPU tests would be marked and skipped without one.",
        "",
    ]
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/explanation/vector-env.md is stale")
    a = ap.parse_args(argv)
    text = render()
    if a.check:
        current = DOC.read_text(encoding="utf-8") if DOC.exists() else ""
        if current != text:
            print(f"{DOC} is stale: run python scripts/vector_env_doc.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(text, encoding="utf-8")
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
