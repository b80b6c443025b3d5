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


def test_nominal_yaml_is_what_fjr_paper_runs_for_its_nominal_case():
    """scenarios/nominal.yaml, key by key, is the scenario of `fjr paper`'s
    `proposed_nominal` run (it used to keep old simulator settings and the deprecated
    `variant: combined`, and gave other numbers, 2.7x slower)."""
    from fjr_drake.scenario.scenario import PAPER_CONTROLLERS, paper_cases
    from fjr_drake.sim.arm import resolve_scenario

    path = ROOT / "scenarios" / "nominal.yaml"
    case = next(
        s
        for s in paper_cases(resolve_scenario(Scenario()), PAPER_CONTROLLERS)
        if s.label == "proposed_nominal"
    )
    assert dump_scenario(load_scenario(path)) == dump_scenario(case)
    assert "variant" not in path.read_text()


def test_scenario_json_loads_back_as_the_same_scenario(tmp_path):
    """`scenario_json` (fjr paper's scenario.json) keeps every key, the simulator's too."""
    from fjr_drake.scenario.scenario import scenario_json

    scenario = Scenario(controller="baseline", t_end=1.5)
    scenario.simulator.accuracy = 1e-6
    path = tmp_path / "scenario.json"
    path.write_text(scenario_json(scenario))
    assert dump_scenario(load_scenario(path)) == dump_scenario(scenario)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("t_ned: 1.0\n", "s.yaml:1: unknown key 't_ned'; did you mean 't_end'?"),
        ("plant:\n  mas: 1.2\n", "s.yaml:2: unknown key 'plant.mas'; did you mean 'mass'?"),
        (
            "simulator:\n  acuracy: 1.0e-5\n",
            "s.yaml:2: unknown key 'simulator.acuracy'; did you mean 'accuracy'?",
        ),
        ("xyzzy: 1\n", "s.yaml:1: unknown key 'xyzzy'; the keys there: name, controller, "),
    ],
)
def test_an_unknown_key_is_named_with_the_closest_known_one(tmp_path, text, message):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as error:
        load_scenario(path)
    assert str(error.value).startswith(f"{tmp_path}/{message}")


def test_an_unknown_key_of_an_uncertainty_file_is_named_with_the_closest_one(tmp_path):
    from fjr_drake.scenario.uncertainty import load_uncertainty

    path = tmp_path / "u.yaml"
    path.write_text("mass: !Uniform {min: 0.8, max: 1.2}\nstifness: 1.0\n")
    with pytest.raises(
        ValueError, match=r"u.yaml:2: unknown key 'stifness'; did you mean 'stiffness'\?"
    ):
        load_uncertainty(path)
