"""The relaxed-membrane closure of film-frame models (issue 5, session 15).

Truths: the membrane's own strain energy and element forces along the shapes (the fitted
polynomial), a film that does not relax (alpha = 1 exactly), the generalized force a
potential adds, and the conservation of energy (with the potential) and
angular momentum.  Coarse mesh (``mesh.n = 2``).
"""

import re

import casadi as ca
import numpy as np
import pytest

import sailctrl
from sailctrl.errors import ParameterError, ShapeError
from sailctrl.reduction.closure import (MembranePolynomial, RelaxedMembrane, group_forces,
                                        ray_margin, relaxation_factor, relaxed_membrane)
from sailctrl.reduction.film_frame import FilmFrameModel, film_reference
from sailctrl.reduction.hub_pipeline import hub_frame_reduction
from test_film_frame import UNDAMPED, _eq, _generalized_force, _shapes

AMP = 0.03     # shape coordinate (mass-orthonormal, sqrt(kg) m): ~1.5 cm out of plane


@pytest.fixture(scope="module")
def linear_model():
    """The film without its wrinkle model: a St Venant-Kirchhoff membrane, whose energy along
    linear shapes is exactly a quartic polynomial (with the wrinkle model it is not: on the
    coarse sail, triangles wrinkled at the equilibrium switch regime, and below ~0.1 the fit
    leaves 40-80 % of the nonlinear force; at 0.3, 1e-5)."""
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2, "membrane.wrinkling": False})
    rom = FilmFrameModel(plant, _shapes(plant, 4), *_eq(plant))
    _, _, r = film_reference(rom.rho_eq, rom.hub, rom.m_node)
    return plant, rom, r.reshape(-1)


def _etas(k, n, seed, amp=AMP):
    return amp * np.random.default_rng(seed).standard_normal((n, k))


def test_polynomial_is_the_membranes_energy_and_force_along_the_shapes(linear_model):
    """Fitted on one set of shape amplitudes, checked on another: the polynomial's value is
    the membrane's strain energy beyond its quadratic part (``U(r + V eta) - U(r) - f0 . eta
    - eta K eta / 2``, from the element energies, not the forces it was fitted to) and its
    gradient the projected element force beyond ``f0 + K eta``, both to 1e-8 of the
    nonlinear part (measured 1e-11: the membrane's energy is a quartic of its nodes)."""
    plant, rom, r = linear_model
    s, lt, V = plant.structure, rom.linear_terms, rom.V
    poly, res = MembranePolynomial.fit(s, ("membrane",), V, r, lt["f0"], lt["K"],
                                       _etas(rom.k, 200, 0))
    assert res < 1e-10
    mem = [g for g in s.groups if g.name == "membrane"][0]
    U0 = mem.strain_energy(r)
    for eta in _etas(rom.k, 5, 7, amp=0.7 * AMP):
        dU = mem.strain_energy(r + V @ eta) - U0 - lt["f0"] @ eta - 0.5 * eta @ lt["K"] @ eta
        assert abs(dU) > 1e-3 * U0                    # the nonlinearity is there to fit
        assert poly.energy(eta) == pytest.approx(dU, rel=1e-8)
        f = V.T @ group_forces(s, ("membrane",), r + V @ eta) - lt["f0"] - lt["K"] @ eta
        assert np.max(np.abs(poly.gradient(eta) - f)) <= 1e-8 * np.max(np.abs(f))
        # the CasADi expression is the same polynomial
        e = ca.SX.sym("e", rom.k)
        fn = ca.Function("E", [e], [poly.energy(e), ca.gradient(poly.energy(e), e)])
        E_c, g_c = fn(eta)
        assert float(E_c) == pytest.approx(poly.energy(eta), rel=1e-12)
        assert np.allclose(np.asarray(g_c).ravel(), poly.gradient(eta), rtol=1e-10, atol=0)


def test_a_film_that_does_not_relax_keeps_all_of_its_nonlinearity(linear_model):
    """Snapshots on the shapes themselves (``d = V eta``: no in-plane relaxation) give
    alpha = 1.  And the regression separates the two parts it is built for: a plant force
    ``f0 + (K + L) eta + alpha grad E(eta)`` (a stand-in structure; ``L`` a linear coupling
    the model does not have) gives back alpha = 0.37 and 0 exactly."""
    plant, rom, r = linear_model
    s, lt, V, W = plant.structure, rom.linear_terms, rom.V, rom.W
    E = _etas(rom.k, 60, 3)
    poly, _ = MembranePolynomial.fit(s, ("membrane",), V, r, lt["f0"], lt["K"], E)
    a, info = relaxation_factor(poly, s, ("membrane",), V, W, r, lt["f0"], lt["K"], E @ V.T)
    assert a == pytest.approx(1.0, abs=1e-8)
    assert info["regression_residual"] < 1e-8 and info["snapshots"] == 60

    L = 0.3 * np.random.default_rng(4).standard_normal((rom.k, rom.k)) * np.abs(lt["K"]).max()
    for alpha in (0.37, 0.0):
        class Film:                               # one "element" over every DOF
            name, nel, dofs = "membrane", 1, np.arange(s.ndof)[None, :]

            def element_forces(self, q, alpha=alpha):
                eta = W.T @ (q - r)
                g = lt["f0"] + (lt["K"] + L) @ eta + alpha * poly.gradient(eta)
                return (W @ g)[None, :]           # V^T W = I: projects back to g

        stand_in = type("S", (), {"ndof": s.ndof, "groups": [Film()]})()
        a, _ = relaxation_factor(poly, stand_in, ("membrane",), V, W, r, lt["f0"], lt["K"],
                                 (E + 0.1 * AMP) @ V.T)
        assert a == pytest.approx(alpha, abs=1e-9)


def test_bad_inputs_are_named(linear_model):
    plant, rom, r = linear_model
    s, lt, V, W = plant.structure, rom.linear_terms, rom.V, rom.W
    with pytest.raises(ShapeError, match="etas must have 4 columns"):
        MembranePolynomial.fit(s, ("membrane",), V, r, lt["f0"], lt["K"], np.ones((10, 3)))
    with pytest.raises(ParameterError, match="all training coordinates are zero"):
        MembranePolynomial.fit(s, ("membrane",), V, r, lt["f0"], lt["K"], np.zeros((10, 4)))
    with pytest.raises(ParameterError, match="up to 12 shapes"):
        MembranePolynomial.fit(s, ("membrane",), np.zeros((s.ndof, 13)), r, None, None,
                               np.ones((10, 13)))
    poly, _ = MembranePolynomial.fit(s, ("membrane",), V, r, lt["f0"], lt["K"], _etas(4, 50, 0))
    with pytest.raises(ShapeError, match="D must have"):
        relaxation_factor(poly, s, ("membrane",), V, W, r, lt["f0"], lt["K"], np.ones((20, 5)))
    with pytest.raises(ParameterError, match="too few"):
        relaxation_factor(poly, s, ("membrane",), V, W, r, lt["f0"], lt["K"],
                          np.zeros((3, s.ndof)))
    with pytest.raises(ShapeError, match="coef must have shape"):
        MembranePolynomial(np.ones(4), np.ones(3))
    with pytest.raises(ParameterError, match="potential must be a callable"):
        FilmFrameModel(plant, _shapes(plant, 4), *_eq(plant), potential=1.0)
    nl = FilmFrameModel(plant, _shapes(plant, 4), *_eq(plant), linear_groups=())
    with pytest.raises(ParameterError, match="linearized groups"):
        relaxed_membrane(nl, s, np.zeros((20, s.ndof)))


def test_a_potential_adds_its_hessian_to_the_generalized_force(linear_model):
    """``potential = kappa eta_1^2 / 2 + c eta_2^4 / 4``: the shapes' generalized force
    changes by exactly ``-(kappa eta_1, c eta_2^3)`` and nothing else (the rotation rows
    and the other shapes are untouched)."""
    plant, rom, r = linear_model
    kappa, c = 3.0e-3, 2.0e-2
    pot = FilmFrameModel(plant, _shapes(plant, 4), *_eq(plant),
                         potential=lambda e: 0.5 * kappa * e[0] ** 2 + 0.25 * c * e[1] ** 4)
    z = rom.z_eq.copy()
    z[10:14] = [0.2, -0.3, 0.1, 0.05]
    z[14:17] = [0.01, -0.02, 0.0]
    g0, q0 = _generalized_force(rom, z)
    g1, q1 = _generalized_force(pot, z)
    d = q1 - q0
    expect = np.array([0, 0, 0, -kappa * 0.2, -c * (-0.3) ** 3, 0, 0])
    assert np.allclose(d, expect, rtol=1e-8, atol=1e-9 * np.max(np.abs(q0)))
    assert np.allclose(g1, g0, atol=1e-12)


def test_reduction_fits_the_closure_and_the_model_file_chooses_it(tmp_path):
    """``closure="relaxed"`` (or ``reduction.membrane = "relaxed"`` in the model file) fits
    alpha on the training runs, within [0, 1], and the model carries the potential: its
    energy with the potential is kept without damping (implicit midpoint, 20 s, 1 deg
    nutation: 1e-6 of the kinetic energy), angular momentum too, and the saved model reloads
    with the closure's description.  Wrong combinations are named."""
    from sailctrl.errors import ClosureWarning
    from sailctrl.integrate_batch import ImplicitMidpoint
    plant = sailctrl.load_model("ikaros", **UNDAMPED, **{"reduction.membrane": "relaxed"})
    s = plant.structure
    red = hub_frame_reduction(plant, 4, method="pod", t_train=60.0, magnitude=0.05,
                              executor="serial", progress=False, cache=tmp_path / "runs")
    rom, cl = red.rom, red.info["closure"]
    assert isinstance(rom.potential, RelaxedMembrane)
    assert 0.0 <= cl["alpha"] <= 1.0 and cl["alpha"] == rom.potential.alpha
    assert cl["snapshots"] == 6 * 61 and cl["groups"] == ["membrane"]
    assert "relaxed membrane" in rom.notes[-1]
    z0 = rom.reduce_state(plant.initial_state(nutation_deg=1.0))
    k, lt = rom.k, rom.linear_terms

    def energy(z, closure=True):
        q = rom.reconstruct(z)[:s.ndof]
        eta = z[10:10 + k]
        V = sum(g.strain_energy(q) for g in s.groups if g.name != "membrane")
        return (rom.kinetic_energy(z) + V + lt["f0"] @ eta + 0.5 * eta @ lt["K"] @ eta
                + (rom.potential(eta) if closure else 0.0))
    r = sailctrl.simulate(rom, 20.0, dt=0.1, x0=z0, integrator=ImplicitMidpoint(2))
    assert r.status == 0
    E = np.array([energy(z) for z in r.x])
    pot = np.array([rom.potential(z[10:10 + k]) for z in r.x])
    # kept to 1 % of what the potential itself swings (measured 8.7e-9 against 2.2e-5), and
    # without the potential the energy is not kept (it moves by the potential's swing)
    assert np.max(np.abs(E - E[0])) <= 1e-2 * np.ptp(pot)
    E0 = np.array([energy(z, closure=False) for z in r.x])
    assert np.max(np.abs(E0 - E0[0])) >= 0.5 * np.ptp(pot)
    H = np.array([rom.angular_momentum(z) for z in r.x])
    assert np.max(np.abs(H - H[0])) <= 1e-6 * np.linalg.norm(H[0])

    rom.save(tmp_path / "rom")
    back = sailctrl.load_rom(tmp_path / "rom")
    assert back.potential_info["alpha"] == pytest.approx(cl["alpha"])
    back.save(tmp_path / "rom2")                # saved again, the description stays
    assert sailctrl.load_rom(tmp_path / "rom2").potential_info["alpha"] == pytest.approx(
        cl["alpha"])
    z = r.x[-1]
    assert np.allclose(np.asarray(back.f(z, np.zeros(back.ninputs))),
                       np.asarray(rom.f(z, np.zeros(rom.ninputs))), rtol=1e-12, atol=1e-15)

    kw = dict(t_train=60.0, magnitude=0.05, executor="serial", progress=False,
              cache=tmp_path / "runs")
    with pytest.raises(ParameterError, match="closure must be None, 'none' or 'relaxed', got 'relaxd'"):
        hub_frame_reduction(plant, 4, method="pod", closure="relaxd", **kw)
    lin = hub_frame_reduction(plant, 4, method="pod", closure="none", **kw)
    assert lin.rom.potential is None and "closure" not in lin.info
    with pytest.raises(ParameterError, match=re.escape("linear_groups=()")):
        hub_frame_reduction(plant, 4, method="pod", closure="relaxed", linear_groups=(), **kw)
    with pytest.raises(ParameterError, match="up to 12 shapes, got order 13"):
        hub_frame_reduction(plant, 13, method="pod", closure="relaxed", **kw)
    # the model file's choice is not an error above 12 shapes: the model stays linearized
    with pytest.warns(ClosureWarning, match="up to 12 shapes, got 13"):
        big = hub_frame_reduction(plant, 13, method="pod", **kw)
    assert big.rom.potential is None and big.info["closure"]["applied"] is False
    with pytest.raises(ParameterError, match="frame='film'"):
        hub_frame_reduction(plant, 4, method="pod", closure="relaxed", frame="hub", **kw)

    # a given alpha: the same fitted polynomial, scaled by it; the fit is still reported
    half = hub_frame_reduction(plant, 4, method="pod", closure_alpha=0.5 * cl["alpha"], **kw)
    hc = half.info["closure"]
    assert hc["alpha_source"] == "given" and cl["alpha_source"] == "fitted"
    assert hc["alpha"] == 0.5 * cl["alpha"] and hc["alpha_fitted"] == cl["alpha_fitted"]
    eta = z[10:10 + k]
    assert half.rom.potential(eta) == pytest.approx(0.5 * rom.potential(eta), rel=1e-12)
    for bad, says in ((1.5, "closure_alpha must be within \\[0, 1\\]"),
                      (-0.1, "closure_alpha must be a finite number >= 0"),
                      (float("nan"), "closure_alpha must be a finite number")):
        with pytest.raises(ParameterError, match=says):
            hub_frame_reduction(plant, 4, method="pod", closure_alpha=bad, **kw)
    with pytest.raises(ParameterError, match="closure_alpha=0.3 sets the relaxed closure's"):
        hub_frame_reduction(plant, 4, method="pod", closure="none", closure_alpha=0.3, **kw)


def test_ray_margin_is_the_condition_for_no_second_equilibrium():
    """One shape, ``V = k s^2 / 2 + alpha (c3 s^3 + c4 s^4)``: ``V'`` has a root at ``s != 0``
    exactly when ``9 alpha c3^2 >= 16 c4 k`` (here c4 = 0.140625 at the threshold); the
    margin changes sign there, and the root is where the margin says.  Two shapes with the
    quartic ``x0^4 - x1^4`` (no cubic, K = I): the potential falls along the half of the
    directions where |u1| > |u0|."""
    k_, a, c3 = 2.0, 0.5, 1.0
    for c4, rises in ((0.15, True), (0.13, False)):
        poly = MembranePolynomial([1.0], [c3, c4])
        np.testing.assert_allclose(poly.homogeneous_parts([[2.0]]), [[8 * c3], [16 * c4]])
        m, frac = ray_margin(poly, a, [[k_]])
        roots = np.roots([4 * a * c4, 3 * a * c3, k_])          # V'(s) / s
        real = roots[np.abs(roots.imag) < 1e-12].real
        assert (m > 0) == rises and (len(real) == 0) == rises
        # the condition is even in u: a root on one side of the ray (s > 0 or s < 0) is a
        # root of the direction, and in one dimension that is every direction
        assert frac == (0.0 if rises else 1.0)
    monos = MembranePolynomial([1.0, 1.0], np.zeros(9)).monomials
    coef = np.zeros(len(monos))
    coef[monos.index((0, 0, 0, 0))], coef[monos.index((1, 1, 1, 1))] = 1.0, -1.0
    m, frac = ray_margin(MembranePolynomial([1.0, 1.0], coef), 0.3, np.eye(2))
    assert m == pytest.approx(-1.0) and frac == pytest.approx(0.5, abs=0.02)
    with pytest.raises(ShapeError, match="K must be 2 x 2"):
        ray_margin(MembranePolynomial([1.0, 1.0], coef), 0.3, np.eye(3))
    # the edge cases: a falling quadratic never rises (even where E4 < 0 makes the numerator
    # positive); alpha = 0 is Q / 2 whatever the polynomial; no polynomial at all is Q / 2
    quartic_down = MembranePolynomial([1.0], [0.0, -1.0])
    assert ray_margin(quartic_down, 0.5, [[-1.0]]) == (-1.0, 1.0)
    assert ray_margin(quartic_down, 0.0, [[1.0]]) == (1.0, 0.0)
    assert ray_margin(MembranePolynomial([1.0], [0.0, 0.0]), 0.5, [[1.0]]) == (1.0, 0.0)
    for bad in (-0.1, float("nan"), True, "0.3"):
        with pytest.raises(ParameterError, match="alpha must be a finite number >= 0"):
            ray_margin(quartic_down, bad, [[1.0]])
    with pytest.raises(ParameterError, match="n_directions"):
        ray_margin(quartic_down, 0.5, [[1.0]], n_directions=-5)


def test_closure_is_not_applied_where_the_membrane_is_not_a_polynomial(monkeypatch, tmp_path):
    """With the wrinkle model, smooth test shapes at millimetre amplitudes switch triangles
    wrinkled at the equilibrium: the quartic leaves most of the force (measured 40-80 %), so
    ``relaxed_membrane`` says it is not to be applied and why; the reduction then keeps the
    linearized membrane and warns (forced here with a zero threshold, the training shapes'
    own fit being 1e-10)."""
    import sailctrl.reduction.closure as closure
    from sailctrl.errors import ClosureWarning
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    rom = FilmFrameModel(plant, _shapes(plant, 4), *_eq(plant))
    pot = relaxed_membrane(rom, plant.structure, _etas(rom.k, 40, 5, amp=0.003) @ rom.V.T)
    assert not pot.info["applied"] and pot.info["polynomial_fit_residual"] > 0.1
    assert "not a polynomial" in pot.info["reason"]

    # nothing to add when the plant keeps none of the nonlinearity (alpha fitted <= 0)
    svk = sailctrl.load_model("ikaros", **{"mesh.n": 2, "membrane.wrinkling": False})
    rom_svk = FilmFrameModel(svk, _shapes(svk, 4), *_eq(svk))
    monkeypatch.setattr(closure, "relaxation_factor",
                        lambda *a: (-0.2, {"regression_residual": 0.5, "snapshots": 40}))
    pot0 = relaxed_membrane(rom_svk, svk.structure, _etas(4, 40, 5) @ rom_svk.V.T)
    assert pot0.alpha == 0.0 and not pot0.info["applied"] and "none" in pot0.info["reason"]
    monkeypatch.undo()
    # a potential that does not rise along every ray (measured on the default mesh with solar
    # pressure: margin -1 on 0.1 % of the directions, the models ran off) is not applied
    pot1 = relaxed_membrane(rom_svk, svk.structure, _etas(4, 40, 5) @ rom_svk.V.T)
    assert pot1.info["applied"] and pot1.info["ray_margin"] > 0     # this film's: rising
    monkeypatch.setattr(closure, "ray_margin", lambda *a, **k: (-1.0, 0.001))
    pot2 = relaxed_membrane(rom_svk, svk.structure, _etas(4, 40, 5) @ rom_svk.V.T)
    assert not pot2.info["applied"] and "does not rise" in pot2.info["reason"]
    assert pot2.info["directions_not_rising"] == 0.001
    monkeypatch.undo()

    import sailctrl.reduction.hub_pipeline as hub_pipeline
    real = closure.relaxed_membrane
    monkeypatch.setattr(hub_pipeline, "relaxed_membrane",
                        lambda *a, **k: real(*a, max_fit_residual=0.0, **k))
    with pytest.warns(ClosureWarning, match="not applied"):
        red = hub_frame_reduction(plant, 4, method="pod", t_train=60.0, magnitude=0.05,
                                  closure="relaxed", executor="serial", progress=False,
                                  cache=tmp_path / "runs")
    assert red.rom.potential is None and red.info["closure"]["applied"] is False
    assert "relaxed membrane" not in red.rom.notes[-1]
