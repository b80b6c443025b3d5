"""`ArmSpec`, the proposed `arm:` of a scenario: both forms, each field's error, round trips."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from fjr_drake.model.params import PARAM_FIELDS, ArmParams
from fjr_drake.scenario.arm import ArmSpec
from fjr_drake.scenario.scenario import load_scenario, validate

ROOT = Path(__file__).resolve().parents[2]
ACROBOT = "package://drake/examples/acrobot/Acrobot.urdf"
MODEL_FORM = f"""\
model: {ACROBOT}
stiffness: [1400.0, 2000.0]
motor_inertia: [null, 0.1]
damping: [0.2, 0.1]
tip_frame: hand
gravity: [0.0, 0.0, -9.81]
tolerance: 1.0e-05
"""


def _dump(mapping) -> str:
    return yaml.safe_dump(mapping, sort_keys=False, default_flow_style=None)


def test_model_form_round_trip():
    spec = ArmSpec.from_mapping(yaml.safe_load(MODEL_FORM))
    assert spec.is_model_file and spec.motor_inertia == [None, 0.1]
    assert _dump(spec.to_mapping()) == MODEL_FORM
    assert spec.load_options() == dict(
        stiffness=[1400.0, 2000.0],
        motor_inertia=[None, 0.1],
        damping=[0.2, 0.1],
        l2=None,
        tip_frame="hand",
        gravity=[0.0, 0.0, -9.81],
        tolerance=1e-5,
    )


def test_params_form_round_trip_yaml_to_params_to_yaml():
    params = ArmParams().perturbed(mass=1.1, damping=2.0)
    text = _dump(params.to_mapping())
    spec = ArmSpec.from_mapping(yaml.safe_load(text))
    assert not spec.is_model_file
    assert spec.params() == params
    assert _dump(ArmSpec.from_mapping(spec.params().to_mapping()).to_mapping()) == text


def test_empty_spec_is_the_papers_arm():
    assert ArmSpec().params() == ArmParams()
    assert ArmSpec.from_mapping(None).to_mapping() == {}
    assert ArmSpec.from_mapping({}).params() == ArmParams()


def test_drakes_typed_yaml_reads_the_same_spec():
    """A Scenario can hold `arm: ArmSpec` and load it with yaml_load_typed + validate."""
    spec = yaml_load_typed(schema=ArmSpec, data=MODEL_FORM)
    validate(spec)
    assert spec == ArmSpec.from_mapping(yaml.safe_load(MODEL_FORM))
    assert yaml_load_typed(schema=ArmSpec, data=yaml_dump_typed(spec)) == spec
    spec = yaml_load_typed(schema=ArmSpec, data="m1: 2.0\n")
    with pytest.raises(ValueError, match=r"arm: missing field\(s\) m2, l1"):
        validate(spec)


MODEL = {"model": ACROBOT, "stiffness": [1400.0, 2000.0]}


@pytest.mark.parametrize(
    ("mapping", "message"),
    [
        ({"model": 3}, r"arm\.model must be a path or URL \(text\), got 3"),
        (
            {"model": ACROBOT},
            r"arm\.stiffness \[joint 1, joint 2, \.\.\.\] \(one per joint, or one "
            r"value for all\) \(N m/rad\) is required",
        ),
        ({**MODEL, "stiffness": "stiff"}, r"arm\.stiffness must be a list"),
        (
            {**MODEL, "dynamics": "rigid"},
            r"arm\.dynamics must be one of \('auto', 'planar', 'chain'\)",
        ),
        ({**MODEL, "joints": ["a", "a"]}, r"arm\.joints lists a joint twice"),
        (
            {**MODEL, "weld": {"finger": float("nan")}},
            r"arm\.weld\.finger must be a finite position",
        ),
        ({"joints": ["a"]}, r"arm\.joints is for a model file"),
        ({**MODEL, "stiffness": [1400.0, -1.0]}, r"arm\.stiffness\[1\] must be a number, finite"),
        ({**MODEL, "stiffness": [1400.0, "stiff"]}, r"arm\.stiffness\[1\] must be a number"),
        ({**MODEL, "stiffness": [True, 2.0]}, r"arm\.stiffness\[0\] must be a number"),
        ({**MODEL, "motor_inertia": [0.0, 0.1]}, r"arm\.motor_inertia\[0\] must be .* > 0"),
        ({**MODEL, "damping": [0.1, -0.1]}, r"arm\.damping\[1\] must be .* >= 0"),
        ({**MODEL, "damping": [0.1, None]}, r"arm\.damping\[1\] must be a number"),
        ({**MODEL, "gravity": [0.0, -9.81]}, r"arm\.gravity must have 3 entries \[x, y, z\]"),
        ({**MODEL, "gravity": [0.0, 0.0, float("inf")]}, r"arm\.gravity\[2\] must be a number"),
        ({**MODEL, "l2": -1.0}, r"arm\.l2 must be a length > 0"),
        ({**MODEL, "l2": 2.0, "tip_frame": "hand"}, r"arm\.l2 and arm\.tip_frame both"),
        ({**MODEL, "tip_frame": 7}, r"arm\.tip_frame must be a frame's name"),
        ({**MODEL, "tolerance": 0.5}, r"arm\.tolerance must be in \(0, 0\.1\)"),
        ({**MODEL, "m1": 2.0}, r"arm\.m1: with arm\.model the file gives m1"),
        ({**MODEL, "k1": 2.0}, r"arm\.k1: with arm\.model .* stiffness: \[k1, k2\]"),
        ({"stiffness": [1.0, 2.0]}, r"arm\.stiffness is for a model file"),
        ({"tip_frame": "hand"}, r"arm\.tip_frame is for a model file"),
        ({"m1": 2.0}, r"arm: missing field\(s\) m2, l1, l2"),
        ({**ArmParams().to_mapping(), "I2": 0.0}, r"arm\.I2 must be > 0"),
        ({**ArmParams().to_mapping(), "g": "9.81"}, r"arm\.g must be a real number"),
        ({"urdf": ACROBOT}, r"arm: unknown key\(s\) urdf; a model file takes model, stiffness"),
    ],
)
def test_each_field_is_validated(mapping, message):
    with pytest.raises(ValueError, match=message):
        ArmSpec.from_mapping(mapping)


def test_params_of_a_model_spec_need_the_file():
    with pytest.raises(ValueError, match="the parameters come from the file"):
        ArmSpec.from_mapping(MODEL).params()
    with pytest.raises(ValueError, match="there is no file to load"):
        ArmSpec().load_options()


def test_every_armparams_field_is_a_spec_field():
    spec = ArmSpec.from_mapping(ArmParams().to_mapping())
    assert all(getattr(spec, name) == getattr(ArmParams(), name) for name in PARAM_FIELDS)


def test_the_acrobot_scenario_example(tmp_path):
    """scenarios/acrobot_flexible.yaml: its `arm:` is a valid ArmSpec, and the rest of the
    file is a valid scenario without it too."""
    data = yaml.safe_load((ROOT / "scenarios" / "acrobot_flexible.yaml").read_text())
    spec = ArmSpec.from_mapping(data.pop("arm"))
    assert spec.model == ACROBOT and spec.stiffness == [1400.0, 2000.0]
    assert spec.motor_inertia == [0.3, 0.1] and spec.tip_frame == "hand"
    rest = tmp_path / "rest.yaml"
    rest.write_text(yaml.safe_dump(data))
    assert load_scenario(rest).name == "acrobot_flexible"


def test_the_spec_loads_no_multibody():
    """scenario.arm describes a model file without loading it: no pydrake.multibody or
    pydrake.systems (those are for systems/)."""
    code = (
        "import sys, fjr_drake.scenario.arm\n"
        "bad = sorted(m for m in sys.modules if m.startswith(('pydrake.systems', "
        "'pydrake.multibody')))\n"
        "print(bad)\n"
        "sys.exit(1 if bad else 0)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-500:]
