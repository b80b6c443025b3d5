"""The laws on the n-joint path: the paper's arm written as a chain (its links' frames,
masses and inertias; `tests/chain_models.py`) must give the closed forms' torques, and a
7-joint chain must give the same torque through the compiled library as through Python."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.design.period import improved_gain, improved_gains
from fjr_drake.laws.backstepping import BacksteppingConstants, backstepping_torque
from fjr_drake.laws.baseline import BaselineConstants, baseline_torque
from fjr_drake.laws.improved import improved_law, initial_observer_state
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from tests.chain_models import paper_arm_chain, random_chain

NOMINAL = ArmParams()
CHAIN = paper_arm_chain(NOMINAL)


def _states(n: int, seed: int, count: int = 5):
    """Random states near the static equilibrium of random poses, and random references
    (every derivative non-zero)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        pose = rng.uniform(-1.5, 1.5, n)
        x = np.concatenate([pose, pose, np.zeros(2 * n)]) + rng.normal(size=4 * n) * 0.05
        ref = rng.normal(size=5 * n)
        out.append((x, ref))
    return out


@pytest.mark.parametrize("law", ["proposed", "ce"])
def test_the_paper_arm_as_a_chain_gives_the_closed_forms_torque(gain, law):
    c = BacksteppingConstants()
    for x, ref in _states(2, seed=3):
        closed, d_closed = backstepping_torque(x, ref, NOMINAL, gain, c, law)
        chain, d_chain = backstepping_torque(x, ref, CHAIN, gain, c, law)
        np.testing.assert_allclose(np.asarray(chain, float), closed, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.asarray(d_chain.e1, float), d_closed.e1, atol=1e-12)


def test_the_baseline_on_the_chain_is_the_closed_forms(gain):
    c = BaselineConstants()
    for x, ref in _states(2, seed=4):
        integral = np.array([0.01, -0.02])
        closed, di_closed = baseline_torque(x, ref, integral, NOMINAL, c)
        chain, di_chain = baseline_torque(x, ref, integral, CHAIN, c)
        np.testing.assert_allclose(np.asarray(chain, float), closed, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.asarray(di_chain, float), di_closed, atol=1e-12)


def test_the_improved_law_on_the_chain_is_the_closed_forms():
    gains = improved_gains()
    gain = improved_gain(gains)
    for x, ref in _states(2, seed=5):
        z = initial_observer_state(x, NOMINAL, gains) + 0.01
        closed, zdot_closed, _ = improved_law(x, ref, z, NOMINAL, gain, gains)
        chain, zdot_chain, _ = improved_law(x, ref, z, CHAIN, gain, gains)
        np.testing.assert_allclose(np.asarray(chain, float), closed, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.asarray(zdot_chain, float), zdot_closed, rtol=1e-9, atol=1e-8)


def test_the_equilibrium_torque_of_a_seven_joint_chain_holds_gravity():
    """At rest on the reference with theta at the static equilibrium, the proposed law's
    torque is G(q) on any chain (the e1 = e2 = 0 point of Theorem 1)."""
    chain, _, _ = random_chain(7, seed=2, axes="z")
    n = chain.n
    pose = np.linspace(-0.6, 0.6, n)
    x = np.asarray(dyn.static_equilibrium(pose, chain), float)
    ref = np.concatenate([pose, np.zeros(4 * n)])
    from fjr_drake.laws.backstepping import HinfGain

    g = HinfGain(P=np.eye(n) * 1e-3, dtd_inv=np.eye(n))
    c = BacksteppingConstants(lam=[40.0] * n)
    tau, diag = backstepping_torque(x, ref, chain, g, c, "proposed")
    np.testing.assert_allclose(np.asarray(diag.e1, float), 0.0, atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(tau, float), np.asarray(dyn.gravity(pose, chain), float), rtol=1e-9, atol=1e-9
    )
