"""Runs of an arm of n joints from a model file (a 3-joint SDFormat arm written here):
the paper's law, the improved law and the baseline, through the fused engine and the
modular diagram, against the paper's perturbed-case targets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.analysis.targets import PERTURBED_TARGETS, missed
from fjr_drake.scenario.scenario import load_scenario
from fjr_drake.sim.arm import resolve_scenario
from fjr_drake.sim.simulate import simulate
from tests.chain_models import write_sdf_arm

SCENARIO = """
name: arm3
controller: {controller}
engine: {engine}
arm:
  model: {model}
  stiffness: [3000.0, 3000.0, 1500.0]
  motor_inertia: [0.05, 0.05, 0.02]
  damping: 0.1
trajectory: {{q0: [0.0, 0.3, -0.6], qf: [0.6, 0.8, -1.2], duration: 1.0}}
disturbance: {{amplitude: 5.0, start: 1.3, duration: 0.01, shape: pulse, joints: [1, 2]}}
t_end: 2.0
"""


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    root = tmp_path_factory.mktemp("arm3")
    write_sdf_arm(root / "arm3.sdf")
    cache = root / "cache"

    def make(controller: str, engine: str = "fused"):
        path = root / f"{controller}_{engine}.yaml"
        path.write_text(
            SCENARIO.format(controller=controller, engine=engine, model=root / "arm3.sdf")
        )
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("FJR_CACHE_DIR", str(cache))
            return resolve_scenario(load_scenario(path))

    return make


@pytest.mark.parametrize("controller", ["proposed", "improved"])
def test_the_laws_meet_the_perturbed_targets_on_a_three_joint_arm(scenario, controller):
    sc = scenario(controller)
    result = simulate(sc)
    assert result.ok, result.error
    metrics = evaluate(result)
    assert missed(metrics, PERTURBED_TARGETS) == [], metrics


def test_the_baseline_runs_and_holds_the_final_pose(scenario):
    sc = scenario("baseline")
    result = simulate(sc)
    assert result.ok, result.error
    assert np.max(np.abs(result.q[:, -1] - np.array([0.6, 0.8, -1.2]))) < 0.05


@pytest.mark.parametrize("controller", ["proposed", "baseline", "improved"])
def test_the_fused_engine_is_the_modular_diagram(scenario, controller):
    """The compiled closed loop for n joints against the MultibodyPlant + motors diagram
    with the compiled controller: the same run to 1e-5 rad, the same torques."""
    fused = simulate(scenario(controller, "fused"))
    modular = simulate(scenario(controller, "compiled"))
    np.testing.assert_allclose(fused.t, modular.t, atol=1e-9)
    np.testing.assert_allclose(fused.q, modular.q, atol=1e-5)
    # the samples on the pulse's edges (1.3 s, 1.31 s) are left out: there a log may take
    # the torque of either side of the step
    edges = np.isclose(modular.t[:, None], [1.3, 1.31], atol=1e-9).any(axis=1)
    scale = np.max(np.abs(modular.tau))
    np.testing.assert_allclose(fused.tau[:, ~edges], modular.tau[:, ~edges], atol=1e-3 * scale)


def test_the_default_path_integrates_the_stiff_laws_implicitly(scenario):
    """The paper's law on n joints takes radau3 where the scenario keeps Drake's default
    simulator (sim.chain_arm.STIFF_LAWS); the improved law and the baseline keep RK3."""
    assert scenario("proposed").simulator.integration_scheme == "radau3"
    assert scenario("ce").simulator.integration_scheme == "radau3"
    assert scenario("improved").simulator.integration_scheme == "runge_kutta3"
    assert scenario("baseline").simulator.integration_scheme == "runge_kutta3"


def test_a_worker_designs_in_the_box_of_the_file(scenario):
    """A resolved scenario dumped to a worker (no file parsed there) carries the file's
    joint limits, so its improved law is designed in the same box as in the driver."""
    import dataclasses

    from fjr_drake.scenario.scenario import dump_scenario, scenario_from_yaml

    sc = scenario("proposed")
    assert len(sc.arm.extracted_limits) == 2 * 3
    driver = scenario("improved")
    unresolved = dataclasses.replace(
        sc, controller="improved", improved=dataclasses.replace(sc.improved, design="")
    )
    worker = resolve_scenario(scenario_from_yaml(dump_scenario(unresolved)))
    # the same design (its cache key names the file; the cache folders differ here)
    assert Path(worker.improved.design).name == Path(driver.improved.design).name
