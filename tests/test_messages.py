"""'Did you mean' for what a newcomer misspells: keys, scenario names, controller types, state names,
and a plug-in's class."""

from __future__ import annotations

import pytest

import quadpend
from helpers import cli_in_process, write_yaml


@pytest.mark.parametrize(
    "doc, words",
    [
        ({"timing": {"duraton_s": 1}}, "timing.duraton_s: Extra inputs are not permitted (did you mean 'duration_s'?)"),
        ({"timeing": {}}, "(did you mean 'timing'?)"),
        (
            {"controller": {"type": "mpc", "horizn": 4}},
            "controller.horizn: Extra inputs are not permitted (did you mean 'horizon'?)",
        ),
        ({"controller": {"type": "mcp"}}, "unknown controller 'mcp' (did you mean 'mpc'?)"),
        ({"disturbances": [{"type": "wind", "forc_N": {"x": 1}, "windows": [[0, 1]]}]}, "(did you mean 'force_N'?)"),
        ({"faults": [{"type": "rotor_loss", "rotor": 1, "efectiveness": 0.5}]}, "(did you mean 'effectiveness'?)"),
        ({"x0": {"rdt": 0.1}}, "unknown state 'rdt' (did you mean 'rdot'?)"),
        ({"constraints": {"Beta": 0.5}}, "(did you mean 'beta'?)"),
        ({"timing": {"qqqqqqq": 1}}, "Extra inputs are not permitted"),
    ],
)
def test_a_misspelt_key_or_name_suggests_the_right_one(doc, words):
    with pytest.raises(quadpend.ScenarioError) as e:
        quadpend.simulate(doc)
    assert words in str(e.value), str(e.value)
    if "qqqq" in str(doc):
        assert "did you mean" not in str(e.value)  # nothing close: no guess


def test_a_misspelt_shipped_name_and_sweep_key(tmp_path, capsys):
    p = cli_in_process(capsys, "run", "lqr_hovr")
    assert p.returncode == 2 and "(did you mean 'lqr_hover'?)" in p.stderr
    spec = write_yaml(tmp_path, {"name": "s", "base": "lqr_hover", "gird": {"x0.x": [0.1]}})
    p = cli_in_process(capsys, "sweep", str(spec), "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "(did you mean 'grid'?)" in p.stderr


def test_a_misspelt_class_names_what_the_module_registers(tmp_path, monkeypatch):
    pkg = tmp_path / "mylab_msgs"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "ctrl.py").write_text(
        "import quadpend\n"
        "class C(quadpend.ControllerConfig):\n    pass\n"
        "@quadpend.register(config=C)\nclass MyController:\n"
        "    def __init__(self, cfg, ctx): pass\n    def reset(self): pass\n    def step(self, m, r): pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    with pytest.raises(quadpend.ScenarioError) as e:
        quadpend.simulate({"controller": {"type": "mylab_msgs.ctrl:MyControler"}})
    assert "registered there: MyController (did you mean 'MyController'?)" in str(e.value), str(e.value)
