"""Second-order jets: each rule against finite differences."""

from __future__ import annotations

import pytest

from fjr_drake.model import dynamics as dyn
from fjr_drake.model.jet import Jet


def test_jet_rules_match_finite_differences():
    def f(t):
        return dyn.sin(t) * t**3 / (1.0 + t * t) + dyn.sqrt(t) * dyn.cos(2.0 * t)

    j = f(Jet(0.7, 1.0, 0.0))
    h = 1e-4
    assert j.v == pytest.approx(f(0.7))
    assert j.d1 == pytest.approx((f(0.7 + h) - f(0.7 - h)) / (2 * h), rel=1e-7)
    assert j.d2 == pytest.approx((f(0.7 + h) - 2 * f(0.7) + f(0.7 - h)) / h**2, rel=1e-5)
