"""The compiled versions of the plant, the laws and the closed loop (via `codegen.tape`).

Each builder traces the same pure function the Python path calls and returns
a `Compiled` C function. Plant parameters are inputs (sweeps vary them); the
controllers' nominal model, gains and constants are baked in as constants,
and the compiled library is cached by the hash of its source.

Input layouts, for an arm of n joints (the paper's: n = 2, the 15 ArmParams; an n-joint
chain: its parameter vector, `model.chain.ChainParams.to_vector`, 13 n entries):
  plant:        [x (4n), tau (n), tau_ext (n), tau_motor (n), params] -> xdot (4n)
  backstepping: [x (4n), reference (5n)] -> tau (n)
  baseline:     [x (4n), reference (5n), integral (n)] -> [tau (n), d/dt integral (n)]
  improved:     [x (4n), reference (5n), z (4n), applied tau (n), weight (1)]
                -> [tau (n), dz/dt (4n)]; weight 1: the motor observer integrates the
                applied torque, 0: the law's own
  discrete:     [y (ny), reference (5n), w (nw)] -> [u (n), w_next (nw)]: one sample of
                the discrete-time controller (`laws.discrete.discrete_step`; ny and nw
                from `measurement_size` and `state_layout`)
  initial:      [y (ny), reference (5n)] -> w_0 (nw) (`laws.discrete.initial_state`)
  loop:         [x (4n), z (nz), reference (5n), tau_ext (n), tau_motor (n), params]
                -> [xdot (4n), zdot (nz), tau (n)]; z is the controller's state
                (`controller_state_size`: the baseline's integral, the improved law's
                observers) or empty

tau_ext is the external torque on the link side of (13), tau_motor the one on the
motor side of (14) (`N_DISTURBANCE` entries in all: a scenario's `disturbance.side`
decides which are fed).
"""

from __future__ import annotations

import functools
import json
from dataclasses import asdict

import numpy as np

from fjr_drake.codegen.tape import Compiled, Tape, compile_tape
from fjr_drake.laws.backstepping import BacksteppingConstants, HinfGain, backstepping_torque
from fjr_drake.laws.baseline import BaselineConstants, baseline_torque
from fjr_drake.laws.discrete import (
    DiscreteLaw,
    discrete_step,
    initial_state,
    measurement_size,
    state_layout,
)
from fjr_drake.laws.improved import (
    IMPROVED_STATE_SIZE,
    ImprovedGains,
    improved_law,
    improved_state_size,
)
from fjr_drake.laws.reference import reference_size
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.chain import ChainParams, ChainView
from fjr_drake.model.params import PARAM_FIELDS, ArmParams, ParamsView

__all__ = [
    "N_DISTURBANCE",
    "N_PARAMS",
    "backstepping_function",
    "baseline_function",
    "cache_key",
    "controller_state_size",
    "discrete_function",
    "discrete_tapes",
    "improved_function",
    "loop_function",
    "loop_tape",
    "param_count",
    "param_view",
    "plant_function",
]

N_PARAMS = len(PARAM_FIELDS)
#: The external torques of the paper arm's plant and loop layouts: link side (2), motor side
#: (2) (an n-joint arm's: 2 n).
N_DISTURBANCE = 4


def param_count(nominal) -> int:
    """Entries of the true plant's parameters in the plant and loop layouts."""
    return len(nominal.to_vector())


def param_view(nominal, values):
    """The true plant's parameters `values` (the tracer's inputs) read as `model.dynamics`
    reads an arm like `nominal` (the true plant shares its skeleton)."""
    if dyn.is_chain(nominal):
        return ChainView(nominal.structure, values)
    return ParamsView(values)


@functools.cache
def _plant_function(nominal) -> Compiled:
    n = dyn.n_joints(nominal)
    tape = Tape()
    x, tau, ext, ext_m = tape.inputs(4 * n), tape.inputs(n), tape.inputs(n), tape.inputs(n)
    par = tape.inputs(param_count(nominal))
    xdot = dyn.state_derivative(x, tau, param_view(nominal, par), ext, ext_m)
    return compile_tape(tape, xdot, "fjr_plant")


def plant_function(nominal=None) -> Compiled:
    """The plant (13)-(14) of arms like `nominal` (the paper's by default), parameters as
    inputs (layout "plant" above)."""
    if nominal is None or not dyn.is_chain(nominal):
        return _plant_function(ArmParams())
    return _plant_function(_Skeleton(nominal))


class _Skeleton:
    """An arm's skeleton, hashable, as the key of its plant function (the parameters are
    the function's inputs)."""

    def __init__(self, chain) -> None:
        self.structure = chain.structure
        self._chain = chain

    def to_vector(self):
        return self._chain.to_vector()

    def __hash__(self) -> int:
        return hash(self.structure)

    def __eq__(self, other) -> bool:
        return isinstance(other, _Skeleton) and self.structure == other.structure


def cache_key(*objs) -> str:
    """A text key of the objects a compiled function depends on (the in-process cache)."""
    parts = []
    for o in objs:
        if isinstance(o, HinfGain):
            parts.append([o.P.tolist(), o.dtd_inv.tolist()])
        elif isinstance(o, ChainParams):
            parts.append(repr(o.key()))
        elif hasattr(o, "__dataclass_fields__"):
            parts.append(asdict(o))
        else:
            parts.append(o)
    return json.dumps(parts, sort_keys=True, default=float)


_CACHE: dict[str, Compiled] = {}


def backstepping_function(
    nominal: ArmParams, gain: HinfGain, constants: BacksteppingConstants, law: str = "proposed"
) -> Compiled:
    key = "bs" + cache_key(law, nominal, gain, constants)
    if key not in _CACHE:
        n = dyn.n_joints(nominal)
        tape = Tape()
        x, ref = tape.inputs(4 * n), tape.inputs(reference_size(n))
        tau, _ = backstepping_torque(x, ref, nominal, gain, constants, law)
        _CACHE[key] = compile_tape(tape, tau, "fjr_backstepping")
    return _CACHE[key]


def baseline_function(nominal: ArmParams, constants: BaselineConstants) -> Compiled:
    key = "pid" + cache_key(nominal, constants)
    if key not in _CACHE:
        n = dyn.n_joints(nominal)
        tape = Tape()
        x, ref, integral = tape.inputs(4 * n), tape.inputs(reference_size(n)), tape.inputs(n)
        tau, err = baseline_torque(x, ref, integral, nominal, constants)
        _CACHE[key] = compile_tape(tape, np.concatenate([tau, err]), "fjr_baseline")
    return _CACHE[key]


def improved_function(nominal: ArmParams, gain: HinfGain, gains: ImprovedGains) -> Compiled:
    """The improved law (layout "improved" above)."""
    key = "imp" + cache_key(nominal, gain, gains)
    if key not in _CACHE:
        n = dyn.n_joints(nominal)
        tape = Tape()
        x, ref = tape.inputs(4 * n), tape.inputs(reference_size(n))
        z, applied = tape.inputs(improved_state_size(n)), tape.inputs(n)
        weight = tape.inputs(1)[0]
        tau, zdot, _ = improved_law(x, ref, z, nominal, gain, gains, applied, weight)
        _CACHE[key] = compile_tape(tape, np.concatenate([tau, zdot]), "fjr_improved")
    return _CACHE[key]


def discrete_tapes(law: DiscreteLaw):
    """The traced discrete-time controller: ((step tape, its outputs [u, w_next]),
    (initial tape, its outputs w_0)), layouts "discrete" and "initial" above."""
    ny, nw = measurement_size(law), state_layout(law).size
    nref = reference_size(dyn.n_joints(law.nominal))
    step = Tape()
    y, ref, w = step.inputs(ny), step.inputs(nref), step.inputs(nw)
    u, w_next = discrete_step(law, y, ref, w)
    init = Tape()
    y0, ref0 = init.inputs(ny), init.inputs(nref)
    w0 = initial_state(law, y0, ref0)
    return (step, [*u, *w_next]), (init, list(w0))


def discrete_function(law: DiscreteLaw) -> tuple[Compiled, Compiled]:
    """The discrete-time controller compiled: (step, initial) (layouts above)."""
    key = "dt" + cache_key(law.controller, law.nominal, law.constants, law.sampling)
    key += cache_key(law.gain) if law.gain is not None else ""
    if key not in _CACHE:
        (step, step_out), (init, init_out) = discrete_tapes(law)
        _CACHE[key] = (
            compile_tape(step, step_out, "fjr_step"),
            compile_tape(init, init_out, "fjr_initial"),
        )
    return _CACHE[key]


#: Entries of each controller's own state per joint (`controller_state_size`).
_STATE_PER_JOINT = {"baseline": 1, "improved": IMPROVED_STATE_SIZE // 2}


def controller_state_size(controller: str, n: int = 2) -> int:
    """Entries of the controller's own state on an arm of n joints: the baseline's integral
    (n), the improved law's observers (4 n), else none."""
    return _STATE_PER_JOINT.get(controller, 0) * n


def loop_tape(controller: str, nominal: ArmParams, constants, gain: HinfGain | None):
    """The traced closed loop (layout "loop" above): the tape and its outputs
    [xdot (4n), zdot (nz), tau (n)], for `loop_function` and the compiled stepper.

    `constants` are the controller's: `BaselineConstants`, `BacksteppingConstants`, or
    the improved law's resolved `ImprovedGains`."""
    n = dyn.n_joints(nominal)
    tape = Tape()
    x = tape.inputs(4 * n)
    nz = controller_state_size(controller, n)
    z = tape.inputs(nz) if nz else np.zeros(0)
    ref, ext, ext_m = tape.inputs(reference_size(n)), tape.inputs(n), tape.inputs(n)
    par = tape.inputs(param_count(nominal))
    if controller == "baseline":
        tau, zdot = baseline_torque(x, ref, z, nominal, constants)
    elif controller == "improved":
        tau, zdot, _ = improved_law(x, ref, z, nominal, gain, constants)
    else:
        tau, _ = backstepping_torque(x, ref, nominal, gain, constants, controller)
        zdot = np.zeros(0)
    xdot = dyn.state_derivative(x, tau, param_view(nominal, par), ext, ext_m)
    return tape, list(xdot) + list(zdot) + list(tau)


def loop_function(controller: str, nominal: ArmParams, constants, gain: HinfGain | None):
    """The closed loop's C function (layout "loop" above): the true plant's equations
    (parameters as inputs) under the controller `controller` on the `nominal` model."""
    key = cache_key(controller, nominal, constants)
    key += cache_key(gain) if gain is not None else ""
    if key in _CACHE:
        return _CACHE[key]
    tape, outputs = loop_tape(controller, nominal, constants, gain)
    _CACHE[key] = compile_tape(tape, outputs, "fjr_loop")
    return _CACHE[key]
