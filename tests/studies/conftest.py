"""Fixtures of the sweep tests."""

from pathlib import Path

import pytest
from sweep_common import SHORT_YAML


@pytest.fixture(scope="module")
def short_yaml(tmp_path_factory) -> Path:
    """The short base scenario (`sweep_common.SHORT_YAML`) as a file."""
    path = tmp_path_factory.mktemp("scenario") / "short.yaml"
    path.write_text(SHORT_YAML)
    return path
