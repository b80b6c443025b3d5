"""The polytope, its vertices, and the matrices of (19) and (9)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fjr_drake.design import polytope
from fjr_drake.design.certificate import sample_states
from fjr_drake.design.polytope import (
    build_vertices,
    hji_matrix,
    make_vertex,
    parameter_box,
    state_matrices,
    vertex_matrix,
)
from fjr_drake.design.spec import (
    DesignSpec,
)
from fjr_drake.model.dynamics import coriolis_matrix, mass_matrix, stiffness_matrix
from fjr_drake.model.params import ArmParams

RNG_SEED = 20240611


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


def test_default_vertex_set_is_the_8_corners():
    spec = DesignSpec()
    p = spec.params
    vertices = build_vertices(spec)
    assert len(vertices) == 8
    h_amp = p.m2 * p.l1 * p.lc2  # |h| <= m2 l1 lc2 (docs/paper.md R7)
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
    np.testing.assert_allclose(polytope.cos_range(q2_range), cos_rng, atol=1e-15)
    assert polytope.max_abs_sin(q2_range) == pytest.approx(sin_max, abs=1e-15)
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


def test_vertex_matrix_is_multi_affine_so_corners_cover_the_box(design, max_eig):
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
        max_eig(vertex_matrix(design.Q, mu, v.M, v.C, v.K, H, D)) for v in design.vertices
    )
    inside = [
        max_eig(at({**{n: rng.uniform(*box[n]) for n in box}, "mass_factor": 1.0}, design.Q, mu))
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
        assert polytope.mass_scaling_holds(p, np.array([0.3, q2]), 1.2)
        assert polytope.mass_scaling_holds(p, np.array([0.3, q2]), 0.8)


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


@pytest.mark.parametrize("f, k", [(1.0, 1.0), (1.2, 0.8), (0.8, 1.1)])
def test_schur_form_is_the_transformed_inequality_9(f, k):
    """M Q (9) Q M = W + M Q H^T H Q M, the Schur complement of the block matrix (18),
    also for a true plant (mass x f, stiffness x k) under the nominal u_r."""
    spec = DesignSpec()
    rng = np.random.default_rng(RNG_SEED)
    H, D = spec.H_matrix, spec.D_matrix
    for _ in range(20):
        X = rng.normal(size=(2, 2))
        Q = X @ X.T + 0.2 * np.eye(2)
        P = np.linalg.inv(Q)
        gamma = rng.uniform(0.9, 5.0)
        q2, dq = rng.uniform(-3, 3, 1), rng.uniform(-8, 8, (1, 2))
        M, C, K = (x[0] for x in state_matrices(q2, dq, spec.params, f, k))
        lhs = M @ Q @ hji_matrix(P, gamma, M, C, K, H, D, f, k) @ Q @ M
        V = vertex_matrix(Q, 1 / gamma**2, M, C, K, H, D, f, k)
        schur = V[:2, :2] + V[:2, 2:] @ V[2:, :2]  # W - B (-I)^-1 B^T
        np.testing.assert_allclose(lhs, schur, rtol=1e-9, atol=1e-9 * np.abs(schur).max())


@pytest.mark.parametrize("f, k", [(1.0, 1.0), (1.2, 0.8), (0.8, 1.2), (1.5, 0.9)])
def test_inequality_9_is_the_dissipation_of_the_true_plant_under_the_nominal_u_r(f, k):
    """s^T (9) s = dE/dt + |z|^2 - gamma^2 |w*|^2 for E = s^T P s along (16) of the true
    plant (M = f M_n, K = k K_n), with u_r = -(D^T D)^-1 B2_n^T P s on the nominal model
    and the worst disturbance w* = B1^T P s / gamma^2: the weight rho of the input term
    (`mismatch_factor`) is derived, not assumed."""
    spec = DesignSpec()
    rng = np.random.default_rng(RNG_SEED + 1)
    H, D = spec.H_matrix, spec.D_matrix
    R = D.T @ D
    for _ in range(20):
        X = rng.normal(size=(2, 2))
        P = X @ X.T + 0.3 * np.eye(2)
        gamma = rng.uniform(0.9, 5.0)
        q2, dq = rng.uniform(-3, 3, 1), rng.uniform(-8, 8, (1, 2))
        M, C, K = (x[0] for x in state_matrices(q2, dq, spec.params, f, k))
        Mn, _, Kn = (x[0] for x in state_matrices(q2, dq, spec.params))
        A, B1, B2 = -np.linalg.solve(M, C), -np.linalg.inv(M), np.linalg.solve(M, K)
        B2n = np.linalg.solve(Mn, Kn)
        s = rng.normal(size=2)
        u_r = -np.linalg.solve(R, B2n.T @ P @ s)
        w = B1.T @ P @ s / gamma**2
        z = H @ s + D @ u_r
        dE = 2 * s @ P @ (A @ s + B1 @ w + B2 @ u_r)
        supply = dE + z @ z - gamma**2 * w @ w
        lhs = s @ hji_matrix(P, gamma, M, C, K, H, D, f, k) @ s
        assert lhs == pytest.approx(supply, rel=1e-9, abs=1e-9)


def test_mismatch_factor():
    assert polytope.mismatch_factor() == -1.0  # the paper's (9)
    assert polytope.mismatch_factor(1.2, 0.8) == pytest.approx(1.5**2 - 3.0)
    assert polytope.mismatch_factor(2.0, 1.0) == 0.0  # f = 2 k: no dissipation left


def test_sector_boxes_cover_the_circle_and_lie_closer_to_it():
    """Every q2 lies in an arc whose (cos, sin) box holds (cos q2, sin q2); the boxes' far
    corners are closer to the unit circle than the single box's (radius sqrt 2)."""
    spec = DesignSpec(polytope="sectors", sectors=8)
    edges = polytope.sector_edges(spec)
    radius = []
    for a0, a1 in itertools.pairwise(edges):
        c, s = polytope.cos_range((a0, a1)), polytope.sin_range((a0, a1))
        for q2 in np.linspace(a0, a1, 50):
            assert c[0] - 1e-12 <= math.cos(q2) <= c[1] + 1e-12
            assert s[0] - 1e-12 <= math.sin(q2) <= s[1] + 1e-12
        radius.append(max(math.hypot(x, y) for x in c for y in s))
    assert max(radius) == pytest.approx(math.sqrt(1 + 0.5), rel=1e-9)  # < sqrt 2
    assert len(polytope.build_vertices(spec)) == 8 * 16


def test_sector_vertices_cover_the_states_of_their_arc(max_eig):
    """(19) is multi-affine in (cos q2, sin q2, dq1, dq2): the matrix at a random state
    of an arc is the multilinear interpolation of its 16 corners, so it is below the
    largest corner value (checked at random Q and states)."""
    spec = DesignSpec(polytope="sectors", sectors=8)
    rng = np.random.default_rng(RNG_SEED)
    verts = polytope.build_vertices(spec)
    H, D = spec.H_matrix, spec.D_matrix
    edges = polytope.sector_edges(spec)
    for _ in range(50):
        X = rng.normal(size=(2, 2))
        Q = X @ X.T + 0.1 * np.eye(2)
        j = rng.integers(len(edges) - 1)
        q2 = rng.uniform(edges[j], edges[j + 1])
        dq = rng.uniform(-1, 1, 2) * spec.dq_max
        M, C, K = (x[0] for x in state_matrices(np.array([q2]), dq[None, :], spec.params))
        at_state = max_eig(vertex_matrix(Q, 0.25, M, C, K, H, D))
        corners = max(max_eig(v.matrix(Q, 0.25, H, D)) for v in verts[16 * j : 16 * (j + 1)])
        assert at_state <= corners + 1e-9
