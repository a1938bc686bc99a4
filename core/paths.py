"""The one place where the data folders (``assets/``, ``scenarios/``, ``sweeps/``, ``robustness/``, ``bench/``) are resolved.

In a source checkout or an editable install they sit at the repository's top, beside ``core/``; a
wheel carries them inside ``quadpend/_data`` (see ``pyproject.toml``). Set ``QUADPEND_HOME`` to use
another tree.
"""

from __future__ import annotations

import os
from pathlib import Path

_CORE = Path(__file__).resolve().parent  # quadpend/core in a wheel, <repo>/core in a checkout


def _root() -> Path:
    env = os.environ.get("QUADPEND_HOME")
    if env:
        return Path(env)
    packaged = _CORE.parent / "_data"
    if (packaged / "assets").is_dir():
        return packaged
    return _CORE.parent


def assets_dir() -> Path:
    """Folder holding the MJCF model(s)."""
    return _root() / "assets"


def scenarios_dir() -> Path:
    """Folder holding the shipped scenario YAML files."""
    return _root() / "scenarios"


def sweeps_dir() -> Path:
    """Folder holding the shipped sweep specs."""
    return _root() / "sweeps"


def robustness_dir() -> Path:
    """Folder holding the shipped robustness specs."""
    return _root() / "robustness"


def bench_dir() -> Path:
    """Folder holding the shipped bench suites (``quadpend bench --suite v1``)."""
    return _root() / "bench"


def schemas_dir() -> Path:
    """Folder holding the JSON Schemas of the YAML files (``quadpend schema``)."""
    return _root() / "schemas"


def model_xml() -> Path:
    """Path of the truth-plant MJCF, ``assets/quadpend.xml``."""
    return assets_dir() / "quadpend.xml"


def cache_root() -> Path:
    """The one folder quadpend writes outside ``--out``: computed sets (``sets/``) and matplotlib's
    font cache (``matplotlib/``). ``$QUADPEND_CACHE``, else ``$XDG_CACHE_HOME/quadpend``, else
    ``~/.cache/quadpend``."""
    root = os.environ.get("QUADPEND_CACHE")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "quadpend"


def use_cache_for_matplotlib() -> None:
    """Point matplotlib's config and font cache at ``cache_root()/matplotlib`` (unless the user set
    ``MPLCONFIGDIR``); call before matplotlib is imported. Where that folder or the cache root is a
    symbolic link (quadpend writes through none), a private temporary folder serves instead."""
    if "MPLCONFIGDIR" in os.environ:
        return
    root = cache_root()
    folder = root / "matplotlib"
    if root.is_symlink() or folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        import tempfile

        folder = Path(tempfile.mkdtemp(prefix="quadpend-matplotlib-"))
    os.environ["MPLCONFIGDIR"] = str(folder)
