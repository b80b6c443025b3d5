"""Compiled versions of the plant and controller equations (via `codegen`).

Each builder traces the same pure function the Python path calls and returns
a `Compiled` C function. Plant parameters are inputs (sweeps vary them); the
controllers' nominal model, gains and constants are baked in as constants,
and the compiled library is cached by the hash of its source.

Input layouts:
  plant:      [x (8), tau (2), tau_ext (2), params (15, PARAM_FIELDS order)] -> xdot (8)
  proposed:   [x (8), reference (10)] -> tau (2)
  baseline:   [x (8), reference (10), integral (2)] -> [tau (2), d/dt integral (2)]
"""

from __future__ import annotations

import functools
import json
from dataclasses import asdict

import numpy as np

from fjr_drake import dynamics as dyn
from fjr_drake.codegen import Compiled, Tape, compile_tape
from fjr_drake.controllers.backstepping import BacksteppingConstants, HinfGain, backstepping_torque
from fjr_drake.controllers.baseline import BaselineConstants, baseline_torque
from fjr_drake.params import PARAM_FIELDS, ArmParams
from fjr_drake.plant import ParamsView

N_PARAMS = len(PARAM_FIELDS)


@functools.cache
def plant_function() -> Compiled:
    tape = Tape()
    x, tau, ext, par = tape.inputs(8), tape.inputs(2), tape.inputs(2), tape.inputs(N_PARAMS)
    xdot = dyn.state_derivative(x, tau, ParamsView(par), ext)
    return compile_tape(tape, xdot, "fjr_plant")


def cache_key(*objs) -> str:
    parts = []
    for o in objs:
        if isinstance(o, HinfGain):
            parts.append([o.P.tolist(), o.dtd_inv.tolist()])
        elif hasattr(o, "__dataclass_fields__"):
            parts.append(asdict(o))
        else:
            parts.append(o)
    return json.dumps(parts, sort_keys=True, default=float)


_CACHE: dict[str, Compiled] = {}


def backstepping_function(
    nominal: ArmParams, gain: HinfGain, constants: BacksteppingConstants
) -> Compiled:
    key = "bs" + cache_key(nominal, gain, constants)
    if key not in _CACHE:
        tape = Tape()
        x, ref = tape.inputs(8), tape.inputs(10)
        tau, _ = backstepping_torque(x, ref, nominal, gain, constants)
        _CACHE[key] = compile_tape(tape, tau, "fjr_backstepping")
    return _CACHE[key]


def baseline_function(nominal: ArmParams, constants: BaselineConstants) -> Compiled:
    key = "pid" + cache_key(nominal, constants)
    if key not in _CACHE:
        tape = Tape()
        x, ref, integral = tape.inputs(8), tape.inputs(10), tape.inputs(2)
        tau, err = baseline_torque(x, ref, integral, nominal, constants)
        _CACHE[key] = compile_tape(tape, np.concatenate([tau, err]), "fjr_baseline")
    return _CACHE[key]
