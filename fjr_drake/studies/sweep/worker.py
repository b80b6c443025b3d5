"""The unit of work of a sweep: samples run through Drake, one JSON-able row each.

Each sample runs through Drake's `RandomSimulation` with
`RandomGenerator(seed_k)`. The plant's randomness lives in the simulator
factory that `RandomSimulation` calls with that generator: the factory
draws the factors (`Uncertainty.sample`) and builds the closed loop with
`sim.simulate.make_simulator(..., params=...)`. Every other initial value is a
system default, so the `SetRandomContext` that follows leaves it unchanged.
(`MonteCarloSimulation` is not used: it feeds one generator through all
its samples, so sample k would depend on samples 0..k-1 and a worker could
not start a chunk at k.)

The output callback reads the loggers from the context at the final time (or
where the divergence monitor stopped the run) and evaluates the metrics with
`analysis.evaluate`. A run that diverges, or raises, is a row with status
'failed' and the reason; the sweep goes on. The "batched" engine runs blocks
(`run_blocks`), the "fused" engine a task's samples in batches of at most
`block` (`run_fused`); both draw the factors exactly as the per-sample path. `run_chunk(config_json,
sample_ids) -> rows` is the Dask task, a plain function of text and ints.
"""

from __future__ import annotations

import math
import time

from pydrake.common import RandomGenerator
from pydrake.systems.analysis import RandomSimulation

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.errors import CompilerNotFound, EnvironmentFault
from fjr_drake.output.jsonio import jsonable
from fjr_drake.scenario.scenario import PlantSpec
from fjr_drake.sim.batched import simulate_batch
from fjr_drake.sim.diagram import load_gain
from fjr_drake.sim.results import failure_text
from fjr_drake.sim.simulate import collect, make_simulator
from fjr_drake.studies.sweep.config import (
    STATUS_FAILED,
    STATUS_LOST,
    STATUS_OK,
    STORED_METRICS,
    SweepConfig,
    draw_factors,
    sample_seed,
)
from fjr_drake.systems.fused import SteppedArmLoop, StepperSettings

__all__ = [
    "ENVIRONMENT_ERRORS",
    "block_of",
    "box_fields",
    "lost_row",
    "prepare",
    "run_blocks",
    "run_chunk",
    "run_fused",
    "run_sample",
    "run_task",
    "sample_row",
]


def box_fields(evaluation: dict) -> dict:
    """`BOX_FIELDS` of an `analysis.evaluate` row (none when the run has no evaluation)."""
    if "box_usage" not in evaluation:
        return {}
    usage = max(evaluation["box_usage"].values())
    return {"in_certified_box": bool(evaluation["in_certified_box"]), "box_usage": float(usage)}


def sample_row(config, k, seed, factors, status, error, metrics, wall_s) -> dict:
    """The stored row of sample k."""
    plant = PlantSpec(**factors).params(config.scenario.nominal).to_dict() if factors else {}
    return {
        "sample_id": int(k),
        "seed": int(seed),
        "controller": config.controller,
        "status": status,
        "error": error,
        "params": {"factors": factors, "plant": plant},
        "metrics": {
            **{name: metrics.get(name, math.nan) for name in STORED_METRICS},
            **box_fields(metrics),
        },
        "wall_s": float(wall_s),
    }


def run_sample(config: SweepConfig, k: int, gain=None) -> dict:
    """Sample k through `RandomSimulation`; never raises for a failing run."""
    seed = sample_seed(config.seed, k)
    box: dict = {}

    def make_simulator_k(generator: RandomGenerator):
        factors = config.uncertainty.sample(generator)
        scenario = config.sample_scenario(k, factors)
        run = make_simulator(scenario, gain=gain, params=scenario.plant_params())
        box.update(factors=factors, run=run)
        run.start()  # the divergence monitor's wall-clock budget
        return run.simulator

    def output(system, context) -> float:
        # The run of this sample only (captured by the factory): safe in parallel.
        box["evaluation"] = evaluate(collect(box["run"], context))
        return float(box["evaluation"]["rms_error"])

    start = time.perf_counter()
    try:
        RandomSimulation(make_simulator_k, output, config.scenario.t_end, RandomGenerator(seed))
        ev = box["evaluation"]
        status = STATUS_OK if ev["ok"] else STATUS_FAILED
        error, metrics = ev["error"], ev
    except ENVIRONMENT_ERRORS:
        raise  # the machine, not the sample: no result (`environment_fault`)
    except Exception as exc:  # a crashing sample is a result, not the end of the sweep
        status, error, metrics = STATUS_FAILED, failure_text(exc), {}
    factors = box.get("factors")
    if factors is None:
        try:
            factors = draw_factors(config, k)
        except Exception:
            factors = {}
    return sample_row(config, k, seed, factors, status, error, metrics, time.perf_counter() - start)


#: Exceptions that say the machine cannot run samples, not how a sample behaves: no
#: compiler, an unusable or untrusted cache, a library that does not load (EnvironmentFault,
#: OSError), a missing module, memory. A task re-raises them: they are never a `failed` row.
ENVIRONMENT_ERRORS = (EnvironmentFault, MemoryError, OSError, ImportError)


def run_chunk(config_json: str, sample_ids: list[int]) -> list[dict]:
    """Run the samples `sample_ids` of the sweep `config_json`; one JSON-able row each.

    The Dask task. A faster engine may replace its inside: the contract is
    only "same config and ids in, the same rows out".
    """
    config = SweepConfig.from_json(config_json)
    gain = load_gain(config.scenario) if config.controller != "baseline" else None
    if config.engine == "batched":
        return [jsonable(row) for row in run_blocks(config, sample_ids, gain)]
    if config.engine == "fused":
        return [jsonable(row) for row in run_fused(config, sample_ids, gain)]
    return [jsonable(run_sample(config, k, gain)) for k in sample_ids]


def prepare(config: SweepConfig, build: bool = True):
    """What every task of the sweep needs, made once before any DB is written: the gain
    (reads and checks the design file) and, for the fused engine, the compiled stepper
    (needs a C compiler and a usable cache). Raises what a task would raise, so that a
    sweep that cannot run is refused with one line; forked local workers inherit it.
    `build=False` (the workers are another machine's) only reads the design."""
    gain = load_gain(config.scenario) if config.controller != "baseline" else None
    if build and config.engine == "fused":
        try:
            settings = StepperSettings.from_description(config.stepper)
            SteppedArmLoop(config.scenario, [config.scenario.nominal], gain, settings)
        except CompilerNotFound:
            raise CompilerNotFound(
                "the fused sweep engine",
                "or sweep with --engine drake (and a --scenario with engine: python) into a "
                "new --db",
            ) from None
    return gain


def run_task(config_json: str, sample_ids: list[int]):
    """The Dask task: `run_chunk`'s rows, or the environment fault that kept them from
    running (returned, not raised: Dask would retry it and log a traceback per attempt;
    the driver stops the sweep on it)."""
    try:
        return run_chunk(config_json, sample_ids)
    except ENVIRONMENT_ERRORS as exc:
        return exc


def block_of(config: SweepConfig, k: int) -> int:
    """The batched block that holds sample k."""
    return k // config.block


def run_blocks(config: SweepConfig, sample_ids: list[int], gain=None) -> list[dict]:
    """The batched engine: each block of `config.block` samples in one fused simulation.

    The factors are drawn exactly as the per-sample path draws them (the same
    generator, the same order), so the parameters are identical; the metrics
    agree with the per-sample path within the integration tolerance (the step
    sizes are shared within a block). If a block's simulation fails (one
    sample diverges and stops it), each of its samples is re-run on its own in
    the fused engine, so that one bad plant does not fail its neighbours.
    """
    wanted = set(sample_ids)
    rows = []
    for b in sorted({block_of(config, k) for k in sample_ids}):
        ids = list(range(b * config.block, (b + 1) * config.block))
        factors = [draw_factors(config, k) for k in ids]
        scenarios = [config.sample_scenario(k, f) for k, f in zip(ids, factors, strict=True)]
        params = [sc.plant_params() for sc in scenarios]
        start = time.perf_counter()
        batch = simulate_batch(config.scenario, params, gain=gain, method="continuous")
        per_sample = (time.perf_counter() - start) / len(ids)
        for i, k in enumerate(ids):
            if k not in wanted:
                continue
            if batch.ok:
                result, wall = batch.result(i), per_sample
            else:
                t0 = time.perf_counter()
                result = simulate_batch(
                    scenarios[i], [params[i]], gain=gain, method="continuous"
                ).result(0)
                wall = time.perf_counter() - t0
            result.scenario = scenarios[i]
            rows.append(_row_of(config, k, factors[i], result, wall))
    return rows


def _row_of(config: SweepConfig, k: int, factors, result, sim_wall: float) -> dict:
    """The row of sample k from its run (`evaluate` here; its time is the row's too)."""
    start = time.perf_counter()
    try:
        ev = evaluate(result)
        status = STATUS_OK if ev["ok"] else STATUS_FAILED
        error, metrics = ev["error"], ev
    except ENVIRONMENT_ERRORS:
        raise
    except Exception as exc:
        status, error, metrics = STATUS_FAILED, failure_text(exc), {}
    wall = sim_wall + time.perf_counter() - start
    return sample_row(config, k, sample_seed(config.seed, k), factors, status, error, metrics, wall)


def run_fused(config: SweepConfig, sample_ids: list[int], gain=None) -> list[dict]:
    """The "fused" engine: the samples in batches of at most `config.block`, each batch
    one stepped simulation (`simulate_batch`, method "stepped").

    Each arm is integrated with its own steps and fails alone, so a row depends on
    neither the batch nor the order: the rows are those of simulating each sample
    on its own (`simulate` of `config.sample_scenario`, as `fjr sweep replay` does).
    """
    rows = []
    for first in range(0, len(sample_ids), config.block):
        ids = list(sample_ids[first : first + config.block])
        factors = [draw_factors(config, k) for k in ids]
        scenarios = [config.sample_scenario(k, f) for k, f in zip(ids, factors, strict=True)]
        start = time.perf_counter()
        try:
            batch = simulate_batch(
                config.scenario,
                [sc.plant_params() for sc in scenarios],
                gain,
                settings=StepperSettings.from_description(config.stepper),
            )
        except ENVIRONMENT_ERRORS:
            raise  # no compiler, a bad cache, memory: no result for any of these samples
        except Exception as exc:  # a batch that cannot run at all: every sample says why
            error = failure_text(exc)
            wall = (time.perf_counter() - start) / len(ids)
            for k, f in zip(ids, factors, strict=True):
                seed = sample_seed(config.seed, k)
                rows.append(sample_row(config, k, seed, f, STATUS_FAILED, error, {}, wall))
            continue
        if "wall-clock budget" in batch.stopped:  # the whole batch halted: not the arms' doing
            raise EnvironmentFault(
                f"a fused batch of {len(ids)} samples (from sample {ids[0]}) was halted: "
                f"{batch.stopped} (max_wall_s {config.scenario.max_wall_s:g} s per arm): the "
                "machine is slower or busier than that budget allows; run on a less loaded "
                "machine, or raise max_wall_s in the --scenario (into a new --db)"
            )
        per_sample = (time.perf_counter() - start) / len(ids)
        for i, k in enumerate(ids):
            result = batch.result(i)
            result.scenario = scenarios[i]
            rows.append(_row_of(config, k, factors[i], result, per_sample))
    return rows


def lost_row(config: SweepConfig, k: int, error: str) -> dict:
    """The row of a sample whose task could not complete (its Dask worker kept dying): no
    result, status `lost`; the next run of the sweep runs it again."""
    try:
        factors = draw_factors(config, k)
    except Exception:
        factors = {}
    seed = sample_seed(config.seed, k)
    return jsonable(sample_row(config, k, seed, factors, STATUS_LOST, error, {}, 0.0))
