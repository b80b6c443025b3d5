"""The n-joint H-infinity design (`design.sampled`): the LMIs imposed at sampled states,
checked here independently of the design's own batched code, one state at a time with the
rigid-body model and (9) as written (`design.polytope.hji_matrix`)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from fjr_drake.design.polytope import hji_matrix
from fjr_drake.design.sampled import SampledDesign, SampledSpec, solve_sampled_design
from fjr_drake.errors import InfeasibleDesign
from fjr_drake.model import rigid_body as rb
from tests.chain_models import random_chain


@pytest.fixture(scope="module")
def chain():
    arm, _, _ = random_chain(3, seed=7, axes="z")
    return dataclasses.replace(arm, stiffness=np.array([2000.0, 1500.0, 800.0]))


@pytest.fixture(scope="module")
def design(chain):
    M = np.asarray(rb.mass_matrix(np.zeros(3), chain), float)
    spec = SampledSpec(
        params=chain,
        h=200.0 * M,
        d=np.asarray(chain.stiffness, float),
        q_range=np.tile([-1.5, 1.5], (3, 1)),
        dq_max=np.array([3.0, 3.0, 3.0]),
        mass_range=(0.8, 1.2),
        stiffness_range=(0.8, 1.2),
        n_samples=2000,
    )
    return solve_sampled_design(spec)


def _worst_of_9(design, chain, states):
    spec = design.spec
    worst = -np.inf
    for q, dq, f, k in states:
        M = f * np.asarray(rb.mass_matrix(q, chain), float)
        C = f * np.asarray(rb.coriolis_matrix(q, dq, chain), float)
        K = k * np.diag(np.asarray(chain.stiffness, float))
        X = hji_matrix(design.P, design.gamma, M, C, K, spec.H, spec.D, f, k)
        worst = max(worst, float(np.max(np.linalg.eigvalsh(X))))
    return worst / design.scale**2


def test_the_design_holds_9_at_fresh_states_of_its_box(design, chain):
    assert design.worst_sampled < 0.0 and design.adversarial < 0.0
    rng = np.random.default_rng(123)  # not the design's streams
    states = []
    for _ in range(300):
        q = rng.uniform(-1.5, 1.5, 3)
        dq = rng.choice([-3.0, 3.0], 3)  # the speed box's corners: (9) is worst there
        states.append((q, dq, rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.2)))
    assert _worst_of_9(design, chain, states) < 0.0
    assert design.gamma == pytest.approx(2.0 * design.gamma_min)


def test_far_outside_the_speed_box_9_fails(design, chain):
    """The certificate is for its box: at speeds far beyond it, (9) is violated (so the
    check above is not vacuous)."""
    rng = np.random.default_rng(5)
    states = [
        (rng.uniform(-1.5, 1.5, 3), rng.choice([-1.0, 1.0], 3) * 3000.0, 1.0, 1.0)
        for _ in range(50)
    ]
    assert _worst_of_9(design, chain, states) > 0.0


def test_the_design_round_trips_through_its_file(design, chain):
    again = SampledDesign.from_dict(json.loads(design.to_json()), chain)
    np.testing.assert_allclose(again.P, design.P, rtol=1e-15)
    assert again.gamma == design.gamma and again.worst_sampled == design.worst_sampled


def test_a_gamma_below_the_smallest_feasible_is_refused_naming_the_key(design, chain):
    spec = dataclasses.replace(design.spec, gamma=0.5 * design.gamma_min)
    with pytest.raises(InfeasibleDesign, match=r"raise design\.gamma above"):
        solve_sampled_design(spec)
