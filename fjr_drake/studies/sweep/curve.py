"""The robustness curve: one sweep per (controller, level), uniform +-level on every factor."""

from __future__ import annotations

from pathlib import Path

from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.uncertainty import Uncertainty, uniform_factor
from fjr_drake.studies.sweep.config import SweepConfig
from fjr_drake.studies.sweep.driver import (
    WORKER_TIMEOUT_S,
    ClusterAccess,
    SweepSummary,
    dask_client,
    run_sweep,
)
from fjr_drake.studies.sweep.store import resume_options, resume_stepper
from fjr_drake.studies.sweep.worker import prepare

__all__ = ["CURVE_CONTROLLERS", "curve_db", "parse_levels", "run_curve"]

#: The controllers of the curve: the paper's law, the baseline and the improved law.
CURVE_CONTROLLERS = ("proposed", "baseline", "improved")


def curve_db(out: str | Path, controller: str, level: float) -> Path:
    """The DB of one point of the robustness curve."""
    return Path(out) / f"{controller}_level{level:g}.db"


def parse_levels(text: str) -> list[float]:
    """`0.1,0.2,0.3` -> [0.1, 0.2, 0.3]; each a valid +-level."""
    try:
        levels = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--levels must be comma-separated numbers, got {text!r}") from None
    if not levels:
        raise ValueError("--levels is empty")
    for level in levels:
        uniform_factor(level)  # raises for a level outside [0, 1)
    return sorted(set(levels))


def run_curve(
    out: str | Path,
    levels: list[float],
    samples: int,
    seed: int = 0,
    controllers=CURVE_CONTROLLERS,
    scenario: Scenario | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    worker_timeout: float = WORKER_TIMEOUT_S,
    engine: str | None = None,
    access: ClusterAccess | None = None,
) -> list[SweepSummary]:
    """One sweep per (controller, level), uniform +-level on every factor, on one cluster.

    Each point is an ordinary, resumable sweep DB under `out` (`curve_db`); `engine`
    None: a point's DB resumes with its own engine, a new one uses the default
    (`store.resume_options`).
    """
    scenario = Scenario() if scenario is None else scenario
    configs, levels_of = [], []
    for ctrl in controllers:
        for level in levels:
            db = curve_db(out, ctrl, level)
            kind, block = resume_options(db, engine, scenario=scenario)
            stepper = resume_stepper(db, kind, ctrl, scenario)
            config = SweepConfig(
                seed, ctrl, scenario, Uncertainty.uniform(level), kind, block, stepper
            )
            configs.append((db, config))
            levels_of.append(level)
    summaries = []
    # each point's bar says which it is: `proposed +-20 % (2 of 15)`
    labels = [
        f"{config.controller} +-{100 * level:g} % ({k} of {len(configs)})"
        for k, ((_, config), level) in enumerate(zip(configs, levels_of, strict=True), start=1)
    ]
    if workers == 0 and not scheduler:
        for (db, config), desc in zip(configs, labels, strict=True):
            summaries.append(
                run_sweep(db, samples, config, workers=0, progress=progress, desc=desc)
            )
        return summaries
    if not scheduler:  # no compiler, a bad cache: refused before a cluster or a DB is made
        for _, config in configs:
            prepare(config)
    with dask_client(workers, scheduler, access) as client:
        for (db, config), desc in zip(configs, labels, strict=True):
            summaries.append(
                run_sweep(
                    db,
                    samples,
                    config,
                    client=client,
                    progress=progress,
                    worker_timeout=worker_timeout,
                    desc=desc,
                )
            )
    return summaries
