"""Scenarios: YAML round trip, validation, the shipped files."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from fjr_drake.scenario.scenario import Scenario, dump_scenario, load_scenario

ROOT = Path(__file__).resolve().parents[2]


SCENARIO_FILES = sorted(
    p.name for p in (ROOT / "scenarios").glob("*.yaml") if not p.name.startswith("uncertainty")
)
#: Examples with the proposed `arm:` entry (issue 14, `scenario.arm.ArmSpec`), which the
#: loader does not read yet: expected to fail until it does (strict: then drop the mark).
_ARM_NOT_READ = pytest.mark.xfail(
    strict=True, raises=ValueError, reason="the scenario loader does not read arm: yet"
)
SCENARIO_PARAMS = [
    pytest.param(
        name,
        marks=_ARM_NOT_READ
        if "arm" in (yaml.safe_load((ROOT / "scenarios" / name).read_text()) or {})
        else (),
    )
    for name in SCENARIO_FILES
]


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


@pytest.mark.parametrize("name", SCENARIO_PARAMS)
def test_shipped_scenarios_load(name):
    load_scenario(ROOT / "scenarios" / name)
