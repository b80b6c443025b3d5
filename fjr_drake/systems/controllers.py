"""The controllers as Drake systems: thin wrappers over the pure laws of `fjr_drake.laws`.

Ports: input "state" (8), input "reference" (10: q_d and its derivatives 1 to 4,
as a `TrajectorySource` with output_derivative_order=4 writes them), output
"tau" (2). With `compiled=True` the same law runs as traced C
(`codegen.functions`), bit for bit the Python function's arithmetic.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from fjr_drake.codegen.functions import backstepping_function, baseline_function
from fjr_drake.laws.backstepping import (
    LAWS,
    BacksteppingConstants,
    HinfGain,
    backstepping_torque,
)
from fjr_drake.laws.baseline import BaselineConstants, baseline_torque
from fjr_drake.laws.reference import REFERENCE_SIZE
from fjr_drake.model.params import ArmParams

__all__ = ["BacksteppingController", "BaselineController"]


class BacksteppingController(LeafSystem):
    """A backstepping law as a Drake system (a thin wrapper of `backstepping_torque`).

    Ports: input "state" (8), input "reference" (10: q_d and its derivatives
    1 to 4, as a `TrajectorySource` with output_derivative_order=4 writes
    them), output "tau" (2).
    """

    def __init__(
        self,
        nominal: ArmParams,
        gain: HinfGain,
        constants: BacksteppingConstants,
        compiled: bool = False,
        law: str = "proposed",
    ):
        super().__init__()
        if law not in LAWS:
            raise ValueError(f"law must be one of {LAWS}, got {law!r}")
        self.nominal = nominal
        self.gain = gain
        self.constants = constants
        self.law = law
        self._compiled = None
        if compiled:  # the same law, traced and compiled to C (codegen.functions)
            self._compiled = backstepping_function(nominal, gain, constants, law)
            # preallocated rows and a bound call: no allocation per evaluation
            self._buffer = np.zeros((1, self._compiled.n_in))
            self._tau = np.zeros((1, self._compiled.n_out))
            self._call = self._compiled.bind(self._buffer, self._tau)
        self.state_port = self.DeclareVectorInputPort("state", 8)
        self.reference_port = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
        self.tau_port = self.DeclareVectorOutputPort("tau", 2, self._calc_tau)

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


class BaselineController(LeafSystem):
    """PID + feedforward as a Drake system; its state is the integral of theta_d - theta.

    Ports: input "state" (8), input "reference" (10), output "tau" (2).
    """

    def __init__(self, nominal: ArmParams, constants: BaselineConstants, compiled: bool = False):
        super().__init__()
        self.nominal = nominal
        self.constants = constants
        self._compiled = None
        if compiled:  # the same law, traced and compiled to C (codegen.functions)
            self._compiled = baseline_function(nominal, constants)
            self._buffer = np.zeros((1, self._compiled.n_in))
            self._out = np.zeros((1, self._compiled.n_out))
            self._call = self._compiled.bind(self._buffer, self._out)
        self.state_port = self.DeclareVectorInputPort("state", 8)
        self.reference_port = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
        self.DeclareContinuousState(BasicVector(np.zeros(2)), 0, 0, 2)
        self.tau_port = self.DeclareVectorOutputPort(
            "tau", 2, self._calc_tau, prerequisites_of_calc={self.all_sources_ticket()}
        )

    def _law(self, context):
        if self._compiled is not None:
            buf = self._buffer[0]
            buf[0:8] = self.state_port.Eval(context)
            buf[8:18] = self.reference_port.Eval(context)
            buf[18:20] = context.get_continuous_state_vector().CopyToVector()
            self._call()
            out = self._out[0].copy()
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
