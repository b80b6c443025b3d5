"""`ArmParams` <-> a plain YAML mapping: the round trip and each field's error."""

from __future__ import annotations

import pytest
import yaml

from fjr_drake.model.params import PARAM_FIELDS, ArmParams


def test_yaml_round_trip():
    params = ArmParams().perturbed(mass=1.3, stiffness=0.7)
    text = yaml.safe_dump(params.to_mapping(), sort_keys=False)
    back = ArmParams.from_mapping(yaml.safe_load(text))
    assert back == params
    assert yaml.safe_dump(back.to_mapping(), sort_keys=False) == text
    assert list(yaml.safe_load(text)) == list(PARAM_FIELDS)


@pytest.mark.parametrize("name", PARAM_FIELDS)
@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ("heavy", "must be a real number, got 'heavy'"),
        ("1e3", r"must be a real number, got .1e3. \(a string; YAML reads 1e3 as text"),
        (True, "must be a real number, got True"),
        ([1.0], r"must be a real number, got \[1.0\]"),
        (None, "must be a real number, got None"),
        (-1.0, "must be >"),
        (float("nan"), "must be finite"),
    ],
)
def test_each_field_is_validated_by_name(name, bad, message):
    mapping = {**ArmParams().to_mapping(), name: bad}
    with pytest.raises(ValueError, match=rf"^arm\.{name} {message}"):
        ArmParams.from_mapping(mapping, where="arm")


def test_unknown_and_missing_keys_are_refused():
    with pytest.raises(ValueError, match=r"unknown key\(s\) mass1"):
        ArmParams.from_mapping({**ArmParams().to_mapping(), "mass1": 2.0})
    with pytest.raises(ValueError, match=r"missing field\(s\) lc2, g"):
        mapping = ArmParams().to_mapping()
        del mapping["lc2"], mapping["g"]
        ArmParams.from_mapping(mapping)
    with pytest.raises(ValueError, match="must be a mapping"):
        ArmParams.from_mapping([1.0, 2.0])


def test_defaults_fill_missing_fields():
    params = ArmParams.from_mapping({"m1": 2.0, "b1": 0}, defaults=ArmParams())
    assert (params.m1, params.b1, params.m2) == (2.0, 0.0, ArmParams().m2)
