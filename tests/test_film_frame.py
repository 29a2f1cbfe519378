"""Film-frame reduced sail models (issue 5): the hub frame plus an exact film rotation.

Truths: the full finite-element structure's kinetic energy and angular momentum on
reconstructed states, exact state maps, the conservation of angular momentum and (undamped)
energy, and the full plant's time responses.  Coarse mesh (``mesh.n = 2``, 249 DOF).
"""

import casadi as ca
import numpy as np
import pytest

import sailctrl
from conftest import center_tethers
from sailctrl.errors import ParameterError, ShapeError
from sailctrl.reduction.film_frame import FilmFrameModel, cayley, cayley_rate_matrix
from sailctrl.reduction.hub_pipeline import (held_out_comparison,
                                              hub_frame_reduction)

UNDAMPED = {"mesh.n": 2, "membrane.damping": 0.0, "tethers.center_damping": 0.0}
TAUT = {"tethers.center_pretension": 0.5}


@pytest.fixture(scope="module")
def sail_plant():
    return sailctrl.load_model("ikaros", **{"mesh.n": 2})


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    cache = tmp_path_factory.mktemp("runs")
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    kw = dict(t_train=120.0, magnitude=0.05, cache=cache, executor="serial", progress=False)
    film = hub_frame_reduction(plant, 12, method="pod", **kw)
    hub = hub_frame_reduction(plant, 12, method="pod", frame="hub", hyper=False, **kw)
    return plant, film, hub, cache


def test_cayley_vector_rotation_and_rate():
    """``cayley(g)`` is a rotation, ``omega_f = B(g) g_dot`` is vee(R^T dR/dt) (CasADi
    derivative), and ``g`` is recovered from ``R``."""
    from sailctrl.reduction.film_frame import _cayley_vector
    g = ca.SX.sym("g", 3)
    gd = ca.SX.sym("gd", 3)
    R = cayley(g)
    W = ca.mtimes(R.T, ca.reshape(ca.jtimes(ca.vec(R), g, gd), 3, 3))
    f = ca.Function("f", [g, gd], [ca.vertcat(W[2, 1], W[0, 2], W[1, 0]), W + W.T])
    gv, gdv = np.array([0.3, -0.2, 0.5]), np.array([0.1, 0.7, -0.3])
    w, sym = f(gv, gdv)
    np.testing.assert_allclose(np.asarray(w).ravel(), cayley_rate_matrix(gv) @ gdv, atol=1e-14)
    assert np.abs(np.asarray(sym)).max() <= 1e-14
    Rn = cayley(gv)
    np.testing.assert_allclose(Rn.T @ Rn, np.eye(3), atol=1e-14)
    assert np.linalg.det(Rn) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(_cayley_vector(Rn), gv, atol=1e-14)
    # tan(angle / 2) = |g|
    ang = np.arccos((np.trace(Rn) - 1) / 2)
    assert np.tan(ang / 2) == pytest.approx(np.linalg.norm(gv), rel=1e-12)


def test_state_maps_and_the_kinetic_energy_are_the_structures(setup):
    """On any reduced state (film turned 6 deg, shapes, rates): reconstruct then reduce is
    the identity, and the model's kinetic energy and angular momentum equal the finite-element
    structure's on the reconstructed nodes (one-half m v^2 summed, r x m v summed)."""
    plant, film, _, _ = setup
    rom = film.rom
    s = plant.structure
    rng = np.random.default_rng(3)
    k = rom.k
    z = rom.z_eq.copy()
    q = np.array([0.9, 0.1, -0.3, 0.2])
    z[:4] = q / np.linalg.norm(q)
    z[4:7] += [0.01, -0.02, 0.005]
    z[7:10] = [0.04, -0.03, 0.02]                       # |g| = 0.054: 6.2 deg
    z[10:10 + k] = 0.02 * rng.standard_normal(k)
    z[10 + k:13 + k] = [0.003, 0.001, -0.002]
    z[13 + k:] = 0.01 * rng.standard_normal(k)
    x = rom.reconstruct(z)
    np.testing.assert_allclose(rom.reduce_state(x), z, atol=1e-10)
    nd = s.ndof
    np.testing.assert_allclose(s.linear_momentum(x), 0.0, atol=1e-12)
    T_full = s.kinetic_energy(x[nd:])
    assert rom.kinetic_energy(z) == pytest.approx(T_full, rel=1e-11)
    np.testing.assert_allclose(rom.angular_momentum(z), s.angular_momentum(x), rtol=1e-11,
                               atol=1e-11 * np.linalg.norm(s.angular_momentum(x)))
    # the equilibrium maps to the equilibrium
    ze = rom.reduce_state(plant.x_eq)
    np.testing.assert_allclose(ze[4:], rom.z_eq[4:], atol=1e-8)
    # rows of states map row by row (as a ReducedModel's maps do)
    Z = np.stack([z, rom.z_eq])
    X = rom.reconstruct(Z)
    assert X.shape == (2, 2 * nd)
    np.testing.assert_allclose(X[0], x, atol=1e-14)
    np.testing.assert_allclose(rom.reduce_state(X), Z, atol=1e-8)
    with pytest.raises(sailctrl.errors.ShapeError, match=r"z must have shape"):
        rom.reconstruct(z[:-1])


def test_the_model_starts_and_reads_its_attitude_as_the_plant(setup):
    """``z_eq`` holds the plant's hub attitude at ``x_eq`` (the default run starts where the
    plant's does), and the quaternion output is the plant's own on the reconstructed states
    (``q0 >= 0``): over a turn (2 rpm, 30 s) the state's q passes through ``q0 < 0`` and the
    output stays the plant's."""
    plant, film, _, _ = setup
    rom = film.rom
    np.testing.assert_allclose(rom.z_eq[:4], rom.reduce_state(plant.x_eq)[:4], atol=1e-10)
    res = sailctrl.simulate(rom, 30.0, dt=1.0)
    assert res.x[:, 0].min() < -0.5                         # the state's sign turns over
    qi = [rom.output_labels.index(f"q{i}") for i in range(4)]
    pq = [plant.output_labels.index(f"q{i}") for i in range(4)]
    for z, y in zip(res.x[::5], res.y[::5]):
        yp = np.asarray(plant.output(0.0, rom.reconstruct(z), plant.u_eq)).ravel()
        np.testing.assert_allclose(y[qi], yp[pq], atol=1e-8)
        assert y[qi[0]] >= 0


@pytest.mark.parametrize("linear, tethers, quadratic", [
    ((), False, False), (("membrane",), False, False), (("membrane",), True, False),
    (("membrane",), False, True)])
def test_undamped_model_keeps_energy_and_angular_momentum(linear, tethers, quadratic):
    """Undamped film and tethers, 2 deg nutation, 20 s.  Energy ``T + V`` (``V``: the
    structure's strain energy on the reconstructed nodes; for a linearized membrane its
    projected ``f0 . eta + eta K eta / 2``; for linearized center tethers, on a sail whose
    tethers are pretensioned to 0.5 N, ``-Q0 . xi + xi K xi / 2`` with ``xi = (g, eta)``; on a
    quadratic manifold (smooth in-plane second-order shapes) the membrane's second-order
    energy ``f0 . mu + eta K eta / 2``, ``mu = (eta, B q(eta))``) is kept to 1e-6 of the
    kinetic energy.  Angular momentum is conserved by the equations; what
    is lost is the midpoint rule's second-order error: it falls >= 15x when the step falls 5x
    (measured 2.3e-6 -> 8.8e-8 relative)."""
    from sailctrl.integrate_batch import ImplicitMidpoint
    plant = sailctrl.load_model("ikaros", **UNDAMPED, **(TAUT if tethers else {}))
    s = plant.structure
    rom = FilmFrameModel(plant, _shapes(plant, 6), *_eq(plant), linear_groups=linear,
                         linear_tethers=tethers,
                         quadratic=_in_plane_quadratic(plant, 6, 0.5) if quadratic else None)
    assert (rom.linear_terms is None) == (not linear)
    assert (rom.quadratic is None) == (not quadratic)
    assert (rom.tether_terms is None) == (not tethers)
    if quadratic:
        # the linearized membrane's terms in mu = (eta, B q(eta)), k + rank(Psi2) coordinates,
        # K and C zero outside the eta block (its energy kept to second order in eta)
        n_mu = rom.manifold_coordinates(np.zeros(rom.k)).size
        lt = rom.linear_terms
        assert rom.k < n_mu <= rom.k + 21
        assert lt["K"].shape == (n_mu, n_mu) and not np.any(lt["K"][rom.k:]) \
            and not np.any(lt["C"][:, rom.k:])
    z0 = rom.reduce_state(plant.initial_state(nutation_deg=2.0))
    k = rom.k
    cab, center = center_tethers(s)

    def energy(z):
        q = rom.reconstruct(z)[:s.ndof]
        V = sum(g.strain_energy(q) for g in s.groups if g.name not in linear)
        if linear:
            mu = rom.manifold_coordinates(z[10:10 + k])
            lt = rom.linear_terms
            V += lt["f0"] @ mu + 0.5 * mu @ lt["K"] @ mu
        if tethers:
            xi = z[7:10 + k]
            tt = rom.tether_terms
            V += -np.sum(cab.energy(cab.strain(cab.gather(q)))[center]) \
                + tt["f0"] @ xi + 0.5 * xi @ tt["K"] @ xi
        return rom.kinetic_energy(z) + V

    drift = []
    for dt in (0.25, 0.05):
        r = sailctrl.simulate(rom, 20.0, dt=dt, x0=z0, integrator=ImplicitMidpoint(2))
        assert r.status == 0
        H = np.array([rom.angular_momentum(z) for z in r.x])
        drift.append(np.max(np.abs(H - H[0])) / np.linalg.norm(H[0]))
        E = np.array([energy(z) for z in r.x])
        assert np.max(np.abs(E - E[0])) <= 1e-6 * rom.kinetic_energy(z0)
    assert drift[0] / drift[1] >= 15.0
    assert drift[1] <= 2e-7


def _eq(plant):
    from sailctrl.reduction.floating import hub_nodes
    from sailctrl.reduction.hub_pipeline import equilibrium_frame
    rho_eq, omega_eq, _, _ = equilibrium_frame(plant, hub_nodes(plant.structure))
    return rho_eq, omega_eq


def _shapes(plant, k):
    """The lowest ``k`` out-of-plane shapes of the film (smooth, from the node coordinates)."""
    from sailctrl.reduction.floating import hub_nodes
    s = plant.structure
    X = np.asarray(s.X, dtype=float).reshape(-1, 3)
    film = np.setdiff1d(np.arange(s.nnodes), hub_nodes(s))
    B = np.zeros((s.ndof, k))
    x, y = X[film, 0] / 10, X[film, 1] / 10
    polys = [x * x + y * y, x * x - y * y, x * y, (x * x + y * y) ** 2, x ** 3, y ** 3,
             x * x * y, x * y * y][:k]
    for j, p in enumerate(polys):
        B[film * 3 + 2, j] = p
    return B


def _in_plane_quadratic(plant, k, scale):
    """Smooth in-plane second-order shapes of the film (one per product of k shapes)."""
    from sailctrl.reduction.floating import hub_nodes
    s = plant.structure
    rng = np.random.default_rng(5)
    X = np.asarray(s.X, dtype=float).reshape(-1, 3)
    film = np.setdiff1d(np.arange(s.nnodes), hub_nodes(s))
    x, y = X[film, 0] / 10, X[film, 1] / 10
    fields = np.stack([x, y, x * x, x * y, y * y])
    P = np.zeros((s.ndof, k * (k + 1) // 2))
    for p in range(P.shape[1]):
        cx, cy = scale * rng.standard_normal((2, len(fields)))
        P[film * 3, p] = cx @ fields
        P[film * 3 + 1, p] = cy @ fields
    return P


def test_film_frame_tracks_the_full_plant_where_the_hub_frame_locks(setup):
    """Held-out 0.01 N m x 10 s pulse about x (not a training scenario: those are 0.05 N m s
    impulses), 300 s, 12 POD shapes each.  The full plant is still linear at this amplitude
    (its response is 10x the 0.001 N m one to 4 %).  Film frame (exact film rotation,
    linearized membrane): hub-rate NRMSE measured 0.9 %, tips 0.5 % (bound 3 %); the hub-frame
    model on the same runs: 35 % (its linear basis stretches the tilting film; bound >= 15 %
    keeps the diagnosis honest)."""
    plant, film, hub, cache = setup
    sc = [{"name": "p", "type": "pulse", "axis": 0, "torque": 0.01, "t_on": 10.0,
           "t_off": 20.0}]
    cmp = held_out_comparison(plant, {"film": film.rom, "hub": hub.rom}, sc, t_final=300.0,
                              cache=cache, executor="serial", progress=False)
    e = cmp["scenarios"]["p"]
    assert e["film"]["complete"] and e["hub"]["complete"]
    assert e["film"]["nrmse_rates"] <= 0.03 and e["film"]["nrmse_tips"] <= 0.03
    assert e["hub"]["nrmse_rates"] >= 0.15
    # the film model stays within 5 % all along; the hub-frame model leaves 2 % early on
    assert e["film"]["rates_horizon_s"]["5pct"] == e["film"]["compared_until_s"] == 300.0
    assert 100.0 <= e["hub"]["rates_horizon_s"]["2pct"] < 300.0
    assert film.info["frame"] == "film" and film.info["linear_groups"] == ["membrane"]
    assert 0 < film.info["training_film_tilt_max_deg"] < 1.0


def test_bad_arguments_are_named(setup):
    plant, film, _, _ = setup
    rho_eq, omega_eq = _eq(plant)
    with pytest.raises(ParameterError, match="linear_groups.*'membrain'"):
        FilmFrameModel(plant, film.rom.V, rho_eq, omega_eq, linear_groups=("membrain",))
    with pytest.raises(ParameterError, match="'cable' has elements that touch the hub"):
        FilmFrameModel(plant, film.rom.V, rho_eq, omega_eq, linear_groups=("cable",))
    with pytest.raises(ShapeError, match="basis must have shape"):
        FilmFrameModel(plant, film.rom.V[:-3], rho_eq, omega_eq)
    # a column that is a rigid rotation of the film is no shape of it
    from sailctrl.reduction.film_frame import film_rotation_fields
    from sailctrl.reduction.floating import hub_nodes
    s = plant.structure
    m = np.asarray(s.mass).reshape(-1, 3)[:, 0]
    fl = np.setdiff1d(np.arange(s.nnodes), hub_nodes(s))
    c = m[fl] @ rho_eq[fl] / m[fl].sum()
    F = film_rotation_fields(rho_eq - c, fl, s.nnodes)
    with pytest.raises(ShapeError, match="rigid rotation of the film"):
        FilmFrameModel(plant, np.column_stack([film.rom.V[:, :2], F[:, 0]]), rho_eq, omega_eq)
    with pytest.raises(ParameterError, match="frame must be 'film' or 'hub'"):
        hub_frame_reduction(plant, 4, frame="sail", progress=False)
    with pytest.raises(ParameterError, match="only the film frame"):
        hub_frame_reduction(plant, 4, frame="hub", linear_groups=("membrane",), progress=False)


def _mixed_basis(plant):
    """Six out-of-plane and three in-plane film shapes (smooth, from the node coordinates)."""
    from sailctrl.reduction.floating import hub_nodes
    s = plant.structure
    X = np.asarray(s.X, dtype=float).reshape(-1, 3)
    film = np.setdiff1d(np.arange(s.nnodes), hub_nodes(s))
    B = np.zeros((s.ndof, 3))
    B[film * 3, 0] = X[film, 0] / 10
    B[film * 3 + 1, 1] = X[film, 1] * X[film, 0] / 100
    B[film * 3, 2] = 1.0
    return np.hstack([_shapes(plant, 6), B])


def _generalized_force(rom, z):
    """The model's generalized forces on (g, eta), recovered from its accelerations and the
    Lagrangian of its own kinetic energy (and the rows of the rotation, which must vanish)."""
    k = rom.k
    zs = ca.SX.sym("z", rom.nstates)
    T = rom._T(zs)
    om, xi, xid = zs[4:7], zs[7:10 + k], zs[10 + k:]
    p_om, p_xi = ca.gradient(T, om), ca.gradient(T, xid)
    M = ca.jacobian(ca.vertcat(p_om, p_xi), ca.vertcat(om, xid))
    r_om = -ca.cross(om, p_om) - ca.jtimes(p_om, xi, xid)
    r_xi = ca.gradient(T, xi) - ca.jtimes(p_xi, xi, xid)
    Mv, ro, rx = (np.asarray(a) for a in ca.Function("F", [zs], [M, r_om, r_xi])(z))
    zd = np.asarray(rom.f(z, np.zeros(rom.ninputs))).ravel()
    res = Mv @ np.concatenate([zd[4:7], zd[10 + k:]]) - np.concatenate([ro.ravel(), rx.ravel()])
    return res[:3], res[3:]


def flexible_jacobian(rom, z, positions, h=1e-6):
    """Central-difference Jacobian of ``positions(z)`` (flat nodal positions) in the flexible
    coordinates ``(g, eta)`` of a film-frame state ``z``."""
    cols = []
    for j in range(3 + rom.k):
        zp, zm = z.copy(), z.copy()
        zp[7 + j] += h
        zm[7 + j] -= h
        cols.append((positions(zp) - positions(zm)) / (2 * h))
    return np.column_stack(cols)


def _state(rom, scale=1.0):
    rng = np.random.default_rng(1)
    k = rom.k
    z = rom.z_eq.copy()
    z[4:7] += [0.01, -0.02, 0.005]
    z[7:10] = np.array([0.04, -0.03, 0.02]) * scale
    z[10:10 + k] = 0.02 * scale * rng.standard_normal(k)
    z[10 + k:13 + k] = np.array([0.003, 0.001, -0.002]) * scale
    z[13 + k:] = 0.01 * scale * rng.standard_normal(k)
    return z


def test_generalized_forces_are_the_virtual_work_of_the_element_forces(sail_plant):
    """Truth: the finite-element structure's internal forces, elastic and damping, on the
    reconstructed state (film turned 6 deg, in- and out-of-plane shapes, all rates nonzero):
    the model's generalized forces on (g, eta) equal ``-J^T f_int(q, v)`` with ``J`` the
    finite-difference Jacobian of ``reconstruct`` (every element nonlinear; measured 3.5e-9
    relative), the rotation rows carry none; the damping part alone (f_int(q, v) - f_int(q))
    is matched as well, which checks the hub-film tethers' relative velocities."""
    plant = sail_plant
    s = plant.structure
    rom = FilmFrameModel(plant, _mixed_basis(plant), *_eq(plant), equilibrium_correction=False,
                         linear_groups=())
    k, nd = rom.k, s.ndof
    z = _state(rom)
    q_om, Qm = _generalized_force(rom, z)
    assert np.max(np.abs(q_om)) <= 1e-12
    x = rom.reconstruct(z)
    q, v = x[:nd], x[nd:]
    J = flexible_jacobian(rom, z, lambda zz: rom.reconstruct(zz)[:nd])
    f_qv, f_q = s.internal_force(q, v), s.internal_force(q)
    Qt = -J.T @ f_qv
    assert np.max(np.abs(Qm - Qt)) <= 1e-6 * np.max(np.abs(Qt))
    # the damping's share (with the rates set to zero the model loses exactly it)
    zq = z.copy()
    zq[4:7] = rom.z_eq[4:7]
    zq[10 + k:] = 0.0
    _, Qm0 = _generalized_force(rom, zq)
    Qd_true = -J.T @ (f_qv - f_q)
    assert np.max(np.abs(Qd_true)) > 1e-3 * np.max(np.abs(Qt))      # damping is exercised
    assert np.max(np.abs((Qm - Qm0) - Qd_true)) <= 1e-5 * np.max(np.abs(Qd_true))


def test_linearized_membrane_is_the_tangent_of_the_nonlinear_one(sail_plant):
    """The projected membrane (force, stiffness, Kelvin-Voigt damping about the equilibrium)
    against the same model with the nonlinear membrane, at a state 1e-6 times the one above:
    the change of the generalized forces from the equilibrium agrees to first order (relative
    difference below 1e-3), the damping part included (it is what remains when the shapes'
    rates are the only difference)."""
    plant = sail_plant
    args = (plant, _mixed_basis(plant), *_eq(plant))
    lin = FilmFrameModel(*args, equilibrium_correction=False)
    nl = FilmFrameModel(*args, equilibrium_correction=False, linear_groups=())
    assert lin.linear_groups == ("membrane",) and lin.linear_terms is not None
    k = lin.k
    z0 = lin.z_eq.copy()
    z = lin.z_eq.copy()
    z[10:10 + k] = _state(lin, 1e-6)[10:10 + k]
    z[13 + k:] = _state(lin, 1e-6)[13 + k:]
    dl = _generalized_force(lin, z)[1] - _generalized_force(lin, z0)[1]
    dn = _generalized_force(nl, z)[1] - _generalized_force(nl, z0)[1]
    assert np.max(np.abs(dl - dn)) <= 1e-3 * np.max(np.abs(dn))
    zr = z0.copy()
    zr[13 + k:] = z[13 + k:]                                  # rates only: the damping
    cl = _generalized_force(lin, zr)[1] - _generalized_force(lin, z0)[1]
    cn = _generalized_force(nl, zr)[1] - _generalized_force(nl, z0)[1]
    assert np.max(np.abs(cn)) > 0
    assert np.max(np.abs(cl - cn)) <= 1e-3 * np.max(np.abs(cn))


def test_momentum_pointing_cost_is_the_direction_of_the_angular_momentum(setup):
    """Linear MPC, ``point = "momentum"``, on the film-frame model: the cost rows ``G`` map a
    small reference-frame rotation ``phi`` and rest-state deviation to the transverse part of
    the angular momentum's direction, ``P_t (R(phi) H_b(x_eq + dx) / |H_b| - s_H)``, to second
    order (truth: the model's own body_angular_momentum, a rotation, finite differences)."""
    from sailctrl.control import LinearMPC
    from sailctrl.control.linear import skew
    import scipy.linalg as sla
    _, film, _, _ = setup
    rom = film.rom
    mpc = LinearMPC.design(rom, 2.0, horizon=3, target_axis=[0.17, 0.0, 0.985], torque_max=0.5,
                           point="momentum")
    lin = mpc.lin
    h_eq = rom.body_angular_momentum(lin.x_eq)
    s_h = h_eq / np.linalg.norm(h_eq)
    Pt = np.eye(3) - np.outer(s_h, s_h)
    rng = np.random.default_rng(5)
    phi0, dx0 = rng.standard_normal(3), rng.standard_normal(lin.nrest)
    errs = []
    for eps in (1e-4, 1e-5):
        phi, dx = eps * phi0, eps * dx0
        x = np.asarray(lin.x_eq, dtype=float).copy()
        x[list(lin.rest_states)] += dx
        hb = rom.body_angular_momentum(x)
        d = sla.expm(skew(phi)) @ hb / np.linalg.norm(hb)
        truth = Pt @ (d - s_h)
        pred = mpc._G @ np.concatenate([phi, dx])
        assert np.linalg.norm(truth) > 0.1 * eps
        errs.append(np.linalg.norm(pred - truth) / np.linalg.norm(truth))
    # relative error proportional to the step (second-order remainder): measured 5e-4, 5e-5
    assert errs[1] <= 2e-4 and errs[0] / errs[1] >= 5.0


def test_saved_film_model_reloads_and_maps_full_states(setup, tmp_path):
    """``save`` / ``sailctrl.load_rom``: the same dynamics, state map, method and integrator."""
    plant, film, _, _ = setup
    film.rom.save(tmp_path / "rom")
    back = sailctrl.load_rom(tmp_path / "rom")
    assert type(back) is FilmFrameModel and back.method == film.rom.method == "film_frame_pod"
    x = plant.initial_state(nutation_deg=0.5)
    np.testing.assert_array_equal(back.reduce_state(x), film.rom.reduce_state(x))
    z = back.reduce_state(x)
    np.testing.assert_array_equal(back.dynamics(0.0, z, np.zeros(3)),
                                  film.rom.dynamics(0.0, z, np.zeros(3)))
    np.testing.assert_allclose(back.reconstruct(z), film.rom.reconstruct(z), rtol=0, atol=1e-14)
    assert type(back.integrator_hint).__name__ == "CasadiRK"


def test_reduced_models_pickle_whole(setup):
    """A pickled reduced model (process pools, dask workers) comes back with its state maps,
    method and integrator: film frame and hub frame alike."""
    import pickle
    plant, film, hub, _ = setup
    x = plant.initial_state(nutation_deg=0.5)
    for rom in (film.rom, hub.rom):
        back = pickle.loads(pickle.dumps(rom))
        assert type(back) is type(rom) and back.method == rom.method
        assert type(back.integrator_hint) is type(rom.integrator_hint)
        z = rom.reduce_state(x)
        np.testing.assert_array_equal(back.reduce_state(x), z)
        np.testing.assert_array_equal(back.dynamics(0.0, z, np.zeros(3)),
                                      rom.dynamics(0.0, z, np.zeros(3)))
        np.testing.assert_allclose(back.angular_momentum(z), rom.angular_momentum(z),
                                   rtol=1e-14)


def test_nonlinear_membrane_with_ecsw_tracks_the_all_element_model(setup):
    """``linear_groups=()`` with ``hyper``: the pipeline samples the membrane alone (the
    tethers stay whole) on film-frame snapshots, and the hyper-reduced model follows the model
    with every triangle (same shapes) after a held-out 0.02 N m s impulse about x: hub-rate
    and nutation NRMSE over 300 s below 0.2 % (truth: the all-element model; measured 0.02 %
    with 29 of 84 triangles, ECSW training tolerance 2e-3) with fewer instructions (40k vs
    75k)."""
    from sailctrl.integrate_batch import CasadiRK
    from sailctrl.pipeline import nrmse
    plant, _, _, cache = setup
    kw = dict(t_train=120.0, magnitude=0.05, cache=cache, executor="serial", progress=False)
    red = hub_frame_reduction(plant, 8, method="pod", linear_groups=(), hyper=True,
                              hyper_tol=2e-3, **kw)
    e = red.info["ecsw"]
    assert e["groups"] == ["membrane"] and 0 < e["selected"] < e["elements"]
    assert e["residual"] <= 2e-3
    assert red.info["linear_groups"] == []
    full = FilmFrameModel(plant, red.rom.V, *_eq(plant), linear_groups=())
    assert red.rom.f.n_instructions() < full.f.n_instructions()
    du = np.zeros(plant.ninputs)
    du[0] = 0.02
    x0 = plant.impulse_state(plant.x_eq, du)
    vm = CasadiRK("rk4", target=1.5, compile=False)
    labels = ["wx", "wy", "wz", "nutation"]
    ys = []
    for rom in (red.rom, full):
        res = sailctrl.simulate(rom, 300.0, dt=1.0, x0=rom.reduce_state(x0), integrator=vm)
        assert res.status == 0
        ys.append(res.y[:, [rom.output_labels.index(c) for c in labels]])
    err = nrmse(ys[0], ys[1])
    assert np.max(err) <= 2e-3, err
    # the nonlinear membrane stiffens as wrinkled film goes taut: its default RK4 bound is
    # h rho(A) <= 0.2 at the equilibrium (linear models: 1.5), and a 5 deg nutation stays
    # bounded, angular momentum kept (no input, no solar pressure) to 1e-6 (measured 3e-9;
    # at the linear models' bound this run diverged at 9 s)
    assert red.rom.integrator_hint.target == 0.2 and full.integrator_hint.target == 0.2
    assert setup[1].rom.integrator_hint.target == 1.5
    z0 = red.rom.reduce_state(plant.initial_state(nutation_deg=5.0))
    res = sailctrl.simulate(red.rom, 200.0, dt=1.0, x0=z0)
    assert res.status == 0 and np.all(np.isfinite(res.x))
    H = np.array([red.rom.angular_momentum(z) for z in res.x[::20]])
    assert np.max(np.linalg.norm(H - H[0], axis=1)) <= 1e-6 * np.linalg.norm(H[0])


def test_model_file_chooses_the_membrane_and_names_a_typo():
    """``reduction.membrane = "nonlinear"`` in the model file makes the film-frame reduction
    keep the membrane nonlinear with ECSW (short training runs: the choice is the point); a
    misspelt value fails on load naming the key."""
    from sailctrl.errors import ModelFileError
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2, "reduction.membrane": "nonlinear"})
    red = hub_frame_reduction(plant, 4, method="pod", t_train=20.0, magnitude=0.05,
                              executor="serial", progress=False)
    assert red.info["linear_groups"] == [] and red.rom.linear_terms is None
    assert red.info["ecsw"]["groups"] == ["membrane"]
    with pytest.raises(ModelFileError, match="reduction.membrane"):
        sailctrl.load_model("ikaros", **{"mesh.n": 2, "reduction.membrane": "nonlinaer"})


def test_model_file_chooses_linearized_tethers_and_names_a_typo(tmp_path):
    """``reduction.tethers = "linear"`` (``models/ikaros_taut.toml``) makes the film-frame
    reduction linearize the center tethers: the model is the one built with
    ``linear_tethers=True`` (its tether terms are the tangent's, saved and reloaded with the
    flag); False given overrides the file; the hub frame refuses them; a misspelt value fails
    on load naming the key."""
    from sailctrl.errors import ModelFileError
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2, "reduction.tethers": "linear"}, **TAUT)
    kw = dict(method="pod", t_train=20.0, magnitude=0.05, executor="serial", progress=False)
    red = hub_frame_reduction(plant, 4, **kw)
    assert red.info["linear_tethers"] and red.rom.linear_tethers
    assert red.rom.tether_terms["K"].shape == (3 + 4, 3 + 4)
    assert "linearized tethers" in red.rom.notes[-1]
    red.rom.save(tmp_path / "rom")
    back = sailctrl.load_rom(tmp_path / "rom")
    assert back.linear_tethers
    z = red.rom.z_eq.copy()
    z[10:14] = 0.01
    np.testing.assert_allclose(np.asarray(back.f(z, np.zeros(3))).ravel(),
                               np.asarray(red.rom.f(z, np.zeros(3))).ravel(), rtol=0, atol=1e-12)
    off = hub_frame_reduction(plant, 4, linear_tethers=False, **kw)
    assert not off.info["linear_tethers"] and off.rom.tether_terms is None
    with pytest.raises(ParameterError, match="linear_tethers"):
        hub_frame_reduction(plant, 4, frame="hub", linear_tethers=True, **kw)
    with pytest.raises(ParameterError, match="linear_tethers"):
        hub_frame_reduction(plant, 4, linear_tethers="linear", **kw)
    with pytest.raises(ModelFileError, match="reduction.tethers"):
        sailctrl.load_model("ikaros", **{"mesh.n": 2, "reduction.tethers": "linaer"})
    # the taut model file says so
    assert sailctrl.load_model("ikaros_taut").config["reduction"]["tethers"] == "linear"


def test_linearized_tethers_are_the_tangent_of_the_exact_ones():
    """``linear_tethers`` on a sail whose center tethers are pretensioned (0.5 N; coarse mesh),
    against the same model with their exact kernel.  Truth: the exact model's generalized
    forces on ``(g, eta)``.  At the equilibrium they are equal; the change to a state 1e-6
    times a finite one (film turned, in- and out-of-plane shapes, all rates) agrees to first
    order (1e-6 relative; measured 2.6e-9), the damping part included (1e-3); the stiffness
    ``K`` in ``xi = (g, eta)`` is symmetric (it is the Hessian of the tethers' energy, to 1e-8
    of its size); and at the finite state (film turned ~3 deg, shapes at 0.02) the two differ
    by more than 0.1 % of the whole change, the membrane's included (measured 0.59 %: the exact
    kernel's second-order stretch, which the linearization drops)."""
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2}, **TAUT)
    args = (plant, _mixed_basis(plant), *_eq(plant))
    kw = dict(equilibrium_correction=False, linear_groups=())
    ex = FilmFrameModel(*args, **kw)
    lt = FilmFrameModel(*args, linear_tethers=True, **kw)
    assert ex.tether_terms is None and lt.linear_tethers and not ex.linear_tethers
    K = lt.tether_terms["K"]
    assert np.max(np.abs(K - K.T)) <= 1e-8 * np.max(np.abs(K))
    z0 = lt.z_eq.copy()
    np.testing.assert_allclose(_generalized_force(lt, z0)[1], _generalized_force(ex, z0)[1],
                               rtol=0, atol=1e-10 * np.max(np.abs(_generalized_force(ex, z0)[1])))
    k = lt.k
    for scale, agree in ((1e-6, True), (1.0, False)):
        z = z0.copy()
        z[7:] = _state(lt, scale)[7:]
        dl = _generalized_force(lt, z)[1] - _generalized_force(lt, z0)[1]
        de = _generalized_force(ex, z)[1] - _generalized_force(ex, z0)[1]
        rel = np.max(np.abs(dl - de)) / np.max(np.abs(de))
        assert (rel <= 1e-6) if agree else (rel >= 1e-3), (scale, rel)
    zr = z0.copy()
    zr[13 + k:] = _state(lt, 1e-6)[13 + k:]                     # rates only: the damping
    cl = _generalized_force(lt, zr)[1] - _generalized_force(lt, z0)[1]
    ce = _generalized_force(ex, zr)[1] - _generalized_force(ex, z0)[1]
    assert np.max(np.abs(ce)) > 0
    assert np.max(np.abs(cl - ce)) <= 1e-3 * np.max(np.abs(ce))
    with pytest.raises(ParameterError, match="linear_tethers"):
        FilmFrameModel(*args, linear_tethers="yes", **kw)


def test_exact_membrane_damping_is_the_plants_on_the_shapes(sail_plant):
    """``damping="exact"``: the linearized membrane's Kelvin-Voigt damping on the exact Green
    strain rate of ``r + Phi eta``.  Truth: the same model with the membrane nonlinear (every
    triangle's own force on the reconstructed state, damping on its exact strain rate).  At
    finite states (shapes up to 0.02, all rates) the damping parts agree to 1e-9 relative
    (measured 4e-13: the damping matrix ``C0 + C1 eta + C2 eta eta`` is an exact polynomial),
    where the damping about the equilibrium is off by 5e-5 - 5e-3, growing with the amplitude;
    for rates of the six out-of-plane shapes only (which a flat film's damping about the
    equilibrium would not see; this coarse film is not flat) it misses more than 5 % (measured
    9.6 %).  The damping matrix
    is symmetric positive semi-definite at any ``eta`` (the dissipation ``sum c E_dot^2``)."""
    plant = sail_plant
    args = (plant, _mixed_basis(plant), *_eq(plant))
    kw = dict(equilibrium_correction=False)
    lin = FilmFrameModel(*args, **kw)
    ex = FilmFrameModel(*args, damping="exact", **kw)
    nl = FilmFrameModel(*args, linear_groups=(), **kw)
    assert ex.damping == "exact" and lin.damping == "linear"
    assert "C1" in ex.linear_terms and "C1" not in lin.linear_terms
    k = ex.k
    mg = next(g for g in plant.structure.groups if g.name == "membrane")

    def damping_part(m, z):
        zr = z.copy()
        zr[13 + k:] = 0.0
        return _generalized_force(m, z)[1] - _generalized_force(m, zr)[1]
    errs = []
    for scale in (0.01, 1.0):
        z = _state(ex, scale)
        q = nl.reconstruct(z)[:plant.structure.ndof]
        assert not np.any(mg.regime(mg.strain(mg.gather(q))) == 2)       # none slack
        dn, de, dl = (damping_part(m, z) for m in (nl, ex, lin))
        assert np.max(np.abs(de - dn)) <= 1e-9 * np.max(np.abs(dn))
        errs.append(np.max(np.abs(dl - dn)) / np.max(np.abs(dn)))
    assert errs[1] >= 30 * errs[0] >= 30 * 1e-6                   # grows with the amplitude
    z = _state(ex, 1.0)
    z[13 + k:] = 0.0
    z[13 + k:19 + k] = 0.02                                         # out-of-plane rates only
    dn, de, dl = (damping_part(m, z) for m in (nl, ex, lin))
    assert np.max(np.abs(de - dn)) <= 1e-9 * np.max(np.abs(dn))
    assert np.max(np.abs(dl - dn)) >= 0.05 * np.max(np.abs(dn))
    lt = ex.linear_terms
    rng = np.random.default_rng(3)
    for _ in range(5):
        eta = 0.05 * rng.standard_normal(k)
        C = lt["C"] + np.einsum("ijl,l->ij", lt["C1"], eta) \
            + np.einsum("ijlm,l,m->ij", lt["C2"], eta, eta)
        assert np.max(np.abs(C - C.T)) <= 1e-12 * np.max(np.abs(C))
        assert np.linalg.eigvalsh(C).min() >= -1e-10 * np.max(np.abs(C))
    with pytest.raises(ParameterError, match="damping"):
        FilmFrameModel(*args, damping="yes", **kw)
    with pytest.raises(ParameterError, match="damping"):
        FilmFrameModel(*args, damping="exact", linear_groups=(), **kw)


def test_exact_membrane_damping_dissipates_what_the_energy_loses():
    """A damped film (tethers undamped) with ``damping="exact"``, 2 deg nutation and the shapes
    deformed (0.3 each) and moving, 20 s at a 0.05 s implicit-midpoint step.  Truth, the
    energy balance: the loss of ``T + V`` equals the integral of the dissipation
    ``eta_dot C(eta) eta_dot`` (to 2 %, trapezoidal rule on the samples; measured 0.7 %), the
    energy never rises (beyond the midpoint rule's 1e-6 of the kinetic
    energy), and angular momentum is kept (2e-7 relative, as undamped)."""
    from sailctrl.integrate_batch import ImplicitMidpoint
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2, "tethers.center_damping": 0.0})
    s = plant.structure
    rom = FilmFrameModel(plant, _shapes(plant, 6), *_eq(plant), damping="exact")
    k, lt = rom.k, rom.linear_terms
    z0 = rom.reduce_state(plant.initial_state(nutation_deg=2.0))
    z0[10:10 + k] += 0.3                                      # shapes deformed, moving
    z0[10 + k + 3:] += 0.01
    r = sailctrl.simulate(rom, 20.0, dt=0.05, x0=z0, integrator=ImplicitMidpoint(2))
    assert r.status == 0

    def energy(z):
        q = rom.reconstruct(z)[:s.ndof]
        mu = z[10:10 + k]
        V = sum(g.strain_energy(q) for g in s.groups if g.name != "membrane")
        return rom.kinetic_energy(z) + V + lt["f0"] @ mu + 0.5 * mu @ lt["K"] @ mu

    def dissipation(z):
        eta, etad = z[10:10 + k], z[13 + k:]
        C = lt["C"] + np.einsum("ijl,l->ij", lt["C1"], eta) \
            + np.einsum("ijlm,l,m->ij", lt["C2"], eta, eta)
        return etad @ C @ etad
    E = np.array([energy(z) for z in r.x])
    D = np.array([dissipation(z) for z in r.x])
    lost, integral = E[0] - E[-1], np.trapezoid(D, r.t)
    assert lost > 0 and abs(lost - integral) <= 0.02 * integral, (lost, integral)
    # the damping about the equilibrium alone explains a quarter of it (measured 1.12 J of
    # 4.72 J): at these amplitudes the strain rate's second-order part dissipates the most
    D0 = np.array([z[13 + k:] @ lt["C"] @ z[13 + k:] for z in r.x])
    assert np.trapezoid(D0, r.t) <= 0.5 * lost
    assert np.max(np.diff(E)) <= 1e-6 * rom.kinetic_energy(z0)
    H = np.array([rom.angular_momentum(z) for z in r.x])
    assert np.max(np.abs(H - H[0])) <= 2e-7 * np.linalg.norm(H[0])


def test_linearized_tethers_damp_on_the_exact_strain_rate():
    """``linear_tethers`` with ``damping="exact"`` (pretensioned tethers, coarse mesh, membrane
    nonlinear so that only the tethers differ): the elastic part stays the tangent's, the
    damping part (generalized forces with the rates less without) is the exact kernel's at a
    finite state (1e-9 relative; measured ~1e-15), where the tangent's damping is off by
    more than 0.1 %; a pure twist rate of the film (about the spin axis), which stretches
    the tethers only at second order, is damped by the exact strain rate and hardly by the
    tangent (below 1e-4 of it; measured 1.2e-6: the equilibrium tethers are not quite
    radial)."""
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2}, **TAUT)
    args = (plant, _mixed_basis(plant), *_eq(plant))
    kw = dict(equilibrium_correction=False, linear_groups=())
    ex = FilmFrameModel(*args, **kw)
    lt = FilmFrameModel(*args, linear_tethers=True, **kw)
    le = FilmFrameModel(*args, linear_tethers=True, damping="exact", **kw)
    k = le.k
    z = le.z_eq.copy()
    z[7:] = _state(le, 1.0)[7:]
    zr = z.copy()
    zr[10 + k:] = 0.0

    def parts(m, z, zr):
        q, q0 = _generalized_force(m, z)[1], _generalized_force(m, zr)[1]
        return q0, q - q0
    el_lt, d_lt = parts(lt, z, zr)
    el_le, d_le = parts(le, z, zr)
    _, d_ex = parts(ex, z, zr)
    np.testing.assert_allclose(el_le, el_lt, rtol=0, atol=1e-12 * np.max(np.abs(el_lt)))
    assert np.max(np.abs(d_le - d_ex)) <= 1e-9 * np.max(np.abs(d_ex))
    assert np.max(np.abs(d_lt - d_ex)) >= 1e-3 * np.max(np.abs(d_ex))
    # a twist: the film turned 3 deg about z and turning, nothing else
    zt = le.z_eq.copy()
    zt[9] = np.tan(np.radians(3.0) / 2)
    zt[12 + k] = 0.01
    ztr = zt.copy()
    ztr[12 + k] = 0.0
    _, d_twist_le = parts(le, zt, ztr)
    _, d_twist_lt = parts(lt, zt, ztr)
    _, d_twist_ex = parts(ex, zt, ztr)
    assert np.max(np.abs(d_twist_le - d_twist_ex)) <= 1e-9 * np.max(np.abs(d_twist_ex))
    assert np.max(np.abs(d_twist_lt)) <= 1e-4 * np.max(np.abs(d_twist_ex))


def test_model_file_chooses_the_exact_damping_and_names_a_typo(tmp_path):
    """``reduction.damping = "exact"`` makes the film-frame reduction damp its linearized
    elements on the exact strain rate: the model is the one built with ``damping="exact"``
    (its damping tensors present; saved and reloaded with the flag, the same right-hand side
    at a state with the shapes deformed and moving); "linear" given overrides the file, as
    do "relaxed" and "condensed" (the latter saved and reloaded with its flag); the hub frame
    refuses it; a misspelt value fails on load naming the key."""
    from sailctrl.errors import ModelFileError
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2, "reduction.damping": "exact"})
    kw = dict(method="pod", t_train=20.0, magnitude=0.05, executor="serial", progress=False)
    red = hub_frame_reduction(plant, 4, **kw)
    assert red.info["damping"] == "exact" and red.rom.damping == "exact"
    assert red.rom.linear_terms["C2"].shape == (4, 4, 4, 4)
    assert "exact strain rate" in red.rom.notes[-1]
    red.rom.save(tmp_path / "rom")
    back = sailctrl.load_rom(tmp_path / "rom")
    assert back.damping == "exact"
    z = red.rom.z_eq.copy()
    z[10:14] = 0.05
    z[17:21] = 0.01
    np.testing.assert_allclose(np.asarray(back.f(z, np.zeros(3))).ravel(),
                               np.asarray(red.rom.f(z, np.zeros(3))).ravel(), rtol=0, atol=1e-12)
    off = hub_frame_reduction(plant, 4, damping="linear", **kw)
    assert off.info["damping"] == "linear" and "C1" not in off.rom.linear_terms
    rel = hub_frame_reduction(plant, 4, damping="relaxed", **kw)
    assert rel.rom.damping == "relaxed" and "relaxed strain rate" in rel.rom.notes[-1]
    # the relaxed second-order damping is the smaller (a c-orthogonal projection)
    assert np.linalg.norm(rel.rom.linear_terms["C2"]) < np.linalg.norm(red.rom.linear_terms["C2"])
    con = sailctrl.load_rom(_saved(hub_frame_reduction(plant, 4, damping="condensed", **kw).rom,
                                   tmp_path / "condensed"))
    assert con.damping == "condensed" and "condensed strain rate" in con.notes[-1]
    # the two differ only in the damping: equal at rest, apart when the shapes move
    zr = z.copy()
    zr[17:21] = 0.0
    np.testing.assert_allclose(np.asarray(off.rom.f(zr, np.zeros(3))).ravel(),
                               np.asarray(red.rom.f(zr, np.zeros(3))).ravel(), rtol=0,
                               atol=1e-12)
    assert np.max(np.abs(np.asarray(off.rom.f(z, np.zeros(3)))
                         - np.asarray(red.rom.f(z, np.zeros(3))))) > 0
    with pytest.raises(ParameterError, match="damping"):
        hub_frame_reduction(plant, 4, frame="hub", damping="exact", **kw)
    with pytest.raises(ParameterError, match="damping"):
        hub_frame_reduction(plant, 4, damping=True, **kw)
    with pytest.raises(ModelFileError, match="reduction.damping"):
        sailctrl.load_model("ikaros", **{"mesh.n": 2, "reduction.damping": "exakt"})


def _flat_tilt(s):
    """``(X, membrane group, its nodes, tilt)``: the flat reference film and its rigid tilt
    about x, ``w = y`` (one column)."""
    X = np.asarray(s.X, dtype=float)
    mem = next(g for g in s.groups if g.name == "membrane")
    nodes = np.unique(mem.conn)
    tilt = np.zeros((s.ndof, 1))
    tilt[nodes * 3 + 2, 0] = X.reshape(-1, 3)[nodes, 1]
    return X, mem, nodes, tilt


def _pairs(C):
    """A k x k x k x k damping tensor as the matrix of its index pairs (i l), (j m)."""
    k = C.shape[0]
    return C.transpose(0, 2, 1, 3).reshape(k * k, k * k)


def _saved(rom, path):
    rom.save(path)
    return path


def test_relaxed_damping_removes_what_in_plane_motion_cancels(sail_plant):
    """``damping="relaxed"``.  Hand solution: a flat film tilted about x, ``w = theta y``,
    strains at second order by ``E_yy = theta^2 / 2``, which the in-plane shortening
    ``v = -theta^2 y / 2`` cancels exactly (a rigid rotation does not strain): its exact
    second-order damping ``C2`` is nonzero, the relaxed one vanishes (below 1e-6 of it).  For
    general shapes the relaxed second-order rate is c-orthogonal to the strain rate of every
    in-plane nodal velocity field (1e-8), so relaxing it again changes it by no more than the
    regularization of the in-plane solve leaves (1e-4 of its size; measured 3e-5), and its
    damping tensor is no larger than the exact one (a projection)."""
    from sailctrl.reduction.frame_terms import _geometric_damping, _relaxed_rate
    plant = sail_plant
    s = plant.structure
    X, mem, nodes, tilt = _flat_tilt(s)
    _, C2e = _geometric_damping(s, tilt, X, ("membrane",))
    _, C2r = _geometric_damping(s, tilt, X, ("membrane",), relax_normal=[0.0, 0.0, 1.0])
    assert C2e[0, 0, 0, 0] > 0
    assert abs(C2r[0, 0, 0, 0]) <= 1e-6 * C2e[0, 0, 0, 0]
    Phi = _shapes(plant, 4)
    Xe = mem.gather(X)
    c = mem.damping(mem.strain(Xe))
    Bm = mem.strain_grad(Xe)
    Phi_e = Phi[mem.dofs]
    H = np.einsum("eaj,ekab,ebl->ekjl", Phi_e, mem.strain_hess(), Phi_e)
    Hr = _relaxed_rate(mem, Bm, c, H, [0.0, 0.0, 1.0], s.ndof)
    rng = np.random.default_rng(0)
    for _ in range(3):                                        # random in-plane fields
        v = np.zeros(s.ndof)
        v[nodes * 3] = rng.standard_normal(len(nodes))
        v[nodes * 3 + 1] = rng.standard_normal(len(nodes))
        Ev = np.einsum("eki,ei->ek", Bm, v[mem.dofs])          # its strain rate
        inner = np.einsum("ek,ek,ekjl->jl", c, Ev, Hr)
        scale = np.sqrt(np.einsum("ek,ek->", c, Ev ** 2)
                        * np.einsum("ek,ekjl->", c, Hr ** 2))
        assert np.max(np.abs(inner)) <= 1e-8 * scale
    np.testing.assert_allclose(_relaxed_rate(mem, Bm, c, Hr, [0.0, 0.0, 1.0], s.ndof), Hr,
                               rtol=0, atol=1e-4 * np.max(np.abs(Hr)))
    _, C2e = _geometric_damping(s, Phi, X, ("membrane",))
    _, C2r = _geometric_damping(s, Phi, X, ("membrane",), relax_normal=[0.0, 0.0, 1.0])
    P = _pairs(C2e) - _pairs(C2r)
    assert np.linalg.eigvalsh(P).min() >= -1e-9 * np.abs(_pairs(C2e)).max()
    with pytest.raises(ParameterError, match="damping"):
        FilmFrameModel(plant, Phi, *_eq(plant), damping="relaxd")


def test_condensed_damping_keeps_the_film_in_elastic_equilibrium():
    """``damping="condensed"``: the second-order strain rate relaxed by the in-plane field that
    keeps the film in elastic equilibrium (tangent moduli ``D`` at the spinning equilibrium,
    1e-6 of the damping coefficients within what ``D`` leaves free).  Hand solution: a rigid
    tilt of the flat film keeps no second-order damping (its in-plane shortening strains
    nothing, whatever the weight: below 1e-6 of the exact one).  At the equilibrium (taut
    and wrinkled triangles of a pretensioned sail) the condensed rate is ``W``-orthogonal to
    the strain rate of every in-plane nodal velocity field (``W = D + 1e-6 c``; 1e-7), and
    its dissipation is no
    smaller than the relaxed one's (the least over in-plane fields) for every motion: the
    difference of the ``C2`` tensors is positive semi-definite."""
    from sailctrl.reduction.frame_terms import (_condensation_weight, _geometric_damping,
                                                _relaxed_rate)
    from sailctrl.fem.membrane import TAUT as TAUT_CODE, WRINKLED
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2, **TAUT})   # 12 taut, 72 wrinkled
    s = plant.structure
    X, mem, nodes, tilt = _flat_tilt(s)
    _, C2e = _geometric_damping(s, tilt, X, ("membrane",))
    _, C2c = _geometric_damping(s, tilt, X, ("membrane",), relax_normal=[0.0, 0.0, 1.0],
                                relax_weight="elastic")
    assert C2e[0, 0, 0, 0] > 0
    assert abs(C2c[0, 0, 0, 0]) <= 1e-6 * C2e[0, 0, 0, 0]
    rho_eq, omega_eq = _eq(plant)
    r = np.asarray(rho_eq, dtype=float).reshape(-1)
    Phi = _shapes(plant, 4)
    Xe = mem.gather(r)
    c = mem.damping(mem.strain(Xe))
    codes = mem.regime(mem.strain(Xe))
    assert np.any(codes == TAUT_CODE) and np.any(codes == WRINKLED)   # the regimes mix
    W = _condensation_weight(mem, c, r)
    np.testing.assert_allclose(W - 1e-6 * c[:, :, None] * np.eye(3),
                               np.nan_to_num(mem.tangent(mem.strain(Xe))), rtol=0, atol=0)
    Bm = mem.strain_grad(Xe)
    Phi_e = Phi[mem.dofs]
    H = np.einsum("eaj,ekab,ebl->ekjl", Phi_e, mem.strain_hess(), Phi_e)
    Hc = _relaxed_rate(mem, Bm, W, H, omega_eq, s.ndof)
    n = np.asarray(omega_eq, dtype=float) / np.linalg.norm(omega_eq)
    rng = np.random.default_rng(1)
    for _ in range(3):                                         # random in-plane fields
        v = rng.standard_normal((s.nnodes, 3))
        v = (v - np.outer(v @ n, n)).reshape(-1)
        Ev = np.einsum("eki,ei->ek", Bm, v[mem.dofs])
        inner = np.einsum("ek,ekm,emjl->jl", Ev, W, Hc)
        scale = np.sqrt(np.einsum("ek,ekm,em->", Ev, W, Ev)
                        * np.einsum("ekjl,ekm,emjl->", Hc, W, Hc))
        assert np.max(np.abs(inner)) <= 1e-7 * scale
    _, C2r = _geometric_damping(s, Phi, r, ("membrane",), relax_normal=omega_eq)
    _, C2c = _geometric_damping(s, Phi, r, ("membrane",), relax_normal=omega_eq,
                                relax_weight="elastic")
    P, scale = _pairs(C2c) - _pairs(C2r), np.abs(_pairs(C2c)).max()
    assert np.linalg.eigvalsh(P).min() >= -1e-9 * scale
    assert np.abs(P).max() > 1e-3 * scale                        # not the same


def test_input_shapes_give_the_plants_hub_film_twist():
    """``input_shapes=True`` appends, per hub torque axis, the film's quasi-static deformation
    under the inertial load of a unit angular acceleration (hub held).  Truth: the plant's
    hub-film twist mode (``spinning_modes``, the mode with the largest hub rotation about
    the spin axis) on the pretensioned coarse sail, 0.27118 rad/s: the 4 POD shapes alone hold
    1 % of the z shape and put the model's twist 0.33 % too fast; with the input shapes it is
    within 1e-4 (measured 6.6e-5).  The shapes are mass-orthonormal to the basis, free of the
    film's rigid motion, zero on the hub; the model file's key, bad values and the hub frame
    are named."""
    from sailctrl.errors import ModelFileError
    from sailctrl.reduction.floating import hub_nodes
    from sailctrl.reduction.hub_pipeline import equilibrium_frame
    from sailctrl.sail.modes import spinning_modes
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2, **TAUT})
    s = plant.structure
    nn, hub = s.nnodes, hub_nodes(s)
    rho, _, m, _ = equilibrium_frame(plant, hub)
    modes = spinning_modes(plant, n_modes=40)
    rh = rho[hub] - rho[hub].mean(0)

    def hub_twist(j):
        d = modes.shapes[:, j].reshape(nn, 3)
        return np.abs(np.sum(rh[:, 0] * d[hub, 1] - rh[:, 1] * d[hub, 0])) \
            / np.sqrt(np.sum(m[:, None] * np.abs(d) ** 2))
    w_twist = modes.frequencies[max(range(len(modes.frequencies)), key=hub_twist)]
    assert abs(w_twist - 0.27118) < 1e-4
    kw = dict(method="pod", t_train=20.0, magnitude=0.05, executor="serial", progress=False)

    def twist_error(red):
        lam = np.linalg.eigvals(red.rom.linearize_matrices()[0])
        w = lam[lam.imag > 1e-6].imag
        return abs(w[np.argmin(np.abs(w - w_twist))] / w_twist - 1)
    plain = hub_frame_reduction(plant, 4, **kw)
    red = hub_frame_reduction(plant, 4, input_shapes=True, **kw)
    ins = red.info["input_shapes"]
    assert ins["added"] == 3 and red.order == 7 and red.rom.V.shape[1] == 7
    assert ins["in_basis_before"][2] < 0.05 and min(ins["in_basis_before"][:2]) > 0.9
    assert twist_error(plain) > 2e-3 and twist_error(red) < 1e-4
    assert "+ 3 input shapes" in red.rom.notes[-1]
    V = red.rom.V
    mq = np.repeat(m, 3)
    np.testing.assert_allclose(V.T @ (mq[:, None] * V), np.eye(7), atol=1e-10)
    assert np.all(V.reshape(nn, 3, 7)[hub] == 0)
    film = np.setdiff1d(np.arange(nn), hub)
    rf = rho[film] - (m[film] @ rho[film]) / m[film].sum()
    for k in range(3):                   # no rigid rotation of the film in the input shapes
        rot = np.zeros((nn, 3))
        rot[film] = np.cross(np.eye(3)[k], rf)
        rot = rot.reshape(-1)
        assert np.all(np.abs(rot @ (mq[:, None] * V[:, 4:])) <= 1e-8 * np.sqrt(rot @ (mq * rot)))
    with pytest.raises(ParameterError, match="input_shapes must be True, False or None"):
        hub_frame_reduction(plant, 4, input_shapes="yes", **kw)
    with pytest.raises(ParameterError, match="input_shapes: only the film frame"):
        hub_frame_reduction(plant, 4, input_shapes=True, frame="hub", **kw)
    filed = sailctrl.load_model("ikaros", **{"mesh.n": 2, **TAUT, "reduction.input_shapes": True})
    assert hub_frame_reduction(filed, 4, **kw).info["input_shapes"]["added"] == 3
    with pytest.raises(ModelFileError, match="reduction.input_shapes"):
        sailctrl.load_model("ikaros", **{"mesh.n": 2, "reduction.input_shapes": "ja"})
