"""Energy-momentum integrator: conservation, discrete gradient, wave speed, failures, FEPlant hooks."""

import numpy as np
import pytest

import sailctrl
from sailctrl.errors import ConvergenceError, TrajectoryDivergedError
from sailctrl.fem import MembraneGroup, PenaltySprings, Structure, TrussGroup
from sailctrl.fem.membrane import WRINKLED
from sailctrl.integrate import EMMResult, EnergyMomentumIntegrator


def spinning_sail(damping=0.0):
    """A free-floating 3-D sail: 4 membrane triangles, 4 corner cables to tip masses."""
    X = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0],
                  [1.5, 0, 0], [0, 1.5, 0], [-1.5, 0, 0], [0, -1.5, 0]], float)
    m = np.array([1.0, 0.1, 0.1, 0.1, 0.1, 0.2, 0.2, 0.2, 0.2])
    mem = MembraneGroup([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]], 3, X, 1e5, 0.3, 1e-3)
    cab = TrussGroup([[1, 5], [2, 6], [3, 7], [4, 8]], 3, X, 50.0, cable=True, damping=damping,
                     name="cable")
    s = Structure(X, m, [mem, cab])
    V = np.cross([0.0, 0.0, 2.0], X)          # spin about z at 2 rad/s
    V[5, 2], V[1, 2], V[7, 0] = 0.3, -0.2, 0.2  # out-of-plane and in-plane disturbances
    return s, np.concatenate([X.ravel(), V.ravel()])


def test_conservation_spinning_3d_sail_with_cables_and_wrinkling():
    s, x0 = spinning_sail()
    integ = EnergyMomentumIntegrator(s, tol=1e-12)
    res = integ.integrate(x0, 10.0, 1e-3)          # 10^4 steps
    assert isinstance(res, EMMResult) and res.success and res.x.shape == (10001, 54)
    E = np.array([s.energy(x) for x in res.x])
    L = np.array([s.angular_momentum(x) for x in res.x])
    P = np.array([s.linear_momentum(x) for x in res.x])
    assert np.max(np.abs(E - E[0])) / E[0] <= 1e-8
    assert np.max(np.abs(L - L[0])) <= 1e-10 * np.linalg.norm(L[0])
    assert np.max(np.abs(P - P[0])) <= 1e-10 * np.sum(s.node_mass) * np.abs(x0[27:]).max()
    # the run really is non-smooth: wrinkled membranes and the Gonzalez correction were used
    mem = s.group("membrane")
    wr = sum(np.count_nonzero(mem.regime(mem.strain(mem.gather(x[:27]))) == WRINKLED)
             for x in res.x[::50])
    assert wr > 0 and res.gonzalez > 100
    assert res.newton_iterations.shape == (10000,) and res.newton_iterations.min() >= 1


def test_single_large_step_is_a_discrete_gradient_across_regime_switches():
    s, x0 = spinning_sail()
    integ = EnergyMomentumIntegrator(s, tol=1e-13)
    q0, v0 = x0[:27], x0[27:] * 20      # a violent step: cables and membranes switch state
    q1, v1, it, info = integ.step(q0, v0, 0.05, np.zeros(0))
    switched = sum(int(np.count_nonzero(i["regime0"] != i["regime1"])) for i in info)
    assert switched > 0
    E0 = s.kinetic_energy(v0) + s.strain_energy(q0)
    E1 = s.kinetic_energy(v1) + s.strain_energy(q1)
    assert abs(E1 - E0) <= 1e-11 * E0
    L0 = s.angular_momentum(np.concatenate([q0, v0]))
    L1 = s.angular_momentum(np.concatenate([q1, v1]))
    assert np.allclose(L0, L1, rtol=0, atol=1e-12 * np.linalg.norm(L0))


def test_damped_cables_dissipate_but_keep_angular_momentum():
    s, x0 = spinning_sail(damping=0.5)
    res = EnergyMomentumIntegrator(s, tol=1e-12).integrate(x0, 2.0, 2e-3)
    E = np.array([s.energy(x) for x in res.x])
    assert np.all(np.diff(E) <= 1e-12 * E[0]) and E[-1] < E[0] * (1 - 1e-4)
    L = np.array([s.angular_momentum(x) for x in res.x])
    assert np.max(np.abs(L - L[0])) <= 1e-10 * np.linalg.norm(L[0])


def test_wave_speed_in_taut_string():
    n, Lspan, EA, stretch = 40, 1.0, 100.0, 1.01
    X = np.stack([np.linspace(0, Lspan, n + 1), np.zeros(n + 1)], axis=1)
    L0 = Lspan / n / stretch
    mu = 0.02                                    # kg per (deformed) metre
    m = np.full(n + 1, mu * Lspan / n)
    cab = TrussGroup(np.stack([np.arange(n), np.arange(1, n + 1)], 1), 2, X, EA,
                     rest_length=L0, cable=True)
    sp = PenaltySprings(2, n + 1, fixed=[(0, 1e6, X[0]), (n, 1e6, X[n])])
    s = Structure(X, m, [cab], sp)
    T = cab.axial_force(X.reshape(-1))[0]
    assert T == pytest.approx(EA * ((stretch ** 2 - 1) / 2) * stretch, rel=1e-12)
    c = np.sqrt(T / mu)
    period = 2 * Lspan / c                       # fundamental mode
    Y = 1e-4 * np.sin(np.pi * X[:, 0] / Lspan)
    q0 = np.stack([X[:, 0], Y], 1).reshape(-1)
    dt = period / 400
    res = EnergyMomentumIntegrator(s).integrate(np.concatenate([q0, 0 * q0]), 3 * period, dt)
    y = res.x[:, 2 * (n // 2) + 1]               # mid-span transverse displacement
    idx = np.nonzero((y[:-1] > 0) & (y[1:] <= 0))[0]
    tc = res.t[idx] + dt * y[idx] / (y[idx] - y[idx + 1])     # downward zero crossings
    measured = np.mean(np.diff(tc))
    c_meas = 2 * Lspan / measured
    assert len(tc) >= 2
    assert abs(c_meas / c - 1) <= 0.01


def test_convergence_error_names_time_and_residual_and_cuts_happen():
    s, x0 = spinning_sail()
    x = x0.copy()
    x[27:] *= 50
    integ = EnergyMomentumIntegrator(s, max_iter=1, max_cuts=0)
    with pytest.raises(ConvergenceError, match=r"t = .*residual"):
        integ.integrate(x, 0.2, 0.05)
    res = integ.integrate(x, 0.2, 0.05, raise_errors=False)
    assert res.status == "failed" and "Newton" in res.message and np.isnan(res.x[-1]).all()
    ok = EnergyMomentumIntegrator(s, max_iter=3, max_cuts=8).integrate(x, 0.2, 0.05)
    assert ok.success and ok.step_cuts > 0


def test_divergence_is_reported():
    s, x0 = spinning_sail()
    integ = EnergyMomentumIntegrator(s, divergence=0.5)
    x = x0.copy()
    x[27:30] = [40.0, 0.0, 0.0]                  # hub flies off
    with pytest.raises(TrajectoryDivergedError, match="diverged at t ="):
        integ.integrate(x, 1.0, 0.01)


# -- FEPlant hooks --------------------------------------------------------------------------
def test_feplant_dynamics_impulse_and_free_response():
    plant = sailctrl.load_model("gossamer_case1")
    s = plant.structure
    n = plant.nstates
    assert plant.x_eq.shape == (n,) and plant.u_eq.shape == (1,)
    # symbolic dynamics == numeric internal forces
    rng = np.random.default_rng(3)
    x = plant.x_eq + 1e-3 * rng.normal(size=n)
    xdot = plant.dynamics(0.0, x, [0.2])
    q, v = x[:s.ndof], x[s.ndof:]
    acc = (s.external_force(q, [0.2]) - s.internal_force(q, v)) / s.mass
    assert np.allclose(xdot[:s.ndof], v, rtol=0, atol=0)
    assert np.allclose(xdot[s.ndof:], acc, rtol=1e-10, atol=1e-9 * np.abs(acc).max())
    # an impulse is a pure couple on the hub: angular momentum du, no linear momentum
    x1 = plant.impulse_state(plant.x_eq, [0.05])
    assert np.allclose(x1[:s.ndof], plant.x_eq[:s.ndof])
    assert plant.angular_momentum(x1) == pytest.approx(0.05, rel=1e-12)
    assert np.allclose(plant.linear_momentum(x1), 0.0, atol=1e-15)
    X = plant.free_response(np.vstack([x1, plant.x_eq]), 0.05, 1e-3)
    assert X.shape == (2, 51, n) and X.dtype == float
    assert np.all(X[1] == plant.x_eq)            # rest stays at rest
    E = plant.energy(X[0])
    assert np.all(np.diff(E) <= 1e-12)           # damped, unforced: energy never grows
    P = plant.positions(X[0, -1])
    assert P.shape == (s.nnodes, 2)
    assert np.allclose(plant.state_from(P, plant.velocities(X[0, -1])), X[0, -1])


def test_undamped_gossamer_conserves_energy_with_pin_cluster_and_cables():
    plant = sailctrl.load_model("gossamer_case1", **{"lattice.rod_damping": 0.0,
                                                     "lattice.cable_damping": 0.0})
    x1 = plant.impulse_state(plant.x_eq, [0.05])
    res = plant.simulate_emm(x1, 0.5, 1e-3)
    E = plant.energy(res.x)
    assert res.success and res.regime_switches > 0          # cables go slack and taut
    assert np.max(np.abs(E - E[0])) <= 1e-9 * E[0]
    # the hub's rigid cluster stays rigid to the penalty's accuracy
    s = plant.structure
    link = s.group("link")
    P = plant.positions(res.x[-1]).reshape(-1)
    strain = link.strain(link.gather(P))
    assert np.max(np.abs(strain)) < 1e-3


def test_simulate_hook_with_feedback_input():
    plant = sailctrl.load_model("gossamer_case2")
    x0 = plant.impulse_state(plant.x_eq, [0.05])
    free = sailctrl.simulate(plant, 0.1, dt=1e-3, x0=x0)
    assert free.success and free.x.shape == (101, 56) and free.y.shape == (101, 4)
    assert free.info["method"] == "energy-momentum"
    assert np.allclose(free.x, plant.free_response(x0, 0.1, 1e-3)[0])
    gain = -0.2
    fb = sailctrl.simulate(plant, 0.1, dt=1e-3, x0=x0, u=lambda t, y: [gain * y[3]])
    assert fb.success
    # zero-order hold of u(t, y); the last sample repeats the held input (as the reduced
    # models' and the sail's runs record it)
    assert np.allclose(fb.u[:-1, 0], gain * fb.y[:-1, 3])
    assert fb.u[-1, 0] == fb.u[-2, 0]
    assert not np.allclose(fb.y[-1], free.y[-1])


@pytest.mark.slow
def test_membrane10_seed_release_run():
    """The seed's Fig. 13 run: node A displaced 0.5 mm in x and y and released, 0.1 s."""
    plant = sailctrl.load_model("membrane10")
    res = plant.simulate_emm(plant.meta["x0_excited"], 0.1, 1e-4)
    assert res.success
    E = plant.energy(res.x)
    assert np.max(np.abs(E - E[0])) <= 1e-8 * E[0]          # undamped: conserved
    xB = res.x[:, :plant.ndof].reshape(len(res.t), -1, 2)[:, plant.meta["node_B"], 0] - 1.0
    assert np.all(np.isfinite(xB)) and np.max(np.abs(xB)) > 0


def test_reused_fill_reducing_order_solves_the_same_systems():
    """The Newton matrix keeps its pattern: the order computed once is reused; the solves equal
    a fresh direct solve to round-off, and a new pattern recomputes the order."""
    import scipy.sparse as sps
    import scipy.sparse.linalg as spla

    from sailctrl.integrate.energy_momentum import _PermutedLU
    s, x0 = spinning_sail()
    integ = EnergyMomentumIntegrator(s, tol=1e-12, linear_solver="superlu")
    q0, v0 = x0[:27], x0[27:]
    rng = np.random.default_rng(4)
    for k in range(3):
        q1 = q0 + 0.01 * (1.0 + 0.1 * k) * v0
        R, parts, _ = integ._residual(q0, v0, q1, 0.01, np.zeros(0), [{} for _ in s.groups])
        J = integ.asm.assemble(parts).tocsc()
        b = rng.normal(size=J.shape[0])
        x = integ._factorize(J).solve(b)
        ref = spla.spsolve(J, b)
        assert np.max(np.abs(x - ref)) <= 1e-10 * np.max(np.abs(ref))
        assert isinstance(integ._factorize(J), _PermutedLU)      # the order is reused
    order = integ._order
    J2 = (J + sps.csc_matrix(([1.0], ([0], [J.shape[0] - 1])), shape=J.shape)).tocsc()
    x = integ._factorize(J2).solve(b)
    assert integ._order is not order                       # new pattern: new order
    assert np.max(np.abs(x - spla.spsolve(J2, b))) <= 1e-10 * np.max(np.abs(x))

