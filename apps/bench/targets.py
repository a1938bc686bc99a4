"""What ``quadpend bench`` can score, and how a target becomes a cell's controller (or policy).

A TARGET on the command line is, tried in this order (``LABEL=TARGET`` names it in the scorecard):

- a scenario file (``.yaml``/``.yml``): its ``controller:`` section, on every task;
- ``package.module:Name`` of a registered controller class: ``{type: package.module:Name}`` with its
  config's defaults;
- ``package.module:function`` of anything else callable: a *policy*, ``f(observation, info) ->
  action``, run through :func:`quadpend.envs.evaluate` (actions in [-1, 1], or newtons);
- a registered name (shipped, or an installed entry point): the suite's design of that name for each
  cell (the suite's reference tuning), else ``{type: name}``.

Imports follow the controller registry's rules (no standard library, nothing found only in the
current folder, none with ``QUADPEND_IMPORT_CONTROLLERS=0``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from quadpend.controllers import registry
from quadpend.core.suggest import did_you_mean

#: a target's label: letters, digits and _ . - : (as in a module reference), at most 100
_LABEL = re.compile(r"[A-Za-z0-9][\w.:\-]{0,99}")
#: most targets one bench scores
MAX_TARGETS = 32
Kind = Literal["shipped", "controller", "scenario", "policy"]


@dataclass(frozen=True)
class Target:
    """One scored thing: its ``label`` in the scorecard, what was asked (``spec``), its ``kind``, and
    the controller mapping it runs (``shipped``: None, the suite's design per cell) or the policy
    reference (``policy``) with the policy's ``actions`` convention."""

    label: str
    spec: str
    kind: Kind
    controller: dict[str, Any] | None = None
    policy: str | None = None
    actions: str = "scaled"
    extra: dict[str, Any] = field(default_factory=dict)

    def controller_for(self, designs: dict[str, dict]) -> dict[str, Any] | None:
        """The controller mapping this target runs in a cell with these ``designs`` (None: a policy)."""
        if self.kind == "policy":
            return None
        if self.kind == "shipped":
            return dict(designs.get(self.spec) or {"type": self.spec})
        assert self.controller is not None
        return dict(self.controller)

    def describe(self) -> dict[str, Any]:
        """What the scorecard records about the target."""
        d: dict[str, Any] = {"label": self.label, "target": self.spec, "kind": self.kind}
        if self.kind == "policy":
            d["actions"] = self.actions
        elif self.controller is not None:
            d["controller"] = self.controller
        return d


class TargetError(ValueError):
    """A target that cannot be scored (one line; the CLI exits 2)."""


def parse_targets(args: list[str], actions: str = "scaled") -> list[Target]:
    """The targets of the command line, in order; repeated labels are refused (each names one row)."""
    if not args:
        raise TargetError(
            "give at least one target (a controller name, module:Class, a scenario file or module:function)"
        )
    if len(args) > MAX_TARGETS:
        raise TargetError(f"{len(args)} targets: at most {MAX_TARGETS} per bench")
    out = [parse_target(a, actions) for a in args]
    labels = [t.label for t in out]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise TargetError(f"target label {dup[0]!r} repeats: name them apart with LABEL=TARGET")
    return out


def parse_target(arg: str, actions: str = "scaled") -> Target:
    """One target (see the module docstring)."""
    label, eq, spec = arg.partition("=")
    if not eq:
        label, spec = "", arg
    spec = spec.strip()
    if not spec or len(spec) > registry.MAX_TYPE_LENGTH:
        raise TargetError(f"target {arg[:60]!r}: empty or longer than {registry.MAX_TYPE_LENGTH} characters")
    if label and not _LABEL.fullmatch(label):
        raise TargetError(
            f"target label {label[:60]!r}: 1 to 100 letters, digits, _ . - : starting with one of the first two"
        )
    p = Path(spec)
    if p.suffix in (".yaml", ".yml"):
        from quadpend.pipeline import load_scenario
        from quadpend.sim.scenario import read_yaml

        data, _ = read_yaml(p)
        if not isinstance(data, dict) or "controller" not in data:
            raise TargetError(f"target {spec}: the scenario has no controller: section (what would be scored)")
        scn = load_scenario(p)  # a ScenarioError names the file, line and field
        return Target(label or _safe_label(p.stem), spec, "scenario", scn.model_dump(mode="json")["controller"])
    if ":" in spec:
        try:
            entry = registry.get(spec)
        except registry.UnknownControllerError as e:
            if "not registered" not in str(e):
                raise TargetError(str(e).strip("'\"")) from None
            _, obj = registry.import_object(spec, "policy")
            if not callable(obj) or isinstance(obj, type):
                raise TargetError(
                    f"target {spec!r}: neither a registered controller nor a policy function "
                    "(observation, info) -> action"
                ) from None
            if actions not in ("scaled", "newtons"):
                raise TargetError(f"--actions: scaled or newtons, got {actions!r}") from None
            return Target(
                label or spec, spec, "policy", policy=spec, actions=actions, extra={"module": spec.partition(":")[0]}
            )
        # the reference as given: a worker process imports its module from it (a short registered name
        # would be unknown there)
        return Target(label or spec, spec, "controller", {"type": spec}, extra={"module": entry.factory.__module__})
    try:
        registry.get(spec)
    except registry.UnknownControllerError:
        names = registry.available()
        raise TargetError(
            f"target {spec!r}: not a registered controller, a module:Name or a .yaml scenario"
            f"{did_you_mean(spec, names)}; registered: {', '.join(names)}"
        ) from None
    return Target(label or spec, spec, "shipped")


def code_digest(target: Target) -> str:
    """What a run's results depend on beyond its scenario: the quadpend version and the source of the
    module that defines the target's controller or policy (a plug-in edited since the last bench runs
    again instead of being served its old results)."""
    import hashlib
    import sys

    h = hashlib.sha256(quadpend_version().encode())
    module = target.extra.get("module")
    if module is None and target.controller is not None:
        try:
            module = registry.get(str(target.controller.get("type"))).factory.__module__
        except registry.UnknownControllerError:
            module = None
    if module is None and target.kind == "shipped":
        module = registry.get(target.spec).factory.__module__
    mod = sys.modules.get(module) if module else None
    path = getattr(mod, "__file__", None)
    if path:
        try:
            h.update(Path(path).read_bytes())
        except OSError:
            pass
    return h.hexdigest()[:16]


def _safe_label(stem: str) -> str:
    s = re.sub(r"[^\w.\-]", "_", stem)[:100] or "scenario"
    return s if _LABEL.fullmatch(s) else "s" + s[:99]


def quadpend_version() -> str:
    """The installed distribution's version (``0+unknown`` for an uninstalled checkout)."""
    from importlib import metadata

    try:
        return metadata.version("quadpend")
    except metadata.PackageNotFoundError:
        return "0+unknown"
