"""`fjr export`: the sampled controller as standalone C99. It compiles with the strict
flags, a C program replays the inputs of a logged sampled run through it and gives the
logged torques, and the simulation runs it in the loop with the same result."""

from __future__ import annotations

import re
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fjr_drake.cli.main import main
from fjr_drake.codegen.export import STRICT_FLAGS, load_exported, write_controller
from fjr_drake.codegen.tape import compiler
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.scenario import PAPER_CASES, Scenario
from fjr_drake.scenario.signals import DisturbanceSpec
from fjr_drake.sim.diagram import discrete_law
from fjr_drake.sim.simulate import simulate

pytestmark = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")

#: A short sampled run with the pulse inside it (0.6 s, the pulse at 0.4 s), on a
#: perturbed plant, with the sensors of a drive and a torque limit that the pulse reaches
#: (above the 26.5 N m that holds the first link at the start).
RUN = Scenario(
    plant=PAPER_CASES["stiffness_m20"],
    t_end=0.6,
    disturbance=DisturbanceSpec(start=0.4),
    seed=3,
)
MODES = {
    "drive": RealismSpec.realistic_drive(1e-3, torque_limit=[40.0, 40.0]),
    "sensors": RealismSpec.realistic_sensors(5e-4, torque_limit=[45.0, 30.0]),
}

HARNESS = r"""
#include <stdio.h>
#include "NAME.h"

/* reads n, then n rows of y (N_Y) and ref (N_REF); prints each sample's torque */
int main(int argc, char **argv)
{
    double y[UP_N_Y], ref[UP_N_REF], w[UP_N_W], tau[UP_N_TAU];
    int n = 0, k, i;
    FILE *in = argc > 1 ? fopen(argv[1], "r") : NULL;
    if (in == NULL || fscanf(in, "%d", &n) != 1) return 2;
    for (k = 0; k < n; ++k) {
        for (i = 0; i < UP_N_Y; ++i) if (fscanf(in, "%lf", &y[i]) != 1) return 3;
        for (i = 0; i < UP_N_REF; ++i) if (fscanf(in, "%lf", &ref[i]) != 1) return 3;
        if (k == 0) NAME_init(y, ref, w);
        NAME_step(y, ref, w, tau, w);
        for (i = 0; i < UP_N_TAU; ++i) printf("%.17g%c", tau[i], i + 1 < UP_N_TAU ? ' ' : '\n');
    }
    fclose(in);
    return 0;
}
"""


def _export(scenario: Scenario, out: Path, name: str = "drive_law"):
    law = discrete_law(scenario)
    header, source = write_controller(law, out, name)
    return law, header, source


def _replay_in_c(out: Path, name: str, law, samples: dict) -> np.ndarray:
    """Compile the exported source with a C harness (the strict flags) and replay the
    logged samples' inputs through it: the torques it computes, one row per sample."""
    harness = out / "replay.c"
    harness.write_text(HARNESS.replace("NAME", name).replace("UP", name.upper()))
    exe = out / "replay"
    cc = compiler()
    build = subprocess.run(
        [
            cc,
            *STRICT_FLAGS,
            f"-I{out}",
            str(out / f"{name}.c"),
            str(harness),
            "-o",
            str(exe),
            "-lm",
        ],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    ny = samples["y"].shape[0] if law.sampling.speed == "sensor" else 4
    rows = np.vstack([samples["y"][:ny], samples["reference"]]).T
    data = out / "inputs.txt"
    data.write_text(f"{len(rows)}\n" + "\n".join(" ".join(repr(float(v)) for v in r) for r in rows))
    done = subprocess.run([str(exe), str(data)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return np.array([[float(v) for v in line.split()] for line in done.stdout.splitlines()]).T


@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("controller", ["improved", "proposed", "baseline"])
def test_the_exported_c_replays_a_logged_run(tmp_path, controller, mode):
    """The inputs a sampled run logged (its measurements and references at the samples),
    through the exported C in a C program: the logged torques to 1e-9 relative."""
    sc = replace(RUN, controller=controller, realism=MODES[mode])
    if controller == "proposed":  # the paper's law needs 2 kHz (it diverges at 1 kHz)
        sc = replace(sc, realism=replace(sc.realism, control_period=5e-4, delay_samples=0))
    run = simulate(sc)
    assert run.ok, run.error
    law, _, _ = _export(sc, tmp_path)
    tau = _replay_in_c(tmp_path, "drive_law", law, run.samples)
    logged = run.samples["u"]
    assert tau.shape == logged.shape
    np.testing.assert_allclose(tau, logged, rtol=1e-9, atol=1e-9 * np.max(np.abs(logged)))
    limit = np.array(sc.realism.torque_limit)
    if controller != "proposed":
        assert np.any(np.abs(logged) == limit[:, None])  # the limit acts: inside the law


@pytest.mark.parametrize("controller", ["improved", "baseline"])
def test_the_simulation_runs_the_exported_code_in_the_loop(tmp_path, controller):
    """Software in the loop: the same scenario with the exported library as the
    controller's step gives the run of the traced step."""
    sc = replace(RUN, controller=controller, realism=MODES["drive"])
    law, _, _ = _export(sc, tmp_path)
    exported = load_exported(tmp_path, law, "drive_law")
    sil, own = simulate(sc, step=exported), simulate(sc, step="compiled")
    assert sil.ok and own.ok
    np.testing.assert_allclose(sil.samples["u"], own.samples["u"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sil.x, own.x, rtol=1e-12, atol=1e-12)


def test_the_files_are_standalone(tmp_path):
    sc = replace(RUN, controller="improved", realism=MODES["drive"])
    _, header, source = _export(sc, tmp_path, "arm")
    for path in (header, source):
        text = path.read_text()
        includes = re.findall(r"#include\s*(\S+)", text)
        assert set(includes) <= {"<math.h>", '"arm.h"'}, includes
        assert not re.search(r"\b(malloc|calloc|realloc|free|static)\b", text)
    assert "void arm_step(" in source.read_text() and "#define ARM_N_W" in header.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm.c", "arm.h"]


def test_fjr_export_writes_the_two_files_and_checks_them(tmp_path, capsys):
    scenario = tmp_path / "drive.yaml"
    scenario.write_text(
        "controller: improved\nrealism:\n  control_period: 1.0e-3\n  speed: difference\n"
        "  speed_filter: 500.0\n  delay_samples: 1\n  torque_limit: [150.0, 150.0]\n"
    )
    out = tmp_path / "c"
    assert main(["export", "--scenario", str(scenario), "--out", str(out), "--check"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["fjr_controller.c", "fjr_controller.h"]
    text = capsys.readouterr().out
    assert "compiles with" in text and "-Werror" in text
    header = (out / "fjr_controller.h").read_text()
    assert "speeds: difference (filter cutoff 500 1/s); delay: 1 sample(s)" in header


def test_fjr_export_refuses_a_continuous_scenario_in_one_line(tmp_path, capsys):
    scenario = tmp_path / "continuous.yaml"
    scenario.write_text("controller: improved\n")
    assert main(["export", "--scenario", str(scenario), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "realism.control_period" in err
    bad = ["export", "--scenario", str(scenario), "--out", str(tmp_path), "--name", "1x"]
    scenario.write_text("realism:\n  control_period: 1.0e-3\n")
    assert main(bad) == 2
    assert "--name must be a C identifier" in capsys.readouterr().err


def test_fjr_run_sil_runs_the_exported_files(tmp_path):
    """`fjr run --sil DIR`: the same logs with the files `fjr export` wrote."""
    scenario = tmp_path / "drive.yaml"
    scenario.write_text(
        "controller: baseline\nt_end: 0.3\nrealism:\n  control_period: 1.0e-3\n"
        "  speed: difference\n  delay_samples: 1\n"
    )
    assert main(["export", "--scenario", str(scenario), "--out", str(tmp_path / "c")]) == 0
    args = ["run", "--scenario", str(scenario)]
    assert main([*args, "--out", str(tmp_path / "sil"), "--sil", str(tmp_path / "c")]) == 0
    assert main([*args, "--out", str(tmp_path / "own")]) == 0
    logs = [np.load(tmp_path / d / "runs" / "baseline_nominal.npz") for d in ("sil", "own")]
    for key in ("x", "tau", "sample_u"):
        np.testing.assert_array_equal(logs[0][key], logs[1][key])
    assert main([*args, "--out", str(tmp_path / "x"), "--sil", str(tmp_path)]) == 2
