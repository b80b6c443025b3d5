"""The flexible-joint arm as a Drake LeafSystem (a thin wrapper over `dynamics`).

Ports:
  input  "tau"          motor torques (2), N m
  input  "disturbance"  link-side external torques tau_ext of (13) (2), N m; optional,
                        zero if unconnected
  input  "motor_disturbance"  motor-side external torques tau_m of (14) (2), N m;
                        optional, zero if unconnected
  output "state"        x = [q1, q2, theta1, theta2, dq1, dq2, dtheta1, dtheta2]

The default state is at rest at the static equilibrium of the link pose `q0`
(default 0, the paper's start).

The physical parameters live in the Context as a numeric parameter (in
`PARAM_FIELDS` order), so a Monte Carlo sweep can change them without
rebuilding the diagram. The system supports scalar conversion to AutoDiffXd
and symbolic Expression.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.containers import namedview
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from fjr_drake.codegen.functions import plant_function
from fjr_drake.codegen.tape import row_slots
from fjr_drake.model import dynamics
from fjr_drake.model.params import ArmParams, ParamsView

__all__ = ["STATE_FIELDS", "ArmState", "FlexibleJointArm", "FlexibleJointArm_"]

STATE_FIELDS = ("q1", "q2", "theta1", "theta2", "dq1", "dq2", "dtheta1", "dtheta2")
ArmState = namedview("ArmState", STATE_FIELDS)


@TemplateSystem.define("FlexibleJointArm_")
def FlexibleJointArm_(T):
    class Impl(LeafSystem_[T]):
        """Equations (13)-(14) of the paper."""

        def _construct(
            self, params: ArmParams | None = None, q0=None, compiled=False, converter=None
        ):
            LeafSystem_[T].__init__(self, converter)
            self.params = ArmParams() if params is None else params
            self.q0 = np.zeros(2) if q0 is None else np.asarray(q0, dtype=float)
            if not isinstance(self.params, ArmParams):
                raise TypeError(f"params must be an ArmParams, got {type(self.params).__name__}")
            self._param_index = self.DeclareNumericParameter(
                BasicVector_[T](np.array(self.params.to_vector()))
            )
            # Default state: at rest at the static equilibrium of q0 (the paper's start: 0).
            self._state_index = self.DeclareContinuousState(
                BasicVector_[T](dynamics.static_equilibrium(self.q0, self.params)), 4, 4, 0
            )
            self.tau_port = self.DeclareVectorInputPort("tau", 2)
            self.disturbance_port = self.DeclareVectorInputPort("disturbance", 2)
            self.motor_disturbance_port = self.DeclareVectorInputPort("motor_disturbance", 2)
            # computed by Drake (C++), not by a Python callback
            self.state_port = self.DeclareStateOutputPort("state", self._state_index)
            # The compiled C version of the same equations (float only; codegen.functions).
            self._compiled = None
            if compiled and T is float:
                self._compiled = plant_function()
                # preallocated rows and a bound call: no allocation per evaluation
                self._buffer = np.zeros((1, self._compiled.n_in))
                self._xdot = np.zeros((1, self._compiled.n_out))
                self._call = self._compiled.bind(self._buffer, self._xdot)
                self._row, self._xdot_row = self._buffer[0], self._xdot[0]
                # the input row's layout (`plant_function`): x, tau, tau_ext, tau_m, params
                nx, nu = self.state_port.size(), self.tau_port.size()
                n_par = self._compiled.n_in - nx - 3 * nu
                self._slots = row_slots(nx, nu, nu, nu, n_par)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, other.q0, converter=converter)

        def params_view(self, context):
            """The parameters held in `context`, as attributes (scalar type T)."""
            return ParamsView(context.get_numeric_parameter(self._param_index).CopyToVector())

        def set_params(self, context, params: ArmParams) -> None:
            """Write `params` into `context` (no rebuild needed)."""
            context.get_mutable_numeric_parameter(self._param_index).SetFromVector(
                np.array(params.to_vector())
            )

        def set_state(self, context, x) -> None:
            context.SetContinuousState(np.asarray(x))

        def DoCalcTimeDerivatives(self, context, derivatives):
            if self._compiled is not None:
                # The hot loop of the default path: each pydrake call here costs about
                # 1 us, so every input is read once, straight into the compiled call's
                # row (the state from the port Drake computes: one call, where the
                # context's vector and its copy are two), and the result is written
                # by the derivatives' own SetFromVector (one call, not two).
                row, (xs, us, es, ms, ps) = self._row, self._slots
                row[xs] = self.state_port.Eval(context)
                row[us] = self.tau_port.Eval(context)
                d, m = self.disturbance_port, self.motor_disturbance_port
                row[es] = d.Eval(context) if d.HasValue(context) else 0.0
                row[ms] = m.Eval(context) if m.HasValue(context) else 0.0
                row[ps] = context.get_numeric_parameter(self._param_index).get_value()
                self._call()
                derivatives.SetFromVector(self._xdot_row)
                return
            x = context.get_continuous_state_vector().CopyToVector()
            tau = self.tau_port.Eval(context)
            tau_ext = tau_motor = None
            if self.disturbance_port.HasValue(context):
                tau_ext = self.disturbance_port.Eval(context)
            if self.motor_disturbance_port.HasValue(context):
                tau_motor = self.motor_disturbance_port.Eval(context)
            xdot = dynamics.state_derivative(x, tau, self.params_view(context), tau_ext, tau_motor)
            derivatives.get_mutable_vector().SetFromVector(xdot)

    return Impl


FlexibleJointArm = FlexibleJointArm_[None]
