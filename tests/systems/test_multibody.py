"""The hand-written M, C dq and G of `model.dynamics` against Drake's MultibodyPlant."""

from __future__ import annotations

import numpy as np

from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.systems.multibody import make_multibody_plant, multibody_terms


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


def test_terms_match_multibody_plant():
    params = ArmParams()
    plant = make_multibody_plant(params)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.uniform(-6.0, 6.0, 2)
        mass, bias, grav = multibody_terms(plant, context, q, dq)
        worst = max(
            worst,
            _rel(dyn.mass_matrix(q, params), mass),
            _rel(dyn.coriolis_matrix(q, dq, params) @ dq, bias),
            _rel(dyn.gravity(q, params), grav),
        )
    assert worst < 1e-9, worst


def test_terms_match_multibody_plant_when_perturbed():
    params = ArmParams().perturbed(mass=1.2, stiffness=0.8)
    plant = make_multibody_plant(params)
    context = plant.CreateDefaultContext()
    q, dq = np.array([0.4, -1.1]), np.array([2.0, -3.0])
    mass, bias, grav = multibody_terms(plant, context, q, dq)
    assert _rel(dyn.mass_matrix(q, params), mass) < 1e-9
    assert _rel(dyn.coriolis_matrix(q, dq, params) @ dq, bias) < 1e-9
    assert _rel(dyn.gravity(q, params), grav) < 1e-9
