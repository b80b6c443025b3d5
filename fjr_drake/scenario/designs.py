"""Which H-infinity designs a scenario's controllers use, and its `design:` section.

`DesignChoice` is the `design:` of a scenario:

    design:
      file: out/lmi/design.json   # a design written by `fjr lmi --out`
      # or, on an arm that is not the paper's, what its rules may not decide:
      gamma: 10.0                 # the L2 gain bound instead of the gamma rule
      dq_max: [20.0, 30.0]        # rad/s, the polytope's speed box instead of its rule
      solver: scs                 # the SDP solver tried first (then the others)

The old form `design: FILE` is `design: {file: FILE}` (`design_as_mapping`).

`scenario_design` is the design of the backstepping laws (the scenario's `design.file`,
else the package's stored design); `improved_rule` is the improved law's numbers and
design, by its period rule (`design.period`) on the scenario's arm: on the paper's arm
from the paper's stored design, on another arm from that arm's design (the file
`sim.arm.resolve_scenario` names in `design.file`).
"""

import functools
import json
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from fjr_drake import cache
from fjr_drake.design.period import chain_gains, improved_design, improved_gains
from fjr_drake.design.result import LmiDesign, default_design, load_design
from fjr_drake.design.sampled import SAMPLED_FORMAT, SampledDesign
from fjr_drake.design.spec import SOLVERS, DesignSpec
from fjr_drake.errors import EnvironmentFault
from fjr_drake.laws.improved import ImprovedGains
from fjr_drake.model.dynamics import is_chain

__all__ = [
    "DesignChoice",
    "chain_improved_rule",
    "design_as_mapping",
    "improved_base",
    "improved_rule",
    "scenario_design",
]


def _number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass
class DesignChoice:
    """The `design:` of a scenario (module docstring). Empty: the package's design on the
    paper's arm, the rules' design on another arm."""

    # A design JSON (`fjr lmi --out`); the backstepping laws use it as it is.
    file: str = ""
    # On another arm than the paper's, instead of the gamma rule (docs/tuning.md): the L2
    # gain bound from the link torque w to z = [h s; d u_r] (dimensionless, d in N m/rad).
    gamma: float | None = None
    # rad/s, instead of the speed-bound rule (docs/arm.md): |dq_i| <= dq_max[i] is the
    # box of states (19) is certified on. `speed_bound` is the same key by another name.
    dq_max: list[float] = field(default_factory=list)
    speed_bound: list[float] = field(default_factory=list)
    # The SDP solver tried first; the others of clarabel, scs, csdp follow when it stops
    # short (`DesignSpec.solver_fallback`).
    solver: str = "clarabel"

    def __post_init__(self) -> None:
        if not isinstance(self.file, str):
            raise ValueError(f"design.file must be a path (text), got {self.file!r}")
        if self.gamma is not None:
            if not (_number(self.gamma) and math.isfinite(self.gamma) and self.gamma > 0.0):
                raise ValueError(f"design.gamma must be a number > 0, got {self.gamma!r}")
            self.gamma = float(self.gamma)
        for name in ("dq_max", "speed_bound"):
            values = getattr(self, name)
            if not isinstance(values, list) or (values and len(values) != 2):
                raise ValueError(
                    f"design.{name} must be two speeds [joint 1, joint 2] in rad/s, got {values!r}"
                )
            for k, v in enumerate(values):
                if not (_number(v) and math.isfinite(v) and v > 0.0):
                    raise ValueError(f"design.{name}[{k}] must be a speed > 0 (rad/s), got {v!r}")
            setattr(self, name, [float(v) for v in values])
        if self.dq_max and self.speed_bound and self.dq_max != self.speed_bound:
            raise ValueError("design.dq_max and design.speed_bound are one key: give one of them")
        if self.speed_bound and not self.dq_max:
            self.dq_max = list(self.speed_bound)
        self.speed_bound = []
        if self.solver not in SOLVERS:
            raise ValueError(
                f"design.solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}"
            )
        if self.file and self.overrides:
            raise ValueError(
                f"design.file names a finished design; design.{self.overrides[0]} is for the "
                "design computed for an arm: give one or the other"
            )

    @property
    def overrides(self) -> list[str]:
        """The keys that change the rules' design of an arm, in YAML order."""
        out = [name for name in ("gamma", "dq_max") if getattr(self, name) not in (None, [])]
        return out + (["solver"] if self.solver != "clarabel" else [])


def design_as_mapping(text: str) -> str:
    """The scenario YAML `text` with the old form `design: FILE` as `design: {file: FILE}`;
    unchanged when `design:` is already a mapping (or absent, or the text is not a mapping)."""
    root = yaml.compose(text, Loader=yaml.SafeLoader)
    if not isinstance(root, yaml.MappingNode):
        return text
    for i, (key, value) in enumerate(root.value):
        if getattr(key, "value", None) == "design" and isinstance(value, yaml.ScalarNode):
            if value.tag == "tag:yaml.org,2002:null":
                value = yaml.ScalarNode("tag:yaml.org,2002:str", "")
            file_key = yaml.ScalarNode("tag:yaml.org,2002:str", "file")
            root.value[i] = (key, yaml.MappingNode("tag:yaml.org,2002:map", [(file_key, value)]))
            return yaml.serialize(root, Dumper=yaml.SafeDumper)
    return text


@functools.cache
def _design_file(path: str) -> LmiDesign:
    """A design file; one in the cache (an arm's design, `sim.arm.arm_design`) is read only
    after its manifest has been checked (`cache.verified`)."""
    file = Path(path)
    designs = cache.cache_dir() / "designs"
    kind = file.stem.split("_", 1)[0]
    if file.parent == designs.resolve() and kind in ("arm", "improved"):
        text = cache.verified(file, file.stem.removeprefix(f"{kind}_"))
        if text is None:
            raise EnvironmentFault(
                f"the cached design {file} is gone or was bad (removed); run the command "
                "again to compute it anew"
            )
        return LmiDesign.from_json(text.decode())
    return load_design(path)


def scenario_design(scenario):
    """The H-infinity design the backstepping laws of `scenario` use: its `design.file`,
    or the package's; on an arm of n joints the file holds its sampled design
    (`design.sampled`, `sim.chain_arm`)."""
    if scenario.design.file:
        path = str(Path(scenario.design.file).resolve())
        if is_chain(scenario.nominal):
            return _chain_design_file(path, scenario.nominal)
        return _design_file(path)
    return default_design()


@functools.lru_cache(maxsize=16)
def _chain_design_file(path: str, arm) -> SampledDesign:
    """A chain's design file (the cache's, checked by its manifest, or any other)."""
    file = Path(path)
    designs = cache.cache_dir() / "designs"
    if file.parent == designs.resolve() and file.name.startswith("chain_"):
        text = cache.verified(file, file.stem.removeprefix("chain_"))
        if text is None:
            raise EnvironmentFault(
                f"the cached design {file} is gone or was bad (removed); run the command "
                "again to compute it anew"
            )
    else:
        text = file.read_bytes()
    data = json.loads(text)
    if data.get("format") != SAMPLED_FORMAT:
        raise ValueError(
            f"{path} is not a design of an arm of n joints (format {SAMPLED_FORMAT!r})"
        )
    return SampledDesign.from_dict(data, arm)


def improved_base(scenario) -> DesignSpec | None:
    """The design the improved law's period rule starts from: None (the paper's, as stored
    in the package) on the paper's arm, else the arm's design (`scenario_design`)."""
    return None if scenario.is_paper_arm else scenario_design(scenario).spec


def improved_rule(scenario) -> tuple[ImprovedGains, LmiDesign]:
    """(numbers, design) of the improved law: the period rule (`design.period`) applied to
    the scenario's `improved` constants, its `realism.control_period` (0: continuous) and
    its arm (`improved_base`); its design is the file `improved.design` names, if any."""
    if is_chain(scenario.nominal):
        return chain_improved_rule(scenario)[:2]
    base = improved_base(scenario)
    gains = improved_gains(scenario.improved, scenario.realism.control_period, base)
    if scenario.improved.design and gains.lmi_rule == "compress":
        return gains, _design_file(str(Path(scenario.improved.design).resolve()))
    return gains, improved_design(gains, base)


def chain_improved_rule(scenario) -> tuple[ImprovedGains, SampledDesign, dict]:
    """(numbers, design, record) of the improved law on an arm of n joints: the design is
    the file `improved.design` names (`sim.chain_arm.chain_improved` computes it), the
    numbers the period rule closed on it at the final pose (`design.period.chain_gains`)."""
    c = scenario.improved
    if not c.design:
        raise ValueError(
            "the improved law on an arm of n joints needs its design: resolve the scenario "
            "first (sim.arm.resolve_scenario computes and caches it) or give improved.design"
        )
    arm = scenario.nominal
    design = _chain_design_file(str(Path(c.design).resolve()), arm)
    gains, record = chain_gains(
        c, scenario.realism.control_period, arm, design.P, design.D, scenario.trajectory.qf
    )
    return gains, design, record
