"""`ArmSpec`: the arm of a scenario, `arm:` in its YAML (a proposed schema, issue 14).

Two forms, one dataclass (so that Drake's `yaml_load_typed` reads it as a field of
`Scenario`, and `scenario.validate` runs its checks):

- the arm's own numbers, every field of `ArmParams`::

      arm: {m1: 6.0, m2: 4.0, l1: 0.3, l2: 0.3, lc1: 0.15, lc2: 0.15, I1: 0.045,
            I2: 0.03, k1: 1500.0, k2: 1200.0, b1: 0.05, b2: 0.05, J1: 0.1, J2: 0.1,
            g: 9.81}

- a URDF or SDFormat model file plus the values a file cannot give (a planar two-link
  arm: `systems.arm_file.load_arm_model` reads the rest; any other serial arm of revolute
  joints, n of them: `systems.chain_file.load_chain_model`)::

      arm:
        model: package://drake/examples/acrobot/Acrobot.urdf   # or a path
        stiffness: [k1, k2]          # N m/rad, required
        motor_inertia: [J1, J2]      # kg m^2 reflected; null where the file has
                                     # drake:rotor_inertia; required elsewhere
        damping: [b1, b2]            # N m s/rad, motor side; default: the file's
        l2: 0.5                      # m, when there is no tip_frame and no geometry
        tip_frame: hand              # a frame at link 2's tip
        gravity: [0.0, 0.0, -9.81]   # m/s^2 in the file's world; default: Drake's
        tolerance: 1.0e-03           # for parallel axes, gravity, centres of mass

  and for an arm of n joints (a Panda, a UR5, ...), with stiffness, motor_inertia and
  damping one value per joint or one for all::

        joints: [panda_joint1, ..., panda_joint7]   # base to tip; or tip_frame: panda_hand
        weld: {panda_finger_joint1: 0.02}  # other movable joints' positions (default 0)
        packages: {my_robot: /path/to/my_robot}  # package:// folders (installed robot
                                                 # description packages are known)
        dynamics: auto               # planar (the paper's closed forms), chain, or auto:
                                     # planar for two parallel revolute joints whose
                                     # file passes the planar checks, else chain

An empty `arm:` (or none) is the paper's arm, `ArmParams()`. Nothing here loads
the file (that needs `pydrake.multibody`, in `systems/`); the checks are the
values' own. `from_mapping` reads a plain mapping (unknown keys refused) and
`to_mapping` writes one back.
"""

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import numpy as np

from fjr_drake.model.chain import ChainJoint, ChainParams, ChainStructure
from fjr_drake.model.params import PARAM_FIELDS, ArmParams

__all__ = [
    "DEFAULT_TOLERANCE",
    "DYNAMICS",
    "FRAME_ENTRIES",
    "MODEL_KEYS",
    "ArmSpec",
    "frames_structure",
    "structure_frames",
]

#: The keys of the model-file form (besides the shared `l2`).
MODEL_KEYS = (
    "model", "stiffness", "motor_inertia", "damping", "tip_frame", "gravity", "tolerance",
    "joints", "weld", "packages", "dynamics",
)  # fmt: skip
#: `arm.tolerance` (and `systems.arm_file.load_arm_model`'s), relative: 0.1 % of a
#: link's length for a centre of mass off its line (0.1 mm on a 0.1 m link), a sine of
#: 1e-3 for the axes and gravity. CAD exports carry micrometre offsets (2.2e-5 of the
#: length on the double pendulum of example-robot-data, a SolidWorks export) and angles
#: rounded in `rpy`; the planar model's error from taking the projection is of the order
#: of the tolerance (measured there: G off by 3.1e-5), far inside the +-20 % the design covers.
DEFAULT_TOLERANCE = 1e-3
#: How a model file's arm is modelled (`ArmSpec.dynamics`).
DYNAMICS = ("auto", "planar", "chain")
#: Entries of one joint in `ArmSpec.extracted_frames`: the joint frame's rotation (9, row
#: by row) and origin (3) on the previous link, and the axis (3).
FRAME_ENTRIES = 15


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass
class ArmSpec:
    """The arm of a scenario: a model file (`model`, with `stiffness`, ...) or the
    fields of ArmParams (m1 ... g); empty: the paper's arm."""

    model: str = ""  # URDF/SDFormat path or package:// URL
    # N m/rad, kg m^2 (reflected through the gearbox), N m s/rad (motor side): one per joint
    # ([k1, k2] for a planar arm) or one value for all joints
    stiffness: list[float] | float = field(default_factory=list)
    motor_inertia: list[float | None] | float = field(default_factory=list)
    damping: list[float] | float = field(default_factory=list)
    tip_frame: str = ""  # a frame on link 2 at its tip (a chain: the chain to this frame)
    gravity: list[float] = field(default_factory=list)  # m/s^2, in the file's world
    tolerance: float = DEFAULT_TOLERANCE
    # An arm of n joints: its joints, base to tip ([]: the chain to tip_frame, or the
    # file's revolute joints); the other movable joints' positions (rad or m, default 0);
    # package:// folders; how it is modelled (DYNAMICS).
    joints: list[str] = field(default_factory=list)
    weld: dict[str, float] = field(default_factory=dict)
    packages: dict[str, str] = field(default_factory=dict)
    dynamics: str = "auto"
    # The fields of ArmParams (the second form; l2 also serves the first).
    m1: float | None = None
    m2: float | None = None
    l1: float | None = None
    l2: float | None = None
    lc1: float | None = None
    lc2: float | None = None
    I1: float | None = None
    I2: float | None = None
    k1: float | None = None
    k2: float | None = None
    b1: float | None = None
    b2: float | None = None
    J1: float | None = None
    J2: float | None = None
    g: float | None = None
    # The ArmParams the file gave (PARAM_FIELDS order), or for a chain its parameter vector
    # (`model.chain.ChainParams.to_vector`) with its skeleton in `extracted_frames`
    # (FRAME_ENTRIES per joint, then gravity's 3) and its joints in `joints`, written by the
    # loader (`sim.arm.resolve_scenario`) so that a dumped scenario carries them to worker
    # processes without parsing the file again; empty until then. Not for users.
    extracted: list[float] = field(default_factory=list)
    extracted_frames: list[float] = field(default_factory=list)
    # A chain's design box from the file's joint limits, [lower, upper] per joint (rad),
    # written with `extracted` so that a worker designs in the same box. Not for users.
    extracted_limits: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not isinstance(self.model, str):
            raise ValueError(f"arm.model must be a path or URL (text), got {self.model!r}")
        if not isinstance(self.tip_frame, str):
            raise ValueError(f"arm.tip_frame must be a frame's name, got {self.tip_frame!r}")
        given = {name: getattr(self, name) for name in PARAM_FIELDS}
        given = {name: value for name, value in given.items() if value is not None}
        if self.model:
            self._check_model_form(given)
        else:
            self._check_params_form(given)
        if self.extracted:
            if not self.model:
                raise ValueError(
                    "arm.extracted is written by the loader for a model file; remove it"
                )
            self.extracted = [float(v) for v in self.extracted]
            self.extracted_frames = [float(v) for v in self.extracted_frames]
            if self.extracted_frames:
                self.params()  # the chain checked, value by value
            elif len(self.extracted) != len(PARAM_FIELDS):
                raise ValueError(
                    "arm.extracted is written by the loader for a model file; remove it"
                )
            else:
                ArmParams.from_vector(self.extracted)  # each value checked by name
        elif self.extracted_frames:
            raise ValueError("arm.extracted_frames is written by the loader; remove it")
        # numbers as floats (YAML's 1400 and 1400.0 are the same spec)
        for name in ("stiffness", "motor_inertia", "damping", "gravity"):
            value = getattr(self, name)
            if isinstance(value, list):
                setattr(self, name, [None if v is None else float(v) for v in value])
            else:
                setattr(self, name, float(value))
        for name in (*PARAM_FIELDS, "tolerance"):
            if getattr(self, name) is not None:
                setattr(self, name, float(getattr(self, name)))

    # -- the model-file form
    def _check_model_form(self, given) -> None:
        extra = [name for name in given if name != "l2"]
        if extra:
            raise ValueError(
                f"arm.{extra[0]}: with arm.model the file gives {', '.join(extra)}; remove "
                "them (the values a file cannot give are stiffness: [k1, k2], "
                "motor_inertia: [J1, J2], damping: [b1, b2], l2, tip_frame, gravity)"
            )
        _check_list("stiffness", self.stiffness, None, "> 0", "N m/rad", required=True)
        _check_list("motor_inertia", self.motor_inertia, None, "> 0", "kg m^2", allow_none=True)
        _check_list("damping", self.damping, None, ">= 0", "N m s/rad")
        _check_list("gravity", self.gravity, 3, "any", "m/s^2")
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"arm.dynamics must be one of {DYNAMICS}, got {self.dynamics!r}")
        if not all(isinstance(j, str) and j for j in self.joints):
            raise ValueError(f"arm.joints must be joint names, got {self.joints!r}")
        if len(set(self.joints)) != len(self.joints):
            raise ValueError(f"arm.joints lists a joint twice: {self.joints!r}")
        for name, value in self.weld.items():
            if not (_is_number(value) and math.isfinite(value)):
                raise ValueError(f"arm.weld.{name} must be a finite position, got {value!r}")
        self.weld = {str(k): float(v) for k, v in self.weld.items()}
        if self.l2 is not None:
            if not (_is_number(self.l2) and math.isfinite(self.l2) and self.l2 > 0.0):
                raise ValueError(f"arm.l2 must be a length > 0 (m), got {self.l2!r}")
            if self.tip_frame:
                raise ValueError("arm.l2 and arm.tip_frame both give link 2's length: keep one")
        if not (
            _is_number(self.tolerance)
            and math.isfinite(self.tolerance)
            and 0.0 < self.tolerance < 0.1
        ):
            raise ValueError(f"arm.tolerance must be in (0, 0.1), got {self.tolerance!r}")

    # -- the ArmParams form
    def _check_params_form(self, given) -> None:
        for name in ("stiffness", "motor_inertia", "damping", "gravity", "joints", "weld"):
            if getattr(self, name) not in ([], {}):
                raise ValueError(
                    f"arm.{name} is for a model file (arm.model); without one give the "
                    "ArmParams fields (k1, k2, J1, J2, b1, b2, ...)"
                )
        if self.tip_frame:
            raise ValueError("arm.tip_frame is for a model file (arm.model); give l2 instead")
        if self.tolerance != DEFAULT_TOLERANCE:
            raise ValueError("arm.tolerance is for a model file (arm.model)")
        missing = [name for name in PARAM_FIELDS if name not in given]
        if given and missing:
            raise ValueError(
                f"arm: missing field(s) {', '.join(missing)}; give every field of ArmParams "
                "(m1 ... g) or a model file (arm.model: PATH_OR_PACKAGE_URL)"
            )
        if given:
            ArmParams.from_mapping(given, where="arm")

    @property
    def is_model_file(self) -> bool:
        return bool(self.model)

    @property
    def is_empty(self) -> bool:
        """No arm given: the paper's arm."""
        return not self.to_mapping()

    @property
    def is_chain(self) -> bool:
        """Whether the loader modelled the file's arm as a chain of n joints."""
        return bool(self.extracted_frames)

    def params(self):
        """The ArmParams of the second form (the paper's arm if the spec is empty), or the
        arm the loader extracted from the model file (ArmParams, or ChainParams)."""
        if self.model:
            if self.extracted_frames:
                return ChainParams.from_vector(
                    frames_structure(self.joints, self.extracted_frames), self.extracted
                )
            if self.extracted:
                return ArmParams.from_vector(self.extracted)
            raise ValueError(
                f"arm.model {self.model!r}: the parameters come from the file; load them with "
                "fjr_drake.systems.arm_file.arm_from_spec (or fjr_drake.sim.arm.resolve_scenario)"
            )
        given = {name: getattr(self, name) for name in PARAM_FIELDS}
        given = {name: value for name, value in given.items() if value is not None}
        return ArmParams.from_mapping(given, where="arm") if given else ArmParams()

    def load_options(self) -> dict:
        """The keyword arguments of `systems.arm_file.load_arm_model` (besides the file)."""
        if not self.model:
            raise ValueError("arm.model is empty: there is no file to load")
        return {
            "stiffness": _listed(self.stiffness),
            "motor_inertia": _listed(self.motor_inertia) or None,
            "damping": _listed(self.damping) or None,
            "l2": self.l2,
            "tip_frame": self.tip_frame or None,
            "gravity": list(self.gravity) or None,
            "tolerance": self.tolerance,
        }

    def chain_options(self) -> dict:
        """The keyword arguments of `systems.chain_file.load_chain_model` (besides the file)."""
        if not self.model:
            raise ValueError("arm.model is empty: there is no file to load")
        return {
            "stiffness": self.stiffness,
            "motor_inertia": (self.motor_inertia if self.motor_inertia != [] else None),
            "damping": (self.damping if self.damping != [] else None),
            "joints": list(self.joints) or None,
            "tip_frame": self.tip_frame or None,
            "weld": dict(self.weld),
            "gravity": list(self.gravity) or None,
            "packages": dict(self.packages),
        }

    def to_mapping(self) -> dict:
        """The spec as a plain mapping (only the keys that are set); `from_mapping` reads
        it back."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None or value == "" or value == [] or value == {}:
                continue
            if f.name == "tolerance" and value == DEFAULT_TOLERANCE:
                continue
            if f.name == "dynamics" and value == "auto":
                continue
            if isinstance(value, list):
                value = list(value)
            elif isinstance(value, dict):
                value = dict(value)
            out[f.name] = value
        return out

    @classmethod
    def from_mapping(cls, mapping) -> "ArmSpec":
        """An ArmSpec from a plain mapping (`yaml.safe_load` of the `arm:` entry); an
        unknown key raises ValueError naming it, each value is checked by name."""
        if mapping is None:
            return cls()
        if not isinstance(mapping, Mapping):
            raise ValueError(f"arm must be a mapping, got {type(mapping).__name__}")
        known = [f.name for f in fields(cls)]
        unknown = [str(key) for key in mapping if key not in known]
        if unknown:
            raise ValueError(
                f"arm: unknown key(s) {', '.join(unknown)}; a model file takes "
                f"{', '.join((*MODEL_KEYS, 'l2'))}, or give the ArmParams fields "
                f"{', '.join(PARAM_FIELDS)}"
            )
        return cls(**dict(mapping))


def _listed(value) -> list:
    """A per-joint value as a list ([] stays [], a scalar becomes [x, x] for the planar arm)."""
    return list(value) if isinstance(value, list) else [value, value]


def frames_structure(joints, frames) -> ChainStructure:
    """The `ChainStructure` of `ArmSpec.extracted_frames` (FRAME_ENTRIES per joint, then
    gravity) and the joint names."""
    n = len(joints)
    if len(frames) != FRAME_ENTRIES * n + 3:
        raise ValueError(
            "arm.extracted_frames does not match arm.joints (written by the loader; remove both)"
        )
    out = []
    for i, name in enumerate(joints):
        f = np.asarray(frames[FRAME_ENTRIES * i : FRAME_ENTRIES * (i + 1)], float)
        out.append(ChainJoint(name, f[0:9].reshape(3, 3), f[9:12], f[12:15]))
    return ChainStructure(tuple(out), np.asarray(frames[-3:], float))


def structure_frames(structure: ChainStructure) -> list[float]:
    """Inverse of `frames_structure` (the frames; the names are the structure's joints)."""
    out: list[float] = []
    for j in structure.joints:
        out += [*j.rotation.ravel().tolist(), *j.origin.tolist(), *j.axis.tolist()]
    return out + structure.gravity.tolist()


def _check_list(name, values, size, bound, unit, *, required=False, allow_none=False) -> None:
    shape = {None: "[joint 1, joint 2, ...] (one per joint, or one value for all)", 3: "[x, y, z]"}
    shape = shape[size]
    if size is None and _is_number(values):
        values = [values]
    if not isinstance(values, list):
        raise ValueError(f"arm.{name} must be a list {shape} ({unit}), got {values!r}")
    if not values:
        if required:
            raise ValueError(f"arm.{name} {shape} ({unit}) is required with arm.model")
        return
    if size is not None and len(values) != size:
        raise ValueError(f"arm.{name} must have {size} entries {shape} ({unit}), got {values!r}")
    for k, value in enumerate(values):
        if value is None and allow_none:
            continue
        ok = _is_number(value) and math.isfinite(value)
        if ok and bound == "> 0":
            ok = value > 0.0
        elif ok and bound == ">= 0":
            ok = value >= 0.0
        if not ok:
            what = "finite" if bound == "any" else f"finite and {bound}"
            raise ValueError(f"arm.{name}[{k}] must be a number, {what} ({unit}), got {value!r}")
