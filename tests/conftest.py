"""Shared fixtures: the paper's runs are simulated once per session."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def paper_runs(tmp_path_factory):
    """Proposed and baseline on the five paper plants: {label: (result, row)}."""
    from fjr_drake.experiment import run_cases
    from fjr_drake.scenario import paper_cases

    out = tmp_path_factory.mktemp("paper")
    scenarios = paper_cases(variants=("combined",))
    rows = run_cases(scenarios, out, workers=2, progress=False)
    return {row["label"]: row for row in rows}, out
