"""Every `fjr` tool on an arm of n joints, on a small chain (three of the Panda's joints,
`small_chain` in conftest.py: its designs take seconds). The 7-joint Panda's heavy runs
are marked slow."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fjr_drake import cli
from fjr_drake.cli.common import load_scenario
from fjr_drake.cli.run import apply_overrides

ROOT = Path(__file__).resolve().parents[1]
PANDA = ROOT / "scenarios" / "panda_flexible.yaml"


def _resolved(path, controller):
    return load_scenario(
        str(path), say=lambda _m: None, adjust=lambda s: apply_overrides(s, controller)
    )[0]


@pytest.mark.parametrize("controller", ["proposed", "improved"])
def test_the_fused_engine_logs_what_the_compiled_engine_logs_on_a_chain(small_chain, controller):
    """The stepped engine's log row is [x (4n), tau (n)] for any n: on a chain its state
    and torque match the compiled diagram's (its log once held the controller's states
    where tau belongs, and wrote past the row: issue 19)."""
    from fjr_drake.sim.simulate import simulate

    sc = _resolved(small_chain, controller)
    compiled = simulate(replace(sc, engine="compiled"))
    fused = simulate(replace(sc, engine="fused"))
    assert compiled.ok and fused.ok, (compiled.error, fused.error)
    assert fused.x.shape == compiled.x.shape == (12, compiled.t.size)
    np.testing.assert_allclose(fused.q, compiled.q, rtol=0, atol=1e-6)
    # the torque at a sample on the pulse's edges is the one before or after it (the
    # engines' steps end at the edge from either side): those samples aside
    d = sc.disturbance
    lp = compiled.t[1] - compiled.t[0]
    away = np.all([np.abs(compiled.t - e) > 1.5 * lp for e in (d.start, d.start + d.duration)], 0)
    peak = np.max(np.abs(compiled.tau))
    np.testing.assert_allclose(fused.tau[:, away], compiled.tau[:, away], rtol=0, atol=1e-3 * peak)


def test_a_fused_batch_of_chains_runs_each_arm_as_alone(small_chain):
    """40 arms in one stepped simulation (more than a log period's rows: the overrun of
    the log corrupted the heap there) give each arm's own run."""
    from fjr_drake.sim.batched import simulate_batch
    from fjr_drake.sim.simulate import simulate

    sc = replace(_resolved(small_chain, "improved"), t_end=0.3)
    rng = np.random.default_rng(0)
    plants = [replace(sc.plant, mass=float(f)) for f in rng.uniform(0.8, 1.2, 40)]
    batch = simulate_batch(sc, [p.params(sc.nominal) for p in plants])
    for i in (0, 39):
        alone = simulate(replace(sc, plant=plants[i], engine="fused"))
        np.testing.assert_array_equal(batch.result(i).x, alone.x)
        np.testing.assert_array_equal(batch.result(i).tau, alone.tau)


def test_fjr_sweep_runs_the_improved_law_on_a_chain_and_replays_a_sample(
    small_chain, tmp_path, capsys
):
    """The sweep resolves the controller's design for the chain (the improved law's own),
    judges the torque against the arm's scaled limit, and a sample replays exactly."""
    db = tmp_path / "s.db"
    argv = ["sweep", "--samples", "3", "--scenario", str(small_chain), "--controller",
            "improved", "--workers", "0", "--db", str(db), "--no-progress"]  # fmt: skip
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "3 samples run" in out and "success of samples 0 to 2" in out
    assert cli.main(["sweep", "report", "--db", str(db), "--out", str(tmp_path / "r")]) == 0
    text = (tmp_path / "r" / "summary.md").read_text()
    from fjr_drake.analysis.targets import PEAK_TORQUE_LIMIT
    from fjr_drake.design.tuning import torque_scale

    scale = torque_scale(_resolved(small_chain, "improved").nominal)
    assert scale > 1.5  # the Panda's joints carry more than the paper's arm
    assert f"peak_torque <= {PEAK_TORQUE_LIMIT * scale:g}" in text
    capsys.readouterr()
    assert cli.main(["sweep", "replay", "--db", str(db), "--sample", "1", "--out",
                     str(tmp_path / "k")]) == 0  # fmt: skip
    assert "matches the stored row exactly" in capsys.readouterr().out


def test_a_failed_sample_replays_against_its_stored_row():
    """A failed run's box usage comes back from metrics.json as nulls: compared as NaN."""
    from fjr_drake.studies.sweep.replay import replay_differences

    stored = {"status": "failed", "metrics": {"box_usage": None, "in_certified_box": False}}
    row = {"ok": False, "in_certified_box": False, "box_usage": {"q1": None, "dq1": None}}
    assert replay_differences(stored, row, "fused") == []
    stored["metrics"]["box_usage"] = 0.5
    assert replay_differences(stored, row, "fused") == ["box_usage = nan != stored 0.5"]


@pytest.mark.parametrize("controller", ["paper_robust"])
def test_paper_robust_is_refused_on_a_chain_in_one_line(small_chain, tmp_path, capsys, controller):
    """controller: paper_robust names the key and says what to use, in `fjr run` (YAML and
    flag) and `fjr sweep`."""
    yaml_file = tmp_path / "pr.yaml"
    yaml_file.write_text(
        small_chain.read_text().replace("controller: proposed", "controller: paper_robust")
    )
    runs = [
        ["run", "--scenario", str(yaml_file), "--out", str(tmp_path / "a")],
        ["run", "--scenario", str(small_chain), "--controller", controller, "--out",
         str(tmp_path / "b")],
        ["sweep", "--samples", "1", "--scenario", str(small_chain), "--controller", controller,
         "--workers", "0", "--db", str(tmp_path / "pr.db")],
    ]  # fmt: skip
    for argv in runs:
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        assert "controller 'paper_robust'" in err and "use controller proposed" in err
    assert not (tmp_path / "pr.db").exists()


def test_fjr_lmi_arm_prints_the_chains_sampled_certificate(small_chain, tmp_path, capsys):
    """`fjr lmi --arm` on a chain: its sampled design and certificate, written as JSON;
    with --period the improved law's; one-line refusals."""
    out = tmp_path / "d.json"
    assert cli.main(["lmi", "--arm", str(small_chain), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "LMIs at sampled states (n = 3 joints)" in text
    assert "sampled certificate (evidence, not a proof)" in text
    data = json.loads(out.read_text())
    cert = data["certificate"]
    assert cert["n_samples"] >= 10_000
    assert cert["worst_sampled_eig"] < 0 and cert["adversarial_eig"] < 0
    assert data["solver"] == "clarabel"
    assert (
        cli.main(["lmi", "--arm", str(small_chain), "--backend", "cvxpy", "--out", str(out)]) == 2
    )
    assert "--backend cvxpy" in capsys.readouterr().err
    # --period: the improved law's design for that period, with the rule's numbers
    argv = ["lmi", "--arm", str(small_chain), "--period", "1e-3", "--no-compare", "--out", str(out)]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "the improved law's design for T = 0.001 s" in text and "period rule: T_d = 1 ms" in text
    assert json.loads(out.read_text())["certificate"]["adversarial_eig"] < 0


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["scs", "csdp"])
def test_fjr_lmi_arm_honours_the_solver_on_a_chain(small_chain, tmp_path, capsys, solver):
    """--solver on a chain: the design is solved again with that solver tried first
    (minutes with scs)."""
    out = tmp_path / "d.json"
    argv = ["lmi", "--arm", str(small_chain), "--solver", solver, "--no-compare", "--out", str(out)]
    assert cli.main(argv) == 0
    data = json.loads(out.read_text())
    assert data["spec"]["solver"] == solver
    assert data["certificate"]["worst_sampled_eig"] < 0
    assert math.isfinite(data["certificate"]["adversarial_eig"])


def test_the_sensor_models_act_on_every_joint_of_a_chain():
    """The encoder rounds the 2 n angles and leaves the 2 n speeds; the noise has one
    column per state (4 n) and the paper arm's table is what it was (the first 8 columns
    of the same seed's draws)."""
    from fjr_drake.scenario.realism import RealismSpec, noise_table, quantize_angles

    x = np.linspace(0.1234567, 2.3456789, 12)  # 3 joints
    y = quantize_angles(x, 0.01)
    np.testing.assert_allclose(y[:6], np.round(x[:6] / 0.01) * 0.01)
    np.testing.assert_array_equal(y[6:], x[6:])
    spec = RealismSpec(control_period=1e-3, angle_noise_std=1e-5, speed_noise_std=1e-3)
    std = spec.noise_std(3)
    np.testing.assert_array_equal(std, [1e-5] * 6 + [1e-3] * 6)
    assert noise_table(7, 5, std).shape == (5, 12)
    paper = noise_table(7, 5, spec.noise_std())
    assert paper.shape == (5, 8)
    np.testing.assert_array_equal(
        paper, np.random.default_rng(7).standard_normal((5, 8)) * spec.noise_std()
    )
    with pytest.raises(ValueError, match="one limit per joint"):
        RealismSpec(control_period=1e-3, torque_limit=[100.0])


def test_fjr_rates_runs_a_chain_at_a_rate(small_chain, tmp_path):
    """The rate study on a chain: the drive's encoder, noise and speed difference on its
    3 joints, the stable flag judged on all of them."""
    from fjr_drake.studies.rates import run_rates

    base = _resolved(small_chain, "proposed")
    summary = run_rates(tmp_path, base=base, rates=[1000], cases=("nominal",), workers=1,
                        controllers=("baseline",), progress=False)  # fmt: skip
    run = summary["results"]["baseline"]["1000"]["nominal"]
    assert run["ok"], run["error"]
    assert (tmp_path / "rates.md").is_file() and (tmp_path / "rates.png").is_file()
    with np.load(next((tmp_path / "runs").glob("*.npz"))) as log:
        assert log["x"].shape[0] == 12 and log["tau"].shape[0] == 3


def test_the_improved_law_runs_as_a_drive_on_a_chain(small_chain):
    from fjr_drake.scenario.realism import RealismSpec
    from fjr_drake.sim.simulate import simulate
    from fjr_drake.studies.rates import rate_scenarios

    base = replace(_resolved(small_chain, "proposed"), t_end=0.05)
    (sc,) = rate_scenarios(base, rates=[1000], cases=("nominal",), controllers=("improved",))
    assert isinstance(sc.realism, RealismSpec) and sc.improved.design
    assert simulate(sc).ok


def test_fjr_export_writes_a_chains_controller_that_runs_as_the_package_runs_it(
    small_chain, tmp_path, capsys
):
    """`fjr export` on a chain: the C of its discrete controller (3 joints: 15 reference
    entries), compiled, and `fjr run --sil` with it gives the package's run exactly."""
    from fjr_drake.codegen.tape import compiler

    if compiler() is None:
        pytest.skip("needs a C compiler")
    text = small_chain.read_text().replace("controller: proposed", "controller: baseline")
    path = tmp_path / "drive.yaml"
    path.write_text(text.replace("t_end: 1.0", "t_end: 0.3\nrealism:\n  control_period: 1e-3"))
    assert (
        cli.main(["export", "--scenario", str(path), "--out", str(tmp_path / "c"), "--check"]) == 0
    )
    header = (tmp_path / "c" / "fjr_controller.h").read_text()
    assert "#define FJR_CONTROLLER_N_REF 15" in header and "joints = panda_joint2" in header
    assert cli.main(["run", "--scenario", str(path), "--out", str(tmp_path / "a")]) == 0
    assert cli.main(["run", "--scenario", str(path), "--sil", str(tmp_path / "c"), "--out",
                     str(tmp_path / "b")]) == 0  # fmt: skip
    capsys.readouterr()
    with np.load(tmp_path / "a" / "runs" / "baseline_panda3.npz") as a:
        with np.load(tmp_path / "b" / "runs" / "baseline_panda3.npz") as b:
            np.testing.assert_array_equal(a["x"], b["x"])
            np.testing.assert_array_equal(a["tau"], b["tau"])


def test_the_l2gain_study_poses_and_motions_of_a_chain(small_chain):
    """On n joints: the motion's end poses (and seeded poses in the design's box), each
    signal on every joint, pulses along the motion and back at the paper's fractions."""
    from fjr_drake.studies.l2gain import (
        CHAIN_RANDOM_POSES,
        MOTION_PULSE_TIMES,
        _motions,
        signals_at_rest,
        study_poses,
    )

    base = _resolved(small_chain, "proposed")
    assert study_poses(base, quick=True) == [(-0.785, -2.356, 1.571), (-0.3, -1.8, 1.9)]
    poses = study_poses(base)
    assert len(poses) == 2 + CHAIN_RANDOM_POSES and all(len(p) == 3 for p in poses)
    assert poses == study_poses(base)  # seeded
    assert {s.joints[0] for s in signals_at_rest(quick=True, joints=3)} == {0, 1, 2}
    motions = _motions(base)
    assert [m[1].start for m in motions[:-1]] == pytest.approx(
        [t / 4.0 for t in MOTION_PULSE_TIMES]
    )
    assert motions[-1][0].q0 == base.trajectory.qf and motions[-1][1].joints == [0, 1, 2]


@pytest.mark.slow
def test_fjr_l2gain_on_a_chain(small_chain, tmp_path, capsys):
    """`fjr l2gain --quick` on a chain: the search on every joint, the linear norms by
    central differences, the pose plot by numbered poses."""
    argv = ["l2gain", "--scenario", str(small_chain), "--quick", "--controllers", "baseline",
            "--workers", "2", "--out", str(tmp_path)]  # fmt: skip
    assert cli.main(argv) == 0
    data = json.loads((tmp_path / "l2gain.json").read_text())
    assert len(data["poses"]) == 2 and len(data["poses"][0]) == 3
    linear = data["controllers"]["baseline"]["linear"]
    assert all(row["stable"] and math.isfinite(row["hinf_norm"]) for row in linear)
    assert "central differences" in (tmp_path / "l2gain.md").read_text()
    assert (tmp_path / "l2gain_pose.png").is_file()


def test_a_two_link_arm_takes_two_torque_limits():
    from fjr_drake.scenario.realism import RealismSpec
    from fjr_drake.scenario.scenario import Scenario

    with pytest.raises(ValueError, match="2 values on this two-link arm"):
        Scenario(realism=RealismSpec(control_period=1e-3, torque_limit=[50.0, 50.0, 50.0]))
    assert Scenario(realism=RealismSpec(control_period=1e-3, torque_limit=[50.0, 50.0]))


@pytest.mark.slow
def test_fjr_lmi_arm_solves_a_chain_again_for_another_gamma(small_chain, tmp_path, capsys):
    """--gamma other than the cached design's: solved again at that gamma."""
    out = tmp_path / "d.json"
    assert cli.main(["lmi", "--arm", str(small_chain), "--no-compare", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    out2 = tmp_path / "g.json"
    gamma = round(1.5 * data["gamma"], 3)
    assert cli.main(["lmi", "--arm", str(small_chain), "--gamma", str(gamma), "--no-compare",
                     "--out", str(out2)]) == 0  # fmt: skip
    again = json.loads(out2.read_text())
    assert again["gamma"] == pytest.approx(gamma) and again["gamma"] != data["gamma"]
    assert "solving it again with --gamma" in capsys.readouterr().out
