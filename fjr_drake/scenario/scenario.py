"""Typed scenarios: everything that defines one closed-loop run.

A `Scenario` loads from YAML with Drake's `yaml_load_typed`, so an unknown or
misspelt key is rejected with a message that names it. The paper's
experiment is `paper_cases()`: the controllers on five plants.

The controller has one name, from the YAML to the file names (`CONTROLLERS`):
"proposed" (the paper's law as we run it), "paper_robust" (section III.C as
written), "ce" (Theorem 1 alone), "baseline" (PID + feedforward) and "improved"
(the paper's design with disturbance observers, designed for a sampling period:
`laws.improved`, the one to deploy, docs/improved.md). The old
spelling `controller: proposed` with `backstepping: {variant: ...}` still
loads: the variant is folded into `controller` ("combined" is "proposed").
"""

import math
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from fjr_drake.errors import InputFileError, one_line
from fjr_drake.laws.backstepping import LAWS, VARIANT_ALIASES, BacksteppingConstants
from fjr_drake.laws.baseline import BaselineConstants
from fjr_drake.laws.improved import ImprovedConstants
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.arm import ArmSpec
from fjr_drake.scenario.designs import DesignChoice, design_as_mapping
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.signals import DisturbanceSpec, TrajectorySpec
from fjr_drake.scenario.yamlfile import read_yaml, unknown_key

__all__ = [
    "CONTROLLERS",
    "ENGINES",
    "FUSED_METHODS",
    "PAPER_CASES",
    "PAPER_CONTROLLERS",
    "TUNED_CONSTANTS",
    "FusedSpec",
    "PlantSpec",
    "Scenario",
    "check_simulator",
    "default_simulator_config",
    "dump_scenario",
    "load_scenario",
    "paper_cases",
    "scenario_from_yaml",
    "scenario_json",
    "validate",
    "with_rule_values",
]

#: Every controller, by the one name a scenario, a command line and a file use.
CONTROLLERS = (*LAWS, "baseline", "improved")
#: The controllers of the paper's experiment (`fjr paper`), in the order of its tables: the
#: paper's law, III.C as written, the baseline, and the improved law beside them.
PAPER_CONTROLLERS = ("proposed", "paper_robust", "baseline", "improved")
ENGINES = ("auto", "compiled", "python", "fused")
#: The integrators of `engine: fused` (its compiled stepper, `codegen.stepper.METHODS`):
#: explicit Runge-Kutta pairs, and the stiff variable-order BDF with the exact Jacobian.
FUSED_METHODS = ("bs3", "dp5", "bdf")
#: The controller constants the tuning rules set from the arm (docs/tuning.md), as
#: `section.field`: with an `arm:` that is not the paper's, each one the file does not
#: give is computed for the arm (`sim.arm.resolve_scenario`).
TUNED_CONSTANTS = (
    "backstepping.lam",
    "backstepping.alpha1",
    "backstepping.alpha2",
    "backstepping.k1",
    "baseline.omega",
    "improved.operating_q2",
)


@dataclass
class FusedSpec:
    """How `engine: fused` integrates: `method` one of FUSED_METHODS, or "" for the
    controller's measured choice (`systems.fused.STEPPER_CHOICE`: bdf for the paper's law
    and ce, dp5 for the baseline, bs3 for the others); `rtol` and `atol` of its error
    control and its longest step `max_step` (s), 0 for that method's default (bdf: 0.1 s,
    the others: `simulator.max_step_size`). The other engines ignore it."""

    method: str = ""
    rtol: float = 0.0
    atol: float = 0.0
    max_step: float = 0.0

    def __post_init__(self) -> None:
        if self.method not in ("", *FUSED_METHODS):
            raise ValueError(
                f"fused.method must be one of {FUSED_METHODS} (or empty: the controller's "
                f"choice), got {self.method!r}"
            )
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise ValueError(
                    f"fused.{name} must be in [0, 1) (0: the method's default), got {v!r}"
                )
        if not (math.isfinite(self.max_step) and self.max_step >= 0.0):
            raise ValueError(
                f"fused.max_step must be >= 0 s (0: the method's default), got {self.max_step!r}"
            )


@dataclass
class PlantSpec:
    """The true plant: the nominal ArmParams scaled by perturbation factors (docs/paper.md)."""

    mass: float = 1.0  # scales m1, m2, I1, I2
    stiffness: float = 1.0  # scales k1, k2
    motor_inertia: float = 1.0  # scales J1, J2
    damping: float = 1.0  # scales b1, b2

    def __post_init__(self) -> None:
        for name in ("mass", "stiffness", "motor_inertia", "damping"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"plant.{name} must be a finite factor > 0, got {v!r}")

    def params(self, nominal: ArmParams | None = None) -> ArmParams:
        nominal = ArmParams() if nominal is None else nominal
        return nominal.perturbed(
            mass=self.mass,
            stiffness=self.stiffness,
            motor_inertia=self.motor_inertia,
            damping=self.damping,
        )


def with_rule_values(scenario: "Scenario", constants: dict) -> tuple["Scenario", dict]:
    """(the scenario with each of its `by_rule` constants set to the rule's value, and
    {name: {"value", "rule"}} of them); `constants` is {"section.field": (value, reason)}
    (`sim.arm.tuned_constants`, `sim.chain_arm.chain_tuned_constants`)."""
    sections = {"backstepping": scenario.backstepping, "baseline": scenario.baseline,
                "improved": scenario.improved}  # fmt: skip
    changes: dict[str, dict] = {name: {} for name in sections}
    for name in scenario.by_rule:
        section, key = name.split(".")
        changes[section][key] = constants[name][0]
    sections = {k: replace(v, **changes[k]) for k, v in sections.items()}
    tuned = {
        name: {"value": constants[name][0], "rule": constants[name][1]} for name in scenario.by_rule
    }
    return replace(scenario, by_rule=[], **sections), tuned


def default_simulator_config() -> SimulatorConfig:
    # RK3 with error control. The closed loop has modes near 2000 rad/s (the
    # s-loop of the light second link), so the step is stability-limited to
    # ~0.7 ms whatever the accuracy; at accuracy 1e-4 the tracking error stays
    # within 3e-7 rad of an RK5 run at 1e-10 (docs/performance.md, measured by
    # `fjr bench` and tests/sim/test_engines.py), 2.5x cheaper than 1e-7.
    return SimulatorConfig(
        integration_scheme="runge_kutta3",
        # the modular diagram's 1 ms loggers stop the integrator at every sample
        # anyway; the fused engine (its own compiled integrator) takes only this bound.
        max_step_size=1e-2,
        accuracy=1e-4,
        use_error_control=True,
        target_realtime_rate=0.0,
        publish_every_time_step=False,
    )


def check_simulator(config: SimulatorConfig) -> None:
    """Raise ValueError (naming the `simulator:` key) unless Drake's SimulatorConfig can run:
    a scheme of Drake's list (`GetIntegrationSchemes`), a finite step > 0, a finite accuracy
    > 0. (Drake itself checks the scheme only when a simulator is made, and not the rest.)"""
    schemes = GetIntegrationSchemes()
    if config.integration_scheme not in schemes:
        raise ValueError(
            f"simulator.integration_scheme must be one of Drake's {', '.join(schemes)}; "
            f"got {config.integration_scheme!r}"
        )
    for key in ("max_step_size", "accuracy"):
        value = getattr(config, key)
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"simulator.{key} must be finite and > 0, got {value!r}")
    if not (math.isfinite(config.target_realtime_rate) and config.target_realtime_rate >= 0.0):
        raise ValueError(
            "simulator.target_realtime_rate must be finite and >= 0 (0: as fast as possible), "
            f"got {config.target_realtime_rate!r}"
        )


@dataclass
class Scenario:
    """One closed-loop run."""

    name: str = "nominal"
    controller: str = "proposed"  # one of CONTROLLERS
    # The nominal arm (`scenario.arm.ArmSpec`): the fields of ArmParams, or a URDF/SDFormat
    # file `{model: PATH_OR_PACKAGE_URL, stiffness: [k1, k2], ...}`; empty: the paper's.
    # The controllers keep it as their model; `plant:` scales it into the true plant.
    arm: ArmSpec = field(default_factory=ArmSpec)
    # The constants of TUNED_CONSTANTS still to be set by the tuning rules for `arm`:
    # `load_scenario` lists those a file with another arm than the paper's does not give,
    # `sim.arm.resolve_scenario` computes them (and empties the list).
    by_rule: list[str] = field(default_factory=list)
    plant: PlantSpec = field(default_factory=PlantSpec)
    backstepping: BacksteppingConstants = field(default_factory=BacksteppingConstants)
    baseline: BaselineConstants = field(default_factory=BaselineConstants)
    # The improved law: the inputs of its period rule (`design.period`). It designs its own
    # H-infinity gain from them; `design:` below is the other backstepping laws'.
    improved: ImprovedConstants = field(default_factory=ImprovedConstants)
    # The H-infinity design of the backstepping laws (`scenario.designs.DesignChoice`):
    # `file:` an LMI design JSON (`fjr lmi`; the old form `design: FILE` still loads);
    # empty: the design stored in the package, or on another arm the rules' design,
    # which `gamma:`, `dq_max:` and `solver:` adjust.
    design: DesignChoice = field(default_factory=DesignChoice)
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    # Sampled-data controller, torque limits, encoder and noise (fjr_drake.realism);
    # all off by default. The noise is seeded by `seed`.
    realism: RealismSpec = field(default_factory=RealismSpec)
    simulator: SimulatorConfig = field(default_factory=default_simulator_config)
    # The integrator of `engine: fused` (its tolerances are its own; of `simulator` it
    # reads max_step_size); empty: the controller's measured choice.
    fused: FusedSpec = field(default_factory=FusedSpec)
    t_end: float = 4.0  # s
    log_period: float = 1e-3  # s, uniform log used by the metrics
    seed: int = 0
    # How the equations are evaluated: "auto" (compiled C when a C compiler is
    # available, else Python), "compiled" or "python": the same equations in
    # the same modular diagram. "fused": plant and controller in one compiled
    # system advanced by compiled code in a periodic discrete update
    # (fjr_drake.systems.fused.SteppedArmLoop), the fast path for sweeps and benchmarks;
    # its integrator is `fused:` above.
    # tests/sim/test_engines.py checks that all of them agree.
    engine: str = "auto"
    # A run stops as failed when any state exceeds this (rad, rad/s) ...
    divergence_bound: float = 1e3
    # ... or when it has taken this much wall-clock time (s).
    max_wall_s: float = 300.0

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if isinstance(self.design, str | Path):  # the old form, a design file's path
            self.design = DesignChoice(file=str(self.design))
        if self.design.overrides and self.is_paper_arm:
            raise ValueError(
                f"design.{self.design.overrides[0]} adjusts the design computed for another "
                "arm; the paper's arm uses its stored design (write another with `fjr lmi "
                "--gamma G --solver S --out FILE` and give design.file: FILE)"
            )
        self._fold_variant()
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {self.engine!r}")
        if not (math.isfinite(self.t_end) and self.t_end > 0.0):
            raise ValueError(f"t_end must be > 0, got {self.t_end!r}")
        if not (math.isfinite(self.log_period) and 0.0 < self.log_period <= self.t_end):
            raise ValueError(f"log_period must be in (0, t_end], got {self.log_period!r}")
        if self.realism.enabled and self.engine == "fused":
            raise ValueError(
                "realism (control_period, torque_limit, encoder, noise) is not supported by "
                "engine 'fused'; use engine: auto, compiled or python"
            )
        limit = self.realism.torque_limit
        if limit and not self.arm.model and len(limit) != 2:  # a model file's arm: its loader
            raise ValueError(
                f"realism.torque_limit must be one limit per joint (2 values on this two-link "
                f"arm), got {limit!r}"
            )
        if self.realism.control_period > self.t_end:
            raise ValueError(
                f"realism.control_period must be <= t_end = {self.t_end:g} s, "
                f"got {self.realism.control_period!r}"
            )
        if not (math.isfinite(self.divergence_bound) and self.divergence_bound > 0.0):
            raise ValueError(
                f"divergence_bound must be a finite bound > 0 (rad, rad/s), got "
                f"{self.divergence_bound!r}"
            )
        if not (math.isfinite(self.max_wall_s) and self.max_wall_s > 0.0):
            raise ValueError(
                f"max_wall_s must be a finite budget > 0 s, got {self.max_wall_s!r} "
                "(a large value, e.g. 1e6, to allow any run)"
            )
        check_simulator(self.simulator)
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        unknown = [name for name in self.by_rule if name not in TUNED_CONSTANTS]
        if unknown:
            raise ValueError(
                f"by_rule: unknown constant(s) {', '.join(unknown)}; the tuned constants are "
                f"{', '.join(TUNED_CONSTANTS)}"
            )

    @property
    def nominal(self) -> ArmParams:
        """The nominal arm, the controllers' model (the paper's arm without `arm:`)."""
        return self.arm.params()

    @property
    def is_paper_arm(self) -> bool:
        """Whether the nominal arm is the paper's (then every constant and the stored
        design are the paper's, bit for bit)."""
        return self.arm.is_empty or (not self.arm.model and self.arm.params() == ArmParams())

    def plant_params(self) -> ArmParams:
        """The true plant: the nominal arm scaled by the `plant:` factors."""
        return self.plant.params(self.nominal)

    def _fold_variant(self) -> None:
        """`backstepping.variant` (the old name of the choice) into `controller`."""
        variant = self.backstepping.variant
        if not variant:
            return
        law = VARIANT_ALIASES.get(variant)
        if self.controller == "proposed" and law is not None:
            self.controller = law
        elif law != self.controller and variant != "combined":
            # "combined" was the old default, written into every dumped scenario (the
            # baseline's too): it selects nothing unless the controller is "proposed".
            raise ValueError(
                f"backstepping.variant {variant!r} contradicts controller {self.controller!r}: "
                "remove backstepping.variant (a deprecated alias) and set controller: "
                f"one of {CONTROLLERS}"
            )
        self.backstepping = replace(self.backstepping, variant="")

    @property
    def effective_log_period(self) -> float:
        """The period of the logs: `log_period`, or the control period when a sampled
        controller runs faster (so that the log shows every held torque)."""
        if self.realism.sampled:
            return min(self.log_period, self.realism.control_period)
        return self.log_period

    @property
    def label(self) -> str:
        """`{controller}_{name}`, the run's file stem."""
        return f"{self.controller}_{self.name}"


def load_scenario(path: str | Path) -> Scenario:
    """Load a Scenario from YAML; unknown keys raise with the key's name.

    Every problem is one line naming the file (`scenario.yamlfile`): a missing
    file or a directory (FileNotFoundError, IsADirectoryError), a YAML syntax
    error with its line, an empty file, a bad key or value (InputFileError, a
    ValueError)."""
    path = Path(path)
    text, root = read_yaml(path, "scenario file")
    unknown = unknown_key(root, Scenario, str(path))
    if unknown:
        raise InputFileError(unknown)
    text = design_as_mapping(text)
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text)
    except (RuntimeError, ValueError, TypeError) as exc:
        # Drake names unknown keys, but a bad value only says what failed to
        # convert; find the key by loading one top-level entry at a time.
        raise InputFileError(f"{path}: {_name_bad_key(text)}{one_line(exc)}") from None
    try:
        validate(scenario)
    except ValueError as exc:
        raise InputFileError(f"{path}: {one_line(exc)}") from None
    scenario.by_rule = _by_rule(text, scenario)
    model = scenario.arm.model
    if model and "://" not in model and not Path(model).is_absolute():
        # a model file's path is read relative to the scenario file when it is there
        # (scenarios/arms/*.yaml name their files so), else relative to the working folder
        beside = path.parent / model
        if beside.is_file():
            scenario.arm.model = str(beside.resolve())
    return scenario


def _by_rule(text: str, scenario: Scenario) -> list[str]:
    """The tuned constants a file leaves to the rules: with an arm other than the paper's,
    each of TUNED_CONSTANTS it does not give (a file that lists `by_rule` keeps its list)."""
    import yaml

    data = yaml.safe_load(text) or {}
    if "by_rule" in data:
        return list(scenario.by_rule)
    if scenario.is_paper_arm:
        return []
    missing = []
    for name in TUNED_CONSTANTS:
        section, key = name.split(".")
        if key not in (data.get(section) or {}):
            missing.append(name)
    return missing


def _name_bad_key(text: str) -> str:
    import yaml

    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError:
        return ""
    if not isinstance(data, dict):
        return ""
    for key, value in data.items():
        try:
            yaml_load_typed(schema=Scenario, data=yaml.safe_dump({key: value}))
        except (RuntimeError, ValueError, TypeError):
            return f"key {key!r}: "
    return ""


def validate(obj) -> None:
    """Run every nested dataclass's checks (yaml_load_typed assigns fields directly)."""
    if is_dataclass(obj):
        for f in fields(obj):
            validate(getattr(obj, f.name))
        check = getattr(obj, "__post_init__", None)
        if check is not None:
            check()


def dump_scenario(scenario: Scenario) -> str:
    """The scenario as YAML text (also the way scenarios travel between processes:
    Drake's SimulatorConfig does not pickle)."""
    return yaml_dump_typed(scenario)


def scenario_json(scenario: Scenario) -> str:
    """The scenario as JSON: every key of `dump_scenario` (the simulator's too), so that
    the file loads back as a scenario (`load_scenario`; JSON is YAML) and repeats the run."""
    import json

    import yaml

    return json.dumps(yaml.safe_load(dump_scenario(scenario)), indent=2) + "\n"


def scenario_from_yaml(text: str) -> Scenario:
    """Inverse of `dump_scenario` (also of a dump made when `design:` was a file's path)."""
    scenario = yaml_load_typed(schema=Scenario, data=design_as_mapping(text))
    validate(scenario)
    return scenario


#: The paper's five plants (docs/paper.md): factors on the true plant; the controllers keep
#: the nominal model.
PAPER_CASES = {
    "nominal": PlantSpec(),
    "mass_p20": PlantSpec(mass=1.2),
    "mass_m20": PlantSpec(mass=0.8),
    "stiffness_p20": PlantSpec(stiffness=1.2),
    "stiffness_m20": PlantSpec(stiffness=0.8),
}


def paper_cases(
    base: Scenario | None = None, controllers: tuple[str, ...] = ("proposed", "baseline")
) -> list[Scenario]:
    """The paper's experiment: each of `controllers` on the five plants, case by case.

    The base scenario's constants are kept; "paper_robust" takes its bounding
    constants from `BacksteppingConstants.paper_robust_defaults` (the rest of
    the base's backstepping constants are kept)."""
    base = Scenario() if base is None else base
    runs = []
    for case, plant in PAPER_CASES.items():
        for controller in controllers:
            constants = base.backstepping
            if controller == "paper_robust":
                constants = BacksteppingConstants.paper_robust_defaults(constants)
            runs.append(
                replace(base, name=case, controller=controller, plant=plant, backstepping=constants)
            )
    return runs
