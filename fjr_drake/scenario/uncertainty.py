"""The uncertainty model of a Monte Carlo sweep: one distribution per plant factor.

A sample of the true plant is `ArmParams().perturbed(**factors)` (docs/paper.md,
"Parameters"): `mass` scales m1, m2 and with them I1, I2; `stiffness` scales
k1, k2; `motor_inertia` scales J1, J2; `damping` scales b1, b2. Each factor has
its own, independent distribution, one of Drake's schema types
(`pydrake.common.schema`), so a YAML file reads

    mass: !Uniform {min: 0.8, max: 1.2}
    stiffness: !Gaussian {mean: 1.0, stddev: 0.1}
    motor_inertia: 1.0          # a plain number (or !Deterministic) is fixed
    damping: !Uniform {min: 0.5, max: 1.5}

and loads with Drake's `yaml_load_typed`, which rejects unknown keys and tags
with their names. The controllers never see these factors: they keep the
nominal model.

Rules chosen here:

- The factors are drawn in the order of `FACTORS`, from the one
  `RandomGenerator` given; the same generator state gives the same factors.
- A Gaussian factor is truncated below at `min_factor` by rejection: a draw
  under it is redrawn from the same generator (at most `MAX_REDRAWS` times,
  then ValueError). Clipping instead would put a point mass at the bound.
- A uniform distribution must lie in (0, inf): `min > 0`, `max >= min`.
- A tagged distribution gives all its fields (`!Gaussian {mean: 1.0}` is refused:
  Drake's loader would keep the default's stddev).
"""

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

import yaml
from pydrake.common import RandomGenerator
from pydrake.common.schema import Deterministic, Gaussian, Uniform
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from fjr_drake.errors import InputFileError, one_line
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.arm import ArmSpec
from fjr_drake.scenario.yamlfile import node_line, parse_yaml, read_yaml, unknown_key

__all__ = [
    "FACTORS",
    "MAX_REDRAWS",
    "REQUIRED_FIELDS",
    "FactorDistribution",
    "Uncertainty",
    "dump_uncertainty",
    "load_uncertainty",
    "uncertainty_from_yaml",
    "uniform_factor",
]

#: The uncertain factors, in draw order; keyword names of `ArmParams.perturbed`.
FACTORS = ("mass", "stiffness", "motor_inertia", "damping")

#: A Gaussian factor is redrawn at most this many times before giving up.
MAX_REDRAWS = 1000

# Drake's DistributionVariant, as the Python YAML loader spells it (a plain
# float is a deterministic value). No `from __future__ import annotations` in
# this module: Drake's YAML loader needs the field types as objects.
FactorDistribution = Union[float, Deterministic, Gaussian, Uniform]  # noqa: UP007


def uniform_factor(level: float) -> Uniform:
    """`Uniform(1 - level, 1 + level)`: the factor within +-level."""
    level = float(level)
    if not (math.isfinite(level) and 0.0 <= level < 1.0):
        raise ValueError(
            f"uncertainty level must be in [0, 1) so that factors stay > 0, got {level}"
        )
    return Uniform(1.0 - level, 1.0 + level)


def _default_factor() -> Uniform:
    return uniform_factor(0.2)


@dataclass
class Uncertainty:
    """Independent distributions of the plant factors (defaults: uniform +-20 %)."""

    mass: FactorDistribution = field(default_factory=_default_factor)  # scales m1, m2, I1, I2
    stiffness: FactorDistribution = field(default_factory=_default_factor)  # scales k1, k2
    motor_inertia: FactorDistribution = field(default_factory=_default_factor)  # scales J1, J2
    damping: FactorDistribution = field(default_factory=_default_factor)  # scales b1, b2
    # Gaussian draws below this factor are redrawn (truncated normal).
    min_factor: float = 0.05
    # The arm the factors scale (`scenario.arm.ArmSpec`, as a scenario's `arm:`); empty:
    # the sweep's scenario's arm (the paper's without one). `fjr sweep` refuses two
    # different arms.
    arm: ArmSpec = field(default_factory=ArmSpec)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_factor) and self.min_factor > 0.0):
            raise ValueError(f"uncertainty.min_factor must be > 0, got {self.min_factor!r}")
        for name in FACTORS:
            _check(name, getattr(self, name), self.min_factor)
        self.arm.__post_init__()  # the loader assigns it without its checks

    @classmethod
    def uniform(cls, level: float) -> "Uncertainty":
        """Every factor uniform within +-level (the robustness curve's model)."""
        return cls(**{name: uniform_factor(level) for name in FACTORS})

    def sample(self, generator: RandomGenerator) -> dict[str, float]:
        """One draw of the factors, keyed and ordered by `FACTORS`."""
        return {name: self._draw(name, generator) for name in FACTORS}

    def sample_params(
        self, generator: RandomGenerator, nominal: ArmParams | None = None
    ) -> ArmParams:
        nominal = ArmParams() if nominal is None else nominal
        return nominal.perturbed(**self.sample(generator))

    def _draw(self, name: str, generator: RandomGenerator) -> float:
        dist = getattr(self, name)
        if isinstance(dist, int | float):
            return float(dist)
        for _ in range(MAX_REDRAWS):
            value = float(dist.Sample(generator))
            if not isinstance(dist, Gaussian) or value >= self.min_factor:
                return value
        raise ValueError(
            f"uncertainty.{name}: no Gaussian draw >= min_factor = {self.min_factor:g} "
            f"in {MAX_REDRAWS} tries; the distribution puts almost no mass above it"
        )

    def to_plain(self) -> dict:
        """A JSON-able description, e.g. {"mass": {"Uniform": {"min": 0.8, "max": 1.2}}}."""
        out: dict = {name: _plain(getattr(self, name)) for name in FACTORS}
        out["min_factor"] = self.min_factor
        if not self.arm.is_empty:  # left out for the paper's arm: older DBs resume
            out["arm"] = self.arm.to_mapping()
        return out

    def describe(self) -> str:
        """One line, e.g. `mass U[0.8, 1.2], stiffness N(1, 0.1), ...`."""
        return ", ".join(f"{name} {_short(getattr(self, name))}" for name in FACTORS)


def _check(name: str, dist, min_factor: float) -> None:
    where = f"uncertainty.{name}"
    if isinstance(dist, int | float):
        value = float(dist)
    elif isinstance(dist, Deterministic):
        value = dist.value
    elif isinstance(dist, Uniform):
        if not (math.isfinite(dist.min) and math.isfinite(dist.max)):
            raise ValueError(f"{where}: Uniform bounds must be finite")
        if not (0.0 < dist.min <= dist.max):
            raise ValueError(
                f"{where}: Uniform needs 0 < min <= max so that factors stay > 0, "
                f"got min = {dist.min:g}, max = {dist.max:g}"
            )
        return
    elif isinstance(dist, Gaussian):
        if not (math.isfinite(dist.mean) and math.isfinite(dist.stddev) and dist.stddev >= 0.0):
            raise ValueError(f"{where}: Gaussian needs a finite mean and a stddev >= 0")
        if dist.mean < min_factor:
            raise ValueError(
                f"{where}: Gaussian mean = {dist.mean:g} is below min_factor = {min_factor:g}"
            )
        return
    else:
        raise ValueError(f"{where}: unsupported distribution {type(dist).__name__}")
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{where}: a fixed factor must be finite and > 0, got {value!r}")


def _plain(dist) -> dict | float:
    if isinstance(dist, int | float):
        return float(dist)
    kind = type(dist).__name__
    return {kind: {f.name: float(getattr(dist, f.name)) for f in dist.__fields__}}


def _short(dist) -> str:
    if isinstance(dist, int | float):
        return f"= {float(dist):g}"
    if isinstance(dist, Deterministic):
        return f"= {dist.value:g}"
    if isinstance(dist, Uniform):
        return f"U[{dist.min:g}, {dist.max:g}]"
    return f"N({dist.mean:g}, {dist.stddev:g})"


def dump_uncertainty(uncertainty: Uncertainty) -> str:
    """The model as YAML text (how it travels to workers and into the sweep DB)."""
    return yaml_dump_typed(uncertainty)


#: The fields each tagged distribution must give: none is filled in from a default
#: (Drake's loader would keep the default's value, e.g. `stddev: 0` or another `min`).
REQUIRED_FIELDS = {
    "Uniform": ("min", "max"),
    "Gaussian": ("mean", "stddev"),
    "Deterministic": ("value",),
}


def uncertainty_from_yaml(text: str, name: str | None = None) -> Uncertainty:
    """Inverse of `dump_uncertainty`; unknown keys or tags raise ValueError naming them.

    A tagged distribution must give all its fields (`REQUIRED_FIELDS`). `name`
    (a file's path) starts every message; with a line number where it is known.
    """
    prefix = name or "uncertainty"
    root = parse_yaml(text, prefix)
    _check_fields(root, prefix)
    unknown = unknown_key(root, Uncertainty, prefix)
    if unknown:
        raise InputFileError(unknown)
    try:
        uncertainty = yaml_load_typed(schema=Uncertainty, data=text)
    except (RuntimeError, ValueError, TypeError) as exc:
        raise InputFileError(f"{prefix}: {one_line(exc)}") from None
    try:
        uncertainty.__post_init__()  # yaml_load_typed assigns the fields directly
    except ValueError as exc:
        if name is None:
            raise
        raise InputFileError(f"{name}: {one_line(exc)}") from None
    return uncertainty


def _check_fields(root, name: str) -> None:
    """Refuse a `!Uniform`, `!Gaussian` or `!Deterministic` that leaves out a field."""
    for key, value in root.value:
        kind = value.tag[1:] if value.tag.startswith("!") else ""
        if kind not in REQUIRED_FIELDS:
            continue
        needed = REQUIRED_FIELDS[kind]
        form = f"!{kind} {{{', '.join(needed)}}}"
        where = f"{node_line(name, value)}: uncertainty.{key.value}"
        if not isinstance(value, yaml.MappingNode):
            raise InputFileError(f"{where}: write {form}")
        given = {k.value for k, _ in value.value}
        missing = [f for f in needed if f not in given]
        if missing:
            raise InputFileError(
                f"{where}: !{kind} is missing {' and '.join(missing)} "
                f"(write {form}; no field has a default)"
            )


def load_uncertainty(path: str | Path) -> Uncertainty:
    """Load an `Uncertainty` from a YAML file (see scenarios/uncertainty_20.yaml).

    Each problem is one line naming the file (and the line, where known)."""
    path = Path(path)
    text, _ = read_yaml(path, "uncertainty file")
    return uncertainty_from_yaml(text, name=str(path))
