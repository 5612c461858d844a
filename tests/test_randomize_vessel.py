"""A randomisation spec applied to an identified vessel says where it replaces what identification found."""

import json
from pathlib import Path

import pytest

from asvctl.errors import AsvctlWarning
from asvctl.randomize import load_randomization, overridden

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "randomize.json"


def test_a_spec_around_the_roboat_on_an_identified_boat_is_named(tmp_path):
    boat = json.loads((ROOT / "examples" / "heavy-boat.json").read_text())
    boat.update(actuation_delay=4, dq22=23.5)  # what identification found on this boat
    (tmp_path / "boat.json").write_text(json.dumps(boat))
    with pytest.warns(AsvctlWarning) as caught:
        spec = load_randomization(SPEC, tmp_path / "boat.json")
    lines = [str(w.message) for w in caught]
    assert len(lines) == 2
    assert any("set actuation_delay in [0, 1] leaves out the vessel file's actuation_delay = 4: 75% of the episodes"
               in line for line in lines)
    assert any("set dq22 in [0, 6] leaves out the vessel file's dq22 = 23.5" in line for line in lines)
    assert overridden(spec, ROOT / "examples" / "heavy-boat.json") == []  # its effects lie inside the ranges
