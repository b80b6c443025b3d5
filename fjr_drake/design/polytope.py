"""The polytope of states, its vertices, and the matrices of (19) and (9).

The box of `parameter_box` bounds cos q2, a = h dq1 and b = h dq2 (and the mass
factor); (19) is multi-affine in them, so its value at the corners covers the
box (`build_vertices`). `vertex_matrix` is (18)/(19), `hji_matrix` is (9).
"""

from __future__ import annotations

import itertools
import math
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fjr_drake.design.spec import DesignSpec
from fjr_drake.model.dynamics import coriolis_matrix, inertia_terms, mass_matrix, stiffness_matrix
from fjr_drake.model.params import ArmParams

__all__ = [
    "Vertex",
    "build_vertices",
    "controller_gain",
    "cos_range",
    "frozen_array",
    "gain_bound_matrix",
    "hji_matrix",
    "make_vertex",
    "mass_scaling_holds",
    "max_abs_sin",
    "mismatch_factor",
    "parameter_box",
    "sector_edges",
    "sector_vertices",
    "sin_range",
    "state_matrices",
    "unique_values",
    "vertex_matrix",
    "weight_gamma_bound",
]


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

    def matrix(self, Q, mu, H, D) -> np.ndarray:
        """The matrix of (19) at this vertex (`vertex_matrix`), for Q and mu = 1/gamma^2."""
        return vertex_matrix(
            Q, mu, self.M, self.C, self.K, H, D, self.mass_factor, self.stiffness_factor
        )

    @classmethod
    def from_dict(cls, data: Mapping) -> Vertex:
        arrays = {k: frozen_array(data[k]) for k in ("M", "C", "K")}
        scalars = {
            k: float(data[k]) for k in ("cos_q2", "a", "b", "mass_factor", "stiffness_factor")
        }
        return cls(**scalars, **arrays)


def frozen_array(value) -> np.ndarray:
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
        frozen_array(M),
        frozen_array(C),
        frozen_array(K),
    )


def unique_values(values: Sequence[float]) -> list[float]:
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
    With `spec.polytope == "sectors"` the vertices are those of `sector_vertices`.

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
    the range and |dq_i| <= dq_max[i]. Checked numerically in tests/design/test_polytope.py.

    Uncertainty. With the true plant M = f M0, K = k K0 and the controller's u_r on
    the nominal B2, K enters (19) only as rho K (D^T D)^-1 K = (f^2 - 2 f k) K0 (D^T
    D)^-1 K0 (`mismatch_factor`). That term is affine in k with a negative
    semi-definite coefficient, so the worst case is the smallest k and every
    vertex uses stiffness_range[0]; and it is convex in f (f^2 times a positive
    semi-definite matrix), so for fixed (c, a, b) the matrix at any f between two
    vertices is below the convex combination of their values: the two ends of
    the mass range still suffice.
    """
    if spec.polytope == "sectors":
        return sector_vertices(spec)
    box = parameter_box(spec)
    k_min = spec.stiffness_range[0]
    vertices = []
    for f in unique_values(box["mass_factor"]):
        for c in unique_values(box["cos_q2"]):
            for a in unique_values(box["a"]):
                for b in unique_values(box["b"]):
                    vertices.append(make_vertex(spec.params, c, a, b, f, k_min))
    return vertices


def sin_range(q2_range: Sequence[float]) -> tuple[float, float]:
    """[min, max] of sin q2 over the q2 interval (sin q = cos(q - pi/2))."""
    lo, hi = q2_range
    return cos_range((lo - math.pi / 2, hi - math.pi / 2))


def sector_edges(spec: DesignSpec) -> np.ndarray:
    """The q2 values that cut the range into `spec.sectors` equal arcs."""
    lo, hi = spec.q2_range
    return np.linspace(lo, hi, spec.sectors + 1)


def sector_vertices(spec: DesignSpec) -> list[Vertex]:
    """The vertices of the "sectors" polytope: a box per arc of q2, crossed with the speeds.

    The box of `parameter_box` treats cos q2 and sin q2 as independent, so its
    corners pair cos q2 = +-1 with the largest |h dq1|, where sin q2 = 0: states
    that do not exist. Here the q2 range is cut into arcs; on each arc,
    (cos q2, sin q2) lies in the box [min cos, max cos] x [min sin, max sin] of
    that arc, which hugs the unit circle more closely the shorter the arc.

    Why the corners of each arc's box suffice. With a = kappa s dq1 and
    b = kappa s dq2 (s = sin q2, kappa = f m2 l1 lc2), the matrix of (19) is
    multi-affine in (c, s, dq1, dq2): M is affine in c, C is linear in
    s dq1 and s dq2, and (19) holds products C Q M, i.e. monomials c s dq_i of
    degree one in each variable (the argument of `build_vertices`, with s and
    dq_i as separate coordinates). So (19) at the 16 corners (c, s, +-dq1max,
    +-dq2max) of an arc's box holds on the whole box, and the union of the arcs
    covers every state with q2 in the range and |dq_i| <= dq_max[i]. (A polygon
    around the circle would not do: on its edges c and s vary together, and the
    c s terms make (19) quadratic along them, so its vertices do not bound it.)
    The mass and stiffness factors are handled as in `build_vertices`.
    """
    edges = sector_edges(spec)
    k_min = spec.stiffness_range[0]
    vertices = []
    for f in unique_values(spec.mass_range):
        kappa = inertia_terms(spec.params)[1] * f
        for a0, a1 in itertools.pairwise(edges):
            for c in unique_values(cos_range((a0, a1))):
                for s in unique_values(sin_range((a0, a1))):
                    for v1 in unique_values((-spec.dq_max[0], spec.dq_max[0])):
                        for v2 in unique_values((-spec.dq_max[1], spec.dq_max[1])):
                            a, b = kappa * s * v1, kappa * s * v2
                            vertices.append(make_vertex(spec.params, c, a, b, f, k_min))
    return vertices


# --------------------------------------------------------------------------
# The matrices of (19) and (9)
# --------------------------------------------------------------------------


def mismatch_factor(mass_factor: float = 1.0, stiffness_factor: float = 1.0) -> float:
    """rho = r^2 - 2 r, r = f / k: the weight of the K (D^T D)^-1 K term of (19) when the
    true plant has M = f M_n and K = k K_n but u_r (10) uses the nominal B2.

    With B2 = M^-1 K and B2_n = M_n^-1 K_n = r B2, (9) for u_r = -(D^T D)^-1 B2_n^T P s
    and z = H s + D u_r reads
        P A + A^T P + P B1 B1^T P / gamma^2 + H^T H
            + P (B2_n R^-1 B2_n^T - B2 R^-1 B2_n^T - B2_n R^-1 B2^T) P <= 0,
    and the last term is rho P B2 R^-1 B2^T P (R = D^T D). Multiplied by M Q on both
    sides it is rho K R^-1 K in (19). The nominal plant has rho = -1: (9) and (19) as
    in the paper. The design can certify gamma only where rho < 0, i.e. f < 2 k.
    """
    r = mass_factor / stiffness_factor
    return r * r - 2.0 * r


def vertex_matrix(
    Q, mu, M, C, K, H, D, mass_factor: float = 1.0, stiffness_factor: float = 1.0
) -> np.ndarray:
    """The block matrix of (18)/(19) at one vertex; (19) asks for it to be <= 0.

        [[W, M Q H^T], [H Q M^T, -I]],
        W = -C Q M^T - M Q C^T + rho K (D^T D)^-1 K^T + mu I,   mu = 1/gamma^2,

    with M, C, K the true plant's at the vertex and rho = `mismatch_factor` (-1 for
    the nominal plant, the paper's (19)). Affine in (Q, mu). Works for floats and
    for numpy object arrays of Drake symbolic variables (Q, mu), which is how the
    Drake program is built.
    """
    M, C, K, H, D = (np.asarray(x, dtype=float) for x in (M, C, K, H, D))
    n, p = M.shape[0], H.shape[0]
    k_r_k = K @ np.linalg.solve(D.T @ D, K.T)
    rho = mismatch_factor(mass_factor, stiffness_factor)
    cross = -C @ Q @ M.T
    W = cross + cross.T + rho * k_r_k + mu * np.eye(n)
    MQH = M @ Q @ H.T
    return np.block([[W, MQH], [MQH.T, -np.eye(p)]])


def hji_matrix(P, gamma, M, C, K, H, D, mass_factor=1.0, stiffness_factor=1.0) -> np.ndarray:
    """The left side of (9), with A = -M^-1 C, B1 = -M^-1, B2 = M^-1 K.

    M, C, K may be stacks (..., 2, 2) of states, the factors scalars or (...,)
    arrays; the result is a stack of symmetric 2 x 2 matrices, which (9) asks to be
    <= 0. M, C, K are the true plant's; the controller's u_r uses the nominal B2
    (`mismatch_factor`), so the last term is weighted by rho (-1 when nominal).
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
    rho = np.asarray(mismatch_factor(np.asarray(mass_factor, float), stiffness_factor))
    rho = rho[..., None, None] if rho.ndim else rho
    out = (
        PA
        + np.swapaxes(PA, -1, -2)
        + (PB1 @ np.swapaxes(PB1, -1, -2)) / gamma**2
        + H.T @ H
        + rho * (PB2 @ r_inv @ np.swapaxes(PB2, -1, -2))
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
    """1 / sqrt(-rho lambda_min(K (D^T D)^-1 K) - margin) at the smallest stiffness.

    The box contains dq = 0 (a = b = 0), where (19) reduces to
    mu I + rho K (D^T D)^-1 K + M Q H^T H Q M <= -margin I; so any feasible gamma
    is above this bound, whatever Q and the speed bounds. rho = -1 for the nominal
    model; under a mass or stiffness range it is `mismatch_factor`, worst at the end
    of the mass range with the largest rho (inf if rho >= 0 there).
    """
    k_min = spec.stiffness_range[0]
    K = k_min * np.asarray(stiffness_matrix(spec.params), dtype=float)
    D = spec.D_matrix
    rho = max(mismatch_factor(f, k_min) for f in spec.mass_range)
    k_r_k = float(np.linalg.eigvalsh(K @ np.linalg.solve(D.T @ D, K.T))[0])
    lam = -rho * k_r_k - spec.lmi_margin
    return math.inf if lam <= 0 else 1.0 / math.sqrt(lam)
