"""The dimensional family: the paper's arm with every mass, inertia, stiffness, motor
inertia and damping, and the pulse, multiplied by one factor f. (13)-(14) are multiplied
by f, so the true motion is the same; the design, solved in the arm's own units by rules
stated in them, must give the same gain and the same closed loop (issue 18)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.design.sdp import sdp_units
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.designs import improved_rule, scenario_design
from fjr_drake.scenario.scenario import load_scenario
from fjr_drake.sim.arm import resolve_scenario
from fjr_drake.sim.simulate import simulate

#: Four decades apart, the two ends of the family the issue names, and a factor that is no
#: power of ten (a rule rounding in SI would design it differently).
FACTORS = (0.01, 3.0, 100.0)
SLOW_FACTORS = (0.1, 0.3, 10.0)


def family_arm(f: float) -> ArmParams:
    """The paper's arm scaled by f: masses, inertias, stiffnesses, motor inertias, damping."""
    return ArmParams().perturbed(mass=f, stiffness=f, motor_inertia=f, damping=f)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FJR_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
        yield


def run(tmp_path, f: float, controller: str):
    """(resolved scenario, result, row) of the family member f on the nominal plant."""
    data = {
        "name": f"f{f:g}",
        "controller": controller,
        "engine": "fused",
        "arm": family_arm(f).to_mapping(),
        "disturbance": {"amplitude": 100.0 * f, "start": 2.3, "duration": 0.01},
        "t_end": 3.0,
    }
    path = tmp_path / f"{controller}_{f:g}.yaml"
    path.write_text(yaml.safe_dump(data))
    scenario = resolve_scenario(load_scenario(path))
    result = simulate(scenario)
    return scenario, result, evaluate(result)


def _check_family(tmp_path, controller, factors):
    runs = {f: run(tmp_path, f, controller) for f in factors}
    ref_sc, ref, ref_row = runs[factors[0]]
    assert ref.ok and ref_row["targets_met"], ref_row["target_failures"]
    ref_design = scenario_design(ref_sc)
    for f, (sc, result, row) in runs.items():
        design = scenario_design(sc)
        # the same arm in other units: d scales with the stiffnesses, the gain
        # (D^T D)^-1 B2^T P (rad of motor angle per rad/s of s) does not change
        assert design.D[2][0] == pytest.approx(f / factors[0] * ref_design.D[2][0], rel=1e-12)
        assert design.gamma == ref_design.gamma
        # (to the solver's precision along the flat direction of the max-lambda_min optimum,
        # ~1e-5 relative, tests/design/test_sdp.py: the members' programs differ by the
        # decade their unit of Q is rounded to; measured 1.7e-5 on the smallest entry)
        np.testing.assert_allclose(design.gain, ref_design.gain, rtol=1e-4, atol=1e-9)
        # the solver saw Q of order one: the unit of Q follows the arm
        assert 1e-2 < design.certificate.q_min_eig / sdp_units(design.spec).q < 1e2
        if controller == "improved":
            gains, used = improved_rule(sc)
            ref_gains, ref_used = improved_rule(ref_sc)
            # rates and ratios are the member's own; h and the switch width (N m) scale
            ratio = f / factors[0]
            assert gains.lam == ref_gains.lam and gains.alpha1 == ref_gains.alpha1
            assert gains.compression == ref_gains.compression
            assert gains.switch_width == pytest.approx(ratio * ref_gains.switch_width)
            assert gains.state_weight == pytest.approx(ratio * ref_gains.state_weight, rel=1e-3)
            np.testing.assert_allclose(used.gain, ref_used.gain, rtol=1e-4, atol=1e-9)
        # ... and the closed loop: the same motion, the same recovery
        assert result.ok
        assert np.max(np.abs(result.q - ref.q)) <= 1e-3
        assert abs(row["recovery_time"] - ref_row["recovery_time"]) <= 0.02
        assert row["targets_met"], (f, row["target_failures"])
        assert row["peak_torque"] / f == pytest.approx(
            ref_row["peak_torque"] / factors[0], rel=1e-3
        )


@pytest.mark.parametrize("controller", ["proposed", "improved"])
def test_the_family_has_one_closed_loop(tmp_path, cache, controller):
    _check_family(tmp_path, controller, FACTORS)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["proposed", "improved"])
def test_the_family_has_one_closed_loop_at_more_factors(tmp_path, cache, controller):
    _check_family(tmp_path, controller, (FACTORS[0], *SLOW_FACTORS))


def test_the_paper_arm_is_solved_as_written():
    """Its units are 1, so its SDPs are the programs they were before the scaling (and its
    recorded numbers, tests/test_golden.py, do not move)."""
    from fjr_drake.design.spec import DesignSpec

    for h in (10.0, 29.95, 60.0):  # the improved law's range of state weights
        units = sdp_units(DesignSpec.from_weights(h=h))
        assert (units.q, units.sigma) == (1.0, 1.0)
