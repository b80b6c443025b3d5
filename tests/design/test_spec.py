"""The design specification: defaults, validation, YAML."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_drake.design.spec import (
    DesignSpec,
    design_spec_from_dict,
    load_design_spec,
)
from fjr_drake.model.params import ArmParams


def test_default_spec_is_consistent():
    spec = DesignSpec()
    H, D = spec.H_matrix, spec.D_matrix
    assert H.shape == D.shape == (4, 2)
    np.testing.assert_array_equal(H.T @ D, np.zeros((2, 2)))
    assert np.linalg.matrix_rank(D.T @ D) == 2
    assert spec.solver == "clarabel" and spec.rule == "max_lambda_min"
    assert spec.bounds == {"q2": list(spec.q2_range), "dq_max": list(spec.dq_max)}
    assert design_spec_from_dict(spec.to_dict()) == spec


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"H": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]}, "DesignSpec.H"),  # wrong shape
        ({"H": [1.0, 2.0]}, "DesignSpec.H"),  # not a matrix
        ({"D": [[0.0, 0.0], [1.0, 0.0]]}, "DesignSpec.D"),  # wrong number of rows
        (
            {"H": [[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, 0.0]]},
            "H^T D = 0",
        ),  # H^T D != 0 with the default D
        (
            {"D": [[0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [1.0, 1.0]]},
            "D^T D invertible",
        ),  # D^T D singular
        ({"H": [[1.0, 1.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]]}, "full column rank"),
        ({"dq_max": [-1.0, 6.0]}, "DesignSpec.dq_max"),  # negative bound
        ({"dq_max": [6.0]}, "DesignSpec.dq_max"),
        ({"dq_max": [math.inf, 6.0]}, "DesignSpec.dq_max"),
        ({"q2_range": [1.0, 0.0]}, "DesignSpec.q2_range"),
        ({"gamma": -1.0}, "DesignSpec.gamma"),
        ({"gamma": 0.0}, "DesignSpec.gamma"),
        ({"gamma_factor": 1.0}, "DesignSpec.gamma_factor"),
        ({"mass_range": [0.0, 1.2]}, "DesignSpec.mass_range"),
        ({"stiffness_range": [1.2, 0.8]}, "DesignSpec.stiffness_range"),
        ({"solver": "mosek"}, "DesignSpec.solver"),
        ({"rule": "min_trace"}, "DesignSpec.rule"),
        ({"rule": "min_gamma"}, "DesignSpec.gamma"),  # gamma must be None then
        ({"q_floor": 0.0}, "DesignSpec.q_floor"),
        ({"lmi_margin": -1e-6}, "DesignSpec.lmi_margin"),
        ({"n_samples": 100}, "DesignSpec.n_samples"),
        ({"nominal_q2": 4.0}, "DesignSpec.nominal_q2"),
        ({"params": {"m1": -1.0}}, "ArmParams.m1"),
    ],
)
def test_bad_input_raises_value_error(changes, field):
    with pytest.raises(ValueError, match=field.replace("^", r"\^")):
        DesignSpec(**changes)


def test_spec_from_dict_rejects_unknown_fields():
    with pytest.raises(ValueError, match="unknown DesignSpec fields"):
        design_spec_from_dict({"gama": 2.0})


def test_spec_loads_from_yaml_design_section(tmp_path):
    path = tmp_path / "scenario.yaml"
    path.write_text(
        "plant: {whatever: 1}\n"
        "design:\n"
        "  gamma: 2.5\n"
        "  dq_max: [6, 6]\n"
        "  q2_range: [0.0, 1.5707963267948966]\n"
        "  params: {m1: 6.5}\n"
        "  solver: csdp\n"
    )
    spec = load_design_spec(path)
    assert spec.gamma == 2.5 and spec.dq_max == [6.0, 6.0] and spec.solver == "csdp"
    assert spec.params == ArmParams(m1=6.5)
    assert spec.H == DesignSpec().H  # defaults kept for the fields not given

    (tmp_path / "null.yaml").write_text("design:\n  gamma: null\n")
    assert load_design_spec(tmp_path / "null.yaml").gamma is None
    (tmp_path / "bad.yaml").write_text("design:\n  gama: 2.0\n")
    with pytest.raises(ValueError, match="gama"):
        load_design_spec(tmp_path / "bad.yaml")
    (tmp_path / "none.yaml").write_text("plant: {}\n")
    with pytest.raises(ValueError, match="no top-level `design:`"):
        load_design_spec(tmp_path / "none.yaml")
    (tmp_path / "neg.yaml").write_text("design:\n  dq_max: [-1, 2]\n")
    with pytest.raises(ValueError, match=r"DesignSpec\.dq_max"):
        load_design_spec(tmp_path / "neg.yaml")
