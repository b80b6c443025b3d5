"""The semidefinite programs: selection rules, back ends, solvers, infeasibility."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from fjr_drake.design import polytope, sdp
from fjr_drake.design.sdp import solve_design, solve_design_cvxpy
from fjr_drake.design.spec import (
    DesignSpec,
)
from fjr_drake.errors import InfeasibleDesign, SolverStatusError


def test_solver_status_other_than_solved_is_refused(monkeypatch):
    def fake(spec, vertices, stage, name, fallback=False):
        return sdp._StageResult("failed", "kIterationLimit", None, None, 0.0, name)

    monkeypatch.setitem(sdp._BACKENDS, "drake", fake)
    with pytest.raises(SolverStatusError, match="kIterationLimit"):
        solve_design(DesignSpec())


def test_gain_falls_as_gamma_grows_and_stays_bounded():
    gains = [solve_design(DesignSpec(gamma=g)).gain_norm for g in (0.9, 1.2, 2.0, 5.0)]
    assert all(a > b for a, b in itertools.pairwise(gains))
    assert gains[-1] > 0.5 * gains[-2]  # flattens out: no gain for free beyond ~3 gamma_min


def test_gamma_chosen_as_a_factor_of_the_smallest(design):
    d = solve_design(DesignSpec(gamma=None, gamma_factor=2.0))
    assert d.gamma == pytest.approx(2.0 * d.gamma_min, rel=1e-12)
    assert d.gamma_min == pytest.approx(design.gamma_min, rel=1e-6)
    assert polytope.weight_gamma_bound(d.spec) <= d.gamma_min


def test_min_gamma_rule_respects_the_gain_bound(design):
    spec = DesignSpec(rule="min_gamma", gamma=None, gain_bound=0.1)
    d = solve_design(spec)
    assert d.gain_norm_max <= spec.gain_bound
    q2 = np.linspace(*spec.q2_range, 2001)
    assert np.linalg.norm(d.gain_at(q2), ord=2, axis=(-2, -1)).max() <= spec.gain_bound
    assert d.gamma_min <= d.gamma < design.gamma
    looser = solve_design(dataclasses.replace(spec, gain_bound=0.3))
    assert looser.gamma < d.gamma  # a looser gain bound buys a smaller gamma


@pytest.mark.parametrize(
    "spec",
    [
        DesignSpec(),
        DesignSpec(rule="min_gamma", gamma=None),
        DesignSpec(mass_range=[0.8, 1.2], stiffness_range=[0.8, 1.2]),
    ],
    ids=["default", "min_gamma", "uncertain"],
)
def test_drake_and_cvxpy_agree(spec):
    d = solve_design(spec)
    c = solve_design_cvxpy(spec)
    assert c.backend == "cvxpy" and c.status == "solved"
    # Both solve to 1e-9; the max-lambda_min optimum moves like the square root of
    # the tolerance along its flat direction, so P agrees to ~1e-5 relative.
    if spec.gamma is None:  # chosen by the rule: both back ends must find the same
        assert c.gamma == pytest.approx(d.gamma, rel=1e-6)
    assert c.gamma_min == pytest.approx(d.gamma_min, rel=1e-6)
    assert c.certificate.q_min_eig == pytest.approx(d.certificate.q_min_eig, rel=1e-5)
    np.testing.assert_allclose(c.P, d.P, rtol=0, atol=1e-4 * np.abs(d.P).max())


@pytest.mark.parametrize("solver", ["scs", "csdp"])
def test_other_drake_solvers_agree(design, solver):
    d = solve_design(dataclasses.replace(design.spec, solver=solver))
    assert d.solver == solver and d.status == "solved"
    assert d.gamma == design.gamma
    np.testing.assert_allclose(d.P, design.P, rtol=0, atol=1e-4 * np.abs(design.P).max())


@pytest.mark.parametrize(
    ("changes", "condition", "advice"),
    [
        ({"gamma": 0.5}, "gamma_vs_weights", "increase gamma"),
        ({"q_floor": 0.05, "dq_max": [100.0, 100.0]}, "speed_bounds_vs_floor", "reduce dq_max"),
        ({"q_floor": 0.5}, "floor_vs_weights", "lower q_floor"),
        ({"q_floor": 0.05, "gamma": 0.86}, "gamma_below_minimum", "increase gamma"),
        ({"rule": "min_gamma", "gamma": None, "gain_bound": 0.01}, "gain_bound", "gain_bound"),
    ],
)
def test_infeasible_specification_raises(changes, condition, advice):
    with pytest.raises(InfeasibleDesign) as info:
        solve_design(DesignSpec(**changes))
    assert info.value.condition == condition
    assert advice in str(info.value)


def test_infeasible_through_cvxpy_too():
    with pytest.raises(InfeasibleDesign) as info:
        solve_design_cvxpy(DesignSpec(q_floor=0.05, dq_max=[100.0, 100.0]))
    assert info.value.condition == "speed_bounds_vs_floor"


def _marked(monkeypatch, transform):
    """Wrap the Drake back end: each stage result passes through transform(result, stage,
    solver); returns the list of (solver, stage.maximise) calls."""
    real = sdp._BACKENDS["drake"]
    calls = []

    def wrapped(spec, vertices, stage, name, fallback=False):
        calls.append(name)
        return transform(real(spec, vertices, stage, name, fallback), stage, name)

    monkeypatch.setitem(sdp._BACKENDS, "drake", wrapped)
    return calls


def _final(stage) -> bool:
    return stage.maximise == "t" and stage.mu == pytest.approx(1.0 / DesignSpec().gamma ** 2)


def test_an_almost_solved_answer_is_used_when_its_certificate_holds(monkeypatch):
    reference = solve_design(DesignSpec())

    def almost(r, stage, name):
        return dataclasses.replace(r, outcome="almost") if _final(stage) else r

    calls = _marked(monkeypatch, almost)
    d = solve_design(DesignSpec())
    assert set(calls) == {"clarabel"}  # no other solver was asked
    assert "vertex LMIs hold" in d.solver_status and d.status == "solved"
    np.testing.assert_array_equal(d.P, reference.P)  # the point itself, certified in full


def test_an_almost_solved_answer_that_fails_its_certificate_is_not_used(monkeypatch):
    def wrong(r, stage, name):  # clarabel's final point made infeasible, called almost solved
        if name == "clarabel" and _final(stage):
            return dataclasses.replace(r, outcome="almost", Q=50.0 * r.Q)
        return r

    calls = _marked(monkeypatch, wrong)
    d = solve_design(DesignSpec())
    # refused at the vertices, then the next solver of the fallback solved it
    assert calls.count("csdp") == 1 and d.solver == "csdp"
    assert "clarabel: " in d.solver_status
    assert "rejected: vertex LMI (19) violated" in d.solver_status
    assert d.certificate.max_vertex_eig <= d.spec.tol
    # without the fallback the design refuses
    with pytest.raises(SolverStatusError, match=r"rejected: vertex LMI \(19\) violated"):
        solve_design(DesignSpec(solver_fallback=False))


def test_the_solvers_are_tried_in_order():
    assert sdp.solver_order(DesignSpec()) == ("clarabel", "csdp", "scs")
    assert sdp.solver_order(DesignSpec(solver="scs")) == ("scs", "clarabel", "csdp")
    assert sdp.solver_order(DesignSpec(solver="csdp", solver_fallback=False)) == ("csdp",)
    assert sdp.solver_order(DesignSpec(), "cvxpy") == ("clarabel", "scs")  # no CSDP there
    with pytest.raises(ValueError, match="no 'csdp' interface"):
        solve_design(DesignSpec(solver="csdp"), backend="cvxpy")


def test_solve_p_is_the_designs_p():
    """The searches over a weight solve only P: the program of the design's last stage."""
    spec = DesignSpec.from_weights(h=20.0)
    np.testing.assert_array_equal(sdp.solve_P(spec), solve_design(spec).P)
    with pytest.raises(ValueError, match="fixed gamma"):
        sdp.solve_P(DesignSpec(gamma=None))
