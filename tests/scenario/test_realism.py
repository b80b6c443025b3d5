"""The realism spec and its pure sensor models."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from fjr_drake.scenario.realism import (
    ENCODER_COUNTS,
    noise_table,
    quantize_angles,
    sample_index,
)
from fjr_drake.scenario.scenario import load_scenario


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("realism:\n  control_period: -1e-3\n", "realism.control_period"),
        ("realism:\n  torque_limit: [10.0]\n", "realism.torque_limit"),
        ("realism:\n  torque_limit: [10.0, -1.0]\n", "realism.torque_limit"),
        ("realism:\n  encoder_resolution: -1.0\n  control_period: 1e-3\n", "encoder_resolution"),
        ("realism:\n  speed_noise_std: .nan\n  control_period: 1e-3\n", "speed_noise_std"),
        ("realism:\n  angle_noise_std: 1e-5\n", "control_period > 0"),
        ("realism:\n  control_period: 5.0\n", "realism.control_period"),
        ("realism:\n  contol_period: 1e-3\n", "contol_period"),
        ("engine: fused\nrealism:\n  control_period: 1e-3\n", "fused"),
        ("realism:\n  control_period: 1e-3\n  speed: encoder\n", "realism.speed"),
        ("realism:\n  control_period: 1e-3\n  delay_samples: 2\n", "realism.delay_samples"),
        ("realism:\n  speed: difference\n", "control_period > 0"),
        ("realism:\n  delay_samples: 1\n", "control_period > 0"),
        (
            "realism:\n  control_period: 1e-3\n  speed: difference\n  speed_filter: -1.0\n",
            "realism.speed_filter",
        ),
        ("realism:\n  control_period: 1e-3\n  speed_filter: 500.0\n", "speed: difference"),
        (
            "realism:\n  control_period: 1e-3\n  speed: difference\n  speed_noise_std: 1e-3\n",
            "realism.speed_noise_std has no effect",
        ),
    ],
)
def test_bad_realism_values_are_rejected_by_key(tmp_path, text, key):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=re.escape(key)):
        load_scenario(path)


def test_realism_loads_from_yaml(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(
        "seed: 7\nrealism:\n  control_period: 2.0e-3\n  torque_limit: [80.0, .inf]\n"
        "  encoder_resolution: 4.79e-5\n  angle_noise_std: 1.0e-5\n  speed_noise_std: 1.0e-3\n"
    )
    sc = load_scenario(path)
    assert sc.seed == 7
    assert sc.realism.control_period == 2e-3
    assert sc.realism.torque_limit == [80.0, math.inf]
    assert sc.realism.enabled and sc.realism.sensors and sc.realism.limited


def test_a_drive_loads_from_yaml(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(
        "realism:\n  control_period: 1.0e-3\n  speed: difference\n  speed_filter: 500.0\n"
        "  delay_samples: 1\n"
    )
    sampling = load_scenario(path).realism.sampling()
    assert (sampling.period, sampling.speed, sampling.delay_samples) == (1e-3, "difference", 1)
    assert sampling.filter_gain == pytest.approx(1.0 - math.exp(-0.5))


def test_quantize_angles_rounds_the_angles_only():
    res = 0.1
    x = np.array([0.04, 0.06, -0.14, 0.25001, 0.04, 0.06, -0.14, 0.25])
    y = quantize_angles(x, res)
    np.testing.assert_allclose(y[:4], [0.0, 0.1, -0.1, 0.3], atol=1e-15)
    np.testing.assert_array_equal(y[4:], x[4:])
    np.testing.assert_array_equal(quantize_angles(x, 0.0), x)
    assert 2 * np.pi / ENCODER_COUNTS == pytest.approx(4.79e-5, rel=1e-3)


def test_noise_table_is_seeded_and_scaled():
    std = np.repeat([1e-5, 1e-3], 4)
    a, b = noise_table(3, 20000, std), noise_table(3, 20000, std)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, noise_table(4, 20000, std))
    np.testing.assert_allclose(a.std(axis=0), std, rtol=0.03)
    np.testing.assert_allclose(a.mean(axis=0), 0.0, atol=3 * 0.03 * std.max())


def test_sample_index_is_robust_to_event_time_rounding():
    period = 1.0 / 1500.0
    for k in (0, 1, 7, 1499, 5999):
        assert sample_index(k * period, period) == k
        assert sample_index(k * period + 0.5 * period, period) == k
        assert sample_index((k + 1) * period - 1e-3 * period, period) == k
