"""What defines a sweep (`SweepConfig`), and the seed and plant factors of each sample.

The engines (`SWEEP_ENGINES`): "drake" runs each sample through Drake's
`RandomSimulation` (the modular diagram); "batched" advances fixed blocks of
`block` samples as one continuous fused system (the arms share the step
sizes, so the block is part of the sweep's identity); "fused" advances the
samples of a task together in the stepped fused engine
(`systems.fused.SteppedArmLoop`), each arm with its own steps, so a sample's
numbers depend on neither the batch nor the block, and replaying it alone
(`fjr sweep replay`) repeats its row exactly. A new sweep made without
`--engine` uses "fused" (`DEFAULT_ENGINE`); re-running the command of an
existing DB without `--engine` resumes it with the DB's engine
(`store.resume_options`).

Sample k has its own seed, `sample_seed(seed, k)`: the first 32-bit word of
numpy's `SeedSequence(seed, spawn_key=(k,))`, i.e. of the k-th child of
`SeedSequence(seed).spawn(...)`. It depends on (seed, k) only, so neither N,
nor the chunking, nor the number of workers changes a sample.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np
import yaml
from pydrake.common import RandomGenerator

from fjr_drake.analysis.metrics import CHATTER_METRICS, METRIC_NAMES
from fjr_drake.scenario.scenario import (
    CONTROLLERS,
    PlantSpec,
    Scenario,
    dump_scenario,
    scenario_from_yaml,
)
from fjr_drake.scenario.uncertainty import Uncertainty, dump_uncertainty, uncertainty_from_yaml
from fjr_drake.systems.fused import StepperSettings

__all__ = [
    "BOX_FIELDS",
    "DEFAULT_BLOCK",
    "DEFAULT_ENGINE",
    "FORMAT",
    "FUSED_BLOCK",
    "REPLAY_TOLERANCE",
    "STATUS_FAILED",
    "STATUS_LOST",
    "STATUS_OK",
    "STORED_METRICS",
    "SWEEP_ENGINES",
    "SweepConfig",
    "check_judgeable",
    "config_differences",
    "config_value",
    "default_block",
    "draw_factors",
    "sample_seed",
]

#: Version of the DB layout and of the config's meaning; a DB of another format is refused.
#: 2: the `lost` status, the `drivers` and `leases` tables, the header's application_id.
FORMAT = 2
#: A sample's status: `ok` and `failed` (the run diverged or raised) are results; `lost`
#: (its Dask worker kept dying under it) is not: the next run of the sweep runs it again.
STATUS_OK, STATUS_FAILED, STATUS_LOST = "ok", "failed", "lost"
#: Metrics stored per sample: the metric table (docs/paper.md) plus the empirical L2 gain and gamma.
STORED_METRICS = (*METRIC_NAMES, *CHATTER_METRICS, "l2_gain", "gamma")
#: Stored beside the metrics: whether the run's states stayed inside the box its design is
#: certified on, and the largest fraction of a bound of that box it reached (max over q2,
#: dq1, dq2 of `analysis.certified.box_usage`). Not quantiled as metrics are; a DB written
#: before they were stored has neither (the report counts those rows as unknown).
BOX_FIELDS = ("in_certified_box", "box_usage")
SWEEP_ENGINES = ("drake", "batched", "fused")
#: The engine of a new sweep made without --engine (`fjr sweep`, `fjr sweep curve`).
DEFAULT_ENGINE = "fused"
#: How closely `fjr sweep replay` (one run of the sample's scenario: the modular diagram, or the
#: fused engine for a "fused" sweep) must repeat a stored row, by the engine that made it: None
#: is bit for bit; else per metric (absolute, relative) tolerances, met when either holds. The
#: batched engine shares the step sizes of a block, so its metrics differ within its integration
#: accuracy. Measured against the "drake" engine on 256 samples (64 each at +-20 % and +-50 %, on
#: a 0.3 s and the 4 s horizon): at most 1.1e-6 rad on the error metrics, 5.5e-5 relative on the
#: peak torque, 2.4e-5 on the L2 gain, 7.2e-3 on the torque variation, and no difference in
#: status, recovery time or oscillations. The bounds keep a margin of 3 to 20 over these, and
#: allow one log sample on the recovery time and one count of oscillation.
REPLAY_TOLERANCE: dict[str, dict[str, tuple[float, float]] | None] = {
    "drake": None,
    # each arm has its own steps, and a fused sample replays in the fused engine
    "fused": None,
    "batched": {
        "rms_error": (1e-5, 0.0),
        "max_error_motion": (1e-5, 0.0),
        "peak_error_disturbance": (1e-5, 0.0),
        "final_error": (1e-5, 0.0),
        "recovery_time": (1.001e-3, 0.0),
        "oscillations": (1.0, 0.0),
        "peak_torque": (0.0, 5e-4),
        "torque_variation": (0.0, 2e-2),
        # the ratio shares the variation's tolerance; no batched sweep models a limit
        "torque_variation_ratio": (0.0, 2e-2),
        "saturated_fraction": (0.0, 0.0),
        "l2_gain": (0.0, 5e-4),
        "gamma": (0.0, 0.0),
        "box_usage": (0.0, 1e-3),
    },
}

#: Samples per batched simulation. Blocks are fixed by sample id (block b holds
#: ids b*B .. b*B+B-1), so a sample's numbers never depend on N, the chunking
#: or the workers: the whole block is simulated even when fewer ids are asked.
DEFAULT_BLOCK = 64
#: At most this many samples per simulation of the "fused" engine (a task's samples
#: are split into such batches); it changes no number, only the speed and the
#: memory (10 log entries per sample and ms). Measured (`fjr bench`, one process,
#: simulation and `evaluate`): 8: 156 samples/s, 32: 179, 128: 174.
FUSED_BLOCK = 32


def sample_seed(seed: int, k: int) -> int:
    """The seed of sample k of a sweep with master `seed` (a uint32)."""
    words = np.random.SeedSequence(int(seed), spawn_key=(int(k),)).generate_state(1, np.uint32)
    return int(words[0])


@dataclass
class SweepConfig:
    """What defines a sweep's samples (N is not part of it: a sweep can be extended)."""

    seed: int = 0
    controller: str = "proposed"
    scenario: Scenario = field(default_factory=Scenario)  # the base run; its plant is nominal
    uncertainty: Uncertainty = field(default_factory=Uncertainty)
    # "drake": each sample through RandomSimulation (modular diagram);
    # "batched": blocks of `block` samples advance together as one continuous system;
    # "fused": a task's samples advance together, each with its own steps (module doc).
    engine: str = "drake"
    block: int = DEFAULT_BLOCK
    # "fused": what fixes its numbers (`StepperSettings.describe()`); "" takes this
    # version's. Stored with the sweep, so a DB made with other tolerances is refused.
    stepper: str = ""

    def __post_init__(self) -> None:
        if self.engine not in SWEEP_ENGINES:
            raise ValueError(f"--engine must be one of {SWEEP_ENGINES}, got {self.engine!r}")
        if not (isinstance(self.block, int) and self.block >= 1):
            raise ValueError(f"--block must be an integer >= 1, got {self.block!r}")
        if self.engine in ("batched", "fused") and self.scenario.realism.enabled:
            raise ValueError(
                f"--engine {self.engine} models no sampling, saturation or sensors; "
                "use --engine drake for a scenario with a realism section"
            )
        if self.engine == "fused" and not self.stepper:
            base = replace(self.scenario, controller=self.controller)
            self.stepper = StepperSettings.for_scenario(base).describe()
        elif self.engine == "fused":
            StepperSettings.from_description(self.stepper)  # readable, or a ValueError
        elif self.engine != "fused":
            self.stepper = ""
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**63):
            raise ValueError(f"--seed must be an integer >= 0, got {self.seed!r}")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"--controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.scenario.plant != PlantSpec():
            raise ValueError(
                "the base scenario of a sweep must have the nominal plant (all factors 1): "
                "the uncertainty model samples the plant"
            )
        self.scenario = replace(self.scenario, controller=self.controller)

    def to_json(self) -> str:
        """The config as JSON text; scenario and uncertainty as YAML (they do not pickle)."""
        return json.dumps(
            {
                "format": FORMAT,
                "seed": self.seed,
                "controller": self.controller,
                "scenario": dump_scenario(self.scenario),
                "uncertainty": dump_uncertainty(self.uncertainty),
                "engine": self.engine,
                "block": self.block,
                **({"stepper": self.stepper} if self.engine == "fused" else {}),
            },
            sort_keys=True,
        )

    @classmethod
    def from_json(cls, text: str) -> SweepConfig:
        data = json.loads(text)
        if data.get("format") != FORMAT:
            raise ValueError(f"sweep config format {data.get('format')!r}, expected {FORMAT}")
        return cls(
            seed=data["seed"],
            controller=data["controller"],
            scenario=scenario_from_yaml(data["scenario"]),
            uncertainty=uncertainty_from_yaml(data["uncertainty"]),
            engine=data.get("engine", "drake"),
            block=data.get("block", DEFAULT_BLOCK),
            stepper=data.get("stepper", ""),
        )

    def identity(self) -> dict:
        """Plain nested values compared between a command and a DB."""
        scenario = yaml.safe_load(dump_scenario(self.scenario))
        if self.controller != "improved":
            # the improved law's constants (issue 12) change no other controller's
            # samples: left out, a DB made before they existed resumes
            scenario.pop("improved", None)
        if self.scenario.arm.is_empty and not self.scenario.by_rule:
            # the paper's arm (issue 14): left out, a DB made before `arm:` existed resumes
            scenario.pop("arm", None)
            scenario.pop("by_rule", None)
        identity = {
            "format": FORMAT,
            "seed": self.seed,
            "controller": self.controller,
            "scenario": scenario,
            "uncertainty": self.uncertainty.to_plain(),
            "engine": self.engine,
            # the block fixes which samples share a batched simulation (and so
            # the step sizes); it is no part of a per-sample sweep's identity,
            # nor of a "fused" one's (each arm has its own steps)
            "block": self.block if self.engine == "batched" else None,
        }
        if self.engine == "fused":  # only there: the identity of older DBs is unchanged
            identity["stepper"] = self.stepper
        return identity

    def sample_scenario(self, k: int, factors: dict[str, float]) -> Scenario:
        """Sample k as an ordinary scenario: the base run with the sampled plant factors.

        Its `seed` (which drives the sensor noise of a realism section) is the
        sample's own seed, so samples see independent noise. A "fused" sweep's
        sample has `engine: fused`, so that `simulate` (and `fjr sweep replay`)
        repeats its row exactly; its `fused:` section is the sweep's integrator."""
        fused = {}
        if self.engine == "fused":  # its integrator too (`fused:`): a DB's, maybe an older one
            spec = StepperSettings.from_description(self.stepper).spec()
            fused = {"engine": "fused", "fused": spec}
        return replace(
            self.scenario,
            name=f"sample{k:06d}",
            plant=PlantSpec(**factors),
            seed=sample_seed(self.seed, k),
            **fused,
        )


def config_differences(a, b, prefix: str = "") -> Iterator[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in a or key not in b:
                yield name
            else:
                yield from config_differences(a[key], b[key], name)
    elif a != b:
        yield prefix or "(config)"


def config_value(tree, dotted: str):
    for part in dotted.split("."):
        if not isinstance(tree, dict) or part not in tree:
            return "(absent)"
        tree = tree[part]
    return tree


def default_block(engine: str) -> int:
    """The --block of an engine when none is given."""
    return FUSED_BLOCK if engine == "fused" else DEFAULT_BLOCK


def draw_factors(config: SweepConfig, k: int) -> dict[str, float]:
    """The factors of sample k, as the simulator factory draws them."""
    return config.uncertainty.sample(RandomGenerator(sample_seed(config.seed, k)))


def check_judgeable(scenario: Scenario) -> None:
    """Raise ValueError unless the targets of a sweep can be judged on `scenario`'s runs.

    A sweep judges the perturbed-case targets (recovery, oscillations, peak error after
    the disturbance), so the run must go on after the disturbance is over. (`run_sweep`
    checks it; a single `run_sample` does not need it.)"""
    d = scenario.disturbance
    windowed = d.shape in ("pulse", "sine")
    end = d.start + d.duration if windowed else d.start
    if end >= scenario.t_end:
        what = "ends" if windowed else "starts"
        raise ValueError(
            f"the base scenario stops at t_end = {scenario.t_end:g} s, but its disturbance "
            f"{what} at t = {end:g} s: the targets after the disturbance (recovery, "
            "oscillations) could not be judged and every sample would miss them. Raise "
            "t_end or move disturbance.start earlier in the --scenario"
        )
