"""The parameters of an arm with n flexible revolute joints in series (a fixed base).

The paper's method is stated for n joints: (13)-(14) hold with q, theta n-vectors,
M(q) n x n and K, J, B diagonal. `ChainParams` is that arm: its kinematic skeleton
(`ChainStructure`: for each joint, where its frame sits on the previous body and the
axis it turns about), each link's mass, centre of mass and rotational inertia, and per
joint the stiffness k, the motor inertia J (reflected through the gearbox) and the
motor-side damping b. The rigid-body terms M, C, G come from `model.rigid_body`, a
recursive Newton-Euler pass written once over the package's scalar types; the paper's
planar two-link arm keeps its closed forms (`model.params.ArmParams`,
`model.dynamics`), the same interface.

Frames. Body 0 is the fixed base, body i (1..n) the link after joint i. Joint i's frame
J_i is fixed on body i-1 at `origin` with the orientation `rotation` (both in body i-1's
frame, at q = 0); body i's frame is J_i turned by q_i about `axis` (a unit vector, the
same in J_i and in body i). A link's inertial parameters are expressed in its own frame.
Gravity is a vector in the base frame.

What a sweep varies, and what the compiled plant takes as inputs, is the parameter
vector (`to_vector`, `PARAMS_PER_BODY` + 3 per joint): for each link its mass m, first
moment h = m c (kg m) and rotational inertia about the link frame's origin I_o (kg m^2;
xx, yy, zz, xy, xz, yz), in which M, C and G are linear; then k, J and b of every
joint. The skeleton is fixed (it is built into the traced code).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fjr_drake.model.params import check_factors

__all__ = [
    "PARAMS_PER_BODY",
    "ChainJoint",
    "ChainParams",
    "ChainStructure",
    "ChainView",
    "chain_view",
    "vector_size",
]

#: Entries of one link in the parameter vector: m, h = m c (3), I_o (6).
PARAMS_PER_BODY = 10
_PER_JOINT = 3  # k, J, b


def _finite_array(name: str, value, shape) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ChainJoint:
    """One revolute joint: its frame on the previous body (at q = 0) and its axis."""

    name: str
    rotation: np.ndarray  # 3 x 3, joint frame's axes in the parent body's frame
    origin: np.ndarray  # m, joint frame's origin in the parent body's frame
    axis: np.ndarray  # unit vector, in the joint frame (= the child body's frame)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        rotation = _finite_array(f"joint {self.name!r} rotation", self.rotation, (3, 3))
        if np.max(np.abs(rotation.T @ rotation - np.eye(3))) > 1e-9 or np.linalg.det(rotation) < 0:
            raise ValueError(f"joint {self.name!r}: rotation is not a rotation matrix")
        set_(self, "rotation", rotation)
        set_(self, "origin", _finite_array(f"joint {self.name!r} origin", self.origin, (3,)))
        axis = _finite_array(f"joint {self.name!r} axis", self.axis, (3,))
        norm = float(np.linalg.norm(axis))
        if not abs(norm - 1.0) < 1e-9:
            raise ValueError(f"joint {self.name!r}: axis must be a unit vector, got {axis}")
        set_(self, "axis", axis)

    def key(self) -> tuple:
        return (self.name, self.rotation.tolist(), self.origin.tolist(), self.axis.tolist())

    def rotation_terms(self):
        """(K0, Ks, Kc): the child body's axes in the parent's frame at angle q are
        R(q) = K0 + sin q Ks + cos q Kc (Rodrigues' formula, R = rotation Rot(axis, q))."""
        a = self.axis
        A = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        A2 = A @ A
        R0 = self.rotation
        return R0 @ (np.eye(3) + A2), R0 @ A, -(R0 @ A2)


@dataclass(frozen=True, eq=False)
class ChainStructure:
    """The kinematic skeleton of a serial chain: its joints, base to tip, and gravity."""

    joints: tuple[ChainJoint, ...]
    gravity: np.ndarray  # m/s^2, in the base frame

    def __post_init__(self) -> None:
        joints = tuple(self.joints)
        if not joints:
            raise ValueError("a chain needs at least one joint")
        names = [j.name for j in joints]
        if len(set(names)) != len(names):
            raise ValueError(f"joint names must be distinct, got {names}")
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "gravity", _finite_array("gravity", self.gravity, (3,)))
        object.__setattr__(self, "_terms", tuple(j.rotation_terms() for j in joints))

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def rotation_terms(self, i: int):
        """`ChainJoint.rotation_terms` of joint i (0-based), precomputed."""
        return self._terms[i]

    def key(self) -> tuple:
        return (tuple(j.key() for j in self.joints), self.gravity.tolist())

    def __eq__(self, other) -> bool:
        return isinstance(other, ChainStructure) and self.key() == other.key()

    def __hash__(self) -> int:
        return hash(repr(self.key()))


def _inertia_about_origin(mass: float, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    """I_o = I_c + m (|c|^2 E - c c^T): the parallel-axis theorem."""
    return inertia_com + mass * (float(com @ com) * np.eye(3) - np.outer(com, com))


def _sym6(m: np.ndarray) -> list[float]:
    """xx, yy, zz, xy, xz, yz of a symmetric 3 x 3 matrix."""
    return [m[0, 0], m[1, 1], m[2, 2], m[0, 1], m[0, 2], m[1, 2]]


@dataclass(frozen=True, eq=False)
class ChainParams:
    """An arm with n flexible revolute joints (module docstring).

    Per link i (its own frame): `mass[i]` kg (>= 0: a link may be a massless frame
    between two joints, as long as M stays positive definite), `com[i]` m, `inertia[i]`
    kg m^2 (3 x 3, about the centre of mass). Per joint: `stiffness` N m/rad, `motor_inertia` kg m^2
    (reflected through the gearbox), `damping` N m s/rad (motor side, B dtheta of (14)).
    """

    structure: ChainStructure
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    stiffness: np.ndarray
    motor_inertia: np.ndarray
    damping: np.ndarray

    def __post_init__(self) -> None:
        n = self.structure.n
        set_ = object.__setattr__
        set_(self, "mass", _finite_array("mass", self.mass, (n,)))
        set_(self, "com", _finite_array("com", self.com, (n, 3)))
        inertia = _finite_array("inertia", self.inertia, (n, 3, 3))
        set_(self, "inertia", inertia)
        for name in ("stiffness", "motor_inertia", "damping"):
            set_(self, name, _finite_array(name, getattr(self, name), (n,)))
        names = self.structure.joint_names
        for i in range(n):
            if not self.mass[i] >= 0.0:
                raise ValueError(f"link {i + 1} (joint {names[i]!r}): mass must be >= 0")
            eig = np.linalg.eigvalsh(0.5 * (inertia[i] + inertia[i].T))
            if np.max(np.abs(inertia[i] - inertia[i].T)) > 1e-12 * max(1.0, eig[-1]) or eig[0] < 0:
                raise ValueError(
                    f"link {i + 1} (joint {names[i]!r}): inertia must be symmetric positive "
                    f"semi-definite, eigenvalues {eig.tolist()}"
                )
            if not self.stiffness[i] > 0.0:
                raise ValueError(f"joint {names[i]!r}: stiffness must be > 0 N m/rad")
            if not self.motor_inertia[i] > 0.0:
                raise ValueError(f"joint {names[i]!r}: motor inertia must be > 0 kg m^2")
            if not self.damping[i] >= 0.0:
                raise ValueError(f"joint {names[i]!r}: damping must be >= 0 N m s/rad")

    @property
    def n(self) -> int:
        return self.structure.n

    @property
    def n_joints(self) -> int:
        return self.structure.n

    def perturbed(
        self,
        mass: float = 1.0,
        stiffness: float = 1.0,
        motor_inertia: float = 1.0,
        damping: float = 1.0,
    ) -> ChainParams:
        """A copy with scaled parameters: `mass` scales every link's mass and inertia (the
        centres of mass stay), `stiffness` every k, `motor_inertia` every J, `damping`
        every b (the paper's "mass varies by 20 %", ...)."""
        check_factors(mass=mass, stiffness=stiffness, motor_inertia=motor_inertia, damping=damping)
        return dataclasses.replace(
            self,
            mass=self.mass * mass,
            inertia=self.inertia * mass,
            stiffness=self.stiffness * stiffness,
            motor_inertia=self.motor_inertia * motor_inertia,
            damping=self.damping * damping,
        )

    def to_dict(self) -> dict:
        """The per-link and per-joint values as plain lists (for reports and logs)."""
        return {
            "mass": self.mass.tolist(),
            "stiffness": self.stiffness.tolist(),
            "motor_inertia": self.motor_inertia.tolist(),
            "damping": self.damping.tolist(),
        }

    def to_vector(self) -> list[float]:
        """The parameter vector (module docstring): per link m, h (3), I_o (6); then k, J, b."""
        out: list[float] = []
        for i in range(self.n):
            m, c = float(self.mass[i]), self.com[i]
            out += [m, *(m * c).tolist(), *_sym6(_inertia_about_origin(m, c, self.inertia[i]))]
        return out + self.stiffness.tolist() + self.motor_inertia.tolist() + self.damping.tolist()

    @classmethod
    def from_vector(cls, structure: ChainStructure, values: Sequence[float]) -> ChainParams:
        """Inverse of `to_vector`."""
        values = np.asarray(values, float)
        n = structure.n
        if values.shape != (vector_size(n),):
            raise ValueError(f"expected {vector_size(n)} values for {n} joints, got {values.size}")
        mass, com, inertia = [], [], []
        for i in range(n):
            row = values[PARAMS_PER_BODY * i : PARAMS_PER_BODY * (i + 1)]
            m, h, s = row[0], row[1:4], row[4:10]
            c = h / m if m > 0.0 else np.zeros(3)
            i_o = np.array([[s[0], s[3], s[4]], [s[3], s[1], s[5]], [s[4], s[5], s[2]]])
            mass.append(m)
            com.append(c)
            inertia.append(i_o - m * (float(c @ c) * np.eye(3) - np.outer(c, c)))
        start = PARAMS_PER_BODY * n
        k, J, b = (values[start + j * n : start + (j + 1) * n] for j in range(_PER_JOINT))
        return cls(structure, np.array(mass), np.array(com), np.array(inertia), k, J, b)

    @functools.cached_property
    def _view(self) -> ChainView:
        return ChainView(self.structure, self.to_vector())

    def view(self) -> ChainView:
        """This arm as the view the rigid-body pass reads (the same as a traced vector's)."""
        return self._view

    def key(self) -> tuple:
        """A value that identifies the arm (for caches and equality)."""
        return (self.structure.key(), [round(v, 15) for v in self.to_vector()])

    def __eq__(self, other) -> bool:
        return isinstance(other, ChainParams) and self.key() == other.key()

    def __hash__(self) -> int:
        return hash(repr(self.key()))

    def __repr__(self) -> str:
        return (
            f"ChainParams(n={self.n}, joints={list(self.structure.joint_names)}, "
            f"mass={self.mass.tolist()}, stiffness={self.stiffness.tolist()}, "
            f"motor_inertia={self.motor_inertia.tolist()}, damping={self.damping.tolist()})"
        )


def vector_size(n: int) -> int:
    """Entries of the parameter vector of an n-joint chain."""
    return (PARAMS_PER_BODY + _PER_JOINT) * n


class ChainView:
    """A chain's parameter vector read by the rigid-body pass: the entries may be floats,
    the tracer's symbols, AutoDiffXd or batches (arrays over samples)."""

    __slots__ = ("structure", "values")

    def __init__(self, structure: ChainStructure, values) -> None:
        n = structure.n
        if len(values) != vector_size(n):
            raise ValueError(f"expected {vector_size(n)} values for {n} joints, got {len(values)}")
        self.structure = structure
        self.values = values

    @property
    def n(self) -> int:
        return self.structure.n

    def body(self, i: int):
        """(m, h (3), I_o (3 x 3 nested tuples)) of link i (0-based)."""
        v = self.values[PARAMS_PER_BODY * i : PARAMS_PER_BODY * (i + 1)]
        xx, yy, zz, xy, xz, yz = v[4:10]
        return v[0], (v[1], v[2], v[3]), ((xx, xy, xz), (xy, yy, yz), (xz, yz, zz))

    def _joint_values(self, k: int):
        start = PARAMS_PER_BODY * self.n + k * self.n
        return self.values[start : start + self.n]

    @property
    def stiffness(self):
        return self._joint_values(0)

    @property
    def motor_inertia(self):
        return self._joint_values(1)

    @property
    def damping(self):
        return self._joint_values(2)


def chain_view(p) -> ChainView:
    """The `ChainView` of a chain's parameters (ChainParams or already a view)."""
    return p if isinstance(p, ChainView) else p.view()
