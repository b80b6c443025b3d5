"""The result of a design (`LmiDesign`), its JSON file, and the stored default design."""

from __future__ import annotations

import functools
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fjr_drake.design.certificate import Certificate
from fjr_drake.design.polytope import (
    Vertex,
    build_vertices,
    controller_gain,
    frozen_array,
)
from fjr_drake.design.spec import DEFAULT_DESIGN_PATH, FORMAT, DesignSpec, design_spec_from_dict
from fjr_drake.errors import VerificationError

__all__ = ["MAX_DESIGN_BYTES", "LmiDesign", "default_design", "load_design"]

#: The largest design file read (bytes): the package's is 5 kB (a 2-joint design); an
#: n-joint one grows as n^2, far below this. A larger file is refused before it is parsed.
MAX_DESIGN_BYTES = 1 << 22

_INNER_LIST = re.compile(r"\[\s*([^\[\]{}\"]*?)\s*\]")


@dataclass(frozen=True, eq=False)
class LmiDesign:
    """A certified design: P, Q, gamma, and how it was obtained and checked."""

    spec: DesignSpec
    P: np.ndarray  # storage function E = s^T P s
    Q: np.ndarray  # Q = P^-1, the LMI variable
    gamma: float  # certified L2 gain bound
    gamma_min: float  # smallest feasible gamma for these bounds and Q >= q_floor I
    vertices: tuple[Vertex, ...]
    solver: str  # one of SOLVERS
    backend: str  # "drake" (MathematicalProgram) or "cvxpy"
    status: str  # "solved" (nothing else is ever returned)
    solver_status: str  # the solver's own status of the final solve
    solve_time: float  # s, summed over the SDPs solved
    n_solves: int  # SDPs solved (the gamma_min problem, then the final one, ...)
    certificate: Certificate
    gain: np.ndarray  # (D^T D)^-1 B2^T P at q2 = spec.nominal_q2, nominal model
    gain_norm_max: float  # max over a grid of the q2 range of ||gain(q2)||_2

    @property
    def H(self) -> np.ndarray:
        return self.spec.H_matrix

    @property
    def D(self) -> np.ndarray:
        return self.spec.D_matrix

    @property
    def bounds(self) -> dict[str, list[float]]:
        return self.spec.bounds

    @property
    def gain_norm(self) -> float:
        return float(np.linalg.norm(self.gain, 2))

    def gain_at(self, q2) -> np.ndarray:
        """The gain (D^T D)^-1 B2^T P at another pose (nominal model)."""
        return controller_gain(self.P, q2, self.spec)

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "P": self.P.tolist(),
            "Q": self.Q.tolist(),
            "gamma": self.gamma,
            "gamma_min": self.gamma_min,
            "H": self.spec.H,
            "D": self.spec.D,
            "bounds": self.bounds,
            "uncertainty": {
                "mass_range": self.spec.mass_range,
                "stiffness_range": self.spec.stiffness_range,
            },
            "vertices": [v.to_dict() for v in self.vertices],
            "solver": self.solver,
            "backend": self.backend,
            "status": self.status,
            "solver_status": self.solver_status,
            "solve_time": self.solve_time,
            "n_solves": self.n_solves,
            "certificate": self.certificate.to_dict(),
            "gain": self.gain.tolist(),
            "gain_norm": self.gain_norm,
            "gain_norm_max": self.gain_norm_max,
            "rule": self.spec.rule,
            "spec": self.spec.to_dict(),
        }

    def to_json(self, extra: Mapping | None = None) -> str:
        text = json.dumps({**self.to_dict(), **(extra or {})}, indent=2, allow_nan=False)
        # One line per row of numbers: matrices stay readable in the file.
        return _INNER_LIST.sub(lambda m: "[" + " ".join(m.group(1).split()) + "]", text) + "\n"

    @classmethod
    def from_dict(cls, data: Mapping) -> LmiDesign:
        if data.get("format") != FORMAT:
            raise ValueError(f"not a design file of format {FORMAT!r}: {data.get('format')!r}")
        spec = design_spec_from_dict(data["spec"])
        if data["H"] != spec.H or data["D"] != spec.D or data["bounds"] != spec.bounds:
            raise ValueError("design file is inconsistent: H, D or bounds differ from its spec")
        return cls(
            spec=spec,
            P=frozen_array(data["P"]),
            Q=frozen_array(data["Q"]),
            gamma=float(data["gamma"]),
            gamma_min=float(data["gamma_min"]),
            vertices=tuple(Vertex.from_dict(v) for v in data["vertices"]),
            solver=str(data["solver"]),
            backend=str(data["backend"]),
            status=str(data["status"]),
            solver_status=str(data["solver_status"]),
            solve_time=float(data["solve_time"]),
            n_solves=int(data["n_solves"]),
            certificate=Certificate.from_dict(data["certificate"]),
            gain=frozen_array(data["gain"]),
            gain_norm_max=float(data["gain_norm_max"]),
        )

    @classmethod
    def from_json(cls, text: str) -> LmiDesign:
        return cls.from_dict(json.loads(text))

    def save(self, path: str | Path, extra: Mapping | None = None) -> Path:
        """Write the design's JSON; `extra` keys (information, e.g. a comparison) are added
        to the file and ignored when it is loaded."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.to_json(extra))
        return path

    @classmethod
    def load(cls, path: str | Path) -> LmiDesign:
        return load_design(path)

    def summary(self) -> str:
        """A short human summary: gamma, gain, solver, certificate margins."""
        c = self.certificate
        lo, hi = self.spec.q2_range
        g = np.array2string(self.gain, precision=4, suppress_small=False, separator=", ")
        g = " ".join(g.split())
        ratio = self.gamma / self.gamma_min
        return "\n".join(
            [
                f"H-infinity design, vertex LMIs (19): {len(self.vertices)} vertices "
                f"({self.spec.polytope}), "
                f"q2 in [{lo:.4g}, {hi:.4g}] rad, |dq| <= ({self.spec.dq_max[0]:g}, "
                f"{self.spec.dq_max[1]:g}) rad/s, rule {self.spec.rule}",
                f"  gamma    {self.gamma:.4g}  ({ratio:.2f} x the smallest feasible "
                f"{self.gamma_min:.4g})",
                f"  gain     (D^T D)^-1 B2^T P at q2 = {self.spec.nominal_q2:g}: {g}, "
                f"norm {self.gain_norm:.4g} (max over q2 range {self.gain_norm_max:.4g})",
                f"  solver   {self.solver} via {self.backend}: {self.status} "
                f"({self.solver_status}), {self.n_solves} SDPs, {self.solve_time * 1e3:.1f} ms",
                f"  certificate: max vertex eigenvalue {c.max_vertex_eig:.3e} "
                f"(margin imposed {c.lmi_margin:g}), worst of (9) at {c.n_states} states "
                f"{c.worst_sampled_eig:.3e} (tol {c.tol:g}), lambda_min(Q) {c.q_min_eig:.4g}",
                self._adversarial_line(),
            ]
        )

    def _adversarial_line(self) -> str:
        c = self.certificate
        if c.adversarial_eig is None:
            return "  adversarial check: not run"
        where = ", ".join(f"{k} {v:.4g}" for k, v in c.adversarial_state.items())
        return (
            f"  adversarial check: worst of (9) found by a local optimiser from "
            f"{c.adversarial_starts} + 8 starts {c.adversarial_eig:.4e} at {where}"
        )


@functools.cache
def default_design() -> LmiDesign:
    """The stored design of the default controller (fjr_drake/data/default_design.json).

    No solver is needed; the vertex LMIs are re-checked at the stored Q on the first
    load (the design is immutable, so later calls return the same object).
    Regenerate the file with scripts/make_default_design.py.
    """
    design = LmiDesign.load(DEFAULT_DESIGN_PATH)
    mu = 1.0 / design.gamma**2
    H, D = design.H, design.D
    worst = max(
        float(np.linalg.eigvalsh(v.matrix(design.Q, mu, H, D))[-1])
        for v in build_vertices(design.spec)
    )
    if worst > design.spec.tol:
        raise VerificationError(
            f"{DEFAULT_DESIGN_PATH}: the stored Q violates the vertex LMIs ({worst:.3g}); "
            "regenerate it with scripts/make_default_design.py"
        )
    return design


def load_design(path: str | Path) -> LmiDesign:
    """The design stored in the JSON file `path` (written by `fjr lmi`)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"design file {path} is a directory; give the JSON file `fjr lmi` wrote")
    if not path.is_file():
        raise FileNotFoundError(f"design file not found: {path} (write one with `fjr lmi --out`)")
    size = path.stat().st_size
    if size > MAX_DESIGN_BYTES:
        raise ValueError(
            f"{path}: the design file is {size:,} bytes, more than the {MAX_DESIGN_BYTES:,} a "
            "design may have; is it the file `fjr lmi` wrote?"
        )
    try:
        return LmiDesign.from_json(path.read_text())
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path} is not a design file: {exc}") from None
