"""Tests of the H-infinity design, fjr_drake/lmi.py: the vertex LMIs (19) and inequality (9).

The claims checked: the LMIs hold at the vertices of the returned design; (9)
holds at random states of the box; the vertex conditions cover the box (the
matrix of (19) is multi-affine); Drake and cvxpy agree; infeasible and bad
specifications are refused; the stored default design is reproducible.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fjr_drake import cli, lmi
from fjr_drake.dynamics import coriolis_matrix, mass_matrix, stiffness_matrix
from fjr_drake.lmi import (
    DEFAULT_DESIGN_PATH,
    DesignSpec,
    InfeasibleDesign,
    LmiDesign,
    SolverStatusError,
    VerificationError,
    build_vertices,
    default_design,
    design_spec_from_dict,
    hji_eigenvalues,
    hji_matrix,
    load_design_spec,
    make_vertex,
    parameter_box,
    sample_states,
    solve_design,
    solve_design_cvxpy,
    state_matrices,
    verify,
    vertex_matrix,
)
from fjr_drake.params import ArmParams

REPO = Path(__file__).resolve().parents[1]
RNG_SEED = 20240611


@pytest.fixture(scope="module")
def design() -> LmiDesign:
    return solve_design(DesignSpec())


def _max_eig(X) -> float:
    return float(np.linalg.eigvalsh(X)[..., -1].max())


# --------------------------------------------------------------------------
# Specification
# --------------------------------------------------------------------------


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


# --------------------------------------------------------------------------
# Vertices and the multi-affine claim
# --------------------------------------------------------------------------


def test_default_vertex_set_is_the_8_corners():
    spec = DesignSpec()
    p = spec.params
    vertices = build_vertices(spec)
    assert len(vertices) == 8
    h_amp = p.m2 * p.l1 * p.lc2  # |h| <= m2 l1 lc2 (NOTES.md item 7)
    a_max, b_max = h_amp * spec.dq_max[0], h_amp * spec.dq_max[1]
    expected = set(itertools.product((-1.0, 1.0), (-a_max, a_max), (-b_max, b_max)))
    got = {(v.cos_q2, v.a, v.b) for v in vertices}
    assert {tuple(round(x, 12) for x in e) for e in expected} == {
        tuple(round(x, 12) for x in g) for g in got
    }
    for v in vertices:
        q2 = 0.0 if v.cos_q2 > 0 else math.pi
        np.testing.assert_allclose(v.M, mass_matrix(np.array([0.0, q2]), p), atol=1e-15)
        np.testing.assert_allclose(v.C, [[-v.b, -(v.a + v.b)], [v.a, 0.0]], atol=1e-15)
        np.testing.assert_array_equal(v.K, stiffness_matrix(p))


@pytest.mark.parametrize(
    ("q2_range", "cos_rng", "sin_max"),
    [
        ((-math.pi, math.pi), (-1.0, 1.0), 1.0),
        ((0.0, math.pi / 2), (math.cos(math.pi / 2), 1.0), 1.0),
        ((0.2, 1.0), (math.cos(1.0), math.cos(0.2)), math.sin(1.0)),
        ((2.0, 4.0), (-1.0, max(math.cos(2.0), math.cos(4.0))), max(math.sin(2.0), -math.sin(4.0))),
        ((0.0, 0.0), (1.0, 1.0), 0.0),
    ],
)
def test_cos_and_sin_ranges(q2_range, cos_rng, sin_max):
    np.testing.assert_allclose(lmi.cos_range(q2_range), cos_rng, atol=1e-15)
    assert lmi.max_abs_sin(q2_range) == pytest.approx(sin_max, abs=1e-15)
    q2 = np.linspace(*q2_range, 2001)
    assert np.all(np.cos(q2) >= cos_rng[0] - 1e-15) and np.all(np.cos(q2) <= cos_rng[1] + 1e-15)
    assert np.max(np.abs(np.sin(q2))) <= sin_max + 1e-15


def test_vertex_count_follows_the_box():
    assert len(build_vertices(DesignSpec(q2_range=[0.0, math.pi / 2]))) == 8
    assert len(build_vertices(DesignSpec(mass_range=[0.8, 1.2]))) == 16
    assert len(build_vertices(DesignSpec(dq_max=[0.0, 0.0]))) == 2
    vs = build_vertices(DesignSpec(stiffness_range=[0.8, 1.2]))
    assert len(vs) == 8 and all(v.stiffness_factor == 0.8 for v in vs)  # worst case k_min


def test_physical_states_lie_in_the_parameter_box():
    spec = DesignSpec(mass_range=[0.8, 1.2])
    box = parameter_box(spec)
    s = sample_states(spec, 20_000, RNG_SEED)
    for q2, dq, f in zip(s["q2"][:500], s["dq"][:500], s["mass_factor"][:500], strict=True):
        C = coriolis_matrix(np.array([0.0, q2]), dq, spec.params.perturbed(mass=f))
        a, b = C[1, 0], -C[0, 0]  # C = [[-b, -(a+b)], [a, 0]] with a = h dq1, b = h dq2
        assert box["a"][0] - 1e-12 <= a <= box["a"][1] + 1e-12
        assert box["b"][0] - 1e-12 <= b <= box["b"][1] + 1e-12
        assert box["cos_q2"][0] <= math.cos(q2) <= box["cos_q2"][1]


def _interpolate(box, corner_value, point):
    """Multilinear interpolation of corner values; point maps names to values in the box."""
    names = list(box)
    total = 0.0
    weight_sum = 0.0
    for ends in itertools.product((0, 1), repeat=len(names)):
        w = 1.0
        corner = {}
        for name, e in zip(names, ends, strict=True):
            lo, hi = box[name]
            t = 0.0 if hi == lo else (point[name] - lo) / (hi - lo)
            w *= t if e else 1.0 - t
            corner[name] = hi if e else lo
        assert w >= -1e-15
        weight_sum += w
        total = total + w * corner_value(corner)
    assert weight_sum == pytest.approx(1.0, abs=1e-12)
    return total


def test_vertex_matrix_is_multi_affine_so_corners_cover_the_box(design):
    spec = DesignSpec(mass_range=[0.8, 1.2])
    box = parameter_box(spec)
    H, D = spec.H_matrix, spec.D_matrix
    rng = np.random.default_rng(RNG_SEED)
    k = spec.stiffness_range[0]

    def at(point, Q, mu):
        v = make_vertex(
            spec.params, point["cos_q2"], point["a"], point["b"], point["mass_factor"], k
        )
        return vertex_matrix(Q, mu, v.M, v.C, v.K, H, D)

    for _ in range(200):
        point = {name: rng.uniform(*box[name]) for name in box}
        X = rng.normal(size=(2, 2))
        Q, mu = X @ X.T + 0.1 * np.eye(2), rng.uniform(0.0, 1.0)
        exact = at(point, Q, mu)
        interp = _interpolate(box, lambda c, Q=Q, mu=mu: at(c, Q, mu), point)
        np.testing.assert_allclose(exact, interp, rtol=0, atol=1e-12 * np.abs(exact).max())

    # Hence, at the solved Q, lambda_max inside the (default) box <= max over its corners.
    box = parameter_box(design.spec)
    mu = 1.0 / design.gamma**2
    corner_max = max(
        _max_eig(vertex_matrix(design.Q, mu, v.M, v.C, v.K, H, D)) for v in design.vertices
    )
    inside = [
        _max_eig(at({**{n: rng.uniform(*box[n]) for n in box}, "mass_factor": 1.0}, design.Q, mu))
        for _ in range(2000)
    ]
    assert max(inside) <= corner_max + 1e-12
    assert corner_max <= -design.spec.lmi_margin * (1 - 1e-3)


def test_interpolation_check_is_not_vacuous():
    """(9) itself (with M^-1) is not multi-affine in cos q2: the same check fails on it."""
    spec = DesignSpec()
    P = np.array([[2.0, 0.3], [0.3, 1.0]])
    box = {"cos_q2": (-1.0, 1.0)}

    def hji(point):
        v = make_vertex(spec.params, point["cos_q2"], 0.5, 0.2)
        return hji_matrix(P, 2.0, v.M, v.C, v.K, spec.H_matrix, spec.D_matrix)

    exact = hji({"cos_q2": 0.3})
    interp = _interpolate(box, hji, {"cos_q2": 0.3})
    assert np.abs(exact - interp).max() > 1e-3 * np.abs(exact).max()


def test_mass_factor_scales_m_and_c():
    p = ArmParams()
    for q2 in (0.0, 0.7, 2.5):
        assert lmi.mass_scaling_holds(p, np.array([0.3, q2]), 1.2)
        assert lmi.mass_scaling_holds(p, np.array([0.3, q2]), 0.8)


def test_state_matrices_match_dynamics():
    p = ArmParams()
    rng = np.random.default_rng(RNG_SEED)
    q2 = rng.uniform(-math.pi, math.pi, 20)
    dq = rng.uniform(-5, 5, (20, 2))
    M, C, K = state_matrices(q2, dq, p, 1.1, 0.9)
    for i in range(20):
        q = np.array([0.0, q2[i]])
        pert = p.perturbed(mass=1.1, stiffness=0.9)
        np.testing.assert_allclose(M[i], mass_matrix(q, pert), rtol=1e-14)
        np.testing.assert_allclose(C[i], coriolis_matrix(q, dq[i], pert), rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(K[i], stiffness_matrix(pert), rtol=1e-14)


def test_schur_form_is_the_transformed_inequality_9():
    """M Q (9) Q M = W + M Q H^T H Q M, the Schur complement of the block matrix (18)."""
    spec = DesignSpec()
    rng = np.random.default_rng(RNG_SEED)
    H, D = spec.H_matrix, spec.D_matrix
    for _ in range(20):
        X = rng.normal(size=(2, 2))
        Q = X @ X.T + 0.2 * np.eye(2)
        P = np.linalg.inv(Q)
        gamma = rng.uniform(0.9, 5.0)
        M, C, K = state_matrices(rng.uniform(-3, 3, 1), rng.uniform(-8, 8, (1, 2)), spec.params)
        M, C, K = M[0], C[0], K[0]
        lhs = M @ Q @ hji_matrix(P, gamma, M, C, K, H, D) @ Q @ M
        V = vertex_matrix(Q, 1 / gamma**2, M, C, K, H, D)
        schur = V[:2, :2] + V[:2, 2:] @ V[2:, :2]  # W - B (-I)^-1 B^T
        np.testing.assert_allclose(lhs, schur, rtol=1e-9, atol=1e-9 * np.abs(schur).max())


# --------------------------------------------------------------------------
# Feasibility of the returned design
# --------------------------------------------------------------------------


def test_vertex_lmis_hold_at_returned_p(design):
    spec = design.spec
    P, Q = design.P, design.Q
    np.testing.assert_array_equal(P, P.T)
    np.testing.assert_array_equal(Q, Q.T)
    assert np.linalg.eigvalsh(P)[0] > 0
    np.testing.assert_allclose(P @ Q, np.eye(2), atol=1e-12)
    assert np.linalg.eigvalsh(Q)[0] >= spec.q_floor
    mu = 1 / design.gamma**2
    for v in build_vertices(spec):
        assert _max_eig(vertex_matrix(Q, mu, v.M, v.C, v.K, spec.H_matrix, spec.D_matrix)) <= (
            -spec.lmi_margin * (1 - 1e-3)
        )
    c = design.certificate
    assert c.max_vertex_eig <= spec.tol and c.worst_sampled_eig <= spec.tol
    assert c.n_samples >= 10_000 and c.n_states > c.n_samples
    assert design.status == "solved" and "Solved" in design.solver_status


def test_inequality_9_holds_at_random_states_in_the_box(design):
    spec = design.spec
    states = sample_states(spec, 3000, seed=RNG_SEED)  # a different seed from the design's
    eigs = hji_eigenvalues(design.P, design.gamma, spec, states)
    assert np.all(eigs <= spec.tol), eigs.max()
    # The same at a few states, one at a time, straight from the dynamics functions.
    H, D, P = spec.H_matrix, spec.D_matrix, design.P
    for q2, dq in zip(states["q2"][:25], states["dq"][:25], strict=True):
        q = np.array([1.0, q2])  # q1 does not enter M or C
        M, C, K = (
            mass_matrix(q, spec.params),
            coriolis_matrix(q, dq, spec.params),
            stiffness_matrix(spec.params),
        )
        A, B1, B2 = -np.linalg.solve(M, C), -np.linalg.inv(M), np.linalg.solve(M, K)
        lhs = (
            P @ A
            + A.T @ P
            + P @ B1 @ B1.T @ P / design.gamma**2
            + H.T @ H
            - P @ B2 @ np.linalg.inv(D.T @ D) @ B2.T @ P
        )
        assert np.linalg.eigvalsh(lhs)[-1] <= spec.tol


def test_margin_outside_the_velocity_box_is_reported(design, record_property, capsys):
    """Outside |dq| <= dq_max nothing is certified: report what (9) gives there."""
    spec = design.spec
    report = {}
    for scale in (1.5, 3.0, 10.0):
        q2 = np.linspace(-math.pi, math.pi, 73)
        n = q2.size
        states = {
            "q2": np.repeat(q2, 4),
            "dq": np.tile(
                scale * np.array(spec.dq_max) * np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]),
                (n, 1),
            ),
            "mass_factor": np.ones(4 * n),
            "stiffness_factor": np.ones(4 * n),
        }
        worst = float(hji_eigenvalues(design.P, design.gamma, spec, states).max())
        assert math.isfinite(worst)
        report[f"{scale:g}x dq_max"] = worst
        record_property(f"max_eig_9_at_{scale:g}x_dq_max", worst)
    with capsys.disabled():
        print(f"\n[info] max eigenvalue of (9) outside the velocity box: {report}")


def test_verify_rejects_a_bad_p(design):
    spec = design.spec
    with pytest.raises(VerificationError, match="vertex LMI"):
        verify(np.linalg.inv(10 * design.Q), 10 * design.Q, design.gamma, spec)
    with pytest.raises(VerificationError, match="positive definite"):
        verify(-design.P, -design.Q, design.gamma, spec)
    with pytest.raises(VerificationError, match="inverse"):
        verify(2 * design.P, design.Q, design.gamma, spec)


def test_solver_status_other_than_solved_is_refused(monkeypatch):
    def fake(spec, vertices, stage):
        return lmi._StageResult("failed", "kIterationLimit", None, None, 0.0)

    monkeypatch.setitem(lmi._BACKENDS, "drake", fake)
    with pytest.raises(SolverStatusError, match="kIterationLimit"):
        solve_design(DesignSpec())


# --------------------------------------------------------------------------
# Selection rules
# --------------------------------------------------------------------------


def test_gain_falls_as_gamma_grows_and_stays_bounded():
    gains = [solve_design(DesignSpec(gamma=g)).gain_norm for g in (0.9, 1.2, 2.0, 5.0)]
    assert all(a > b for a, b in itertools.pairwise(gains))
    assert gains[-1] > 0.5 * gains[-2]  # flattens out: no gain for free beyond ~3 gamma_min


def test_gamma_chosen_as_a_factor_of_the_smallest(design):
    d = solve_design(DesignSpec(gamma=None, gamma_factor=2.0))
    assert d.gamma == pytest.approx(2.0 * d.gamma_min, rel=1e-12)
    assert d.gamma_min == pytest.approx(design.gamma_min, rel=1e-6)
    assert lmi.weight_gamma_bound(d.spec) <= d.gamma_min


def test_min_gamma_rule_respects_the_gain_bound(design):
    spec = DesignSpec(rule="min_gamma", gamma=None, gain_bound=0.1)
    d = solve_design(spec)
    assert d.gain_norm_max <= spec.gain_bound
    q2 = np.linspace(*spec.q2_range, 2001)
    assert np.linalg.norm(d.gain_at(q2), ord=2, axis=(-2, -1)).max() <= spec.gain_bound
    assert d.gamma_min <= d.gamma < design.gamma
    looser = solve_design(dataclasses.replace(spec, gain_bound=0.3))
    assert looser.gamma < d.gamma  # a looser gain bound buys a smaller gamma


# --------------------------------------------------------------------------
# Drake and cvxpy (and the other solvers) agree
# --------------------------------------------------------------------------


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
    assert c.gamma == pytest.approx(d.gamma, rel=1e-6)
    assert c.gamma_min == pytest.approx(d.gamma_min, rel=1e-6)
    np.testing.assert_allclose(c.P, d.P, rtol=0, atol=1e-4 * np.abs(d.P).max())


@pytest.mark.parametrize("solver", ["scs", "csdp"])
def test_other_drake_solvers_agree(design, solver):
    d = solve_design(dataclasses.replace(design.spec, solver=solver))
    assert d.solver == solver and d.status == "solved"
    assert d.gamma == design.gamma
    np.testing.assert_allclose(d.P, design.P, rtol=0, atol=1e-4 * np.abs(design.P).max())


# --------------------------------------------------------------------------
# Infeasible specifications
# --------------------------------------------------------------------------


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


# --------------------------------------------------------------------------
# The result, the stored design and the command line
# --------------------------------------------------------------------------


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


def test_make_default_design_script_reproduces_the_file(tmp_path):
    out = tmp_path / "default_design.json"
    subprocess.run(
        [sys.executable, str(REPO / "scripts" / "make_default_design.py"), "--out", str(out)],
        check=True,
        capture_output=True,
        text=True,
    )
    new, stored = LmiDesign.load(out), LmiDesign.load(DEFAULT_DESIGN_PATH)
    assert new.spec == stored.spec and new.gamma == stored.gamma
    np.testing.assert_allclose(new.P, stored.P, rtol=1e-6)


def _fjr_command() -> list[str]:
    exe = shutil.which("fjr")
    return [exe] if exe else [sys.executable, "-m", "fjr_drake.cli"]


def test_fjr_lmi_command_writes_the_design(tmp_path):
    out = tmp_path / "tmp" / "design.json"
    start = time.perf_counter()
    run = subprocess.run(
        [*_fjr_command(), "lmi", "--out", str(out)], capture_output=True, text=True, check=False
    )
    elapsed = time.perf_counter() - start
    assert run.returncode == 0, run.stderr
    assert elapsed < 5.0
    data = json.loads(out.read_text())
    for key in (
        "P",
        "Q",
        "gamma",
        "H",
        "D",
        "bounds",
        "vertices",
        "solver",
        "status",
        "certificate",
    ):
        assert key in data
    assert set(data["bounds"]) == {"q2", "dq_max"}
    assert data["status"] == "solved"
    for word in ("gamma", "gain", "solver", "certificate"):
        assert word in run.stdout


def test_cli_lmi_with_scenario_and_gamma(tmp_path, capsys):
    scenario = tmp_path / "s.yaml"
    scenario.write_text("design:\n  dq_max: [6, 6]\n  solver: csdp\n")
    out = tmp_path / "d.json"
    assert cli.main(["lmi", "--scenario", str(scenario), "--gamma", "3", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["gamma"] == 3.0 and data["solver"] == "csdp"
    assert data["bounds"]["dq_max"] == [6.0, 6.0]
    assert cli.main(["lmi", "--gamma", "0.5", "--out", str(tmp_path / "x.json")]) == 1
    assert "InfeasibleDesign" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
    assert cli.main(["lmi", "--scenario", str(tmp_path / "missing.yaml"), "--out", str(out)]) == 2


def test_tradeoff_script_smoke(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    run = subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "lmi_tradeoff.py"),
            "--quick",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr
    png = tmp_path / "lmi_tradeoff.png"
    assert png.is_file() and png.stat().st_size > 10_000
    rows = json.loads((tmp_path / "lmi_tradeoff.json").read_text())
    assert len(rows) >= 3
    gains = [r["gain_norm"] for r in sorted(rows, key=lambda r: r["gamma"])]
    assert all(a >= b for a, b in itertools.pairwise(gains))
    assert (tmp_path / "lmi_tradeoff.csv").is_file()
