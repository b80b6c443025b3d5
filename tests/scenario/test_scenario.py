"""Scenarios: YAML round trip, validation, the shipped files."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from fjr_drake.errors import InputFileError
from fjr_drake.scenario.scenario import Scenario, dump_scenario, load_scenario
from fjr_drake.scenario.yamlfile import MAX_INPUT_BYTES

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


def _leaves(data: dict, prefix: tuple = ()):
    for key, value in data.items():
        if isinstance(value, dict):
            yield from _leaves(value, (*prefix, key))
        else:
            yield (*prefix, key), value


@pytest.mark.parametrize("name", SCENARIO_FILES)
def test_shipped_scenarios_load_as_written(name, tmp_path):
    """Every value a shipped file gives is the loaded scenario's (a key the loader dropped
    or misread fails here), and the loaded scenario survives its own YAML."""
    path = ROOT / "scenarios" / name
    scenario = load_scenario(path)
    data = yaml.safe_load(path.read_text())
    checked = 0
    for keys, value in _leaves(data):
        if keys == ("backstepping", "variant"):
            assert scenario.backstepping.variant == ""  # folded into controller
            continue
        loaded = scenario
        for key in keys:  # a mapping field (arm.weld) by its keys
            loaded = loaded[key] if isinstance(loaded, dict) else getattr(loaded, key)
        if isinstance(value, list) and not all(isinstance(v, str) for v in value):
            loaded = np.asarray(loaded, dtype=float).tolist()
        elif isinstance(value, list):  # names (arm.joints), compared as they are
            loaded = list(loaded)
        assert loaded == value, f"{name}: {'.'.join(keys)} is {loaded!r}, the file says {value!r}"
        checked += 1
    assert checked >= 2  # every shipped file gives at least two values
    again = tmp_path / name
    again.write_text(dump_scenario(scenario))
    assert dump_scenario(load_scenario(again)) == dump_scenario(scenario)


BAD_FIELDS = {
    "divergence_bound: .nan\n": r"divergence_bound must be a finite bound > 0",
    "divergence_bound: -1\n": r"divergence_bound must be a finite bound > 0",
    "max_wall_s: -1\n": r"max_wall_s must be a finite budget > 0 s",
    "max_wall_s: .nan\n": r"max_wall_s must be a finite budget > 0 s",
    "max_wall_s: .inf\n": r"max_wall_s must be a finite budget > 0 s",
    "simulator: {accuracy: .nan}\n": r"simulator\.accuracy must be finite and > 0",
    "simulator: {accuracy: 0.0}\n": r"simulator\.accuracy must be finite and > 0",
    "simulator: {max_step_size: -0.001}\n": r"simulator\.max_step_size must be finite and > 0",
    "simulator: {integration_scheme: bogus}\n": (
        r"simulator\.integration_scheme must be one of Drake's .*runge_kutta3.*; got 'bogus'"
    ),
    "simulator: {target_realtime_rate: -1.0}\n": r"simulator\.target_realtime_rate",
}


@pytest.mark.parametrize("text", sorted(BAD_FIELDS))
def test_every_field_is_validated_with_its_key(tmp_path, text):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(InputFileError, match=BAD_FIELDS[text]) as err:
        load_scenario(path)
    assert str(err.value).startswith(f"{path}: ") and "\n" not in str(err.value)


def test_every_drake_scheme_is_accepted(tmp_path):
    from pydrake.systems.analysis import GetIntegrationSchemes

    path = tmp_path / "s.yaml"
    for scheme in GetIntegrationSchemes():
        path.write_text(f"simulator: {{integration_scheme: {scheme}}}\n")
        assert load_scenario(path).simulator.integration_scheme == scheme


def test_an_input_file_larger_than_the_limit_is_refused_before_it_is_read(tmp_path):
    path = tmp_path / "huge.yaml"
    entries = ", ".join(["0.1"] * (MAX_INPUT_BYTES // 4))
    path.write_text(f"trajectory:\n  qf: [{entries}]\n")
    start = time.perf_counter()
    with pytest.raises(InputFileError, match=r"huge\.yaml: the scenario file is [\d,]+ bytes"):
        load_scenario(path)
    assert time.perf_counter() - start < 1.0  # refused, not parsed (parsing takes seconds)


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
