"""The closed loop at rest, linearised by Drake's Linearize, against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.linear import closed_loop_at_rest, linearize_at_rest


@pytest.mark.parametrize("controller", ["proposed", "baseline"])
def test_linearize_matches_central_differences(controller, gain):
    """A and C of the linear model equal central differences of the loop's derivatives and
    of its performance output z, at the settled state. (The robust term e2/(|e2| + eps2)
    has a kink in |e2| at rest, which the differences see as an error growing like
    h |de2/dx| / eps2: measured 0.3 % at h = 1e-6, 3e-5 at 1e-8; so h = 1e-8.)"""
    sc = Scenario(controller=controller)
    pose = (0.0, math.pi / 2)
    model = linearize_at_rest(sc, pose, gain)
    assert model.residual < 1e-9  # the backstepping laws and the baseline hold the pose
    diagram = closed_loop_at_rest(sc, pose, gain)
    context = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(context, np.zeros(2))
    h = 1e-8
    n = model.x0.size
    A = np.zeros((n, n))
    C = np.zeros((model.C.shape[0], n))
    for j in range(n):
        values = []
        for sign in (1, -1):
            x = model.x0.copy()
            x[j] += sign * h
            context.SetContinuousState(x)
            values.append(
                (
                    diagram.EvalTimeDerivatives(context).CopyToVector(),
                    diagram.get_output_port(0).Eval(context),
                )
            )
        A[:, j] = (values[0][0] - values[1][0]) / (2 * h)
        C[:, j] = (values[0][1] - values[1][1]) / (2 * h)
    np.testing.assert_allclose(model.A, A, rtol=1e-4, atol=1e-6 * np.abs(A).max())
    np.testing.assert_allclose(model.C, C, rtol=1e-4, atol=1e-6 * np.abs(C).max())
    # the disturbance enters the link accelerations through M^-1 only
    assert np.abs(model.B[:4]).max() == 0.0


def test_a_loop_that_does_not_settle_is_refused(diverging):
    """III.C as written, with the constants before its study, diverges at rest at q2 = 0:
    no equilibrium to linearise about, said so."""
    sc = Scenario(controller="paper_robust", backstepping=diverging)
    with pytest.raises(ValueError, match="does not settle"):
        linearize_at_rest(sc, (0.0, 0.0))


@pytest.mark.parametrize("controller", ["proposed", "baseline"])
def test_the_central_differences_of_a_chain_are_drakes_linearize_on_the_paper_arm(controller, gain):
    """An arm of n joints is linearised by `central_differences` (its MultibodyPlant
    links do not convert to AutoDiffXd): on the paper's arm they give Linearize's A, B, C,
    D (the error that of the step at the robust term's kink, 3e-5 relative)."""
    from fjr_drake.sim.linear import central_differences

    sc = Scenario(controller=controller)
    pose = (0.0, math.pi / 2)
    model = linearize_at_rest(sc, pose, gain)
    diagram = closed_loop_at_rest(sc, pose, gain)
    context = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(context, np.zeros(2))
    context.SetContinuousState(model.x0)
    for mine, drakes in zip(
        central_differences(diagram, context), (model.A, model.B, model.C, model.D), strict=True
    ):
        scale = max(np.abs(drakes).max(), 1e-12)
        np.testing.assert_allclose(mine, drakes, rtol=1e-3, atol=1e-6 * scale)
