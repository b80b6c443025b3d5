"""The tracer: traced C is the Python function."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.codegen.tape import Tape, compile_tape
from fjr_drake.model import dynamics as dyn


def test_traced_code_is_the_python_function():
    tape = Tape()
    a, b = tape.inputs(2)
    f = compile_tape(tape, [dyn.sin(a) * b**3 / (1.0 + a * a) - dyn.sqrt(b * b + 1.0)], "t_ops")
    for a0, b0 in ((0.3, -1.2), (2.0, 0.5)):
        expected = np.sin(a0) * b0**3 / (1 + a0 * a0) - np.sqrt(b0 * b0 + 1)
        assert f(np.array([a0, b0]))[0] == pytest.approx(expected, rel=1e-15)
