"""``quadpend bench compare BASE.json NEW.json``: what changed per task, and whether NEW is worse.

Two scorecards are comparable when their suite name and digest agree (the quadpend versions may
differ: that is what the comparison is for). Targets are matched by label (or, when each scorecard
holds one target, those two). Per (target, task):

- **success** -- on the identical (cell, seed) pairs, an exact McNemar test (a one-sided binomial
  test on the discordant pairs); on different seed sets, a one-sided Fisher exact test on the pooled
  counts;
- **each of the task's metrics** -- over the runs that succeeded in both, a one-sided Wilcoxon
  signed-rank test of the paired differences (identical seeds; differences within 1e-9 relative
  are ties, i.e. rounding), or a one-sided Mann-Whitney U test on different seeds; at least
  :data:`MIN_PAIRS` runs each, else not tested;
- a task that BASE supported and NEW does not is a regression outright.

The p-values of all tests are adjusted together (Holm), so the chance that a comparison of a
controller with itself on other seeds flags anything is at most ``alpha``. NEW is flagged (exit 1)
where an adjusted p-value is below ``alpha``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadpend.apps.bench.scorecard import SCHEMA

#: fewest paired (or per-side) values a metric is tested on
MIN_PAIRS = 5
#: relative size of a paired difference taken as a tie (floating-point rounding, not a change)
TIE_RTOL = 1e-9
#: the largest scorecard read, bytes
MAX_SCORECARD_BYTES = 64 * 1024 * 1024


class CompareError(ValueError):
    """Scorecards that cannot be compared (one line; the CLI exits 2)."""


@dataclass
class Test:
    target: str
    task: str
    what: str  # "success", a metric path, or "supported"
    base: str  # what BASE had, for the table
    new: str
    p: float  # one-sided: NEW worse
    adjusted: float = 1.0
    flagged: bool = False
    note: str = ""


def load_scorecard(path: str | Path) -> dict[str, Any]:
    from quadpend.core import fsio

    p = Path(path)
    try:
        raw = fsio.read_bytes_capped(p, MAX_SCORECARD_BYTES, "scorecard", follow_links=True)
        doc = json.loads(raw)
    except (OSError, ValueError, RecursionError, fsio.OutputError) as e:
        raise CompareError(f"{path}: not a readable scorecard ({' '.join(str(e).split())[:200]})") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        got = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise CompareError(f"{path}: schema {got!r}, expected {SCHEMA!r} (a quadpend bench scorecard.json)")
    for k in ("suite", "targets", "tasks", "results"):
        if k not in doc:
            raise CompareError(f"{path}: no {k!r} section")
    problem = _problem(doc)
    if problem:
        raise CompareError(f"{path}: not a valid scorecard: {problem}")
    return doc


def _int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _problem(doc: dict) -> str | None:
    """What makes ``doc`` unusable for a comparison (types, counts, per-run data), or None."""
    if not isinstance(doc["suite"], dict) or not all(isinstance(doc["suite"].get(k), str) for k in ("name", "digest")):
        return "suite: needs a name and a digest"
    if not isinstance(doc["targets"], list) or not all(
        isinstance(t, dict) and isinstance(t.get("label"), str) for t in doc["targets"]
    ):
        return "targets: a list of {label: ...}"
    if not isinstance(doc["tasks"], list):
        return "tasks: a list"
    for t in doc["tasks"]:
        if not isinstance(t, dict) or not isinstance(t.get("name"), str) or not isinstance(t.get("metrics", {}), dict):
            return "tasks: each with a name and metrics"
        if any(d not in ("lower", "higher") for d in t.get("metrics", {}).values()):
            return f"tasks.{t['name']}.metrics: each lower or higher"
    if not isinstance(doc["results"], list):
        return "results: a list"
    seen = set()
    for r in doc["results"]:
        if not isinstance(r, dict) or not isinstance(r.get("target"), str) or not isinstance(r.get("task"), str):
            return "results: each with a target and a task"
        key = (r["target"], r["task"])
        if key in seen:
            return f"results: {key[0]}/{key[1]} twice"
        seen.add(key)
        if not isinstance(r.get("supported"), bool):
            return f"results.{key[0]}/{key[1]}.supported: true or false"
        if not r["supported"]:
            continue
        n, k, miss = r.get("n"), r.get("successes"), r.get("missing", 0)
        if not (isinstance(n, int) and isinstance(k, int) and isinstance(miss, int)):
            return f"results.{key[0]}/{key[1]}: n, successes, missing must be counts"
        if not (_int(n) and _int(k) and _int(miss) and 0 <= k <= n and miss >= 0):
            return f"results.{key[0]}/{key[1]}: n, successes, missing must be counts with successes <= n"
        if not isinstance(r.get("cells"), list):
            return f"results.{key[0]}/{key[1]}.cells: a list"
        total = ok = 0
        for c in r["cells"]:
            runs = c.get("runs") if isinstance(c, dict) else None
            if not isinstance(runs, dict) or not isinstance(c.get("cell"), str):
                return f"results.{key[0]}/{key[1]}.cells: each with a cell and its runs"
            seeds, fails = runs.get("seed"), runs.get("failure")
            if not (isinstance(seeds, list) and isinstance(fails, list) and len(seeds) == len(fails)):
                return f"results.{key[0]}/{key[1]}.{c['cell']}.runs: seed and failure lists of one length"
            if not all(_int(x) for x in seeds) or len(set(seeds)) != len(seeds):
                return f"results.{key[0]}/{key[1]}.{c['cell']}.runs.seed: distinct whole numbers"
            if not all(f is None or isinstance(f, str) for f in fails):
                return f"results.{key[0]}/{key[1]}.{c['cell']}.runs.failure: null or a failure mode"
            for m, vals in runs.items():
                if m in ("seed", "failure"):
                    continue
                if not isinstance(vals, list) or len(vals) != len(seeds):
                    return f"results.{key[0]}/{key[1]}.{c['cell']}.runs.{m}: one value per run"
                if not all(v is None or (_finite(v)) for v in vals):
                    return f"results.{key[0]}/{key[1]}.{c['cell']}.runs.{m}: finite numbers or null"
            total += len(seeds)
            ok += sum(f is None for f in fails)
        if (total, ok) != (n, k):
            return f"results.{key[0]}/{key[1]}: {k}/{n} does not match its runs ({ok}/{total})"
    return None


def _runs(result: dict) -> dict[tuple[str, int], dict]:
    """(cell, seed) -> {"ok": bool, metric: value} of one (target, task) result."""
    out = {}
    for c in result.get("cells", []):
        runs = c["runs"]
        for i, seed in enumerate(runs["seed"]):
            out[(c["cell"], int(seed))] = {
                "ok": runs["failure"][i] is None,
                **{m: v[i] for m, v in runs.items() if m not in ("seed", "failure")},
            }
    return out


def _mcnemar_worse(base: dict, new: dict, keys: list) -> float:
    from scipy.stats import binomtest

    b = sum(base[k]["ok"] and not new[k]["ok"] for k in keys)  # lost
    c = sum(not base[k]["ok"] and new[k]["ok"] for k in keys)  # gained
    if b + c == 0:
        return 1.0
    return float(binomtest(b, b + c, 0.5, alternative="greater").pvalue)


def _fisher_worse(kb: int, nb: int, kn: int, nn: int) -> float:
    from scipy.stats import fisher_exact

    if nb == 0 or nn == 0:
        return 1.0
    return float(fisher_exact([[kn, nn - kn], [kb, nb - kb]], alternative="less").pvalue)


def _metric_worse(base: dict, new: dict, metric: str, direction: str, paired: bool) -> tuple[float, str, str, str]:
    """(p, base median, new median, note) of a one-sided test that NEW's metric is worse. Over the
    runs that succeeded; a missing value (a settling time that never came) counts as worse than any."""
    from scipy.stats import mannwhitneyu, wilcoxon

    sign = 1.0 if direction == "lower" else -1.0  # worse: sign * (new - base) > 0
    finite = [float(d[k][metric]) for d in (base, new) for k in d if d[k]["ok"] and _finite(d[k].get(metric))]
    big = 2.0 * max((abs(v) for v in finite), default=1.0) + 1.0
    worst = sign * big  # beyond every measured value, on the bad side

    def value(d, k) -> float:
        v = d[k].get(metric)
        return float(v) if _finite(v) else worst

    def med(vals: list[float]) -> str:
        m = float(np.median(vals))
        return "never" if abs(m) >= big else f"{m:.4g}"

    if paired:
        keys = [k for k in base if k in new and base[k]["ok"] and new[k]["ok"]]
        if len(keys) < MIN_PAIRS:
            return 1.0, "", "", f"{len(keys)} pairs: not tested"
        b = np.array([value(base, k) for k in keys])
        n = np.array([value(new, k) for k in keys])
        d = sign * (n - b)
        d[np.abs(d) <= TIE_RTOL * np.maximum(1.0, np.abs(b))] = 0.0
        if not np.any(d):
            return 1.0, med(list(b)), med(list(n)), f"{len(keys)} pairs, identical"
        p = float(wilcoxon(d, alternative="greater", zero_method="wilcox").pvalue)
        return p, med(list(b)), med(list(n)), f"{len(keys)} pairs"
    bv = [value(base, k) for k in base if base[k]["ok"]]
    nv = [value(new, k) for k in new if new[k]["ok"]]
    if len(bv) < MIN_PAIRS or len(nv) < MIN_PAIRS:
        return 1.0, "", "", f"{len(bv)} and {len(nv)} runs: not tested"
    alt = "greater" if direction == "lower" else "less"
    p = float(mannwhitneyu(nv, bv, alternative=alt).pvalue)
    return p, med(bv), med(nv), f"{len(bv)} vs {len(nv)} runs (unpaired)"


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def holm(pvalues: list[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (step-down, monotone, capped at 1)."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    adj = [1.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        adj[i] = running
    return adj


def pair_targets(base: dict, new: dict) -> list[tuple[str, str]]:
    bl = [t["label"] for t in base["targets"]]
    nl = [t["label"] for t in new["targets"]]
    common = [x for x in bl if x in nl]
    if common:
        return [(x, x) for x in common]
    if len(bl) == 1 and len(nl) == 1:
        return [(bl[0], nl[0])]
    raise CompareError(f"no target in both scorecards (base: {', '.join(bl)}; new: {', '.join(nl)})")


def compare(base: dict, new: dict, alpha: float = 0.05) -> list[Test]:
    """Every test of NEW against BASE, Holm-adjusted together, ``flagged`` where NEW is worse."""
    sb, sn = base["suite"], new["suite"]
    if (sb.get("name"), sb.get("digest")) != (sn.get("name"), sn.get("digest")):
        raise CompareError(
            f"not comparable: suite {sb.get('name')} {str(sb.get('digest'))[:19]} vs "
            f"{sn.get('name')} {str(sn.get('digest'))[:19]} (score both on one suite)"
        )
    if not 0.0 < alpha < 1.0:
        raise CompareError(f"--alpha {alpha}: a level between 0 and 1")
    rb = {(r["target"], r["task"]): r for r in base["results"]}
    rn = {(r["target"], r["task"]): r for r in new["results"]}
    metrics = {t["name"]: t.get("metrics", {}) for t in base["tasks"]}
    tests: list[Test] = []
    outright: list[Test] = []
    for lb, ln in pair_targets(base, new):
        label = lb if lb == ln else f"{lb} -> {ln}"
        for task in metrics:
            b, n = rb.get((lb, task)), rn.get((ln, task))
            if b is None or not b["supported"]:
                continue
            if b.get("missing"):
                raise CompareError(f"BASE is incomplete: {b['missing']} runs of {lb}/{task} have not run (re-run it)")
            if n is None:
                outright.append(Test(label, task, "present", "yes", "no", 0.0, 0.0, True, "NEW lacks the task"))
                continue
            if not n["supported"]:
                outright.append(Test(label, task, "supported", "yes", "no", 0.0, 0.0, True, n.get("reason", "")))
                continue
            if n.get("missing"):
                outright.append(
                    Test(label, task, "complete", "yes", "no", 0.0, 0.0, True, f"NEW misses {n['missing']} runs")
                )
                continue
            bruns, nruns = _runs(b), _runs(n)
            common = [k for k in bruns if k in nruns]
            paired = bool(common) and len(common) == len(bruns) == len(nruns)
            if paired:
                p, note = _mcnemar_worse(bruns, nruns, common), "paired (McNemar)"
            else:
                p, note = _fisher_worse(b["successes"], b["n"], n["successes"], n["n"]), "unpaired (Fisher)"
            tests.append(
                Test(label, task, "success", f"{b['successes']}/{b['n']}", f"{n['successes']}/{n['n']}", p, note=note)
            )
            for m, direction in metrics[task].items():
                p, mb, mn, note = _metric_worse(bruns, nruns, m, direction, paired)
                tests.append(Test(label, task, m, mb, mn, p, note=note))
    for t, a in zip(tests, holm([t.p for t in tests])):
        t.adjusted, t.flagged = a, a < alpha
    return outright + tests


def report(base: dict, new: dict, tests: list[Test], alpha: float) -> str:
    sb, sn = base["suite"], new["suite"]
    lines = [
        f"suite {sb['name']} (version {sb.get('version')}, {sb['digest'][:19]}...): base quadpend "
        f"{_version(base)}{' --quick' if sb.get('quick') else ''} seeds+{sb.get('seed_offset', 0)}, "
        f"new quadpend {_version(new)}{' --quick' if sn.get('quick') else ''} "
        f"seeds+{sn.get('seed_offset', 0)}; alpha {alpha:g}, Holm over {sum(t.what != 'supported' for t in tests)} tests",
        "",
    ]
    wt = max([6, *(len(t.target) for t in tests)])
    wk = max([4, *(len(t.task) for t in tests)])
    ww = max([4, *(len(t.what) for t in tests)])
    lines.append(f"{'target':<{wt}} {'task':<{wk}} {'what':<{ww}} {'base':>10} {'new':>10} {'p (Holm)':>10}  verdict")
    for t in tests:
        verdict = "WORSE" if t.flagged else "same"
        tested = not t.note.endswith("not tested")
        p = f"{t.adjusted:>10.3g}" if tested else f"{'–':>10}"
        lines.append(
            f"{t.target:<{wt}} {t.task:<{wk}} {t.what:<{ww}} {t.base[:10]:>10} {t.new[:10]:>10} "
            f"{p}  {verdict if tested else 'not tested'}{'  (' + t.note + ')' if t.note else ''}"
        )
    flagged = [t for t in tests if t.flagged]
    lines += [
        "",
        f"{len(flagged)} regression(s)"
        + (": " + "; ".join(f"{t.target}/{t.task} {t.what}" for t in flagged) if flagged else ""),
    ]
    return "\n".join(lines) + "\n"


def _version(doc: dict) -> str:
    q = doc.get("quadpend")
    return str(q.get("version", "?"))[:40] if isinstance(q, dict) else "?"


def main(base_path: str, new_path: str, alpha: float = 0.05) -> int:
    """Print the comparison; 1 when NEW is significantly worse on any task, else 0
    (:class:`CompareError`: not comparable, exit 2)."""
    base, new = load_scorecard(base_path), load_scorecard(new_path)
    try:
        tests = compare(base, new, alpha)
    except (KeyError, TypeError, IndexError, AttributeError) as e:
        raise CompareError(
            f"{base_path} or {new_path}: a malformed scorecard ({type(e).__name__}: {str(e)[:100]})"
        ) from None
    print(report(base, new, tests, alpha), end="")
    return 1 if any(t.flagged for t in tests) else 0
