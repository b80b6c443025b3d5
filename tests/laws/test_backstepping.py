"""The backstepping laws as pure functions (no simulation)."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.laws.backstepping import (
    LAWS,
    BacksteppingConstants,
    backstepping_torque,
)
from fjr_drake.laws.baseline import (
    BaselineConstants,
)
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams

NOMINAL = ArmParams()


def test_batched_torque_equals_single(gain):
    rng = np.random.default_rng(5)
    x = (
        dyn.static_equilibrium(np.array([0.4, 0.9]), NOMINAL)[:, None]
        + rng.normal(size=(8, 7)) * 0.05
    )
    ref = rng.normal(size=(10, 7))
    for law, c in (
        ("proposed", BacksteppingConstants()),
        ("paper_robust", BacksteppingConstants.paper_robust_defaults()),
    ):
        batch, _ = backstepping_torque(x, ref, NOMINAL, gain, c, law)
        for k in range(7):
            single, _ = backstepping_torque(x[:, k], ref[:, k], NOMINAL, gain, c, law)
            np.testing.assert_allclose(batch[:, k], single, rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("law", LAWS)
def test_equilibrium_torque_holds_gravity(gain, law):
    """At rest on the reference with theta at the static equilibrium, the CE laws give G(q)."""
    pose = np.array([0.3, -0.7])
    x = dyn.static_equilibrium(pose, NOMINAL)
    ref = np.concatenate([pose, np.zeros(8)])
    c = (
        BacksteppingConstants.paper_robust_defaults()
        if law == "paper_robust"
        else BacksteppingConstants()
    )
    tau, diag = backstepping_torque(x, ref, NOMINAL, gain, c, law)
    np.testing.assert_allclose(diag.e1, 0.0, atol=1e-12)
    if law != "paper_robust":
        np.testing.assert_allclose(tau, dyn.gravity(pose, NOMINAL), rtol=1e-10)
    else:  # III.C as written has no model term: zero error gives zero torque
        np.testing.assert_allclose(tau, 0.0, atol=1e-9)


def test_robust_terms_change_the_combined_law(gain):
    x = dyn.static_equilibrium(np.array([0.3, 0.2]), NOMINAL) + 0.01
    ref = np.concatenate([[0.3, 0.2], np.zeros(8)])
    combined, _ = backstepping_torque(x, ref, NOMINAL, gain, BacksteppingConstants())
    ce, _ = backstepping_torque(x, ref, NOMINAL, gain, BacksteppingConstants(), "ce")
    assert np.max(np.abs(combined - ce)) > 1e-3


def test_bad_constants_raise():
    with pytest.raises(ValueError, match="variant"):
        BacksteppingConstants(variant="bogus")
    with pytest.raises(ValueError, match="law must be one of"):
        backstepping_torque(np.zeros(8), np.zeros(10), NOMINAL, None, BacksteppingConstants(), "x")
    with pytest.raises(ValueError, match="alpha1"):
        BacksteppingConstants(alpha1=-1.0)
    with pytest.raises(ValueError, match="lam"):
        BacksteppingConstants(lam=[1.0])
    with pytest.raises(ValueError, match="omega"):
        BaselineConstants(omega=0.0)
