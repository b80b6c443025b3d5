"""The floor of the default path: what pydrake's Python callbacks cost when they do nothing.

The default path (the modular diagram, `sim.diagram.build_diagram`) evaluates the
plant and the controller in two Python LeafSystems: every derivative evaluation is a
Python `DoCalcTimeDerivatives` of the plant, whose torque input is the controller's
Python output callback, and every publish of the 1 ms loggers evaluates that output
again; the divergence monitor is a Python call after every step. `empty_diagram`
builds the same diagram (the same sources, the same loggers, the same simulator
configuration and a monitor) around two empty systems: `EmptyArm`, whose derivative
callback evaluates its torque input (so that the controller's callback runs, as the
plant's does) and writes zeros, and `EmptyController`, whose output callback writes
zeros. What it costs is pydrake's own cost of those callbacks and Drake's work around
them; no code of ours can make the default path cheaper than that.

An empty system takes other steps than the closed loop (it has no dynamics: its steps
are the loggers' 1 ms: 4,000 steps, 12,000 plant and 16,001 controller callbacks,
4,001 monitor calls), so `floor` prices a path's own callback count at the empty run's
cost per callback (its whole time over its callbacks: its fixed costs, the diagram,
the 4,001 publishes, scale with it, which puts the floor a little high). A two-point
fit against fixed 0.5 ms steps was tried and dropped: it gave a negative fixed cost
(-29 ms), the extra steps' own cost charged to the callbacks.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, EventStatus, LeafSystem

from fjr_drake.laws.reference import reference_size
from fjr_drake.model.dynamics import n_joints
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.diagram import AddDisturbance, AddLoggers, AddReference

__all__ = ["EmptyArm", "EmptyController", "callback_counts", "empty_run", "floor"]


class EmptyArm(LeafSystem):
    """The plant's ports and state for an arm of q = `joints` joints (4q continuous
    states, inputs "tau" and "disturbance", output "state" by Drake), and a derivative
    that evaluates "tau" and is zero."""

    def __init__(self, joints: int = 2):
        super().__init__()
        self.calls = 0
        width = 4 * joints
        state = self.DeclareContinuousState(BasicVector(np.zeros(width)), width // 2, width // 2, 0)
        self.tau_port = self.DeclareVectorInputPort("tau", joints)
        self.disturbance_port = self.DeclareVectorInputPort("disturbance", joints)
        self.state_port = self.DeclareStateOutputPort("state", state)

    def DoCalcTimeDerivatives(self, context, derivatives):
        self.calls += 1
        self.tau_port.Eval(context)
        derivatives.get_mutable_vector().SetZero()


class EmptyController(LeafSystem):
    """The controller's ports for `joints` joints (inputs "state" and "reference", output
    "tau"), whose output callback writes zeros."""

    def __init__(self, joints: int = 2):
        super().__init__()
        self.calls = 0
        self.DeclareVectorInputPort("state", 4 * joints)
        self.DeclareVectorInputPort("reference", reference_size(joints))
        self.tau_port = self.DeclareVectorOutputPort("tau", joints, self._calc_tau)

    def _calc_tau(self, context, output):
        self.calls += 1
        output.SetZero()


def empty_run(scenario: Scenario) -> dict:
    """One run of the empty diagram over the scenario's t_end, with its simulator
    configuration: its wall time and counts (plant and controller callbacks, monitor
    calls, steps, derivative evaluations, publishes); the ports sized for the scenario's
    arm."""
    q = n_joints(scenario.nominal)
    builder = DiagramBuilder()
    arm = builder.AddNamedSystem("plant", EmptyArm(q))
    controller = builder.AddNamedSystem("controller", EmptyController(q))
    reference = AddReference(builder, scenario)
    disturbance = AddDisturbance(builder, scenario)
    builder.Connect(arm.state_port, controller.GetInputPort("state"))
    builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    builder.Connect(controller.tau_port, arm.tau_port)
    builder.Connect(disturbance.get_output_port(), arm.disturbance_port)
    AddLoggers(
        builder,
        scenario.log_period,
        state=arm.state_port,
        reference=reference.get_output_port(),
        tau=controller.tau_port,
        disturbance=disturbance.get_output_port(),
    )
    diagram = builder.Build()
    monitor_calls = [0]

    def monitor(root_context):
        monitor_calls[0] += 1
        return EventStatus.Succeeded()

    start = time.perf_counter()
    simulator = Simulator(diagram, diagram.CreateDefaultContext())
    ApplySimulatorConfig(scenario.simulator, simulator)
    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.t_end)
    wall = time.perf_counter() - start
    integrator = simulator.get_integrator()
    return {
        "wall_s": wall,
        "plant_calls": arm.calls,
        "controller_calls": controller.calls,
        "monitor_calls": monitor_calls[0],
        "steps": integrator.get_num_steps_taken(),
        "derivative_evaluations": integrator.get_num_derivative_evaluations(),
        "publishes": simulator.get_num_publishes(),
    }


def callback_counts(steps: int, derivative_evaluations: int, publishes: int) -> int:
    """The Python callbacks of a default-path run from its integrator's counts: a plant
    derivative per evaluation, a controller output per evaluation and per publish (the
    torque logger's), a monitor call per step and one at the start (counted with
    cProfile on the paper's run: 14,619, 18,620 and 4,747)."""
    return derivative_evaluations + (derivative_evaluations + publishes) + (steps + 1)


def floor(times: list[float], run: dict, calls: int) -> dict:
    """The floor for `calls` Python callbacks: the empty run's median time `times` over
    its callbacks (`run`'s counts), times `calls`."""
    empty = run["plant_calls"] + run["controller_calls"] + run["monitor_calls"]
    per_call = statistics.median(times) / empty
    return {
        "floor_s": per_call * calls,
        "per_call_s": per_call,
        "calls": calls,
        "empty_median_s": statistics.median(times),
        "empty_calls": empty,
        "empty_counts": run,
    }
