"""The period rule (design.period): from a sampling period to the improved law's numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_drake.design.period import (
    MIN_DESIGN_PERIOD,
    PERIOD_MARGIN,
    design_period,
    improved_design,
    improved_gains,
    period_design_spec,
    s_loop_modes,
    s_loop_rates,
)
from fjr_drake.laws.improved import ImprovedConstants


def test_continuous_and_1khz_are_the_same_law():
    a, b = improved_gains(), improved_gains(control_period=1e-3)
    assert a == b
    assert design_period(0.0) == MIN_DESIGN_PERIOD == a.design_period
    assert a.omega_max == pytest.approx(PERIOD_MARGIN / 1e-3)
    assert a.alpha1 == a.alpha2 == a.k_filter == a.k_release == pytest.approx(300.0)
    assert a.lam == pytest.approx((20.0, 20.0)) and a.k_onset == pytest.approx(20.0)
    assert 1.0 / a.compression == pytest.approx(250.0)
    # faster than 1 kHz is designed for 1 kHz; slower lowers every rate
    assert improved_gains(control_period=1e-4) == a
    slow = improved_gains(control_period=2e-3)
    assert slow.alpha1 == pytest.approx(150.0) and slow.lam[0] < a.lam[0]
    # the scenario's improved.period overrides its control period
    assert improved_gains(ImprovedConstants(period=2e-3), 1e-3) == slow
    with pytest.raises(ValueError, match="design period"):
        design_period(-1.0)


@pytest.mark.parametrize("period", [1e-3, 2e-3])
def test_the_state_weight_gives_the_slow_mode_and_the_cap_holds(period):
    """h is the smallest weight whose compressed slow s-loop mode at q2 = pi/2 reaches
    rho Lambda; every compressed mode stays below 1/c, over the whole q2 range."""
    c = ImprovedConstants()
    g = improved_gains(control_period=period)
    design = improved_design(g)
    slow = s_loop_modes(design.P, c.operating_q2, design.spec, g.compression)[0]
    assert slow >= c.rho * g.lam[0] * (1 - 1e-9)
    assert slow <= c.rho * g.lam[0] * 1.01  # the smallest such h: not far above the target
    # The compressed s-loop (the law's own `s_loop_modes`), over the whole q2 range, lies
    # inside the zero-order hold's stability region (a mode w held for T_d: z = 1 - w T_d,
    # stable for w T_d < 2), 8x inside it; the design's own rates do not: the compression is
    # what keeps the sampled loop stable.
    td = g.design_period
    compressed = max(
        s_loop_modes(design.P, q2, design.spec, g.compression).max()
        for q2 in np.linspace(-np.pi, np.pi, 73)
    )
    assert compressed * td <= PERIOD_MARGIN * c.s_loop_ratio * (1 + 1e-9)
    assert PERIOD_MARGIN * c.s_loop_ratio <= 2.0 / 8
    assert s_loop_rates(design.P, design.spec).max() * td > 2.0
    assert design.gamma == 2.0 and design.certificate.max_vertex_eig < 0


def test_fjr_lmi_period_spec_is_the_rule():
    spec = period_design_spec(1e-3)
    h = improved_gains().state_weight
    assert spec.H_matrix[0, 0] == pytest.approx(h) and spec.D_matrix[2, 0] == 1000.0
    assert math.isclose(h, 29.95, rel_tol=1e-2)
