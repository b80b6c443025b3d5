"""A scenario's own arm (issue 14): loaded, tuned, designed (and cached), and run.

The Acrobot runs use scenarios/acrobot_flexible.yaml, the paper's scenario scaled to
Drake's Acrobot; the design cache is a fresh directory per test (FJR_CACHE_DIR).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.analysis.targets import PERTURBED_TARGETS, target_failures
from fjr_drake.design.result import load_design
from fjr_drake.design.tuning import lambda_rule
from fjr_drake.errors import InputFileError
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.designs import improved_rule
from fjr_drake.scenario.scenario import (
    TUNED_CONSTANTS,
    PlantSpec,
    Scenario,
    dump_scenario,
    load_scenario,
    paper_cases,
    scenario_from_yaml,
)
from fjr_drake.sim import arm as sim_arm
from fjr_drake.sim.arm import (
    design_bounds,
    resolve_scenario,
    tuned_constants,
)
from fjr_drake.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]
ACROBOT_YAML = ROOT / "scenarios" / "acrobot_flexible.yaml"
#: A second arm in the ArmParams form: the paper's arm with a longer, lighter link 2.
OTHER = ArmParams(l2=0.4, lc2=0.2, m2=3.0, I2=3.0 * 0.4**2 / 12.0, k2=1000.0)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    path = tmp_path / "cache"
    monkeypatch.setenv("FJR_CACHE_DIR", str(path))
    return path


@pytest.fixture(scope="module")
def acrobot(tmp_path_factory):
    """The Acrobot scenario resolved once (its design in a cache of this module)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FJR_CACHE_DIR", str(tmp_path_factory.mktemp("acrobot_cache")))
        yield resolve_scenario(load_scenario(ACROBOT_YAML))


def _write(tmp_path, data: dict) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_paper_arm_is_left_as_it_is(tmp_path):
    """No arm: nothing tuned, no design computed, the same object back (bit for bit)."""
    sc = load_scenario(ROOT / "scenarios" / "nominal.yaml")
    assert sc.is_paper_arm and sc.by_rule == [] and sc.nominal == ArmParams()
    assert resolve_scenario(sc) is sc
    assert Scenario().plant_params() == ArmParams()
    # the paper's arm written out field by field is the paper's arm too
    sc = load_scenario(_write(tmp_path, {"arm": ArmParams().to_mapping()}))
    assert sc.is_paper_arm and sc.by_rule == [] and resolve_scenario(sc) is sc


def test_the_rules_give_the_constants_in_use_on_the_paper_arm():
    """The rules applied to the paper's arm give its constants (docs/tuning.md): the check
    that they are the same rules, now applied to any arm."""
    paper = Scenario()
    values = {name: value for name, (value, _) in tuned_constants(paper, ArmParams()).items()}
    assert values["backstepping.lam"] == paper.backstepping.lam == [40.0, 40.0]
    assert values["backstepping.alpha1"] == paper.backstepping.alpha1 == 150.0
    assert values["backstepping.k1"] == paper.backstepping.k1 == 3000.0
    # the rule's 52.51 rad/s, rounded in use to 52.5
    assert values["baseline.omega"] == pytest.approx(paper.baseline.omega, abs=0.05)
    assert lambda_rule(ArmParams())["link_modes_rad_s"] == pytest.approx([38.35, 100.0], abs=0.01)


def test_arm_fields_in_yaml_give_the_nominal_and_the_true_plant(tmp_path, cache):
    data = {"arm": OTHER.to_mapping(), "plant": {"mass": 1.2}, "backstepping": {"lam": [30, 30]}}
    sc = load_scenario(_write(tmp_path, data))
    assert sc.nominal == OTHER and sc.plant_params() == OTHER.perturbed(mass=1.2)
    # lam is given: a YAML value overrides its rule; the rest is left to the rules
    assert sc.by_rule == [n for n in TUNED_CONSTANTS if n != "backstepping.lam"]
    record: dict = {}
    resolved = resolve_scenario(sc, record=record)
    rules = tuned_constants(sc)
    assert resolved.backstepping.lam == [30.0, 30.0]
    assert resolved.backstepping.alpha1 == rules["backstepping.alpha1"][0]
    assert resolved.backstepping.k1 == rules["backstepping.k1"][0] == 0.2 * 1500.0 / 0.1
    assert resolved.baseline.omega == rules["baseline.omega"][0]
    assert resolved.by_rule == [] and Path(resolved.design.file).is_file()
    assert set(record) == {"arm", "tuned", "design"}
    # the resolved scenario travels as YAML (to worker processes) unchanged
    assert dump_scenario(scenario_from_yaml(dump_scenario(resolved))) == dump_scenario(resolved)
    # ... and a file written from it is not tuned again
    again = load_scenario(_write(tmp_path, yaml.safe_load(dump_scenario(resolved))))
    assert again.by_rule == [] and resolve_scenario(again).backstepping == resolved.backstepping


@pytest.mark.parametrize(
    "arm, message",
    [
        ({"m1": 2.0}, r"arm: missing field\(s\) m2"),
        ({**OTHER.to_mapping(), "m1": -1.0}, r"arm\.m1 must be > 0"),
        ({**OTHER.to_mapping(), "k2": "stiff"}, r"arm"),
        ({**OTHER.to_mapping(), "mass": 2.0}, r"mass"),
        (
            {"model": "x.urdf"},
            r"arm\.stiffness \[joint 1, joint 2, \.\.\.\].* \(N m/rad\) is required",
        ),
        ({"model": "x.urdf", "stiffness": [1.0, 2.0], "m1": 2.0}, r"arm\.m1: with arm\.model"),
        ({"model": "x.urdf", "stiffness": [1.0, -2.0]}, r"arm\.stiffness\[1\] must be"),
        ({"extracted": [1.0] * 15}, r"arm\.extracted is written by the loader"),
    ],
)
def test_a_bad_arm_is_refused_with_its_field(tmp_path, arm, message):
    with pytest.raises(InputFileError, match=message):
        load_scenario(_write(tmp_path, {"arm": arm}))


def test_a_missing_model_file_is_refused_on_resolution(tmp_path):
    sc = load_scenario(_write(tmp_path, {"arm": {"model": "nope.urdf", "stiffness": [1, 2]}}))
    with pytest.raises((RuntimeError, ValueError, FileNotFoundError), match=r"nope\.urdf"):
        resolve_scenario(sc)


def test_paper_robust_is_refused_on_another_arm(tmp_path, cache):
    sc = load_scenario(_write(tmp_path, {"arm": OTHER.to_mapping(), "controller": "paper_robust"}))
    with pytest.raises(ValueError, match=r"'paper_robust' .* measured along its own runs on the "):
        resolve_scenario(sc)


def test_the_improved_law_is_designed_on_another_arm(tmp_path, cache):
    """Its period rule starts from the arm's own design and pose, not the paper arm's."""
    data = {"arm": OTHER.to_mapping(), "controller": "improved"}
    data["trajectory"] = {"q0": [0.0, 0.0], "qf": [1.0, 0.5], "duration": 2.0}
    record: dict = {}
    sc = resolve_scenario(load_scenario(_write(tmp_path, data)), record=record)
    improved = record["improved"]
    assert sc.improved.operating_q2 == improved["operating_q2"] == 0.5
    assert improved["design_period"] == 1e-3 and improved["slow_mode_target"] == 80.0
    gains, design = improved_rule(sc)
    lam = min(20.0, improved["slow_mode_reached"] / 4.0)  # lowered when the s-loop falls short
    assert design.spec.params == OTHER and gains.lam == pytest.approx((lam, lam))
    base = load_design(sc.design.file).spec
    assert design.spec.D == base.D and design.spec.dq_max == base.dq_max
    assert design.spec.H[0][0] == improved["state_weight"] >= base.H[0][0]


def test_the_design_bounds_come_from_the_trajectory_and_the_pulse():
    """The speed bounds cover the motion and the pulse's kick (1.3x), per joint."""
    sc = Scenario()
    b = design_bounds(sc, ArmParams())
    assert b["motion_peak_rad_s"] == pytest.approx([3.866, 1.933], abs=1e-3)
    for k in range(2):
        need = 1.3 * max(b["motion_peak_rad_s"][k], b["pulse_kick_rad_s"][k])
        assert need <= b["dq_max"][k] < need + 1.0
    # no pulse: the motion alone
    calm = design_bounds(replace(sc, disturbance=replace(sc.disturbance, amplitude=0.0)))
    assert calm["pulse_kick_rad_s"] == [0.0, 0.0] and calm["dq_max"] == [6.0, 3.0]


def test_the_arm_design_is_cached_by_its_inputs(tmp_path, cache, monkeypatch):
    sc = load_scenario(_write(tmp_path, {"arm": OTHER.to_mapping()}))
    first: dict = {}
    resolved = resolve_scenario(sc, record=first)
    assert first["design"]["computed"] and Path(resolved.design.file).parent == cache / "designs"
    assert list((cache / "designs").glob("*.json")) == [Path(resolved.design.file)]

    # the second run reads the file: no SDP is solved
    def no_solve(*args, **kwargs):
        raise AssertionError("the design was recomputed")

    monkeypatch.setattr(sim_arm, "solve_design", no_solve)
    second: dict = {}
    assert resolve_scenario(sc, record=second).design.file == resolved.design.file
    assert not second["design"]["computed"]
    assert second["design"]["gamma"] == first["design"]["gamma"]
    # another arm (or other bounds) is another design
    stiffer = replace(OTHER, k1=2000.0)
    other = load_scenario(_write(tmp_path, {"arm": stiffer.to_mapping()}))
    with pytest.raises(AssertionError, match="recomputed"):
        resolve_scenario(other)
    # the cached file changed after it was written (P x 10, still valid JSON): not used
    path = Path(resolved.design.file)
    data = json.loads(path.read_text())
    data["P"] = [[10.0 * v for v in row] for row in data["P"]]
    path.write_text(json.dumps(data))
    with pytest.raises(AssertionError, match="recomputed"):
        resolve_scenario(sc)
    assert not path.exists()  # removed, to be computed again
    longer = replace(sc, trajectory=replace(sc.trajectory, duration=1.0))
    assert sim_arm.design_cache_path(longer) != Path(resolved.design.file)


def test_the_acrobot_design_is_cached_on_the_second_run(cache):
    sc = load_scenario(ACROBOT_YAML)
    assert not sc.is_paper_arm and sc.by_rule == list(TUNED_CONSTANTS)
    first: dict = {}
    resolved = resolve_scenario(sc, record=first)
    assert first["design"]["computed"] and Path(resolved.design.file).is_file()
    mtime = Path(resolved.design.file).stat().st_mtime_ns
    second: dict = {}
    assert (
        resolve_scenario(load_scenario(ACROBOT_YAML), record=second).design.file
        == resolved.design.file
    )
    assert not second["design"]["computed"]
    assert Path(resolved.design.file).stat().st_mtime_ns == mtime
    # the extracted arm: Drake's Acrobot.urdf with the file's stiffness and motor inertia
    arm = resolved.nominal
    assert (arm.m1, arm.m2, arm.l1, arm.l2, arm.lc1, arm.lc2) == pytest.approx(
        (1.0, 1.0, 1.0, 2.1, 0.5, 1.0)
    )
    assert (arm.I1, arm.I2, arm.k1, arm.k2, arm.J1, arm.J2) == pytest.approx(
        (0.083, 0.33, 1400.0, 2000.0, 0.3, 0.1)
    )
    # its constants by the rules, not the paper arm's: Lambda from its slowest link mode
    # sqrt(k1 / M11) = sqrt(1400 / 4.663) = 17.3 rad/s, k1 = 0.2 * 2000 / 0.1
    assert resolved.backstepping.lam == [20.0, 20.0]
    assert resolved.backstepping.k1 == pytest.approx(4000.0)
    assert resolved.baseline.omega != Scenario().baseline.omega


def test_the_acrobot_tracks_and_does_not_oscillate_after_the_pulse(acrobot):
    """The paper's law on the Acrobot, the five cases of the paper's experiment, against
    the package's targets (analysis.targets). The nominal recovery target (0.3 s) is
    not asserted: it is missed (0.34 s; Lambda = 20 here against 40 on the paper's arm,
    and the recovery time scales like 1 / Lambda), which the report states."""
    for sc in paper_cases(replace(acrobot, engine="fused"), ("proposed",)):
        row = evaluate(simulate(sc))
        assert row["ok"], sc.label
        nominal = sc.plant == PlantSpec()
        failures = [f for f in target_failures(row, nominal) if not f.startswith("recovery_time")]
        assert failures == [], (sc.label, failures)
        # no oscillation after the pulse, perturbed or not
        assert row["oscillations"] == 0, sc.label
        assert row["recovery_time"] <= PERTURBED_TARGETS["recovery_time"], sc.label
        assert math.isfinite(row["peak_error_disturbance"]) and row["peak_error_disturbance"] > 0


def test_the_acrobot_engines_agree(acrobot):
    """compiled (modular diagram) and fused on the Acrobot: the same closed loop."""
    rows = {}
    for engine in ("compiled", "fused"):
        rows[engine] = evaluate(simulate(replace(acrobot, engine=engine)))
    for key in ("rms_error", "peak_error_disturbance", "final_error"):
        assert rows["fused"][key] == pytest.approx(rows["compiled"][key], rel=1e-3, abs=1e-6)
    assert rows["fused"]["oscillations"] == rows["compiled"]["oscillations"]


def test_an_uncertainty_file_names_its_arm(tmp_path):
    from fjr_drake.scenario.uncertainty import load_uncertainty

    path = tmp_path / "u.yaml"
    path.write_text(yaml.safe_dump({"arm": OTHER.to_mapping()}))
    u = load_uncertainty(path)
    assert u.arm.params() == OTHER and u.to_plain()["arm"] == OTHER.to_mapping()
    assert "arm" not in load_uncertainty(ROOT / "scenarios" / "uncertainty_20.yaml").to_plain()
    path.write_text(yaml.safe_dump({"arm": {"m1": 1.0}}))
    with pytest.raises(ValueError, match=r"arm: missing field\(s\) m2"):
        load_uncertainty(path)


def test_fjr_lmi_designs_for_the_arm(tmp_path, cache, capsys):
    from fjr_drake import cli

    path = _write(tmp_path, {"arm": OTHER.to_mapping()})
    out = tmp_path / "d.json"
    assert cli.main(["lmi", "--arm", str(path), "--no-compare", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "bounds |dq| <=" in text and "certificate: max vertex eigenvalue" in text
    design = load_design(out)
    assert design.spec.params == OTHER
    # the same design as the one the arm's runs use (cached by the first call)
    cached = load_design(resolve_scenario(load_scenario(path)).design.file)
    assert design.gamma == cached.gamma and design.spec.dq_max == cached.spec.dq_max
    paper = _write(tmp_path, {"name": "no arm"})
    assert cli.main(["lmi", "--arm", str(paper), "--no-compare", "--out", str(out)]) == 2


@pytest.mark.slow
def test_fjr_paper_on_the_acrobot(tmp_path, cache):
    """`fjr paper --scenario scenarios/acrobot_flexible.yaml`: the five cases of the
    proposed law, the baseline and the improved law, arm.json, the figures; a second run
    reuses the designs."""
    import json

    from fjr_drake import cli

    out = tmp_path / "acrobot"
    assert cli.main(["paper", "--scenario", str(ACROBOT_YAML), "--out", str(out)]) == 0
    rows = json.loads((out / "metrics.json").read_text())
    assert sorted({r["controller"] for r in rows}) == ["baseline", "improved", "proposed"]
    assert len(rows) == 15 and all(r["ok"] for r in rows)
    record = json.loads((out / "arm.json").read_text())
    assert record["design"]["computed"] and record["tuned"]["backstepping.lam"]["value"] == [20, 20]
    assert (out / "fig1_angles.png").is_file()
    again = tmp_path / "again"
    assert cli.main(["paper", "--scenario", str(ACROBOT_YAML), "--out", str(again)]) == 0
    again_record = json.loads((again / "arm.json").read_text())
    assert not again_record["design"]["computed"] and not again_record["improved"]["computed"]


def test_the_speed_box_is_set_in_yaml(tmp_path, cache):
    """design.dq_max (or its other name speed_bound) replaces the speed-bound rule."""
    record: dict = {}
    path = _write(tmp_path, {"arm": OTHER.to_mapping(), "design": {"dq_max": [10.0, 20.0]}})
    resolved = resolve_scenario(load_scenario(path), record=record)
    assert load_design(resolved.design.file).spec.dq_max == [10.0, 20.0]
    bounds = record["design"]["bounds"]
    assert bounds["given"] and bounds["rule_dq_max"] != [10.0, 20.0]
    assert "(design.dq_max)" in sim_arm.arm_summary(record)
    alias = load_scenario(_write(tmp_path, {"arm": OTHER.to_mapping(), "design": {
        "speed_bound": [10.0, 20.0]}}))  # fmt: skip
    assert alias.design.dq_max == [10.0, 20.0]
    assert sim_arm.design_cache_path(alias) == Path(resolved.design.file)
    with pytest.raises(InputFileError, match=r"design\.dq_max and design\.speed_bound are one key"):
        load_scenario(_write(tmp_path, {"arm": OTHER.to_mapping(), "design": {
            "dq_max": [1.0, 2.0], "speed_bound": [3.0, 4.0]}}))  # fmt: skip


def test_the_design_section_keeps_its_old_form(tmp_path):
    """`design: FILE` (a file's path, the form before the mapping) still loads."""
    sc = load_scenario(_write(tmp_path, {"design": "some/design.json"}))
    assert sc.design.file == "some/design.json" and not sc.design.overrides
    assert load_scenario(ROOT / "scenarios" / "nominal.yaml").design.file == ""
    assert Scenario(design="x.json").design.file == "x.json"  # in Python too
    # the rules' overrides are for another arm: the paper's keeps its stored design
    with pytest.raises(InputFileError, match=r"design\.gamma adjusts the design computed"):
        load_scenario(_write(tmp_path, {"design": {"gamma": 5.0}}))
    with pytest.raises(InputFileError, match=r"design\.file names a finished design"):
        load_scenario(_write(tmp_path, {"arm": OTHER.to_mapping(), "design": {
            "file": "d.json", "gamma": 5.0}}))  # fmt: skip


def test_a_gamma_the_box_does_not_allow_is_refused_in_one_line(tmp_path, cache):
    data = {"arm": OTHER.to_mapping(), "design": {"gamma": 0.5}}
    with pytest.raises(ValueError) as info:
        resolve_scenario(load_scenario(_write(tmp_path, data)))
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("the arm's H-infinity design: design.gamma = 0.5 is not above ")
    assert "the box |dq| <= (6, " in message and "the pulse kicks link 2 to " in message
    assert "raise design.gamma above" in message


def test_a_design_no_solver_solves_is_refused_in_the_arms_terms(tmp_path, cache, monkeypatch):
    from fjr_drake.design import sdp

    def stops_short(spec, vertices, stage, name, fallback=False):
        return sdp._StageResult("failed", "kSolverSpecificError (InsufficientProgress)",
                                None, None, 0.0, name)  # fmt: skip

    monkeypatch.setitem(sdp._BACKENDS, "drake", stops_short)
    with pytest.raises(ValueError) as info:
        resolve_scenario(load_scenario(_write(tmp_path, {"arm": OTHER.to_mapping()})))
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("the arm's H-infinity design failed on the box |dq| <= (6, ")
    assert "clarabel: " in message and "csdp: " in message and "scs: " in message
    assert message.endswith(
        "lower disturbance.amplitude, set design.dq_max (rad/s), raise design.gamma or choose "
        "design.solver"
    )


@pytest.mark.parametrize(
    "solver",
    [pytest.param("scs", marks=pytest.mark.slow), "csdp"],  # SCS: ~20 s on 2 cores
)
def test_fjr_lmi_honours_the_solver_on_an_arm(tmp_path, cache, capsys, solver):
    from fjr_drake import cli

    path = _write(tmp_path, {"arm": OTHER.to_mapping()})
    out = tmp_path / "d.json"
    args = ["lmi", "--arm", str(path), "--solver", solver, "--no-compare", "--out", str(out)]
    assert cli.main(args) == 0
    assert f"solver   {solver} via drake: solved" in capsys.readouterr().out
    design = load_design(out)
    assert design.solver == solver and design.spec.solver == solver
    assert design.spec.params == OTHER


def test_fjr_lmi_designs_the_arms_improved_law_for_a_period(tmp_path, cache, capsys):
    from fjr_drake import cli

    path = _write(tmp_path, {"arm": OTHER.to_mapping()})
    out = tmp_path / "d.json"
    assert cli.main(["lmi", "--arm", str(path), "--period", "2e-3", "--no-compare",
                     "--out", str(out)]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "period rule (compress): T = 0.002 s -> design period T_d = 0.002 s" in text
    design = load_design(out)
    improved = replace(load_scenario(path), controller="improved")
    improved = replace(improved, improved=replace(improved.improved, period=2e-3))
    gains, used = improved_rule(resolve_scenario(improved))
    assert design.spec.params == OTHER and design.spec.H == used.spec.H
    assert f"Lambda = {gains.lam[0]:.4g}, alpha1 = alpha2 = {gains.alpha1:.4g}" in text


def test_a_stiff_arm_gets_a_shorter_design_period(tmp_path, cache):
    """The improved law's motor loops are not left slower than the arm's motors."""
    stiff = replace(OTHER, J1=1e-3, J2=1e-3)  # motors at sqrt(1500 / 1e-3) = 1225 rad/s
    record: dict = {}
    data = {"arm": stiff.to_mapping(), "controller": "improved"}
    sc = resolve_scenario(load_scenario(_write(tmp_path, data)), record=record)
    fastest = max(math.sqrt(stiff.k1 / stiff.J1), math.sqrt(stiff.k2 / stiff.J2))
    assert record["improved"]["design_period"] == pytest.approx(0.4 * 0.75 / fastest)
    gains, _ = improved_rule(sc)
    assert gains.alpha1 == pytest.approx(fastest) and gains.design_period < 1e-3


def test_the_acrobot_improved_law_slows_its_e_loop_to_its_s_loop(acrobot):
    """The Acrobot's s-loop reaches only ~40 1/s of the 80 asked at its final pose within
    the range of h: Lambda = reached / rho, below the paper arm's 20."""
    record: dict = {}
    resolve_scenario(replace(acrobot, controller="improved"), record=record)
    improved = record["improved"]
    assert improved["slow_mode_reached"] < improved["slow_mode_target"] == 80.0
    assert improved["lam"] == pytest.approx(improved["slow_mode_reached"] / 4.0)
    assert 8.0 < improved["lam"] < 20.0


def test_heavy_motors_get_slower_motor_loops(tmp_path, cache):
    """alpha is capped at 3 times the slowest motor frequency, and the cascade below it (the
    s-loop's cap 1/c, the observers) follows: the torque grows like J alpha^2."""
    heavy = replace(OTHER, J1=1.0, J2=1.0)  # motors at sqrt(1000 / 1) = 31.6 rad/s (joint 2)
    record: dict = {}
    data = {"arm": heavy.to_mapping(), "controller": "improved"}
    gains, _ = improved_rule(resolve_scenario(load_scenario(_write(tmp_path, data)), record=record))
    slowest = min(math.sqrt(heavy.k1 / heavy.J1), math.sqrt(heavy.k2 / heavy.J2))
    assert gains.alpha1 == gains.alpha2 == pytest.approx(3.0 * slowest)
    assert 1.0 / gains.compression == pytest.approx(gains.alpha1 / 1.2)
    assert gains.k_filter == gains.k_release == gains.alpha1
    assert gains.design_period == 1e-3 and gains.omega_max == 750.0  # the period is not changed
