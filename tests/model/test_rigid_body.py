"""The chain's rigid-body passes (`model.rigid_body`) against independent computations:
Drake's MultibodyPlant built from the same numbers, the paper's closed forms, finite
differences of M (the Christoffel symbols), and the same passes on Jets, the tracer and
batches."""

from __future__ import annotations

import numpy as np
import pytest
from chain_models import paper_arm_chain, random_chain

from fjr_drake.codegen.tape import Tape, compile_tape, compiler
from fjr_drake.model import dynamics as dyn
from fjr_drake.model import rigid_body as rb
from fjr_drake.model.chain import ChainParams
from fjr_drake.model.jet import deriv1, deriv2, jet_array, value
from fjr_drake.model.params import ArmParams


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.fixture(scope="module", params=[("random", 7, 1), ("z", 6, 2), ("random", 3, 3)])
def chain_and_plant(request):
    axes, n, seed = request.param
    return random_chain(n, seed=seed, axes=axes)


def test_m_c_dq_and_g_match_multibody_plant(chain_and_plant):
    chain, plant, _ = chain_and_plant
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(10)
    for _ in range(30):
        q, dq = rng.uniform(-np.pi, np.pi, chain.n), rng.uniform(-4.0, 4.0, chain.n)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, dq)
        assert _rel(rb.mass_matrix(q, chain), plant.CalcMassMatrix(context)) < 1e-10
        C = rb.coriolis_matrix(q, dq, chain).astype(float)
        assert _rel(C @ dq, plant.CalcBiasTerm(context)) < 1e-10
        assert _rel(rb.gravity(q, chain), -plant.CalcGravityGeneralizedForces(context)) < 1e-10
        # M a + C v + G in one pass, and the momentum terms M dq and C^T dq
        v, a = rng.normal(size=chain.n), rng.normal(size=chain.n)
        M = plant.CalcMassMatrix(context)
        want = M @ a + C @ v - plant.CalcGravityGeneralizedForces(context)
        assert _rel(rb.inverse_dynamics(q, dq, v, a, chain), want) < 1e-10
        p_dq, ct_dq = rb.momentum_terms(q, dq, chain)
        assert _rel(p_dq, M @ dq) < 1e-10 and _rel(ct_dq, C.T @ dq) < 1e-10


def test_c_is_the_christoffel_factorisation(chain_and_plant):
    """C_ij = sum_k Gamma_ijk dq_k with Gamma from central differences of M, and the two
    properties that define it: dM/dt = C + C^T and C(q, dq) v = C(q, v) dq."""
    chain, _, _ = chain_and_plant
    rng = np.random.default_rng(11)
    n, h = chain.n, 1e-6
    for _ in range(5):
        q, dq, v = rng.uniform(-np.pi, np.pi, n), rng.normal(size=n), rng.normal(size=n)
        dM = np.array(
            [
                (rb.mass_matrix(q + h * e, chain) - rb.mass_matrix(q - h * e, chain)).astype(float)
                / (2 * h)
                for e in np.eye(n)
            ]
        )  # dM[k] = dM/dq_k
        # Gamma_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2
        gamma = 0.5 * (np.einsum("kij->ijk", dM) + np.einsum("jik->ijk", dM) - dM)
        C_fd = np.einsum("ijk,k->ij", gamma, dq)
        C = rb.coriolis_matrix(q, dq, chain).astype(float)
        assert _rel(C, C_fd) < 1e-7
        M_dot = np.einsum("kij,k->ij", dM, dq)
        assert _rel(C + C.T, M_dot) < 1e-7
        assert _rel(C @ v, rb.coriolis_matrix(q, v, chain).astype(float) @ dq) < 1e-12


def test_the_paper_arm_as_a_chain_has_the_closed_forms():
    """The same arm by the closed forms of docs/paper.md and by the chain's passes."""
    p = ArmParams(m1=5.0, m2=3.0, l1=0.4, lc1=0.25, lc2=0.1, I1=0.07, I2=0.02)
    chain = paper_arm_chain(p)
    rng = np.random.default_rng(12)
    for _ in range(50):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5, 5, 2)
        assert _rel(dyn.mass_matrix(q, chain), dyn.mass_matrix(q, p)) < 1e-13
        assert _rel(dyn.coriolis_matrix(q, dq, chain), dyn.coriolis_matrix(q, dq, p)) < 1e-12
        assert _rel(dyn.gravity(q, chain), dyn.gravity(q, p)) < 1e-13
        u_chain = float(dyn.potential_energy(q, chain))
        u_paper = float(dyn.potential_energy(q, p))
        assert abs(u_chain - u_paper) < 1e-12 * (1 + abs(u_paper))
        x = np.concatenate([q, rng.normal(size=2) * 0.1 + q, dq, rng.normal(size=2)])
        tau = rng.normal(size=2)
        assert _rel(dyn.state_derivative(x, tau, chain), dyn.state_derivative(x, tau, p)) < 1e-12


def test_gravity_is_the_gradient_of_the_potential(chain_and_plant):
    chain, _, _ = chain_and_plant
    rng = np.random.default_rng(13)
    q, h = rng.uniform(-np.pi, np.pi, chain.n), 1e-6
    grad = [
        (
            float(rb.potential_energy(q + h * e, chain))
            - float(rb.potential_energy(q - h * e, chain))
        )
        / (2 * h)
        for e in np.eye(chain.n)
    ]
    assert _rel(rb.gravity(q, chain), grad) < 1e-7


def test_jets_carry_the_time_derivatives_of_the_inverse_dynamics(chain_and_plant):
    """d/dt and d2/dt2 of M a + C v + G along a smooth path, against finite differences."""
    chain, _, _ = chain_and_plant
    n = chain.n
    rng = np.random.default_rng(14)
    c = rng.normal(size=(4, n))

    def path(t):  # q(t), and v(t), a(t) along it (any smooth functions will do)
        q = c[0] + c[1] * t + 0.5 * c[2] * t**2 + np.sin(c[3] * t)
        dq = c[1] + c[2] * t + c[3] * np.cos(c[3] * t)
        ddq = c[2] - c[3] ** 2 * np.sin(c[3] * t)
        d3q = -(c[3] ** 3) * np.cos(c[3] * t)
        return q, dq, ddq, d3q

    def tau_at(t):
        q, dq, ddq, _ = path(t)
        return rb.inverse_dynamics(q, dq, 0.5 * dq + 1.0, ddq, chain).astype(float)

    t0, h = 0.3, 1e-4
    q, dq, ddq, d3q = path(t0)
    jets = rb.inverse_dynamics(
        jet_array(q, dq, ddq),
        jet_array(dq, ddq, d3q),
        jet_array(0.5 * dq + 1.0, 0.5 * ddq, 0.5 * d3q),
        jet_array(ddq, d3q, np.zeros(n)),
        chain,
    )
    d1 = (tau_at(t0 + h) - tau_at(t0 - h)) / (2 * h)
    d2 = (tau_at(t0 + h) - 2 * tau_at(t0) + tau_at(t0 - h)) / h**2
    assert _rel(value(jets), tau_at(t0)) < 1e-13
    assert _rel(deriv1(jets), d1) < 1e-6
    # d4 of the path is not zero, so d2 from a jet with dda = 0 differs by M d4q; remove it
    d4q = c[3] ** 4 * np.sin(c[3] * t0)
    d2_jet = deriv2(jets).astype(float) + rb.mass_matrix(q, chain).astype(float) @ d4q
    assert _rel(d2_jet, d2) < 1e-4


def test_a_batch_of_states_is_evaluated_at_once(chain_and_plant):
    chain, _, _ = chain_and_plant
    rng = np.random.default_rng(15)
    q, dq = rng.uniform(-3, 3, (chain.n, 5)), rng.normal(size=(chain.n, 5))
    M = rb.mass_matrix(q, chain)
    tau = rb.inverse_dynamics(q, dq, dq, dq, chain)
    for k in range(5):
        np.testing.assert_allclose(
            np.asarray(M[..., k], float), rb.mass_matrix(q[:, k], chain).astype(float), rtol=1e-14
        )
        np.testing.assert_allclose(
            tau[:, k],
            rb.inverse_dynamics(q[:, k], dq[:, k], dq[:, k], dq[:, k], chain).astype(float),
            rtol=1e-13,
        )


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_traced_inverse_dynamics_is_the_python_arithmetic(chain_and_plant):
    chain, _, _ = chain_and_plant
    n = chain.n
    tape = Tape()
    q, dq, v, a = (tape.inputs(n) for _ in range(4))
    f = compile_tape(tape, rb.inverse_dynamics(q, dq, v, a, chain), "fjr_test_rnea")
    rng = np.random.default_rng(16)
    args = rng.normal(size=(4, n))
    np.testing.assert_allclose(
        f(args.ravel()), rb.inverse_dynamics(*args, chain).astype(float), rtol=1e-13, atol=1e-12
    )


def test_the_parameter_vector_round_trips_and_scales_with_the_mass():
    chain, _, _ = random_chain(5, seed=4)
    back = ChainParams.from_vector(chain.structure, chain.to_vector())
    np.testing.assert_allclose(back.to_vector(), chain.to_vector(), rtol=1e-12)
    np.testing.assert_allclose(back.inertia, chain.inertia, rtol=1e-10, atol=1e-14)
    heavy = chain.perturbed(mass=1.2, stiffness=0.8)
    q = np.linspace(-1, 1, 5)
    np.testing.assert_allclose(
        rb.mass_matrix(q, heavy).astype(float),
        1.2 * rb.mass_matrix(q, chain).astype(float),
        rtol=1e-13,
    )
    np.testing.assert_allclose(heavy.stiffness, 0.8 * chain.stiffness)
    with pytest.raises(ValueError, match="stiffness must be > 0"):
        ChainParams(
            chain.structure,
            chain.mass,
            chain.com,
            chain.inertia,
            -chain.stiffness,
            chain.motor_inertia,
            chain.damping,
        )
