"""Kelvin-Voigt film damping: hand solution, CasADi = numpy, dissipation in the EMM, slack = off."""

import numpy as np
import pytest

from sailctrl.fem import MembraneGroup, Structure, TrussGroup
from sailctrl.integrate import EnergyMomentumIntegrator

E_, NU, T, BETA = 3.0e9, 0.3, 7.5e-6, 0.05


def triangle(dim=3, beta=BETA):
    X = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])[:, :dim]
    return X, MembraneGroup([[0, 1, 2]], dim, X, E_, NU, T, damping=beta)


def test_damping_stress_of_uniform_biaxial_stretching_hand_solution():
    """Truth: x = lam X, xdot = lamdot X: E = (lam^2 - 1)/2 I, Edot = lam lamdot I, so the
    damping force over the elastic force is beta lam lamdot / ((1 + nu) e) (both biaxial)."""
    X, g = triangle()
    lam, lamdot = 1.001, 2e-4
    q, v = (lam * X).reshape(-1), (lamdot * X).reshape(-1)
    f_el = g.element_forces(q)
    f_d = g.element_forces(q, v) - f_el
    e = 0.5 * (lam * lam - 1.0)
    ratio = BETA * lam * lamdot / ((1.0 + NU) * e)
    assert np.allclose(f_d, ratio * f_el, rtol=1e-12, atol=1e-12 * np.abs(f_el).max())
    # a rigid rotation rate strains nothing: no damping force
    w = np.cross([0.0, 0.0, 0.7], lam * X).reshape(-1)
    assert np.max(np.abs(g.element_forces(q, w) - f_el)) <= 1e-12 * np.abs(f_el).max()


def test_slack_film_is_not_damped_and_casadi_kernel_equals_numpy():
    X, g = triangle()
    q = (0.99 * X).reshape(-1)                                   # uniform compression: slack
    v = np.random.default_rng(3).normal(size=9)
    assert np.all(g.element_forces(q, v) == 0.0)
    rng = np.random.default_rng(5)
    f = g.casadi_function()
    for _ in range(5):                                          # taut and wrinkled states
        F = np.eye(3) + 0.01 * rng.normal(size=(3, 3))
        qq = (X @ F.T).reshape(-1)
        vv = rng.normal(size=9) * 1e-3
        num = g.element_forces(qq, vv)[0]
        sym = np.asarray(f(g.gather(qq)[0].reshape(-1), g.gather(vv)[0].reshape(-1),
                           g.parameters()[:, 0])).ravel()
        assert np.allclose(sym, num, rtol=1e-12, atol=1e-12 * np.abs(num).max())


def test_bad_damping_is_refused():
    X = np.eye(3)
    with pytest.raises(ValueError, match="damping"):
        MembraneGroup([[0, 1, 2]], 3, X, E_, NU, T, damping=-1.0)


def test_damped_film_dissipates_in_the_energy_momentum_step_and_keeps_momenta():
    """Truth: discrete dissipation E1 - E0 = -sum c (E1 - E0)^2 / h <= 0 per step; the
    damping is internal and frame invariant, so linear and angular momentum stay exact."""
    X = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0],
                  [1.5, 0, 0], [0, 1.5, 0], [-1.5, 0, 0], [0, -1.5, 0]], float)
    m = np.array([1.0, 0.1, 0.1, 0.1, 0.1, 0.2, 0.2, 0.2, 0.2])
    mem = MembraneGroup([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]], 3, X, 1e5, 0.3, 1e-3,
                        damping=0.01)
    cab = TrussGroup([[1, 5], [2, 6], [3, 7], [4, 8]], 3, X, 50.0, cable=True, name="cable")
    s = Structure(X, m, [mem, cab])
    V = np.cross([0.0, 0.0, 2.0], X)
    V[1, 0], V[2, 1], V[5, 2] = 0.3, -0.2, 0.3
    x0 = np.concatenate([X.ravel(), V.ravel()])
    res = EnergyMomentumIntegrator(s, tol=1e-12).integrate(x0, 3.0, 2e-3)
    assert res.success
    E = np.array([s.energy(x) for x in res.x])
    L = np.array([s.angular_momentum(x) for x in res.x])
    P = np.array([s.linear_momentum(x) for x in res.x])
    assert np.all(np.diff(E) <= 1e-12 * E[0])
    assert E[-1] < E[0] * (1 - 1e-3)
    assert np.max(np.abs(L - L[0])) <= 1e-10 * np.linalg.norm(L[0])
    assert np.max(np.abs(P - P[0])) <= 1e-10 * np.abs(P[0]).max() + 1e-12


@pytest.mark.parametrize("kind", ["membrane", "cable"])
def test_step_damping_force_is_continuous_where_the_midpoint_strain_goes_slack(kind):
    """Truth: the step's damping on/off state is the start state's, so the damping part of the
    algorithmic force is continuous in q1 (Newton cannot converge across a jump).  Start taut,
    end states q1 on both sides of the point where the midpoint strain turns slack, 2e-9
    apart: the damping force c (E1 - E0)/h is the same on both sides to 1e-4 (E1 - E0 moves
    by 2e-6 of itself), where a
    switch at the midpoint strain would drop all of it."""
    h = 1e-2
    if kind == "membrane":
        X, g = triangle(beta=0.05)
        e0 = 1.0005                                       # biaxially taut start, e = 5e-4
    else:
        X = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
        g = TrussGroup([[0, 1]], 3, X, 50.0, cable=True, damping=2.0)
        e0 = 1.001
    q0 = (e0 * X).reshape(-1)
    lam_m = np.sqrt(2.0 - e0 ** 2)                        # E0 + E1 = 0: midpoint strain zero

    def damping_force(lam):
        q1 = (lam * X).reshape(-1)
        return g.emm_terms(q0, q1, h)[0] - g.emm_terms(q0, q1, h, with_damping=False)[0]

    lo, hi = damping_force(lam_m - 1e-9), damping_force(lam_m + 1e-9)
    assert np.abs(lo).max() > 1e-3                        # a real damping force on both sides
    assert np.abs(hi - lo).max() <= 1e-4 * np.abs(lo).max()   # E1 - E0 itself moves 2e-6
