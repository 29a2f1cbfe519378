"""Finite elements against hand solutions: trusses, cables, membranes, kernels, assembly."""

import casadi as ca
import numpy as np
import pytest

from sailctrl.fem import MembraneGroup, PenaltySprings, Structure, TrussGroup
from sailctrl.fem.membrane import SLACK, TAUT, WRINKLED

RNG = np.random.default_rng(7)


def fd_jacobian(f, q, h=1e-6):
    q = np.asarray(q, dtype=float)
    cols = []
    for i in range(q.size):
        dq = np.zeros_like(q)
        dq[i] = h
        cols.append((f(q + dq) - f(q - dq)) / (2 * h))
    return np.array(cols).T


# -- truss / cable -------------------------------------------------------------------------
def test_truss_axial_force_hand_solution():
    X = np.array([[0.0, 0.0], [1.0, 0.0]])
    g = TrussGroup([[0, 1]], 2, X, EA=1.0e3)
    q = np.array([0.0, 0.0, 1.1, 0.0])
    # e = (1.21 - 1)/2 = 0.105, S = EA L0 e = 105, force on node 1 = S d / L0^2 = 115.5 N
    fe = g.element_forces(q)[0]
    assert fe == pytest.approx([-115.5, 0.0, 115.5, 0.0], rel=1e-14)
    assert g.axial_force(q)[0] == pytest.approx(115.5, rel=1e-14)
    assert g.strain_energy(q) == pytest.approx(0.5 * 1e3 * 1.0 * 0.105 ** 2, rel=1e-14)


def test_truss_tangent_matches_finite_differences_3d():
    X = RNG.normal(size=(2, 3))
    g = TrussGroup([[0, 1]], 3, X, EA=50.0, rest_length=0.8 * np.linalg.norm(X[1] - X[0]))
    q = X.reshape(-1) + 0.1 * RNG.normal(size=6)
    K = g.element_tangents(q)[0]
    Kfd = fd_jacobian(lambda z: g.element_forces(z)[0], q)
    assert np.max(np.abs(K - Kfd)) <= 1e-7 * np.max(np.abs(K))
    assert np.allclose(K, K.T, atol=1e-12 * np.abs(K).max())


def test_slack_cable_carries_exactly_zero_force():
    X = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    g = TrussGroup([[0, 1]], 3, X, EA=1.0e4, cable=True, damping=3.0)
    q = np.array([0.0, 0.0, 0.0, 1.5, 0.3, 0.1])          # l < L0 = 2
    v = np.array([0.0, 0.0, 0.0, 5.0, -1.0, 2.0])         # damping must be off too
    assert np.all(g.element_forces(q, v) == 0.0)
    assert g.strain_energy(q) == 0.0
    assert np.all(g.element_tangents(q) == 0.0)
    # taut: the same element behaves as a truss
    qt = np.array([0.0, 0.0, 0.0, 2.2, 0.0, 0.0])
    e = (2.2 ** 2 - 4.0) / 8.0
    assert g.axial_force(qt)[0] == pytest.approx(1e4 * 2.0 * e * 2.2 / 4.0, rel=1e-14)


# -- membrane -------------------------------------------------------------------------------
E_, NU, T = 3.5e9, 0.3, 5e-6


def square(dim=2, wrinkling=True):
    X = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float) * 0.1
    if dim == 3:
        X = np.hstack([X, np.zeros((4, 1))])
    g = MembraneGroup([[0, 1, 2], [0, 2, 3]], dim, X, E_, NU, T, wrinkling=wrinkling)
    return X, g


def deform(X, F):
    return (X @ np.asarray(F).T).reshape(-1)


def test_membrane_biaxial_stretch_gives_plane_stress_svk_exactly():
    X, g = square()
    l1, l2 = 1.02, 1.01
    q = deform(X, np.diag([l1, l2]))
    E11, E22 = (l1 ** 2 - 1) / 2, (l2 ** 2 - 1) / 2
    E = g.strain(g.gather(q))
    assert np.allclose(E, [[E11, E22, 0.0]] * 2, atol=1e-16)
    S = g.stress(E) / g.V[:, None]
    c = E_ / (1 - NU ** 2)
    assert np.allclose(S[:, 0], c * (E11 + NU * E22), rtol=1e-12)
    assert np.allclose(S[:, 1], c * (NU * E11 + E22), rtol=1e-12)
    assert np.allclose(S[:, 2], 0.0, atol=1e-6)
    assert np.all(g.regime(E) == TAUT)
    W = g.strain_energy(q)
    assert W == pytest.approx(0.5 * 0.01 * T * c * (E11 ** 2 + E22 ** 2 + 2 * NU * E11 * E22),
                              rel=1e-12)


def test_membrane_simple_shear_is_wrinkled_without_compression():
    X, g = square()
    gam = 0.1
    q = deform(X, [[1.0, gam], [0.0, 1.0]])
    E = g.strain(g.gather(q))
    assert np.allclose(E, [[0.0, gam ** 2 / 2, gam]] * 2, atol=1e-15)
    assert np.all(g.regime(E) == WRINKLED)
    s = g.principal_stresses(q)
    m, r = gam ** 2 / 4, np.hypot(gam ** 2 / 4, gam / 2)
    eps1 = m + r
    assert np.allclose(s[:, 0], E_ * eps1, rtol=1e-12)          # uniaxial tension E eps1
    assert np.all(np.abs(s[:, 1]) <= 1e-9 * s[:, 0])             # no compressive stress
    # the SVK (no tension field) answer would have a compressive minor stress
    _, gs = square(wrinkling=False)
    assert np.all(gs.principal_stresses(q)[:, 1] < -1e6)


def test_membrane_uniform_compression_is_slack_with_zero_stress():
    X, g = square(dim=3)
    q = deform(X, np.diag([0.99, 0.98, 1.0]))
    E = g.strain(g.gather(q))
    assert np.all(g.regime(E) == SLACK)
    assert np.all(g.stress(E) == 0.0)
    assert g.strain_energy(q) == 0.0
    assert np.all(g.element_forces(q) == 0.0)


def test_membrane_3d_strain_is_frame_invariant_and_c1_at_wrinkle_boundary():
    X, g = square(dim=3)
    F = np.array([[1.03, 0.01, 0.0], [0.02, 0.99, 0.0], [0.0, 0.0, 1.0]])
    q = deform(X, F)
    A = RNG.normal(size=(3, 3))
    R, _ = np.linalg.qr(A)
    qr = (q.reshape(-1, 3) @ R.T + [0.3, -1.0, 2.0]).reshape(-1)
    assert np.allclose(g.strain(g.gather(q)), g.strain(g.gather(qr)), atol=1e-15)
    # on the taut/wrinkled boundary eps2 = -nu eps1 both energies equal E eps1^2 / 2
    e1 = 0.01
    Eb = np.array([[e1, -NU * e1, 0.0]])
    gb = MembraneGroup([[0, 1, 2]], 2, X[:3, :2], E_, NU, T)
    Wt = gb.energy(Eb * (1 + 1e-9))
    Ww = gb.energy(Eb * [1, 1 + 2e-9, 1])  # just into the wrinkled side
    assert gb.regime(Eb * [1, 1 + 2e-9, 1])[0] == WRINKLED
    assert Wt[0] == pytest.approx(0.5 * gb.V[0] * E_ * e1 ** 2, rel=1e-7)
    assert Ww[0] == pytest.approx(Wt[0], rel=1e-7)


@pytest.mark.parametrize("F", [np.diag([1.02, 1.01, 1.0]),                 # taut
                               np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0, 0, 1.0]]),  # wrinkled
                               np.array([[1.03, 0.0, 0.0], [0.0, 0.97, 0.05], [0, 0.0, 1.0]])])
def test_membrane_stress_is_energy_gradient_and_tangent_matches_fd(F):
    X, g = square(dim=3)
    q = deform(X, F)
    E = g.strain(g.gather(q))
    S = g.stress(E)
    Sfd = fd_jacobian(lambda e: g.energy(e.reshape(1, 3).repeat(2, 0))[:1], E[0], h=1e-9)[0]
    assert np.allclose(S[0], Sfd, rtol=1e-5, atol=1e-8 * np.abs(S).max())
    D = g.tangent(E)[0]
    Dfd = fd_jacobian(lambda e: g.stress(e.reshape(1, 3).repeat(2, 0))[0], E[0], h=1e-9)
    assert np.allclose(D, Dfd, rtol=1e-5, atol=1e-6 * np.abs(D).max())
    st = Structure(X, np.ones(4), [g])
    K = st.tangent(q).toarray()
    Kfd = fd_jacobian(st.internal_force, q, h=1e-8)
    assert np.max(np.abs(K - Kfd)) <= 1e-5 * np.abs(K).max()


# -- symbolic == numeric -------------------------------------------------------------------
def _mapped(g, Xe, Ve):
    f = g.casadi_function().map(g.nel)
    out = f(Xe.reshape(g.nel, -1).T, Ve.reshape(g.nel, -1).T, g.parameters())
    return np.asarray(out).T


@pytest.mark.parametrize("dim", [2, 3])
def test_casadi_kernels_equal_numpy_kernels(dim):
    n = 12
    X = RNG.normal(size=(n, dim))
    conn = np.array([RNG.choice(n, 2, replace=False) for _ in range(30)])
    tr = TrussGroup(conn, dim, X, EA=RNG.uniform(1, 10, 30), cable=RNG.uniform(size=30) > 0.5,
                    damping=RNG.uniform(0, 2, 30))
    tri = np.array([RNG.choice(n, 3, replace=False) for _ in range(30)])
    mem = MembraneGroup(tri, dim, X, 1e5, 0.3, 1e-3, wrinkling=RNG.uniform(size=30) > 0.3)
    seen = set()
    for scale, noise in ((1.0, 0.2), (1.1, 0.02), (0.9, 0.01)):
        q = scale * X.reshape(-1) + noise * RNG.normal(size=n * dim)
        v = RNG.normal(size=n * dim)
        for g in (tr, mem):
            num = g.element_forces(q, v)
            sym = _mapped(g, g.gather(q), g.gather(v))
            assert np.max(np.abs(num - sym)) <= 1e-12 * max(1.0, np.max(np.abs(num)))
        seen |= set(mem.regime(mem.strain(mem.gather(q))).tolist())
    assert seen == {TAUT, WRINKLED, SLACK}                      # all three states exercised
    q = X.reshape(-1) + 0.2 * RNG.normal(size=n * dim)
    # and the symbolic force is the gradient of the symbolic energy (membrane, taut/wrinkled)
    xe = ca.SX.sym("x", 3 * dim)
    from sailctrl.fem.backend import CASADI
    from sailctrl.fem.membrane import membrane_energy, membrane_strain
    p = mem.parameters()[:, 0]
    x = [[xe[a * dim + d] for d in range(dim)] for a in range(3)]
    G = [[p[2 * a + i] for i in range(2)] for a in range(3)]
    (a, b, gg), _ = membrane_strain(x, G)
    W = membrane_energy(CASADI, a, b, gg, p[6], p[7], p[8], p[9])
    grad = ca.Function("g", [xe], [ca.gradient(W, xe)])
    xe0 = mem.gather(q)[0].reshape(-1)
    assert np.allclose(np.asarray(grad(xe0)).ravel(), mem.element_forces(q)[0], rtol=1e-10,
                       atol=1e-12 * np.abs(mem.element_forces(q)[0]).max())


@pytest.mark.parametrize("dim,beta", [(2, 0.0), (3, 0.0), (3, 0.05)])
def test_compiled_membrane_emm_terms_equal_the_numeric_path(dim, beta):
    """Truth: the numeric strain-space EMM terms (mean-strain stress, Gonzalez discrete
    gradient, start-state damping) - the compiled kernel is the same mathematics."""
    from sailctrl.compile import compiler_available
    if not compiler_available():
        pytest.skip("needs a C compiler")
    n = 14
    X = RNG.normal(size=(n, dim))
    tri = np.array([RNG.choice(n, 3, replace=False) for _ in range(40)])
    mem = MembraneGroup(tri, dim, X, 1e5, 0.3, 1e-3, wrinkling=RNG.uniform(size=40) > 0.2,
                        damping=beta)
    seen, switched = set(), 0
    for scale, noise in ((1.0, 0.2), (1.1, 0.02), (0.95, 0.03)):
        q0 = scale * X.reshape(-1) + noise * RNG.normal(size=n * dim)
        q1 = q0 + 0.3 * noise * RNG.normal(size=n * dim)
        mem.compiled = False
        fe, Ke, info = mem.emm_terms(q0, q1, 0.1)
        mem.compiled = True
        fc, Kc, infoc = mem.emm_terms(q0, q1, 0.1)
        assert mem._kernel(), "the compiled kernel was not built"
        assert np.max(np.abs(fc - fe)) <= 1e-12 * np.max(np.abs(fe))
        assert np.max(np.abs(Kc() - Ke())) <= 1e-12 * np.max(np.abs(Ke()))
        for key in ("regime0", "regime1", "gonzalez"):
            assert np.array_equal(infoc[key], info[key]), key
        seen |= set(info["regime1"].tolist())
        switched += int(np.count_nonzero(info["regime0"] != info["regime1"]))
    assert seen == {TAUT, WRINKLED, SLACK} and switched > 0
    # the Jacobian is the derivative of the force in q1 (away from a regime switch)
    f = lambda q: mem.emm_terms(q0, q, 0.1)[0].ravel()              # noqa: E731
    K = Kc()
    J = np.zeros((mem.nel * mem.ndofe, n * dim))
    for e in range(mem.nel):
        J[e * mem.ndofe:(e + 1) * mem.ndofe][:, mem.dofs[e]] = K[e]
    same = infoc["regime1"]
    Jfd = fd_jacobian(f, q1, h=1e-7)
    rows = np.repeat(same == mem.emm_terms(q0, q1 + 1e-7, 0.1)[2]["regime1"], mem.ndofe)
    assert np.allclose(J[rows], Jfd[rows], rtol=1e-4, atol=1e-5 * np.abs(J).max())


def test_membrane_group_pickles_without_its_compiled_kernel():
    import pickle
    X = RNG.normal(size=(5, 3))
    mem = MembraneGroup([[0, 1, 2], [1, 3, 4]], 3, X, 1e5, 0.3, 1e-3)
    q0 = X.reshape(-1)
    q1 = q0 + 0.01 * RNG.normal(size=15)
    fe = mem.emm_terms(q0, q1, 0.1)[0]
    clone = pickle.loads(pickle.dumps(mem))
    assert getattr(clone, "_emm", None) is None
    assert np.array_equal(clone.emm_terms(q0, q1, 0.1)[0], fe)


# -- assembly ---------------------------------------------------------------------------------
def test_structure_tangent_and_force_assembly_match_finite_differences():
    X = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.2], [2, 0.5, 0]], float)
    tr = TrussGroup([[0, 1], [1, 3], [3, 4]], 3, X, EA=[10.0, 20.0, 5.0], cable=[0, 1, 0],
                    rest_length=[0.9, 1.0, 1.0])
    mem = MembraneGroup([[0, 1, 2], [1, 3, 2]], 3, X, 1e4, 0.3, 1e-3, density=10.0)
    sp = PenaltySprings(3, 5, fixed=[(0, 1e3, X[0])], pins=[(2, 4, 50.0)])
    s = Structure(X, np.full(5, 0.1), [tr, mem], sp)
    # membrane density adds rho t A / 3 per node
    assert s.node_mass[0] == pytest.approx(0.1 + 10.0 * 1e-3 * 0.5 / 3, rel=1e-12)
    q = X.reshape(-1) * 1.02 + 0.01 * RNG.normal(size=15)
    K = s.tangent(q).toarray()
    Kfd = fd_jacobian(s.internal_force, q)
    assert np.max(np.abs(K - Kfd)) <= 1e-6 * np.abs(K).max()
    fd = -fd_jacobian(lambda z: np.array([s.strain_energy(z)]), q)[0]
    assert np.allclose(-s.internal_force(q), fd, atol=1e-6 * np.abs(fd).max())


def test_truss_fast_emm_terms_equal_generic_strain_space_path():
    from sailctrl.fem.base import ElementGroup
    n, dim = 10, 3
    X = RNG.normal(size=(n, dim))
    conn = np.array([RNG.choice(n, 2, replace=False) for _ in range(25)])
    g = TrussGroup(conn, dim, X, EA=RNG.uniform(1, 10, 25), cable=RNG.uniform(size=25) > 0.4,
                   damping=RNG.uniform(0, 2, 25))
    q0 = X.reshape(-1) + 0.1 * RNG.normal(size=n * dim)
    q1 = q0 + 0.1 * RNG.normal(size=n * dim)
    fast = g.emm_terms(q0, q1, 0.01)
    slow = ElementGroup.emm_terms(g, q0, q1, 0.01)
    assert np.any(fast[2]["gonzalez"])                       # some cables cross the slack limit
    assert np.allclose(fast[0], slow[0], rtol=1e-12, atol=1e-12 * np.abs(slow[0]).max())
    assert np.allclose(fast[1](), slow[1](), rtol=1e-12, atol=1e-12 * np.abs(slow[1]()).max())
    for key in ("regime0", "regime1", "gonzalez"):
        assert np.array_equal(fast[2][key], slow[2][key])
