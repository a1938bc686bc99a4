"""The docs: every page renders from the committed data (a number a page quotes that the data lack
fails here, in the default run), the reference pages are generated from the code and cover every
field, the README stays short, and the site builds with --strict where MkDocs is installed."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import typing

import pytest

from helpers import REPO
from quadpend.apps import docgen

DOCS = REPO / "docs"


def _pages():
    return sorted(p for p in DOCS.rglob("*.md") if "report" not in p.parts)


@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(DOCS)))
def test_every_page_renders_from_the_committed_data(page):
    text = page.read_text()
    out = docgen.render(text, docgen.data(), where=str(page.relative_to(DOCS)))
    assert "{{" not in out.replace("```", ""), "a placeholder was left unrendered"


def test_a_placeholder_the_data_lack_fails():
    with pytest.raises(docgen.DocsDataError, match="no 'nosuch'"):
        docgen.render("x {{ studies.nosuch }} y", docgen.data())
    assert docgen.render("{{ studies.monte_carlo.runs }} runs", docgen.data()) == "100 runs"
    tab = docgen.render("{{ table: claims.all }}", docgen.data())
    assert tab.count("\n|") >= 10 and "| verdict |" in tab.splitlines()[0] + " |"


def test_the_four_numbers_that_drifted_come_from_the_data():
    """The README once said 93 of 100, 'partly', 0.9 mm and -0.12 rad while the tool produced other
    numbers; the docs now quote the data the tools wrote."""
    d = docgen.data()
    claims = (DOCS / "explanation" / "claims.md").read_text()
    assert "{{ studies.monte_carlo.balanced }}" in claims and "{{ table: claims.all }}" in claims
    assert 0 < d["studies"]["monte_carlo"]["balanced"] <= d["studies"]["monte_carlo"]["runs"]
    for key in ("fig_4", "fig_7", "fig_14", "fig_15"):
        assert key in d["claims"], key
    assert "93 of 100" not in (REPO / "README.md").read_text()


def test_reference_pages_are_generated_and_cover_every_field():
    pages = docgen.reference_pages()
    assert {
        "reference/cli.md",
        "reference/scenario.md",
        "reference/controllers.md",
        "reference/metrics.md",
        "reference/recording.md",
        "reference/limits.md",
        "reference/sweep.md",
        "reference/robustness.md",
        "reference/disturbances-faults.md",
    } <= set(pages)
    from quadpend.apps.cli import parser

    for name in parser()._subparsers._group_actions[0].choices:  # every command has its section
        assert f"## `quadpend {name}`" in pages["reference/cli.md"], name
    from quadpend.sim.metrics import KNOWN_METRICS

    assert all(f"| `{k}` |" in pages["reference/metrics.md"] for k in KNOWN_METRICS)


def _models():
    from pydantic import BaseModel

    from quadpend.apps.robustness import RobustnessSpec
    from quadpend.apps.sweep import SweepSpec
    from quadpend.controllers import registry
    from quadpend.plant.disturbance_types import DISTURBANCE_TYPES
    from quadpend.plant.faults import FAULT_TYPES
    from quadpend.sim.scenario import Scenario

    registry.get("lqr")
    seen: list = []

    def walk(m):
        if m in seen:
            return
        seen.append(m)
        for f in m.model_fields.values():
            for t in _types(f.annotation):
                if isinstance(t, type) and issubclass(t, BaseModel):
                    walk(t)

    def _types(a):
        return [a, *[x for y in typing.get_args(a) for x in _types(y)]]

    for m in (
        Scenario,
        SweepSpec,
        RobustnessSpec,
        *DISTURBANCE_TYPES,
        *FAULT_TYPES,
        *(e.config for e in registry.REGISTRY.values()),
    ):
        walk(m)
    return seen


def test_every_field_of_every_file_has_a_description():
    missing = [
        f"{m.__name__}.{n}"
        for m in _models()
        for n, f in m.model_fields.items()
        if not (f.description or "").strip() and n != "type"
    ]
    assert not missing, f"{len(missing)} fields without a description: {missing}"


def test_the_readme_is_short_and_holds_the_two_commands():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    assert "python -m pip install -e . && quadpend run" in text
    assert 'python -m pip install -e ".[test]" && python -m pytest' in text


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None, reason="needs the [docs] extra")
def test_the_site_builds_strict_offline(tmp_path):
    import shutil

    # as on a fresh clone: the API pages' link tree (docs/hooks.py builds it) not there yet -- the first
    # build once failed there, mkdocstrings having dropped the missing search path before the hook ran
    shutil.rmtree(REPO / "build" / "docs-src", ignore_errors=True)
    p = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert p.returncode == 0, p.stderr[-3000:]
    assert (tmp_path / "site" / "reference" / "scenario" / "index.html").exists()
    api = (tmp_path / "site" / "reference" / "python-api" / "index.html").read_text()
    assert "simulate" in api and "DesignContext" in api
    json.loads((tmp_path / "site" / "search" / "search_index.json").read_text())


@pytest.mark.slow
def test_the_committed_report_claims_are_what_the_report_writes_today(tmp_path):
    """The report's runs are deterministic (seeded), so its claims -- the numbers the docs quote --
    regenerate exactly; a difference is a change in behaviour or stale data (regenerate:
    ``quadpend report --out docs/report``). Fig 11's claims were found stale this way once."""
    p = subprocess.run(
        [sys.executable, "-m", "quadpend", "report", "--out", str(tmp_path / "r"), "--quiet"],
        capture_output=True,
        text=True,
        timeout=3000,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    fresh = json.loads((tmp_path / "r" / "claims.json").read_text())
    committed = json.loads((REPO / "docs" / "report" / "claims.json").read_text())
    assert [(c["figure"], c["result"], c["verdict"]) for c in fresh] == [
        (c["figure"], c["result"], c["verdict"]) for c in committed
    ]
