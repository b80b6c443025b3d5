"""A sweep sample with a realism section, through RandomSimulation."""

from __future__ import annotations

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.scenario.realism import (
    RealismSpec,
)
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.simulate import simulate


def test_random_simulation_of_a_sweep_keeps_the_realism_run():
    """Drake's RandomSimulation (the sweeps) re-randomises the context after the
    factory: the sampled, noisy run must come out the same as `simulate`."""
    from fjr_drake.scenario.uncertainty import Uncertainty
    from fjr_drake.studies.sweep.config import SweepConfig, draw_factors
    from fjr_drake.studies.sweep.worker import run_sample

    base = Scenario(realism=RealismSpec.realistic_sensors(1.0 / 2000.0), t_end=0.3)
    config = SweepConfig(0, "proposed", base, Uncertainty.uniform(0.2))
    row = run_sample(config, 3)
    assert row["status"] == "ok", row["error"]
    direct = evaluate(simulate(config.sample_scenario(3, draw_factors(config, 3))))
    assert row["metrics"]["rms_error"] == direct["rms_error"]
    assert row["metrics"]["peak_torque"] == direct["peak_torque"]
