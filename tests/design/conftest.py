"""Helpers of the design tests."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def max_eig():
    """The largest eigenvalue of a symmetric matrix or of a stack of them."""
    return lambda X: float(np.linalg.eigvalsh(X)[..., -1].max())
