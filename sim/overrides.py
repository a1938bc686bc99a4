"""Dotted paths into a scenario's data (``disturbances[0].force_N.x``): what sweep axes and
``overrides`` address. The result is always re-validated by the scenario schema."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")
#: a dotted path: names (a letter or _, then letters, digits, _) joined by dots, list items as [i]
_PATH = re.compile(r"[A-Za-z_]\w{0,99}(\[\d{1,6}\])*(\.[A-Za-z_]\w{0,99}(\[\d{1,6}\])*)*")
MAX_PATH_CHARS = 300


def path_problem(path: Any) -> str | None:
    """Why ``path`` is not a dotted path (None: it is one)."""
    if not isinstance(path, str):
        return f"a dotted path is a text, got {type(path).__name__}"
    if len(path) > MAX_PATH_CHARS:
        return f"a dotted path of {len(path)} characters; at most {MAX_PATH_CHARS}"
    if not _PATH.fullmatch(path):
        return (
            f"{path!r} is not a dotted path such as controller.horizon or disturbances[0].force_N.x "
            "(names of letters, digits and _, joined by dots; list items as [i])"
        )
    return None


def parse_path(path: str) -> list[str | int]:
    """``disturbances[0].force_N.x`` -> ``["disturbances", 0, "force_N", "x"]`` (KeyError for
    anything that is not a dotted path)."""
    problem = path_problem(path)
    if problem:
        raise KeyError(problem)
    return [int(idx) if idx else name for name, idx in _PART.findall(path)]


def set_path(data: dict, path: str, value: Any) -> None:
    """Set ``value`` at a dotted path in nested dicts/lists (creating dict keys; list items must exist)."""
    parts = parse_path(path)
    node = data
    for k, part in enumerate(parts[:-1]):
        nxt = parts[k + 1]
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise KeyError(f"{path}: no item [{part}]")
            node = node[part]
        else:
            if not isinstance(node, dict):
                raise KeyError(f"{path}: {part!r} is not a mapping")
            if part not in node or node[part] is None:
                node[part] = [] if isinstance(nxt, int) else {}
            node = node[part]
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise KeyError(f"{path}: no item [{last}]")
        node[last] = value
    else:
        if not isinstance(node, dict):
            raise KeyError(f"{path}: not a mapping")
        node[last] = value


def apply_overrides(data: dict, overrides: Mapping[str, Any]) -> None:
    """Set every ``{dotted path: value}`` in ``data`` (raises KeyError naming a path that does not
    exist). Setting ``controller.type`` to another type starts that section afresh -- no field of the
    previous controller carries over to one that does not know it; give the new type's fields as
    ``controller.<field>`` in the same overrides."""
    ctrl = data.get("controller")
    new_type = overrides.get("controller.type")
    if new_type is not None and isinstance(ctrl, dict) and ctrl.get("type") != new_type:
        data["controller"] = {"type": new_type}
    for key, value in overrides.items():
        set_path(data, key, value)
