"""Every scenario error names its line (issue 18, item 7): also those found while building (a preset
typo, a fault on an unmeasured channel), a missing field (reported where its entry starts) and a
controller-type typo (the ``type:`` line, not the section's)."""

import pytest

from quadpend.pipeline import ScenarioError, build
from quadpend.sim.scenario import load_scenario

CASES = [
    ("name: a\nmodel:\n  preset: papr\nx0: {r: 0.01}\n", 3, "model.preset"),
    ("name: b\ncontroller:\n  Q: 10\n  type: lqrr\n", 4, "controller.type"),
    ("name: c\nx0: {r: 0.01}\ndisturbances:\n  - type: wind\n    force_N: {x: 1}\n", 4, "disturbances[0].windows"),
    ("name: d\nfaults:\n  - {type: sensor_freeze, channels: [r]}\n  - type: wind\n", 4, "faults[1]"),
    ("name: e\nx0: {r: 0.01}\nfaults:\n  - {type: sensor_freeze, channels: [omega_x], at_s: 1}\n", 4, "faults[0]"),
    (
        "name: f\nmodel:\n  preset: physical\n  plant_scale:\n    vehicle_mass_kg: 1.2\n    pivot_offset_m: 2\n",
        6,
        "model.plant_scale.pivot_offset_m",
    ),
]


@pytest.mark.parametrize("text, line, field", CASES)
def test_error_names_file_line_and_field(tmp_path, text, line, field):
    p = tmp_path / "s.yaml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as e:
        build(load_scenario(p), str(p))
    assert str(e.value).startswith(f"{p}:{line}: {field}"), str(e.value)
