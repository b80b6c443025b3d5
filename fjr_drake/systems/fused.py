"""The fused loop: plant and controller evaluated in one compiled call, N arms at once.

The modular diagram (`fjr_drake.sim.diagram`) evaluates the plant and the
controller in two Python systems; each derivative evaluation of a stiff
4 s run costs two Python callbacks. `FusedArmLoop` replaces the two with one
LeafSystem whose derivative is one call of a C function traced from the *same*
pure functions (`model.dynamics.state_derivative` and the controller's law;
`codegen.functions.loop_function`).

It also takes a batch: N plants with their own parameters (all under the
same nominal controller, reference and disturbance) advance in one Drake
simulation, so a Monte Carlo block costs about as many Python callbacks as a
single run (`sim.batched.simulate_batch`).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from fjr_drake.codegen.functions import N_PARAMS, controller_state_size, loop_function
from fjr_drake.laws.backstepping import HinfGain
from fjr_drake.laws.reference import REFERENCE_SIZE
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import Scenario

__all__ = ["FusedArmLoop"]


class FusedArmLoop(LeafSystem):
    """N flexible-joint arms under the scenario's controller, as one system.

    Ports: input "reference" (10), input "disturbance" (2), output "state"
    (8 N, arm-major: arm k is entries 8k .. 8k+7), output "tau" (2 N).
    The N parameter sets are a numeric parameter (15 N), like the plant's.
    """

    def __init__(self, scenario: Scenario, params: list[ArmParams], gain: HinfGain | None):
        super().__init__()
        if not params:
            raise ValueError("FusedArmLoop needs at least one parameter set")
        self.n = len(params)
        self.nz = controller_state_size(scenario.controller)
        constants = (
            scenario.baseline if scenario.controller == "baseline" else scenario.backstepping
        )
        self.function = loop_function(scenario.controller, ArmParams(), constants, gain)
        q0 = np.asarray(scenario.trajectory.q0, float)
        x0 = np.concatenate(
            [np.concatenate([dyn.static_equilibrium(q0, p), np.zeros(self.nz)]) for p in params]
        )
        self._param_index = self.DeclareNumericParameter(
            BasicVector(np.concatenate([p.to_vector() for p in params]))
        )
        self.DeclareContinuousState(BasicVector(x0), 0, 0, x0.size)
        self.reference_port = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
        self.disturbance_port = self.DeclareVectorInputPort("disturbance", 2)
        self.state_port = self.DeclareVectorOutputPort(
            "state", 8 * self.n, self._calc_state, prerequisites_of_calc={self.all_state_ticket()}
        )
        self.tau_port = self.DeclareVectorOutputPort("tau", 2 * self.n, self._calc_tau)
        self.full_state_port = self.DeclareVectorOutputPort(
            "full_state",
            (8 + self.nz) * self.n,
            lambda context, output: output.SetFromVector(
                context.get_continuous_state_vector().CopyToVector()
            ),
            prerequisites_of_calc={self.all_state_ticket()},
        )
        self.width = 8 + self.nz
        self._inputs = np.zeros((self.n, self.function.n_in))
        self._outputs = np.zeros((self.n, self.function.n_out))
        self._call = self.function.bind(self._inputs, self._outputs)

    def _evaluate(self, context) -> np.ndarray:
        buf = self._inputs
        w = self.width
        buf[:, :w] = context.get_continuous_state_vector().CopyToVector().reshape(self.n, w)
        buf[:, w : w + 10] = self.reference_port.Eval(context)
        buf[:, w + 10 : w + 12] = self.disturbance_port.Eval(context)
        buf[:, w + 12 :] = (
            context.get_numeric_parameter(self._param_index).get_value().reshape(self.n, N_PARAMS)
        )
        self._call()
        return self._outputs

    def DoCalcTimeDerivatives(self, context, derivatives):
        out = self._evaluate(context)
        derivatives.get_mutable_vector().SetFromVector(out[:, : self.width].ravel())

    def _calc_state(self, context, output):
        x = context.get_continuous_state_vector().CopyToVector().reshape(self.n, self.width)
        output.SetFromVector(x[:, :8].ravel())

    def _calc_tau(self, context, output):
        output.SetFromVector(self._evaluate(context)[:, self.width :].ravel())
