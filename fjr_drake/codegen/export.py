"""The discrete-time controller as standalone C99 for a drive (`fjr export`).

`write_controller` traces `laws.discrete.initial_state` and `discrete_step` of one law
(its design and constants baked in as literals) and writes two files:

    NAME.h   the sizes, the period, the layouts of y, ref and w, the constants, and
    NAME.c   NAME_init(y, ref, w) and NAME_step(y, ref, w, tau, w_next)

The code is the tracer's (`codegen.tape`): one `const double` per operation, only
`<math.h>` (sqrt, sin, cos, pow, fmin, fmax), no allocation, no global state, no
branches; the operations the outputs do not need are left out (so that
`-Wall -Wextra -Werror -pedantic` has nothing to say). Every output is computed before
any is written, so `w_next` may be `w` (the step in place). The same arithmetic as
the Python step in the same order, compiled without `-ffast-math` (ISO C99 contracts no
floating-point expression), gives the same numbers: `tests/codegen/test_export.py`
replays a logged run through it.

`load_exported` builds the two files into a shared library and returns the step and
initial functions in the form `systems.controllers.DiscreteController` takes: the
simulation then runs the exported code in the loop (software in the loop).
"""

from __future__ import annotations

import ctypes
import re
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from fjr_drake.codegen.functions import discrete_tapes
from fjr_drake.codegen.tape import Sym, _c, cache_dir, compiler, source_digest
from fjr_drake.errors import CompilerNotFound
from fjr_drake.laws.discrete import DiscreteLaw, measurement_size, state_layout
from fjr_drake.laws.reference import reference_size
from fjr_drake.model.dynamics import is_chain

__all__ = [
    "STRICT_FLAGS",
    "ExportedController",
    "describe",
    "load_exported",
    "write_controller",
]

#: How the exported files must compile (the test and `docs/deploy.md` use these).
STRICT_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")

_TEMP = re.compile(r"\bt(\d+)\b")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def _live_lines(lines: list[str], outputs) -> list[str]:
    """The tape lines the outputs depend on, in order (dead-code elimination)."""
    needed = {int(m) for y in outputs if isinstance(y, Sym) for m in _TEMP.findall(y.name)}
    keep = []
    for line in reversed(lines):
        head, _, body = line.partition(" = ")
        index = int(head.rsplit("t", 1)[1])
        if index in needed:
            keep.append(line)
            needed.update(int(m) for m in _TEMP.findall(body))
    return keep[::-1]


def _rename_inputs(text: str, names: list[tuple[str, int]]) -> str:
    """`in[i]` -> the argument and index it stands for (`names`: (array, size) in order)."""
    bounds, start = [], 0
    for name, size in names:
        bounds.append((start, start + size, name))
        start += size

    def repl(match: re.Match) -> str:
        i = int(match.group(1))
        for lo, hi, name in bounds:
            if lo <= i < hi:
                return f"{name}[{i - lo}]"
        raise ValueError(f"input {i} outside the layout")

    return re.sub(r"\bin\[(\d+)\]", repl, text)


def _function(signature: str, lines: list[str], outputs, names, targets, unused: list[str]) -> str:
    """One C function: the live tape, every output into a local first, then stored."""
    body = [_rename_inputs(line, names) for line in _live_lines(lines, outputs)]
    results = [
        f"const double r{k} = {_rename_inputs(_c(y), names)};" for k, y in enumerate(outputs)
    ]
    stores = [f"{target} = r{k};" for k, target in enumerate(targets)]
    voids = [f"(void){name};" for name in unused]
    text = "\n    ".join([*voids, *body, *results, *stores])
    return f"{signature}\n{{\n    {text}\n}}\n"


def _layout_lines(law: DiscreteLaw) -> list[str]:
    nj = law.n_joints
    joints = [str(i + 1) for i in range(nj)]
    angles = [f"q{j}" for j in joints] + [f"theta{j}" for j in joints]
    speeds = [f"dq{j}" for j in joints] + [f"dtheta{j}" for j in joints]
    y = angles + (speeds if law.sampling.speed == "sensor" else [])
    lines = [
        f"y    = [{', '.join(y)}] ({'rad, rad/s' if len(y) > len(angles) else 'rad'}): "
        "the measurement at the sample",
        "ref  = [q_d, dq_d, ddq_d, d3q_d, d4q_d] (rad, rad/s, ..., per joint): the "
        "reference at the sample",
        f"tau  = the torque to hold until the next sample (N m, {nj} joints)",
        "w    = the controller's state:",
    ]
    layout = state_layout(law)
    parts = {
        "angles": "the previous sample's angles",
        "speeds": "the speed estimate",
        "law": "the law's own state (observers, estimates, integral)",
        "pending": "the torque computed at the last sample, applied at this one",
        "held": "the torque held over the current period",
    }
    for field, meaning in parts.items():
        part = getattr(layout, field)
        if part.stop > part.start:
            lines.append(f"       w[{part.start}..{part.stop - 1}]  {meaning}")
    return lines


def _wrapped(label: str, items: dict, width: int = 84) -> list[str]:
    """`label: k = v, k = v, ...` over lines of at most `width` characters."""
    lines, line = [], f"{label}:"
    for key, value in items.items():
        text = f" {key} = {value:.10g}," if isinstance(value, float) else f" {key} = {value},"
        if len(line) + len(text) > width:
            lines.append(line)
            line = "   "
        line += text
    lines.append(line.rstrip(","))
    return lines


def describe(law: DiscreteLaw) -> list[str]:
    """What the exported code has baked in: the nominal arm, the law's constants and its
    H-infinity gain, for the header's comment."""
    from dataclasses import asdict, fields

    if is_chain(law.nominal):  # its joints and per-joint numbers (the model file the rest)
        arm = {"joints": ", ".join(law.nominal.structure.joint_names)}
        arm.update({k: str(np.round(v, 10).tolist()) for k, v in law.nominal.to_dict().items()})
    else:
        arm = {f.name: getattr(law.nominal, f.name) for f in fields(law.nominal)}
    constants = {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(law.constants).items()
    }
    lines = [
        *_wrapped("nominal arm (the model; SI units)", arm),
        *_wrapped(f"{law.controller} constants", constants),
    ]
    if law.gain is not None:

        def matrix(m) -> str:
            rows = (", ".join(f"{v:.12g}" for v in row) for row in np.asarray(m, float))
            return "[" + ", ".join(f"[{r}]" for r in rows) + "]"

        lines += _wrapped(
            "H-infinity gain", {"P": matrix(law.gain.P), "(D^T D)^-1": matrix(law.gain.dtd_inv)}
        )
    return lines


def write_controller(
    law: DiscreteLaw, out: str | Path, name: str = "fjr_controller", about: list[str] = ()
) -> tuple[Path, Path]:
    """Write `out/NAME.h` and `out/NAME.c` (module docstring); `about` are lines for the
    header's comment (where the law comes from: the scenario, its constants)."""
    if not _NAME.match(name):
        raise ValueError(f"--name must be a C identifier (letters, digits, _), got {name!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (step, step_out), (init, init_out) = discrete_tapes(law)
    ny, nw, nj = measurement_size(law), state_layout(law).size, law.n_joints
    up = name.upper()
    sig_init = (
        f"void {name}_init(const double y[{up}_N_Y], const double ref[{up}_N_REF], "
        f"double w[{up}_N_W])"
    )
    sig_step = (
        f"void {name}_step(const double y[{up}_N_Y], const double ref[{up}_N_REF], "
        f"const double w[{up}_N_W], double tau[{up}_N_TAU], double w_next[{up}_N_W])"
    )
    s = law.sampling
    limit = ", ".join(f"{v:g}" for v in s.torque_limit) if s.torque_limit else "none"
    comment = [
        f"{name}: the {law.controller} law as the discrete-time controller of a drive,",
        "generated by `fjr export` (fjr_drake); do not edit: export it again.",
        "",
        *about,
        "",
        f"Sampling period {s.period:g} s; speeds: {s.speed}"
        + (f" (filter cutoff {s.speed_filter:g} 1/s)" if s.speed == "difference" else "")
        + f"; delay: {s.delay_samples} sample(s); torque limit (N m): {limit}.",
        "",
        *_layout_lines(law),
        "",
        f"At start: {name}_init(y_0, ref_0, w). At every sample t_k: read y_k and ref_k,",
        f"{name}_step(y_k, ref_k, w, tau, w) (w_next may be w), hold tau until t_k+1.",
        "No allocation, no global state, only <math.h>; compile as C99.",
    ]
    guard = f"{up}_H"
    header = "\n".join(
        [
            "/*",
            *[f" * {line}".rstrip() for line in comment],
            " */",
            f"#ifndef {guard}",
            f"#define {guard}",
            "",
            f"#define {up}_PERIOD {s.period!r} /* s */",
            f"#define {up}_N_Y {ny}",
            f"#define {up}_N_REF {reference_size(nj)}",
            f"#define {up}_N_W {nw}",
            f"#define {up}_N_TAU {nj}",
            "",
            f"{sig_init};",
            f"{sig_step};",
            "",
            f"#endif /* {guard} */",
            "",
        ]
    )
    init_names = [("y", ny), ("ref", reference_size(nj))]
    step_names = [("y", ny), ("ref", reference_size(nj)), ("w", nw)]
    source = "\n".join(
        [
            f"/* {name}.c: see {name}.h. Generated by `fjr export`; do not edit. */",
            "#include <math.h>",
            "",
            f'#include "{name}.h"',
            "",
            _function(
                sig_init, init.lines, init_out, init_names, [f"w[{k}]" for k in range(nw)],
                ["y", "ref"],
            ),
            _function(
                sig_step, step.lines, step_out, step_names,
                [f"tau[{k}]" for k in range(nj)] + [f"w_next[{k}]" for k in range(nw)],
                ["y", "ref", "w"],
            ),
        ]
    )  # fmt: skip
    h_path, c_path = out / f"{name}.h", out / f"{name}.c"
    h_path.write_text(header)
    c_path.write_text(source)
    return h_path, c_path


class ExportedController:
    """The exported C loaded through ctypes: `step(y, ref, w) -> (tau, w_next)` and
    `initial(y, ref) -> w` on float arrays (what `DiscreteController` takes)."""

    def __init__(self, library: Path, name: str, ny: int, nw: int, nj: int) -> None:
        self.path = Path(library)
        self._lib = ctypes.CDLL(str(library))
        ptr = ctypes.POINTER(ctypes.c_double)
        self._init = self._lib[f"{name}_init"]
        self._step = self._lib[f"{name}_step"]
        self._init.argtypes = [ptr] * 3
        self._step.argtypes = [ptr] * 5
        self._ptr = ptr
        self.ny, self.nw, self.nj = ny, nw, nj

    def _p(self, a: np.ndarray):
        return a.ctypes.data_as(self._ptr)

    def initial(self, y, ref) -> np.ndarray:
        y, ref = (np.ascontiguousarray(v, dtype=float) for v in (y, ref))
        w = np.zeros(self.nw)
        self._init(self._p(y), self._p(ref), self._p(w))
        return w

    def step(self, y, ref, w) -> tuple[np.ndarray, np.ndarray]:
        y, ref, w = (np.ascontiguousarray(v, dtype=float) for v in (y, ref, w))
        tau, w_next = np.zeros(self.nj), np.zeros(self.nw)
        self._step(self._p(y), self._p(ref), self._p(w), self._p(tau), self._p(w_next))
        return tau, w_next


def load_exported(directory: str | Path, law: DiscreteLaw, name: str = "fjr_controller"):
    """Build `directory/NAME.c` (with `STRICT_FLAGS`, into the cache, by its hash) and load
    it: an `ExportedController` for `law`'s sizes (software in the loop)."""
    directory = Path(directory)
    source = directory / f"{name}.c"
    if not source.is_file():
        raise FileNotFoundError(f"{source}: no exported controller there (run `fjr export`)")
    cc = compiler()
    if cc is None:
        raise CompilerNotFound("the exported controller")
    text = source.read_text() + (directory / f"{name}.h").read_text()
    lib = cache_dir() / f"{name}_exported_{source_digest(text)}.so"
    if not lib.exists():
        with tempfile.TemporaryDirectory(dir=cache_dir()) as tmp:
            tmp_lib = Path(tmp) / lib.name
            command = [cc, *STRICT_FLAGS, "-shared", "-fPIC", f"-I{directory}", str(source)]
            done = subprocess.run(
                [*command, "-o", str(tmp_lib), "-lm"], capture_output=True, text=True
            )
            if done.returncode != 0:
                raise ValueError(f"{source} does not compile: {done.stderr.strip()[:500]}")
            tmp_lib.replace(lib)
    return ExportedController(
        lib, name, measurement_size(law), state_layout(law).size, law.n_joints
    )
