"""Kinetic-energy terms of the reduced sail models (sailctrl.reduction.kinetic).

Truths: the mass moments summed node by node; the film-frame model's assembled mass matrix
against the Hessian of its kinetic energy taken by AD (the same mathematics, two routes),
``p = M v`` against the gradient and ``T = v M v / 2``; the unrolled Cholesky solve against
numpy."""

import casadi as ca
import numpy as np
import pytest

import sailctrl
from sailctrl.reduction.kinetic import mass_moments, moment_terms, schur_solve, skew, spd_solve


def _node_sums(m, r, Phin, eta, etad):
    rho = r + Phin @ eta
    Srr = np.einsum("i,id,ie->de", m, rho, rho)
    J = np.trace(Srr) * np.eye(3) - Srr
    A = np.einsum("i,ide,iek->dk", m, np.stack([skew(v) for v in rho]), Phin)
    return J, A, m @ rho, np.einsum("i,id->d", m, np.cross(rho, Phin @ etad))


@pytest.mark.parametrize("sparse_basis", [False, True])
def test_moment_terms_are_the_node_sums(sparse_basis):
    """J, A, S at random eta equal sum m_i rho_i rho_i^T (as an inertia), sum m_i rho_i x Phi_i
    and sum m_i rho_i; A eta_dot is the relative angular momentum sum m_i rho_i x rho_dot_i.
    A node-local basis (identity columns, as relative_equilibrium uses) keeps only the
    monomials of a node's own coordinates."""
    rng = np.random.default_rng(7)
    n, k = 9, 5
    m = rng.uniform(0.5, 2.0, n)
    r = rng.standard_normal((n, 3))
    if sparse_basis:
        Phin = np.zeros((n, 3, k))
        for j in range(k):
            Phin[j // 3 + 1, j % 3, j] = 1.0
    else:
        Phin = rng.standard_normal((n, 3, k))
    mom = mass_moments(m, r, Phin)
    eta_s = ca.SX.sym("eta", k)
    J, A, S = moment_terms(mom, eta_s)
    f = ca.Function("f", [eta_s], [J, A, S])
    for _ in range(3):
        eta, etad = rng.standard_normal(k), rng.standard_normal(k)
        Jn, An, Sn = (np.asarray(v, dtype=float) for v in f(eta))
        J0, A0, S0, h1 = _node_sums(m, r, Phin, eta, etad)
        np.testing.assert_allclose(Jn, J0, rtol=1e-12, atol=1e-12 * np.abs(J0).max())
        np.testing.assert_allclose(An, A0, rtol=1e-12, atol=1e-12 * np.abs(A0).max())
        np.testing.assert_allclose(Sn.ravel(), S0, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(An @ etad, h1, rtol=1e-11, atol=1e-12 * np.abs(h1).max())
        np.testing.assert_array_equal(Jn, Jn.T)


def test_spd_and_schur_solves_are_the_solution_of_the_system():
    """Unrolled Cholesky, and the Schur complement on a 3 + 5 split with the trailing block
    numeric: both solve M x = b (truth: M x - b) for a random SPD matrix."""
    rng = np.random.default_rng(1)
    n, n1 = 8, 3
    X = rng.standard_normal((n, n))
    Mn = X @ X.T + n * np.eye(n)
    b = rng.standard_normal(n)
    As, bs = ca.SX.sym("A", n, n), ca.SX.sym("b", n)
    x = np.asarray(ca.Function("s", [As, bs], [spd_solve(As, bs)])(Mn, b)).ravel()
    np.testing.assert_allclose(Mn @ x, b, rtol=1e-12, atol=1e-12)
    xs = schur_solve(As[:n1, :n1], As[n1:, :n1], np.linalg.inv(Mn[n1:, n1:]), bs)
    x2 = np.asarray(ca.Function("s2", [As, bs], [xs])(Mn, b)).ravel()
    np.testing.assert_allclose(Mn @ x2, b, rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module")
def film_rom(tmp_path_factory):
    from sailctrl.reduction.hub_pipeline import hub_frame_reduction
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    red = hub_frame_reduction(plant, 8, method="pod", t_train=60.0, magnitude=0.05,
                              cache=tmp_path_factory.mktemp("runs"), executor="serial",
                              progress=False)
    return red.rom


def _random_state(rom, rng):
    k = rom.k
    z = rom.z_eq.copy()
    q = rng.standard_normal(4)
    z[:4] = q / np.linalg.norm(q)
    z[4:7] += 0.02 * rng.standard_normal(3)
    z[7:10] = 0.08 * rng.standard_normal(3)
    z[10:10 + k] = 0.05 * rng.standard_normal(k)
    z[10 + k:] = 0.01 * rng.standard_normal(3 + k)
    return z


def test_accelerations_keep_eulers_equation_for_the_body_angular_momentum(film_rom):
    """The accelerations (Schur solve with the assembled mass matrix) obey Euler's equation
    dh/dt = -omega x h + tau for the body-axes angular momentum h = dT/domega, which every
    velocity's acceleration enters (truth: d h/dt = (dh/dz) z_dot by AD of the model's own
    momentum function), at random states and torques, to 1e-10 of the terms' size."""
    rom = film_rom
    zs = ca.SX.sym("z", rom.nstates)
    dh = ca.Function("dh", [zs], [ca.jacobian(rom.body_momentum_function(zs), zs)])
    rng = np.random.default_rng(11)
    for _ in range(4):
        z = _random_state(rom, rng)
        tau = 0.1 * rng.standard_normal(3)
        zdot = np.asarray(rom.dynamics(0.0, z, tau), dtype=float).ravel()
        h = rom.body_angular_momentum(z)
        lhs = np.asarray(dh(z), dtype=float) @ zdot
        rhs = -np.cross(z[4:7], h) + tau
        assert np.max(np.abs(lhs - rhs)) <= 1e-10 * max(np.max(np.abs(rhs)), 1e-3)


def test_assembled_film_mass_matrix_is_the_hessian_of_the_kinetic_energy(film_rom):
    """At random states (film turned up to 9 deg, shapes, rates): the assembled mass matrix
    equals d^2 T / dv^2 by AD of the model's own kinetic energy, to 1e-12 of its largest
    entry; it is symmetric positive definite, ``v M v / 2 = T`` (T is quadratic in v) and
    ``(M v)[:3]`` is the body angular momentum dT/domega."""
    rom = film_rom
    k = rom.k
    zs = ca.SX.sym("z", rom.nstates)
    vidx = list(range(4, 7)) + list(range(10 + k, rom.nstates))
    # T as a function of the velocities with the rest held: substitute v into z
    vsym = ca.SX.sym("v", len(vidx))
    zv = ca.vertcat(*[vsym[vidx.index(i)] if i in vidx else zs[i] for i in range(rom.nstates)])
    T = rom._T(zv)
    hess = ca.Function("h", [zs, vsym], [ca.hessian(T, vsym)[0]])
    rng = np.random.default_rng(5)
    for _ in range(4):
        z = _random_state(rom, rng)
        M = rom.mass_matrix(z)
        H = np.asarray(hess(z, z[vidx]), dtype=float)
        scale = np.abs(H).max()
        assert np.abs(M - H).max() <= 1e-12 * scale
        np.testing.assert_allclose(M, M.T, atol=1e-13 * scale)
        assert np.linalg.eigvalsh(M).min() > 0
        vv = z[vidx]
        assert 0.5 * vv @ M @ vv == pytest.approx(rom.kinetic_energy(z), rel=1e-12)
        np.testing.assert_allclose((M @ vv)[:3], rom.body_angular_momentum(z), rtol=1e-11)
    assert M.shape == (6 + k, 6 + k)


def test_mass_matrix_names_a_wrong_state(film_rom):
    from sailctrl.errors import ShapeError
    with pytest.raises(ShapeError, match="z must be one state"):
        film_rom.mass_matrix(np.zeros(3))
