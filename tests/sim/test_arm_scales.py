"""Arms at other scales than the paper's (issue 18): a 0.5 kg desktop arm (URDF, motors in
drake:rotor_inertia) and a 50 kg arm (SDFormat), scenarios/arms/, each with the paper's
scenario sized for it as a user would (the pulse scaled by the arm's largest gravity torque). Every
controller runs; the paper's law and the improved law meet the paper's targets, the
torque limit scaled to the arm (`design.tuning.torque_scale`)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.design.tuning import torque_scale
from fjr_drake.scenario.scenario import PAPER_CASES, load_scenario
from fjr_drake.sim.arm import resolve_scenario
from fjr_drake.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]
#: {name: (scenario file, total mass in kg)}: the shipped arms (scenarios/arms/), their
#: pulses scaled by their largest gravity torques.
ARMS = {
    "desktop": (ROOT / "scenarios" / "arms" / "desktop.yaml", 0.5),
    "heavy": (ROOT / "scenarios" / "arms" / "arm50.yaml", 50.0),
}
CONTROLLERS = ("proposed", "improved", "baseline")


@pytest.fixture(scope="module")
def arms(tmp_path_factory):
    """{name: {controller: resolved scenario}} for each arm (its designs in this module's
    cache), on the fused engine and a 3 s horizon."""
    root = tmp_path_factory.mktemp("arms")
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FJR_CACHE_DIR", str(root / "cache"))
        for name, (path, _) in ARMS.items():
            sc = replace(load_scenario(path), engine="fused", t_end=3.0)
            out[name] = {c: resolve_scenario(replace(sc, controller=c)) for c in CONTROLLERS}
        yield out


@pytest.mark.parametrize("name", list(ARMS))
def test_the_arms_have_their_own_scale(arms, name):
    sc = arms[name]["proposed"]
    total = sc.nominal.m1 + sc.nominal.m2
    assert total == pytest.approx(ARMS[name][1])
    assert sc.disturbance.amplitude == pytest.approx(100.0 * torque_scale(sc.nominal), rel=1e-3)


@pytest.mark.parametrize("name", list(ARMS))
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_controller_runs_and_the_laws_meet_the_targets(arms, name, controller):
    result = simulate(arms[name][controller])
    row = evaluate(result)
    assert result.ok, result.error
    if controller != "baseline":  # the baseline is the comparison, not held to targets
        assert row["targets_met"], row["target_failures"]


@pytest.mark.slow
@pytest.mark.parametrize("name", list(ARMS))
@pytest.mark.parametrize("controller", ["proposed", "improved"])
@pytest.mark.parametrize("case", [c for c in PAPER_CASES if c != "nominal"])
def test_the_laws_meet_the_perturbed_targets(arms, name, controller, case):
    sc = replace(arms[name][controller], name=case, plant=PAPER_CASES[case])
    row = evaluate(simulate(sc))
    assert row["targets_met"], row["target_failures"]
