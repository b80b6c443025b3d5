"""The controllers as Drake systems: thin wrappers over the pure laws of `fjr_drake.laws`.

Ports: input "state" (8), input "reference" (10: q_d and its derivatives 1 to 4,
as a `TrajectorySource` with output_derivative_order=4 writes them), output
"tau" (2), and output "z", the performance output z = H s + D u_r of (8)
(`laws.backstepping.performance_output`, the signal gamma is about), when the
controller knows the design's H and D. With `compiled=True` the same law runs
as traced C (`codegen.functions`), bit for bit the Python function's arithmetic.

Both are TemplateSystems over float and AutoDiffXd, so that Drake's `Linearize`
differentiates the closed loop (the Python law then runs on AutoDiffXd; the
compiled C serves the float system only). Not over Expression: Drake would then
evaluate the laws symbolically to find their direct feedthrough when a diagram
is built, and the jets make that expression enormous (about 210,000 characters
for one torque); without it Drake assumes feedthrough, which is the truth.
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from fjr_drake.codegen.functions import backstepping_function, baseline_function
from fjr_drake.laws.backstepping import (
    LAWS,
    BacksteppingConstants,
    HinfGain,
    backstepping_torque,
    performance_output,
)
from fjr_drake.laws.baseline import BaselineConstants, baseline_torque
from fjr_drake.laws.reference import REFERENCE_SIZE
from fjr_drake.model.params import ArmParams

#: The scalar types the controllers convert to (see the module docstring).
_SCALARS = [float, AutoDiffXd]

__all__ = [
    "BacksteppingController",
    "BacksteppingController_",
    "BaselineController",
    "BaselineController_",
]


def _declare_performance_port(system, gain: HinfGain | None, lam):
    """The "z" output of a controller that knows the design's weights (else none)."""
    if gain is None or gain.H is None or lam is None:
        return None
    size = int(np.asarray(gain.H).shape[0])

    def calc(context, output):
        x = system.state_port.Eval(context)
        ref = system.reference_port.Eval(context)
        output.SetFromVector(performance_output(x, ref, system.nominal, gain, lam))

    return system.DeclareVectorOutputPort("z", size, calc)


@TemplateSystem.define("BacksteppingController_", T_list=_SCALARS)
def BacksteppingController_(T):
    class Impl(LeafSystem_[T]):
        """A backstepping law as a Drake system (a thin wrapper of `backstepping_torque`)."""

        def _construct(
            self,
            nominal: ArmParams,
            gain: HinfGain,
            constants: BacksteppingConstants,
            compiled: bool = False,
            law: str = "proposed",
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            if law not in LAWS:
                raise ValueError(f"law must be one of {LAWS}, got {law!r}")
            self.nominal = nominal
            self.gain = gain
            self.constants = constants
            self.law = law
            self._compiled = None
            if compiled and T is float:  # the same law, traced to C (codegen.functions)
                self._compiled = backstepping_function(nominal, gain, constants, law)
                # preallocated rows and a bound call: no allocation per evaluation
                self._buffer = np.zeros((1, self._compiled.n_in))
                self._tau = np.zeros((1, self._compiled.n_out))
                self._call = self._compiled.bind(self._buffer, self._tau)
            self.state_port = self.DeclareVectorInputPort("state", 8)
            self.reference_port = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
            self.tau_port = self.DeclareVectorOutputPort("tau", 2, self._calc_tau)
            self.z_port = _declare_performance_port(self, gain, constants.lam)

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self, other.nominal, other.gain, other.constants, False, other.law, converter
            )

        def _calc_tau(self, context, output):
            x = self.state_port.Eval(context)
            ref = self.reference_port.Eval(context)
            if self._compiled is not None:
                buf = self._buffer[0]
                buf[0:8], buf[8:18] = x, ref
                self._call()
                output.SetFromVector(self._tau[0])
                return
            tau, _ = backstepping_torque(x, ref, self.nominal, self.gain, self.constants, self.law)
            output.SetFromVector(tau)

    return Impl


BacksteppingController = BacksteppingController_[None]


@TemplateSystem.define("BaselineController_", T_list=_SCALARS)
def BaselineController_(T):
    class Impl(LeafSystem_[T]):
        """PID + feedforward as a Drake system; its state is the integral of theta_d - theta.

        `gain` and `lam` (optional) give it the same "z" port as the backstepping laws,
        so that every controller's closed loop is measured by one performance output.
        """

        def _construct(
            self,
            nominal: ArmParams,
            constants: BaselineConstants,
            compiled: bool = False,
            gain: HinfGain | None = None,
            lam=None,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self.nominal = nominal
            self.constants = constants
            self.gain, self.lam = gain, lam
            self._compiled = None
            if compiled and T is float:  # the same law, traced to C (codegen.functions)
                self._compiled = baseline_function(nominal, constants)
                self._buffer = np.zeros((1, self._compiled.n_in))
                self._out = np.zeros((1, self._compiled.n_out))
                self._call = self._compiled.bind(self._buffer, self._out)
            self.state_port = self.DeclareVectorInputPort("state", 8)
            self.reference_port = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
            self.DeclareContinuousState(BasicVector_[T](np.zeros(2)), 0, 0, 2)
            self.tau_port = self.DeclareVectorOutputPort(
                "tau", 2, self._calc_tau, prerequisites_of_calc={self.all_sources_ticket()}
            )
            self.z_port = _declare_performance_port(self, gain, lam)

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self, other.nominal, other.constants, False, other.gain, other.lam, converter
            )

        def _law(self, context):
            if self._compiled is not None:
                buf = self._buffer[0]
                buf[0:8] = self.state_port.Eval(context)
                buf[8:18] = self.reference_port.Eval(context)
                buf[18:20] = context.get_continuous_state_vector().CopyToVector()
                self._call()
                out = self._out[0].copy()  # the buffer is reused by the next call
                return out[0:2], out[2:4]
            return baseline_torque(
                self.state_port.Eval(context),
                self.reference_port.Eval(context),
                context.get_continuous_state_vector().CopyToVector(),
                self.nominal,
                self.constants,
            )

        def _calc_tau(self, context, output):
            output.SetFromVector(self._law(context)[0])

        def DoCalcTimeDerivatives(self, context, derivatives):
            derivatives.get_mutable_vector().SetFromVector(self._law(context)[1])

    return Impl


BaselineController = BaselineController_[None]
