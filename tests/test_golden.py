"""Golden records: `fjr paper`'s numbers and files, and the generated C, do not move.

The records in tests/golden/ were taken before the package was restructured
(issue 10). The proposed law and the baseline are the paper's reproduction:
later work adds laws beside them, and must not change these numbers.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from fjr_drake.codegen import functions
from fjr_drake.codegen.tape import compiler
from fjr_drake.laws.backstepping import BacksteppingConstants
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.diagram import load_gain

GOLDEN = Path(__file__).resolve().parent / "golden"


def _close(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def test_fjr_paper_metrics_are_the_recorded_ones(paper_runs):
    """Every row of metrics.json, every field but the wall time, as recorded."""
    _, out = paper_runs
    recorded = json.loads((GOLDEN / "paper_metrics.json").read_text())["rows"]
    golden = {r["label"]: r for r in recorded}
    rows = {r["label"]: r for r in json.loads((out / "metrics.json").read_text())}
    assert set(rows) == set(golden)
    for label, want in golden.items():
        got = rows[label]
        for key, value in want.items():
            assert _close(got[key], value), f"{label}.{key}: {got[key]!r} != recorded {value!r}"


def test_fjr_paper_writes_the_recorded_files(paper_runs):
    _, out = paper_runs
    files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    recorded = json.loads((GOLDEN / "paper_metrics.json").read_text())["files"]
    # block_diagram.png exists only where Graphviz is installed
    assert [f for f in files if f != "block_diagram.png"] == [
        f for f in recorded if f != "block_diagram.png"
    ]


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_generated_c_is_the_recorded_code():
    """The compiled libraries' names hold the SHA-256 of their C source: the same names
    mean the same code, operation by operation."""
    recorded = json.loads((GOLDEN / "compiled_digests.json").read_text())
    sc = Scenario()
    gain = load_gain(sc)
    nominal = ArmParams()
    robust = BacksteppingConstants.paper_robust_defaults(sc.backstepping)
    got = {
        "plant": functions.plant_function(),
        "proposed": functions.backstepping_function(nominal, gain, sc.backstepping, "proposed"),
        "paper_robust": functions.backstepping_function(nominal, gain, robust, "paper_robust"),
        "baseline": functions.baseline_function(nominal, sc.baseline),
        "loop_proposed": functions.loop_function("proposed", nominal, sc.backstepping, gain),
        "loop_baseline": functions.loop_function("baseline", nominal, sc.baseline, None),
    }
    for name, compiled in got.items():
        assert compiled.path.name == recorded[name], name
