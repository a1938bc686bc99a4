"""``quadpend bench`` (issue 27): a versioned suite, any target scored end to end on the real plant
(a plug-in from a package outside the repository, a policy function, a scenario's controller), the
schema-versioned scorecard and its pages, determinism, ``bench compare`` with its exact and paired
tests (a degraded controller flagged, the same one not, another seed set flagged no more often than
the level), and bad suites and targets refused in one line with nothing written outside --out."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from helpers import REPO, cli, cli_in_process, write_yaml

SMALL = str(REPO / "tests" / "data" / "bench_small.yaml")

# A user's package: a registered controller built on the shipped LQR, degraded two ways
PLUGIN = '''
import numpy as np
from pydantic import Field

import quadpend
from quadpend.controllers import registry
from quadpend.controllers.config import ControllerConfig
from quadpend.core.interface import Command

PAPER_LQR = {"type": "lqr", "Q": 10.0, "R": 0.1}


class WeakConfig(ControllerConfig):
    gain: float = Field(0.3, description="factor on the LQR input")


@quadpend.register(config=WeakConfig)
class WeakLQR:
    """The paper's LQR with its input scaled by `gain` (0.3: below LQR's gain margin of 1/2)."""

    def __init__(self, cfg, ctx):
        self.inner = registry.build(registry.validate(PAPER_LQR), ctx)  # the shipped LQR, same design context
        self.gain = cfg.gain

    def reset(self):
        self.inner.reset()

    def step(self, meas, ref):
        c = self.inner.step(meas, ref)
        return Command(self.gain * c.u_N)


class LateConfig(ControllerConfig):
    pass


@quadpend.register("bench_short_lqr", config=LateConfig)
class ShortLQR:
    """The paper's LQR, registered under a short name (a worker knows it only by its module)."""

    def __init__(self, cfg, ctx):
        self.inner = registry.build(registry.validate(PAPER_LQR), ctx)

    def reset(self):
        self.inner.reset()

    def step(self, meas, ref):
        return self.inner.step(meas, ref)


@quadpend.register(config=LateConfig)
class LateLQR:
    """The paper's LQR answering one control period late (its previous command)."""

    def __init__(self, cfg, ctx):
        self.inner = registry.build(registry.validate(PAPER_LQR), ctx)

    def reset(self):
        self.inner.reset()
        self.last = np.zeros(4)

    def step(self, meas, ref):
        u, self.last = self.last, self.inner.step(meas, ref).u_N
        return Command(u)
'''

# A user's policies: the LQR as a policy function (through the env), and a hover-only one
POLICIES = """
import numpy as np
import quadpend.envs

lqr = quadpend.envs.controller_policy({"type": "lqr", "Q": 10.0, "R": 0.1}, "paper/fig5_mpc_inside_xf")


def hover(obs, info):
    return np.zeros(4)


def crash_on_partial(obs, info):
    # kills its process where only 10 channels are measured (a worker dies); hovers elsewhere
    if len(obs) == 10:
        import os

        os._exit(3)
    return np.zeros(4)


def exits(obs, info):
    raise SystemExit(3)


class _Bad:
    def __array__(self, *a, **k):
        raise RuntimeError("no array here")


def bad_array(obs, info):
    return _Bad()
"""


@pytest.fixture(autouse=True)
def _registry_as_before():
    """The plug-ins these tests import register themselves in this process: forget them afterwards
    (registry entries and modules), so that another test's list of controllers is the shipped one."""
    import sys

    from quadpend.controllers import registry

    before = dict(registry.REGISTRY)
    yield
    registry.REGISTRY.clear()
    registry.REGISTRY.update(before)
    for name in [m for m in sys.modules if m.split(".")[0] in ("benchlab", "benchlab2", "late_lqr")]:
        del sys.modules[name]


@pytest.fixture(scope="module")
def userpkg(tmp_path_factory):
    root = tmp_path_factory.mktemp("site")
    (root / "benchlab").mkdir()
    (root / "benchlab" / "__init__.py").write_text("")
    (root / "benchlab" / "ctrl.py").write_text(PLUGIN)
    (root / "benchlab" / "policies.py").write_text(POLICIES)
    return root


@pytest.fixture
def on_path(userpkg, monkeypatch):
    monkeypatch.syspath_prepend(str(userpkg))
    monkeypatch.setenv("PYTHONPATH", str(userpkg))
    return userpkg


def bench(capsys, out: Path, *targets: str, suite: str = SMALL, extra: tuple = ()) -> tuple[int, dict, str]:
    p = cli_in_process(
        capsys, "bench", *targets, "--suite", suite, "--out", str(out), "--workers", "0", "--quiet", *extra
    )
    name = "scorecard_quick.json" if "--quick" in extra else "scorecard.json"
    if "--seed-offset" in extra:
        name = name.replace(".json", f"_offset{extra[list(extra).index('--seed-offset') + 1]}.json")
    f = out / Path(suite).stem / name
    if not f.exists():
        f = next(out.glob(f"*/{name}"), f)
    doc = json.loads(f.read_text()) if f.exists() else {}
    return p.returncode, doc, p.stdout + p.stderr


def result(doc: dict, target: str, task: str) -> dict:
    return next(r for r in doc["results"] if r["target"] == target and r["task"] == task)


# ---- the suite ------------------------------------------------------------------------------------
def test_the_shipped_suite_loads_with_every_task_the_issue_names():
    from quadpend.apps.bench.suite import load_suite, resolve_suite

    s = load_suite(resolve_suite("v1"))
    assert set(s.suite.tasks) == {
        "regulation", "outside_xf", "output_feedback", "combined_command", "large_tilt", "circles", "robustness",
    }  # fmt: skip
    assert s.digest.startswith("sha256:") and len(s.digest) == 71
    assert load_suite(resolve_suite("v1")).digest == s.digest  # canonical: the same file, the same digest
    reg = {c.label: c for c in s.cells["regulation"]}
    assert reg["physical"].scenario["model"]["preset"] == "physical"
    assert reg["paper_start"].jitter == {} and reg["paper_band"].jitter  # the paper's start, then around it
    rig = {c.label: c for c in s.cells["circles"]}["rig"].scenario
    assert rig["timing"]["ctrl_dt_s"] == 0.02 and rig["timing"]["latency_steps"] == 1
    assert rig["references"]["circle"]["radius_m"] == 0.1
    assert rig["model"]["overrides"]["motor_tau_s"] == 0.015
    # the quick suite is the first seeds of each cell, and the offset moves all of them
    q = load_suite(resolve_suite("v1"), quick=True, seed_offset=100)
    assert all(
        c.seeds == [100 + i for i in range(len(c.seeds))] and len(c.seeds) <= 2 for cs in q.cells.values() for c in cs
    )


def test_the_digest_covers_the_scenarios_a_task_names(tmp_path):
    """Editing a scenario the suite uses (not the suite file) changes the digest; so does a cell."""
    from quadpend.apps.bench.suite import load_suite

    scn = (REPO / "scenarios" / "paper" / "fig5_mpc_inside_xf.yaml").read_text()
    (tmp_path / "base.yaml").write_text(scn)
    text = Path(SMALL).read_text().replace("base: paper/fig5_mpc_inside_xf", "base: base.yaml")
    (tmp_path / "s.yaml").write_text(text)
    d0 = load_suite(tmp_path / "s.yaml").digest
    (tmp_path / "base.yaml").write_text(scn.replace("x0: {r: 0.01, x: 0.2}", "x0: {r: 0.01, x: 0.21}"))
    d1 = load_suite(tmp_path / "s.yaml").digest
    (tmp_path / "s.yaml").write_text(text.replace("final_abs_error.x: {max: 0.05}", "final_abs_error.x: {max: 0.06}"))
    d2 = load_suite(tmp_path / "s.yaml").digest
    assert len({d0, d1, d2}) == 3


# ---- scoring ---------------------------------------------------------------------------------------
def test_a_plugin_from_outside_the_repository_is_scored_end_to_end(on_path, tmp_path, capsys):
    """A registered class of a temporary package, beside the shipped LQR and a scenario file's
    controller: the scorecard files are written, the plug-in falls (gain 0.3), the LQR does not, and
    the state-feedback targets are *not supported* on partial sensors (not a failure)."""
    scn = write_yaml(tmp_path, {"name": "mine", "controller": {"type": "lqr", "Q": 10.0, "R": 0.1}}, "mine.yaml")
    code, doc, out = bench(capsys, tmp_path / "o", "lqr", "benchlab.ctrl:WeakLQR", f"file={scn}")
    assert code == 0, out
    for ext in ("json", "md", "html", "png"):
        assert (tmp_path / "o" / "small" / f"scorecard.{ext}").stat().st_size > 100
    assert doc["schema"] == "quadpend.bench.scorecard/1" and doc["suite"]["name"] == "small"
    kinds = {t["label"]: t["kind"] for t in doc["targets"]}
    assert kinds == {"lqr": "shipped", "benchlab.ctrl:WeakLQR": "controller", "file": "scenario"}
    lqr, weak = result(doc, "lqr", "regulation"), result(doc, "benchlab.ctrl:WeakLQR", "regulation")
    assert lqr["n"] == 12 and lqr["successes"] == 12 and lqr["met"]
    assert weak["successes"] == 0 and not weak["met"] and weak["failures"]["fell"] + weak["failures"]["diverged"] == 12
    # a scenario's controller with the suite's LQR design runs the very same runs (shared by hash)
    assert result(doc, "file", "regulation")["cells"][0]["runs"] == lqr["cells"][0]["runs"]
    ns = result(doc, "lqr", "partial_sensors")
    assert ns["supported"] is False and "state-feedback controller needs every state measured" in ns["reason"]
    head = {h["target"]: h for h in doc["headline"]}
    assert head["lqr"] == {"target": "lqr", "tasks_met": 2, "tasks_supported": 2, "tasks": 3}
    assert head["benchlab.ctrl:WeakLQR"]["tasks_met"] < head["lqr"]["tasks_met"]
    # the compute task: the LQR against itself is about 1x; the plug-in (LQR + a wrapper) costs more
    comp = doc["timing"]["compute"]["targets"]
    assert comp["lqr"]["task"] == "regulation" and comp["lqr"]["steps"] == 80
    assert 0.2 < comp["lqr"]["ratio_median"] < 5.0
    md = (tmp_path / "o" / "small" / "scorecard.md").read_text()
    assert "| lqr | all | not supported |" in md and "100 % [" in md


def test_a_policy_function_is_scored_through_the_env(on_path, tmp_path, capsys):
    """``module:function``: the LQR as a policy (through quadpend.envs.evaluate) scores exactly as
    the LQR controller; a hover-only policy falls."""
    code, doc, out = bench(capsys, tmp_path, "lqr", "benchlab.policies:lqr", "benchlab.policies:hover",
                           extra=("--actions", "newtons"))  # fmt: skip
    assert code == 0, out
    assert {t["label"]: t["kind"] for t in doc["targets"]}["benchlab.policies:lqr"] == "policy"
    pol, lqr = result(doc, "benchlab.policies:lqr", "regulation"), result(doc, "lqr", "regulation")
    assert pol["cells"][0]["runs"] == lqr["cells"][0]["runs"]  # seed by seed, metric by metric
    hover = result(doc, "benchlab.policies:hover", "regulation")
    assert hover["successes"] == 0 and hover["failures"]["fell"] == 12
    # a policy takes partial sensors (it sees what is measured); the LQR policy indexes a state it is
    # not given there and raises: a failure of the target ("error"), the scorecard still written
    assert result(doc, "benchlab.policies:hover", "partial_sensors")["supported"] is True
    assert result(doc, "benchlab.policies:lqr", "partial_sensors")["failures"]["error"] == 2
    assert "2 of 46 distinct runs have status error" in out


def test_the_same_suite_target_and_seeds_give_the_same_scorecard(tmp_path, capsys):
    """Serially and on a real local dask cluster, into fresh folders: identical but for the timing."""
    from quadpend.apps.bench.scorecard import deterministic_part

    code, a, _ = bench(capsys, tmp_path / "a", "lqr", "mpc")
    p = cli_in_process(
        capsys, "bench", "lqr", "mpc", "--suite", SMALL, "--out", str(tmp_path / "b"), "--workers", "2", "--quiet"
    )
    assert code == 0 and p.returncode == 0, p.stderr
    b = json.loads((tmp_path / "b" / "small" / "scorecard.json").read_text())
    assert deterministic_part(a) == deterministic_part(b)
    assert a["timing"] != b["timing"]  # (timings are kept apart, and they differ)
    # resumable: a second bench into the same folder runs nothing again
    p = cli_in_process(
        capsys, "bench", "lqr", "--suite", SMALL, "--out", str(tmp_path / "a"), "--workers", "0", "--quiet"
    )
    assert p.returncode == 0 and "14 already done, 0 to run" in p.stdout


def test_the_html_page_is_self_contained_and_escapes_the_suite(tmp_path, capsys):
    text = Path(SMALL).read_text().replace("description: paper band", 'description: "<script>alert(1)</script>"')
    suite = write_yaml(tmp_path, text, "hostile.yaml")
    code, doc, _ = bench(capsys, tmp_path / "o", "lqr", suite=str(suite), extra=("--quick",))
    page = (tmp_path / "o" / "small" / "scorecard_quick.html").read_text()
    assert doc["tasks"][0]["cells"][0]["description"] == "<script>alert(1)</script>"  # kept as data
    assert code == 0 and "<script>" not in page and "&lt;script&gt;" in page
    assert "data:image/png;base64," in page
    assert not re.search(r"""(src|href)=['"](?!data:)""", page)  # nothing fetched from elsewhere


# ---- compare ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cards(tmp_path_factory, userpkg):
    """Scorecards on the small suite: the LQR on seeds 0.., again, on three other seed sets, and the
    two degraded plug-ins (run in subprocesses: the plug-in package is on their PYTHONPATH)."""
    import os
    import subprocess
    import sys

    root = tmp_path_factory.mktemp("cards")
    env = dict(os.environ, PYTHONPATH=str(userpkg), PYTHONWARNINGS="ignore")

    def score(name: str, target: str, *extra: str) -> Path:
        out = root / name
        p = subprocess.run(
            [sys.executable, "-m", "quadpend", "bench", target, "--suite", SMALL, "--out", str(out),
             "--workers", "0", "--quiet", *extra],
            capture_output=True, text=True, env=env, cwd=REPO, timeout=600,
        )  # fmt: skip
        assert p.returncode == 0, p.stderr
        offset = extra[extra.index("--seed-offset") + 1] if "--seed-offset" in extra else None
        return out / "small" / (f"scorecard_offset{offset}.json" if offset else "scorecard.json")

    return {
        "base": score("base", "lqr"),
        "again": score("again", "lqr"),
        "weak": score("weak", "lqr=benchlab.ctrl:WeakLQR"),
        "late": score("late", "lqr=benchlab.ctrl:LateLQR"),
        **{f"seeds{k}": score(f"seeds{k}", "lqr", "--seed-offset", str(1000 * k)) for k in (1, 2, 3)},
    }


@pytest.mark.xdist_group("bench_cards")  # (one worker builds the scorecards once)
def test_compare_flags_a_degraded_controller(cards, capsys):
    for bad in ("weak", "late"):
        p = cli_in_process(capsys, "bench", "compare", str(cards["base"]), str(cards[bad]))
        assert p.returncode == 1, p.stdout
        assert re.search(r"lqr +regulation +success .* WORSE", p.stdout), p.stdout
        assert "regression(s): lqr/regulation success" in p.stdout


@pytest.mark.xdist_group("bench_cards")  # (one worker builds the scorecards once)
def test_compare_does_not_flag_the_same_controller(cards, capsys):
    p = cli_in_process(capsys, "bench", "compare", str(cards["base"]), str(cards["again"]))
    assert p.returncode == 0 and "0 regression(s)" in p.stdout and "identical" in p.stdout, p.stdout
    # and a scorecard against itself, either way round
    p = cli_in_process(capsys, "bench", "compare", str(cards["weak"]), str(cards["weak"]))
    assert p.returncode == 0, p.stdout


@pytest.mark.xdist_group("bench_cards")  # (one worker builds the scorecards once)
def test_compare_on_other_seed_sets_is_not_flagged(cards, capsys):
    """The LQR against itself on three disjoint seed sets (unpaired tests): not flagged."""
    for k in (1, 2, 3):
        p = cli_in_process(capsys, "bench", "compare", str(cards["base"]), str(cards[f"seeds{k}"]))
        assert p.returncode == 0, p.stdout
        assert "unpaired" in p.stdout


def test_the_success_tests_hold_their_level_exactly():
    """Under the null (one success probability on both sides), the chance that the exact tests
    reject at level alpha is at most alpha: summed over every outcome, for the paired McNemar test
    (discordant pairs) and the unpaired Fisher test, at several n and p."""
    from scipy.stats import binom

    from quadpend.apps.bench.compare import _fisher_worse, _mcnemar_worse

    alpha = 0.05
    for n in (5, 12, 30):
        for p in (0.1, 0.5, 0.8, 0.97):
            pk = binom.pmf(np.arange(n + 1), n, p)
            size = sum(pk[a] * pk[b] for a in range(n + 1) for b in range(n + 1) if _fisher_worse(a, n, b, n) < alpha)
            assert size <= alpha + 1e-12, (n, p, size)
        for d in range(1, 25):  # McNemar: given d discordant pairs, each is a loss with probability 1/2
            size = 0.0
            for b in range(d + 1):  # b losses (base ok, new not), d - b gains (base not, new ok)
                base = {i: {"ok": i < b} for i in range(d)}
                new = {i: {"ok": i >= b} for i in range(d)}
                if _mcnemar_worse(base, new, list(range(d))) < alpha:
                    size += binom.pmf(b, d, 0.5)
            assert size <= alpha + 1e-12, (d, size)
        # and it does reject what is clearly worse: 8 of 8 discordant pairs lost
        assert (
            _mcnemar_worse({i: {"ok": True} for i in range(8)}, {i: {"ok": False} for i in range(8)}, list(range(8)))
            < 0.01
        )
        assert _fisher_worse(12, 12, 0, 12) < 1e-5 and _fisher_worse(0, 12, 12, 12) == 1.0


def test_compare_flags_no_more_often_than_its_level_on_null_scorecards():
    """Monte Carlo over 400 pairs of scorecards drawn from one distribution (success and metric
    values i.i.d.): the family-wise rate of flagged comparisons stays within alpha (plus 3 sigma)."""
    from quadpend.apps.bench.compare import compare

    rng = np.random.default_rng(7)
    alpha, trials, flagged = 0.05, 400, 0

    def card(seeds):
        cells = []
        for cell in ("a", "b"):
            ok = rng.random(len(seeds)) < 0.8
            runs = {
                "seed": list(seeds),
                "failure": [None if o else "fell" for o in ok],
                "m1": list(rng.gamma(2.0, 1.0, len(seeds))),
                "m2": list(rng.normal(5.0, 1.0, len(seeds))),
            }
            cells.append({"cell": cell, "runs": runs, "successes": int(ok.sum()), "n": len(seeds)})
        k, n = sum(c["successes"] for c in cells), sum(c["n"] for c in cells)
        return {
            "suite": {"name": "s", "digest": "d", "version": 1},
            "targets": [{"label": "t"}],
            "tasks": [{"name": "task", "metrics": {"m1": "lower", "m2": "higher"}}],
            "results": [{"target": "t", "task": "task", "supported": True, "successes": k, "n": n, "cells": cells}],
        }

    for i in range(trials):
        seeds_a = range(20)
        seeds_b = range(20) if i % 2 else range(100, 120)  # paired and unpaired alike
        flagged += any(t.flagged for t in compare(card(seeds_a), card(seeds_b), alpha))
    rate = flagged / trials
    assert rate <= alpha + 3 * math.sqrt(alpha * (1 - alpha) / trials), rate


def test_holm_adjustment():
    from quadpend.apps.bench.compare import holm

    assert holm([0.01, 0.04, 0.03, 0.2]) == pytest.approx([0.04, 0.09, 0.09, 0.2])
    assert holm([]) == [] and holm([0.9, 0.9]) == [1.0, 1.0]


# ---- bad input -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("edit", "where"),
    [
        (("seeds: 12", "seeds: 12\n    sedes: 3"), r"bench_bad\.yaml:\d+: tasks\.regulation\.sedes: Extra inputs"),
        (("seeds: 12", "seeds: twelve"), r"bench_bad\.yaml:\d+: tasks\.regulation\.seeds"),
        (("base: paper/fig5_mpc_inside_xf", "base: /etc/passwd"), r"tasks\.regulation\.base"),
        (("base: paper/fig5_mpc_inside_xf", "base: ../../../../etc/hosts"), r"tasks\.regulation\.base"),
        (("final_abs_error.x: {max: 0.05}", "no_such_metric: {max: 0.05}"), r"unknown metric 'no_such_metric'"),
        (("cells: [regulation.paper]", "cells: [regulation.nope]"), r"compute\.cells"),
        (("name: small", "name: ../escape"), r"name"),
        (("seeds: 12", "seeds: 1000"), r"expands to \d+ runs per target; at most 20000"),
        (("lqr: {type: lqr, Q: 10.0, R: 0.1}", "lqr: {Q: 10.0}"), r"designs\.lqr|give its type"),
        (
            ("timing.duration_s: 8.0", "timing.nope_s: 8.0"),
            r"bench_bad\.yaml:\d+: tasks\.regulation\.set: timing\.nope_s: Extra inputs",
        ),
    ],
)
def test_a_bad_suite_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, edit, where):
    text = Path(SMALL).read_text()
    assert edit[0] in text
    if edit[1] == "seeds: 1000":  # 30 cells x 1000 seeds: a size refused before anything is resolved
        more = "".join(f"      c{i}: {{}}\n" for i in range(29))
        text = text.replace(
            "      paper: {description: paper band}\n", "      paper: {description: paper band}\n" + more
        )
    suite = write_yaml(tmp_path, text.replace(edit[0], edit[1], 1), "bench_bad.yaml")
    out = tmp_path / "out"
    p = cli_in_process(capsys, "bench", "lqr", "--suite", str(suite), "--out", str(out), "--workers", "0")
    assert p.returncode == 2, p.stdout + p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and re.search(where, p.stderr), p.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ("lqrr", r"not a registered controller.*did you mean 'lqr'"),
        ("os:system", r"standard-library modules are not"),
        ("benchlab.nope:thing", r"cannot import 'benchlab.nope'"),
        ("a=b=c", r"not a registered controller"),
        ("bad label!=lqr", r"target label"),
        ("x" * 300, r"longer than"),
        ("quadpend.apps.cells:RUN_STATUSES", r"neither a registered controller nor a policy"),
    ],
)
def test_a_bad_target_is_one_line_exit_2(on_path, tmp_path, capsys, target, message):
    p = cli_in_process(capsys, "bench", target, "--suite", SMALL, "--out", str(tmp_path / "o"), "--workers", "0")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert re.search(message, p.stderr), p.stderr
    assert not (tmp_path / "o").exists()


def test_repeated_labels_and_too_many_targets_are_refused(tmp_path, capsys):
    for args in (["lqr", "lqr"], ["lqr"] * 40):
        p = cli_in_process(capsys, "bench", *args, "--suite", SMALL, "--out", str(tmp_path / "o"))
        assert p.returncode == 2 and ("repeats" in p.stderr or "at most 32" in p.stderr), p.stderr


def test_out_through_a_link_is_refused(tmp_path, capsys):
    (tmp_path / "real").mkdir()
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "small").symlink_to(tmp_path / "real")
    p = cli_in_process(capsys, "bench", "lqr", "--suite", SMALL, "--out", str(tmp_path / "o"), "--workers", "0")
    assert p.returncode == 2 and "link" in p.stderr, p.stderr
    assert not list((tmp_path / "real").iterdir())


@pytest.mark.xdist_group("bench_cards")  # (one worker builds the scorecards once)
@pytest.mark.parametrize(
    "content",
    [b"not json", b'{"schema": "something/else"}', b"[" * 100000, b'{"schema": "quadpend.bench.scorecard/1"}'],
)
def test_compare_refuses_what_is_not_a_scorecard(tmp_path, capsys, content, cards):
    bad = tmp_path / "bad.json"
    bad.write_bytes(content)
    for a, b in ((bad, cards["base"]), (cards["base"], bad)):
        p = cli_in_process(capsys, "bench", "compare", str(a), str(b))
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr


@pytest.mark.xdist_group("bench_cards")  # (one worker builds the scorecards once)
def test_compare_refuses_scorecards_of_different_suites(tmp_path, capsys, cards):
    doc = json.loads(cards["base"].read_text())
    doc["suite"]["digest"] = "sha256:" + "0" * 64
    other = tmp_path / "other.json"
    other.write_text(json.dumps(doc))
    p = cli_in_process(capsys, "bench", "compare", str(cards["base"]), str(other))
    assert p.returncode == 2 and "not comparable" in p.stderr


def test_the_cli_runs_in_a_subprocess_without_a_traceback(tmp_path):
    p = cli("bench", "lqr", "--suite", SMALL, "--out", str(tmp_path), "--workers", "0", "--quick", "--quiet")
    assert p.returncode == 0 and "2 of 3 tasks met" in p.stdout, p.stderr
    p = cli("bench", "compare", str(tmp_path / "small" / "scorecard_quick.json"), str(tmp_path / "nope.json"))
    assert p.returncode == 2 and "Traceback" not in p.stderr


def test_the_report_writes_the_leaderboard_the_docs_show(tmp_path):
    """``quadpend report``'s bench section (here --quick, two targets): the scorecard pages and the
    table docgen renders, one row per target, one column per task."""
    from quadpend.apps.docgen import table
    from quadpend.apps.report import leaderboard_targets, write_leaderboard

    assert leaderboard_targets()[:5] == ["lqr", "saturated_lqr", "mpc", "output_mpc", "adaptive_mpc"]
    t = write_leaderboard(tmp_path, ["lqr", "adaptive_mpc"], quick=True)
    for ext in ("md", "html", "png", "json"):
        assert (tmp_path / f"leaderboard.{ext}").stat().st_size > 100
    assert t["columns"][:2] == ["target", "tasks met"] and t["columns"][-1] == "step time (× LQR)"
    rows = {r[0]: r for r in t["rows"]}
    assert rows["adaptive_mpc"][1] == "1 of 7"  # the circles only
    assert rows["adaptive_mpc"][t["columns"].index("regulation [%]")] == "–"
    assert rows["lqr"][t["columns"].index("output_feedback [%]")] == "–"
    assert table(t).count("\n") >= 3


def test_a_suite_whose_jittered_start_is_invalid_is_the_suites_error_not_unsupported(tmp_path, capsys):
    """A jitter that pushes the pendulum offset past its length is refused naming the cell (exit 2),
    not reported as every target's "not supported"."""
    text = Path(SMALL).read_text().replace("x0_jitter: {r: 0.01,", "x0_jitter: {r: 9.0,")
    suite = write_yaml(tmp_path, text, "jitter.yaml")
    p = cli_in_process(capsys, "bench", "lqr", "--suite", str(suite), "--out", str(tmp_path / "o"), "--workers", "0")
    assert p.returncode == 2 and "tasks.regulation.cells.paper: seed" in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()


def test_the_largest_seed_offset_still_gives_valid_seeds(tmp_path, capsys):
    from quadpend.apps.bench.suite import MAX_SEED_OFFSET

    code, doc, out = bench(capsys, tmp_path, "lqr", extra=("--quick", "--seed-offset", str(MAX_SEED_OFFSET)))
    assert code == 0, out
    assert doc["tasks"][0]["cells"][0]["seeds"][0] == MAX_SEED_OFFSET and result(doc, "lqr", "regulation")["n"] == 3
    p = cli_in_process(capsys, "bench", "lqr", "--suite", SMALL, "--seed-offset", str(MAX_SEED_OFFSET + 1))
    assert p.returncode == 2 and "--seed-offset" in p.stderr


# ---- found by the independent audit --------------------------------------------------------------
def test_a_short_named_plugin_runs_on_a_local_cluster(on_path, tmp_path, capsys):
    """A class registered under a short name, given as module:Class: the workers import it from the
    reference (they never saw the short name)."""
    p = cli_in_process(
        capsys, "bench", "benchlab.ctrl:ShortLQR", "--suite", SMALL, "--out", str(tmp_path), "--workers", "1",
        "--quick", "--quiet",
    )  # fmt: skip
    doc = json.loads((tmp_path / "small" / "scorecard_quick.json").read_text())
    assert p.returncode == 0, p.stderr
    reg = result(doc, "benchlab.ctrl:ShortLQR", "regulation")
    assert reg["successes"] == reg["n"] == 3 and reg["failures"]["error"] == 0


def test_a_target_that_kills_its_worker_costs_only_its_own_runs(on_path, tmp_path, capsys):
    """A policy that calls os._exit on one task: its runs there are errors (the worker died), the
    other target's and its other tasks' runs are kept, and the scorecard is written."""
    p = cli_in_process(
        capsys, "bench", "lqr", "benchlab.policies:crash_on_partial", "--suite", SMALL, "--out", str(tmp_path),
        "--workers", "1", "--quiet", "--actions", "newtons",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    doc = json.loads((tmp_path / "small" / "scorecard.json").read_text())
    assert result(doc, "lqr", "regulation")["successes"] == 12
    crash = result(doc, "benchlab.policies:crash_on_partial", "partial_sensors")
    assert crash["failures"]["error"] == 2
    assert result(doc, "benchlab.policies:crash_on_partial", "regulation")["failures"]["fell"] == 12


@pytest.mark.parametrize("policy", ["exits", "bad_array"])
def test_a_policy_that_exits_or_returns_no_array_is_an_error_not_a_crash(on_path, tmp_path, capsys, policy):
    code, doc, out = bench(capsys, tmp_path, "lqr", f"benchlab.policies:{policy}", extra=("--quick",))
    assert code == 0, out
    r = result(doc, f"benchlab.policies:{policy}", "regulation")
    assert r["failures"]["error"] == r["n"] == 3
    comp = doc["timing"]["compute"]["targets"]  # (timed up to its failing call, as any policy)
    assert comp["lqr"]["ratio_median"] > 0 and f"benchlab.policies:{policy}" in comp


def test_serial_and_cluster_agree_to_the_last_digit_on_the_fast_circle(tmp_path, capsys):
    """The 50 Hz rig circle with the MPC (its condensed QP is where a multi-threaded BLAS once
    changed the last digits): one BLAS thread per run in both modes."""
    from quadpend.apps.bench.scorecard import deterministic_part

    docs = []
    for w in ("0", "1"):
        p = cli_in_process(capsys, "bench", "mpc", "--suite", SMALL, "--out", str(tmp_path / w), "--workers", w,
                           "--quiet", "--quick")  # fmt: skip
        assert p.returncode == 0, p.stderr
        docs.append(json.loads((tmp_path / w / "small" / "scorecard_quick.json").read_text()))
    assert deterministic_part(docs[0]) == deterministic_part(docs[1])
    assert result(docs[0], "mpc", "circle")["cells"][0]["runs"]["rms_tracking_error_m"][0] is not None


@pytest.mark.xdist_group("bench_cards")  # (one worker builds the scorecards once)
def test_compare_flags_an_incomplete_or_shorter_new_scorecard(cards, tmp_path, capsys):
    doc = json.loads(cards["base"].read_text())
    reg = result(doc, "lqr", "regulation")
    short = json.loads(json.dumps(doc))
    short["results"] = [r for r in short["results"] if r["task"] != "regulation"]
    incomplete = json.loads(json.dumps(doc))
    r = result(incomplete, "lqr", "regulation")
    cell = r["cells"][0]
    for k in cell["runs"]:
        cell["runs"][k] = cell["runs"][k][:4]
    r["missing"], r["n"], r["successes"] = reg["n"] - 4, 4, 4
    for name, d in (("short", short), ("incomplete", incomplete)):
        f = tmp_path / f"{name}.json"
        f.write_text(json.dumps(d))
        p = cli_in_process(capsys, "bench", "compare", str(cards["base"]), str(f))
        assert p.returncode == 1 and "lqr/regulation" in p.stdout, p.stdout
        p = cli_in_process(capsys, "bench", "compare", str(f), str(cards["base"]))  # as BASE
        assert p.returncode == (2 if name == "incomplete" else 0), p.stdout + p.stderr


@pytest.mark.xdist_group("bench_cards")  # (one worker builds the scorecards once)
def test_compare_flags_runs_that_succeed_but_lose_a_metric(cards, tmp_path, capsys):
    """A metric with no value where BASE had one (a settling time that never came) is the worst value."""
    doc = json.loads(cards["base"].read_text())
    r = result(doc, "lqr", "regulation")
    r["cells"][0]["runs"]["rms_tracking_error_m"] = [None] * r["n"]
    f = tmp_path / "never.json"
    f.write_text(json.dumps(doc))
    p = cli_in_process(capsys, "bench", "compare", str(cards["base"]), str(f))
    assert p.returncode == 1 and re.search(r"rms_tracking_error_m .* never .* WORSE", p.stdout), p.stdout


def test_a_median_counts_a_missing_value_as_the_worst_and_never_overflows():
    from quadpend.apps.cells import median, median_worst

    assert median_worst([1.0, 2.0, None], "lower") == 2.0 and median_worst([1.0, None, None], "lower") is None
    assert median_worst([1.0, 2.0, None], "higher") == 1.0
    assert median([1e308, 1e308]) is None and median([1.0, 3.0]) == 2.0


@pytest.mark.parametrize(
    ("edit", "where"),
    [
        (("lqr: {type: lqr, Q: 10.0, R: 0.1}", "lqr: {type: lqr, Q: 10.0, R: 0.1, nope: 1}"), r"designs\.lqr: .*nope"),
        (("lqr: {type: lqr, Q: 10.0, R: 0.1}", "lqr: {type: 'os:system'}"), r"designs\.lqr"),
        (("lqr: {type: lqr, Q: 10.0, R: 0.1}", "lqr: {type: mpc}"), r"designs\.lqr: the design of 'lqr' has type"),
        (("cells: [regulation.paper]", "cells: [partial_sensors.lab]"), r"compute\.cells.*LQR baseline"),
        (("name: small", "name: ''"), r"name"),
        (("  partial_sensors:", "  partial.sensors:"), r"label 'partial\.sensors'"),
        (("final_abs_error.x: {max: 0.05}", "final_abs_error.x: {min: 1.0, max: 0.05}"), r"min 1 is above max"),
    ],
)
def test_suite_errors_the_audit_found_are_one_line_exit_2(tmp_path, capsys, edit, where):
    text = Path(SMALL).read_text()
    assert edit[0] in text
    suite = write_yaml(tmp_path, text.replace(edit[0], edit[1], 1), "bench_bad.yaml")
    p = cli_in_process(capsys, "bench", "lqr", "--suite", str(suite), "--out", str(tmp_path / "o"), "--workers", "0")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stdout + p.stderr
    assert re.search(where, p.stderr) and "bench_bad.yaml" in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()


def test_a_scenario_target_without_a_controller_is_refused(tmp_path, capsys):
    scn = write_yaml(tmp_path, {"name": "bare", "timing": {"duration_s": 2.0}}, "bare.yaml")
    p = cli_in_process(capsys, "bench", str(scn), "--suite", SMALL, "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "no controller: section" in p.stderr


def test_an_edited_plugin_runs_again(userpkg, tmp_path, monkeypatch, capsys):
    """Results are keyed by the plug-in's source too: after an edit the bench runs it again, and
    without one it resumes."""
    import shutil
    import sys

    pkg = tmp_path / "site"
    shutil.copytree(userpkg, pkg)
    (pkg / "benchlab").rename(pkg / "benchlab2")
    src = pkg / "benchlab2" / "ctrl.py"
    src.write_text(src.read_text().replace('"bench_short_lqr"', '"bench_short_lqr2"'))  # (one name, one class)
    monkeypatch.syspath_prepend(str(pkg))
    args = ["bench", "benchlab2.ctrl:WeakLQR", "--suite", SMALL, "--out", str(tmp_path / "o"), "--workers", "0",
            "--quick", "--quiet"]  # fmt: skip
    assert cli_in_process(capsys, *args).returncode == 0
    assert "5 already done, 0 to run" in cli_in_process(capsys, *args).stdout
    src.write_text(src.read_text().replace("Field(0.3,", "Field(0.31,"))
    for m in [m for m in sys.modules if m.startswith("benchlab2")]:
        del sys.modules[m]
    out = cli_in_process(capsys, *args).stdout
    assert "0 already done, 5 to run" in out, out


def test_the_markdown_tables_keep_their_columns(tmp_path, capsys):
    code, _, _ = bench(capsys, tmp_path, "lqr", extra=("--quick",))
    assert code == 0
    md = (tmp_path / "small" / "scorecard_quick.md").read_text()
    for block in md.split("\n\n"):
        rows = [l for l in block.splitlines() if l.startswith("|")]
        if rows:
            counts = {len(re.split(r"(?<!\\)\|", l)) for l in rows}
            assert len(counts) == 1, block
