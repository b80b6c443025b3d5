"""The Jacobian of a traced function, traced too: forward mode on the tape.

`tangents(tape, outputs, n_seed)` differentiates the operations that `codegen.tape`
recorded (`Tape.ops`) with respect to the tape's first `n_seed` inputs, by the chain
rule, operation by operation, in forward mode. The derivative of every operation is
written with the same `Sym` arithmetic onto the same tape, so it becomes C like the
function itself, after it, sharing its intermediate values; a derivative that is
identically zero (an operation that does not depend on the seeded inputs, or one
direction of it) costs nothing, by the tracer's folding of 0 * x and x + 0.

The result is exact up to rounding, not a finite difference: the closed loop's
Jacobian d xdot / d x for the stiff stepper (`codegen.stepper`, method "bdf").
tests/codegen/test_jacobian.py compares it with Drake's AutoDiffXd evaluation of the
same pure functions.
"""

from __future__ import annotations

from fjr_drake.codegen.tape import Sym, Tape

__all__ = ["tangents"]


def _value(tape: Tape, operand):
    """A recorded operand as a traceable value: a Sym of its name, or the float."""
    return Sym(tape, operand) if isinstance(operand, str) else operand


def _nonzero(value) -> bool:
    """Whether a tangent entry is not the constant 0 (a Sym, or a nonzero float)."""
    return isinstance(value, Sym) or value != 0.0


def _sqrt_slope(tape: Tape, root: Sym):
    """d sqrt(u) / du = 0.5 / sqrt(u), taken as 0 where sqrt(u) = 0: the norms of the
    laws are not differentiable at 0 (there the Jacobian is any element of their
    subdifferential; 0 keeps it finite)."""
    return tape.emit(f"({root.name} > 0.0 ? 0.5 / {root.name} : 0.0)")


def _clip_slope(tape: Tape, name: str, lo: float, hi: float):
    """d clip(u, lo, hi) / du: 1 strictly inside the limits, 0 outside (at a limit, where
    it has no derivative, 0: the clipped side's)."""
    return tape.emit(f"({name} > {lo!r} && {name} < {hi!r} ? 1.0 : 0.0)")


def tangents(tape: Tape, outputs, n_seed: int) -> list[list]:
    """d outputs / d inputs[:n_seed]: one row per output, each a list of n_seed entries
    (a Sym or the float 0.0), traced onto `tape` after its recorded operations.

    Only the operations recorded so far are differentiated; the rules are those of
    each operation `Sym` records (+, -, *, /, neg, pow with a constant exponent, sin,
    cos, sqrt, clip to constant limits)."""
    if n_seed > tape.n_inputs:
        raise ValueError(f"cannot seed {n_seed} of the tape's {tape.n_inputs} inputs")
    zero = [0.0] * n_seed
    tan: dict[str, list] = {}
    for j in range(n_seed):
        unit = list(zero)
        unit[j] = 1.0
        tan[f"in[{j}]"] = unit
    for name, op, args in list(tape.ops):  # the derivatives append to tape.ops
        d = [tan.get(a) if isinstance(a, str) else None for a in args]
        if all(x is None for x in d):
            continue  # independent of the seeded inputs
        d = [zero if x is None else x for x in d]
        v = [_value(tape, a) for a in args]
        out = Sym(tape, name)
        if op == "+":
            row = [da + db for da, db in zip(*d, strict=True)]
        elif op == "-":
            row = [da - db for da, db in zip(*d, strict=True)]
        elif op == "*":
            row = [da * v[1] + v[0] * db for da, db in zip(*d, strict=True)]
        elif op == "/":
            if any(_nonzero(db) for db in d[1]):
                inv = 1.0 / v[1]
                row = [(da - out * db) * inv for da, db in zip(*d, strict=True)]
            else:
                row = [da / v[1] for da in d[0]]
        elif op == "neg":
            row = [-da for da in d[0]]
        elif op == "pow":
            if isinstance(args[1], str):
                raise NotImplementedError("the derivative of pow with a traced exponent")
            e = args[1] - 1.0
            slope = args[1] * (1.0 if e == 0.0 else v[0] if e == 1.0 else v[0] ** e)
            row = [slope * da for da in d[0]]
        elif op in ("sin", "cos"):
            slope = v[0].cos() if op == "sin" else -v[0].sin()
            row = [slope * da for da in d[0]]
        elif op == "sqrt":
            slope = _sqrt_slope(tape, out)
            row = [slope * da for da in d[0]]
        elif op == "clip":
            if isinstance(args[1], str) or isinstance(args[2], str):
                raise NotImplementedError("the derivative of a clip to traced limits")
            slope = _clip_slope(tape, args[0], args[1], args[2])
            row = [slope * da for da in d[0]]
        else:
            raise NotImplementedError(f"no derivative for the operation {op!r} ({name})")
        tan[name] = row
    rows = []
    for y in outputs:
        rows.append(list(tan.get(y.name, zero)) if isinstance(y, Sym) else list(zero))
    return rows
