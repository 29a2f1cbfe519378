"""ECSW hyper-reduction.  Truths: a planted sparse solution, the unreduced projected force,
the mechanical Galerkin projection it must equal when every element is kept."""

import numpy as np
import pytest

import sailctrl
from sailctrl.perturbations import impulse_state
from sailctrl.reduction import mechanical_projection
from sailctrl.reduction.hyper import ecsw, hyper_reduced_mechanical_model, sparse_nnls


def test_sparse_nnls_recovers_a_planted_solution():
    rng = np.random.default_rng(0)
    G = rng.random((60, 40))
    w_true = np.zeros(40)
    w_true[[3, 17, 29]] = [0.5, 2.0, 1.25]
    w, res = sparse_nnls(G, G @ w_true, tol=1e-10)
    assert res <= 1e-10
    np.testing.assert_allclose(w, w_true, atol=1e-8)


@pytest.fixture(scope="module")
def gossamer_run():
    p = sailctrl.load_model("gossamer_case2")
    x0 = impulse_state(p, [0.05])
    r = sailctrl.simulate(p, 0.5, dt=1e-3, x0=x0)
    nd = p.ndof
    Q = r.x[:, :nd].T
    basis, _ = sailctrl.pod(Q - p.x_eq[:nd, None], order=8, center=False)
    return p, Q, basis


def _projected(structure, basis, q, selection=None):
    out = np.zeros(basis.shape[1])
    for gi, g in enumerate(structure.groups):
        fe = g.element_forces(q)
        if selection is None:
            out += np.einsum("eik,ei->k", basis[g.dofs], fe)
        else:
            idx, w = selection[gi]
            if len(idx):
                out += np.einsum("e,eik,ei->k", w, basis[g.dofs[idx]], fe[idx])
    return out


def test_ecsw_fits_training_and_generalizes(gossamer_run):
    """Training residual <= tol; held-out snapshots (between the training ones) within 5 tol."""
    p, Q, basis = gossamer_run
    tol = 1e-2
    h = ecsw(p.structure, basis, Q[:, ::10], tol=tol)
    assert h.residual <= tol
    assert h.n_selected < h.n_elements
    assert all(np.all(w > 0) for _, w in h.selection.values())
    errs = []
    for s in range(5, Q.shape[1], 10):
        full = _projected(p.structure, basis, Q[:, s])
        hyp = _projected(p.structure, basis, Q[:, s], h.selection)
        errs.append(np.linalg.norm(hyp - full) / np.linalg.norm(full))
    assert np.median(errs) <= 2 * tol and np.max(errs) <= 5 * tol


def test_hyper_model_with_every_element_is_the_galerkin_model(gossamer_run):
    """With tol -> 0 every element is kept at weight 1: the ECSW model equals the mechanical
    Galerkin projection of the full plant."""
    p, Q, basis = gossamer_run
    h = ecsw(p.structure, basis, Q[:, ::10], tol=1e-12)
    rom_h = hyper_reduced_mechanical_model(p, basis, h)
    rom = mechanical_projection(p, basis, mass=p.structure.mass)
    rng = np.random.default_rng(1)
    for _ in range(3):
        z = 1e-3 * rng.standard_normal(rom.nstates)
        u = rng.standard_normal(p.ninputs)
        a, b = rom_h.dynamics(0.0, z, u), rom.dynamics(0.0, z, u)
        assert np.max(np.abs(a - b)) <= 1e-9 * max(1.0, np.max(np.abs(b)))
        np.testing.assert_allclose(rom_h.output(0.0, z, u), rom.output(0.0, z, u), atol=1e-12)


def test_ecsw_on_chosen_groups_keeps_the_others_whole():
    """``groups=["membrane"]`` on the coarse sail: the cables and hub links are kept whole
    (every element at weight 1), the membrane is sampled, and the projected force of all
    groups on the training snapshots is within the tolerance of the unreduced one (the kept
    groups are exact).  An unknown group name is an error naming it."""
    from sailctrl.errors import ParameterError
    p = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    s = p.structure
    r = sailctrl.simulate(p, 20.0, x0=p.initial_state(nutation_deg=1.0))
    Q = r.x[:, :s.ndof].T
    basis, _ = sailctrl.pod(Q - p.x_eq[:s.ndof, None], order=6, center=False)
    tol = 1e-2
    h = ecsw(s, basis, Q[:, ::4], tol=tol, groups=["membrane"])
    names = [g.name for g in s.groups]
    for gi, g in enumerate(s.groups):
        idx, w = h.selection[gi]
        if g.name == "membrane":
            assert 0 < len(idx) < g.nel and np.all(w > 0)
        else:
            np.testing.assert_array_equal(idx, np.arange(g.nel))
            np.testing.assert_array_equal(w, np.ones(g.nel))
    assert h.n_elements == s.groups[names.index("membrane")].nel
    assert h.residual <= tol
    for q in Q[:, ::4].T:
        full = _projected(s, basis, q)
        hyp = _projected(s, basis, q, h.selection)
        assert np.linalg.norm(hyp - full) <= 3 * tol * np.linalg.norm(full)
    with pytest.raises(ParameterError, match="membrame"):
        ecsw(s, basis, Q[:, ::4], groups=["membrame"])
    with pytest.raises(ParameterError, match="groups: empty"):
        ecsw(s, basis, Q[:, ::4], groups=[])
    h1 = ecsw(s, basis, Q[:, ::4], tol=tol, groups="membrane")     # one name as a string
    assert h1.n_elements == h.n_elements
