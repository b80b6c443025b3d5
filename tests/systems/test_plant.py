"""The arm as a Drake LeafSystem: its simulated physics, ports, parameters, scalar types."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Linearize, LogVectorOutput

from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.systems.plant import STATE_FIELDS, ArmState, FlexibleJointArm


def _open_loop(params, x0, tau, t_final, accuracy=None, integrator=None):
    builder = DiagramBuilder()
    arm = builder.AddSystem(FlexibleJointArm(params))
    torque = builder.AddSystem(ConstantVectorSource(np.asarray(tau, float)))
    builder.Connect(torque.get_output_port(), arm.GetInputPort("tau"))
    logger = LogVectorOutput(arm.GetOutputPort("state"), builder, publish_period=1e-3)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    arm.set_state(arm.GetMyMutableContextFromRoot(context), x0)
    if integrator is not None:
        from pydrake.systems.analysis import ResetIntegratorFromFlags

        ResetIntegratorFromFlags(simulator, integrator, 1e-3)
    if accuracy is not None:
        simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    simulator.AdvanceTo(t_final)
    log = logger.FindLog(context)
    return log.sample_times(), log.data()


def _fd_jacobians(x0, u0, params, h=1e-6):
    n, m = x0.size, u0.size
    a = np.zeros((n, n))
    b = np.zeros((n, m))
    for i in range(n):
        dx = np.zeros(n)
        dx[i] = h
        a[:, i] = (
            dyn.state_derivative(x0 + dx, u0, params) - dyn.state_derivative(x0 - dx, u0, params)
        ) / (2 * h)
    for j in range(m):
        du = np.zeros(m)
        du[j] = h
        b[:, j] = (
            dyn.state_derivative(x0, u0 + du, params) - dyn.state_derivative(x0, u0 - du, params)
        ) / (2 * h)
    return a, b


def test_energy_is_conserved_without_input_or_damping():
    params = dataclasses.replace(ArmParams(), b1=0.0, b2=0.0)
    x0 = np.array([0.3, -0.5, 0.35, -0.42, 1.0, -1.5, 0.5, 2.0])
    _t, x = _open_loop(params, x0, [0.0, 0.0], 3.0, accuracy=1e-12, integrator="runge_kutta5")
    energies = np.array([dyn.energy(x[:, i], params) for i in range(x.shape[1])])
    q, _theta, dq, _dtheta = dyn.split_state(x0)
    kinetic = 0.5 * dq @ dyn.mass_matrix(q, params) @ dq
    scale = abs(energies[0]) + kinetic  # energy is only defined up to a constant
    drift = np.max(np.abs(energies - energies[0])) / scale
    # the run is not trivial: the arm moves and energy is exchanged between its forms
    assert np.ptp(x[0]) > 0.1
    assert drift < 1e-6, drift


def test_energy_decreases_with_damping():
    params = ArmParams()
    x0 = np.array([0.3, -0.5, 0.35, -0.42, 1.0, -1.5, 0.5, 2.0])
    _, x = _open_loop(params, x0, [0.0, 0.0], 1.0, accuracy=1e-10, integrator="runge_kutta5")
    energies = np.array([dyn.energy(x[:, i], params) for i in range(x.shape[1])])
    assert energies[-1] < energies[0]
    # the dissipated power is b * dtheta^2 >= 0, so energy never rises (up to tolerance)
    assert np.all(np.diff(energies) < 1e-8)


@pytest.mark.parametrize("pose", [(0.0, 0.0), (0.7, -1.2), (np.pi, np.pi / 2)])
def test_static_equilibrium_holds(pose):
    params = ArmParams()
    x0 = dyn.static_equilibrium(np.array(pose), params)
    tau = dyn.equilibrium_torque(np.array(pose), params)
    _, x = _open_loop(params, x0, tau, 1.0)
    assert np.max(np.abs(x[0:2] - np.array(pose)[:, None])) < 1e-9


def test_default_state_is_the_scenario_start():
    arm = FlexibleJointArm(ArmParams())
    x = arm.CreateDefaultContext().get_continuous_state_vector().CopyToVector()
    np.testing.assert_allclose(x, dyn.static_equilibrium(np.zeros(2), ArmParams()))


def test_linearize_matches_finite_differences():
    params = ArmParams()
    pose = np.array([0.6, 0.9])
    x0 = dyn.static_equilibrium(pose, params)
    u0 = dyn.equilibrium_torque(pose, params)
    arm = FlexibleJointArm(params)
    context = arm.CreateDefaultContext()
    arm.set_state(context, x0)
    arm.GetInputPort("tau").FixValue(context, u0)
    arm.GetInputPort("disturbance").FixValue(context, np.zeros(2))
    lin = Linearize(
        arm,
        context,
        input_port_index=arm.GetInputPort("tau").get_index(),
        output_port_index=arm.GetOutputPort("state").get_index(),
    )
    a_fd, b_fd = _fd_jacobians(x0, u0, params)
    np.testing.assert_allclose(lin.A(), a_fd, rtol=1e-6, atol=1e-6 * np.abs(a_fd).max())
    np.testing.assert_allclose(lin.B(), b_fd, rtol=1e-6, atol=1e-9)
    # structure: the spring couples link and motor with +-K/M and +-K/J
    assert lin.B()[6, 0] == pytest.approx(1.0 / params.J1)


@pytest.mark.parametrize("converter", ["ToAutoDiffXd", "ToSymbolic"])
def test_scalar_conversion_gives_the_same_derivatives(converter):
    params = ArmParams()
    x0 = np.array([0.3, -0.5, 0.35, -0.42, 1.0, -1.5, 0.5, 2.0])
    tau = np.array([3.0, -2.0])
    dist = np.array([1.5, 0.5])
    arm = FlexibleJointArm(params)
    ref_ctx = arm.CreateDefaultContext()
    arm.set_state(ref_ctx, x0)
    arm.GetInputPort("tau").FixValue(ref_ctx, tau)
    arm.GetInputPort("disturbance").FixValue(ref_ctx, dist)
    expected = arm.EvalTimeDerivatives(ref_ctx).CopyToVector()
    np.testing.assert_allclose(expected, dyn.state_derivative(x0, tau, params, dist))

    converted = getattr(arm, converter)()
    ctx = converted.CreateDefaultContext()
    ctx.SetTimeStateAndParametersFrom(ref_ctx)
    converted.GetInputPort("tau").FixValue(ctx, tau)
    converted.GetInputPort("disturbance").FixValue(ctx, dist)
    derivs = converted.EvalTimeDerivatives(ctx).CopyToVector()
    if converter == "ToSymbolic":
        values = np.array([d.Evaluate() for d in derivs])
    else:
        values = np.array([d.value() for d in derivs])
    np.testing.assert_allclose(values, expected, rtol=1e-12, atol=1e-12)


def test_parameters_live_in_the_context():
    arm = FlexibleJointArm(ArmParams())
    context = arm.CreateDefaultContext()
    arm.GetInputPort("tau").FixValue(context, np.zeros(2))
    x0 = np.array([0.3, -0.5, 0.35, -0.42, 1.0, -1.5, 0.5, 2.0])
    arm.set_state(context, x0)
    heavy = ArmParams().perturbed(mass=1.2, stiffness=0.8)
    arm.set_params(context, heavy)
    np.testing.assert_allclose(
        arm.EvalTimeDerivatives(context).CopyToVector(),
        dyn.state_derivative(x0, np.zeros(2), heavy),
    )


def test_disturbance_enters_the_link_side():
    arm = FlexibleJointArm(ArmParams())
    context = arm.CreateDefaultContext()
    arm.GetInputPort("tau").FixValue(context, dyn.equilibrium_torque(np.zeros(2), ArmParams()))
    base = arm.EvalTimeDerivatives(context).CopyToVector()
    arm.GetInputPort("disturbance").FixValue(context, np.array([1.0, 0.0]))
    kicked = arm.EvalTimeDerivatives(context).CopyToVector()
    minv = dyn.inv2(dyn.mass_matrix(np.zeros(2), ArmParams()))
    np.testing.assert_allclose(kicked[4:6] - base[4:6], minv[:, 0], atol=1e-12)
    np.testing.assert_allclose(kicked[6:8], base[6:8])


def test_smoke_diagram_log_shape_and_state_order():
    params = ArmParams()
    x0 = dyn.static_equilibrium(np.zeros(2), params)
    x0[4] = 0.5  # dq1
    t, x = _open_loop(params, x0, dyn.equilibrium_torque(np.zeros(2), params), 0.1)
    assert x.shape == (8, t.size)
    assert t.size == 101
    view = ArmState(x[:, 1])
    assert view.q1 > 0.0  # q1 integrates dq1 = 0.5 (row 0 is q1, row 4 dq1)
    assert view.dq1 == pytest.approx(0.5, abs=0.05)
    assert STATE_FIELDS[2] == "theta1" and STATE_FIELDS[7] == "dtheta2"
