"""Equations (13)-(14) of the paper as pure functions, for the paper's arm and for n joints.

    M(q) ddq + C(q, dq) dq + G(q) = K (theta - q) + tau_ext      (13)
    J ddtheta + B dtheta + K (theta - q) = tau + tau_m            (14)

tau_ext is the external torque on the link side, tau_m the one on the motor side
(both optional, zero when not given; the paper has the link side only).

State order (docs/paper.md): x = [q (n), theta (n), dq (n), dtheta (n)], for the paper's
arm x = [q1, q2, theta1, theta2, dq1, dq2, dtheta1, dtheta2].

One interface, two implementations, chosen by the parameter object `p`: the paper's
planar two-link arm (`ArmParams`, or a view of its parameter vector) has the closed forms
of docs/paper.md below, which are also the reference of the golden record; an arm with n
revolute joints (`model.chain.ChainParams` or its `ChainView`) has the recursive
Newton-Euler passes of `model.rigid_body`. The laws ask for M, C, G, the inverse
dynamics M a + C v + G, the momentum terms, K, J and B through the functions here and
`link_terms`, never for which arm they have.

Every function works for float, AutoDiffXd and symbolic Expression scalars
(numpy object arrays), so the Drake wrapper gets scalar conversion for free,
for `fjr_drake.model.jet.Jet` (time derivatives), and for batches: a vector is
indexed v[0], v[1] and each entry may be an array over samples (shape (N,)),
so one call evaluates N arms at once. That is why the matrix algebra is written
out with `matvec` instead of numpy's `@` (which would contract batch axes); for n = 2 it
performs the same operations, in the same order, as the 2 x 2 forms it replaced.
`p` is any object with the attributes of `ArmParams` (the dataclass itself,
a view of a Drake numeric-parameter vector, or arrays of parameters).
"""

from __future__ import annotations

import numpy as np

from fjr_drake.model import rigid_body

__all__ = [
    "N_JOINTS", "N_STATE", "LinkTerms", "coriolis_matrix", "cos", "damping", "dot", "energy",
    "equilibrium_torque", "ew", "gravity", "inertia_terms", "inv2", "inverse",
    "inverse_dynamics", "is_chain", "link_acceleration", "link_terms", "mass_matrix", "mat2",
    "matmul", "matvec", "matvec_t", "momentum_terms", "motor_acceleration", "motor_inertia",
    "n_joints", "potential_energy", "sin", "smul", "solve", "split_state", "sqrt",
    "state_derivative", "state_size", "static_equilibrium", "stiffness", "stiffness_matrix",
    "vec", "vec2",
]  # fmt: skip

#: The paper's arm: 8 states, 2 joints (an arm's own: `state_size(p)`, `n_joints(p)`).
N_STATE = 8
N_JOINTS = 2


def is_chain(p) -> bool:
    """Whether `p` is an arm of n revolute joints (`ChainParams`, `ChainView`) rather than
    the paper's planar two-link arm (`ArmParams` and its views)."""
    return hasattr(p, "structure")


def n_joints(p) -> int:
    """n, the arm's number of joints."""
    return p.structure.n if is_chain(p) else N_JOINTS


def state_size(p) -> int:
    """Entries of the state [q, theta, dq, dtheta]: 4 n."""
    return 4 * n_joints(p)


def _vec(*entries):
    try:
        return np.array(entries)
    except ValueError:  # a batch mixed with scalars
        return np.array(np.broadcast_arrays(*entries))


def _mat(a, b, c, d):
    try:
        return np.array([[a, b], [c, d]])
    except ValueError:
        a, b, c, d = np.broadcast_arrays(a, b, c, d)
        return np.array([[a, b], [c, d]])


def vec(*entries):
    """The vector of `entries` of any scalar type, batch-safe (entries may be batches)."""
    return _vec(*entries)


def vec2(a, b):
    """The 2-vector [a, b] of any scalar type, batch-safe (entries may be batches)."""
    return _vec(a, b)


def matrix(rows):
    """The n x n matrix of nested `rows` of any scalar type, batch-safe."""
    if len(rows) == 2:
        return _mat(rows[0][0], rows[0][1], rows[1][0], rows[1][1])
    try:
        return np.array(rows)
    except ValueError:
        n = len(rows)
        flat = np.broadcast_arrays(*[x for row in rows for x in row])
        return np.array([[flat[n * r + c] for c in range(n)] for r in range(n)])


def mat2(a, b, c, d):
    """The 2x2 matrix [[a, b], [c, d]] of any scalar type, batch-safe."""
    return _mat(a, b, c, d)


def cos(x):
    """cos for every supported scalar (Jets carry their own rule)."""
    return x.cos() if hasattr(x, "cos") else np.cos(x)


def sin(x):
    return x.sin() if hasattr(x, "sin") else np.sin(x)


def sqrt(x):
    if hasattr(x, "sqrt"):
        return x.sqrt()
    if isinstance(x, np.ndarray) and x.dtype == object:
        # entries of mixed types (the tracer folds constant entries to plain floats)
        return np.array([sqrt(v) for v in x.ravel()], dtype=object).reshape(x.shape)
    return np.sqrt(x)


def _sum_products(pairs):
    """a0 b0 + a1 b1 + ..., left to right (for two terms: a0 b0 + a1 b1, as written)."""
    acc = None
    for a, b in pairs:
        acc = a * b if acc is None else acc + a * b
    return acc


def matvec(m, v):
    """m v for an n x n matrix and an n-vector of any scalar type or batch."""
    n = len(v)
    return _vec(*(_sum_products((m[i, j], v[j]) for j in range(n)) for i in range(n)))


def matvec_t(m, v):
    """m^T v for an n x n matrix and an n-vector of any scalar type or batch."""
    n = len(v)
    return _vec(*(_sum_products((m[j, i], v[j]) for j in range(n)) for i in range(n)))


def matmul(a, b):
    """a b for n x n matrices of any scalar type or batch."""
    n = a.shape[0]
    return matrix(
        [[_sum_products((a[i, k], b[k, j]) for k in range(n)) for j in range(n)] for i in range(n)]
    )


def dot(a, b):
    return _sum_products(zip(a, b, strict=True))


def smul(f, v):
    """f v for a scalar f (of any type) and a vector, batch-safe."""
    return _vec(*(f * x for x in v))


def ew(d, v):
    """diag(d) v: a per-joint constant times a vector, batch-safe."""
    return _vec(*(d[i] * v[i] for i in range(len(v))))


def inertia_terms(p):
    """Constants of M(q) = [[a1 + 2 a2 cos q2, a3 + a2 cos q2], [., a3]]."""
    a1 = p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2) + p.I1 + p.I2
    a2 = p.m2 * p.l1 * p.lc2
    a3 = p.m2 * p.lc2**2 + p.I2
    return a1, a2, a3


def mass_matrix(q, p):
    """Link inertia matrix M(q) (docs/paper.md for the paper's arm)."""
    if is_chain(p):
        return rigid_body.mass_matrix(q, p)
    a1, a2, a3 = inertia_terms(p)
    c2 = cos(q[1])
    m12 = a3 + a2 * c2
    return _mat(a1 + 2.0 * a2 * c2, m12, m12, a3)


def coriolis_matrix(q, dq, p):
    """C(q, dq), the Christoffel factorisation (dM/dt = C + C^T); for the paper's arm
    h [[-dq2, -(dq1 + dq2)], [dq1, 0]] with h = m2 l1 lc2 sin q2 (docs/paper.md). C dq is
    the bias torque."""
    if is_chain(p):
        return rigid_body.coriolis_matrix(q, dq, p)
    h = p.m2 * p.l1 * p.lc2 * sin(q[1])
    return _mat(-h * dq[1], -h * (dq[0] + dq[1]), h * dq[0], 0.0 * h)


def gravity(q, p):
    """G(q) = dU/dq (the paper's arm: q = 0 horizontal, counter-clockwise positive)."""
    if is_chain(p):
        return rigid_body.gravity(q, p)
    g12 = p.m2 * p.lc2 * p.g * cos(q[0] + q[1])
    return _vec((p.m1 * p.lc1 + p.m2 * p.l1) * p.g * cos(q[0]) + g12, g12)


def potential_energy(q, p):
    """Gravity potential U(q) (the paper's arm: zero with both links horizontal)."""
    if is_chain(p):
        return rigid_body.potential_energy(q, p)
    u1 = (p.m1 * p.lc1 + p.m2 * p.l1) * p.g * sin(q[0])
    return u1 + p.m2 * p.lc2 * p.g * sin(q[0] + q[1])


def stiffness_matrix(p):
    if is_chain(p):
        k = stiffness(p)
        return matrix(
            [[k[i] if i == j else 0.0 * k[i] for j in range(k.size)] for i in range(k.size)]
        )
    return _mat(p.k1, 0.0 * p.k1, 0.0 * p.k2, p.k2)


def _joint_values(p, name):
    from fjr_drake.model.chain import chain_view

    return _vec(*getattr(chain_view(p), name))


def stiffness(p):
    """diag(K) as an n-vector (K, J and B are diagonal)."""
    if is_chain(p):
        return _joint_values(p, "stiffness")
    return _vec(p.k1, p.k2)


def motor_inertia(p):
    if is_chain(p):
        return _joint_values(p, "motor_inertia")
    return _vec(p.J1, p.J2)


def damping(p):
    if is_chain(p):
        return _joint_values(p, "damping")
    return _vec(p.b1, p.b2)


def inv2(m):
    """Inverse of a 2x2 matrix, written out so that it works for any scalar type."""
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    return _mat(m[1, 1] / det, -m[0, 1] / det, -m[1, 0] / det, m[0, 0] / det)


def inverse(m):
    """Inverse of an n x n matrix of any scalar type (2 x 2: `inv2`; larger: Gauss-Jordan
    without pivoting, for the positive definite M and the matrices I + c X of the laws)."""
    n = m.shape[0]
    if n == 2:
        return inv2(m)
    a = [[m[i, j] for j in range(n)] + [1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    for k in range(n):
        pivot = 1.0 / a[k][k]
        a[k] = [x * pivot for x in a[k]]
        for i in range(n):
            if i != k:
                f = a[i][k]
                a[i] = [x - f * y for x, y in zip(a[i], a[k], strict=True)]
    return matrix([row[n:] for row in a])


def solve(m, v):
    """m^-1 v for a symmetric positive definite n x n matrix (2 x 2: through `inv2`;
    larger: by its Cholesky factors), any scalar type."""
    n = len(v)
    if n == 2:
        return matvec(inv2(m), v)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        s = m[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k]
        L[j][j] = sqrt(s)
        for i in range(j + 1, n):
            s = m[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s / L[j][j]
    y = [None] * n
    for i in range(n):
        s = v[i]
        for k in range(i):
            s = s - L[i][k] * y[k]
        y[i] = s / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        s = y[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * x[k]
        x[i] = s / L[i][i]
    return _vec(*x)


def inverse_dynamics(q, dq, v, a, p):
    """M(q) a + C(q, dq) v + G(q): the torque of (13) that gives the links the acceleration a
    (with v = dq), and with v != dq the Slotine-Li form of the laws' u_t."""
    if is_chain(p):
        return rigid_body.inverse_dynamics(q, dq, v, a, p)
    return matvec(mass_matrix(q, p), a) + matvec(coriolis_matrix(q, dq, p), v) + gravity(q, p)


def momentum_terms(q, dq, p):
    """(M(q) dq, C(q, dq)^T dq): the generalised momentum and the known part of its rate
    (dM/dt = C + C^T), which the improved law's momentum observers integrate."""
    if is_chain(p):
        return rigid_body.momentum_terms(q, dq, p)
    return matvec(mass_matrix(q, p), dq), matvec_t(coriolis_matrix(q, dq, p), dq)


class LinkTerms:
    """M, C, G of the links at (q, dq), for a law that needs several of them at one state.

    The paper's arm computes M, C and G at once (the closed forms are cheap, and the laws
    then perform the operations of the 2 x 2 code they replaced, in its order); an n-joint
    chain computes only what is asked for: `inverse_dynamics` is one Newton-Euler pass,
    `M` the composite pass, and C (n passes) is never formed by the laws."""

    def __init__(self, q, dq, p) -> None:
        self.q, self.dq, self.p = q, dq, p
        self._chain = is_chain(p)
        self._M = None
        if not self._chain:
            self._M = mass_matrix(q, p)
            self._C = coriolis_matrix(q, dq, p)
            self._G = gravity(q, p)

    @property
    def M(self):
        if self._M is None:
            self._M = rigid_body.mass_matrix(self.q, self.p)
        return self._M

    def mass_inverse(self):
        """M^-1."""
        return inverse(self.M)

    def inverse_dynamics(self, v, a):
        """M a + C(q, dq) v + G."""
        if self._chain:
            return rigid_body.inverse_dynamics(self.q, self.dq, v, a, self.p)
        return matvec(self._M, a) + matvec(self._C, v) + self._G


def link_terms(q, dq, p) -> LinkTerms:
    """`LinkTerms` of the links of `p` at (q, dq)."""
    return LinkTerms(q, dq, p)


def split_state(x):
    """(q, theta, dq, dtheta) from the 4n-vector state."""
    x = np.asarray(x)
    n = x.shape[0] // 4
    return x[0:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n : 4 * n]


def _add_entries(a, b):
    """a + b entry by entry (b may be a batch beside jets)."""
    return _vec(*(a[i] + b[i] for i in range(len(a))))


def link_acceleration(q, dq, theta, p, tau_ext=None):
    """ddq from (13): M^-1 (K (theta - q) + tau_ext - C dq - G)."""
    if is_chain(p):
        rhs = ew(stiffness(p), theta - q) - rigid_body.inverse_dynamics(q, dq, dq, None, p)
        if tau_ext is not None:
            rhs = _add_entries(rhs, tau_ext)
        return solve(rigid_body.mass_matrix(q, p), rhs)
    rhs = ew(stiffness(p), theta - q) - matvec(coriolis_matrix(q, dq, p), dq) - gravity(q, p)
    if tau_ext is not None:  # entry by entry: tau_ext may be a batch beside jets
        rhs = _add_entries(rhs, tau_ext)
    return matvec(inv2(mass_matrix(q, p)), rhs)


def motor_acceleration(q, theta, dtheta, tau, p, tau_motor=None):
    """ddtheta from (14): J^-1 (tau + tau_m - B dtheta - K (theta - q)).

    `tau_motor` is the external torque on the motor side, tau_m (None: zero)."""
    if tau_motor is not None:
        tau = _add_entries(tau, tau_motor)
    k, J, b = stiffness(p), motor_inertia(p), damping(p)
    return _vec(
        *((tau[i] - b[i] * dtheta[i] - k[i] * (theta[i] - q[i])) / J[i] for i in range(len(q)))
    )


def state_derivative(x, tau, p, tau_ext=None, tau_motor=None):
    """dx/dt of the flexible-joint arm, equations (13)-(14).

    `tau_ext` is the link-side external torque of (13), `tau_motor` the motor-side one
    of (14) (each None: zero)."""
    q, theta, dq, dtheta = split_state(x)
    ddq = link_acceleration(q, dq, theta, p, tau_ext)
    ddtheta = motor_acceleration(q, theta, dtheta, tau, p, tau_motor)
    return np.concatenate([dq, dtheta, ddq, ddtheta])


def energy(x, p):
    """Total energy: link kinetic + motor kinetic + spring + gravity potential."""
    q, theta, dq, dtheta = split_state(x)
    link_kinetic = 0.5 * dot(dq, matvec(mass_matrix(q, p), dq))
    motor_kinetic = 0.5 * dot(motor_inertia(p), dtheta * dtheta)
    deflection = theta - q
    spring = 0.5 * dot(stiffness(p), deflection * deflection)
    return link_kinetic + motor_kinetic + spring + potential_energy(q, p)


def static_equilibrium(q, p):
    """State at rest at link pose q, motors at theta = q + K^-1 G(q) (docs/paper.md)."""
    q = np.asarray(q, dtype=float)
    n = n_joints(p)
    if q.shape != (n,):
        raise ValueError(f"q must have shape ({n},), got {q.shape}")
    gq = np.asarray(gravity(q, p), float)
    theta = q + gq / np.asarray(stiffness(p), float)
    return np.concatenate([q, theta, np.zeros(n), np.zeros(n)])


def equilibrium_torque(q, p):
    """Motor torque that holds the static equilibrium: tau = K (theta - q) = G(q)."""
    return np.asarray(gravity(np.asarray(q, dtype=float), p), dtype=float)
