"""The certificate: (19) at the vertices and (9) in the box, checked apart from the solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from fjr_drake.design.certificate import adversarial_search, hji_eigenvalues, sample_states, verify
from fjr_drake.design.polytope import (
    build_vertices,
    vertex_matrix,
)
from fjr_drake.errors import VerificationError
from fjr_drake.model.dynamics import coriolis_matrix, mass_matrix, stiffness_matrix

RNG_SEED = 20240611


def test_vertex_lmis_hold_at_returned_p(design, max_eig):
    spec = design.spec
    P, Q = design.P, design.Q
    np.testing.assert_array_equal(P, P.T)
    np.testing.assert_array_equal(Q, Q.T)
    assert np.linalg.eigvalsh(P)[0] > 0
    np.testing.assert_allclose(P @ Q, np.eye(2), atol=1e-12)
    assert np.linalg.eigvalsh(Q)[0] >= spec.q_floor
    mu = 1 / design.gamma**2
    for v in build_vertices(spec):
        assert max_eig(vertex_matrix(Q, mu, v.M, v.C, v.K, spec.H_matrix, spec.D_matrix)) <= (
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


def test_adversarial_check_catches_what_the_sampling_misses(design):
    """At a gamma just below what P certifies, (9) fails in a thin region near a corner of
    the speed box: 10,020 sampled states miss it, the local optimiser finds it."""
    spec = design.spec
    where, state = adversarial_search(design.P, design.gamma, spec, n_starts=8, seed=1)
    x = {
        "q2": np.array([state["q2"]]),
        "dq": np.array([[state["dq1"], state["dq2"]]]),
        "mass_factor": np.array([1.0]),
        "stiffness_factor": np.array([1.0]),
    }
    # the gamma at which (9) at that state has largest eigenvalue +1e-3
    gamma = brentq(lambda g: hji_eigenvalues(design.P, g, spec, x)[0] - 1e-3, 0.1, design.gamma)
    sampled = hji_eigenvalues(design.P, gamma, spec, sample_states(spec, spec.n_samples, 0))
    assert sampled.max() < 0.0  # the sampling would accept this P at this gamma
    found, at = adversarial_search(design.P, gamma, spec, n_starts=8, seed=0)
    assert found > 0.0, at  # the adversarial check does not
    assert where < 0.0  # and at the design's own gamma it finds no violation


def test_verify_runs_the_adversarial_check(design):
    c = design.certificate
    assert c.adversarial_starts == design.spec.adversarial_starts > 0
    assert c.adversarial_eig >= c.worst_sampled_eig  # it starts from the worst samples
    assert c.adversarial_eig < 0.0
