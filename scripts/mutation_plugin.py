"""pytest plugin of the mutation probe (scripts/mutation_probe.py): with ``QUADPEND_MUTANT`` set to
``PATH::OLD::NEW`` (JSON: {"path", "old", "new"}), the module at PATH is imported from its source
with OLD replaced by NEW. Nothing on disk changes, so a probe never leaves a mutant behind and can run
beside other tests. Loaded with ``-p mutation_plugin`` (scripts/ on PYTHONPATH), before the tests
import quadpend; xdist workers inherit the variable and the plugin."""

from __future__ import annotations

import importlib.abc
import importlib.util
import json
import os
import sys
from pathlib import Path


def _module_name(path: str) -> str:
    """``sim/metrics.py`` -> ``quadpend.sim.metrics`` (the package-dir mapping of pyproject.toml)."""
    parts = list(Path(path).with_suffix("").parts)
    if parts[0] == "quadpend":
        parts = parts[1:]
    return ".".join(["quadpend", *parts])


class _Mutated(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def __init__(self, fullname: str, path: Path, old: str, new: str):
        self.fullname, self.path, self.old, self.new = fullname, path, old, new

    def find_spec(self, fullname, target_path=None, target=None):
        if fullname != self.fullname:
            return None
        return importlib.util.spec_from_loader(fullname, self, origin=str(self.path))

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        text = self.path.read_text()
        if text.count(self.old) != 1:
            raise RuntimeError(f"mutant source found {text.count(self.old)} times in {self.path}")
        module.__file__ = str(self.path)
        exec(compile(text.replace(self.old, self.new), str(self.path), "exec"), module.__dict__)


def _install() -> None:
    raw = os.environ.get("QUADPEND_MUTANT")
    if not raw:
        return
    m = json.loads(raw)
    repo = Path(__file__).resolve().parents[1]
    sys.meta_path.insert(0, _Mutated(_module_name(m["path"]), repo / m["path"], m["old"], m["new"]))


_install()
