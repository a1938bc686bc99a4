"""The JSON Schema of the YAML files (``quadpend schema``): shipped and current, and checked by an
independent validator (``jsonschema``) against every shipped file, with a misspelt key refused."""

from __future__ import annotations

import json

import jsonschema
import pytest
import yaml

from helpers import REPO, cli_in_process
from quadpend.apps.schema import KINDS, json_schema, render

FOLDERS = {"scenario": "scenarios", "sweep": "sweeps", "robustness": "robustness", "bench": "bench"}


@pytest.mark.parametrize("kind", KINDS)
def test_the_shipped_schema_is_what_the_cli_prints(kind, capsys):
    p = cli_in_process(capsys, "schema", kind)
    assert p.returncode == 0 and p.stdout == render(kind)
    assert (REPO / "schemas" / f"{kind}.schema.json").read_text() == p.stdout, (
        "schemas/ is stale: python -m quadpend.apps.schema --write"
    )
    jsonschema.Draft202012Validator.check_schema(json.loads(p.stdout))


@pytest.mark.parametrize("kind", KINDS)
def test_every_shipped_file_validates_and_a_misspelt_key_does_not(kind):
    v = jsonschema.Draft202012Validator(json_schema(kind))
    files = sorted((REPO / FOLDERS[kind]).rglob("*.yaml"))
    assert files
    for f in files:
        data = yaml.safe_load(f.read_text())
        assert not list(v.iter_errors(data)), (f, next(iter(v.iter_errors(data))).message)
        misspelt = {**data, "descripton": "x"}
        assert list(v.iter_errors(misspelt)), f


@pytest.mark.parametrize(
    "doc, valid",
    [
        ({"timing": {"duraton_s": 3}}, False),
        ({"controller": {"type": "lqr", "horizn": 3}}, False),
        ({"controller": {"type": "mpc", "horizon": 3}}, True),
        ({"controller": {"type": "nosuch"}}, False),
        ({"controller": {"type": "mylab.ctrl:MyController", "gain": 2}}, True),
        ({"x0": {"xx": 0.1}}, False),
        ({"x0": {"x": 0.1, "r": 0.01}}, True),
        ({"sensors": {"noise_std": -1.0}}, False),
        ({"disturbances": [{"type": "wind", "force_N": {"x": 0.1}, "windows": [[1, 2]]}]}, True),
        ({"disturbances": [{"type": "wnd"}]}, False),
    ],
)
def test_the_schema_agrees_with_the_loader(doc, valid):
    """Where JSON Schema can say it, the schema accepts what the loader accepts and refuses what it refuses."""
    from quadpend.sim.scenario import ScenarioError, scenario_from_dict

    schema_ok = not list(jsonschema.Draft202012Validator(json_schema("scenario")).iter_errors(doc))
    try:
        scenario_from_dict(doc)
        loader_ok = True
    except ScenarioError:
        loader_ok = False
    if doc.get("controller", {}).get("type", "").count(":"):
        loader_ok = True  # (the plug-in module does not exist here: the loader would import it)
    assert schema_ok == valid == loader_ok
