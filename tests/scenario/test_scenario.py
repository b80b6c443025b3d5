"""Scenarios: YAML round trip, validation, the shipped files."""

from __future__ import annotations

from pathlib import Path

import pytest

from fjr_drake.scenario.scenario import Scenario, dump_scenario, load_scenario

ROOT = Path(__file__).resolve().parents[2]


SCENARIO_FILES = sorted(
    p.name for p in (ROOT / "scenarios").glob("*.yaml") if not p.name.startswith("uncertainty")
)


def test_scenario_yaml_round_trip_and_validation(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(dump_scenario(Scenario()))
    assert dump_scenario(load_scenario(path)) == dump_scenario(Scenario())
    path.write_text("plant:\n  stiffness: -0.8\n")
    with pytest.raises(ValueError, match=r"plant\.stiffness"):
        load_scenario(path)
    path.write_text("t_end: soon\n")
    with pytest.raises(ValueError, match="t_end"):
        load_scenario(path)
    path.write_text("disturbance:\n  shape: triangle\n")
    with pytest.raises(ValueError, match=r"disturbance\.shape"):
        load_scenario(path)


@pytest.mark.parametrize("name", SCENARIO_FILES)
def test_shipped_scenarios_load(name):
    load_scenario(ROOT / "scenarios" / name)


def test_the_improved_section_round_trips_and_is_checked(tmp_path):
    from fjr_drake.laws.improved import ImprovedConstants
    from fjr_drake.scenario.scenario import CONTROLLERS, PAPER_CONTROLLERS

    assert "improved" in CONTROLLERS and "improved" in PAPER_CONTROLLERS
    sc = Scenario(controller="improved", improved=ImprovedConstants(alpha_ratio=0.3))
    path = tmp_path / "s.yaml"
    path.write_text(dump_scenario(sc))
    back = load_scenario(path)
    assert back.controller == "improved" and back.improved.alpha_ratio == 0.3
    path.write_text("controller: improved\nimproved:\n  rho: -1.0\n")
    with pytest.raises(ValueError, match=r"improved\.rho"):
        load_scenario(path)
    path.write_text("improved:\n  gain: 3.0\n")
    with pytest.raises(ValueError, match="gain"):
        load_scenario(path)
