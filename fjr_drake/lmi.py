"""H-infinity gain of the fictitious control: the vertex LMIs (19) of the paper.

Section II.B (Theorem 2) and section III.B of the paper. The link error
dynamics (16) and the performance output (8) are

    ds/dt = A s + B1 w + B2 u_r,    z = H s + D u_r,    H^T D = 0,  D^T D > 0,
    A = -M^-1 C,    B1 = -M^-1,    B2 = M^-1 K,

and the state-feedback u_r = -(D^T D)^-1 B2^T P s of (10) has L2 gain <= gamma
from w to z if P = P^T > 0 satisfies the HJ inequality (9)

    P A + A^T P + (1/gamma^2) P B1 B1^T P + H^T H - P B2 (D^T D)^-1 B2^T P <= 0.   (9)

With Q = P^-1, (9) multiplied by M Q on the left and by Q M on the right, and
a Schur complement, gives (18); imposed at the vertices i of a box that
contains every state of interest it gives (19):

    [[W_i, M_i Q H^T], [H Q M_i, -I]] <= 0,
    W_i = -C_i Q M_i - M_i Q C_i^T - K_i (D^T D)^-1 K_i + mu I,   mu = 1/gamma^2.  (19)

(NOTES.md item 2: the paper's (17) has C where M belongs; the Schur form (18)
is the consistent one and is what `vertex_matrix` builds.) For fixed mu (19) is
linear in Q; with mu a decision variable it is jointly linear in (Q, mu), so
both selection rules below are semidefinite programs.

Selection rules (NOTES.md item 7: minimising gamma alone drives Q -> 0, i.e.
an unbounded gain):

* ``"max_lambda_min"`` (default): gamma is fixed (given, or ``gamma_factor``
  times the smallest feasible gamma); maximise t subject to Q >= t I. The
  largest lambda_min(Q) is the smallest ||P|| that certifies gamma, hence the
  smallest gain in the sense ||u_r|| <= ||(D^T D)^-1 B2^T|| ||P|| ||s||.
* ``"min_gamma"``: the smallest gamma subject to a certified gain bound
  ||(D^T D)^-1 K M(q2)^-1 P||_2 <= gain_bound for every q2 in the range
  (nominal model, which is what the controller uses). The bound is imposed
  through the linear sufficient condition sym(Q M(c) K^-1 D^T D) >= I/gain_bound
  at the two ends of the cos q2 interval (see `gain_bound_matrix`). The smallest
  gamma lies on the boundary of feasibility, where P is ill-determined, so the
  design then takes gamma = (1 + MIN_GAMMA_SLACK) gamma_opt and picks P by the
  first rule with the gain bound kept.

Strictness. The solver returns points on the boundary of the feasible set, up
to its tolerance (about 1e-9 here). Each vertex matrix is therefore required
to be <= -lmi_margin I, which by the Schur complement gives the transformed (9)
<= -lmi_margin I, a strict inequality, and Q >= q_floor I keeps P = Q^-1
bounded. The result is accepted only after `verify` has checked the returned
(P, Q) independently of the solver; see `verify` for what is checked.

Everything physical comes from `fjr_drake.dynamics` (M, C, K) and
`fjr_drake.params.ArmParams`; the numbers that are ours (weights, gamma,
bounds) are the module constants below, with the reason for each.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import re
import sys
import time
import types
import typing
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fjr_drake.dynamics import coriolis_matrix, inertia_terms, mass_matrix, stiffness_matrix
from fjr_drake.params import ArmParams

# --------------------------------------------------------------------------
# Defaults of the design, with the reasons. Change them here only.
# --------------------------------------------------------------------------

#: d of D = [[0], [d I]]. The stiffnesses are ~1e3 N m/rad, so d = 1000 makes
#: K (D^T D)^-1 K = diag(k1^2, k2^2) / d^2 = diag(2.25, 1.44), of order one like
#: the other blocks of (19). The smallest feasible gamma is then about
#: d / k_min = 0.83 (at dq = 0 (9) needs 1/gamma^2 < lambda_min(K (D^T D)^-1 K)).
DEFAULT_INPUT_WEIGHT = 1000.0
#: h of H = [[h I], [0]]. With the max-lambda_min rule the gain scales like
#: h / d; h = 10 gives nominal-pose gain entries of 0.015 to 0.07 rad of motor
#: angle per rad/s of s, the range the controller wants (0.01 to 0.1).
DEFAULT_STATE_WEIGHT = 10.0
#: gamma = 2.0 is 2.4 times the smallest feasible gamma (0.83): in the 1.5x to
#: 3x band; the gain falls by only ~10 % from 1.5x to 3x (see the trade-off
#: study in scripts/lmi_tradeoff.py), so a round value in the middle is taken.
DEFAULT_GAMMA = 2.0
#: The whole circle: cos q2 in [-1, 1] and |sin q2| <= 1. The scenario only
#: uses q2 in [0, pi/2], but the certificate should not depend on the path;
#: restricting the range to [0, pi/2] roughly halves the gain.
DEFAULT_Q2_RANGE = (-math.pi, math.pi)
#: rad/s. The desired motion peaks at about 3.9 rad/s (joint 1) and 1.9 rad/s
#: (joint 2). The 100 N m, 10 ms pulse at the final pose q = (pi, pi/2) kicks the
#: links, behind springs, to about 1.8 / 7.3 rad/s (2.5 / 9.0 rad/s with the
#: mass -20 %), computed with the motors held. (8, 12) covers all of these with
#: >= 30 % to spare; the LMIs stay feasible far beyond (tried up to 40 rad/s)
#: and the gain grows by only ~1 % from (6, 6) to (8, 12).
DEFAULT_DQ_MAX = (8.0, 12.0)
#: Q >= q_floor I: keeps P = Q^-1 finite. The optimum has lambda_min(Q) ~ 0.1,
#: so the floor is inactive unless a user raises it.
DEFAULT_Q_FLOOR = 1e-6
#: Each vertex matrix <= -lmi_margin I (the strictness of (9)). The blocks of
#: (19) are of order one and the solvers reach ~1e-9, so 1e-6 is a margin
#: well above the solver error and far below the problem's scale.
DEFAULT_LMI_MARGIN = 1e-6
#: ||(D^T D)^-1 B2^T P||_2 bound for the "min_gamma" rule (rad per rad/s).
DEFAULT_GAIN_BOUND = 0.1
#: gamma factor over the smallest feasible gamma when gamma is None (null).
DEFAULT_GAMMA_FACTOR = 2.0
#: The issue asks for the inequality (9) at >= 10,000 random states.
MIN_SAMPLES = 10_000
#: Relative step above the optimal gamma of the "min_gamma" rule (see above).
MIN_GAMMA_SLACK = 1e-3

SOLVERS = ("clarabel", "scs", "csdp")
RULES = ("max_lambda_min", "min_gamma")
BACKENDS = ("drake", "cvxpy")
FORMAT = "fjr_drake.lmi.design/1"

DEFAULT_DESIGN_PATH = Path(__file__).resolve().parent / "data" / "default_design.json"

# Symmetry tolerance on the solver's Q, relative to ||Q||.
_SYMMETRY_RTOL = 1e-12
# Solver accuracy, far below lmi_margin. Clarabel at 1e-10 ends some of the
# gain-bound problems "AlmostSolved" (which we refuse); 1e-9 solves them all.
# SCS is first order: the smallest-gamma problem takes it ~4e4 iterations (~2.5 s).
_CLARABEL_TOL = 1e-9
_SCS_EPS = 1e-8
_SCS_MAX_ITERS = 200_000


# --------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------


class DesignError(Exception):
    """Base of the errors by which the design refuses to return a result."""


class InfeasibleDesign(DesignError):  # noqa: N818 (the name the issue asks for)
    """The specification has no solution; says which condition failed and what to relax."""

    def __init__(self, condition: str, reason: str, relax: str):
        self.condition = condition
        self.reason = reason
        self.relax = relax
        super().__init__(f"infeasible design [{condition}]: {reason}. To relax: {relax}.")


class SolverStatusError(DesignError):
    """The solver returned a status other than solved (and not a proof of infeasibility)."""


class VerificationError(DesignError):
    """The solver's answer does not pass the independent checks of `verify`."""


# --------------------------------------------------------------------------
# The specification
# --------------------------------------------------------------------------


def diagonal_weights(
    h: float = DEFAULT_STATE_WEIGHT, d: float = DEFAULT_INPUT_WEIGHT, n: int = 2
) -> tuple[list[list[float]], list[list[float]]]:
    """H = [[h I], [0]] and D = [[0], [d I]] (2n x n each): z = [h s; d u], H^T D = 0."""
    eye, zero = np.eye(n), np.zeros((n, n))
    H = np.vstack([h * eye, zero])
    D = np.vstack([zero, d * eye])
    return H.tolist(), D.tolist()


def _default_H() -> list[list[float]]:
    return diagonal_weights()[0]


def _default_D() -> list[list[float]]:
    return diagonal_weights()[1]


def _finite(name: str, value, *, positive=False, non_negative=False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"DesignSpec.{name} must be a real number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"DesignSpec.{name} must be finite, got {value!r}")
    if positive and value <= 0.0:
        raise ValueError(f"DesignSpec.{name} must be > 0, got {value!r}")
    if non_negative and value < 0.0:
        raise ValueError(f"DesignSpec.{name} must be >= 0, got {value!r}")
    return value


def _pair(name: str, value, *, positive=False, non_negative=False, ordered=False) -> list[float]:
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f"DesignSpec.{name} must be a list of 2 numbers, got {value!r}") from None
    if len(items) != 2:
        raise ValueError(f"DesignSpec.{name} must have 2 entries, got {len(items)}: {value!r}")
    out = [
        _finite(f"{name}[{i}]", v, positive=positive, non_negative=non_negative)
        for i, v in enumerate(items)
    ]
    if ordered and out[0] > out[1]:
        raise ValueError(f"DesignSpec.{name} must be [min, max] with min <= max, got {out}")
    return out


def _weight_matrix(name: str, value) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"DesignSpec.{name} must be a list of rows of numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
        raise ValueError(
            f"DesignSpec.{name} must be a p x 2 matrix (2 joints), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"DesignSpec.{name} must be finite")
    return arr


@dataclass(frozen=True)
class DesignSpec:
    """What defines an H-infinity design; every field is YAML-friendly.

    Load a `design:` section of a YAML file with `load_design_spec`, or build
    one from a plain mapping with `design_spec_from_dict`.
    """

    # Performance output z = H s + D u (p x 2 each, p >= 2); H^T D = 0, D^T D > 0,
    # H of full column rank. Units: z is of the designer's choosing; H maps
    # rad/s to it, D maps rad (of motor angle) to it.
    H: list[list[float]] = field(default_factory=_default_H)
    D: list[list[float]] = field(default_factory=_default_D)
    # L2 gain bound (unit of z per N m of w). None (YAML null): choose it as
    # gamma_factor times the smallest feasible gamma. Must be None for "min_gamma".
    gamma: float | None = DEFAULT_GAMMA
    gamma_factor: float = DEFAULT_GAMMA_FACTOR  # dimensionless, > 1
    # The polytope of states: q2 in [min, max] (rad) and |dq_i| <= dq_max[i] (rad/s).
    q2_range: list[float] = field(default_factory=lambda: list(DEFAULT_Q2_RANGE))
    dq_max: list[float] = field(default_factory=lambda: list(DEFAULT_DQ_MAX))
    # The model: nominal parameters and optional uncertainty factors [min, max]
    # on the masses (m1, m2, I1, I2) and the stiffnesses (k1, k2), as in
    # ArmParams.perturbed. [1, 1] means the nominal model.
    params: ArmParams = field(default_factory=ArmParams)
    mass_range: list[float] = field(default_factory=lambda: [1.0, 1.0])
    stiffness_range: list[float] = field(default_factory=lambda: [1.0, 1.0])
    solver: str = "clarabel"  # one of SOLVERS
    rule: str = "max_lambda_min"  # one of RULES (see the module docstring)
    gain_bound: float = DEFAULT_GAIN_BOUND  # rad per rad/s, used by "min_gamma"
    q_floor: float = DEFAULT_Q_FLOOR  # Q >= q_floor I (unit of Q = (rad/s)^2 per unit of E)
    lmi_margin: float = DEFAULT_LMI_MARGIN  # vertex matrices <= -lmi_margin I
    nominal_q2: float = 0.0  # rad, pose at which the gain is reported (the scenario's start)
    n_samples: int = MIN_SAMPLES  # random states at which (9) is verified
    seed: int = 0  # seed of those samples
    tol: float = 1e-9  # the verified eigenvalues must be <= tol

    def __post_init__(self) -> None:
        H = _weight_matrix("H", self.H)
        D = _weight_matrix("D", self.D)
        if D.shape[0] != H.shape[0]:
            raise ValueError(
                f"DesignSpec.D must have as many rows as H ({H.shape[0]}), got shape {D.shape}"
            )
        scale = max(1.0, float(np.linalg.norm(H) * np.linalg.norm(D)))
        if np.max(np.abs(H.T @ D)) > 1e-12 * scale:
            raise ValueError(f"DesignSpec.H and D must satisfy H^T D = 0, got H^T D = {H.T @ D}")
        sv_d = np.linalg.svd(D, compute_uv=False)
        if sv_d[-1] <= 1e-9 * sv_d[0]:
            raise ValueError(f"DesignSpec.D must have D^T D invertible; singular values {sv_d}")
        sv_h = np.linalg.svd(H, compute_uv=False)
        if sv_h[-1] <= 1e-9 * max(sv_h[0], 1e-300):
            # Without it the max-lambda_min rule is unbounded (Q -> infinity along a
            # direction that z does not see), and that direction of s is not penalised.
            raise ValueError(
                "DesignSpec.H must have full column rank (H^T H invertible); "
                f"singular values {sv_h}"
            )
        set_ = functools.partial(object.__setattr__, self)
        set_("H", H.tolist())
        set_("D", D.tolist())
        if self.gamma is not None:
            set_("gamma", _finite("gamma", self.gamma, positive=True))
        set_("gamma_factor", _finite("gamma_factor", self.gamma_factor))
        if self.gamma_factor <= 1.0:
            raise ValueError(f"DesignSpec.gamma_factor must be > 1, got {self.gamma_factor}")
        set_("q2_range", _pair("q2_range", self.q2_range, ordered=True))
        set_("dq_max", _pair("dq_max", self.dq_max, non_negative=True))
        if isinstance(self.params, Mapping):
            set_("params", ArmParams(**self.params))
        if not isinstance(self.params, ArmParams):
            raise ValueError(f"DesignSpec.params must be ArmParams, got {type(self.params)}")
        set_("mass_range", _pair("mass_range", self.mass_range, positive=True, ordered=True))
        set_(
            "stiffness_range",
            _pair("stiffness_range", self.stiffness_range, positive=True, ordered=True),
        )
        if self.solver not in SOLVERS:
            raise ValueError(f"DesignSpec.solver must be one of {SOLVERS}, got {self.solver!r}")
        if self.rule not in RULES:
            raise ValueError(f"DesignSpec.rule must be one of {RULES}, got {self.rule!r}")
        if self.rule == "min_gamma" and self.gamma is not None:
            raise ValueError(
                "DesignSpec.gamma must be None (YAML null) with rule 'min_gamma', which chooses "
                f"gamma; got gamma = {self.gamma}"
            )
        set_("gain_bound", _finite("gain_bound", self.gain_bound, positive=True))
        set_("q_floor", _finite("q_floor", self.q_floor, positive=True))
        set_("lmi_margin", _finite("lmi_margin", self.lmi_margin, positive=True))
        if self.lmi_margin >= 1.0:
            raise ValueError(f"DesignSpec.lmi_margin must be < 1, got {self.lmi_margin}")
        set_("nominal_q2", _finite("nominal_q2", self.nominal_q2))
        lo, hi = self.q2_range
        if not lo <= self.nominal_q2 <= hi:
            raise ValueError(
                f"DesignSpec.nominal_q2 = {self.nominal_q2} must lie in q2_range {self.q2_range}"
            )
        for name, minimum in (("n_samples", MIN_SAMPLES), ("seed", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"DesignSpec.{name} must be an integer, got {value!r}")
            if value < minimum:
                raise ValueError(f"DesignSpec.{name} must be >= {minimum}, got {value}")
            set_(name, int(value))
        set_("tol", _finite("tol", self.tol, non_negative=True))

    @classmethod
    def from_weights(
        cls, h: float = DEFAULT_STATE_WEIGHT, d: float = DEFAULT_INPUT_WEIGHT, **kwargs
    ) -> DesignSpec:
        """A spec with the diagonal weights z = [h s; d u] (see `diagonal_weights`)."""
        H, D = diagonal_weights(h, d)
        return cls(H=H, D=D, **kwargs)

    @property
    def H_matrix(self) -> np.ndarray:
        return np.array(self.H, dtype=float)

    @property
    def D_matrix(self) -> np.ndarray:
        return np.array(self.D, dtype=float)

    @property
    def bounds(self) -> dict[str, list[float]]:
        """The polytope as stored in the JSON: q2 range (rad) and speed bounds (rad/s)."""
        return {"q2": list(self.q2_range), "dq_max": list(self.dq_max)}

    def to_dict(self) -> dict:
        out = {f.name: copy.deepcopy(getattr(self, f.name)) for f in dataclasses.fields(self)}
        out["params"] = self.params.to_dict()
        return out


def design_spec_from_dict(data: Mapping) -> DesignSpec:
    """A `DesignSpec` from plain data (YAML/JSON); unknown keys raise ValueError."""
    if not isinstance(data, Mapping):
        raise ValueError(f"a design spec must be a mapping, got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(DesignSpec)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"unknown DesignSpec fields {unknown}; known: {sorted(known)}")
    kwargs = dict(data)
    if "params" in kwargs and isinstance(kwargs["params"], Mapping):
        try:
            kwargs["params"] = ArmParams(**kwargs["params"])
        except TypeError as exc:
            raise ValueError(f"DesignSpec.params: {exc}") from None
    return DesignSpec(**kwargs)


def _yaml_mirror(cls: type) -> type:
    """A mutable dataclass with the fields, types and defaults of the frozen `cls`.

    Drake's `yaml_load_typed` fills its schema object with setattr, which a
    frozen dataclass refuses; it loads into this mirror instead (and still
    rejects unknown keys), then the mirror is converted and validated.
    """
    hints = typing.get_type_hints(cls)
    specs = []
    for f in dataclasses.fields(cls):
        typ = hints[f.name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(typ):
            sub = _yaml_mirror(typ)
            values = {g.name: getattr(default, g.name) for g in dataclasses.fields(typ)}
            factory = functools.partial(sub, **values)
            typ = sub
        else:
            factory = functools.partial(copy.deepcopy, default)
        specs.append((f.name, typ, field(default_factory=factory)))
    mirror = dataclasses.make_dataclass(f"{cls.__name__}Yaml", specs)
    mirror.__module__ = __name__
    return mirror


#: Mutable twin of `DesignSpec` for Drake's yaml_load_typed (embed it as the
#: type of a `design:` field of a scenario dataclass; convert with
#: `design_spec_from_yaml`).
DesignSpecYaml = _yaml_mirror(DesignSpec)


def design_spec_from_yaml(obj) -> DesignSpec:
    """Convert a loaded `DesignSpecYaml` (or any dataclass with its fields) to a `DesignSpec`."""
    return design_spec_from_dict(dataclasses.asdict(obj))


def load_design_spec(path: str | Path, child_name: str = "design") -> DesignSpec:
    """Read the top-level `design:` mapping of a YAML file into a `DesignSpec`."""
    from pydrake.common.yaml import yaml_load_typed

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"scenario file not found: {path}")
    try:
        obj = yaml_load_typed(schema=DesignSpecYaml, filename=str(path), child_name=child_name)
    except KeyError:
        raise ValueError(f"{path} has no top-level `{child_name}:` section") from None
    except RuntimeError as exc:  # unknown keys, wrong types
        raise ValueError(f"{path}, section `{child_name}`: {exc}") from None
    return design_spec_from_yaml(obj)


# --------------------------------------------------------------------------
# The polytope and its vertices
# --------------------------------------------------------------------------


def _contains_point_of_lattice(lo: float, hi: float, offset: float, period: float) -> bool:
    """Whether [lo, hi] contains offset + k * period for some integer k."""
    k = math.ceil((lo - offset) / period - 1e-12)
    return offset + k * period <= hi + 1e-12


def cos_range(q2_range: Sequence[float]) -> tuple[float, float]:
    """[min, max] of cos q2 over the q2 interval."""
    lo, hi = q2_range
    ends = (math.cos(lo), math.cos(hi))
    c_max = 1.0 if _contains_point_of_lattice(lo, hi, 0.0, 2 * math.pi) else max(ends)
    c_min = -1.0 if _contains_point_of_lattice(lo, hi, math.pi, 2 * math.pi) else min(ends)
    return c_min, c_max


def max_abs_sin(q2_range: Sequence[float]) -> float:
    """max |sin q2| over the q2 interval."""
    lo, hi = q2_range
    if _contains_point_of_lattice(lo, hi, math.pi / 2, math.pi):
        return 1.0
    return max(abs(math.sin(lo)), abs(math.sin(hi)))


def parameter_box(spec: DesignSpec) -> dict[str, tuple[float, float]]:
    """The box [min, max] of each parameter on which the matrix of (19) depends.

    ``mass_factor`` f scales M and C (`mass_scaling`); ``cos_q2`` = c;
    ``a`` = h dq1 and ``b`` = h dq2 (N m s), with h = f m2 l1 lc2 sin q2, so
    |a| <= f_max m2 l1 lc2 max|sin q2| dq_max[0] (likewise b). The box treats
    c, a and b as independent, which over-approximates the set of states.
    """
    f_lo, f_hi = spec.mass_range
    # a2 of inertia_terms is m2 l1 lc2, the amplitude of h = m2 l1 lc2 sin q2.
    h_max = inertia_terms(spec.params)[1] * f_hi * max_abs_sin(spec.q2_range)
    a_max, b_max = h_max * spec.dq_max[0], h_max * spec.dq_max[1]
    return {
        "mass_factor": (f_lo, f_hi),
        "cos_q2": cos_range(spec.q2_range),
        "a": (-a_max, a_max),
        "b": (-b_max, b_max),
    }


@dataclass(frozen=True, eq=False)
class Vertex:
    """One corner of the parameter box, with the matrices of (19) there."""

    cos_q2: float  # cos q2 (dimensionless)
    a: float  # h dq1, N m s
    b: float  # h dq2, N m s
    mass_factor: float  # scales m1, m2, I1, I2 (dimensionless)
    stiffness_factor: float  # scales k1, k2 (dimensionless)
    M: np.ndarray  # kg m^2, M at cos q2
    C: np.ndarray  # N m s, C = [[-b, -(a + b)], [a, 0]]
    K: np.ndarray  # N m/rad

    def to_dict(self) -> dict:
        return {
            "cos_q2": self.cos_q2,
            "a": self.a,
            "b": self.b,
            "mass_factor": self.mass_factor,
            "stiffness_factor": self.stiffness_factor,
            "M": self.M.tolist(),
            "C": self.C.tolist(),
            "K": self.K.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> Vertex:
        arrays = {k: _frozen_array(data[k]) for k in ("M", "C", "K")}
        scalars = {
            k: float(data[k]) for k in ("cos_q2", "a", "b", "mass_factor", "stiffness_factor")
        }
        return cls(**scalars, **arrays)


_INNER_LIST = re.compile(r"\[\s*([^\[\]{}\"]*?)\s*\]")


def _frozen_array(value) -> np.ndarray:
    arr = np.array(value, dtype=float)
    arr.setflags(write=False)
    return arr


def make_vertex(
    params: ArmParams,
    cos_q2: float,
    a: float,
    b: float,
    mass_factor: float = 1.0,
    stiffness_factor: float = 1.0,
) -> Vertex:
    """M, C and K at one point (c, a, b, f, k) of the parameter box, from `dynamics`."""
    p_mass = params.perturbed(mass=mass_factor)
    q = np.array([0.0, math.acos(min(1.0, max(-1.0, cos_q2)))])
    M = np.asarray(mass_matrix(q, p_mass), dtype=float)
    # C depends on (a, b) = h (dq1, dq2) only; at q2 = pi/2, sin q2 = 1 and
    # h = m2 l1 lc2 (= a2 of inertia_terms), so dq = (a, b) / a2 gives the C we want.
    a2 = inertia_terms(p_mass)[1]
    C = np.asarray(
        coriolis_matrix(np.array([0.0, math.pi / 2]), np.array([a, b]) / a2, p_mass),
        dtype=float,
    )
    K = np.asarray(stiffness_matrix(params.perturbed(stiffness=stiffness_factor)), dtype=float)
    return Vertex(
        float(cos_q2),
        float(a),
        float(b),
        float(mass_factor),
        float(stiffness_factor),
        _frozen_array(M),
        _frozen_array(C),
        _frozen_array(K),
    )


def _unique(values: Sequence[float]) -> list[float]:
    out: list[float] = []
    for v in values:
        if not any(v == u for u in out):
            out.append(float(v))
    return out


def build_vertices(spec: DesignSpec) -> list[Vertex]:
    """The vertices of (19): every corner of `parameter_box(spec)`.

    The default (nominal model) has 8: cos q2, a = h dq1 and b = h dq2 at their
    extremes. A mass range adds a factor of 2; a degenerate interval (for
    example q2_range [0, 0], or dq_max 0) contributes one value instead of two.

    Why the corners suffice. The matrix of (19) is multi-affine in (f, c, a, b):
    M = f M0(c) is affine in c and in f separately, C = [[-b, -(a+b)], [a, 0]]
    is linear in (a, b), and (19) contains C Q M and M Q H^T, products of a
    term affine in (a, b) with one affine in c and f, so it is affine in each
    parameter when the others are held fixed. Any point of the box is a convex
    combination of the corners with the multilinear interpolation weights,
    prod_j (1 - t_j or t_j) with t_j in [0, 1], which are >= 0 and sum to 1; a
    multi-affine function equals that same combination of its corner values.
    A convex combination of matrices <= -margin I is <= -margin I, so (19) at
    the corners implies it on the whole box, hence at every state with q2 in
    the range and |dq_i| <= dq_max[i]. Checked numerically in tests/test_lmi.py.

    Stiffness. K enters (19) only as -K (D^T D)^-1 K, which is -k^2 times a
    positive semi-definite matrix when K = k K0; it is largest (the worst case)
    at the smallest k, so every vertex uses stiffness_range[0], which covers
    every k >= stiffness_range[0] (monotone, not affine, in k).
    """
    box = parameter_box(spec)
    k_min = spec.stiffness_range[0]
    vertices = []
    for f in _unique(box["mass_factor"]):
        for c in _unique(box["cos_q2"]):
            for a in _unique(box["a"]):
                for b in _unique(box["b"]):
                    vertices.append(make_vertex(spec.params, c, a, b, f, k_min))
    return vertices


# --------------------------------------------------------------------------
# The matrices of (19) and (9)
# --------------------------------------------------------------------------


def vertex_matrix(Q, mu, M, C, K, H, D) -> np.ndarray:
    """The block matrix of (18)/(19) at one vertex; (19) asks for it to be <= 0.

        [[W, M Q H^T], [H Q M^T, -I]],
        W = -C Q M^T - M Q C^T - K (D^T D)^-1 K^T + mu I,   mu = 1/gamma^2.

    Affine in (Q, mu). Works for floats and for numpy object arrays of Drake
    symbolic variables (Q, mu), which is how the Drake program is built.
    """
    M, C, K, H, D = (np.asarray(x, dtype=float) for x in (M, C, K, H, D))
    n, p = M.shape[0], H.shape[0]
    k_r_k = K @ np.linalg.solve(D.T @ D, K.T)
    cross = -C @ Q @ M.T
    W = cross + cross.T - k_r_k + mu * np.eye(n)
    MQH = M @ Q @ H.T
    return np.block([[W, MQH], [MQH.T, -np.eye(p)]])


def hji_matrix(P, gamma, M, C, K, H, D) -> np.ndarray:
    """The left side of (9), with A = -M^-1 C, B1 = -M^-1, B2 = M^-1 K.

    M, C, K may be stacks (..., 2, 2) of states; the result is a stack of
    symmetric 2 x 2 matrices, which (9) asks to be <= 0.
    """
    P, M, C, K, H, D = (np.asarray(x, dtype=float) for x in (P, M, C, K, H, D))
    m_inv = np.linalg.inv(M)
    A = -m_inv @ C
    B1 = -m_inv
    B2 = m_inv @ K
    PA = P @ A
    PB1 = P @ B1
    PB2 = P @ B2
    r_inv = np.linalg.inv(D.T @ D)
    out = (
        PA
        + np.swapaxes(PA, -1, -2)
        + (PB1 @ np.swapaxes(PB1, -1, -2)) / gamma**2
        + H.T @ H
        - PB2 @ r_inv @ np.swapaxes(PB2, -1, -2)
    )
    return 0.5 * (out + np.swapaxes(out, -1, -2))


def mass_scaling_holds(params: ArmParams, q, factor: float) -> bool:
    """M and C are linear in the mass factor (every term of inertia_terms is a mass or inertia)."""
    q = np.asarray(q, dtype=float)
    dq = np.array([0.7, -1.3])
    pert = params.perturbed(mass=factor)
    return bool(
        np.allclose(mass_matrix(q, pert), factor * mass_matrix(q, params), rtol=1e-14, atol=0)
        and np.allclose(
            coriolis_matrix(q, dq, pert), factor * coriolis_matrix(q, dq, params), rtol=1e-14
        )
    )


def state_matrices(q2, dq, params: ArmParams, mass_factor=1.0, stiffness_factor=1.0):
    """Stacks (N, 2, 2) of M(q2), C(q2, dq) and K at N states, from `dynamics`.

    q2: (N,), dq: (N, 2); the factors are scalars or (N,). The dynamics
    functions are evaluated once on a parameter view whose fields are arrays,
    so this is vectorised. M and C scale with the mass factor, K with the
    stiffness factor (ArmParams.perturbed).
    """
    q2 = np.atleast_1d(np.asarray(q2, dtype=float))
    n = q2.shape[0]
    dq = np.asarray(dq, dtype=float).reshape(n, 2)
    view = types.SimpleNamespace(**{k: np.full(n, v) for k, v in params.to_dict().items()})
    q = np.stack([np.zeros(n), q2])
    f = np.broadcast_to(np.asarray(mass_factor, dtype=float), (n,))[:, None, None]
    k = np.broadcast_to(np.asarray(stiffness_factor, dtype=float), (n,))[:, None, None]
    M = np.moveaxis(np.asarray(mass_matrix(q, view), dtype=float), -1, 0) * f
    C = np.moveaxis(np.asarray(coriolis_matrix(q, dq.T, view), dtype=float), -1, 0) * f
    K = k * np.asarray(stiffness_matrix(params), dtype=float)
    return M, C, K


def controller_gain(P, q2, spec: DesignSpec) -> np.ndarray:
    """The gain (D^T D)^-1 B2^T P = (D^T D)^-1 K M(q2)^-1 P of (10), nominal model.

    u_r = -gain s; rad of motor angle per rad/s of s. q2 scalar or (N,).
    """
    scalar = np.ndim(q2) == 0
    q2 = np.atleast_1d(np.asarray(q2, dtype=float))
    M, _, K = state_matrices(q2, np.zeros((q2.size, 2)), spec.params)
    D = spec.D_matrix
    G = np.linalg.solve(D.T @ D, K @ np.linalg.inv(M) @ np.asarray(P, dtype=float))
    return G[0] if scalar else G


def gain_bound_matrix(Q, cos_q2: float, spec: DesignSpec) -> np.ndarray:
    """sym(Q M(c) K^-1 D^T D), nominal model; linear in Q.

    If it is >= I / g, then ||(D^T D)^-1 K M(c)^-1 P||_2 <= g: for X = Q M K^-1 D^T D
    and a unit vector v, ||X v|| >= v^T X v >= 1/g, so sigma_min(X) >= 1/g, and
    X^-1 = (D^T D)^-1 K M^-1 P is the gain. It is affine in c, so imposing it at
    both ends of the cos q2 interval covers the whole range.
    """
    q = np.array([0.0, math.acos(min(1.0, max(-1.0, cos_q2)))])
    M = np.asarray(mass_matrix(q, spec.params), dtype=float)
    K = np.asarray(stiffness_matrix(spec.params), dtype=float)
    D = spec.D_matrix
    X = Q @ M @ np.linalg.solve(K, D.T @ D)
    return 0.5 * (X + X.T)


def weight_gamma_bound(spec: DesignSpec) -> float:
    """1 / sqrt(lambda_min(K (D^T D)^-1 K) - margin) at the smallest stiffness.

    The box contains dq = 0 (a = b = 0), where (19) reduces to
    mu I - K (D^T D)^-1 K + M Q H^T H Q M <= -margin I; so any feasible gamma
    is above this bound, whatever Q and the speed bounds.
    """
    K = spec.stiffness_range[0] * np.asarray(stiffness_matrix(spec.params), dtype=float)
    D = spec.D_matrix
    lam = float(np.linalg.eigvalsh(K @ np.linalg.solve(D.T @ D, K.T))[0]) - spec.lmi_margin
    return math.inf if lam <= 0 else 1.0 / math.sqrt(lam)


# --------------------------------------------------------------------------
# Verification
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Certificate:
    """What `verify` measured; each eigenvalue is certified <= tol."""

    max_vertex_eig: float  # largest eigenvalue over all vertex matrices (19)
    worst_sampled_eig: float  # largest eigenvalue of (9) over the sampled states
    worst_sampled_state: dict[str, float]  # where: q2 (rad), dq1, dq2 (rad/s), factors
    n_samples: int  # random states (the box corners are checked in addition)
    n_states: int  # all states checked
    seed: int
    tol: float
    lmi_margin: float
    q_floor: float
    q_min_eig: float
    p_min_eig: float
    p_max_eig: float

    @property
    def vertex_margin(self) -> float:
        return -self.max_vertex_eig

    @property
    def sampled_margin(self) -> float:
        return -self.worst_sampled_eig

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping) -> Certificate:
        return cls(**data)


def sample_states(spec: DesignSpec, n: int, seed: int) -> dict[str, np.ndarray]:
    """n uniform random states of the polytope, plus its physical corners.

    The corners: q2 at the ends of its range and at the multiples of pi/2
    inside it, every sign combination of dq_max, and the ends of the
    uncertainty ranges. Returns arrays q2 (N,), dq (N, 2), mass_factor (N,),
    stiffness_factor (N,).
    """
    rng = np.random.default_rng(seed)
    lo, hi = spec.q2_range
    v = np.asarray(spec.dq_max)
    q2 = rng.uniform(lo, hi, n)
    dq = rng.uniform(-1.0, 1.0, (n, 2)) * v
    f = rng.uniform(*spec.mass_range, n)
    k = rng.uniform(*spec.stiffness_range, n)
    special = [lo, hi] + [
        j * math.pi / 2 for j in range(math.ceil(lo / (math.pi / 2)), 1 + int(hi // (math.pi / 2)))
    ]
    corners = [
        (qq, s1 * v[0], s2 * v[1], ff, kk)
        for qq in _unique(special)
        for s1 in (-1.0, 1.0)
        for s2 in (-1.0, 1.0)
        for ff in _unique(spec.mass_range)
        for kk in _unique(spec.stiffness_range)
    ]
    c = np.array(corners)
    return {
        "q2": np.concatenate([q2, c[:, 0]]),
        "dq": np.concatenate([dq, c[:, 1:3]]),
        "mass_factor": np.concatenate([f, c[:, 3]]),
        "stiffness_factor": np.concatenate([k, c[:, 4]]),
    }


def hji_eigenvalues(P, gamma, spec: DesignSpec, states: Mapping[str, np.ndarray]) -> np.ndarray:
    """Largest eigenvalue of (9) at each state of `states` (as from `sample_states`)."""
    M, C, K = state_matrices(
        states["q2"], states["dq"], spec.params, states["mass_factor"], states["stiffness_factor"]
    )
    X = hji_matrix(P, gamma, M, C, K, spec.H_matrix, spec.D_matrix)
    return np.linalg.eigvalsh(X)[:, -1]


def verify(
    P,
    Q,
    gamma: float,
    spec: DesignSpec,
    vertices: Sequence[Vertex] | None = None,
    *,
    n_samples: int | None = None,
    seed: int | None = None,
    tol: float | None = None,
) -> Certificate:
    """Check a design independently of the solver; raise VerificationError if it fails.

    1. Q and P = Q^-1 are symmetric positive definite (P is recomputed from Q).
    2. Every vertex matrix (19) has largest eigenvalue <= tol.
    3. At n_samples random states of the polytope, and at its corners, the
       original inequality (9), with A, B1, B2 evaluated at that state (and
       the uncertainty factors, if any), has largest eigenvalue <= tol.
    """
    n_samples = spec.n_samples if n_samples is None else int(n_samples)
    seed = spec.seed if seed is None else int(seed)
    tol = spec.tol if tol is None else float(tol)
    vertices = build_vertices(spec) if vertices is None else vertices
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    failures = []
    if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(P))):
        raise VerificationError("P or Q is not finite")
    for name, X in (("Q", Q), ("P", P)):
        if np.max(np.abs(X - X.T)) > _SYMMETRY_RTOL * np.max(np.abs(X)):
            failures.append(
                f"{name} is not symmetric: max |{name} - {name}^T| = {np.abs(X - X.T).max():.3g}"
            )
    if not np.allclose(P @ Q, np.eye(Q.shape[0]), rtol=0, atol=1e-9):
        failures.append("P is not the inverse of Q")
    eig_q = np.linalg.eigvalsh(0.5 * (Q + Q.T))
    eig_p = np.linalg.eigvalsh(0.5 * (P + P.T))
    if eig_p[0] <= 0 or eig_q[0] <= 0:
        failures.append(f"P is not positive definite: eigenvalues of P {eig_p}")
    mu = 1.0 / gamma**2
    H, D = spec.H_matrix, spec.D_matrix
    vertex_eigs = [
        float(np.linalg.eigvalsh(vertex_matrix(Q, mu, v.M, v.C, v.K, H, D))[-1]) for v in vertices
    ]
    max_vertex = max(vertex_eigs)
    if max_vertex > tol:
        i = int(np.argmax(vertex_eigs))
        failures.append(
            f"vertex LMI (19) violated: largest eigenvalue {max_vertex:.3g} > tol {tol:g} "
            f"at vertex {i} {vertices[i].to_dict()}"
        )
    states = sample_states(spec, n_samples, seed)
    eigs = hji_eigenvalues(P, gamma, spec, states)
    j = int(np.argmax(eigs))
    worst_state = {
        "q2": float(states["q2"][j]),
        "dq1": float(states["dq"][j, 0]),
        "dq2": float(states["dq"][j, 1]),
        "mass_factor": float(states["mass_factor"][j]),
        "stiffness_factor": float(states["stiffness_factor"][j]),
    }
    if not np.all(np.isfinite(eigs)):
        failures.append("inequality (9) is not finite at some sampled state")
    elif eigs[j] > tol:
        failures.append(
            f"inequality (9) violated at a sampled state {worst_state}: "
            f"largest eigenvalue {eigs[j]:.3g} > tol {tol:g}"
        )
    if failures:
        raise VerificationError("design rejected: " + "; ".join(failures))
    return Certificate(
        max_vertex_eig=max_vertex,
        worst_sampled_eig=float(eigs[j]),
        worst_sampled_state=worst_state,
        n_samples=n_samples,
        n_states=int(eigs.size),
        seed=seed,
        tol=tol,
        lmi_margin=spec.lmi_margin,
        q_floor=spec.q_floor,
        q_min_eig=float(eig_q[0]),
        p_min_eig=float(eig_p[0]),
        p_max_eig=float(eig_p[-1]),
    )


# --------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------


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

    def to_json(self) -> str:
        text = json.dumps(self.to_dict(), indent=2, allow_nan=False)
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
            P=_frozen_array(data["P"]),
            Q=_frozen_array(data["Q"]),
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
            gain=_frozen_array(data["gain"]),
            gain_norm_max=float(data["gain_norm_max"]),
        )

    @classmethod
    def from_json(cls, text: str) -> LmiDesign:
        return cls.from_dict(json.loads(text))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.to_json())
        return path

    @classmethod
    def load(cls, path: str | Path) -> LmiDesign:
        return cls.from_json(Path(path).read_text())

    def summary(self) -> str:
        """A short human summary: gamma, gain, solver, certificate margins."""
        c = self.certificate
        lo, hi = self.spec.q2_range
        g = np.array2string(self.gain, precision=4, suppress_small=False, separator=", ")
        g = " ".join(g.split())
        ratio = self.gamma / self.gamma_min
        return "\n".join(
            [
                f"H-infinity design, vertex LMIs (19): {len(self.vertices)} vertices, "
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
            ]
        )


# --------------------------------------------------------------------------
# The semidefinite programs
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class _Stage:
    """One SDP: maximise t (Q >= t I) at fixed mu, or maximise mu >= 0."""

    maximise: str  # "t" or "mu"
    mu: float | None  # fixed 1/gamma^2, or None when mu is the objective
    gain_bound: float | None  # impose the gain bound (gain_bound_matrix) if not None


@dataclass(frozen=True)
class _StageResult:
    outcome: str  # "solved", "infeasible" or "failed"
    status: str  # the solver's own words
    Q: np.ndarray | None
    mu: float | None
    solve_time: float


def _solver_options_drake(spec: DesignSpec):
    from pydrake.solvers import (
        ClarabelSolver,
        CsdpSolver,
        RemoveFreeVariableMethod,
        ScsSolver,
        SolverOptions,
    )

    options = SolverOptions()
    if spec.solver == "clarabel":
        solver = ClarabelSolver()
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
            options.SetOption(ClarabelSolver.id(), key, _CLARABEL_TOL)
    elif spec.solver == "scs":
        solver = ScsSolver()
        for key in ("eps_abs", "eps_rel"):
            options.SetOption(ScsSolver.id(), key, _SCS_EPS)
        options.SetOption(ScsSolver.id(), "max_iters", _SCS_MAX_ITERS)
    else:
        solver = CsdpSolver()
        # Q's entries, t and mu are free variables; the slack-pair method avoids
        # the null-space computation (and its warning) of the default.
        options.SetOption(
            CsdpSolver.id(),
            "drake::RemoveFreeVariableMethod",
            int(RemoveFreeVariableMethod.kTwoSlackVariables),
        )
    if not solver.available() or not solver.enabled():
        raise SolverStatusError(f"solver {spec.solver!r} is not available in this Drake build")
    return solver, options


def _drake_program(spec: DesignSpec, vertices: Sequence[Vertex], stage: _Stage):
    """The stage as a MathematicalProgram: one LMI per vertex, from `vertex_matrix`."""
    from pydrake.solvers import MathematicalProgram

    prog = MathematicalProgram()
    Q = prog.NewSymmetricContinuousVariables(2, "Q")
    n = 2
    eye = np.eye(n)
    if stage.mu is None:
        mu = prog.NewContinuousVariables(1, "mu")[0]
        prog.AddBoundingBoxConstraint(0.0, np.inf, mu)
        prog.AddLinearCost(-mu)
    else:
        mu = stage.mu
    H, D = spec.H_matrix, spec.D_matrix
    p = H.shape[0]
    for v in vertices:
        X = vertex_matrix(Q, mu, v.M, v.C, v.K, H, D)
        # -X - margin I >= 0; symmetrised so that the symbolic entries match exactly.
        F = -0.5 * (X + X.T) - spec.lmi_margin * np.eye(n + p)
        prog.AddLinearMatrixInequalityConstraint(F)
    prog.AddLinearMatrixInequalityConstraint(Q - spec.q_floor * eye)
    if stage.maximise == "t":
        t = prog.NewContinuousVariables(1, "t")[0]
        prog.AddLinearMatrixInequalityConstraint(Q - t * eye)
        prog.AddLinearCost(-t)
    if stage.gain_bound is not None:
        for c in _unique(cos_range(spec.q2_range)):
            G = gain_bound_matrix(Q, c, spec)
            prog.AddLinearMatrixInequalityConstraint(0.5 * (G + G.T) - eye / stage.gain_bound)
    return prog, Q, mu


def _solve_stage_drake(spec: DesignSpec, vertices: Sequence[Vertex], stage: _Stage) -> _StageResult:
    from pydrake.solvers import SolutionResult

    # Drake's symbolic Expression NaN-boxes its values, and numpy's object-dtype
    # matmul loops then report the FE_INVALID flag left by Drake's internal
    # comparisons as "invalid value encountered in matmul". No floating-point
    # arithmetic of ours happens while building the program, so that report is
    # silenced here only.
    with np.errstate(invalid="ignore"):
        prog, Q, mu = _drake_program(spec, vertices, stage)
    solver, options = _solver_options_drake(spec)
    start = time.perf_counter()
    result = solver.Solve(prog, None, options)
    elapsed = time.perf_counter() - start
    code = result.get_solution_result()
    details = result.get_solver_details()
    # Drake's kSolutionFound may cover a reduced-accuracy answer; ask the solver
    # itself (Clarabel "Solved", SCS status 1 = SCS_SOLVED, CSDP return code 0).
    native = {
        "clarabel": lambda: (details.status, details.status == "Solved"),
        "scs": lambda: (f"scs_status {details.scs_status}", details.scs_status == 1),
        "csdp": lambda: (f"return_code {details.return_code}", details.return_code == 0),
    }[spec.solver]
    native_status, native_solved = native()
    status = f"{code.name} ({native_status})"
    if code == SolutionResult.kSolutionFound and native_solved:
        Qv = np.asarray(result.GetSolution(Q), dtype=float)
        muv = float(result.GetSolution(mu)) if stage.mu is None else stage.mu
        return _StageResult("solved", status, Qv, muv, elapsed)
    if code in (SolutionResult.kInfeasibleConstraints, SolutionResult.kInfeasibleOrUnbounded):
        return _StageResult("infeasible", status, None, None, elapsed)
    return _StageResult("failed", status, None, None, elapsed)


def _solve_stage_cvxpy(spec: DesignSpec, vertices: Sequence[Vertex], stage: _Stage) -> _StageResult:
    """The same stage written directly in cvxpy's algebra (an independent formulation)."""
    import cvxpy as cp

    n = 2
    H, D = spec.H_matrix, spec.D_matrix
    p = H.shape[0]
    k_r_k = [v.K @ np.linalg.solve(D.T @ D, v.K.T) for v in vertices]
    Q = cp.Variable((n, n), symmetric=True)
    constraints = [Q >> spec.q_floor * np.eye(n)]
    if stage.mu is None:
        mu = cp.Variable()
        constraints.append(mu >= 0)
        objective = cp.Maximize(mu)
    else:
        mu = stage.mu
    for v, krk in zip(vertices, k_r_k, strict=True):
        cross = -v.C @ Q @ v.M.T
        W = cross + cross.T - krk + mu * np.eye(n)
        MQH = v.M @ Q @ H.T
        block = cp.bmat([[W, MQH], [MQH.T, -np.eye(p)]])
        constraints.append(block << -spec.lmi_margin * np.eye(n + p))
    if stage.maximise == "t":
        t = cp.Variable()
        constraints.append(Q >> t * np.eye(n))
        objective = cp.Maximize(t)
    if stage.gain_bound is not None:
        K = np.asarray(stiffness_matrix(spec.params), dtype=float)
        for c in _unique(cos_range(spec.q2_range)):
            M = np.asarray(mass_matrix(np.array([0.0, math.acos(c)]), spec.params), dtype=float)
            X = Q @ M @ np.linalg.solve(K, D.T @ D)
            constraints.append((X + X.T) / 2 >> np.eye(n) / stage.gain_bound)
    problem = cp.Problem(objective, constraints)
    if spec.solver == "clarabel":
        keys = ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio")
        solver, opts = cp.CLARABEL, dict.fromkeys(keys, _CLARABEL_TOL)
    elif spec.solver == "scs":
        solver, opts = (
            cp.SCS,
            {"eps_abs": _SCS_EPS, "eps_rel": _SCS_EPS, "max_iters": _SCS_MAX_ITERS},
        )
    else:
        raise ValueError("cvxpy has no CSDP interface; use solver 'clarabel' or 'scs'")
    start = time.perf_counter()
    # cvxpy reports an inaccurate solution with a UserWarning as well as with its
    # status; the status is what we act on (not solved -> refuse), so the
    # warning is recorded into the status text instead of being emitted.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            problem.solve(solver=solver, **opts)
        except cp.error.SolverError as exc:
            return _StageResult("failed", f"SolverError: {exc}", None, None, 0.0)
    elapsed = time.perf_counter() - start
    status = str(problem.status)
    if caught:
        status += " (" + "; ".join(str(w.message) for w in caught) + ")"
    if problem.status == cp.OPTIMAL:
        muv = float(mu.value) if stage.mu is None else stage.mu
        return _StageResult("solved", status, np.asarray(Q.value, dtype=float), muv, elapsed)
    if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return _StageResult("infeasible", status, None, None, elapsed)
    return _StageResult("failed", status, None, None, elapsed)


_BACKENDS: dict[str, Callable[[DesignSpec, Sequence[Vertex], _Stage], _StageResult]] = {
    "drake": _solve_stage_drake,
    "cvxpy": _solve_stage_cvxpy,
}


def _infeasible_at_infinite_gamma(spec: DesignSpec, backend: str) -> InfeasibleDesign:
    """Explain why even gamma -> infinity fails with Q >= q_floor I."""
    still = dataclasses.replace(spec, dq_max=[0.0, 0.0])
    r = _BACKENDS[backend](still, build_vertices(still), _Stage("mu", None, None))
    if r.outcome == "solved":
        return InfeasibleDesign(
            "speed_bounds_vs_floor",
            f"with Q >= q_floor I (q_floor = {spec.q_floor:g}) the vertex LMIs (19) fail even "
            f"for gamma -> infinity at the speed bounds dq_max = {spec.dq_max} rad/s "
            "(they hold at dq = 0): the Coriolis terms C Q M at the vertices are too large",
            "reduce dq_max (or the q2 range / mass range), or lower q_floor",
        )
    return InfeasibleDesign(
        "floor_vs_weights",
        f"even at dq = 0 and gamma -> infinity, Q >= q_floor I (q_floor = {spec.q_floor:g}) "
        "makes M Q H^T H Q M exceed K (D^T D)^-1 K",
        "lower q_floor, or reduce the state weight H, or reduce the input weight D "
        "(which enlarges K (D^T D)^-1 K; the lower bound d / k_min on gamma falls with it)",
    )


def _check(result: _StageResult, what: str, spec: DesignSpec) -> None:
    if result.outcome == "failed":
        raise SolverStatusError(
            f"{spec.solver} did not solve the {what} problem: status {result.status}; "
            "the design refuses to return an unsolved answer"
        )


def _design(spec: DesignSpec, backend: str) -> LmiDesign:
    solve_stage = _BACKENDS[backend]
    vertices = build_vertices(spec)
    results: list[_StageResult] = []

    if spec.gamma is not None and spec.gamma <= weight_gamma_bound(spec):
        raise InfeasibleDesign(
            "gamma_vs_weights",
            f"gamma = {spec.gamma:g} is not above {weight_gamma_bound(spec):.6g} = "
            "1/sqrt(lambda_min(K (D^T D)^-1 K) - margin), which (19) needs at dq = 0 "
            "whatever Q is (stiffness at its smallest factor)",
            f"increase gamma above {weight_gamma_bound(spec):.4g}, or decrease the input "
            "weight D (gamma_min scales like d / k_min)",
        )

    # gamma_min: the smallest gamma with Q >= q_floor I (degenerate: Q -> floor),
    # reported as the reference, and used when gamma is to be chosen.
    first = solve_stage(spec, vertices, _Stage("mu", None, None))
    results.append(first)
    _check(first, "smallest-gamma", spec)
    if first.outcome == "infeasible" or first.mu <= 0.0:
        raise _infeasible_at_infinite_gamma(spec, backend)
    gamma_min = 1.0 / math.sqrt(first.mu)

    gain_bound = None
    if spec.rule == "max_lambda_min":
        gamma = spec.gamma if spec.gamma is not None else spec.gamma_factor * gamma_min
    else:
        gain_bound = spec.gain_bound
        best = solve_stage(spec, vertices, _Stage("mu", None, gain_bound))
        results.append(best)
        _check(best, "smallest-gamma-with-gain-bound", spec)
        if best.outcome == "infeasible" or best.mu <= 0.0:
            raise InfeasibleDesign(
                "gain_bound",
                f"no Q satisfies the vertex LMIs (19) together with the gain bound "
                f"||(D^T D)^-1 B2^T P|| <= {gain_bound:g} (sufficient condition "
                "sym(Q M K^-1 D^T D) >= I / gain_bound), for any gamma",
                "raise gain_bound, or reduce the state weight H relative to D, "
                "or shrink dq_max / the q2 range",
            )
        gamma = (1.0 + MIN_GAMMA_SLACK) / math.sqrt(best.mu)

    final = solve_stage(spec, vertices, _Stage("t", 1.0 / gamma**2, gain_bound))
    results.append(final)
    _check(final, "max-lambda_min(Q)", spec)
    if final.outcome == "infeasible":
        raise InfeasibleDesign(
            "gamma_below_minimum",
            f"gamma = {gamma:.6g} is below the smallest feasible gamma {gamma_min:.6g} for "
            f"these bounds (q2 in {spec.q2_range} rad, |dq| <= {spec.dq_max} rad/s) and "
            f"Q >= {spec.q_floor:g} I",
            f"increase gamma (to about {2 * gamma_min:.3g}, twice the minimum), or shrink "
            "dq_max / the q2 range, or lower q_floor",
        )

    Q = 0.5 * (final.Q + final.Q.T)
    P = np.linalg.inv(Q)
    P = 0.5 * (P + P.T)
    certificate = verify(P, Q, gamma, spec, vertices)
    lo, hi = spec.q2_range
    grid = np.unique(np.concatenate([np.linspace(lo, hi, 721), [spec.nominal_q2]]))
    gains = controller_gain(P, grid, spec)
    return LmiDesign(
        spec=spec,
        P=_frozen_array(P),
        Q=_frozen_array(Q),
        gamma=float(gamma),
        gamma_min=float(gamma_min),
        vertices=tuple(vertices),
        solver=spec.solver,
        backend=backend,
        status="solved",
        solver_status=final.status,
        solve_time=float(sum(r.solve_time for r in results)),
        n_solves=len(results),
        certificate=certificate,
        gain=_frozen_array(controller_gain(P, spec.nominal_q2, spec)),
        gain_norm_max=float(np.max(np.linalg.norm(gains, ord=2, axis=(-2, -1)))),
    )


def solve_design(spec: DesignSpec | None = None) -> LmiDesign:
    """Solve the vertex LMIs (19) with Drake's MathematicalProgram and verify the result.

    Raises InfeasibleDesign (which condition, what to relax), SolverStatusError (a
    status other than solved) or VerificationError (see `verify`); never
    returns an unverified answer.
    """
    return _design(DesignSpec() if spec is None else spec, "drake")


def solve_design_cvxpy(spec: DesignSpec | None = None) -> LmiDesign:
    """The same design through cvxpy (Clarabel or SCS): the cross-check of `solve_design`."""
    return _design(DesignSpec() if spec is None else spec, "cvxpy")


def default_design() -> LmiDesign:
    """The stored design of the default controller (fjr_drake/data/default_design.json).

    No solver is needed; the vertex LMIs are re-checked at the stored Q on load.
    Regenerate the file with scripts/make_default_design.py.
    """
    design = LmiDesign.load(DEFAULT_DESIGN_PATH)
    mu = 1.0 / design.gamma**2
    H, D = design.H, design.D
    worst = max(
        float(np.linalg.eigvalsh(vertex_matrix(design.Q, mu, v.M, v.C, v.K, H, D))[-1])
        for v in build_vertices(design.spec)
    )
    if worst > design.spec.tol:
        raise VerificationError(
            f"{DEFAULT_DESIGN_PATH}: the stored Q violates the vertex LMIs ({worst:.3g}); "
            "regenerate it with scripts/make_default_design.py"
        )
    return design


# --------------------------------------------------------------------------
# Command line: `fjr lmi`
# --------------------------------------------------------------------------


def cli_lmi(args) -> int:
    """`fjr lmi [--scenario FILE] [--gamma G] [--solver S] --out design.json`."""
    start = time.perf_counter()
    scenario = getattr(args, "scenario", None)
    spec = load_design_spec(scenario) if scenario else DesignSpec()
    changes: dict = {}
    if getattr(args, "gamma", None) is not None:
        changes.update(gamma=float(args.gamma), rule="max_lambda_min")
    if getattr(args, "solver", None):
        changes["solver"] = args.solver
    if changes:
        spec = dataclasses.replace(spec, **changes)
    backend = getattr(args, "backend", None) or "drake"
    try:
        design = _design(spec, backend)
    except DesignError as exc:
        print(f"fjr lmi: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    out = design.save(args.out)
    print(design.summary())
    print(f"wrote {out} ({time.perf_counter() - start:.2f} s)")
    return 0
