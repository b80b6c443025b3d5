"""The controllers as Drake systems: thin wrappers over the pure laws of `fjr_drake.laws`.

Ports: input "state" (8), input "reference" (10: q_d and its derivatives 1 to 4,
as a `TrajectorySource` with output_derivative_order=4 writes them), output
"tau" (2), and output "z", the performance output z = H s + D u_r of (8)
(`laws.backstepping.performance_output`, the signal gamma is about), when the
controller knows the design's H and D. With `compiled=True` the same law runs
as traced C (`codegen.functions`), bit for bit the Python function's arithmetic.

`ImprovedController` (the improved law, `laws.improved`) has a continuous state, its
observers z, set from the first measurement by an initialization event (the
bumpless start), and an optional input "applied_tau": the torque the motor
receives (after a hold and a saturation), which its motor observer integrates;
unconnected, the law's own output. tau does not depend on "applied_tau" (only
dz/dt does), so feeding the held torque back is no algebraic loop.

All are TemplateSystems over float and AutoDiffXd, so that Drake's `Linearize`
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

from fjr_drake.codegen.functions import (
    backstepping_function,
    baseline_function,
    improved_function,
)
from fjr_drake.codegen.tape import row_slots
from fjr_drake.laws.backstepping import (
    LAWS,
    BacksteppingConstants,
    HinfGain,
    backstepping_torque,
    performance_output,
)
from fjr_drake.laws.baseline import BaselineConstants, baseline_torque
from fjr_drake.laws.improved import (
    IMPROVED_STATE_SIZE,
    ImprovedGains,
    improved_law,
    initial_observer_state,
)
from fjr_drake.laws.reference import REFERENCE_SIZE
from fjr_drake.model.params import ArmParams

#: The scalar types the controllers convert to (see the module docstring).
_SCALARS = [float, AutoDiffXd]

__all__ = [
    "BacksteppingController",
    "BacksteppingController_",
    "BaselineController",
    "BaselineController_",
    "ImprovedController",
    "ImprovedController_",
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
                self._row, self._tau_row = self._buffer[0], self._tau[0]
            self.state_port = self.DeclareVectorInputPort("state", 8)
            self.reference_port = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
            if self._compiled is not None:  # the row's layout: the state, the reference
                self._slots = row_slots(self.state_port.size(), self.reference_port.size())
            self.tau_port = self.DeclareVectorOutputPort("tau", 2, self._calc_tau)
            self.z_port = _declare_performance_port(self, gain, constants.lam)

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self, other.nominal, other.gain, other.constants, False, other.law, converter
            )

        def _calc_tau(self, context, output):
            if self._compiled is not None:  # each input once, into the call's row
                row, (xs, rs) = self._row, self._slots
                row[xs] = self.state_port.Eval(context)
                row[rs] = self.reference_port.Eval(context)
                self._call()
                output.SetFromVector(self._tau_row)
                return
            x = self.state_port.Eval(context)
            ref = self.reference_port.Eval(context)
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


@TemplateSystem.define("ImprovedController_", T_list=_SCALARS)
def ImprovedController_(T):
    class Impl(LeafSystem_[T]):
        """The improved law as a Drake system (a thin wrapper of `improved_law`); its
        continuous state is z = [zeta, d_hat, zeta_m, d_hat_m].

        Ports: "state" (8), "reference" (10), optional "applied_tau" (2); "tau" (2), and
        "z" when `performance_gain` and `lam` are given: the paper's performance output
        (the same signal as the other controllers' "z", for comparison; the improved
        law's own design is `gain`).
        """

        def _construct(
            self,
            nominal: ArmParams,
            gain: HinfGain,
            gains: ImprovedGains,
            compiled: bool = False,
            performance_gain: HinfGain | None = None,
            lam=None,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self.nominal = nominal
            self.gain = gain
            self.gains = gains
            self.performance_gain, self.lam = performance_gain, lam
            self._compiled = None
            if compiled and T is float:  # the same law, traced to C (codegen.functions)
                self._compiled = improved_function(nominal, gain, gains)
                self._buffer = np.zeros((1, self._compiled.n_in))
                self._out = np.zeros((1, self._compiled.n_out))
                self._call = self._compiled.bind(self._buffer, self._out)
            self.state_port = self.DeclareVectorInputPort("state", 8)
            self.reference_port = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
            self.applied_port = self.DeclareVectorInputPort("applied_tau", 2)
            nz = IMPROVED_STATE_SIZE
            self.DeclareContinuousState(BasicVector_[T](np.zeros(nz)), 0, 0, nz)
            # z(0) from the first measurement (`initial_observer_state`): an event of the
            # system, so it also holds after Drake's SetRandomContext (the sweeps)
            self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
            self.tau_port = self.DeclareVectorOutputPort(
                "tau",
                2,
                self._calc_tau,
                prerequisites_of_calc={
                    self.xc_ticket(),
                    self.state_port.ticket(),
                    self.reference_port.ticket(),
                },
            )
            self.z_port = _declare_performance_port(self, performance_gain, lam)

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self, other.nominal, other.gain, other.gains, False, other.performance_gain,
                other.lam, converter,
            )  # fmt: skip

        def _law(self, context, with_applied: bool):
            x = self.state_port.Eval(context)
            ref = self.reference_port.Eval(context)
            z = context.get_continuous_state_vector().CopyToVector()
            applied = None
            if with_applied and self.applied_port.HasValue(context):
                applied = self.applied_port.Eval(context)
            if self._compiled is not None:
                buf = self._buffer[0]
                buf[0:8], buf[8:18], buf[18:26] = x, ref, z
                buf[26:28] = 0.0 if applied is None else applied
                buf[28] = 0.0 if applied is None else 1.0
                self._call()
                out = self._out[0].copy()  # the buffer is reused by the next call
                return out[0:2], out[2:]
            tau, zdot, _ = improved_law(x, ref, z, self.nominal, self.gain, self.gains, applied)
            return tau, zdot

        def _initialize(self, context, state):
            z0 = initial_observer_state(self.state_port.Eval(context), self.nominal, self.gains)
            state.get_mutable_continuous_state().SetFromVector(z0)

        def _calc_tau(self, context, output):
            output.SetFromVector(self._law(context, with_applied=False)[0])

        def DoCalcTimeDerivatives(self, context, derivatives):
            derivatives.get_mutable_vector().SetFromVector(self._law(context, True)[1])

    return Impl


ImprovedController = ImprovedController_[None]
