"""The traced Jacobian (codegen.jacobian): d xdot / d x of the closed loop, in C, is the
derivative of the same pure functions, as Drake's AutoDiffXd computes it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd

from fjr_drake.codegen.functions import loop_tape
from fjr_drake.codegen.jacobian import tangents
from fjr_drake.codegen.tape import Tape, compile_tape, compiler
from fjr_drake.design.period import improved_gain, improved_gains
from fjr_drake.laws.backstepping import backstepping_torque
from fjr_drake.laws.baseline import baseline_torque
from fjr_drake.laws.improved import improved_law
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import PlantSpec, Scenario

pytestmark = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")

NOMINAL = ArmParams()


def _loop(controller, constants, gain, x, ref, ext, plant):
    """xdot of the closed loop (layout "loop" of codegen.functions), any scalar type."""
    w = x.size
    if controller == "baseline":
        tau, zdot = baseline_torque(x[:8], ref, x[8:], NOMINAL, constants)
    elif controller == "improved":
        tau, zdot, _ = improved_law(x[:8], ref, x[8:], NOMINAL, gain, constants)
    else:
        tau, _ = backstepping_torque(x, ref, NOMINAL, gain, constants, controller)
        zdot = []
    xdot = dyn.state_derivative(x[:8], tau, plant, ext[:2], ext[2:])
    out = np.concatenate([xdot, zdot])
    assert out.size == w
    return out


@pytest.mark.parametrize("controller", ["proposed", "paper_robust", "baseline", "improved"])
def test_the_traced_jacobian_is_autodiffs(gain, controller):
    if controller == "improved":
        constants = improved_gains()
        gain = improved_gain(constants)
    elif controller == "baseline":
        constants, gain = Scenario().baseline, None
    elif controller == "paper_robust":
        constants = Scenario(controller="paper_robust").backstepping
    else:
        constants = Scenario().backstepping
    tape, outputs = loop_tape(controller, NOMINAL, constants, gain)
    w = len(outputs) - 2
    rows = tangents(tape, outputs[:w], w)
    f = compile_tape(tape, [v for r in rows for v in r], "t_jacobian")
    plant = PlantSpec(mass=1.1, stiffness=0.9).params()
    rng = np.random.default_rng(3)
    for _ in range(3):
        x = rng.normal(size=w) * np.r_[0.3 * np.ones(8), np.ones(w - 8)]
        ref = rng.normal(size=10)
        ext = rng.normal(size=4) * 5.0
        inputs = np.concatenate([x, ref, ext, plant.to_vector()])
        jac = f(inputs).reshape(w, w)
        xa = np.array([AutoDiffXd(v, np.eye(w)[i]) for i, v in enumerate(x)])
        loop = _loop(controller, constants, gain, xa, ref, ext, plant)
        want = np.array([v.derivatives() for v in loop])
        np.testing.assert_allclose(jac, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())


def test_the_rules_of_each_operation():
    """Every recorded operation's derivative, against the closed form; an operation
    independent of the seeded inputs costs no line."""
    tape = Tape()
    a, b, c = tape.inputs(3)
    y = [
        a + b, a - 2.0 * b, a * b, a / b, 3.0 / a, -a, a**1.5, a**2, dyn.sin(a) * dyn.cos(b),
        dyn.sqrt(a * a + b * b), a.clip_to(-0.5, 0.9) * b, b.clip_to(-1.0, 1.0), c * c + 1.0,
    ]  # fmt: skip
    lines = len(tape.lines)
    rows = tangents(tape, y, 2)
    assert isinstance(rows[-1][0], float) and rows[-1] == [0.0, 0.0]  # c is not seeded
    assert len(tape.lines) > lines
    f = compile_tape(tape, [v for r in rows for v in r], "t_rules")
    a0, b0, c0 = 0.7, -1.3, 2.0
    r = np.hypot(a0, b0)
    want = [
        [1, 1], [1, -2], [b0, a0], [1 / b0, -a0 / b0**2], [-3 / a0**2, 0], [-1, 0],
        [1.5 * a0**0.5, 0], [2 * a0, 0], [np.cos(a0) * np.cos(b0), -np.sin(a0) * np.sin(b0)],
        [a0 / r, b0 / r], [b0, a0], [0, 0], [0, 0],
    ]  # fmt: skip
    np.testing.assert_allclose(f(np.array([a0, b0, c0])).reshape(-1, 2), want, rtol=1e-14)
    # a norm at 0 has no derivative: the Jacobian takes 0 there, not NaN
    np.testing.assert_array_equal(f(np.array([0.0, 0.0, c0])).reshape(-1, 2)[9], [0.0, 0.0])


@pytest.mark.parametrize(
    "controller",
    # the improved law's: its 36 x 36 Jacobian's C took 6.5 min to build at load 15 (slow)
    ["proposed", "baseline", pytest.param("improved", marks=pytest.mark.slow)],
)
def test_the_traced_jacobian_is_autodiffs_on_a_three_joint_chain(controller):
    """On an arm of n = 3 joints the Jacobian is the loop's full width (4n + nz), the
    derivative of the same pure functions on the chain."""
    from fjr_drake.codegen.functions import controller_state_size
    from fjr_drake.laws.backstepping import BacksteppingConstants, HinfGain
    from fjr_drake.laws.improved import initial_observer_state
    from tests.chain_models import random_chain

    chain, _, _ = random_chain(3, seed=4, axes="z")
    n = chain.n
    gain = HinfGain(P=np.eye(n) * 1e-3, dtd_inv=np.eye(n))
    constants = {
        "proposed": BacksteppingConstants(lam=[40.0] * n),
        "baseline": Scenario().baseline,
        "improved": replace(improved_gains(), lam=(20.0,) * n),
    }[controller]
    if controller == "baseline":
        gain = None
    tape, outputs = loop_tape(controller, chain, constants, gain)
    w = 4 * n + controller_state_size(controller, n)
    assert len(outputs) == w + n
    rows = tangents(tape, outputs[:w], w)
    f = compile_tape(tape, [v for r in rows for v in r], "t_jacobian_chain")
    rng = np.random.default_rng(5)
    for _ in range(2):
        pose = rng.uniform(-1.0, 1.0, n)
        x = np.concatenate([pose, pose, np.zeros(2 * n)]) + rng.normal(size=4 * n) * 0.05
        z = rng.normal(size=w - 4 * n)
        if controller == "improved":  # the observers near their start, off by a little
            z = np.asarray(initial_observer_state(x, chain, constants), float) + 0.01 * z
        xz = np.concatenate([x, z])
        ref = rng.normal(size=5 * n)
        ext = rng.normal(size=2 * n) * 5.0
        jac = f(np.concatenate([xz, ref, ext, chain.to_vector()])).reshape(w, w)
        xa = np.array([AutoDiffXd(v, np.eye(w)[i]) for i, v in enumerate(xz)])
        if controller == "baseline":
            tau, zdot = baseline_torque(xa[: 4 * n], ref, xa[4 * n :], chain, constants)
        elif controller == "improved":
            tau, zdot, _ = improved_law(xa[: 4 * n], ref, xa[4 * n :], chain, gain, constants)
        else:
            tau, _ = backstepping_torque(xa, ref, chain, gain, constants, controller)
            zdot = []
        xdot = dyn.state_derivative(xa[: 4 * n], tau, chain, ext[:n], ext[n:])
        want = np.array([v.derivatives() for v in np.concatenate([xdot, zdot])])
        assert want.shape == (w, w)
        np.testing.assert_allclose(jac, want, rtol=1e-8, atol=1e-9 * np.abs(want).max())
