"""The specification of an H-infinity design (`DesignSpec`) and its defaults, with reasons."""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fjr_drake.model.params import ArmParams

__all__ = [
    "BACKENDS",
    "DEFAULT_DESIGN_PATH",
    "DEFAULT_DQ_MAX",
    "DEFAULT_GAIN_BOUND",
    "DEFAULT_GAMMA",
    "DEFAULT_GAMMA_FACTOR",
    "DEFAULT_INPUT_WEIGHT",
    "DEFAULT_LMI_MARGIN",
    "DEFAULT_Q2_RANGE",
    "DEFAULT_Q_FLOOR",
    "DEFAULT_STATE_WEIGHT",
    "FORMAT",
    "MIN_GAMMA_SLACK",
    "MIN_SAMPLES",
    "POLYTOPES",
    "REFERENCE_STATE_TIME",
    "RULES",
    "SOLVERS",
    "DesignSpec",
    "DesignSpecYaml",
    "design_spec_from_dict",
    "design_spec_from_yaml",
    "diagonal_weights",
    "load_design_spec",
]

# --------------------------------------------------------------------------
# Defaults of the design, with the reasons. Change them here only.
# --------------------------------------------------------------------------

#: d of D = [[0], [d I]] of the paper's stored design: the power of ten nearest
#: sqrt(k1 k2) = 1342 N m/rad (docs/tuning.md), so that K (D^T D)^-1 K = diag(2.25, 1.44)
#: is of order one like the other blocks of (19). The smallest feasible gamma is then about
#: d / k_min = 0.83 (at dq = 0 (19) needs 1/gamma^2 < lambda_min(K (D^T D)^-1 K)). The
#: rule for another arm takes sqrt(k1 k2) itself (`design.tuning.input_weight_rule`).
DEFAULT_INPUT_WEIGHT = 1000.0
#: s, h / d of the paper's weights (10 / 1000): the state weight in the arm's own units
#: (z = [h s; d u], so h / d is a time). The SDPs take their unit of Q from it
#: (`sdp.sdp_units`), the tuning rules start their search for h there (`tuning.PROBE_TAU`).
REFERENCE_STATE_TIME = 0.01
#: h of H = [[h I], [0]]: the largest value of the 1-2-5 series whose gain entries at
#: the nominal pose stay within 0.1 rad of motor angle per rad/s of s (docs/tuning.md;
#: 0.066 at h = 10, 0.128 at h = 20).
DEFAULT_STATE_WEIGHT = 10.0
#: gamma: the smallest value of the 1-2-5 series whose gain is within 10 % of its limit
#: for gamma -> infinity (docs/tuning.md): 2.0, 2.4 times the smallest feasible gamma
#: (0.83), with the gain 8.4 % above the limit (gamma = 1: 61 %).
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
#: Random starting points of the adversarial check (the 8 worst sampled states are
#: added): on the default design 8 random starts already reach the maximum that 256
#: reach (-14.2538 at q2 = 2.9914 rad, dq = (-8, -12) rad/s, measured), and each
#: costs a few tens of ms.
DEFAULT_ADVERSARIAL_STARTS = 16
#: Arcs of the "sectors" polytope: with 8 arcs of 45 degrees no corner of an arc's
#: (cos, sin) box lies farther than 1.22 from the origin (1.41 for the single box);
#: each arc costs 16 vertices (see `fjr lmi`'s comparison for what it buys).
DEFAULT_SECTORS = 8
POLYTOPES = ("box", "sectors")

SOLVERS = ("clarabel", "scs", "csdp")
RULES = ("max_lambda_min", "min_gamma")
BACKENDS = ("drake", "cvxpy")
FORMAT = "fjr_drake.lmi.design/1"

#: The design of the default controller, stored in the package (scripts/make_default_design.py).
DEFAULT_DESIGN_PATH = Path(__file__).resolve().parents[1] / "data" / "default_design.json"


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
    # When `solver` stops short of solved on an SDP, try the others of SOLVERS (Drake
    # ships all three): a first-order solver (SCS) or another interior-point one (CSDP)
    # often finishes what one interior-point method cannot. false: `solver` only.
    solver_fallback: bool = True
    rule: str = "max_lambda_min"  # one of RULES (see the module docstring)
    gain_bound: float = DEFAULT_GAIN_BOUND  # rad per rad/s, used by "min_gamma"
    q_floor: float = DEFAULT_Q_FLOOR  # Q >= q_floor I (unit of Q = (rad/s)^2 per unit of E)
    lmi_margin: float = DEFAULT_LMI_MARGIN  # vertex matrices <= -lmi_margin I
    nominal_q2: float = 0.0  # rad, pose at which the gain is reported (the scenario's start)
    n_samples: int = MIN_SAMPLES  # random states at which (9) is verified
    # Starting points of the adversarial check (a local optimiser maximising the
    # largest eigenvalue of (9) over the box); 0 turns it off.
    adversarial_starts: int = DEFAULT_ADVERSARIAL_STARTS
    # The vertex set of (19): "box" (the paper's: cos q2, h dq1, h dq2 at their extremes)
    # or "sectors" (the q2 range cut into `sectors` arcs, each with its own box in
    # (cos q2, sin q2), crossed with the speed box; see polytope.build_vertices).
    polytope: str = "box"
    sectors: int = DEFAULT_SECTORS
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
        if not isinstance(self.solver_fallback, bool):
            raise ValueError(
                f"DesignSpec.solver_fallback must be true or false, got {self.solver_fallback!r}"
            )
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
        if self.polytope not in POLYTOPES:
            raise ValueError(
                f"DesignSpec.polytope must be one of {POLYTOPES}, got {self.polytope!r}"
            )
        for name, minimum in (
            ("n_samples", MIN_SAMPLES),
            ("seed", 0),
            ("adversarial_starts", 0),
            ("sectors", 1),
        ):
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
    if path.is_dir():
        raise IsADirectoryError(f"scenario file {path} is a directory, not a YAML file")
    if not path.is_file():
        raise FileNotFoundError(f"scenario file not found: {path}")
    try:
        obj = yaml_load_typed(schema=DesignSpecYaml, filename=str(path), child_name=child_name)
    except KeyError:
        raise ValueError(f"{path} has no top-level `{child_name}:` section") from None
    except RuntimeError as exc:  # unknown keys, wrong types
        raise ValueError(f"{path}, section `{child_name}`: {exc}") from None
    return design_spec_from_yaml(obj)
