"""JSON Schema of the YAML files a user writes (scenario, sweep spec, robustness spec), exported from
the pydantic models that validate them, so an editor can complete and check keys::

    quadpend schema scenario > scenario.schema.json
    # then, first line of a scenario:   # yaml-language-server: $schema=scenario.schema.json

The shipped copies live in ``schemas/`` (``python -m quadpend.apps.schema --write``; a test checks
they are current and validates every shipped YAML file against them with ``jsonschema``).

The models are the one definition: what the schema says is what the loader checks. The schema is a
little looser where the loader checks more than JSON Schema can say (a duration that is a whole
number of control periods, a recording rate that divides the physics rate, a controller type that
is ``package.module:Class``).
"""

from __future__ import annotations

import copy
import json
import sys
from typing import Any

#: the files a user writes, by the name ``quadpend schema KIND`` takes
KINDS = ("scenario", "sweep", "robustness", "bench")
SCHEMA_DRAFT = "https://json-schema.org/draft/2020-12/schema"


def _controller_schema() -> dict[str, Any]:
    """``controller:`` as one of the shipped controllers' configs, each tagged by its ``type``, or
    a plug-in named ``package.module:Class`` (its fields are checked by its own config when loaded).
    Only the shipped ones: what a process registered besides (a user's ``@quadpend.register``) does
    not change the schema."""
    from quadpend.controllers import registry

    registry.get("lqr")  # (the shipped controllers register themselves on the first lookup)
    variants = []
    for name, entry in sorted(registry.REGISTRY.items()):
        if not getattr(entry.factory, "__module__", "").startswith("quadpend."):
            continue
        s = copy.deepcopy(entry.config.model_json_schema(ref_template="#/$defs/{model}"))
        member_defs = s.pop("$defs", {})
        s["properties"]["type"] = {"const": name, "description": f"the registered controller {name!r}"}
        s["required"] = sorted(set(s.get("required", [])) | {"type"})
        s["title"] = name
        variants.append((s, member_defs))
    plugin = {
        "title": "a plug-in controller",
        "type": "object",
        "required": ["type"],
        "properties": {
            "type": {
                "type": "string",
                "pattern": r"^[A-Za-z]\w*(\.[A-Za-z]\w*)*:[A-Za-z]\w*$",
                "description": "package.module:Class of a controller registered with "
                "@quadpend.register (its own config checks its fields)",
            }
        },
        "additionalProperties": True,
    }
    defs: dict[str, Any] = {}
    for _, member_defs in variants:
        defs.update(member_defs)
    return {"oneOf": [v for v, _ in variants] + [plugin], "$defs": defs}


def _named_keys(schema: dict, layout_names: tuple[str, ...], fields: tuple[str, ...]) -> None:
    """Mappings keyed by state names (``x0``, ``constraints``, ...): their keys listed, for completion."""
    for f in fields:
        prop = schema.get("properties", {}).get(f)
        if prop is not None:
            prop["propertyNames"] = {"enum": list(layout_names)}


def scenario_schema() -> dict[str, Any]:
    from quadpend.core.layout import STATES
    from quadpend.sim.scenario import Scenario

    s = Scenario.model_json_schema(ref_template="#/$defs/{model}")
    ctrl = _controller_schema()
    s.setdefault("$defs", {}).update(ctrl.pop("$defs"))
    s["properties"]["controller"] = {**ctrl, "description": Scenario.model_fields["controller"].description}
    _named_keys(s, STATES.names, ("x0", "constraints"))
    term = s["$defs"].get("Termination", {})
    _named_keys(term, STATES.names, ("max_abs",))
    return s


def sweep_schema() -> dict[str, Any]:
    from quadpend.apps.sweep import SweepSpec

    s = SweepSpec.model_json_schema(ref_template="#/$defs/{model}")
    scn = scenario_schema()
    s.setdefault("$defs", {}).update(scn.pop("$defs"))
    s["$defs"]["Scenario"] = scn
    s["properties"]["base"] = {
        "description": "a shipped scenario name, a path (relative to the spec), or a scenario",
        "anyOf": [{"type": "string"}, {"$ref": "#/$defs/Scenario"}],
    }
    return s


def robustness_schema() -> dict[str, Any]:
    from quadpend.apps.robustness import RobustnessSpec

    s = RobustnessSpec.model_json_schema(ref_template="#/$defs/{model}")
    scn = scenario_schema()
    s.setdefault("$defs", {}).update(scn.pop("$defs"))
    s["$defs"]["Scenario"] = scn
    if "base" in s["properties"]:
        s["properties"]["base"] = {
            "description": "a shipped scenario name, a path, or a scenario",
            "anyOf": [{"type": "string"}, {"$ref": "#/$defs/Scenario"}],
        }
    return s


def bench_schema() -> dict[str, Any]:
    from quadpend.apps.bench.suite import Suite

    s = Suite.model_json_schema(ref_template="#/$defs/{model}")
    scn = scenario_schema()
    s.setdefault("$defs", {}).update(scn.pop("$defs"))
    s["$defs"]["Scenario"] = scn
    base = {
        "description": "a shipped scenario name, a path (relative to the suite), or a scenario",
        "anyOf": [{"type": "string"}, {"$ref": "#/$defs/Scenario"}],
    }
    s["$defs"]["TaskSpec"]["properties"]["base"] = base
    s["$defs"]["CellSpec"]["properties"]["base"] = {**base, "anyOf": [*base["anyOf"], {"type": "null"}]}
    return s


def json_schema(kind: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a ``kind`` of file (:data:`KINDS`)."""
    if kind not in KINDS:
        raise ValueError(f"unknown schema {kind!r}; known: {', '.join(KINDS)}")
    s = {
        "scenario": scenario_schema,
        "sweep": sweep_schema,
        "robustness": robustness_schema,
        "bench": bench_schema,
    }[kind]()
    return {
        "$schema": SCHEMA_DRAFT,
        "$id": f"https://quadpend.invalid/schemas/{kind}.schema.json",
        "title": f"quadpend {kind}",
        **{k: v for k, v in s.items() if k != "title"},
    }


def render(kind: str) -> str:
    """The schema as the text ``quadpend schema KIND`` prints and ``schemas/`` ships."""
    return json.dumps(json_schema(kind), indent=1, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m quadpend.apps.schema", description="write the shipped schemas")
    ap.add_argument("--write", action="store_true", help="rewrite schemas/*.schema.json")
    a = ap.parse_args(argv)
    if a.write:
        from quadpend.core import fsio
        from quadpend.core.paths import schemas_dir

        folder = fsio.out_folder(schemas_dir())
        for kind in KINDS:
            fsio.write_text(folder / f"{kind}.schema.json", render(kind))
            print(f"wrote {folder / f'{kind}.schema.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
