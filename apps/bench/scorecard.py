"""The scorecard: a schema-versioned JSON document, and its Markdown and self-contained HTML pages.

``scorecard.json`` (schema :data:`SCHEMA`) is what ``bench compare`` and the leaderboard read:

- ``suite``: name, version, digest, ``quick`` and ``seed_offset`` -- two scorecards are comparable
  when name and digest agree; ``quadpend``: the version that produced it;
- ``targets``: label, what was asked, its kind (and controller or policy);
- ``tasks``: the suite's tasks (success criterion, metrics and which way is better, pass rate, cells
  and their seeds);
- ``results``: per (target, task): ``supported`` (else ``reason``), the pooled success count and rate
  with its 95 % Wilson interval, ``met``, the failure modes, and per cell the same plus the medians
  of the task's metrics over the successful runs and every run (seed, failure mode, metric values);
- ``headline``: per target, tasks met / supported / in the suite;
- ``timing``: the compute task and wall time -- the only part that differs between two runs of one
  suite, target and seeds.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

from quadpend.apps.bench.plan import BenchPlan, CellKey
from quadpend.apps.bench.targets import quadpend_version
from quadpend.apps.cells import FAILURE_MODES, failure_mode, median_worst, rate_heatmap_png, wilson_interval

SCHEMA = "quadpend.bench.scorecard/1"


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def _pooled(n: int, k: int) -> dict[str, Any]:
    lo, hi = wilson_interval(k, n)
    return {"n": n, "successes": k, "success_rate": k / n if n else None, "ci95": [lo, hi] if n else None}


def build(plan: BenchPlan, rows: list[dict]) -> dict[str, Any]:
    """The scorecard document of ``plan`` from the results ``rows`` (the sweep engine's table).
    A run not in ``rows`` yet is counted under ``missing`` (not in ``n``)."""
    by_id = {r["run_id"]: r for r in rows}
    suite = plan.suite
    tasks_doc = []
    for tname, task in suite.suite.tasks.items():
        tasks_doc.append(
            {
                "name": tname,
                "description": " ".join(task.description.split()),
                "success": {k: v if isinstance(v, (str, bool)) else v.model_dump() for k, v in task.success.items()},
                "metrics": dict(task.metrics),
                "pass_rate": task.pass_rate,
                "cells": [
                    {
                        "label": c.label,
                        "description": " ".join(task.cells[c.label].description.split()),
                        "seeds": c.seeds,
                    }
                    for c in suite.cells[tname]
                ],
            }
        )
    results, headline = [], []
    for t in plan.targets:
        met = supported = 0
        for tname, task in suite.suite.tasks.items():
            rec: dict[str, Any] = {"target": t.label, "task": tname}
            why = plan.unsupported.get((t.label, tname))
            if why is not None:
                results.append(rec | {"supported": False, "reason": why})
                continue
            supported += 1
            cells, n_all, k_all, missing = [], 0, 0, 0
            modes_all = dict.fromkeys(FAILURE_MODES, 0)
            for c in suite.cells[tname]:
                key = CellKey(t.label, tname, c.label)
                runs: dict[str, list] = {"seed": [], "failure": [], **{m: [] for m in task.metrics}}
                modes = dict.fromkeys(FAILURE_MODES, 0)
                ok_rows = []
                for seed, rid in plan.members[key]:
                    row = by_id.get(rid)
                    if row is None:
                        missing += 1
                        continue
                    mode = failure_mode(row, task.success)
                    runs["seed"].append(seed)
                    runs["failure"].append(mode)
                    for m in task.metrics:
                        runs[m].append(_num(row.get(m)))
                    if mode is None:
                        ok_rows.append(row)
                    else:
                        modes[mode if mode in modes else "error"] += 1
                n, k = len(runs["seed"]), len(ok_rows)
                n_all, k_all = n_all + n, k_all + k
                for m, v in modes.items():
                    modes_all[m] += v
                cells.append(
                    {
                        "cell": c.label,
                        "controller": plan.controllers.get(key),
                        **_pooled(n, k),
                        "failures": modes,
                        "medians": {m: median_worst((r.get(m) for r in ok_rows), d) for m, d in task.metrics.items()},
                        "undefined": {m: sum(_num(r.get(m)) is None for r in ok_rows) for m in task.metrics},
                        "runs": runs,
                    }
                )
            pooled = _pooled(n_all, k_all)
            is_met = bool(n_all and not missing and pooled["success_rate"] >= task.pass_rate - 1e-12)
            met += is_met
            results.append(
                rec
                | {
                    "supported": True,
                    **pooled,
                    "met": is_met,
                    "missing": missing,
                    "failures": modes_all,
                    "cells": cells,
                }
            )
        headline.append(
            {"target": t.label, "tasks_met": met, "tasks_supported": supported, "tasks": len(suite.suite.tasks)}
        )
    return {
        "schema": SCHEMA,
        "suite": {
            "name": suite.name,
            "version": suite.suite.version,
            "digest": suite.digest,
            "quick": plan.quick,
            "seed_offset": plan.seed_offset,
        },
        "quadpend": {"version": quadpend_version()},
        "targets": [t.describe() for t in plan.targets],
        "tasks": tasks_doc,
        "results": results,
        "headline": headline,
    }


def deterministic_part(doc: dict[str, Any]) -> dict[str, Any]:
    """The scorecard without its ``timing`` (what one suite, target and seeds always reproduce)."""
    return {k: v for k, v in doc.items() if k != "timing"}


# ---- rendering -----------------------------------------------------------------------------------
def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.0f}"


def _rate(r: dict) -> str:
    if not r.get("n"):
        return "–"
    lo, hi = r["ci95"]
    return f"{_pct(r['success_rate'])} % [{_pct(lo)}–{_pct(hi)}]"


def _g(v: float | None) -> str:
    return "–" if v is None else f"{v:.4g}"


def _failures(f: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in f.items() if v) or "–"


def _criteria(success: dict) -> str:
    parts = []
    for k, v in success.items():
        if isinstance(v, (str, bool)):
            parts.append(f"{k} = {v}")
        else:
            b = [
                f"≥ {v['min']:g}" if v.get("min") is not None else "",
                f"≤ {v['max']:g}" if v.get("max") is not None else "",
            ]
            parts.append(f"{k} {' and '.join(x for x in b if x)}")
    return ", ".join(parts)


def _compute_cells(doc: dict, label: str) -> tuple[str, str]:
    c = doc.get("timing", {}).get("compute", {}).get("targets", {}).get(label)
    if not c or c.get("supported") is False:
        return "–", "–"
    if c.get("error"):
        return "not timed", "not timed"
    return (
        f"{c['median_ms']:.3f} ({c['ratio_median']:.2g}×)"
        if c.get("ratio_median") is not None
        else f"{c['median_ms']:.3f}",
        f"{c['p99_ms']:.3f} ({c['ratio_p99']:.2g}×)" if c.get("ratio_p99") is not None else f"{c['p99_ms']:.3f}",
    )


def _md_escape(s: str) -> str:
    """Text from a suite or a target as Markdown table text: no column breaks, no raw HTML."""
    return str(s).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace("|", "\\|").replace("\n", " ")


def _md_row(cells: list) -> str:
    return "| " + " | ".join(_md_escape(c) for c in cells) + " |"


def _median_text(c: dict, m: str) -> str:
    """A cell's median of metric ``m`` (``never`` when the undefined runs make it the worst), with the
    count of runs that had no value (a settling time that never came) where there are any."""
    v, und = c["medians"][m], c.get("undefined", {}).get(m, 0)
    text = "never" if v is None and und else _g(v)
    return f"{text} ({und} without)" if und else text


def markdown(doc: dict[str, Any]) -> str:
    s = doc["suite"]
    seeds = "" if not s["seed_offset"] else f", seeds offset by {s['seed_offset']}"
    lines = [
        f"# Bench scorecard: suite {s['name']} (version {s['version']}{', --quick' if s['quick'] else ''}{seeds})",
        "",
        f"Suite digest `{s['digest']}`, quadpend {doc['quadpend']['version']}. Scorecards of one suite name and "
        "digest are comparable (`quadpend bench compare BASE.json NEW.json`). Success rates carry their 95 % "
        "Wilson score interval; medians are over the successful runs.",
        "",
        "## Headline",
        "",
        "| target | tasks met | supported | step time median [ms] (× LQR) | step time p99 [ms] (× LQR) |",
        "|---|---|---|---|---|",
    ]
    for h in doc["headline"]:
        med, p99 = _compute_cells(doc, h["target"])
        lines.append(
            f"| {_md_escape(h['target'])} | {h['tasks_met']} of {h['tasks']} | {h['tasks_supported']} | {med} | {p99} |"
        )
    comp = doc.get("timing", {}).get("compute")
    if comp:
        timed = sorted({f"{c['task']}.{c['cell']}" for c in comp["targets"].values() if c.get("task")})
        lines += [
            "",
            f"Step time: {comp['clock']} of the controller's `step` over {comp['repeats']} episode(s) of "
            f"{', '.join(timed) or 'no cell'} (the suite's first compute cell the target takes), interleaved "
            "with the LQR's on the same cell in the same process.",
        ]
    res = {(r["target"], r["task"]): r for r in doc["results"]}
    for task in doc["tasks"]:
        lines += ["", f"## {task['name']}", ""]
        if task["description"]:
            lines += [_md_escape(task["description"]), ""]
        metrics = list(task["metrics"])
        n_runs = sum(len(c["seeds"]) for c in task["cells"])
        lines += [
            f"Success: {_md_escape(_criteria(task['success']))}; met at ≥ {100 * task['pass_rate']:.0f} % of "
            f"{n_runs} runs in {len(task['cells'])} cell(s) ("
            + "; ".join(
                f"{_md_escape(c['label'])}: {len(c['seeds'])} seeds{', ' + _md_escape(c['description']) if c['description'] else ''}"
                for c in task["cells"]
            )
            + ").",
            "",
            "| "
            + " | ".join(
                ["target", "cell", "success [95 % CI]", "failures"]
                + [f"{m} ({'↓' if d == 'lower' else '↑'})" for m, d in task["metrics"].items()]
            )
            + " |",
            "|---|---|---|---|" + "---|" * len(metrics),
        ]
        for t in doc["targets"]:
            r = res[(t["label"], task["name"])]
            if not r["supported"]:
                lines.append(
                    f"| {_md_escape(t['label'])} | all | not supported | {_md_escape(r['reason'])} |"
                    + " |" * len(metrics)
                )
                continue
            for c in r["cells"]:
                lines.append(
                    f"| {_md_escape(t['label'])} | {c['cell']} | {_rate(c)} | {_failures(c['failures'])} | "
                    + " | ".join(_g(c["medians"][m]) for m in metrics)
                    + (" |" if metrics else "|")
                )
            lines.append(
                f"| **{_md_escape(t['label'])}** | **all** | **{_rate(r)}** {'met' if r['met'] else 'not met'} | "
                f"{_failures(r['failures'])} |" + " |" * len(metrics)
            )
    return "\n".join(lines) + "\n"


def heatmap(doc: dict[str, Any]) -> bytes:
    """Success rate per target (rows) and task cell (columns), grey where not supported."""
    rate: dict[tuple[str, str, str], float | None] = {}
    for r in doc["results"]:
        for c in r.get("cells", []):
            rate[(r["target"], r["task"], c["cell"])] = c["success_rate"]
    groups = [(t["name"], [c["label"] for c in t["cells"]]) for t in doc["tasks"]]
    s = doc["suite"]
    return rate_heatmap_png(
        [t["label"] for t in doc["targets"]],
        groups,
        rate,
        f"bench suite {s['name']} (version {s['version']}){', --quick' if s['quick'] else ''}: success rate in % per cell",
    )


_CSS = """body{font-family:system-ui,sans-serif;max-width:70em;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left}
th{background:#f3f3f3}tr.total td{font-weight:bold}.ns{color:#888}code{background:#f5f5f5;padding:0 .2em}
img{max-width:100%}"""


def html_page(doc: dict[str, Any], heatmap_png: bytes | None) -> str:
    """A self-contained page (inline CSS, the heat-map embedded as a data URI); every text from the
    suite, targets or runs is escaped."""
    e = html.escape
    s = doc["suite"]
    out = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>quadpend bench {e(s['name'])}</title><style>{_CSS}</style></head><body>",
        f"<h1>Bench scorecard: suite {e(s['name'])} (version {s['version']}{', quick' if s['quick'] else ''})</h1>",
        f"<p>Suite digest <code>{e(s['digest'])}</code>, quadpend {e(doc['quadpend']['version'])}, seed offset "
        f"{s['seed_offset']}. Success rates with their 95 % Wilson interval; medians over the successful runs.</p>",
        "<h2>Headline</h2><table><tr><th>target</th><th>tasks met</th><th>supported</th>"
        "<th>step time median [ms] (× LQR)</th><th>p99 [ms] (× LQR)</th></tr>",
    ]
    for h in doc["headline"]:
        med, p99 = _compute_cells(doc, h["target"])
        out.append(
            f"<tr><td>{e(h['target'])}</td><td>{h['tasks_met']} of {h['tasks']}</td><td>{h['tasks_supported']}</td>"
            f"<td>{e(med)}</td><td>{e(p99)}</td></tr>"
        )
    out.append("</table>")
    if heatmap_png:
        out.append(
            "<img alt='success rate heat-map' src='data:image/png;base64,"
            + base64.b64encode(heatmap_png).decode("ascii")
            + "'>"
        )
    res = {(r["target"], r["task"]): r for r in doc["results"]}
    for task in doc["tasks"]:
        metrics = list(task["metrics"])
        out.append(f"<h2>{e(task['name'])}</h2><p>{e(task['description'])}</p>")
        out.append(f"<p>Success: {e(_criteria(task['success']))}; met at ≥ {100 * task['pass_rate']:.0f} %.</p>")
        out.append(
            "<ul>"
            + "".join(
                f"<li>{e(c['label'])} ({len(c['seeds'])} seeds){': ' + e(c['description']) if c['description'] else ''}</li>"
                for c in task["cells"]
            )
            + "</ul>"
        )
        out.append(
            "<table><tr><th>target</th><th>cell</th><th>success [95 % CI]</th><th>failures</th>"
            + "".join(f"<th>{e(m)} ({'↓' if d == 'lower' else '↑'})</th>" for m, d in task["metrics"].items())
            + "</tr>"
        )
        for t in doc["targets"]:
            r = res[(t["label"], task["name"])]
            if not r["supported"]:
                out.append(
                    f"<tr class='ns'><td>{e(t['label'])}</td><td>all</td><td>not supported</td>"
                    f"<td colspan='{1 + len(metrics)}'>{e(r['reason'])}</td></tr>"
                )
                continue
            for c in r["cells"]:
                out.append(
                    f"<tr><td>{e(t['label'])}</td><td>{e(c['cell'])}</td><td>{e(_rate(c))}</td>"
                    f"<td>{e(_failures(c['failures']))}</td>"
                    + "".join(f"<td>{e(_median_text(c, m))}</td>" for m in metrics)
                    + "</tr>"
                )
            out.append(
                f"<tr class='total'><td>{e(t['label'])}</td><td>all</td><td>{e(_rate(r))} "
                f"{'met' if r['met'] else 'not met'}</td><td>{e(_failures(r['failures']))}</td>"
                + "<td></td>" * len(metrics)
                + "</tr>"
            )
        out.append("</table>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def write(doc: dict[str, Any], folder: Path, stem: str = "scorecard") -> dict[str, Path]:
    """``<stem>.json``, ``<stem>.md``, ``<stem>.html`` (and the heat-map ``<stem>.png``) in ``folder``,
    each written to a temporary file and replaced."""
    import json

    from quadpend.core import fsio

    paths = {k: folder / f"{stem}.{k}" for k in ("json", "md", "html", "png")}
    fsio.write_text(paths["json"], json.dumps(doc, indent=1, sort_keys=False, allow_nan=False) + "\n")
    fsio.write_text(paths["md"], markdown(doc))
    png = heatmap(doc)
    fsio.write_bytes(paths["png"], png)
    fsio.write_text(paths["html"], html_page(doc, png))
    return paths
