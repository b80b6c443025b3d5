"""The tracer: record a pure function's arithmetic on a tape and compile it to C.

The physics and the control laws are written once, as generic scalar code
(`model.dynamics`, `laws`, `model.jet`). `trace` runs such a function on `Sym`
placeholders, which record every arithmetic operation on a tape: one C
statement per operation, so every shared intermediate value is computed once
(common subexpressions come for free, unlike a symbolic tree). `compile_tape`
writes the tape as a C function, builds it with the system's C compiler into
a cache directory keyed by the source's hash, and loads it with ctypes.

The generated code is not a second model: it is the same Python functions,
traced. tests/codegen/ check it against the Python evaluation.

Each operation is also recorded with its operands (`Tape.ops`), so that
`codegen.jacobian` can differentiate a tape in forward mode, onto the same tape.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import itertools
import math
import numbers
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from fjr_drake import cache
from fjr_drake.cache import cache_dir
from fjr_drake.errors import CompilerNotFound, EnvironmentFault, one_line

__all__ = [
    "Compiled",
    "Sym",
    "Tape",
    "build_library",
    "cache_dir",
    "compile_tape",
    "compiler",
    "load_library",
    "row_slots",
    "source_digest",
]


class Tape:
    """The recorded operations of one traced function."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        # per line: (result, operation, operands), each operand a name or a float
        self.ops: list[tuple] = []
        self.n = 0
        self.n_inputs = 0

    def emit(self, expr: str, op: str = "raw", args: tuple = ()) -> Sym:
        """A new temporary holding `expr`, recorded as `op` on `args` ("raw": C that is
        not differentiated, e.g. a derivative's own guard)."""
        name = f"t{self.n}"
        self.n += 1
        self.lines.append(f"const double {name} = {expr};")
        self.ops.append((name, op, args))
        return Sym(self, name)

    def inputs(self, n: int) -> np.ndarray:
        out = np.empty(n, dtype=object)
        for i in range(n):
            out[i] = Sym(self, f"in[{self.n_inputs + i}]")
        self.n_inputs += n
        return out


def _c(value) -> str:
    if isinstance(value, Sym):
        return value.name
    return repr(_operand(value))


def _text(operand) -> str:
    """The C text of a recorded operand."""
    return operand if isinstance(operand, str) else repr(operand)


def _operand(value):
    """A recorded operand: a Sym's name, or a finite float."""
    if isinstance(value, Sym):
        return value.name
    if isinstance(value, numbers.Real):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"non-finite constant {v!r} in traced code")
        return v
    raise TypeError(f"cannot trace {type(value).__name__}")


class Sym:
    """A placeholder scalar that records operations on its tape."""

    __slots__ = ("name", "tape")
    __array_ufunc__ = None

    def __init__(self, tape: Tape, name: str) -> None:
        self.tape = tape
        self.name = name

    def _bin(self, op, other, reflected=False):
        if isinstance(other, numbers.Real) and not isinstance(other, Sym):
            o = float(other)
            # fold the identities that the generic code produces (0 * x, x + 0, x * 1)
            if op == "*" and o == 0.0:
                return 0.0
            if op == "*" and o == 1.0:
                return self
            if op in "+-" and o == 0.0:
                return self if not (reflected and op == "-") else -self
        a, b = (_operand(other), self.name) if reflected else (self.name, _operand(other))
        return self.tape.emit(f"{_text(a)} {op} {_text(b)}", op, (a, b))

    def __add__(self, o):
        return self._bin("+", o)

    def __radd__(self, o):
        return self._bin("+", o, True)

    def __sub__(self, o):
        return self._bin("-", o)

    def __rsub__(self, o):
        return self._bin("-", o, True)

    def __mul__(self, o):
        return self._bin("*", o)

    def __rmul__(self, o):
        return self._bin("*", o, True)

    def __truediv__(self, o):
        return self._bin("/", o)

    def __rtruediv__(self, o):
        return self._bin("/", o, True)

    def __neg__(self):
        return self.tape.emit(f"-{self.name}", "neg", (self.name,))

    def __pow__(self, n):
        if not isinstance(n, Sym) and n == 2:
            return self.tape.emit(f"{self.name} * {self.name}", "*", (self.name, self.name))
        e = _operand(n)
        return self.tape.emit(f"pow({self.name}, {_text(e)})", "pow", (self.name, e))

    def sin(self):
        return self.tape.emit(f"sin({self.name})", "sin", (self.name,))

    def cos(self):
        return self.tape.emit(f"cos({self.name})", "cos", (self.name,))

    def sqrt(self):
        return self.tape.emit(f"sqrt({self.name})", "sqrt", (self.name,))

    def clip_to(self, lo, hi):
        """min(max(self, lo), hi), as C99's fmin and fmax (`laws.discrete.clip`)."""
        lo, hi = _operand(lo), _operand(hi)
        return self.tape.emit(
            f"fmin(fmax({self.name}, {_text(lo)}), {_text(hi)})", "clip", (self.name, lo, hi)
        )


class Compiled:
    """A traced function compiled to C: call(inputs) -> outputs, single or batched."""

    def __init__(self, lib_path: Path, n_in: int, n_out: int, name: str) -> None:
        self.path = Path(lib_path)  # the cached library; its name holds the source digest
        self._lib = load_library(self.path)
        self.n_in, self.n_out, self.name = n_in, n_out, name
        self._one = self._lib[name]
        self._many = self._lib[name + "_batch"]
        ptr = ctypes.POINTER(ctypes.c_double)
        self._one.argtypes = [ptr, ptr]
        self._many.argtypes = [ctypes.c_long, ptr, ptr]
        self._ptr = ptr

    def __call__(self, inputs, out=None) -> np.ndarray:
        inputs = np.ascontiguousarray(inputs, dtype=float)
        if inputs.shape != (self.n_in,):
            raise ValueError(f"{self.name}: expected {self.n_in} inputs, got {inputs.shape}")
        out = np.empty(self.n_out) if out is None else out
        self._one(inputs.ctypes.data_as(self._ptr), out.ctypes.data_as(self._ptr))
        return out

    def bind(self, inputs: np.ndarray, outputs: np.ndarray):
        """A zero-argument callable evaluating row-major `inputs` (N, n_in) into
        `outputs` (N, n_out) in place: the hot-loop form, with no allocation."""
        if not (inputs.flags.c_contiguous and outputs.flags.c_contiguous):
            raise ValueError("bind needs C-contiguous float arrays")
        if inputs.dtype != np.float64 or outputs.dtype != np.float64:
            raise ValueError("bind needs float64 arrays")
        n = inputs.size // self.n_in
        if inputs.size != n * self.n_in or outputs.size != n * self.n_out:
            raise ValueError(f"{self.name}: buffers do not hold whole rows")
        # A handle of its own without argtypes, its arguments made once: ctypes then
        # passes them as they are, where the POINTER argtypes of `_many` check and
        # convert each argument on every call (0.46 against 1.03 us a call, measured).
        many = self._lib[self.name + "_batch"]  # CDLL's [] gives a new handle
        many.restype = None
        call = functools.partial(
            many,
            ctypes.c_long(n),
            ctypes.c_void_p(inputs.ctypes.data),
            ctypes.c_void_p(outputs.ctypes.data),
        )
        call.keepalive = (inputs, outputs)  # the pointers are only valid while these live
        return call

    def batch(self, inputs) -> np.ndarray:
        """inputs (N, n_in) row-major -> outputs (N, n_out)."""
        inputs = np.ascontiguousarray(inputs, dtype=float)
        if inputs.ndim != 2 or inputs.shape[1] != self.n_in:
            raise ValueError(f"{self.name}: expected (N, {self.n_in}) inputs, got {inputs.shape}")
        out = np.empty((inputs.shape[0], self.n_out))
        self._many(inputs.shape[0], inputs.ctypes.data_as(self._ptr), out.ctypes.data_as(self._ptr))
        return out


def row_slots(*sizes: int) -> list[slice]:
    """The consecutive slices of a compiled call's input row that hold parts of `sizes`
    (made once, so that the hot loop fills the row without arithmetic)."""
    ends = np.cumsum([0, *sizes])
    return [slice(int(a), int(b)) for a, b in itertools.pairwise(ends)]


def compiler() -> str | None:
    """The C compiler, or None (then the fast paths are unavailable)."""
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")


def source_digest(src: str) -> str:
    """The cache key of a C source: the first 20 hex digits of its SHA-256."""
    return hashlib.sha256(src.encode()).hexdigest()[:20]


def _inputs_digest(src: str, flags: tuple[str, ...]) -> str:
    """What a library is built from (its manifest's inputs): the source and the flags."""
    return hashlib.sha256("\0".join([src, *flags]).encode()).hexdigest()


def build_library(
    src: str,
    name: str,
    flags: tuple[str, ...] = ("-O2", "-shared", "-fPIC", "-std=c99"),
    subdir: str = "",
    digest: str | None = None,
) -> Path:
    """Build the C source `src` into `cache_dir()/[subdir/]{name}_{digest}.so` (once;
    `digest` defaults to `source_digest(src)`) and return the library's path.

    A cached library is used only after `cache.verified` has checked it (owner,
    mode, manifest, content digest); a bad one is removed and rebuilt, with one line."""
    folder = cache.cache_subdir(subdir) if subdir else cache.cache_dir()
    lib = folder / f"{name}_{source_digest(src) if digest is None else digest}.so"
    inputs = _inputs_digest(src, flags)
    if cache.verified(lib, inputs) is not None:
        return lib
    cc = compiler()
    if cc is None:
        raise CompilerNotFound()
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        # A relative file name: the library then holds no temporary path, so that two
        # processes building it write the same bytes.
        (Path(tmp) / f"{name}.c").write_text(src)
        # -O2 without -ffast-math: the result must match Python's IEEE arithmetic.
        command = [cc, *flags, f"{name}.c", "-o", "lib.so", "-lm"]
        try:
            subprocess.run(command, check=True, capture_output=True, cwd=tmp)
        except subprocess.CalledProcessError as exc:
            tail = exc.stderr.decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
            raise EnvironmentFault(
                f"the C compiler {cc} failed on the generated {name}.c (exit "
                f"{exc.returncode}: {tail[0]}); check CC and the compiler's installation"
            ) from None
        except OSError as exc:
            raise EnvironmentFault(
                f"cannot run the C compiler {cc} ({exc.strerror}); set CC, or install gcc"
            ) from None
        data = (Path(tmp) / "lib.so").read_bytes()
    cache.publish(lib, data, inputs, {"source": f"{name}.c", "flags": list(flags), "cc": cc})
    return lib


def load_library(path: Path) -> ctypes.CDLL:
    """`dlopen` a library that `build_library` returned; a failure is an EnvironmentFault
    that names the library (and says how to rebuild it)."""
    try:
        return ctypes.CDLL(str(path))
    except OSError as exc:
        raise EnvironmentFault(
            f"cannot load the compiled library {path} ({one_line(exc)}); remove it to "
            "have it rebuilt"
        ) from None


def compile_tape(tape: Tape, outputs, name: str = "f") -> Compiled:
    """Write, build (cached by hash) and load the C function of `tape`."""
    outs = []
    for k, y in enumerate(outputs):
        outs.append(f"out[{k}] = {_c(y)};")
    body = "\n    ".join(tape.lines + outs)
    src = (
        "#include <math.h>\n"
        f"void {name}(const double* restrict in, double* restrict out) {{\n    {body}\n}}\n"
        f"void {name}_batch(long n, const double* restrict in, double* restrict out) {{\n"
        f"    for (long i = 0; i < n; ++i) {name}(in + i * {tape.n_inputs}, "
        f"out + i * {len(outs)});\n}}\n"
    )
    lib = build_library(src, name)
    return Compiled(lib, tape.n_inputs, len(outs), name)
