"""The docs' reference pages, generated from the code (never hand-copied), and the numbers of every
page, rendered from the data the tools write.

* :func:`reference_pages` gives ``{path: markdown}``: the CLI (from the argparse parsers), the
  scenario, sweep and robustness schemas and every registered controller's config (from the pydantic
  models: type, default, constraints and description of every field), the metrics (from
  :data:`quadpend.sim.metrics.METRIC_DOCS`), the recording's entity paths (from
  :mod:`quadpend.sim.recording`'s docstring) and the limits table (``scripts/edges_table.py``).
* :func:`render` replaces ``{{ path.to.value }}`` (optionally ``{{ path | .3g }}``) and
  ``{{ table: name }}`` in a page with values from :func:`data`: the JSON files under ``docs/data/``,
  the report's claims (``docs/report/claims.json``) and the measured envelope (``apps/envelope.json``).
  A placeholder that names nothing is an error, so a page cannot quote a number the data lacks.

``docs/hooks.py`` calls both when MkDocs builds the site; ``tests/test_docs.py`` renders every page
without MkDocs, so a page that disagrees with the committed data fails the default test run.
"""

from __future__ import annotations

import argparse
import json
import re
import typing
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
PLACEHOLDER = re.compile(r"\{\{\s*(table:\s*)?([A-Za-z_][\w.\-\[\]]*)\s*(?:\|\s*([^}]+?)\s*)?\}\}")


class DocsDataError(KeyError):
    """A page names a value the data does not hold."""

    def __str__(self) -> str:
        return str(self.args[0])


# ---- data ----------------------------------------------------------------------------------------
def data(docs: Path = DOCS) -> dict[str, Any]:
    """Everything pages may quote: ``docs/data/<name>.json`` as ``<name>``, the report's claims as
    ``claims`` (by figure, e.g. ``claims.fig_4``; and ``claims.all``), the envelope as ``envelope``."""
    out: dict[str, Any] = {}
    for f in sorted((docs / "data").glob("*.json")):
        out[f.stem] = json.loads(f.read_text())
    claims_file = docs / "report" / "claims.json"
    if claims_file.exists():
        claims = json.loads(claims_file.read_text())
        by: dict[str, Any] = {"all": claims}
        for c in claims:
            key = re.sub(r"\W+", "_", c["figure"].lower()).strip("_")
            if key in by:  # a figure with two claims: fig_x, fig_x_2, ...
                i = 2
                while f"{key}_{i}" in by:
                    i += 1
                key = f"{key}_{i}"
            by[key] = c
        out["claims"] = by
    board = docs / "report" / "leaderboard.json"
    if board.exists():
        out["leaderboard"] = json.loads(board.read_text())
    env = REPO / "apps" / "envelope.json"
    if env.exists():
        out["envelope"] = json.loads(env.read_text())
    return out


def lookup(tree: Any, path: str) -> Any:
    """The value at ``a.b.c`` (list items by index ``a.0.b``); DocsDataError when it is not there."""
    node = tree
    for part in path.split("."):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.lstrip("-").isdigit() and -len(node) <= int(part) < len(node):
            node = node[int(part)]
        else:
            raise DocsDataError(f"{path}: no {part!r} in the docs data")
    return node


def _format(value: Any, spec: str | None) -> str:
    if spec:
        return format(value, spec)
    if isinstance(value, float):
        return format(value, ".4g")
    return str(value)


def table(rows: Any) -> str:
    """A Markdown table of ``{"columns": [...], "rows": [[...]]}`` (or a list of dicts), with the
    ``machine`` and ``date`` it carries as a caption line."""
    if isinstance(rows, list):
        cols = list(rows[0]) if rows else []
        body = [[r.get(c) for c in cols] for r in rows]
        meta = {}
    else:
        cols, body, meta = rows["columns"], rows["rows"], rows
    lines = ["| " + " | ".join(str(c) for c in cols) + " |", "|" + "---|" * len(cols)]
    for r in body:
        lines.append("| " + " | ".join("" if v is None else _format(v, None).replace("|", "\\|") for v in r) + " |")
    caption = ", ".join(f"{k}: {meta[k]}" for k in ("machine", "date", "command") if meta.get(k))
    return "\n".join(lines) + (f"\n\n*{caption}*" if caption else "")


def render(markdown: str, tree: dict[str, Any] | None = None, where: str = "page") -> str:
    """``markdown`` with every placeholder replaced from ``tree`` (default :func:`data`)."""
    tree = data() if tree is None else tree
    in_code = False
    out = []
    for line in markdown.split("\n"):
        if line.lstrip().startswith("```"):
            in_code = not in_code
        if in_code and "{{" not in line:
            out.append(line)
            continue

        def sub(m: re.Match) -> str:
            is_table, path, spec = m.group(1), m.group(2), m.group(3)
            try:
                value = lookup(tree, path)
            except DocsDataError as e:
                raise DocsDataError(f"{where}: {e}") from None
            try:
                return table(value) if is_table else _format(value, spec)
            except (TypeError, ValueError, KeyError) as e:
                raise DocsDataError(f"{where}: {path}: {value!r} cannot be shown as {spec or 'a table'}: {e}") from None

        out.append(PLACEHOLDER.sub(sub, line))
    return "\n".join(out)


# ---- the CLI -------------------------------------------------------------------------------------
def cli_page() -> str:
    """Every command's help, as argparse prints it."""
    from quadpend.apps.cli import parser

    ap = parser()
    lines = [
        "# Command line",
        "",
        "Generated from the argparse parsers (`quadpend COMMAND --help` prints the same).",
        "",
        "Exit codes: 0 success; 1 a run ended with status `error`, or an `expect:` bound failed under `--check`; "
        "2 bad input (one line on stderr, nothing run or written); 130 interrupted (what was simulated is kept).",
        "",
        "```text",
        _help(ap),
        "```",
        "",
    ]

    def walk(p: argparse.ArgumentParser, prefix: str) -> None:
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    lines.extend([f"## `{prefix} {name}`", "", "```text", _help(sub), "```", ""])
                    walk(sub, f"{prefix} {name}")

    walk(ap, "quadpend")
    return "\n".join(lines)


def _help(p: argparse.ArgumentParser) -> str:
    import os

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"  # the same width wherever the docs are built
    try:
        return p.format_help().rstrip()
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


# ---- schemas -------------------------------------------------------------------------------------
def _type_name(a: Any) -> str:
    origin, args = typing.get_origin(a), typing.get_args(a)
    if a is type(None):
        return "null"
    if origin is typing.Annotated:
        return _type_name(args[0])
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        return " or ".join(_type_name(x) for x in args)
    if origin is typing.Literal:
        return " or ".join(f"`{x!r}`" if not isinstance(x, str) else f"`{x}`" for x in args)
    if origin in (list, tuple, dict):
        inner = ", ".join(_type_name(x) for x in args if x is not Ellipsis)
        return {list: "list", tuple: "tuple", dict: "mapping"}[origin] + (f" of {inner}" if inner else "")
    if isinstance(a, type):
        return {"float": "number", "int": "integer", "str": "text", "bool": "true/false"}.get(a.__name__, a.__name__)
    return str(a).replace("typing.", "")


def _constraints(field) -> str:
    out = []
    for m in field.metadata:
        for attr, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="), ("max_length", "at most")):
            v = getattr(m, attr, None)
            if v is not None:
                out.append(f"{sym} {v}" + (" items" if attr == "max_length" else ""))
    return ", ".join(out)


def _default(field) -> str:
    from pydantic_core import PydanticUndefined

    if field.is_required():
        return "required"
    if field.default_factory is not None:
        try:
            v = field.default_factory()
        except TypeError:
            return "(computed)"
    elif field.default is PydanticUndefined:
        return ""
    else:
        v = field.default
    if hasattr(v, "model_dump"):
        return "see below" if v.model_dump(exclude_defaults=True) == {} else f"`{v.model_dump()}`"
    return f"`{json.dumps(v, default=str)}`" if v not in ("", None) or v == "" else "`null`"


def _models_in(a: Any) -> list[type]:
    from pydantic import BaseModel

    out = []
    if isinstance(a, type) and issubclass(a, BaseModel):
        out.append(a)
    for x in typing.get_args(a):
        out += _models_in(x)
    return out


def _reachable(root, skip: tuple[str, ...] = ()) -> list[type]:
    """The models reachable from ``root`` through its fields, depth first, ``root`` first."""
    seen: list[type] = []

    def walk(m):
        if m in seen or m.__name__ in skip:
            return
        seen.append(m)
        for f in m.model_fields.values():
            for sub in _models_in(f.annotation):
                walk(sub)

    walk(root)
    return seen


def _table(m, heading: str) -> list[str]:
    doc = " ".join((m.__doc__ or "").split())
    lines = (
        [heading, ""]
        + ([doc, ""] if doc else [])
        + ["| field | type | default | limits | description |", "|---|---|---|---|---|"]
    )
    for name, f in m.model_fields.items():
        desc = " ".join((f.description or "").split()).replace("|", "\\|")
        kind = (
            "a controller config: [controllers](controllers.md)" if name == "controller" else _type_name(f.annotation)
        )
        lines.append(f"| `{name}` | {kind.replace('|', ' or ')} | {_default(f)} | {_constraints(f)} | {desc} |")
    return [*lines, ""]


def model_tables(root, title: str, intro: str = "", skip: tuple[str, ...] = ()) -> str:
    """A table per model reachable from ``root`` (depth first): field, type, default, limits, description."""
    lines = [f"# {title}", ""] + ([intro, ""] if intro else [])
    for m in _reachable(root, skip):
        lines += _table(m, f"## `{m.__name__}`")
    return "\n".join(lines)


def tagged_tables(title: str, intro: str, roots: list[tuple[str, type]]) -> str:
    """One section per tagged type (``roots``: (tag, model)), the models they share listed once after them."""
    lines = [f"# {title}", "", intro, ""]
    shared: list[type] = []
    for tag, m in roots:
        lines += _table(m, f"## `type: {tag}`")
        shared += [s for s in _reachable(m)[1:] if s not in shared]
    if shared:
        lines += ["## Shared types", ""]
        for m in shared:
            lines += _table(m, f"### `{m.__name__}`")
    return "\n".join(lines)


def schema_pages() -> dict[str, str]:
    from quadpend.apps.robustness import RobustnessSpec
    from quadpend.apps.sweep import SweepSpec
    from quadpend.controllers import registry
    from quadpend.plant.disturbance_types import DISTURBANCE_TYPES
    from quadpend.plant.faults import FAULT_TYPES
    from quadpend.sim.scenario import Scenario

    registry.get("lqr")
    modeline = (
        "In an editor with the YAML language server, a first line `# yaml-language-server: $schema=<path>` "
        "points it at the JSON Schema (`quadpend schema {kind} > {kind}.schema.json`, or the shipped "
        "`schemas/{kind}.schema.json`): keys complete and mistakes are underlined."
    )
    pages = {
        "reference/scenario.md": model_tables(
            Scenario,
            "Scenario files",
            "Generated from the pydantic models that validate a scenario. Units are in the names (`_s`, `_N`, "
            "`_m`, `_deg`). " + modeline.format(kind="scenario") + " The disturbance and fault types, and each "
            "controller's fields, are on their own pages.",
        ),
        "reference/disturbances-faults.md": tagged_tables(
            "Disturbances and faults",
            "The entries of `disturbances:` and `faults:`, generated from their configs: "
            "`type` selects one. Disturbances act at every physics step; rotor faults act on physics steps, sensor and "
            "timing faults at control instants. Times in s, forces in N, torques in N*m (world frame).",
            [(typing.get_args(t.model_fields["type"].annotation)[0], t) for t in (*DISTURBANCE_TYPES, *FAULT_TYPES)],
        ),
        "reference/sweep.md": model_tables(
            SweepSpec,
            "Sweep specs",
            "Generated from the pydantic models. " + modeline.format(kind="sweep"),
            skip=("Scenario",),
        ),
        "reference/robustness.md": model_tables(
            RobustnessSpec,
            "Robustness specs",
            "Generated from the pydantic models. " + modeline.format(kind="robustness"),
            skip=("Scenario",),
        ),
    }
    pages["reference/bench.md"] = bench_page(modeline.format(kind="bench"))
    ctrl = [
        "# Controllers",
        "",
        "Every registered controller and its config (the keys of `controller:`), generated "
        "from the configs. Weights `Q`, `R` are a number (times the identity) or `{name: value}` with an optional "
        "`scale` for the unnamed diagonal.",
        "",
    ]
    for name, entry in sorted(registry.REGISTRY.items()):
        body = model_tables(entry.config, f"`{name}`").split("\n", 2)[2]
        ctrl += [f"## `type: {name}`", "", body.replace("## `", "### `")]
    pages["reference/controllers.md"] = "\n".join(ctrl)
    return pages


def bench_page(modeline: str) -> str:
    """The bench suite schema and the shipped suites' tasks (cells, seeds, success, metrics), from the files."""
    from quadpend.apps.bench.suite import Suite, load_suite
    from quadpend.core.paths import bench_dir

    text = model_tables(
        Suite,
        "Bench suites",
        "Generated from the pydantic models that validate a suite (`quadpend bench --suite FILE`). " + modeline,
        skip=("Scenario",),
    )
    lines = [text, "", "## The shipped suites", ""]
    for f in sorted(bench_dir().glob("*.yaml")):
        s = load_suite(f)
        lines += [
            f"### `{s.name}` (version {s.suite.version})",
            "",
            " ".join(s.suite.description.split()),
            "",
            f"Digest `{s.digest}`; {s.n_runs()} runs per target ({load_suite(f, quick=True).n_runs()} with `--quick`).",
            "",
            "| task | cells (seeds) | success | metrics (better) | met at |",
            "|---|---|---|---|---|",
        ]
        for name, task in s.suite.tasks.items():
            cells = ", ".join(f"{c.label} ({len(c.seeds)})" for c in s.cells[name])
            crit = ", ".join(
                f"`{k}` = {v}"
                if isinstance(v, (str, bool))
                else f"`{k}` "
                + " ".join(
                    x
                    for x in (f"≥ {v.min:g}" if v.min is not None else "", f"≤ {v.max:g}" if v.max is not None else "")
                    if x
                )
                for k, v in task.success.items()
            )
            mets = ", ".join(f"`{m}` ({d})" for m, d in task.metrics.items()) or "–"
            lines.append(f"| `{name}` | {cells} | {crit} | {mets} | {100 * task.pass_rate:.0f} % |")
        lines.append("")
    return "\n".join(lines)


# ---- metrics and recordings -----------------------------------------------------------------------
def metrics_page() -> str:
    from quadpend.sim.metrics import KNOWN_METRICS, METRIC_DOCS

    lines = [
        "# Metrics",
        "",
        "The entries of `<name>.metrics.json` (and `Result.metrics`), generated from "
        "`quadpend.sim.metrics.METRIC_DOCS`. Besides them the document holds `scenario`, `source`, `seed` and "
        "`expect` (`checked`, `failures`). An `expect:` bound addresses any of them by dotted path "
        "(`settling_time_s.x`, `steps.0.overshoot_pct.x`, `controller.solve_ms.max`). SI: the state's own unit.",
        "",
        "| metric | unit | what it is |",
        "|---|---|---|",
    ]
    for k in KNOWN_METRICS:
        unit, desc = METRIC_DOCS[k]
        lines.append(f"| `{k}` | {unit} | {desc} |")
    return "\n".join(lines) + "\n"


def recording_page() -> str:
    from quadpend.sim import recording

    doc = recording.__doc__ or ""
    tree = doc.split("Entity tree::", 1)[1] if "Entity tree::" in doc else doc
    tree, _, rest = tree.partition("\n\nDefault layout")
    return "\n".join(
        [
            "# Recordings",
            "",
            "What a `.rrd` holds, generated from `quadpend.sim.recording`'s docstring. "
            "Timelines: `sim_time` (simulated seconds); static entities have no time. Read a recording "
            "back with Rerun's own API (`rerun.chunk.RrdReader`), or open it with `rerun FILE.rrd`.",
            "",
            "```text",
            tree.strip("\n"),
            "```",
            "",
            "Default layout" + rest.strip(),
        ]
    )


def limits_page() -> str:
    import importlib.util

    spec = importlib.util.spec_from_file_location("edges_table", REPO / "scripts" / "edges_table.py")
    assert spec is not None and spec.loader is not None  # a .py file's spec, with its loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.render().replace(
        "# Hostile and oversized input: the rules and their tests", "# Limits and hostile input", 1
    )


def reference_pages() -> dict[str, str]:
    """``{path under docs/: markdown}`` of every generated page."""
    pages = {
        "reference/cli.md": cli_page(),
        "reference/metrics.md": metrics_page(),
        "reference/recording.md": recording_page(),
        "reference/limits.md": limits_page(),
    }
    pages.update(schema_pages())
    return pages


# ---- the package as a tree, for static tools ----------------------------------------------------
def link_tree(dest: Path) -> Path:
    """A folder ``dest/quadpend`` holding the package as it is installed: ``pyproject.toml``'s
    package-dir mapping (``quadpend.sim`` is ``sim/``, ...) laid out as links, so a tool that reads
    source files (griffe for the API pages) finds ``quadpend.sim.trajectory`` where it looks for it.
    Rebuilt each time; files are symbolic links (copies where links are not allowed)."""
    import shutil
    import tomllib

    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    root = dest / "quadpend"
    if dest.exists():
        shutil.rmtree(dest)
    for pkg, folder in sorted(cfg.items()):
        if pkg.startswith("quadpend._data"):
            continue
        target_dir = dest.joinpath(*pkg.split("."))
        target_dir.mkdir(parents=True, exist_ok=True)
        for f in sorted((REPO / folder).glob("*.py")):
            link = target_dir / f.name
            try:
                link.symlink_to(f)
            except OSError:
                shutil.copy2(f, link)
    return root
