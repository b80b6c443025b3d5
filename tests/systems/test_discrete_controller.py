"""The discrete-time controller as a Drake system: a thin wrapper of `laws.discrete`."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.codegen.tape import compiler
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.scenario import PAPER_CASES, Scenario
from fjr_drake.sim.diagram import discrete_law
from fjr_drake.sim.simulate import simulate
from fjr_drake.systems.controllers import DiscreteController

needs_cc = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
#: N m, above the 21.2 N m that holds the light arm's first link (mass x0.8) at the
#: start: the laws reach it as the motion starts
LIMIT = 24.0


def _drive(controller: str) -> Scenario:
    return Scenario(
        controller=controller,
        plant=PAPER_CASES["mass_m20"],
        realism=RealismSpec.realistic_drive(1e-3, torque_limit=[LIMIT, LIMIT]),
        t_end=0.3,
    )


def test_the_held_torque_does_not_feed_through_from_the_measurement():
    c = DiscreteController(discrete_law(_drive("proposed")), step="python")
    tau = c.GetOutputPort("tau").get_index()
    assert not c.HasDirectFeedthrough(c.GetInputPort("state").get_index(), tau)
    assert not c.HasDirectFeedthrough(c.GetInputPort("reference").get_index(), tau)


@needs_cc
@pytest.mark.parametrize("controller", ["proposed", "baseline", "improved"])
def test_the_compiled_step_runs_the_python_step(controller):
    """The same sampled run with the traced step and with the Python function: the same
    samples, the same torques (the traced C is the function's arithmetic)."""
    sc = _drive(controller)
    a, b = simulate(sc, step="compiled"), simulate(sc, step="python")
    assert a.ok and b.ok
    np.testing.assert_allclose(a.samples["u"], b.samples["u"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(a.tau)) == LIMIT  # the limit is reached: the test is not vacuous
