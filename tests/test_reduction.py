"""Reduction: balanced truncation, POD, Petrov-Galerkin projection.

Truths used:
- Hankel values of a linear system are sqrt(eig(Wc Wo)) (Lyapunov gramians).
- Balanced bases diagonalize both gramians: W^T Wc W = V^T Wo V = diag(hsv[:k]).
- The H-infinity (hence L2-gain) error of balanced truncation is at most 2 * sum of the
  discarded Hankel values; checked on frequency grids and on a simulated L2 error.
- The reduced dynamics are W^T f(x_eq + V z, u) and the output h(x_eq + V z, u),
  checked against the full model's own numerical functions.
- POD of exactly low-rank data recovers its range and its singular values.
"""

import pickle
import warnings

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

import sailctrl
from sailctrl import OrderError, ParameterError, ShapeError
from sailctrl.reduction import (BalancedTruncationReductor, HankelPairWarning, psd_factor,
                                petrov_galerkin_projection)


def stable_system(n, m, p, seed, margin=0.3):
    """Seeded random stable continuous-time system."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) / np.sqrt(n)
    A -= (np.max(np.linalg.eigvals(A).real) + margin) * np.eye(n)
    return ct.ss(A, rng.standard_normal((n, m)), rng.standard_normal((p, n)),
                 np.zeros((p, m)))


def lyap_gramians(A, B, C):
    return ct.lyap(A, B @ B.T), ct.lyap(A.T, C.T @ C)


def exact(sys):
    return lyap_gramians(np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C))


def hinf_error(A, B, C, D, Ar, Br, Cr, Dr, w):
    """max over the grid w of sigma_max(G(jw) - Gr(jw))."""
    n, k = A.shape[0], Ar.shape[0]
    worst = 0.0
    for wi in w:
        G = C @ np.linalg.solve(1j * wi * np.eye(n) - A, B) + D
        Gr = Cr @ np.linalg.solve(1j * wi * np.eye(k) - Ar, Br) + Dr
        worst = max(worst, np.linalg.norm(G - Gr, 2))
    return worst


SIZES = [(4, 1, 1, 0), (8, 2, 2, 1), (12, 1, 3, 2), (20, 3, 2, 3)]


@pytest.mark.parametrize("n,m,p,seed", SIZES)
def test_hsv_equal_sqrt_eig_of_gramian_product(n, m, p, seed):
    """hsv == sqrt(eig(Wc Wo)), descending, not normalized (rel. err. 1e-8)."""
    sys = stable_system(n, m, p, seed)
    wc, wo = exact(sys)
    rom = sailctrl.balanced_truncation(sys, order=1, gramians=(wc, wo))
    ref = np.sort(np.sqrt(np.abs(np.linalg.eigvals(wc @ wo).real)))[::-1]
    assert rom.hsv.shape == (n,)
    assert np.all(np.diff(rom.hsv) <= 0)
    # eig of the unsymmetric product Wc Wo is itself inaccurate for the small values (errors
    # ~1e-8 absolute were seen for n = 20), so relative accuracy 1e-8 is asked of the values
    # above 1e-3 * hsv[0]; all values are compared with an independent square-root
    # computation (Cholesky factors, svd(Lo^T Lc)) to 1e-10 * hsv[0].
    big = ref > 1e-3 * ref[0]
    assert np.max(np.abs(rom.hsv[big] - ref[big]) / ref[big]) < 1e-8
    chol = np.linalg.svd(np.linalg.cholesky(wo).T @ np.linalg.cholesky(wc), compute_uv=False)
    assert np.max(np.abs(rom.hsv - chol)) < 1e-10 * ref[0]


@pytest.mark.parametrize("n,m,p,seed", SIZES)
def test_balancing_bases(n, m, p, seed):
    """W^T V = I and the balanced gramians are diag(hsv[:k])."""
    sys = stable_system(n, m, p, seed)
    wc, wo = exact(sys)
    k = max(1, n // 2)
    rom = sailctrl.balanced_truncation(sys, order=k, gramians=(wc, wo))
    V, W = rom.V, rom.W
    assert V.shape == W.shape == (n, k)
    assert np.max(np.abs(W.T @ V - np.eye(k))) < 1e-10
    S = np.diag(rom.hsv[:k])
    scale = rom.hsv[0]
    assert np.max(np.abs(W.T @ wc @ W - S)) < 1e-9 * scale
    assert np.max(np.abs(V.T @ wo @ V - S)) < 1e-9 * scale
    assert rom.error_bound == pytest.approx(2 * rom.hsv[k:].sum(), rel=1e-14)


def test_a_reduced_model_is_reduced_again_about_its_own_equilibrium():
    """A reduced model is a system like any other: reduced again, about its ``z_eq`` (its
    ``x_eq`` is the full offset).  Truth: a balanced truncation of a balanced system is
    balanced with the leading Hankel values (the truncated Lyapunov equations hold with
    Sigma_1), and a Galerkin projection on the leading unit vectors keeps the leading block."""
    sys = stable_system(8, 2, 2, 5)
    rom = sailctrl.balanced_truncation(sys, order=4, gramians=exact(sys))
    A, B, C, _ = rom.linearize_matrices()
    wc, wo = lyap_gramians(A, B, C)
    again = sailctrl.balanced_truncation(rom, order=2, gramians=(wc, wo))
    np.testing.assert_allclose(again.hsv, rom.hsv[:4], rtol=1e-8)
    assert again.x_eq.shape == (4,) and again.nstates == 2
    np.testing.assert_allclose(again.reconstruct(np.zeros(2)), rom.z_eq, atol=1e-14)
    sub = sailctrl.galerkin_projection(rom, np.eye(4)[:, :2])
    np.testing.assert_allclose(sub.linearize_matrices()[0], A[:2, :2], atol=1e-12)


@pytest.mark.parametrize("n,m,p,seed", SIZES)
def test_error_bound_hinf_on_frequency_grid(n, m, p, seed):
    """sup_w ||G - Gr|| <= 2 sum(discarded hsv) and >= hsv[k] (grid, so a lower estimate)."""
    sys = stable_system(n, m, p, seed)
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    for k in (1, n // 2, n - 1):
        rom = sailctrl.balanced_truncation(sys, order=k, gramians=exact(sys))
        Ar, Br, Cr, Dr = rom.linearize_matrices()
        w = np.concatenate([[0.0], np.logspace(-3, 3, 400)])
        err = hinf_error(A, B, C, D, Ar, Br, Cr, Dr, w)
        assert err <= rom.error_bound + 1e-9 * rom.hsv[0]  # equality for k = n - 1
        assert err >= 0.9 * rom.hsv[k]  # sigma_{k+1} <= ||G - Gr||_inf (grid may miss peak)


@pytest.mark.parametrize("n,m,p,seed", SIZES[:3])
def test_error_bound_simulated_l2(n, m, p, seed):
    """||y - yr||_2 <= 2 sum(discarded hsv) ||u||_2 for a random input (fine-grid simulation)."""
    sys = stable_system(n, m, p, seed)
    k = max(1, n // 3)
    rom = sailctrl.balanced_truncation(sys, order=k, gramians=exact(sys))
    Ar, Br, Cr, Dr = rom.linearize_matrices()
    A, B, C = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C))
    # error system [A 0; 0 Ar], [B; Br], [C -Cr]
    Ae = sla.block_diag(A, Ar)
    Be = np.vstack([B, Br])
    Ce = np.hstack([C, -Cr])
    err_sys = ct.ss(Ae, Be, Ce, np.zeros((p, m)))
    rng = np.random.default_rng(100 + seed)
    dt, t_on = 0.01, 20.0
    t = np.arange(0.0, t_on + 60.0, dt)  # decay margin 0.3 -> e^{-18} after the input
    freqs = rng.uniform(0.1, 3.0, size=(m, 6))
    phases = rng.uniform(0, 2 * np.pi, size=(m, 6))
    u = np.sum(np.sin(freqs[:, :, None] * t + phases[:, :, None]), axis=1)
    u *= (t < t_on) * np.sin(np.pi * np.clip(t / t_on, 0, 1)) ** 2
    e = ct.forced_response(err_sys, T=t, U=u).outputs.reshape(p, -1)
    l2 = lambda s: np.sqrt(np.trapezoid(np.sum(np.atleast_2d(s) ** 2, axis=0), t))  # noqa
    assert 0 < l2(e) <= rom.error_bound * l2(u)


def test_reduced_linear_dynamics_are_projection():
    """rom.dynamics(z, u) == W^T (A (x_eq + V z) + B u) and rom.output == C x + D u."""
    sys = stable_system(8, 2, 2, 7)
    rom = sailctrl.balanced_truncation(sys, order=3, gramians=exact(sys))
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    rng = np.random.default_rng(0)
    for _ in range(5):
        z, u = rng.standard_normal(3), rng.standard_normal(2)
        x = rom.reconstruct(z)
        np.testing.assert_allclose(rom.dynamics(0.0, z, u), rom.W.T @ (A @ x + B @ u),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(rom.output(0.0, z, u), C @ x + D @ u, rtol=0, atol=1e-12)
    assert list(rom.input_labels) == list(sys.input_labels)
    assert list(rom.output_labels) == list(sys.output_labels)
    assert list(rom.state_labels) == ["z1", "z2", "z3"]
    assert rom.full_nstates == 8


def test_full_order_is_exact():
    """order = n reproduces the transfer function; error bound 0."""
    sys = stable_system(6, 1, 1, 11)
    rom = sailctrl.balanced_truncation(sys, order=6, gramians=exact(sys))
    assert rom.error_bound == 0.0
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    Ar, Br, Cr, Dr = rom.linearize_matrices()
    assert hinf_error(A, B, C, D, Ar, Br, Cr, Dr, np.logspace(-2, 2, 50)) < 1e-9


def test_projection_maps():
    """reduce_state/reconstruct: z -> x -> z is the identity, P = V W^T is a projector."""
    sys = stable_system(10, 1, 1, 5)
    x_eq = np.linspace(-1, 1, 10)
    rom = sailctrl.balanced_truncation(sys, order=4, gramians=exact(sys))
    rom = petrov_galerkin_projection(sys, rom.V, rom.W, x_eq=x_eq)
    rng = np.random.default_rng(3)
    Z = rng.standard_normal((7, 4))
    X = rng.standard_normal((7, 10))
    np.testing.assert_allclose(rom.reduce_state(rom.reconstruct(Z)), Z, atol=1e-10)
    np.testing.assert_allclose(rom.reduce_state(rom.reconstruct(Z[0])), Z[0], atol=1e-10)
    P = rom.projector
    np.testing.assert_allclose(P @ P, P, atol=1e-9 * np.abs(P).max())
    Xp = rom.reconstruct(rom.reduce_state(X))
    np.testing.assert_allclose(Xp, x_eq + (X - x_eq) @ P.T, atol=1e-10)
    np.testing.assert_allclose(rom.reconstruct(np.zeros(4)), x_eq)
    assert rom.reduce_state(X[0]).shape == (4,)
    with pytest.raises(ShapeError, match="x must have shape"):
        rom.reduce_state(np.zeros(9))
    with pytest.raises(ShapeError, match="z must have shape"):
        rom.reconstruct(np.zeros((2, 5)))


def test_tol_selects_smallest_order():
    """tol -> smallest k with 2 sum(hsv[k:]) <= tol."""
    sys = stable_system(10, 1, 1, 21)
    g = exact(sys)
    hsv = sailctrl.balanced_truncation(sys, order=1, gramians=g).hsv
    tails = [2 * hsv[k:].sum() for k in range(11)]
    for k in (2, 4, 7):
        tol = 0.5 * (tails[k] + tails[k - 1])
        rom = sailctrl.balanced_truncation(sys, tol=tol, gramians=g)
        assert rom.nstates == k
        assert rom.error_bound <= tol < tails[k - 1]
    assert sailctrl.balanced_truncation(sys, tol=10 * tails[0], gramians=g).nstates == 1


def test_order_and_parameter_errors(rods5_lyap):
    sys, g = rods5_lyap
    with pytest.raises(OrderError, match=r"order.*11"):
        sailctrl.balanced_truncation(sys, order=11, gramians=g)
    with pytest.raises(OrderError, match=r"order.*0"):
        sailctrl.balanced_truncation(sys, order=0, gramians=g)
    with pytest.raises(OrderError, match="order must be an integer"):
        sailctrl.balanced_truncation(sys, order=2.5, gramians=g)
    with pytest.raises(ParameterError, match="exactly one of order= and tol="):
        sailctrl.balanced_truncation(sys, order=2, tol=0.1, gramians=g)
    with pytest.raises(ParameterError, match="exactly one of order= and tol="):
        sailctrl.balanced_truncation(sys, gramians=g)
    with pytest.raises(ParameterError, match="tol must be a positive"):
        sailctrl.balanced_truncation(sys, tol=-1.0, gramians=g)
    with pytest.raises(ParameterError, match="ignored when gramians= is given"):
        sailctrl.balanced_truncation(sys, order=2, gramians=g, t_final=10.0)
    with pytest.raises(ShapeError, match=r"gramians.wc must have shape \(10, 10\)"):
        sailctrl.balanced_truncation(sys, order=2, gramians=(np.eye(9), np.eye(10)))
    assert issubclass(OrderError, ValueError)


def test_semidefinite_gramians_and_rank():
    """An uncontrollable mode: Wc singular; order <= rank works, order > rank -> OrderError."""
    A = np.diag([-1.0, -2.0, -3.0, -4.0])
    B = np.array([[1.0], [1.0], [1.0], [0.0]])  # mode 4 unreachable
    C = np.ones((1, 4))
    sys = ct.ss(A, B, C, 0)
    g = lyap_gramians(A, B, C)
    L, _ = psd_factor(g[0])
    assert L.shape == (4, 3)
    red = BalancedTruncationReductor(sys, gramians=g)
    assert red.rank() == 3 and red.hankel_values()[3] == 0.0
    rom = red.reduce(order=3)
    np.testing.assert_allclose(rom.W.T @ rom.V, np.eye(3), atol=1e-10)
    with pytest.raises(OrderError, match="order=4 exceeds the numerical rank 3"):
        red.reduce(order=4)


def test_pair_warning():
    """Cutting between nearly equal Hankel values warns and leaves a note."""
    sys = ct.ss(np.diag([-1.0, -2.0, -3.0, -4.0]), np.ones((4, 1)), np.ones((1, 4)), 0)
    d = np.diag([9.0, 4.0, 3.99, 1.0])
    with pytest.warns(HankelPairWarning, match="nearly equal"):
        rom = sailctrl.balanced_truncation(sys, order=2, gramians=(d, d))
    assert any("nearly equal" in s for s in rom.notes)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rom = sailctrl.balanced_truncation(sys, order=3, gramians=(d, d))
    assert rom.notes == []


@pytest.fixture(scope="module")
def rods5_lyap():
    sys = sailctrl.load_model("rods5")
    A, B, C, _ = sys.linearize_matrices()
    return sys, lyap_gramians(A, B, C)


def test_rods5_projection_of_nonlinear_dynamics(rods5_lyap):
    """Reduced rods5: z' = W^T f(x_eq + V z, u), y = h(x_eq + V z, u), to_casadi agrees (1e-12)."""
    sys, g = rods5_lyap
    rom = sailctrl.balanced_truncation(sys, order=4, gramians=g)
    f = rom.to_casadi()
    assert f.name_in() == ["x", "u"] and f.name_out() == ["xdot", "y"]
    rng = np.random.default_rng(1)
    for _ in range(10):
        z = 0.3 * rng.standard_normal(4)
        u = 0.5 * rng.standard_normal(1)
        x = rom.reconstruct(z)
        zdot = rom.dynamics(0.0, z, u)
        y = rom.output(0.0, z, u)
        np.testing.assert_allclose(zdot, rom.W.T @ sys.dynamics(0.0, x, u), rtol=0,
                                   atol=1e-12 * (1 + np.abs(zdot).max()))
        np.testing.assert_allclose(y, sys.output(0.0, x, u), rtol=0, atol=1e-12)
        fx, fy = f(z, u)
        np.testing.assert_allclose(np.asarray(fx).ravel(), zdot, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(fy).ravel(), y, rtol=0, atol=1e-12)
    assert rom.model_file and rom.model_file.endswith("rods5.toml")
    assert list(rom.input_labels) == ["tau"] and list(rom.output_labels) == ["tip_x"]
    assert rom.x_eq.shape == (10,) and rom.initial_state().shape == (4,)
    # pickling (process pools) goes through CasADi serialization
    rom2 = pickle.loads(pickle.dumps(rom))
    np.testing.assert_array_equal(rom2.dynamics(0.0, z, u), zdot)
    np.testing.assert_array_equal(rom2.V, rom.V)


def test_rods5_pair_warning_follows_the_gap(rods5_lyap):
    """rods5's Hankel values come in near-pairs (lightly damped modes); a cut warns exactly
    when the relative gap at the cut is <= 5 % (at order 1 it is ~3 % for the seed's chain)."""
    sys, g = rods5_lyap
    for order in (1, 2, 3):
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            rom = sailctrl.balanced_truncation(sys, order=order, gramians=g)
        gap = (rom.hsv[order - 1] - rom.hsv[order]) / rom.hsv[order - 1]
        warned = any(issubclass(w.category, HankelPairWarning) for w in rec)
        assert warned == (gap <= 0.05), (order, gap)


def test_rods5_empirical_gramians_end_to_end():
    """balanced_truncation computes empirical gramians itself (lazy import) and the ROM
    tracks the full model for a small input (linear-regime error well inside the bound)."""
    sys = sailctrl.load_model("rods5")
    rom = sailctrl.balanced_truncation(sys, order=4, t_final=400.0, dt=0.05,
                                       executor="serial", progress=False)
    assert rom.nstates == 4 and rom.hsv.shape == (10,)
    assert np.all(np.diff(rom.hsv) <= 0)
    assert rom.error_bound == pytest.approx(2 * rom.hsv[4:].sum())
    assert rom.meta["gramian_options"]  # the options travel with the model
    u = [0.02]
    full = sailctrl.simulate(sys, 100.0, dt=0.05, u=u)
    red = sailctrl.simulate(rom, 100.0, dt=0.05, u=u)
    err = np.sqrt(np.trapezoid((full.y - red.y)[:, 0] ** 2, full.t))
    ref = np.sqrt(np.trapezoid(full.y[:, 0] ** 2, full.t))
    assert err < 0.1 * ref


def test_statespace_input_and_labels():
    sys = ct.ss(np.diag([-1.0, -2.0]), [[1.0], [1.0]], [[1.0, 0.5]], 0,
                inputs=["f"], outputs=["pos"], states=["a", "b"])
    rom = sailctrl.balanced_truncation(sys, order=1, gramians=exact(sys))
    assert list(rom.input_labels) == ["f"] and list(rom.output_labels) == ["pos"]
    assert rom.full_state_labels == ["a", "b"]
    assert isinstance(rom, ct.NonlinearIOSystem) and isinstance(rom, sailctrl.SymbolicSystem)


# ---------------------------------------------------------------------------------- POD
def low_rank(n=50, S=200, r=3, seed=0, sv=None):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, r)))
    R, _ = np.linalg.qr(rng.standard_normal((S, r)))
    s = np.asarray(sv if sv is not None else [10.0, 3.0, 1.0][:r])
    return Q, s, Q @ np.diag(s) @ R.T


def test_pod_recovers_subspace():
    """Exactly rank-3 data (+ offset): the basis spans the data's range; sv are exact."""
    Q, s, X = low_rank()
    mean = np.linspace(1, 2, 50)[:, None]
    basis, sv = sailctrl.pod(X - X.mean(axis=1, keepdims=True) + mean)
    assert basis.shape == (50, 3)  # neither order nor energy: the numerical rank
    np.testing.assert_allclose(basis.T @ basis, np.eye(3), atol=1e-12)
    assert np.linalg.norm(basis - Q @ (Q.T @ basis)) < 1e-10  # range(basis) = range(Q)
    basis2, sv2 = sailctrl.pod(X, order=3, center=False)
    np.testing.assert_allclose(sv2[:3], s, rtol=1e-12)
    assert sv2.shape == (50,) and np.all(sv2[3:] < 1e-12)
    np.testing.assert_allclose(np.abs(basis2.T @ Q), np.eye(3), atol=1e-10)


def test_pod_energy_criterion():
    """sv = [10, 3, 1, 0.1]: cumulative energy fractions 0.909, 0.991, 0.99991, 1."""
    _, _, X = low_rank(r=4, sv=[10.0, 3.0, 1.0, 0.1])
    for energy, order in [(0.5, 1), (0.9, 1), (0.95, 2), (0.991, 3), (0.9999, 3),
                          (0.99995, 4), (1.0, 4)]:
        basis, _ = sailctrl.pod(X, energy=energy, center=False)
        assert basis.shape[1] == order, energy


def test_pod_errors():
    _, _, X = low_rank()
    with pytest.raises(OrderError, match="order must be between 1 and the numerical rank 3"):
        sailctrl.pod(X, order=4, center=False)
    with pytest.raises(OrderError, match="got 0"):
        sailctrl.pod(X, order=0)
    for bad in (0.0, 1.5, -0.1):
        with pytest.raises(ParameterError, match="energy must be a fraction"):
            sailctrl.pod(X, energy=bad)
    with pytest.raises(ParameterError, match="at most one of order= and energy="):
        sailctrl.pod(X, order=1, energy=0.9)
    with pytest.raises(ShapeError, match="2-D"):
        sailctrl.pod(np.zeros((3, 4, 5)))
    with pytest.raises(ShapeError, match="no variation"):
        sailctrl.pod(np.ones((5, 10)))
    with pytest.raises(ShapeError, match="finite"):
        sailctrl.pod(np.full((2, 2), np.nan))


def test_galerkin_projection_with_pod_basis():
    """POD ROM of a linear system: z' = V^T (A (x0 + V z) + B u); W = V for orthonormal V,
    W = V (V^T V)^{-1} otherwise."""
    sys = stable_system(12, 1, 1, 4)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    rng = np.random.default_rng(2)
    X = rng.standard_normal((12, 3)) @ rng.standard_normal((3, 40))
    basis, _ = sailctrl.pod(X, order=3)
    x0 = X.mean(axis=1)
    rom = sailctrl.galerkin_projection(sys, basis, x_eq=x0)
    np.testing.assert_array_equal(rom.W, rom.V)
    assert rom.hsv is None and rom.error_bound is None and rom.method == "galerkin"
    z, u = rng.standard_normal(3), rng.standard_normal(1)
    np.testing.assert_allclose(rom.dynamics(0.0, z, u), basis.T @ (A @ (x0 + basis @ z) + B @ u),
                               atol=1e-12)
    rom2 = sailctrl.galerkin_projection(sys, basis @ np.array([[2.0, 1, 0], [0, 1, 0], [0, 0, 3]]))
    np.testing.assert_allclose(rom2.W.T @ rom2.V, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rom2.projector, basis @ basis.T, atol=1e-12)
    with pytest.raises(ShapeError, match=r"basis must have shape \(12, k\)"):
        sailctrl.galerkin_projection(sys, np.zeros((11, 2)))
    with pytest.raises(ParameterError, match="W.T @ V must be the identity"):
        petrov_galerkin_projection(sys, basis, 2 * basis)


def test_python_control_tools_accept_rom(rods5_lyap):
    """A ReducedModel works with python-control's own simulation and linearization."""
    sys, g = rods5_lyap
    rom = sailctrl.balanced_truncation(sys, order=4, gramians=g)
    t = np.linspace(0.0, 5.0, 51)
    resp = ct.input_output_response(rom, t, 0.1 * np.ones_like(t), X0=np.zeros(4),
                                    solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12})
    mine = sailctrl.simulate(rom, 5.0, dt=0.1, u=[0.1])
    np.testing.assert_allclose(mine.y[:, 0], resp.outputs, atol=1e-6)
    lin = ct.linearize(rom, np.zeros(4), [0.0])
    np.testing.assert_allclose(lin.A, rom.linearize_matrices()[0], atol=1e-6)


def test_numeric_system_rejected():
    """Projection needs CasADi expressions: a NonlinearIOSystem whose functions do not take
    symbols (math.tanh calls float() on its argument) is refused."""
    import math
    plain = ct.nlsys(lambda t, x, u, params: [-math.tanh(x[0]) + u[0], -x[1] + u[1]],
                     lambda t, x, u, params: x, states=2, inputs=2, outputs=2)
    with pytest.raises(sailctrl.NotSymbolicError, match="sys must be"):
        sailctrl.galerkin_projection(plain, np.eye(2)[:, :1])
    with pytest.raises(sailctrl.NotSymbolicError):
        sailctrl.balanced_truncation(plain, order=1, gramians=(np.eye(2), np.eye(2)))


def test_mechanical_projection_is_lagrangian_reduction():
    """For M q'' + D q' + K q = B u, the structure-preserving ROM is
    (Phi^T M Phi) r'' + Phi^T D Phi r' + Phi^T K Phi r = Phi^T B u, and r' is exactly z[k:]."""
    from sailctrl.reduction import mechanical_projection
    rng = np.random.default_rng(9)
    nq, k = 6, 2
    mass = rng.uniform(0.5, 2.0, nq)
    M = np.diag(mass)
    R = rng.standard_normal((nq, nq))
    K = R @ R.T + nq * np.eye(nq)
    Dm = 0.1 * K
    Bq = rng.standard_normal((nq, 1))
    A = np.block([[np.zeros((nq, nq)), np.eye(nq)],
                  [-np.linalg.solve(M, K), -np.linalg.solve(M, Dm)]])
    B = np.vstack([np.zeros((nq, 1)), np.linalg.solve(M, Bq)])
    sys = ct.ss(A, B, np.hstack([np.eye(nq)[:1], np.zeros((1, nq))]), 0)
    Phi = rng.standard_normal((nq, k))
    rom = mechanical_projection(sys, Phi, mass=mass)
    Ar, Br, _, _ = rom.linearize_matrices()
    G = Phi.T @ M @ Phi
    np.testing.assert_allclose(Ar[:k, :k], 0, atol=1e-12)
    np.testing.assert_allclose(Ar[:k, k:], np.eye(k), atol=1e-12)
    np.testing.assert_allclose(G @ Ar[k:, :k], -Phi.T @ K @ Phi, atol=1e-10)
    np.testing.assert_allclose(G @ Ar[k:, k:], -Phi.T @ Dm @ Phi, atol=1e-10)
    np.testing.assert_allclose(G @ Br[k:], Phi.T @ Bq, atol=1e-10)
    np.testing.assert_allclose(rom.W.T @ rom.V, np.eye(2 * k), atol=1e-12)
    with pytest.raises(ShapeError, match="mass must have shape"):
        mechanical_projection(sys, Phi, mass=np.ones(5))
