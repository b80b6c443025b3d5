"""The flexible-joint arm of n joints as a Drake diagram (`systems.chain_plant.ChainArm`):
MultibodyPlant links, LinearSystem motors, MatrixGain springs."""

from __future__ import annotations

import numpy as np
import pytest
from chain_models import random_chain
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from fjr_drake.model import dynamics as dyn
from fjr_drake.systems.chain_plant import ChainArm


def _package_order(arm: ChainArm, d: np.ndarray) -> np.ndarray:
    """The diagram's state derivative ([q, v] of the links, then [theta, dtheta] of the
    motors) in the package's order [q, theta, dq, dtheta]."""
    n = arm.n
    return np.concatenate([d[:n], d[2 * n : 3 * n], d[n : 2 * n], d[3 * n :]])


@pytest.mark.parametrize(
    ("n", "seed", "axes"), [(7, 21, "random"), (6, 22, "z"), (3, 23, "random")]
)
def test_the_derivative_is_the_pure_equations_at_random_states(n, seed, axes):
    """(13)-(14) by Drake (MultibodyPlant's C++ for the links, the linear motors) against the
    package's own pure functions (the chain's Newton-Euler passes), at random states and
    inputs: two independent computations, to 1e-10 relative."""
    chain, _, _ = random_chain(n, seed=seed, axes=axes)
    arm = ChainArm(chain)
    context = arm.CreateDefaultContext()
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(25):
        x = rng.uniform(-2.0, 2.0, 4 * n)
        tau, ext, ext_m = (rng.normal(size=n) * 20 for _ in range(3))
        arm.set_state(context, x)
        arm.GetInputPort("tau").FixValue(context, tau)
        arm.GetInputPort("disturbance").FixValue(context, ext)
        arm.GetInputPort("motor_disturbance").FixValue(context, ext_m)
        got = _package_order(arm, arm.EvalTimeDerivatives(context).CopyToVector())
        want = np.asarray(dyn.state_derivative(x, tau, chain, ext, ext_m), float)
        worst = max(worst, float(np.max(np.abs(got - want)) / np.max(np.abs(want))))
        np.testing.assert_array_equal(arm.GetOutputPort("state").Eval(context), x)
    assert worst < 1e-10


def test_energy_is_conserved_without_damping_or_torque():
    """B = 0, tau = 0: links (MultibodyPlant's own kinetic and potential energy) + motors +
    springs stay constant to 1e-8 relative over 2 s (Runge-Kutta 5, tight accuracy)."""
    chain, _, _ = random_chain(7, seed=31)
    chain = type(chain)(
        chain.structure, chain.mass, chain.com, chain.inertia, chain.stiffness,
        chain.motor_inertia, np.zeros(7),
    )  # fmt: skip
    builder = DiagramBuilder()
    arm = builder.AddSystem(ChainArm(chain))
    for name in ("tau", "disturbance", "motor_disturbance"):
        zero = builder.AddSystem(ConstantVectorSource(np.zeros(7)))
        builder.Connect(zero.get_output_port(), arm.GetInputPort(name))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    arm_context = arm.GetMyMutableContextFromRoot(context)
    rng = np.random.default_rng(32)
    x0 = np.concatenate([rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7), rng.uniform(-2, 2, 14)])
    arm.set_state(arm_context, x0)

    def energy() -> float:
        links = arm.links
        lc = arm.GetSubsystemContext(links, arm_context)
        x = arm.GetOutputPort("state").Eval(arm_context)
        q, theta, _, dtheta = dyn.split_state(x)
        motors = 0.5 * float(np.sum(chain.motor_inertia * dtheta**2))
        springs = 0.5 * float(np.sum(chain.stiffness * (theta - q) ** 2))
        return links.CalcKineticEnergy(lc) + links.CalcPotentialEnergy(lc) + motors + springs

    config = SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-12)
    ApplySimulatorConfig(config, simulator)
    e0 = energy()
    simulator.AdvanceTo(2.0)
    assert abs(energy() - e0) <= 1e-8 * abs(e0)


def test_the_default_state_is_at_rest_at_the_static_equilibrium():
    chain, _, _ = random_chain(4, seed=33)
    q0 = np.array([0.3, -0.2, 0.5, 0.1])
    arm = ChainArm(chain, q0=q0)
    context = arm.CreateDefaultContext()
    x = arm.GetOutputPort("state").Eval(context)
    np.testing.assert_allclose(x, dyn.static_equilibrium(q0, chain), rtol=0, atol=1e-14)
    for name in ("tau", "disturbance", "motor_disturbance"):
        arm.GetInputPort(name).FixValue(context, np.zeros(4))
    arm.GetInputPort("tau").FixValue(context, np.asarray(dyn.equilibrium_torque(q0, chain)))
    assert np.max(np.abs(arm.EvalTimeDerivatives(context).CopyToVector())) < 1e-9
