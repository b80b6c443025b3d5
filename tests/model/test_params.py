"""`ArmParams`: validation, perturbation, the nominal values."""

from __future__ import annotations

import pytest

from fjr_drake.model.params import PARAM_FIELDS, ArmParams


@pytest.mark.parametrize("name", PARAM_FIELDS)
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_invalid_fields_raise(name, bad):
    if name in ("b1", "b2") and bad == 0.0:
        ArmParams(**{name: bad})  # zero damping is allowed
        return
    with pytest.raises(ValueError, match=name):
        ArmParams(**{name: bad})


def test_perturbed_scales_the_right_fields():
    nominal = ArmParams()
    p = nominal.perturbed(mass=1.2, stiffness=0.8)
    assert p.m1 == pytest.approx(1.2 * nominal.m1)
    assert p.I2 == pytest.approx(1.2 * nominal.I2)
    assert p.k1 == pytest.approx(0.8 * nominal.k1)
    assert (p.l1, p.J1, p.b1, p.g) == (nominal.l1, nominal.J1, nominal.b1, nominal.g)
    with pytest.raises(ValueError, match="mass"):
        nominal.perturbed(mass=-1.0)


def test_nominal_values_follow_table_one_and_notes():
    p = ArmParams()
    assert (p.m1, p.m2, p.k1, p.k2) == (6.0, 4.0, 1500.0, 1200.0)
    assert p.I1 == pytest.approx(p.m1 * p.l1**2 / 12)
    assert ArmParams.from_vector(p.to_vector()) == p
