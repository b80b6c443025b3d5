"""The improved law as a Drake system, and the plant's motor-side disturbance port."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from fjr_drake.codegen.tape import compiler
from fjr_drake.design.period import improved_gain, improved_gains
from fjr_drake.laws.improved import IMPROVED_STATE_SIZE, improved_law, initial_observer_state
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.systems.controllers import ImprovedController, ImprovedController_
from fjr_drake.systems.plant import FlexibleJointArm

NOMINAL = ArmParams()
needs_cc = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")


@pytest.fixture(scope="module")
def law():
    gains = improved_gains()
    return improved_gain(gains), gains


def _wired(controller, x, ref, applied=None):
    builder = DiagramBuilder()
    c = builder.AddSystem(controller)
    builder.Connect(
        builder.AddSystem(ConstantVectorSource(x)).get_output_port(), c.GetInputPort("state")
    )
    builder.Connect(
        builder.AddSystem(ConstantVectorSource(ref)).get_output_port(),
        c.GetInputPort("reference"),
    )
    if applied is not None:
        builder.Connect(
            builder.AddSystem(ConstantVectorSource(applied)).get_output_port(),
            c.GetInputPort("applied_tau"),
        )
    diagram = builder.Build()
    return diagram, c


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=needs_cc)])
def test_the_system_is_the_law_and_starts_bumpless(law, compiled):
    gain, gains = law
    true = NOMINAL.perturbed(mass=1.2, stiffness=0.8)
    x = dyn.static_equilibrium(np.array([0.3, 0.2]), true) + 0.01
    ref = np.concatenate([[0.3, 0.2], np.zeros(8)])
    applied = np.array([40.0, -10.0])
    diagram, c = _wired(ImprovedController(NOMINAL, gain, gains, compiled), x, ref, applied)
    context = diagram.CreateDefaultContext()
    diagram.ExecuteInitializationEvents(context)
    cc = c.GetMyContextFromRoot(context)
    z0 = cc.get_continuous_state_vector().CopyToVector()
    np.testing.assert_allclose(z0, initial_observer_state(x, NOMINAL, gains), rtol=1e-14)
    tau, zdot, _ = improved_law(x, ref, z0, NOMINAL, gain, gains, applied, 1.0)
    np.testing.assert_allclose(c.GetOutputPort("tau").Eval(cc), tau, rtol=1e-9, atol=1e-9)
    derivatives = c.EvalTimeDerivatives(cc).CopyToVector()
    np.testing.assert_allclose(derivatives, zdot, rtol=1e-9, atol=1e-8)


def test_tau_does_not_feed_through_applied_tau(law):
    gain, gains = law
    c = ImprovedController(NOMINAL, gain, gains)
    tau = c.GetOutputPort("tau")
    assert not c.HasDirectFeedthrough(c.GetInputPort("applied_tau").get_index(), tau.get_index())
    assert c.HasDirectFeedthrough(c.GetInputPort("state").get_index(), tau.get_index())


def test_converts_to_autodiff(law):
    gain, gains = law
    c = ImprovedController_[float](NOMINAL, gain, gains)
    ad = c.ToAutoDiffXd()
    assert ad.num_continuous_states() == IMPROVED_STATE_SIZE
    assert ad.GetOutputPort("tau").size() == 2


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=needs_cc)])
def test_plant_motor_disturbance_enters_14(compiled):
    plant = FlexibleJointArm(NOMINAL, compiled=compiled)
    context = plant.CreateDefaultContext()
    x = np.array([0.1, -0.2, 0.15, -0.1, 0.3, 0.1, -0.2, 0.4])
    plant.set_state(context, x)
    tau, ext_m = np.array([3.0, -1.0]), np.array([10.0, 20.0])
    plant.GetInputPort("tau").FixValue(context, tau)
    a = plant.EvalTimeDerivatives(context).CopyToVector()
    plant.GetInputPort("motor_disturbance").FixValue(context, ext_m)
    b = plant.EvalTimeDerivatives(context).CopyToVector()
    np.testing.assert_allclose(b[:6], a[:6], rtol=1e-15)
    np.testing.assert_allclose(b[6:] - a[6:], ext_m / np.array([NOMINAL.J1, NOMINAL.J2]))
    np.testing.assert_allclose(b, dyn.state_derivative(x, tau, NOMINAL, None, ext_m), rtol=1e-13)
