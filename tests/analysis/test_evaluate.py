"""One run's row: the chattering targets against the nominal run, on every run."""

from __future__ import annotations

import pytest

from fjr_drake.analysis.evaluate import evaluate, is_reference, reference_scenario
from fjr_drake.analysis.targets import CHATTER_TARGETS, targets_for
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.scenario import PAPER_CASES, PlantSpec, Scenario
from fjr_drake.sim.simulate import simulate


def test_the_nominal_run_is_the_same_controller_ideal_on_the_nominal_plant():
    sc = Scenario(
        controller="improved", plant=PAPER_CASES["mass_p20"], seed=4,
        realism=RealismSpec.realistic_drive(2e-3, torque_limit=[100.0, 100.0]),
    )  # fmt: skip
    ref = reference_scenario(sc)
    assert ref.plant == PlantSpec() and not ref.realism.enabled
    assert ref.improved.period == 2e-3  # the law of its rate, not the continuous design
    assert ref.trajectory == sc.trajectory and ref.disturbance == sc.disturbance
    assert is_reference(Scenario()) and is_reference(Scenario(controller="baseline"))
    assert not is_reference(sc) and not is_reference(Scenario(plant=PAPER_CASES["mass_p20"]))


def test_every_run_is_judged_on_saturation_and_chattering():
    for nominal in (True, False):
        assert targets_for(nominal).items() >= CHATTER_TARGETS.items()


def test_a_bang_bang_loop_is_not_met():
    """The paper's law at 1 kHz with a 120 N m limit does not diverge and tracks within
    the perturbed-case targets, but rides its limit (measured: 20 % of the run) and
    moves its torque ~700 times as much as its nominal run: not met."""
    sc = Scenario(
        plant=PAPER_CASES["mass_p20"],
        realism=RealismSpec.realistic_sensors(1e-3, torque_limit=[120.0, 120.0]),
    )
    row = evaluate(simulate(sc))
    assert row["ok"]
    assert row["final_error"] <= 0.01 and row["oscillations"] <= 2  # the tracking holds
    assert row["saturated_fraction"] > 0.1
    assert row["torque_variation_ratio"] > 300
    assert not row["targets_met"]
    kinds = {f.split(" ")[0] for f in row["target_failures"]}
    assert kinds == {"saturated_fraction", "torque_variation_ratio"}
    assert row["reference_torque_variation"] == pytest.approx(124.54, rel=1e-3)
