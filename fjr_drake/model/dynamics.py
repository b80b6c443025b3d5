"""Equations (13)-(14) of the paper as pure functions.

    M(q) ddq + C(q, dq) dq + G(q) = K (theta - q) + tau_ext      (13)
    J ddtheta + B dtheta + K (theta - q) = tau + tau_m            (14)

tau_ext is the external torque on the link side, tau_m the one on the motor side
(both optional, zero when not given; the paper has the link side only).

State order (docs/paper.md): x = [q1, q2, theta1, theta2, dq1, dq2, dtheta1, dtheta2].

Every function works for float, AutoDiffXd and symbolic Expression scalars
(numpy object arrays), so the Drake wrapper gets scalar conversion for free,
for `fjr_drake.model.jet.Jet` (time derivatives), and for batches: a vector is
indexed v[0], v[1] and each entry may be an array over samples (shape (N,)),
so one call evaluates N arms at once. That is why 2x2 algebra is written
out with `matvec` instead of numpy's `@` (which would contract batch axes).
`p` is any object with the attributes of `ArmParams` (the dataclass itself,
a view of a Drake numeric-parameter vector, or arrays of parameters).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "N_JOINTS", "N_STATE", "coriolis_matrix", "cos", "damping", "dot", "energy",
    "equilibrium_torque", "ew", "gravity", "inertia_terms", "inv2", "link_acceleration",
    "mass_matrix", "mat2", "matmul", "matvec", "matvec_t", "motor_acceleration", "motor_inertia",
    "potential_energy", "sin", "smul", "split_state", "sqrt", "state_derivative",
    "static_equilibrium", "stiffness", "stiffness_matrix", "vec2",
]  # fmt: skip

N_STATE = 8
N_JOINTS = 2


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


def vec2(a, b):
    """The 2-vector [a, b] of any scalar type, batch-safe (entries may be batches)."""
    return _vec(a, b)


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


def matvec(m, v):
    """m v for a 2x2 matrix and a 2-vector of any scalar type or batch."""
    return _vec(m[0, 0] * v[0] + m[0, 1] * v[1], m[1, 0] * v[0] + m[1, 1] * v[1])


def matvec_t(m, v):
    """m^T v for a 2x2 matrix and a 2-vector of any scalar type or batch."""
    return _vec(m[0, 0] * v[0] + m[1, 0] * v[1], m[0, 1] * v[0] + m[1, 1] * v[1])


def matmul(a, b):
    """a b for 2x2 matrices of any scalar type or batch."""
    return _mat(
        a[0, 0] * b[0, 0] + a[0, 1] * b[1, 0],
        a[0, 0] * b[0, 1] + a[0, 1] * b[1, 1],
        a[1, 0] * b[0, 0] + a[1, 1] * b[1, 0],
        a[1, 0] * b[0, 1] + a[1, 1] * b[1, 1],
    )


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1]


def smul(f, v):
    """f v for a scalar f (of any type) and a 2-vector, batch-safe."""
    return _vec(f * v[0], f * v[1])


def ew(d, v):
    """diag(d) v: a per-joint constant times a 2-vector, batch-safe."""
    return _vec(d[0] * v[0], d[1] * v[1])


def inertia_terms(p):
    """Constants of M(q) = [[a1 + 2 a2 cos q2, a3 + a2 cos q2], [., a3]]."""
    a1 = p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2) + p.I1 + p.I2
    a2 = p.m2 * p.l1 * p.lc2
    a3 = p.m2 * p.lc2**2 + p.I2
    return a1, a2, a3


def mass_matrix(q, p):
    """Link inertia matrix M(q) (docs/paper.md)."""
    a1, a2, a3 = inertia_terms(p)
    c2 = cos(q[1])
    m12 = a3 + a2 * c2
    return _mat(a1 + 2.0 * a2 * c2, m12, m12, a3)


def coriolis_matrix(q, dq, p):
    """C(q, dq) with h = m2 l1 lc2 sin q2 (docs/paper.md); C dq is the bias torque."""
    h = p.m2 * p.l1 * p.lc2 * sin(q[1])
    return _mat(-h * dq[1], -h * (dq[0] + dq[1]), h * dq[0], 0.0 * h)


def gravity(q, p):
    """G(q) = dU/dq, q = 0 horizontal, counter-clockwise positive."""
    g12 = p.m2 * p.lc2 * p.g * cos(q[0] + q[1])
    return _vec((p.m1 * p.lc1 + p.m2 * p.l1) * p.g * cos(q[0]) + g12, g12)


def potential_energy(q, p):
    """Gravity potential U(q), zero with both links horizontal."""
    u1 = (p.m1 * p.lc1 + p.m2 * p.l1) * p.g * sin(q[0])
    return u1 + p.m2 * p.lc2 * p.g * sin(q[0] + q[1])


def stiffness_matrix(p):
    return _mat(p.k1, 0.0 * p.k1, 0.0 * p.k2, p.k2)


def stiffness(p):
    """diag(K) as a 2-vector (K, J and B are diagonal)."""
    return _vec(p.k1, p.k2)


def motor_inertia(p):
    return _vec(p.J1, p.J2)


def damping(p):
    return _vec(p.b1, p.b2)


def inv2(m):
    """Inverse of a 2x2 matrix, written out so that it works for any scalar type."""
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    return _mat(m[1, 1] / det, -m[0, 1] / det, -m[1, 0] / det, m[0, 0] / det)


def split_state(x):
    """(q, theta, dq, dtheta) from the 8-vector state."""
    x = np.asarray(x)
    return x[0:2], x[2:4], x[4:6], x[6:8]


def link_acceleration(q, dq, theta, p, tau_ext=None):
    """ddq from (13): M^-1 (K (theta - q) + tau_ext - C dq - G)."""
    rhs = ew(stiffness(p), theta - q) - matvec(coriolis_matrix(q, dq, p), dq) - gravity(q, p)
    if tau_ext is not None:  # entry by entry: tau_ext may be a batch beside jets
        rhs = _vec(rhs[0] + tau_ext[0], rhs[1] + tau_ext[1])
    return matvec(inv2(mass_matrix(q, p)), rhs)


def motor_acceleration(q, theta, dtheta, tau, p, tau_motor=None):
    """ddtheta from (14): J^-1 (tau + tau_m - B dtheta - K (theta - q)).

    `tau_motor` is the external torque on the motor side, tau_m (None: zero)."""
    if tau_motor is not None:
        tau = _vec(tau[0] + tau_motor[0], tau[1] + tau_motor[1])
    return _vec(
        (tau[0] - p.b1 * dtheta[0] - p.k1 * (theta[0] - q[0])) / p.J1,
        (tau[1] - p.b2 * dtheta[1] - p.k2 * (theta[1] - q[1])) / p.J2,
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
    motor_kinetic = 0.5 * (p.J1 * dtheta[0] ** 2 + p.J2 * dtheta[1] ** 2)
    deflection = theta - q
    spring = 0.5 * (p.k1 * deflection[0] ** 2 + p.k2 * deflection[1] ** 2)
    return link_kinetic + motor_kinetic + spring + potential_energy(q, p)


def static_equilibrium(q, p):
    """State at rest at link pose q, motors at theta = q + K^-1 G(q) (docs/paper.md)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (N_JOINTS,):
        raise ValueError(f"q must have shape (2,), got {q.shape}")
    gq = gravity(q, p)
    theta = q + gq / stiffness(p)
    return np.concatenate([q, theta, np.zeros(N_JOINTS), np.zeros(N_JOINTS)])


def equilibrium_torque(q, p):
    """Motor torque that holds the static equilibrium: tau = K (theta - q) = G(q)."""
    return np.asarray(gravity(np.asarray(q, dtype=float), p), dtype=float)
