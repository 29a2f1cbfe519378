"""Empirical gramians.  Truths: Lyapunov solutions, exact Hankel values, the seed's table."""

import concurrent.futures as cf

import control as ct
import numpy as np
import pytest

import sailctrl
from sailctrl import (ParameterError, RotationError, ShapeError, TrajectoryDivergedError,
                      empirical_gramians)
from conftest import random_stable


def lyap_pair(sys):
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    return ct.lyap(A, B @ B.T), ct.lyap(A.T, C.T @ C)


def relerr(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def hankel(wc, wo):
    ev = np.sort(np.linalg.eigvals(wc @ wo).real)[::-1]
    return np.sqrt(np.clip(ev, 0, None))


@pytest.mark.parametrize("n,m,p,seed", [(3, 1, 1, 0), (6, 2, 3, 1), (10, 3, 2, 2)])
def test_linear_equals_lyapunov(n, m, p, seed):
    """Truth: W_c, W_o solve A W + W A^T + B B^T = 0 and A^T W + W A + C^T C = 0."""
    sys = random_stable(n, m, p, seed)
    Wc, Wo = lyap_pair(sys)
    g = empirical_gramians(sys, t_final=60.0, dt=0.005, executor="serial", progress=False)
    assert relerr(g.wc, Wc) <= 1e-3
    assert relerr(g.wo, Wo) <= 1e-3
    hs, hs_exact = hankel(g.wc, g.wo), hankel(Wc, Wo)
    np.testing.assert_allclose(hs, hs_exact, rtol=1e-3, atol=1e-6 * hs_exact[0])


def test_magnitudes_and_state_scales_keep_lyapunov():
    """Normalization: several magnitudes and per-state scales leave a linear result unchanged."""
    sys = random_stable(5, 2, 2, 7)
    Wc, Wo = lyap_pair(sys)
    g = empirical_gramians(sys, t_final=60.0, dt=0.01, magnitudes=[0.01, 0.5, 3.0],
                           state_scales=[1, 10, 0.1, 2, 5], executor="serial", progress=False)
    assert relerr(g.wc, Wc) <= 1e-3 and relerr(g.wo, Wo) <= 1e-3


def test_input_scales_weight_inputs():
    """Truth: with input scales D the controllability gramian is that of (A, B D)."""
    sys = random_stable(4, 2, 1, 3)
    D = np.array([2.0, 0.5])
    A, B = np.asarray(sys.A), np.asarray(sys.B) * D
    g = empirical_gramians(sys, t_final=60.0, dt=0.01, input_scales=D, which="wc",
                           executor="serial", progress=False)
    assert relerr(g.wc, ct.lyap(A, B @ B.T)) <= 1e-3
    assert g.wo is None


def test_subspace_restricts_observability():
    """Truth: perturbations in span(Phi) give Phi Phi^T W_o Phi Phi^T."""
    sys = random_stable(6, 1, 2, 4)
    _, Wo = lyap_pair(sys)
    Q, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((6, 6)))
    g_full = empirical_gramians(sys, t_final=60.0, dt=0.01, subspace=Q, which="wo",
                                executor="serial", progress=False)
    assert relerr(g_full.wo, Wo) <= 1e-3
    Phi = Q[:, :3]
    g = empirical_gramians(sys, t_final=60.0, dt=0.01, subspace=Phi, which="wo",
                           executor="serial", progress=False)
    P = Phi @ Phi.T
    assert relerr(g.wo, P @ Wo @ P) <= 1e-3
    assert g.options["runs"] == 2 * 3


def test_custom_rotations():
    """Random orthogonal rotation sets still give the Lyapunov gramians of a linear system."""
    sys = random_stable(3, 3, 3, 5)
    Wc, Wo = lyap_pair(sys)
    rng = np.random.default_rng(1)
    rots = [np.linalg.qr(rng.standard_normal((3, 3)))[0] for _ in range(3)]
    g = empirical_gramians(sys, t_final=60.0, dt=0.01, rotations=rots, executor="serial",
                           progress=False)
    assert relerr(g.wc, Wc) <= 1e-3 and relerr(g.wo, Wo) <= 1e-3


def test_non_affine_input_uses_pulse():
    """A non-input-affine system gets a pulse of area c over dt; O(delta^2) close to linear."""
    import casadi as ca
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    A = np.array([[-1.0, 0.3], [0.0, -0.7]])
    B = np.array([[1.0], [0.5]])
    xdot = ca.mtimes(ca.DM(A), x) + ca.DM(B) * (u + 0.01 * u**2)
    sys = sailctrl.SymbolicSystem(x, u, xdot, x[0])
    assert not sys.is_input_affine()
    g = empirical_gramians(sys, t_final=40.0, dt=0.005, magnitudes=[0.005], which="wc",
                           executor="serial", progress=False)
    assert relerr(g.wc, ct.lyap(A, B @ B.T)) <= 3e-3


def test_executors_give_identical_results():
    """Determinism: serial, thread pool and the default process pool agree bit for bit."""
    sys = random_stable(4, 2, 2, 9)
    kw = dict(t_final=20.0, dt=0.01, magnitudes=[0.3, 1.0], progress=False)
    g0 = empirical_gramians(sys, executor="serial", **kw)
    with cf.ThreadPoolExecutor(3) as pool:
        g1 = empirical_gramians(sys, executor=pool, **kw)
    g2 = empirical_gramians(sys, **kw)
    for g in (g1, g2):
        assert np.array_equal(g.wc, g0.wc) and np.array_equal(g.wo, g0.wo)


def test_generic_nonlinear_iosystem():
    """Any control.NonlinearIOSystem (numeric RK4 path) gives the Lyapunov result when linear.

    With 100 RK4 steps per unit time the result is within 1e-3 of the Lyapunov solution."""
    A = np.array([[-1.0, 1.0], [0.0, -2.0]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[1.0, 0.0]])
    # float() keeps CasADi from tracing it: this exercises the numeric (NumpyRK4) path
    sys = ct.nlsys(lambda t, x, u, p: np.array([float(v) for v in A @ x + B @ u]),
                   lambda t, x, u, p: C @ x, states=2, inputs=1, outputs=1)
    assert not sailctrl.is_symbolic(sailctrl.as_symbolic(sys))
    g = empirical_gramians(sys, t_final=30.0, dt=0.01, executor="serial", progress=False)
    assert g.options["integrator"] == "NumpyRK4"
    assert relerr(g.wc, ct.lyap(A, B @ B.T)) <= 1e-3
    assert relerr(g.wo, ct.lyap(A.T, C.T @ C)) <= 1e-3


def test_bad_arguments_are_named():
    sys = random_stable(3, 1, 1, 0)
    kw = dict(t_final=1.0, dt=0.1, executor="serial", progress=False)
    with pytest.raises(RotationError, match="not orthogonal"):
        empirical_gramians(sys, rotations=([[2.0]], "pm"), **kw)
    with pytest.raises(RotationError, match="3x3"):
        empirical_gramians(sys, rotations=("pm", [np.eye(2)]), **kw)
    with pytest.raises(ParameterError, match="magnitudes"):
        empirical_gramians(sys, magnitudes=[0.4, -1.0], **kw)
    with pytest.raises(ParameterError, match="magnitudes"):
        empirical_gramians(sys, magnitudes=[0.0], **kw)
    with pytest.raises(ParameterError, match=r"dt must be in \(0, t_final\]"):
        empirical_gramians(sys, t_final=1.0, dt=1.5, executor="serial", progress=False)
    with pytest.raises(ShapeError, match="subspace"):
        empirical_gramians(sys, subspace=np.ones((3, 2)), **kw)
    with pytest.raises(ShapeError, match="x_eq"):
        empirical_gramians(sys, x_eq=[0.0, 0.0], **kw)
    with pytest.raises(ParameterError, match="centering"):
        empirical_gramians(sys, centering="median", **kw)


def test_divergence_is_reported_with_the_run():
    """An unstable system: a clear error naming the run and the time, never garbage."""
    sys = ct.ss([[0.5, 0.0], [0.0, -1.0]], [[1.0], [1.0]], [[1.0, 1.0]], [[0.0]])
    with pytest.raises(TrajectoryDivergedError, match=r"controllability run: input 0.*t = \d+") as ei:
        empirical_gramians(sys, t_final=100.0, dt=0.01, executor="serial", progress=False)
    assert 20.0 < ei.value.time < 40.0     # |x| = 0.4 e^{t/2} passes 1e6 near t = 29.5 s


def test_rods5_hankel_values_match_the_seed(rods5):
    """Published truth: the seed's normalized Hankel values 0.502, 0.410, 0.019, 0.008 (mag 0.4).

    Two modes dominate (seed 0.912, ours 0.974); the second value differs most (0.467 vs 0.410),
    the tails agree to 0.005.
    """
    g = empirical_gramians(rods5, t_final=400.0, dt=0.05, magnitudes=[0.4], progress=False)
    hs = hankel(g.wc, g.wo)
    hs = hs / hs.sum()
    seed = np.array([0.502, 0.410, 0.019, 0.008])
    assert abs(hs[0] - seed[0]) < 0.01
    assert abs(hs[1] - seed[1]) < 0.06
    np.testing.assert_allclose(hs[2:4], seed[2:4], atol=0.005)
    assert hs[:2].sum() > 0.9 and hs[4:].sum() < 0.01


def test_a_horizon_not_a_whole_number_of_steps_spreads_the_samples():
    # x' = -x + u over 20.1 s at dt 0.0101 (1990.1 steps): the samples spread at
    # 20.1 / 1991 s as simulate does (an error before session 27)
    import control as ct
    from sailctrl.errors import SampleStepWarning
    sys = ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.warns(SampleStepWarning, match="1991 steps"):
        g = empirical_gramians(sys, t_final=20.1, dt=0.0101, executor="serial",
                               progress=False)
    h = 20.1 / 1991
    assert g.options["dt"] == pytest.approx(h, rel=1e-12)
    # the trapezoid rule on exp(-2t) at h: (h / 2) coth(h), less the tail beyond 20.1 s
    assert g.wc[0, 0] == pytest.approx(0.5 * h / np.tanh(h), rel=1e-6)
