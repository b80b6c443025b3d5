"""The backstepping laws: robust recursive H-infinity control (the paper's method).

Step 1, the fictitious control of the link subsystem (section III.B):

    e = q - q_d,  dx1r = dq_d - Lambda e,  ddx1r = ddq_d - Lambda de,  s = dq - dx1r
    u_t  = K^-1 (M ddx1r + C dx1r + G) + q                      (Assumption 2)
    u_r  = -(D^T D)^-1 B2^T P s,  B2 = M^-1 K                    (10), P from LMIs (19)
    u_f1 = u_t + u_r

Step 2, the real torque (Theorem 1, eqs. (3)-(4), and section III.C):

    e1 = theta - u_f1,  u_f2 = d/dt u_f1 - 2 c_E B2^T P s - alpha1 e1   (3), docs/paper.md R5
    e2 = dtheta - u_f2
    tau = J (d/dt u_f2 + J^-1 (B dtheta + K (theta - q)) - e1 - alpha2 e2)   (4)

plus the robust bounding terms of III.C (typos corrected, docs/paper.md R3-R4):

    u_f2 += -e1 ||e1||^2 / (||e1||^3 + eps1) rho1,  rho1 = c11 ||e1|| + d1 ||s|| + d2
    tau  += -J_max e2 / (||e2|| + eps2) rho2,
            rho2 = c22 ||e2|| + k1 ||theta - q|| + k2 ||dq||^2 + k3

All model terms use the controller's nominal `ArmParams`. d/dt u_f1, d^2/dt^2
u_f1 and d/dt of the robust u_f2 term are computed along the nominal model
with second-order jets (`fjr_drake.model.jet`), from the measured state and the
reference up to its 4th derivative: no acceleration is measured.

The laws (`LAWS`; each is also the name of a controller, `controller:` in a scenario):
  "proposed"      Theorem 1 plus the robust terms of III.C (the paper's method as
                  we run it; the default).
  "ce"            Theorem 1 only (certainty equivalence, no robust terms).
  "paper_robust"  III.C as written: u_f2 and tau are the robust terms alone.
"""

import math
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np

from fjr_drake.laws.reference import split_reference
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.jet import deriv1, deriv2, jet_array, value
from fjr_drake.model.params import ArmParams

__all__ = [
    "LAWS",
    "LAW_TERMS",
    "VARIANT_ALIASES",
    "BacksteppingConstants",
    "BacksteppingDiagnostics",
    "FictitiousControl",
    "HinfGain",
    "LinkErrors",
    "backstepping_torque",
    "fictitious_control",
    "link_errors",
    "per_joint",
    "performance_output",
    "robust_tau",
    "robust_uf2",
]

#: The backstepping laws, by the controller name that selects them.
LAWS = ("proposed", "ce", "paper_robust")
#: Which terms each law uses: (certainty-equivalence terms of Theorem 1, robust terms of III.C).
LAW_TERMS = {"proposed": (True, True), "ce": (True, False), "paper_robust": (False, True)}
#: `backstepping.variant` (the old name of the choice, kept as an alias) -> the law.
VARIANT_ALIASES = {"combined": "proposed", "ce": "ce", "paper_robust": "paper_robust"}


@dataclass
class BacksteppingConstants:
    """Constants of the recursive design; see the module docstring for the laws."""

    # Deprecated alias of the scenario's `controller:` ("combined" = "proposed", "ce",
    # "paper_robust"); "" (the default) leaves the choice to `controller:`. Kept so that
    # scenario files written before the rename still load (Scenario folds it in).
    variant: str = ""
    # Lambda = diag(lam), 1/s: the corner frequency of s = de + Lambda e, so e
    # decays like exp(-lam t) once s is small. The steady error under model
    # mismatch scales like 1/(alpha1 lam) (the certainty-equivalence terms see
    # a phantom acceleration M^-1 (G - G_hat)); 40 is the smallest multiple of 10
    # with which all five paper cases meet every target with a 25 % margin
    # (docs/tuning.md; scripts/tuning.py reproduces it).
    # One value per joint, or one for all joints (a scalar or a 1-list in YAML).
    lam: list[float] | float = field(default_factory=lambda: [40.0, 40.0])
    # alpha1, alpha2 of (3)-(4), 1/s: the e1 and e2 loop rates. The (e1, e2) error
    # system has eigenvalues -alpha +- 1j; 150 is the smallest multiple of 50 at or
    # above the fastest motor mode sqrt(k/J) = 122.5 rad/s (docs/tuning.md). One value
    # for all joints, or one per joint.
    alpha1: list[float] | float = 150.0
    alpha2: list[float] | float = 150.0
    # rho1 = c11 ||e1|| + d1 ||s|| + d2 and boundary layer eps1 (rad^3) of (12):
    # for ||e1|| >> eps1^(1/3) = 0.01 rad the term is -rho1 e1/||e1||.
    # d2 = 1 rad/s bounds the certainty-equivalence residual of d/dt u_f1 at
    # +-20 % mass/stiffness (lam dG/k + ||Kg M^-1 dG|| with dG = 0.2 G).
    c11: float = 0.0
    d1: float = 0.0
    d2: float = 1.0
    eps1: float = 1e-6
    # rho2 = c22 ||e2|| + k1 ||theta - q|| + k2 ||dq||^2 + k3 and eps2 (rad/s):
    # k1 = 0.2 k_max / J bounds J^-1 dK (theta - q) at +-20 % stiffness;
    # eps2 = 0.1 rad/s keeps the boundary-layer gain J rho2 / eps2 modest.
    c22: float = 0.0
    k1: float = 3000.0
    k2: float = 0.0
    k3: float = 0.0
    eps2: float = 0.1
    # J_max / J_nominal: the upper bound of the motor inertia used by the robust tau.
    j_max_factor: float = 1.0
    # Smoothing of the Euclidean norms inside rho1 (rad), so that d/dt rho1 exists at 0.
    norm_smoothing: float = 1e-6
    # Weight c_E of the storage function in V = c_E s^T P s + |e1|^2/2 + |e2|^2/2.
    # Any c_E > 0 keeps Theorem 1 and the L2 gain <= gamma from w to z (the
    # dissipation inequality is multiplied by c_E), but it sets the size of the
    # backstepping cross term 2 c_E B2^T P s. P's scale is arbitrary: (H, D,
    # gamma) -> sigma (H, D, gamma) leaves u_r unchanged and scales P by sigma^2.
    # 0 means "auto": c_E = 1 / lambda_max(D^T D), i.e. E measured with the
    # input weight normalised to D^T D = I, where z = [h s; u_r] in rad units.
    storage_weight: float = 0.0

    @classmethod
    def paper_robust_defaults(cls, base: "BacksteppingConstants | None" = None):
        """Constants for III.C as written (law "paper_robust"), by its bounding rule.

        There u_f2 and tau are the robust terms alone, so rho1 and rho2 must bound
        the whole of Delta1 and Delta2 of (20), along the literal law's own closed
        loop (docs/paper_robust.md; scripts/paper_robust_bounds.py measures it).
        Derived: c11 = alpha1; d1 = 2 >= max ||2 c_E B2^T P|| = 0.20 over q2 and the
        five paper plants; k1 = max k / J = 1.2 * 1500 / 0.1 (stiffness +20 %).
        Measured along the law's own runs: d2 = 5 >= ||d/dt u_f1|| <= 4.25 rad/s in
        the motion. k3, c22, eps1 and eps2 come from scripts/paper_robust_study.py
        (0.1 ms log): among the points that settle on all five plants with 0
        oscillations, keep rho1 >= 1.25 ||Delta1|| and rho2 >= 1.25 ||Delta2||
        outside the pulse window [2.3, 2.4) s, and whose grid neighbours all
        settle, the one with the smallest worst-case peak torque (717 N m: the
        300 N m target is missed). `base` keeps its other constants (lam, alphas,
        smoothing).
        """
        return replace(
            cls() if base is None else base,
            c11=150.0,
            d1=2.0,
            d2=5.0,
            eps1=4e-6,
            c22=300.0,
            k1=18000.0,
            k2=1.0,
            k3=3000.0,
            eps2=0.3,
        )

    def __post_init__(self) -> None:
        if self.variant and self.variant not in VARIANT_ALIASES:
            raise ValueError(
                f"backstepping.variant must be one of {tuple(VARIANT_ALIASES)} (a deprecated "
                f"alias: prefer `controller:` {LAWS}), got {self.variant!r}"
            )
        self.lam = [float(v) for v in self.lam] if _is_list(self.lam) else [float(self.lam)]
        if not self.lam:
            raise ValueError("controller.lam must have one entry per joint (or one for all)")
        for name in ("alpha1", "alpha2"):
            v = getattr(self, name)
            if _is_list(v):
                if not v or not all(math.isfinite(x) and x > 0.0 for x in v):
                    raise ValueError(f"controller.{name} entries must be > 0, got {v!r}")
                setattr(self, name, float(v[0]) if len(v) == 1 else [float(x) for x in v])
            elif not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"controller.{name} must be > 0, got {v!r}")
        for name in ("eps1", "eps2", "j_max_factor", "norm_smoothing"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"controller.{name} must be > 0, got {v!r}")
        for name in ("c11", "d1", "d2", "c22", "k1", "k2", "k3", "storage_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"controller.{name} must be >= 0, got {v!r}")
        if not all(math.isfinite(v) and v > 0.0 for v in self.lam):
            raise ValueError(f"controller.lam entries must be > 0, got {self.lam!r}")


@dataclass(frozen=True)
class HinfGain:
    """What the law needs from the LMI design: P of (9) and (D^T D)^-1; and the weights
    H, D of the performance output z = H s + D u_r (8), when known."""

    P: np.ndarray
    dtd_inv: np.ndarray
    gamma: float = float("nan")
    H: np.ndarray | None = None
    D: np.ndarray | None = None

    @classmethod
    def from_design(cls, design) -> "HinfGain":
        D = np.asarray(design.D, float)
        return cls(
            P=np.asarray(design.P, float),
            dtd_inv=np.linalg.inv(D.T @ D),
            gamma=float(design.gamma),
            H=np.asarray(design.H, float),
            D=D,
        )

    def storage_weight(self, constants: "BacksteppingConstants") -> float:
        """c_E of V (see `BacksteppingConstants.storage_weight`)."""
        if constants.storage_weight > 0.0:
            return constants.storage_weight
        return float(np.min(np.linalg.eigvalsh(self.dtd_inv)))


def _is_list(value) -> bool:
    return isinstance(value, (list, tuple, np.ndarray))


def per_joint(value, n: int, name: str = "value"):
    """A per-joint constant as n entries: a scalar (or a 1-list) for every joint, or an
    n-list as it is. A scalar comes back as it is (the law multiplies vectors by it)."""
    if not _is_list(value):
        return value
    if len(value) == 1:
        return value[0]
    if len(value) != n:
        raise ValueError(
            f"controller.{name} has {len(value)} entries but the arm has {n} joints: give "
            f"one value per joint or one for all"
        )
    return np.asarray(value, float)


def _times(k, v):
    """k v for a per-joint constant k (scalar or n-vector) and an n-vector."""
    return dyn.ew(k, v) if _is_list(k) else k * v


def _norm(x, nu=0.0):
    """Euclidean norm; with nu > 0 the smooth sqrt(x.x + nu^2) - nu."""
    if nu == 0.0:
        return dyn.sqrt(dyn.dot(x, x))
    return dyn.sqrt(dyn.dot(x, x) + nu * nu) - nu


class FictitiousControl(NamedTuple):
    """u_f1 = u_t + u_r of III.B and what it is built from (n-vectors of any scalar type)."""

    u_f1: Any  # rad, the fictitious motor angle
    u_r: Any  # rad, the H-infinity term (10)
    s: Any  # rad/s, s = de + Lambda e
    e: Any  # rad, e = q - q_d
    coupling: Any  # rad/s, 2 c_E B2^T P s, the backstepping cross term of (3)


class BacksteppingDiagnostics(NamedTuple):
    """The intermediate signals of one evaluation of a backstepping law (n-vectors)."""

    s: Any  # rad/s
    e1: Any  # rad, theta - u_f1
    e2: Any  # rad/s, dtheta - u_f2
    u_f1: Any  # rad
    u_f2: Any  # rad/s
    du_f1: Any  # rad/s, d/dt u_f1 along the nominal model
    du_f2: Any  # rad/s^2, d/dt u_f2 along the nominal model
    u_r: Any  # rad


class LinkErrors(NamedTuple):
    """The link errors of III.B and the model's terms at (q, dq)."""

    e: object  # q - q_d
    s: object  # de + Lambda e
    dx1r: object  # dq_d - Lambda e, the reference velocity of the s-loop
    ddx1r: object  # ddq_d - Lambda de
    terms: dyn.LinkTerms  # M, C, G of the nominal model at (q, dq)


def lambda_vector(lam, n: int) -> list:
    """Lambda's diagonal for n joints: one entry per joint, or one for all."""
    lam = list(lam) if _is_list(lam) else [lam]
    if len(lam) == 1:
        return lam * n
    if len(lam) != n:
        raise ValueError(
            f"controller.lam has {len(lam)} entries but the arm has {n} joints: give one "
            "value per joint or one for all"
        )
    return lam


def link_errors(q, dq, ref, p: ArmParams, lam) -> LinkErrors:
    """What every fictitious control u_t + u_r of III.B is built from: the errors and the
    nominal model's terms. `ref` is (q_d, dq_d, ddq_d); any scalar type, batches and Jets;
    `p` any arm of `model.dynamics`."""
    q_d, dq_d, ddq_d = ref
    lam = lambda_vector(lam, len(q))
    e = q - q_d
    de = dq - dq_d
    dx1r = dq_d - dyn.ew(lam, e)
    ddx1r = ddq_d - dyn.ew(lam, de)
    s = dq - dx1r
    return LinkErrors(e, s, dx1r, ddx1r, dyn.link_terms(q, dq, p))


def fictitious_control(q, dq, ref, p: ArmParams, gain: HinfGain, lam, c_e=1.0):
    """u_f1 = u_t + u_r of III.B and the quantities it is built from.

    Works for any scalar type and for batches; with Jet inputs it returns
    u_f1 with its time derivatives. `ref` is (q_d, dq_d, ddq_d) (n-vectors).
    """
    e, s, dx1r, ddx1r, terms = link_errors(q, dq, ref, p, lam)
    # y = M^-1 P s, so that B2^T P s = K M^-1 P s = K y (K and M symmetric).
    y = dyn.matvec(terms.mass_inverse(), dyn.matvec(gain.P, s))
    k = dyn.stiffness(p)
    torque = terms.inverse_dynamics(dx1r, ddx1r)
    u_t = dyn.ew(1.0 / k, torque) + q
    u_r = -dyn.matvec(gain.dtd_inv, dyn.ew(k, y))
    return FictitiousControl(u_t + u_r, u_r, s, e, dyn.ew(2.0 * c_e * k, y))


def robust_uf2(e1, s, c: BacksteppingConstants):
    """The robust term of u_f2: -e1 ||e1||^2 / (||e1||^3 + eps1) rho1 of (12), rho1 of III.C."""
    nu = c.norm_smoothing
    n2 = dyn.dot(e1, e1)
    n3 = (n2 + nu * nu) ** 1.5 - nu**3  # smooth ||e1||^3
    rho1 = c.c11 * _norm(e1, nu) + c.d1 * _norm(s, nu) + c.d2
    return dyn.smul(-(n2 / (n3 + c.eps1) * rho1), e1)


def robust_tau(q, theta, dq, e2, p, c: BacksteppingConstants):
    """The robust term of tau: -J_max e2 / (||e2|| + eps2) rho2 of III.C (docs/paper.md R4)."""
    rho2 = c.c22 * _norm(e2) + c.k1 * _norm(theta - q) + c.k2 * dyn.dot(dq, dq) + c.k3
    j_max = c.j_max_factor * dyn.motor_inertia(p)
    return dyn.smul(-rho2 / (_norm(e2) + c.eps2), dyn.ew(j_max, e2))


def performance_output(x, ref, p: ArmParams, gain: HinfGain, lam):
    """z = H s + D u_r of (8): the performance output gamma is about, from the state and
    the reference (any scalar type, batches too; needs `gain.H` and `gain.D`)."""
    if gain.H is None or gain.D is None:
        raise ValueError("the performance output needs the design's H and D (HinfGain.from_design)")
    q, _, dq, _ = dyn.split_state(x)
    r = split_reference(ref)
    f = fictitious_control(q, dq, (r[0], r[1], r[2]), p, gain, lam)
    rows = []
    n = len(q)
    for i in range(gain.H.shape[0]):
        row = gain.H[i, 0] * f.s[0]
        for j in range(1, n):
            row = row + gain.H[i, j] * f.s[j]
        for j in range(n):
            row = row + gain.D[i, j] * f.u_r[j]
        rows.append(row)
    return np.array(rows)


def backstepping_torque(
    x, ref, p: ArmParams, gain: HinfGain, c: BacksteppingConstants, law: str = "proposed"
):
    """Motor torque of the backstepping law `law` (one of `LAWS`).

    Parameters
    ----------
    x : the 4n-vector state; ref : the 5n-vector (q_d, dq_d, ddq_d, d3q_d, d4q_d).
        Both may be batches (shape (4n, N) and (5n, N)) and of any scalar type.
    p : the controller's nominal model (any arm of `model.dynamics`); gain : the
        H-infinity design's P and (D^T D)^-1.

    Returns
    -------
    tau : the n-vector of motor torques (N m).
    diagnostics : `BacksteppingDiagnostics`.
    """
    q, theta, dq, dtheta = dyn.split_state(x)
    r = split_reference(ref)
    try:
        use_ce, use_robust = LAW_TERMS[law]
    except KeyError:
        raise ValueError(f"law must be one of {LAWS}, got {law!r}") from None

    # Nominal link acceleration for the measured motor angle, and its time
    # derivative (which uses dtheta): a first-order pass of the same function.
    a = dyn.link_acceleration(q, dq, theta, p)
    da = deriv1(
        dyn.link_acceleration(jet_array(q, dq), jet_array(dq, a), jet_array(theta, dtheta), p)
    )

    # Second-order jets of u_f1 along (dq_d .. d4q_d, dq, a, da).
    ref_jets = (
        jet_array(r[0], r[1], r[2]),
        jet_array(r[1], r[2], r[3]),
        jet_array(r[2], r[3], r[4]),
    )
    f = fictitious_control(
        jet_array(q, dq, a), jet_array(dq, a, da), ref_jets, p, gain, c.lam, gain.storage_weight(c)
    )
    u_f1, du_f1, ddu_f1 = value(f.u_f1), deriv1(f.u_f1), deriv2(f.u_f1)
    s, ds = value(f.s), deriv1(f.s)

    e1 = theta - u_f1
    de1 = dtheta - du_f1
    u_f2 = 0.0 * e1
    du_f2 = 0.0 * e1
    n = len(q)
    alpha1 = per_joint(c.alpha1, n, "alpha1")
    if use_ce:
        u_f2 = du_f1 - value(f.coupling) - _times(alpha1, e1)
        du_f2 = ddu_f1 - deriv1(f.coupling) - _times(alpha1, de1)
    if use_robust:
        rob = robust_uf2(jet_array(e1, de1), jet_array(s, ds), c)
        u_f2 = u_f2 + value(rob)
        du_f2 = du_f2 + deriv1(rob)

    e2 = dtheta - u_f2
    tau = 0.0 * e2
    if use_ce:
        J = dyn.motor_inertia(p)
        tau = (
            dyn.ew(J, du_f2 - e1 - _times(per_joint(c.alpha2, n, "alpha2"), e2))
            + dyn.ew(dyn.damping(p), dtheta)
            + dyn.ew(dyn.stiffness(p), theta - q)
        )
    if use_robust:
        tau = tau + robust_tau(q, theta, dq, e2, p, c)
    return tau, BacksteppingDiagnostics(s, e1, e2, u_f1, u_f2, du_f1, du_f2, value(f.u_r))
