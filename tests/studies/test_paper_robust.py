"""III.C as written (controller "paper_robust"): a point that diverges and one that runs
(docs/paper_robust.md), each with its reason."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.laws.backstepping import BacksteppingConstants, backstepping_torque
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import PAPER_CASES, Scenario
from fjr_drake.sim.diagram import load_gain
from fjr_drake.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]


def _study_module():
    spec = importlib.util.spec_from_file_location(
        "paper_robust_study", ROOT / "scripts" / "paper_robust_study.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _norm(v):
    return np.sqrt(v[0] ** 2 + v[1] ** 2)


def test_old_constants_diverge_because_rho2_does_not_bound_du_f2(diverging):
    """k3 = 10 leaves rho2 ~ k1 ||theta - q|| (the spring term alone), so d/dt u_f2 of the
    switching u_f2 is not dominated: it reaches the thousands within 35 ms and e2 escapes."""
    sc = Scenario(controller="paper_robust", t_end=0.3, backstepping=diverging, engine="fused")
    run = simulate(sc)
    assert not run.ok and run.error.startswith("diverged at t = ")
    assert float(run.error.split("=")[1].split()[0]) < 0.1
    # On the nominal plant before the pulse, the controller's jets give the exact d/dt u_f2.
    _, diag = backstepping_torque(
        run.x, run.reference, ArmParams(), load_gain(sc), diverging, "paper_robust"
    )
    q, theta, dq, _ = dyn.split_state(run.x)
    e2 = _norm(diag.e2)
    rho2 = (
        diverging.c22 * e2
        + diverging.k1 * _norm(theta - q)
        + diverging.k2 * (dq[0] ** 2 + dq[1] ** 2)
        + diverging.k3
    )
    du_f2 = _norm(diag.du_f2)
    exceeded = run.t[du_f2 > rho2]
    assert exceeded.size and exceeded[0] < 0.025  # rho2 stops bounding d/dt u_f2
    early = run.t <= 0.035
    assert np.any((du_f2 > 1e3) & (du_f2 > 2.0 * rho2) & early)


@pytest.mark.parametrize("case", ["nominal", "mass_m20"])
def test_defaults_settle_without_oscillation_and_bound_delta2(case):
    c = BacksteppingConstants.paper_robust_defaults()
    sc = Scenario(
        controller="paper_robust",
        name=case,
        plant=PAPER_CASES[case],
        backstepping=c,
        engine="fused",
    )
    run = simulate(sc)
    assert run.ok, run.error
    row = evaluate(run)
    assert row["oscillations"] == 0
    assert row["recovery_time"] <= 0.3
    assert row["final_error"] <= 0.01
    # The documented miss: J (k1 ||theta - q|| + k3 + c22 ||e2||) during the pulse > 300 N m.
    assert 300.0 < row["peak_torque"] < 800.0
    # rho1 and rho2 dominate Delta1 and Delta2 of (20) outside the pulse window, margin 1.25.
    study = _study_module()
    terms = study.bound_terms(run, load_gain(sc), c)
    outside = ~study.windows(terms["t"])["pulse"]
    assert np.max(terms["r1"][outside]) <= 0.8
    assert np.max(terms["r2"][outside]) <= 0.8


def test_study_script_quick(tmp_path, run_python):
    run_python("scripts/paper_robust_study.py", "--quick", "--no-engine-check", "--out", tmp_path)
    data = json.loads((tmp_path / "paper_robust_study.json").read_text())
    diverging, running = data["points"]
    assert all(r["status"] == "diverged" for r in diverging["cases"])
    assert all(r["status"] == "settled" for r in running["cases"])
    defaults = BacksteppingConstants.paper_robust_defaults()
    assert data["selected"] == {k: getattr(defaults, k) for k in ("c22", "k3", "eps1", "eps2")}
    assert (tmp_path / "paper_robust_study.md").exists()
    assert (tmp_path / "paper_robust_study.png").stat().st_size > 10_000
