"""The design result: JSON, the stored default design."""

from __future__ import annotations

import json

import numpy as np

from fjr_drake.design.result import LmiDesign, default_design
from fjr_drake.design.spec import (
    DesignSpec,
)


def test_json_round_trip(design, tmp_path):
    path = design.save(tmp_path / "d.json")
    data = json.loads(path.read_text())
    for key in ("P", "Q", "gamma", "H", "D", "bounds", "vertices", "solver", "status"):
        assert key in data
    assert data["bounds"] == {"q2": design.spec.q2_range, "dq_max": design.spec.dq_max}
    assert set(data["certificate"]) >= {"max_vertex_eig", "worst_sampled_eig"}
    assert len(data["vertices"]) == 8 and {"M", "C"} <= set(data["vertices"][0])
    back = LmiDesign.load(path)
    np.testing.assert_array_equal(back.P, design.P)
    np.testing.assert_array_equal(back.Q, design.Q)
    np.testing.assert_array_equal(back.gain, design.gain)
    assert back.gamma == design.gamma and back.spec == design.spec
    assert back.certificate == design.certificate
    for a, b in zip(back.vertices, design.vertices, strict=True):
        np.testing.assert_array_equal(a.M, b.M)
        np.testing.assert_array_equal(a.C, b.C)


def test_stored_default_design_is_reproduced(design):
    stored = default_design()
    assert stored.spec == DesignSpec(), (
        "the defaults of DesignSpec changed: run scripts/make_default_design.py"
    )
    assert stored.gamma == design.gamma
    np.testing.assert_allclose(stored.P, design.P, rtol=1e-6)
    np.testing.assert_allclose(stored.gain, design.gain, rtol=1e-6)


def test_default_design_meets_the_controller_brief():
    d = default_design()
    assert 1.5 <= d.gamma / d.gamma_min <= 3.0
    assert np.all((np.abs(d.gain) >= 0.01) & (np.abs(d.gain) <= 0.1)), d.gain
