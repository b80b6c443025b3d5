"""Typed scenarios: everything that defines one closed-loop run (STYLE.md item 5).

A `Scenario` loads from YAML with Drake's `yaml_load_typed`, so an unknown or
misspelt key is rejected with a message that names it. The paper's
experiment is `paper_cases()`: two controllers on five plants.
"""

import math
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

from fjr_drake.controllers.backstepping import BacksteppingConstants
from fjr_drake.controllers.baseline import BaselineConstants
from fjr_drake.disturbance import DisturbanceSpec
from fjr_drake.params import ArmParams
from fjr_drake.realism import RealismSpec
from fjr_drake.trajectory import TrajectorySpec

CONTROLLERS = ("proposed", "baseline")
ENGINES = ("auto", "compiled", "python", "fused")


@dataclass
class PlantSpec:
    """The true plant: the nominal ArmParams scaled by perturbation factors (NOTES.md)."""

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


def default_simulator_config() -> SimulatorConfig:
    # RK3 with error control. The closed loop has modes near 2000 rad/s (the
    # s-loop of the light second link), so the step is stability-limited to
    # ~0.7 ms whatever the accuracy; at accuracy 1e-4 the tracking error stays
    # within 3e-7 rad of an RK5 run at 1e-10 (docs/performance.md, measured by
    # `fjr bench` and tests/test_fast.py), 2.5x cheaper than 1e-7.
    return SimulatorConfig(
        integration_scheme="runge_kutta3",
        # the modular diagram's 1 ms loggers stop the integrator at every sample
        # anyway; the fused engine logs by dense output and may step further.
        max_step_size=1e-2,
        accuracy=1e-4,
        use_error_control=True,
        target_realtime_rate=0.0,
        publish_every_time_step=False,
    )


@dataclass
class Scenario:
    """One closed-loop run."""

    name: str = "nominal"
    controller: str = "proposed"  # "proposed" or "baseline"
    plant: PlantSpec = field(default_factory=PlantSpec)
    backstepping: BacksteppingConstants = field(default_factory=BacksteppingConstants)
    baseline: BaselineConstants = field(default_factory=BaselineConstants)
    # Path of an LMI design JSON (`fjr lmi`); empty: the design stored in the package.
    design: str = ""
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    # Sampled-data controller, torque limits, encoder and noise (fjr_drake.realism);
    # all off by default. The noise is seeded by `seed`.
    realism: RealismSpec = field(default_factory=RealismSpec)
    simulator: SimulatorConfig = field(default_factory=default_simulator_config)
    t_end: float = 4.0  # s
    log_period: float = 1e-3  # s, uniform log used by the metrics
    seed: int = 0
    # How the equations are evaluated: "auto" (compiled C when a C compiler is
    # available, else Python), "compiled" or "python": the same equations in
    # the same modular diagram. "fused": plant and controller in one compiled
    # system (fjr_drake.fused), the fast path for sweeps and benchmarks.
    # tests/test_fast.py checks that all of them agree.
    engine: str = "auto"
    # A run stops as failed when any state exceeds this (rad, rad/s) ...
    divergence_bound: float = 1e3
    # ... or when it has taken this much wall-clock time (s).
    max_wall_s: float = 300.0

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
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
        if self.realism.control_period > self.t_end:
            raise ValueError(
                f"realism.control_period must be <= t_end = {self.t_end:g} s, "
                f"got {self.realism.control_period!r}"
            )
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")

    @property
    def label(self) -> str:
        """`{controller}_{name}`, the run's file stem."""
        ctrl = self.controller
        if ctrl == "proposed" and self.backstepping.variant != "combined":
            ctrl = self.backstepping.variant
        return f"{ctrl}_{self.name}"


def load_scenario(path: str | Path) -> Scenario:
    """Load a Scenario from YAML; unknown keys raise with the key's name."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"scenario file not found: {path}")
    try:
        scenario = yaml_load_typed(schema=Scenario, filename=str(path))
    except (RuntimeError, ValueError, TypeError) as exc:
        # Drake names unknown keys, but a bad value only says what failed to
        # convert; find the key by loading one top-level entry at a time.
        raise ValueError(f"{path}: {_name_bad_key(path.read_text())}{exc}") from None
    try:
        validate(scenario)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return scenario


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


def scenario_from_yaml(text: str) -> Scenario:
    """Inverse of `dump_scenario`."""
    scenario = yaml_load_typed(schema=Scenario, data=text)
    validate(scenario)
    return scenario


#: The paper's five plants (NOTES.md): factors on the true plant; the controllers keep nominal.
PAPER_CASES = {
    "nominal": PlantSpec(),
    "mass_p20": PlantSpec(mass=1.2),
    "mass_m20": PlantSpec(mass=0.8),
    "stiffness_p20": PlantSpec(stiffness=1.2),
    "stiffness_m20": PlantSpec(stiffness=0.8),
}


def paper_cases(base: Scenario | None = None, variants=("combined",)) -> list[Scenario]:
    """The paper's experiment: both controllers (and the requested variants) on five plants.

    The base scenario's backstepping constants are kept, but its `variant` is
    replaced by each of `variants` (and "paper_robust" takes its bounding
    constants from `paper_robust_defaults`)."""
    base = Scenario() if base is None else base
    runs = []
    for case, plant in PAPER_CASES.items():
        for variant in variants:
            if variant == "paper_robust":
                constants = BacksteppingConstants.paper_robust_defaults(base.backstepping)
            else:
                constants = replace(base.backstepping, variant=variant)
            runs.append(
                replace(base, name=case, controller="proposed", plant=plant, backstepping=constants)
            )
        runs.append(replace(base, name=case, controller="baseline", plant=plant))
    return runs
