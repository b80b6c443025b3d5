"""Physical parameters of the 2-DOF flexible-joint arm (the paper's Table I).

`ArmParams` is the single source of every physical constant in the package.
Nothing else in the code base repeats these literals. The values the paper
does not give (inertias, motor inertias, g) are our assumptions, marked so;
`docs/paper.md` records them with the reasons.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass

from pydrake.common.containers import namedview

__all__ = ["PARAM_FIELDS", "ArmParams", "ParamsView", "check_factors"]

# Fields that must be strictly positive (masses, lengths, inertias, stiffnesses, g).
_POSITIVE = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "k1", "k2", "J1", "J2", "g")
# Fields that must be non-negative (viscous damping may be zero, e.g. for energy tests).
_NON_NEGATIVE = ("b1", "b2")

#: Order of the fields in the numeric-parameter vector of the Drake plant.
PARAM_FIELDS = (
    "m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2",
    "k1", "k2", "b1", "b2", "J1", "J2", "g",
)  # fmt: skip

#: A parameter vector (in `PARAM_FIELDS` order) read by attribute, `p.m1`: how the
#: Drake plant and the traced code hand a numeric-parameter vector to `dynamics`.
ParamsView = namedview("ParamsView", PARAM_FIELDS)

_M1, _M2, _L1, _L2 = 6.0, 4.0, 0.3, 0.3


def check_factors(**factors: float) -> None:
    """Raise ValueError unless every perturbation factor is finite and > 0."""
    for name, factor in factors.items():
        if not (math.isfinite(factor) and factor > 0.0):
            raise ValueError(f"perturbation factor {name} must be finite and > 0, got {factor!r}")


@dataclass(frozen=True)
class ArmParams:
    """Parameters of the arm; defaults are the paper's nominal plant.

    Values from Table I of the paper are marked [paper]; values the paper
    omits and we assume are marked [assumed] (docs/paper.md).
    """

    m1: float = _M1  # kg, link 1 mass [paper]
    m2: float = _M2  # kg, link 2 mass [paper]
    l1: float = _L1  # m, link 1 length [paper]
    l2: float = _L2  # m, link 2 length [paper]
    lc1: float = 0.15  # m, joint 1 to link 1 centre of mass [paper]
    lc2: float = 0.15  # m, joint 2 to link 2 centre of mass [paper]
    I1: float = _M1 * _L1**2 / 12.0  # kg m^2, link 1 inertia about its COM [assumed: uniform rod]
    I2: float = _M2 * _L2**2 / 12.0  # kg m^2, link 2 inertia about its COM [assumed: uniform rod]
    k1: float = 1500.0  # N m/rad, joint 1 stiffness [paper]
    k2: float = 1200.0  # N m/rad, joint 2 stiffness [paper]
    b1: float = 0.05  # N m s/rad, motor 1 viscous damping [paper]
    b2: float = 0.05  # N m s/rad, motor 2 viscous damping [paper]
    J1: float = 0.1  # kg m^2, motor 1 inertia reflected through the gearbox [assumed]
    J2: float = 0.1  # kg m^2, motor 2 inertia reflected through the gearbox [assumed]
    g: float = 9.81  # m/s^2, gravity, in the plane of the arm [assumed]

    def __post_init__(self) -> None:
        for name in PARAM_FIELDS:
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"ArmParams.{name} must be a real number, got {value!r}") from None
            if not math.isfinite(value):
                raise ValueError(f"ArmParams.{name} must be finite, got {value!r}")
            if name in _POSITIVE and value <= 0.0:
                raise ValueError(f"ArmParams.{name} must be > 0, got {value!r}")
            if name in _NON_NEGATIVE and value < 0.0:
                raise ValueError(f"ArmParams.{name} must be >= 0, got {value!r}")
            object.__setattr__(self, name, value)

    def perturbed(
        self,
        mass: float = 1.0,
        stiffness: float = 1.0,
        motor_inertia: float = 1.0,
        damping: float = 1.0,
    ) -> ArmParams:
        """A copy with scaled parameters (docs/paper.md, "Parameters").

        `mass` scales m1, m2 and with them I1, I2; `stiffness` scales k1, k2;
        `motor_inertia` scales J1, J2; `damping` scales b1, b2.
        """
        check_factors(mass=mass, stiffness=stiffness, motor_inertia=motor_inertia, damping=damping)
        return dataclasses.replace(
            self,
            m1=self.m1 * mass,
            m2=self.m2 * mass,
            I1=self.I1 * mass,
            I2=self.I2 * mass,
            k1=self.k1 * stiffness,
            k2=self.k2 * stiffness,
            J1=self.J1 * motor_inertia,
            J2=self.J2 * motor_inertia,
            b1=self.b1 * damping,
            b2=self.b2 * damping,
        )

    def to_vector(self) -> list[float]:
        """The parameters in `PARAM_FIELDS` order."""
        return [getattr(self, name) for name in PARAM_FIELDS]

    @classmethod
    def from_vector(cls, values) -> ArmParams:
        values = list(values)
        if len(values) != len(PARAM_FIELDS):
            raise ValueError(f"expected {len(PARAM_FIELDS)} values, got {len(values)}")
        return cls(**dict(zip(PARAM_FIELDS, (float(v) for v in values), strict=True)))

    def to_dict(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in PARAM_FIELDS}

    def to_mapping(self) -> dict[str, float]:
        """The fields as a plain mapping of Python floats in `PARAM_FIELDS` order, ready for
        `yaml.safe_dump`; `from_mapping` reads it back."""
        return {name: float(getattr(self, name)) for name in PARAM_FIELDS}

    @classmethod
    def from_mapping(
        cls, mapping, *, defaults: ArmParams | None = None, where: str = "ArmParams"
    ) -> ArmParams:
        """ArmParams from a plain mapping (e.g. `yaml.safe_load` output), field by field.

        Every field is required unless `defaults` is given (then a missing field keeps
        its value there). An unknown key, a value that is not a real number (a string,
        a bool, a list) and a value out of range each raise ValueError naming the field
        as `{where}.{name}`."""
        if not isinstance(mapping, Mapping):
            raise ValueError(
                f"{where} must be a mapping of the fields {', '.join(PARAM_FIELDS)}, "
                f"got {type(mapping).__name__}"
            )
        unknown = [str(key) for key in mapping if key not in PARAM_FIELDS]
        if unknown:
            raise ValueError(
                f"{where}: unknown key(s) {', '.join(unknown)}; the fields are "
                f"{', '.join(PARAM_FIELDS)}"
            )
        missing = [name for name in PARAM_FIELDS if name not in mapping]
        if missing and defaults is None:
            raise ValueError(f"{where}: missing field(s) {', '.join(missing)}")
        values = {} if defaults is None else defaults.to_dict()
        for name, value in mapping.items():
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                hint = ""
                if isinstance(value, str):
                    hint = " (a string; YAML reads 1e3 as text, write 1.0e3)"
                raise ValueError(f"{where}.{name} must be a real number, got {value!r}{hint}")
            values[name] = float(value)
        try:
            return cls(**values)
        except ValueError as exc:
            message = str(exc)
            if message.startswith("ArmParams."):
                message = f"{where}.{message[len('ArmParams.') :]}"
            raise ValueError(message) from None
