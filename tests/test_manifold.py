"""Quadratic manifolds of the film-frame reduced models (issue 5, session 20).

Truths: a planted quadratic map recovered from synthetic +- pairs; the finite-element
structure's kinetic energy, angular momentum and internal forces on reconstructed states
(coarse mesh, 249 DOF).  Conservation of energy and angular momentum without damping on a
quadratic manifold: ``tests/test_film_frame.py``,
``test_undamped_model_keeps_energy_and_angular_momentum``.
"""

import casadi as ca
import numpy as np
import pytest

import sailctrl
from sailctrl.errors import ModelFileError, ParameterError, ShapeError
from sailctrl.reduction.film_frame import FilmFrameModel
from sailctrl.reduction.manifold import (fit_quadratic_manifold, quadratic_jacobian,
                                         quadratic_monomials)
from test_film_frame import (_eq, _generalized_force, _in_plane_quadratic, _mixed_basis,
                             _shapes, _state, flexible_jacobian)


def test_monomials_and_their_jacobian():
    """``q(eta)``: the products ``eta_j eta_l`` (j <= l) in numpy and CasADi alike; its
    Jacobian against central differences."""
    rng = np.random.default_rng(0)
    eta = rng.standard_normal(4)
    q = quadratic_monomials(eta)
    assert q.shape == (10,)
    ju, lu = np.triu_indices(4)
    np.testing.assert_allclose(q, eta[ju] * eta[lu], rtol=1e-15)
    e = ca.SX.sym("e", 4)
    qs = ca.Function("q", [e], [quadratic_monomials(e), ca.jacobian(quadratic_monomials(e), e)])
    qv, Jv = qs(eta)
    np.testing.assert_allclose(np.asarray(qv).ravel(), q, rtol=1e-15)
    np.testing.assert_allclose(np.asarray(Jv), quadratic_jacobian(eta), rtol=1e-15)
    h = 1e-6
    fd = np.column_stack([(quadratic_monomials(eta + h * d) - quadratic_monomials(eta - h * d))
                          / (2 * h) for d in np.eye(4)])
    np.testing.assert_allclose(quadratic_jacobian(eta), fd, atol=1e-9)


def _planted(rng, ndof=60, k=3):
    mq = rng.uniform(0.5, 2.0, ndof)
    Phi, _ = np.linalg.qr(rng.standard_normal((ndof, k)) * np.sqrt(mq)[:, None])
    Phi = Phi / np.sqrt(mq)[:, None]                             # Phi^T M Phi = I
    Psi = rng.standard_normal((ndof, k * (k + 1) // 2))
    Psi -= Phi @ (Phi.T @ (mq[:, None] * Psi))                   # M-orthogonal to Phi
    X = rng.standard_normal(ndof)                                # a truncated linear mode
    X -= Phi @ (Phi.T @ (mq * X))
    return mq, Phi, Psi, X


def test_fit_recovers_a_planted_quadratic_manifold():
    """Runs ``d = +-(Phi a + X c) + Psi q(a)`` (``X`` a linear mode outside the basis, ``a``
    and ``c`` signals): the +- pairs' even part isolates ``Psi q(a)``, so the fit recovers
    ``Psi`` to rounding without a ridge and explains all the even part; an even response
    along ``Phi`` does not disturb it.  Bad input is named."""
    rng = np.random.default_rng(1)
    mq, Phi, Psi, X = _planted(rng)
    t = np.linspace(0, 60, 200)
    pairs, signals = [], []
    for w in (0.3, 0.7, 1.3):
        a = 0.1 * np.column_stack([np.sin(w * t), np.cos(1.7 * w * t), np.sin(0.4 * w * t + 1)])
        c = 0.05 * np.sin(2.3 * w * t)
        lin = a @ Phi.T + c[:, None] * X[None]
        even = quadratic_monomials(a) @ Psi.T + 0.01 * np.cos(t)[:, None] * Phi[:, 0][None]
        pairs.append((lin + even, -lin + even))
        signals.append(a)
    fit, info = fit_quadratic_manifold(pairs, Phi, mq, ridge=0.0)
    np.testing.assert_allclose(fit, Psi, atol=1e-9 * np.abs(Psi).max())
    assert info["explained"] == pytest.approx(1.0, abs=1e-12)
    assert info["snapshots"] == 600
    assert info["rank"] == 6 and info["singular_values"][0] == 1.0
    # rank: the leading mass-weighted directions (a planted rank-1 map comes back whole)
    Psi1 = np.outer(Psi[:, 0], [1.0, -2.0, 0.5, 3.0, 1.0, -1.0])
    pairs1 = [(dp - quadratic_monomials(a) @ Psi.T + quadratic_monomials(a) @ Psi1.T,
               dm - quadratic_monomials(a) @ Psi.T + quadratic_monomials(a) @ Psi1.T)
              for (dp, dm), a in zip(pairs, signals)]
    fit1, info1 = fit_quadratic_manifold(pairs1, Phi, mq, ridge=0.0, rank=1)
    np.testing.assert_allclose(fit1, Psi1, atol=1e-9 * np.abs(Psi1).max())
    assert info1["rank"] == 1 and info1["singular_values"][1] < 1e-9
    with pytest.raises(ParameterError, match=r"rank must be an integer in \[1, 6\]"):
        fit_quadratic_manifold(pairs, Phi, mq, rank=7)
    # a ridge shrinks the fit
    shrunk, info2 = fit_quadratic_manifold(pairs, Phi, mq, ridge=1e-1)
    assert np.linalg.norm(shrunk) < np.linalg.norm(fit) and info2["explained"] < 1.0
    with pytest.raises(ShapeError, match=r"pairs\[1\]"):
        fit_quadratic_manifold([pairs[0], (pairs[1][0], pairs[1][1][:-1])], Phi, mq)
    with pytest.raises(ParameterError, match="ridge"):
        fit_quadratic_manifold(pairs, Phi, mq, ridge=-1.0)
    with pytest.raises(ParameterError, match="pairs"):
        fit_quadratic_manifold([], Phi, mq)
    with pytest.raises(ShapeError, match="mq"):
        fit_quadratic_manifold(pairs[:1], Phi, mq[:30])
    with pytest.raises(ShapeError, match="normal"):
        fit_quadratic_manifold(pairs, Phi, mq, normal=[0, 0])


def test_in_plane_fit_keeps_the_in_plane_part():
    """Out-of-plane shapes ``Phi`` (z rows only), a planted map with an in-plane part ``P``
    and an out-of-plane part ``Z`` (mass-orthogonal to ``Phi``): with ``normal = z`` the fit
    returns ``P`` (to rounding), without it ``P + Z``."""
    rng = np.random.default_rng(2)
    n, k = 30, 2
    mq = np.repeat(rng.uniform(0.5, 2.0, n), 3)
    zr = np.arange(n) * 3 + 2
    Phi = np.zeros((3 * n, k))
    Qz, _ = np.linalg.qr(rng.standard_normal((n, k)) * np.sqrt(mq[zr])[:, None])
    Phi[zr] = Qz / np.sqrt(mq[zr])[:, None]
    P = rng.standard_normal((3 * n, 3))
    P[zr] = 0.0
    Z = np.zeros((3 * n, 3))
    Z[zr] = rng.standard_normal((n, 3))
    Z -= Phi @ (Phi.T @ (mq[:, None] * Z))
    t = np.linspace(0, 50, 150)
    a = 0.1 * np.column_stack([np.sin(0.5 * t), np.cos(0.9 * t + 0.3)])
    even = quadratic_monomials(a) @ (P + Z).T
    pairs = [(a @ Phi.T + even, -a @ Phi.T + even)]
    fit_in, _ = fit_quadratic_manifold(pairs, Phi, mq, ridge=0.0, normal=[0, 0, 2.0])
    np.testing.assert_allclose(fit_in, P, atol=1e-9 * np.abs(P).max())
    fit_all, _ = fit_quadratic_manifold(pairs, Phi, mq, ridge=0.0)
    np.testing.assert_allclose(fit_all, P + Z, atol=1e-9 * np.abs(P).max())


@pytest.fixture(scope="module")
def coarse():
    return sailctrl.load_model("ikaros", **{"mesh.n": 2})


def test_state_maps_energy_momentum_and_forces_on_a_quadratic_manifold(coarse):
    """Film turned 6 deg, shapes and all rates non-zero, second-order shapes of up to ~1 cm:
    reconstruct then reduce is the identity; the second-order shapes move the nodes (by more
    than 1 mm against the same state on the linear basis); the model's kinetic energy and
    angular momentum are the structure's on the reconstructed nodes; its generalized forces on (g, eta) are the virtual work
    ``-J^T f_int`` of the structure's internal forces (every element nonlinear, J the
    finite-difference Jacobian of ``reconstruct``), elastic and damping."""
    plant = coarse
    s = plant.structure
    basis = _mixed_basis(plant)
    k = basis.shape[1]
    psi2 = _in_plane_quadratic(plant, k, 0.5)
    rom = FilmFrameModel(plant, basis, *_eq(plant), equilibrium_correction=False,
                         linear_groups=(), quadratic=psi2)
    lin = FilmFrameModel(plant, basis, *_eq(plant), equilibrium_correction=False,
                         linear_groups=())
    assert rom.quadratic.shape == psi2.shape
    z = _state(rom)
    x = rom.reconstruct(z)
    np.testing.assert_allclose(rom.reduce_state(x), z, atol=1e-10)
    nd = s.ndof
    # the quadratic part moved the nodes (relative to the linear-basis model's)
    moved = np.abs(x[:nd] - lin.reconstruct(z)[:nd]).max()
    assert moved > 1e-3
    T_full = s.kinetic_energy(x[nd:])
    assert rom.kinetic_energy(z) == pytest.approx(T_full, rel=1e-11)
    H = s.angular_momentum(x)
    np.testing.assert_allclose(rom.angular_momentum(z), H, rtol=1e-11,
                               atol=1e-11 * np.linalg.norm(H))
    q_om, Qm = _generalized_force(rom, z)
    assert np.max(np.abs(q_om)) <= 1e-11
    J = flexible_jacobian(rom, z, lambda zz: rom.reconstruct(zz)[:nd])
    Qt = -J.T @ s.internal_force(x[:nd], x[nd:])
    assert np.max(np.abs(Qm - Qt)) <= 1e-6 * np.max(np.abs(Qt))
    # linearized: the same model to first order (the equilibrium's tangent is unchanged)
    A_q = np.asarray(FilmFrameModel(plant, _shapes(plant, 6), *_eq(plant),
                                    quadratic=_in_plane_quadratic(plant, 6, 0.5))
                     .linearize_matrices()[0])
    A_l = np.asarray(FilmFrameModel(plant, _shapes(plant, 6), *_eq(plant))
                     .linearize_matrices()[0])
    np.testing.assert_allclose(A_q, A_l, atol=1e-8 * np.abs(A_l).max())


def test_bad_quadratic_shapes_are_named(coarse):
    plant = coarse
    basis = _shapes(plant, 4)
    with pytest.raises(ShapeError, match=r"quadratic must have shape \(\d+, 10\)"):
        FilmFrameModel(plant, basis, *_eq(plant), quadratic=np.zeros((plant.structure.ndof, 9)))
    bad = np.zeros((plant.structure.ndof, 10))
    bad[0, 0] = np.nan
    with pytest.raises(ParameterError, match="quadratic: non-finite"):
        FilmFrameModel(plant, basis, *_eq(plant), quadratic=bad)


def test_reduction_on_a_quadratic_manifold_fits_saves_and_reloads(coarse, tmp_path):
    """``hub_frame_reduction(manifold="quadratic")`` (or the model file's
    ``reduction.manifold``): the fit's numbers in ``info["manifold"]``, in-plane shapes
    (their component along the spin axis is only what the projections put back, < 10 % of
    the in-plane one), the linear-basis model's linearization, and the saved model
    reloads with its manifold (same right-hand side and reconstruction).  Bad values named."""
    kw = dict(method="pod", t_train=20.0, magnitude=0.05, executor="serial", progress=False,
              cache=tmp_path / "runs")
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2, "reduction.manifold": "quadratic"})
    from sailctrl.reduction.hub_pipeline import hub_frame_reduction
    red = hub_frame_reduction(plant, 4, **kw)
    m = red.info["manifold"]
    assert m["kind"] == "quadratic" and m["ridge"] == 1e-2
    assert 0 < m["explained"] <= 1 and m["even_to_odd"] > 0 and m["rank"] == 2
    # rank 2 (the default): the model's kinetic terms carry 4 + 2 coordinates
    assert red.rom.manifold_coordinates(np.ones(4)).size == 6
    Pq = red.rom.quadratic
    assert np.linalg.matrix_rank(Pq, tol=1e-12 * np.abs(Pq).max()) == 2
    P = Pq.reshape(-1, 3, 10)
    assert np.linalg.norm(P[:, 2]) < 0.1 * np.linalg.norm(P[:, :2])
    assert "quadratic manifold" in red.rom.notes[-1]
    lin = hub_frame_reduction(plant, 4, manifold="linear", **kw)
    assert lin.info["manifold"] == {"kind": "linear"} and lin.rom.quadratic is None
    # (up to the equilibrium's residual force working through Psi2: 5e-7 relative here)
    A_l = np.asarray(lin.rom.linearize_matrices()[0])
    np.testing.assert_allclose(np.asarray(red.rom.linearize_matrices()[0]), A_l, rtol=1e-5,
                               atol=1e-9 * np.abs(A_l).max())
    red.rom.save(tmp_path / "rom")
    back = sailctrl.load_rom(tmp_path / "rom")
    np.testing.assert_array_equal(back.quadratic, red.rom.quadratic)
    np.testing.assert_allclose(back.manifold_coordinates(np.ones(4)),
                               red.rom.manifold_coordinates(np.ones(4)), rtol=1e-12)
    z = red.rom.z_eq.copy()
    z[10:14] = 0.05
    np.testing.assert_allclose(back.reconstruct(z), red.rom.reconstruct(z), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(back.f(z, np.zeros(3))).ravel(),
                               np.asarray(red.rom.f(z, np.zeros(3))).ravel(), rtol=0,
                               atol=1e-12)
    with pytest.raises(ParameterError, match="manifold must be"):
        hub_frame_reduction(plant, 4, manifold="cubic", **kw)
    with pytest.raises(ParameterError, match="manifold='quadratic'"):
        hub_frame_reduction(plant, 4, frame="hub", manifold="quadratic", **kw)
    with pytest.raises(ParameterError, match="manifold_rank"):
        hub_frame_reduction(plant, 4, manifold_rank=11, **kw)
    with pytest.raises(ParameterError, match="manifold_ridge"):
        hub_frame_reduction(plant, 4, manifold_ridge=-1.0, **kw)
    with pytest.raises(ModelFileError, match="reduction.manifold"):
        sailctrl.load_model("ikaros", **{"mesh.n": 2, "reduction.manifold": "quadratc"})
