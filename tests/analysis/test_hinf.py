"""The H-infinity norm of linear models whose norm is known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_drake.analysis.hinf import hinf_norm, sigma_max


def test_first_order_lag_peaks_at_dc():
    a = 3.0
    norm, omega = hinf_norm(
        np.array([[-a]]), np.array([[1.0]]), np.array([[1.0]]), np.zeros((1, 1))
    )
    assert norm == pytest.approx(1.0 / a, rel=1e-12)
    assert omega == 0.0


def test_lightly_damped_resonance_is_found_between_grid_points():
    """|G| = 1 / sqrt((wn^2 - w^2)^2 + (2 zeta wn w)^2): peak 1 / (2 zeta wn^2 sqrt(1 - zeta^2))
    at w = wn sqrt(1 - 2 zeta^2); with zeta = 0.01 it is 1 % wide, narrower than the sweep's
    grid, so the refinement must find it."""
    wn, zeta = 137.0, 0.01
    A = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    B, C, D = np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))
    norm, omega = hinf_norm(A, B, C, D, points=60)
    assert norm == pytest.approx(1 / (2 * zeta * wn**2 * math.sqrt(1 - zeta**2)), rel=1e-6)
    assert omega == pytest.approx(wn * math.sqrt(1 - 2 * zeta**2), rel=1e-4)


def test_unstable_model_has_no_norm():
    norm, omega = hinf_norm(np.array([[0.5]]), np.eye(1), np.eye(1), np.zeros((1, 1)))
    assert math.isinf(norm) and math.isnan(omega)


def test_worst_direction_of_a_diagonal_model():
    A = np.diag([-1.0, -10.0])
    value, v = sigma_max(A, np.eye(2), np.eye(2), np.zeros((2, 2)), 0.0)
    assert value == pytest.approx(1.0)
    assert abs(v[0]) == pytest.approx(1.0) and abs(v[1]) < 1e-12
