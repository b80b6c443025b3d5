"""The controllers as Drake systems: thin wrappers over the pure laws of `fjr_drake.laws`.

Ports, for an arm of n joints (the paper's: n = 2): input "state" (4n), input
"reference" (5n: q_d and its derivatives 1 to 4, as a `TrajectorySource` with
output_derivative_order=4 writes them), output "tau" (n), and output "z", the
performance output z = H s + D u_r of (8)
(`laws.backstepping.performance_output`, the signal gamma is about), when the
controller knows the design's H and D. With `compiled=True` the same law runs
as traced C (`codegen.functions`), bit for bit the Python function's arithmetic.

`ImprovedController` (the improved law, `laws.improved`) has a continuous state, its
observers z, set from the first measurement by an initialization event (the
bumpless start), and an optional input "applied_tau": the torque the motor
receives (after a hold and a saturation), which its motor observer integrates;
unconnected, the law's own output. tau does not depend on "applied_tau" (only
dz/dt does), so feeding the held torque back is no algebraic loop.

`DiscreteController` is any of these laws as the discrete-time controller a drive runs
(`laws.discrete`): a periodic discrete update at the sampling period, whose state is
the controller's whole state (speed estimate, observers or integral, pending and held
torque) and whose output "tau" is the held torque; nothing integrates between samples.
It runs the traced step (compiled), the Python function, or a step function from a C
library built from `fjr export`'s files (software in the loop).

The continuous ones are TemplateSystems over float and AutoDiffXd, so that Drake's `Linearize`
differentiates the closed loop (the Python law then runs on AutoDiffXd; the
compiled C serves the float system only). Not over Expression: Drake would then
evaluate the laws symbolically to find their direct feedthrough when a diagram
is built, and the jets make that expression enormous (about 210,000 characters
for one torque); without it Drake assumes feedthrough, which is the truth.
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.framework import BasicVector_, LeafSystem, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from fjr_drake.codegen.functions import (
    backstepping_function,
    baseline_function,
    discrete_function,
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
from fjr_drake.laws.discrete import (
    DiscreteLaw,
    discrete_step,
    initial_state,
    measurement_size,
    state_layout,
)
from fjr_drake.laws.improved import (
    ImprovedGains,
    improved_law,
    improved_state_size,
    initial_observer_state,
)
from fjr_drake.laws.reference import reference_size
from fjr_drake.model.dynamics import n_joints
from fjr_drake.model.params import ArmParams

#: The scalar types the controllers convert to (see the module docstring).
_SCALARS = [float, AutoDiffXd]

__all__ = [
    "BacksteppingController",
    "BacksteppingController_",
    "BaselineController",
    "BaselineController_",
    "DiscreteController",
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
            n = self.n = n_joints(nominal)
            self.state_port = self.DeclareVectorInputPort("state", 4 * n)
            self.reference_port = self.DeclareVectorInputPort("reference", reference_size(n))
            if self._compiled is not None:  # the row's layout: the state, the reference
                self._slots = row_slots(self.state_port.size(), self.reference_port.size())
            self.tau_port = self.DeclareVectorOutputPort("tau", n, self._calc_tau)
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
            n = self.n = n_joints(nominal)
            self.state_port = self.DeclareVectorInputPort("state", 4 * n)
            self.reference_port = self.DeclareVectorInputPort("reference", reference_size(n))
            self.DeclareContinuousState(BasicVector_[T](np.zeros(n)), 0, 0, n)
            self.tau_port = self.DeclareVectorOutputPort(
                "tau", n, self._calc_tau, prerequisites_of_calc={self.all_sources_ticket()}
            )
            self.z_port = _declare_performance_port(self, gain, lam)

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self, other.nominal, other.constants, False, other.gain, other.lam, converter
            )

        def _law(self, context):
            if self._compiled is not None:
                buf = self._buffer[0]
                n = self.n
                buf[0 : 4 * n] = self.state_port.Eval(context)
                buf[4 * n : 9 * n] = self.reference_port.Eval(context)
                buf[9 * n : 10 * n] = context.get_continuous_state_vector().CopyToVector()
                self._call()
                out = self._out[0].copy()  # the buffer is reused by the next call
                return out[0:n], out[n : 2 * n]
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
        continuous state is z = [zeta, d_hat, zeta_m, d_hat_m, d_ref, d_ref_m].

        Ports: "state" (4n), "reference" (5n), optional "applied_tau" (n); "tau" (n), and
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
            n = self.n = n_joints(nominal)
            self.state_port = self.DeclareVectorInputPort("state", 4 * n)
            self.reference_port = self.DeclareVectorInputPort("reference", reference_size(n))
            self.applied_port = self.DeclareVectorInputPort("applied_tau", n)
            nz = improved_state_size(n)
            self.DeclareContinuousState(BasicVector_[T](np.zeros(nz)), 0, 0, nz)
            # z(0) from the first measurement (`initial_observer_state`): an event of the
            # system, so it also holds after Drake's SetRandomContext (the sweeps)
            self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
            self.tau_port = self.DeclareVectorOutputPort(
                "tau",
                n,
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
                n, nz = self.n, z.size
                buf[0 : 4 * n], buf[4 * n : 9 * n], buf[9 * n : 9 * n + nz] = x, ref, z
                buf[9 * n + nz : 10 * n + nz] = 0.0 if applied is None else applied
                buf[10 * n + nz] = 0.0 if applied is None else 1.0
                self._call()
                out = self._out[0].copy()  # the buffer is reused by the next call
                return out[0:n], out[n:]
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


class _CompiledStep:
    """The traced step and initial functions (`discrete_function`) in the form
    `DiscreteController` calls: `step(y, ref, w) -> (tau, w_next)`, `initial(y, ref)`."""

    def __init__(self, law: DiscreteLaw):
        self._step, self._initial = discrete_function(law)
        self._nj = law.n_joints
        self._buf = np.zeros(self._step.n_in)
        self._out = np.zeros(self._step.n_out)

    def step(self, y, ref, w):
        ny, nr = y.size, ref.size
        buf = self._buf
        buf[:ny], buf[ny : ny + nr], buf[ny + nr :] = y, ref, w
        self._step(buf, self._out)
        return self._out[: self._nj].copy(), self._out[self._nj :].copy()

    def initial(self, y, ref):
        return self._initial(np.concatenate([y, ref]))


class _PythonStep:
    """The pure functions themselves (`laws.discrete`)."""

    def __init__(self, law: DiscreteLaw):
        self.law = law

    def step(self, y, ref, w):
        return discrete_step(self.law, y, ref, w)

    def initial(self, y, ref):
        return initial_state(self.law, y, ref)


class DiscreteController(LeafSystem):
    """A law as the discrete-time controller of `laws.discrete`: a thin wrapper of
    `initial_state` (an initialization event: the first measurement) and `discrete_step`
    (a periodic discrete update at t_k = k T from t = 0).

    Ports: input "state" (the measured state [q, theta, dq, dtheta]: the law reads its
    `measurement_size` first entries), input "reference" (q_d and its derivatives 1 to
    4); output "tau", the torque held over the current period (a state output: no direct
    feedthrough).

    `step` selects how the step is evaluated: "python" (the pure function), "compiled"
    (the same function traced to C, `codegen.functions.discrete_function`), or any
    object with `step(y, ref, w) -> (tau, w_next)` and `initial(y, ref) -> w` on float
    arrays (e.g. `fjr export`'s C loaded by `codegen.export.load_exported`: software in
    the loop).
    """

    def __init__(self, law: DiscreteLaw, step="compiled"):
        super().__init__()
        self.law = law
        self.layout = state_layout(law)
        self._ny = measurement_size(law)
        if step == "compiled":
            step = _CompiledStep(law)
        elif step == "python":
            step = _PythonStep(law)
        self._evaluate = step
        self.state_port = self.DeclareVectorInputPort("state", 4 * law.n_joints)
        self.reference_port = self.DeclareVectorInputPort("reference", reference_size(law.n_joints))
        self.DeclareDiscreteState(self.layout.size)
        self.DeclareInitializationDiscreteUpdateEvent(self._start)
        self.DeclarePeriodicDiscreteUpdateEvent(law.sampling.period, 0.0, self._sample)
        self.tau_port = self.DeclareVectorOutputPort(
            "tau", law.n_joints, self._calc_tau, prerequisites_of_calc={self.xd_ticket()}
        )

    def _inputs(self, context):
        y = self.state_port.Eval(context)[: self._ny]
        return np.asarray(y, float), np.asarray(self.reference_port.Eval(context), float)

    def _start(self, context, discrete_state):
        w0 = np.asarray(self._evaluate.initial(*self._inputs(context)), float)
        discrete_state.get_mutable_vector().SetFromVector(w0)

    def _sample(self, context, discrete_state):
        y, ref = self._inputs(context)
        w = context.get_discrete_state_vector().CopyToVector()
        _, w_next = self._evaluate.step(y, ref, w)
        discrete_state.get_mutable_vector().SetFromVector(np.asarray(w_next, float))

    def _calc_tau(self, context, output):
        output.SetFromVector(context.get_discrete_state_vector().value()[self.layout.held])
