"""The package's shape (issue 14): one import namespace, layers whose imports point down only, the
interface the runner reads declared, and no import cycles."""

import ast
import importlib
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from helpers import REPO

#: the layers, bottom up; a module may import its own layer or any below (plant and controllers are
#: peers that never import each other)
LAYERS = {"core": 0, "plant": 1, "controllers": 1, "sim": 2, "quadpend": 3, "apps": 4}
FOLDER = {"core": "core", "plant": "plant", "controllers": "controllers", "sim": "sim", "quadpend": "quadpend",
          "apps": "apps"}


def _layer_of(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "quadpend":
        return None
    if len(parts) > 1 and parts[1] == "__main__":
        return "apps"  # ``python -m quadpend``: the CLI
    if len(parts) == 1 or parts[1] == "pipeline":
        return "quadpend"
    return parts[1] if parts[1] in LAYERS else "quadpend"


def _imports(path: Path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
            out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names if node.module == "quadpend"]
    return out


def _modules():
    for layer, folder in FOLDER.items():
        for f in sorted((REPO / folder).glob("*.py")):
            yield ("apps" if f.name == "__main__.py" else layer), f


def test_imports_point_down_only():
    bad = []
    for layer, f in _modules():
        for line, mod in _imports(f):
            target = _layer_of(mod)
            if target is None or target == layer:
                continue
            if LAYERS[target] > LAYERS[layer] or (LAYERS[target] == LAYERS[layer]):
                bad.append(f"{f.relative_to(REPO)}:{line} ({layer}) imports {mod} ({target})")
    assert not bad, "imports pointing up or sideways:\n" + "\n".join(bad)


def test_no_generic_top_level_modules_are_imported_or_installed():
    stray = [f"{f.relative_to(REPO)}:{line} imports {mod}" for _, f in _modules() for line, mod in _imports(f)
             if mod.split(".")[0] in ("sim", "controllers", "core", "plant", "apps")]
    assert not stray, stray
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert all(p == "quadpend" or p.startswith("quadpend.") for p in cfg["packages"])
    assert set(cfg["package-dir"]) == set(cfg["packages"])
    for name in ("sim", "controllers", "core", "plant", "apps"):  # nothing of those names is importable
        code = f"import importlib.util, sys; sys.path = [p for p in sys.path if p not in ('', {str(REPO)!r})]; " \
               f"print(importlib.util.find_spec({name!r}) is None)"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
        assert out.stdout.strip() == "True", (name, out.stderr)


def test_no_sys_path_edits():
    files = [f for _, f in _modules()] + [f for d in ("tests", "scripts", "benchmarks") for f in (REPO / d).glob("*.py")]
    hits = [str(f.relative_to(REPO)) for f in files
            if f.name != "test_structure.py" and ("sys.path.insert" in f.read_text() or "sys.path.append" in f.read_text())]
    assert not hits, hits


@pytest.mark.parametrize("layer, f", list(_modules()), ids=lambda v: str(v.relative_to(REPO)) if isinstance(v, Path) else v)
def test_every_module_imports_on_its_own(layer, f):
    """Each module imports in a fresh interpreter (no hidden cycle that only some import order hides)."""
    if f.name == "__main__.py":
        pytest.skip("runs the CLI")
    mod = "quadpend" if (layer == "quadpend" and f.stem == "__init__") else (
        f"quadpend.{f.stem}" if layer == "quadpend" else
        f"quadpend.{layer}" + ("" if f.stem == "__init__" else f".{f.stem}"))
    out = subprocess.run([sys.executable, "-c", f"import {mod}"], capture_output=True, text=True, cwd="/")
    assert out.returncode == 0, out.stderr[-2000:]


def test_public_api_names_resolve():
    import quadpend

    for name in quadpend.__all__:
        assert getattr(quadpend, name) is not None, name
    with pytest.raises(AttributeError):
        quadpend.no_such_thing  # noqa: B018


def test_shipped_controllers_declare_their_diagnostics():
    """What the recorder files under states/, inputs/ or disturbance/ is declared, not guessed."""
    from quadpend.core.interface import Diagnostic

    for mod, cls in (("quadpend.controllers.mpc", "RegulationMPC"), ("quadpend.controllers.adaptive_mpc", "AdaptiveCircleMPC")):
        decl = getattr(importlib.import_module(mod), cls).diagnostics
        assert decl and all(isinstance(d, Diagnostic) for d in decl.values())
