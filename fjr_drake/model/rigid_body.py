"""The rigid-body terms of a serial chain, by recursive Newton-Euler passes over any scalar.

For the links of an arm with n revolute joints (`model.chain.ChainParams`):

    inverse_dynamics(q, dq, v, a) = M(q) a + C(q, dq) v + G(q)
    mass_matrix(q) = M(q),  gravity(q) = G(q),  coriolis_matrix(q, dq) = C(q, dq)
    momentum_terms(q, dq) = (M(q) dq, C(q, dq)^T dq)

with the Christoffel C (C_ij = sum_k Gamma_ijk dq_k, Gamma_ijk = (dM_ij/dq_k + dM_ik/dq_j
- dM_jk/dq_i) / 2), the C of the paper's two-link closed forms: dM/dt = C + C^T, and
C(q, dq) v = C(q, v) dq. The backstepping laws need M a + C v + G with v != dq (their
u_t = K^-1 (M ddx1r + C dx1r + G) + q), and their observers C^T dq.

The passes are written once, over scalars, in the 3-vector form of spatial algebra
(Featherstone, *Rigid Body Dynamics Algorithms*, 2008): a motion vector is (omega, v)
(angular velocity, velocity of the frame's origin), a force (n, f) (moment about the
origin, force). Every entry is a scalar of any type the package uses: float,
AutoDiffXd, symbolic Expression, the `Jet` (time derivatives), the tracer's `Sym`
(compiled C) and numpy arrays over a batch. Products with structural zeros (a joint
axis along z, a frame without offset) are skipped, so the traced C keeps only the
arithmetic the chain needs.

The inverse dynamics with v != dq (the Slotine-Li form) is the standard pass with the
body force

    f_i = I_i a_i + (v_i x* I_i w_i + w_i x* I_i v_i + I_i (v_i x w_i)) / 2,
    a_i = X_i a_{i-1} + S_i a_(i) + w_i x S_i dq_i,   w_i = X_i w_{i-1} + S_i v_(i),

which reduces to Newton-Euler's f = I a + v x* I v for v = dq. Why it is the Christoffel
C: with the link Jacobians J_i (link frame), M = sum J_i^T I_i J_i, and
C v = sum J_i^T (I_i dJ_i/dt v + B(V_i) J_i v), B(V) = (V x* I + I V x + (I V) xbar*) / 2,
which is skew-symmetric, so dM/dt = C + C^T; and since dJ(dq)/dt v - dJ(v)/dt dq = -V x W,
C(q, dq) v - C(q, v) dq = sum J^T (B(V) W - B(W) V - I (V x W)) = 0, the symmetry that
makes it the Christoffel factorisation (both are checked numerically in
tests/model/test_rigid_body.py, against MultibodyPlant and finite differences of M).
C^T dq is the gradient of the kinetic energy, dT/dq_i = (v_i x S_i) . P_i, with P_i the
momentum of the links from i to the tip, one backward pass.
"""

from __future__ import annotations

import numbers

import numpy as np

from fjr_drake.model.chain import chain_view

__all__ = [
    "coriolis_matrix",
    "gravity",
    "inverse_dynamics",
    "mass_matrix",
    "momentum_terms",
    "potential_energy",
]

#: Constants of the joint rotations below this magnitude are structural zeros (cos(pi/2)
#: in floating point is 6e-17): their products are not computed.
_ZERO = 1e-14


def _is_zero(x) -> bool:
    # the two common types first: the ABC check of numbers.Real costs ~1 us, and the
    # passes make ~3,700 of these tests per call (measured: 33 s of a 7-joint design)
    kind = type(x)
    if kind is float:
        return x == 0.0
    if kind is np.ndarray:
        return False  # a batch is never a structural zero (as numbers.Real says)
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and x == 0.0


def _mul(a, b):
    if _is_zero(a) or _is_zero(b):
        return 0.0
    return a * b


def _add(a, b):
    if _is_zero(a):
        return b
    if _is_zero(b):
        return a
    return a + b


def _sub(a, b):
    if _is_zero(b):
        return a
    if _is_zero(a):
        return -b
    return a - b


def _sum(*terms):
    out = 0.0
    for t in terms:
        out = _add(out, t)
    return out


def _const(k: float) -> float:
    k = float(k)
    return 0.0 if abs(k) < _ZERO else k


def _scaled(k: float, x):
    """k x for a constant k (exact 1 and -1 cost nothing)."""
    if k == 0.0:
        return 0.0
    if k == 1.0:
        return x
    if k == -1.0:
        return -x
    return _mul(k, x)


# -- 3-vectors (tuples of scalars) ------------------------------------------------------


def _v_add(a, b):
    return (_add(a[0], b[0]), _add(a[1], b[1]), _add(a[2], b[2]))


def _v_sub(a, b):
    return (_sub(a[0], b[0]), _sub(a[1], b[1]), _sub(a[2], b[2]))


def _v_scale(k, a):
    return (_mul(k, a[0]), _mul(k, a[1]), _mul(k, a[2]))


def _cross(a, b):
    return (
        _sub(_mul(a[1], b[2]), _mul(a[2], b[1])),
        _sub(_mul(a[2], b[0]), _mul(a[0], b[2])),
        _sub(_mul(a[0], b[1]), _mul(a[1], b[0])),
    )


def _dot(a, b):
    return _sum(_mul(a[0], b[0]), _mul(a[1], b[1]), _mul(a[2], b[2]))


def _mat_vec(m, v):
    return tuple(
        _sum(_mul(m[r][0], v[0]), _mul(m[r][1], v[1]), _mul(m[r][2], v[2])) for r in range(3)
    )


def _mat_t_vec(m, v):
    return tuple(
        _sum(_mul(m[0][c], v[0]), _mul(m[1][c], v[1]), _mul(m[2][c], v[2])) for c in range(3)
    )


def _const_vec(v):
    return tuple(_const(x) for x in v)


def _zero3():
    return (0.0, 0.0, 0.0)


# -- the chain's kinematics ------------------------------------------------------------


def _rotations(structure, q):
    """R_i (3 x 3 nested tuples): body i's axes in body i-1's frame at angle q_i."""
    out = []
    for i in range(structure.n):
        K0, Ks, Kc = structure.rotation_terms(i)
        c = s = None
        rows = []
        for r in range(3):
            row = []
            for col in range(3):
                k0, ks, kc = _const(K0[r, col]), _const(Ks[r, col]), _const(Kc[r, col])
                if ks != 0.0 and s is None:
                    s = _sin(q[i])
                if kc != 0.0 and c is None:
                    c = _cos(q[i])
                entry = _add(k0, _add(_scaled(ks, s) if ks else 0.0, _scaled(kc, c) if kc else 0.0))
                row.append(entry)
            rows.append(tuple(row))
        out.append(tuple(rows))
    return out


def _cos(x):
    return x.cos() if hasattr(x, "cos") else np.cos(x)


def _sin(x):
    return x.sin() if hasattr(x, "sin") else np.sin(x)


def _joint(structure, i):
    joint = structure.joints[i]
    return _const_vec(joint.origin), _const_vec(joint.axis)


def _to_child(R, o, m):
    """A motion vector (omega, v) of body i-1's frame, in body i's frame (X_i m)."""
    w, v = m
    return (_mat_t_vec(R, w), _mat_t_vec(R, _v_sub(v, _cross(o, w))))


def _to_parent(R, o, f):
    """A force (n, f) in body i's frame, in body i-1's frame (X_i^T f)."""
    n, fl = f
    fl_p = _mat_vec(R, fl)
    return (_v_add(_mat_vec(R, n), _cross(o, fl_p)), fl_p)


def _joint_motion(axis, rate):
    """S_i rate: the motion of a revolute joint about `axis` through the frame's origin."""
    return (_v_scale(rate, axis), _zero3())


def _m_add(a, b):
    return (_v_add(a[0], b[0]), _v_add(a[1], b[1]))


def _cross_motion(a, b):
    """a x b for motion vectors."""
    return (_cross(a[0], b[0]), _v_add(_cross(a[0], b[1]), _cross(a[1], b[0])))


def _cross_force(a, f):
    """a x* f: a motion vector acting on a force."""
    return (_v_add(_cross(a[0], f[0]), _cross(a[1], f[1])), _cross(a[0], f[1]))


def _inertia_times(body, m):
    """The spatial inertia (mass, first moment h, rotational inertia about the origin I_o)
    times a motion vector: (I_o omega + h x v, mass v - h x omega)."""
    mass, h, inertia = body
    w, v = m
    return (_v_add(_mat_vec(inertia, w), _cross(h, v)), _v_sub(_v_scale(mass, v), _cross(h, w)))


def _f_add(a, b):
    return (_v_add(a[0], b[0]), _v_add(a[1], b[1]))


def _f_half(f):
    return (_v_scale(0.5, f[0]), _v_scale(0.5, f[1]))


def _vector(entries):
    """An n-vector of any scalar type, batch-safe (entries may be arrays over samples)."""
    try:
        return np.array(entries)
    except ValueError:  # a batch mixed with scalars
        return np.array(np.broadcast_arrays(*entries))


# -- the passes ------------------------------------------------------------------------


def inverse_dynamics(q, dq, v, a, p, gravity: bool = True):
    """M(q) a + C(q, dq) v + G(q) (G only with `gravity`); dq, v, a may be None (zero).
    `v is dq` takes the plain Newton-Euler force f = I a + V x* I V."""
    view = chain_view(p)
    st = view.structure
    n = st.n
    rotations = _rotations(st, q)
    zero = (_zero3(), _zero3())
    vel = ref = zero
    acc = (_zero3(), _const_vec(-st.gravity)) if gravity else zero
    same = v is dq
    forces = []
    for i in range(n):
        R, (o, axis) = rotations[i], _joint(st, i)
        body = view.body(i)
        if dq is not None:
            vel = _m_add(_to_child(R, o, vel), _joint_motion(axis, dq[i]))
        if v is not None and not same:
            ref = _m_add(_to_child(R, o, ref), _joint_motion(axis, v[i]))
        w = vel if same else ref
        acc = _to_child(R, o, acc)
        if a is not None:
            acc = _m_add(acc, _joint_motion(axis, a[i]))
        if dq is not None and (same or v is not None):
            acc = _m_add(acc, _cross_motion(w, _joint_motion(axis, dq[i])))
        f = _inertia_times(body, acc)
        if dq is not None and v is not None:
            if same:
                f = _f_add(f, _cross_force(vel, _inertia_times(body, vel)))
            else:
                extra = _f_add(
                    _f_add(
                        _cross_force(vel, _inertia_times(body, w)),
                        _cross_force(w, _inertia_times(body, vel)),
                    ),
                    _inertia_times(body, _cross_motion(vel, w)),
                )
                f = _f_add(f, _f_half(extra))
        forces.append(f)
    tau = [None] * n
    total = None
    for i in reversed(range(n)):
        total = forces[i] if total is None else _f_add(forces[i], total)
        o, axis = _joint(st, i)
        tau[i] = _dot(axis, total[0])
        if i > 0:
            total = _to_parent(rotations[i], o, total)
    return _vector(tau)


def gravity(q, p):
    """G(q): the joint torques that hold the links still against gravity."""
    return inverse_dynamics(q, None, None, None, p, gravity=True)


def mass_matrix(q, p):
    """M(q), column by column from unit accelerations at rest (lower triangle, mirrored)."""
    view = chain_view(p)
    st = view.structure
    n = st.n
    rotations = _rotations(st, q)
    M = [[None] * n for _ in range(n)]
    for j in range(n):
        forces = {}
        acc = None
        for i in range(j, n):
            R, (o, axis) = rotations[i], _joint(st, i)
            acc = _joint_motion(axis, 1.0) if i == j else _to_child(R, o, acc)
            forces[i] = _inertia_times(view.body(i), acc)
        total = None
        for i in reversed(range(j, n)):
            total = forces[i] if total is None else _f_add(forces[i], total)
            o, axis = _joint(st, i)
            M[i][j] = M[j][i] = _dot(axis, total[0])
            if i > j:
                total = _to_parent(rotations[i], o, total)
    return _matrix(M)


def _matrix(rows):
    try:
        return np.array(rows)
    except ValueError:
        flat = np.broadcast_arrays(*[x for row in rows for x in row])
        n = len(rows)
        return np.array([[flat[n * r + c] for c in range(n)] for r in range(n)])


def coriolis_matrix(q, dq, p):
    """C(q, dq) (the Christoffel factorisation): column j is C(q, dq) e_j."""
    n = chain_view(p).n
    columns = []
    for j in range(n):
        e = [0.0] * n
        e[j] = 1.0
        columns.append(inverse_dynamics(q, dq, e, None, p, gravity=False))
    return _matrix([[columns[c][r] for c in range(n)] for r in range(n)])


def momentum_terms(q, dq, p):
    """(M(q) dq, C(q, dq)^T dq): the generalised momentum and the gradient of the kinetic
    energy dT/dq (C^T dq = dM/dt dq - C dq = dT/dq for the Christoffel C), one pass."""
    view = chain_view(p)
    st = view.structure
    n = st.n
    rotations = _rotations(st, q)
    vel = (_zero3(), _zero3())
    velocities, momenta = [], []
    for i in range(n):
        R, (o, axis) = rotations[i], _joint(st, i)
        vel = _m_add(_to_child(R, o, vel), _joint_motion(axis, dq[i]))
        velocities.append(vel)
        momenta.append(_inertia_times(view.body(i), vel))
    p_dq, grad = [None] * n, [None] * n
    total = None
    for i in reversed(range(n)):
        total = momenta[i] if total is None else _f_add(momenta[i], total)
        o, axis = _joint(st, i)
        p_dq[i] = _dot(axis, total[0])
        w, v = velocities[i]
        grad[i] = _add(_dot(_cross(w, axis), total[0]), _dot(_cross(v, axis), total[1]))
        if i > 0:
            total = _to_parent(rotations[i], o, total)
    return _vector(p_dq), _vector(grad)


def potential_energy(q, p):
    """U(q) = -g . sum_i m_i c_i (the links' centres of mass in the base frame), zero with
    every centre of mass at the base's origin."""
    view = chain_view(p)
    st = view.structure
    rotations = _rotations(st, q)
    R_base = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    origin = _zero3()
    moment = _zero3()
    for i in range(st.n):
        o, _ = _joint(st, i)
        origin = _v_add(origin, _mat_vec(R_base, o))
        R = rotations[i]
        R_base = tuple(
            tuple(_sum(*(_mul(R_base[r][k], R[k][c]) for k in range(3))) for c in range(3))
            for r in range(3)
        )
        mass, h, _ = view.body(i)
        moment = _v_add(moment, _v_add(_v_scale(mass, origin), _mat_vec(R_base, h)))
    return -_dot(_const_vec(st.gravity), moment)
