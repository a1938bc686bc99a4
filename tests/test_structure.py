"""The package's shape (issue 14): one import namespace, layers whose imports point down only, the
interface the runner reads declared, and no import cycles."""

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import REPO

#: the layers, bottom up; a module may import its own layer or any below (plant and controllers are
#: peers that never import each other)
LAYERS = {"core": 0, "plant": 1, "controllers": 1, "sim": 2, "quadpend": 3, "apps": 4}
FOLDER = {
    "core": "core",
    "plant": "plant",
    "controllers": "controllers",
    "sim": "sim",
    "quadpend": "quadpend",
    "apps": "apps",
}


#: floors inside controllers/, bottom up: a unit (a sub-package, or a top-level module) imports only
#: units on lower floors, or its own; ``PEERS`` lists the allowed imports between units of one floor
CONTROLLER_FLOORS = {
    "models": 0,
    "qp": 0,
    "sets": 1,
    "estimation": 1,
    "nlp": 1,
    "config": 1,
    "registry": 2,
    "design": 2,
    "feedback": 2,
    "lqr": 3,
    "mpc": 3,
    "output_mpc": 3,
    "adaptive_mpc": 3,
    "nmpc": 3,
    "external": 3,
    "__init__": 0,
}
PEERS = {("output_mpc", "mpc")}  # the output MPC is the regulation MPC's QP behind an estimator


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
    """(line, module) of every absolute import in a file, at any depth (inside functions too);
    ``from pkg import name`` gives ``pkg`` and ``pkg.name`` (a name may be a module)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
            out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
    return out


def _module_name(layer: str, f: Path) -> str:
    """The dotted name of the package file ``f`` of ``layer`` (``controllers/qp/sparse.py`` ->
    ``quadpend.controllers.qp.sparse``)."""
    rel = f.relative_to(REPO / FOLDER[layer]).with_suffix("").parts
    rel = rel[:-1] if rel[-1] == "__init__" else rel
    base = ["quadpend"] if layer == "quadpend" else ["quadpend", layer]
    return ".".join(base + list(rel))


def _modules():
    """(layer, file) of every module of the package, sub-packages included."""
    for layer, folder in FOLDER.items():
        for f in sorted((REPO / folder).rglob("*.py")):
            yield ("apps" if f.name == "__main__.py" else layer), f


def _graph() -> dict[str, set[str]]:
    """module -> the package's modules it imports (anywhere in its file)."""
    names = {_module_name(layer, f): f for layer, f in _modules() if f.name != "__main__.py"}
    graph = {}
    for name, f in names.items():
        graph[name] = {m for _, m in _imports(f) if m in names and m != name}
    return graph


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


def _unit(module: str) -> str:
    """The unit of a controllers module: its sub-package, or the module itself at the top."""
    return module.split(".")[2] if module.count(".") >= 2 else "__init__"


def test_controllers_are_grouped_and_their_imports_point_down():
    """controllers/ holds sub-packages by concept (each with a docstring) and one module per
    controller at its top; across units, imports go to lower floors only."""
    top = sorted(p.stem for p in (REPO / "controllers").glob("*.py"))
    assert top == sorted(
        ["__init__", "adaptive_mpc", "config", "external", "feedback", "lqr", "mpc", "nmpc", "output_mpc", "registry"]
    )
    packages = sorted(p.name for p in (REPO / "controllers").iterdir() if (p / "__init__.py").is_file())
    assert set(packages) | set(top) <= set(CONTROLLER_FLOORS) | {"__init__"}, packages
    for p in packages:
        doc = ast.get_docstring(ast.parse((REPO / "controllers" / p / "__init__.py").read_text()))
        assert doc and len(doc.splitlines()) == 1, f"controllers/{p}/__init__.py needs a one-line docstring"
    bad = []
    for layer, f in _modules():
        if layer != "controllers":
            continue
        me = _unit(_module_name(layer, f))
        for line, mod in _imports(f):
            if not mod.startswith("quadpend.controllers.") or mod.count(".") < 2:
                continue
            them = _unit(mod)
            if them == me or (me, them) in PEERS:
                continue
            if CONTROLLER_FLOORS[them] >= CONTROLLER_FLOORS[me]:
                bad.append(
                    f"{f.relative_to(REPO)}:{line} ({me}, floor {CONTROLLER_FLOORS[me]}) imports {mod} "
                    f"({them}, floor {CONTROLLER_FLOORS[them]})"
                )
    assert not bad, "controllers/ imports pointing up or sideways:\n" + "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of ``graph``: its strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return cycles


def test_no_import_cycle_between_any_modules():
    """Over every module pair, with the imports inside functions counted (a lazy import hides a
    cycle only from the interpreter): the import graph has no cycle."""
    graph = _graph()
    assert len(graph) > 60 and sum(map(len, graph.values())) > 150  # (the whole package was read)
    assert _cycles(graph) == []


def test_the_cycle_check_finds_a_planted_lazy_cycle(tmp_path):
    """The check above can fail: two modules that import each other, one of them inside a function
    (as design.py and lqr.py did), are a cycle; so is a longer ring."""
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("from quadpend.core import b\n")
    b.write_text("def f():\n    from quadpend.core.a import thing\n")
    names = {"quadpend.core.a": a, "quadpend.core.b": b}
    graph = {n: {m for _, m in _imports(f) if m in names and m != n} for n, f in names.items()}
    assert _cycles(graph) == [["quadpend.core.a", "quadpend.core.b"]]
    assert _cycles({"x": {"y"}, "y": {"z"}, "z": {"x"}, "w": {"x"}}) == [["x", "y", "z"]]
    assert _cycles({"x": {"y"}, "y": set()}) == []


@pytest.mark.parametrize(
    "layer, f", list(_modules()), ids=lambda v: str(v.relative_to(REPO)) if isinstance(v, Path) else v
)
def test_every_module_imports_on_its_own(layer, f):
    """Each module imports in a fresh interpreter (no hidden cycle that only some import order hides)."""
    if f.name == "__main__.py":
        pytest.skip("runs the CLI")
    mod = _module_name(layer, f)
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

    for mod, cls in (
        ("quadpend.controllers.mpc", "RegulationMPC"),
        ("quadpend.controllers.adaptive_mpc", "AdaptiveCircleMPC"),
        ("quadpend.controllers.nmpc", "NonlinearMPC"),
    ):
        decl = getattr(importlib.import_module(mod), cls).diagnostics
        assert decl and all(isinstance(d, Diagnostic) for d in decl.values())


def test_every_test_has_a_timeout(request):
    """pytest-timeout is active with a default, so a hang fails its test instead of the suite."""
    assert request.config.pluginmanager.hasplugin("timeout"), "pytest-timeout is in the [test] extra"
    assert float(request.config.getini("timeout")) > 0
