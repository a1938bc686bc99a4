"""The controller registry: a plain dict from a name to (config schema, factory).

A controller registers itself at its definition::

    @register("lqr", config=LQRConfig)
    def build_lqr(cfg: LQRConfig, ctx: DesignContext) -> Controller: ...

or, for a class whose constructor takes ``(config, context)``::

    @register(config=MyConfig)          # the name defaults to "package.module:MyController"
    class MyController: ...

A scenario's ``controller.type`` is looked up as (1) a registered name, (2) ``package.module:Name``
(the module is imported, then ``Name`` must be a registered controller), (3) the name of an entry
point in the ``quadpend.controllers`` group of an installed distribution (loaded, then looked up by
name). An unknown name raises an error listing what is available.

Security: a scenario may come from a stranger. ``package.module:Name`` imports a module by its dotted
name (importing runs the module's top-level code, as any import does; nothing from the file is
evaluated) and accepts only an object registered with :func:`register`, so no other callable can be
reached from a file. Refused: standard-library modules; any part of the name that starts with ``_``
(``__main__`` modules run a program on import); a module found only in the current folder (``python
-m`` and ``python -c`` put it on the path: a stranger's folder could shadow a name; use PYTHONPATH or
install the package); every import when ``QUADPEND_IMPORT_CONTROLLERS=0`` (then only registered names
and entry points of installed distributions are found). A module that is already imported is used
as it is.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import Any

from quadpend.controllers.config import ControllerConfig
from quadpend.core.suggest import did_you_mean

ENTRY_POINT_GROUP = "quadpend.controllers"
#: the modules of the shipped controllers, imported on the first lookup (they register themselves)
BUILTIN_MODULES = (
    "quadpend.controllers.lqr",
    "quadpend.controllers.mpc",
    "quadpend.controllers.output_mpc",
    "quadpend.controllers.adaptive_mpc",
    "quadpend.controllers.nmpc",
    "quadpend.controllers.external",
)
_DOTTED = re.compile(r"^[A-Za-z]\w*(\.[A-Za-z]\w*)*$")  # no part may start with "_"
_NAME = re.compile(r"^[A-Za-z][\w.\-]*$")
MAX_TYPE_LENGTH = 200


@dataclass(frozen=True)
class Entry:
    """A registered controller: its ``name``, its ``config`` schema and its ``factory``
    ``(config, DesignContext) -> Controller`` (a function, or a class with that constructor)."""

    name: str
    config: type[ControllerConfig]
    factory: Callable[[Any, Any], Any]


REGISTRY: dict[str, Entry] = {}
_builtins_loaded = False
_entry_points_loaded = False
_entry_point_errors: dict[str, str] = {}  # entry-point name -> why it could not be used


class UnknownControllerError(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


def register(name: str | None = None, *, config: type[ControllerConfig]):
    """Decorator registering a controller factory or class under ``name`` (default
    ``"<module>:<qualname>"``) with its ``config`` schema (a :class:`ControllerConfig` subclass)."""
    if not (isinstance(config, type) and issubclass(config, ControllerConfig)):
        raise TypeError(f"config must be a quadpend ControllerConfig subclass, got {config!r}")
    if name is not None and not (isinstance(name, str) and len(name) <= 100 and _NAME.fullmatch(name)):
        raise ValueError(
            f"controller name {name!r}: letters, digits, '_', '.', '-', starting with a letter "
            "(':' is for package.module:Class references)"
        )
    _load_builtins()  # a shipped name is taken whatever the import order

    def decorate(obj):
        if not callable(obj):
            raise TypeError(f"@register decorates a class or a factory function, got {obj!r}")
        key = name or f"{obj.__module__}:{obj.__qualname__}"
        old = REGISTRY.get(key)
        if old is not None and not _same_definition(old.factory, obj):
            raise ValueError(f"controller {key!r} is already registered by {old.factory.__module__}")
        REGISTRY[key] = Entry(key, config, obj)
        return obj

    return decorate


def _same_definition(a, b) -> bool:
    """A module imported twice (e.g. run as a script and imported) re-registers the same definition."""
    return (a.__module__, a.__qualname__) == (b.__module__, b.__qualname__)


def _load_builtins() -> None:
    global _builtins_loaded
    if not _builtins_loaded:
        _builtins_loaded = True
        for mod in BUILTIN_MODULES:
            importlib.import_module(mod)


def entry_of(obj) -> Entry | None:
    """The entry whose factory is ``obj`` (a registered class or function), or None."""
    return next((e for e in REGISTRY.values() if e.factory is obj), None)


def _stdlib_folders() -> tuple[str, ...]:
    """The interpreter's standard-library folders (``sysconfig``'s stdlib and platstdlib, resolved),
    and the installed-package folders that may sit inside them (a venv's site-packages is inside its
    platstdlib) to tell them apart."""
    import sysconfig

    paths = sysconfig.get_paths()
    return tuple(os.path.realpath(paths[k]) for k in ("stdlib", "platstdlib") if paths.get(k))


def _site_folders() -> tuple[str, ...]:
    import site
    import sysconfig

    paths = sysconfig.get_paths()
    found = [paths.get(k) for k in ("purelib", "platlib")]
    try:
        found += [*site.getsitepackages(), site.getusersitepackages()]
    except AttributeError:  # (an embedded interpreter without site's helpers)
        pass
    return tuple(os.path.realpath(p) for p in found if p)


def _inside(path: str, folder: str) -> bool:
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def _in_stdlib(top: str) -> bool:
    """The top-level module or package ``top`` would be imported from the standard library: a
    built-in module, or one found in the interpreter's stdlib folders (not their site-packages).
    Decided by where the module lives, not by a list of names (``sys.stdlib_module_names`` leaves out
    packages such as CPython's own ``test``, whose import runs a test suite). Found without importing it."""
    if top in sys.builtin_module_names:
        return True
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError):
        return False
    if spec is None:
        return False
    where = list(spec.submodule_search_locations or []) or ([spec.origin] if spec.origin else [])
    if not where or spec.origin in ("built-in", "frozen"):
        return spec.origin in ("built-in", "frozen")
    stdlib, site_dirs = _stdlib_folders(), _site_folders()
    for w in where:
        real = os.path.realpath(w)
        if any(_inside(real, s) for s in site_dirs):
            continue
        if any(_inside(real, d) for d in stdlib):
            return True
    return False


def _in_current_folder_only(top: str) -> bool:
    """The top-level package ``top`` would be imported from the current folder, which is on the path
    only because of ``python -m``/``-c`` (not through PYTHONPATH)."""
    spec = importlib.util.find_spec(top)
    if spec is None:
        return False
    # the folder it is imported from: a package's parent folder, a single module's own folder (a module
    # in a subfolder of the current folder, on PYTHONPATH, is not imported from the current folder)
    locations = list(spec.submodule_search_locations or [])
    if locations:
        root = os.path.dirname(os.path.realpath(locations[0]))
    elif spec.origin and os.path.isabs(spec.origin):
        root = os.path.dirname(os.path.realpath(spec.origin))
    else:
        return False  # built in or frozen
    cwd = os.path.realpath(os.getcwd())
    if root != cwd:
        return False
    declared = [os.path.realpath(p) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    return cwd not in declared


#: what ``QUADPEND_IMPORT_CONTROLLERS`` may say (case and surrounding blanks aside)
_OFF, _ON = ("0", "false", "no", "off"), ("1", "true", "yes", "on", "")


def imports_allowed() -> bool:
    """Whether ``package.module:Class`` names may import their module: ``QUADPEND_IMPORT_CONTROLLERS``
    unset or 1/true/yes/on; 0/false/no/off turn it off; anything else is refused (an
    :class:`UnknownControllerError`): a misspelt "off" must not leave imports on."""
    raw = os.environ.get("QUADPEND_IMPORT_CONTROLLERS", "1")
    v = raw.strip().lower()
    if v in _OFF:
        return False
    if v in _ON:
        return True
    raise UnknownControllerError(
        f"QUADPEND_IMPORT_CONTROLLERS={raw[:40]!r}: say 0/false/no/off (imports off) or 1/true/yes/on"
    )


def import_object(ref: str, what: str = "controller") -> tuple[Any, Any]:
    """``package.module:Name`` -> (the module, the object it names or None), imported under the rules
    of the module docstring (no standard library, no part starting with ``_``, not from the current
    folder only, not when ``QUADPEND_IMPORT_CONTROLLERS=0``); :class:`UnknownControllerError` says why
    not. ``what`` names the thing in the messages (a ``controller``, a ``policy``)."""
    mod_name, _, attr = ref.partition(":")
    if not (_DOTTED.fullmatch(mod_name) and _DOTTED.fullmatch(attr)):
        raise UnknownControllerError(f"{what} {ref!r}: expected package.module:Name (no part starting with '_')")
    top = mod_name.split(".")[0]
    if top in sys.stdlib_module_names or _in_stdlib(top):
        plural = {"policy": "policies"}.get(what, f"{what}s")
        raise UnknownControllerError(f"{what} {ref!r}: standard-library modules are not {plural}")
    if mod_name not in sys.modules:
        if not imports_allowed():
            raise UnknownControllerError(
                f"{what} {ref!r}: importing controller modules is off "
                "(QUADPEND_IMPORT_CONTROLLERS=0); use a registered or entry-point name"
            )
        try:
            local = _in_current_folder_only(top)
        except Exception:  # noqa: BLE001 - a broken package surfaces on import below
            local = False
        if local:
            raise UnknownControllerError(
                f"{what} {ref!r}: {top!r} would be imported from the current folder; "
                "put its folder on PYTHONPATH or install it"
            )
    try:
        module = importlib.import_module(mod_name)
    except ImportError as e:
        raise UnknownControllerError(
            f"{what} {ref!r}: cannot import {mod_name!r} ({e}); is it installed or on PYTHONPATH?"
        ) from None
    except Exception as e:  # noqa: BLE001 - a module that fails on import (SyntaxError, its own errors)
        raise UnknownControllerError(
            f"{what} {ref!r}: importing {mod_name!r} failed: {type(e).__name__}: {e}"
        ) from None
    obj: Any = module
    for part in attr.split("."):
        obj = getattr(obj, part, None)
    return module, obj


def _import_ref(ref: str) -> Entry:
    """``package.module:Name`` -> the entry registered for that object (importing the module)."""
    mod_name, _, attr = ref.partition(":")
    module, obj = import_object(ref)
    entry = REGISTRY.get(ref) or (entry_of(obj) if obj is not None else None)
    if entry is None:
        # what the module does register (by the attribute a reference would name), for a misspelt class
        here = sorted(n for n, v in vars(module).items() if not n.startswith("_") and entry_of(v) is not None)
        hint = (
            f"; registered there: {', '.join(here)}{did_you_mean(attr, here)}"
            if here
            else "; it registers no controller"
        )
        raise UnknownControllerError(
            f"controller {ref!r}: {'no such name' if obj is None else 'not registered'} in {mod_name}{hint} "
            "(decorate a controller with @quadpend.register(config=...))"
        )
    return entry


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in REGISTRY:
            continue
        try:  # one broken distribution must not hide the others
            obj = ep.load()
        except Exception as e:  # noqa: BLE001
            _entry_point_errors[ep.name] = f"its entry point {ep.value!r} failed to load: {type(e).__name__}: {e}"
            continue
        entry = entry_of(obj)
        if entry is None:
            _entry_point_errors[ep.name] = f"its entry point {ep.value!r} is not a registered controller"
        elif ep.name not in REGISTRY:
            REGISTRY[ep.name] = Entry(ep.name, entry.config, entry.factory)


def get(name: str) -> Entry:
    """The entry of a controller ``type`` (see the module docstring for the lookup order)."""
    _load_builtins()
    if len(name) > MAX_TYPE_LENGTH:
        raise UnknownControllerError(f"controller type {name[:40]!r}... is longer than {MAX_TYPE_LENGTH} characters")
    if name in REGISTRY:
        return REGISTRY[name]
    if ":" in name:
        return _import_ref(name)
    _load_entry_points()
    if name in REGISTRY:
        return REGISTRY[name]
    if name in _entry_point_errors:
        raise UnknownControllerError(f"controller {name!r}: {_entry_point_errors[name]}")
    raise UnknownControllerError(
        f"unknown controller {name!r}{did_you_mean(name, available())}; available: {', '.join(available())} "
        "(or package.module:Class of a registered controller)"
    )


def available() -> list[str]:
    """Names of the registered controllers (shipped ones and entry points)."""
    _load_builtins()
    _load_entry_points()
    return sorted(REGISTRY)


def entry_for_config(cfg: ControllerConfig) -> Entry:
    """The entry a config belongs to: by its ``type``, or (empty type) by its class."""
    if cfg.type:
        return get(cfg.type)
    _load_builtins()
    matches = [e for e in REGISTRY.values() if e.config is type(cfg)]
    if len(matches) != 1:
        raise UnknownControllerError(
            f"{type(cfg).__name__} has no type and is registered "
            f"{'by ' + ', '.join(e.name for e in matches) if matches else 'nowhere'}"
        )
    return matches[0]


def validate(data: Any) -> ControllerConfig:
    """A scenario's ``controller:`` mapping (or a config object) as its registered config, ``type`` filled in."""
    if isinstance(data, ControllerConfig):
        entry = entry_for_config(data)
        if not isinstance(data, entry.config):
            raise ValueError(f"controller {entry.name!r} takes a {entry.config.__name__}, got {type(data).__name__}")
        return data if data.type else data.model_copy(update={"type": entry.name})
    if not isinstance(data, dict) or not data.get("type"):
        raise ValueError(f"controller needs a 'type'; available: {', '.join(available())}")
    if not isinstance(data["type"], str):
        raise ValueError("controller.type must be a string")
    try:
        entry = get(data["type"])
    except UnknownControllerError as e:
        raise ValueError(str(e)) from None
    return entry.config.model_validate(data)


def build(cfg: ControllerConfig, ctx) -> Any:
    """The controller of a config, designed in the :class:`~quadpend.controllers.design.context.DesignContext` ``ctx``."""
    return entry_for_config(cfg).factory(cfg, ctx)


__all__ = [
    "ENTRY_POINT_GROUP",
    "REGISTRY",
    "ControllerConfig",
    "Entry",
    "UnknownControllerError",
    "available",
    "build",
    "get",
    "import_object",
    "register",
    "validate",
]
