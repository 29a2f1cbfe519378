"""Solar pressure and reflectivity control in the hub-frame reduced model (issue 5).

Truth: the same SRP kernel evaluated by numpy on the body-frame film with the sunlight turned
into the body frame: the model's rate of change of angular momentum, dH/dt = R (dH_b/dt +
omega x H_b), must equal R sum (rho_i - c) x f_i, and its flexible coordinates must feel
Phi^T (f - m F / M); at every attitude.
"""

import casadi as ca
import numpy as np
import pytest

import sailctrl
from sailctrl.reduction.floating import FloatingFrameModel, hub_nodes, quat_to_matrix
from sailctrl.reduction.hub_pipeline import equilibrium_frame


@pytest.fixture(scope="module")
def model():
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2, "srp.enabled": True,
                                             "srp.rcd_width": 1.5,
                                             "srp.sun_direction": [0.3, 0.0, 0.954]})
    s = plant.structure
    hub = hub_nodes(s)
    rho, om, m_node, _ = equilibrium_frame(plant, hub)
    # four shapes: out-of-plane and radial motion of two petal nodes (hub rows zero)
    Phi = np.zeros((s.ndof, 4))
    nodes = plant.geometry.petal_index[0][2, 2], plant.geometry.petal_index[1][1, 3]
    for j, (nd, ax) in enumerate([(nodes[0], 2), (nodes[0], 0), (nodes[1], 2), (nodes[1], 1)]):
        Phi[3 * nd + ax, j] = 1.0
    rom = FloatingFrameModel(plant, Phi, rho, om)
    return plant, rom, rho, m_node, Phi


def _hand(plant, rho, m_node, Rb, u_rcd, Phi, eta):
    """numpy: body-frame SRP force with the sun turned into the body frame, CM part removed."""
    srp = plant.srp
    sun0 = srp.sun.copy()
    try:
        srp.sun = Rb.T @ sun0
        r = rho.reshape(-1) + Phi @ eta
        f = srp.force(r, np.asarray(u_rcd, float)).reshape(-1, 3)
    finally:
        srp.sun = sun0
    f = f - np.outer(m_node, f.sum(axis=0)) / m_node.sum()
    tau = np.sum(np.cross(r.reshape(-1, 3), f), axis=0)
    return tau, Phi.T @ f.reshape(-1)


def test_labels_and_inputs(model):
    plant, rom, *_ = model
    assert rom.input_labels == plant.input_labels == ["tx", "ty", "tz", "refl1", "refl2",
                                                      "refl3", "refl4"]
    assert rom.ninputs == 7 and np.all(rom.u_eq == 0)


@pytest.mark.parametrize("angle", [0.0, 0.5])
def test_srp_torque_and_generalized_forces_match_the_kernel(model, angle):
    plant, rom, rho, m_node, Phi = model
    z = rom.z_eq.copy()
    z[:4] = [np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0]        # turned about body x
    z[7:11] = [0.01, -0.02, 0.005, 0.0]                              # film displaced
    Rb = quat_to_matrix(z[:4])
    zs = ca.SX.sym("z", rom.nstates)
    hb = rom._p_om(zs)
    Jh = ca.Function("Jh", [zs], [ca.jacobian(hb, zs)])
    # generalized momenta p = A [omega; eta_dot]: their rates are the generalized forces
    pe = ca.Function("pe", [zs], [ca.gradient(rom._T(zs), zs[7 + rom.k:])])
    Jp = ca.Function("Jp", [zs], [ca.jacobian(pe(zs), zs)])

    def rates(u):
        zd = rom.dynamics(0.0, z, u)
        return np.asarray(Jh(z)).dot(zd), np.asarray(Jp(z)).dot(zd)

    u0 = np.zeros(7)
    for u_rcd in ([1.0, 0, 0, 0], [0, 0.5, 0, 1.0]):
        u1 = np.concatenate([[0.0, 0.0, 0.0], u_rcd])
        (dh1, dp1), (dh0, dp0) = rates(u1), rates(u0)
        t1, q1 = _hand(plant, rho, m_node, Rb, u_rcd, Phi, z[7:11])
        t0, q0 = _hand(plant, rho, m_node, Rb, [0, 0, 0, 0], Phi, z[7:11])
        # torque differences (the omega x H_b term is the same at equal z)
        np.testing.assert_allclose(dh1 - dh0, t1 - t0, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(dp1 - dp0, q1 - q0, rtol=1e-8,
                                   atol=1e-7 * np.abs(q1 - q0).max())
        assert np.linalg.norm(t1 - t0) > 1e-5          # the devices do act (~1e-4 N m)


def test_film_frame_srp_torque_and_generalized_forces_match_the_kernel(model):
    """The film-frame model (film turned against the hub, four shapes, hub at 0.5 rad):
    switching reflectivity inputs changes the model's dH_b/dt by the numpy kernel's torque
    ``sum rho x (f - m F / M)`` on the reconstructed film and its generalized forces on
    (g, eta) by ``J^T (f - m F / M)`` (``J`` by finite differences of ``reconstruct``)."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from test_film_frame import _shapes, flexible_jacobian
    from sailctrl.reduction.film_frame import FilmFrameModel
    plant, _, rho_eq, m_node, _ = model
    s = plant.structure
    hub = hub_nodes(s)
    rom = FilmFrameModel(plant, _shapes(plant, 4), rho_eq, equilibrium_frame(plant, hub)[1])
    k, nd = rom.k, s.ndof
    z = rom.z_eq.copy()
    z[:4] = [np.cos(0.25), np.sin(0.25), 0, 0]
    z[7:10] = [0.03, -0.02, 0.01]
    z[10:10 + k] = [0.01, -0.02, 0.005, 0.01]
    Rb = quat_to_matrix(z[:4])
    zs = ca.SX.sym("z", rom.nstates)
    Jh = ca.Function("Jh", [zs], [ca.jacobian(rom._p_om(zs), zs)])
    Jp = ca.Function("Jp", [zs], [ca.jacobian(ca.gradient(rom._T(zs), zs[10 + k:]), zs)])

    def rates(u):
        zd = np.asarray(rom.f(z, u)).ravel()
        return np.asarray(Jh(z)) @ zd, np.asarray(Jp(z)) @ zd

    def hub_frame_positions(zz):
        zz = zz.copy()
        zz[:4] = [1.0, 0, 0, 0]
        P = rom.reconstruct(zz)[:nd].reshape(-1, 3)
        return P - P[hub].mean(axis=0) + rho_eq[hub].mean(axis=0)

    rho = hub_frame_positions(z)
    J = flexible_jacobian(rom, z, lambda zz: hub_frame_positions(zz).reshape(-1))

    def hand(u_rcd):
        srp = plant.srp
        sun0 = srp.sun.copy()
        try:
            srp.sun = Rb.T @ sun0
            f = srp.force(rho.reshape(-1), np.asarray(u_rcd, float)).reshape(-1, 3)
        finally:
            srp.sun = sun0
        f = f - np.outer(m_node, f.sum(axis=0)) / m_node.sum()
        return np.cross(rho, f).sum(axis=0), J.T @ f.reshape(-1)

    u0 = np.zeros(rom.ninputs)
    t0, q0 = hand([0.0, 0.0, 0.0, 0.0])
    dh0, dp0 = rates(u0)
    for u_rcd in ([1.0, 0, 0, 0], [0, 0.5, 0, 1.0]):
        dh1, dp1 = rates(np.concatenate([[0.0, 0.0, 0.0], u_rcd]))
        t1, q1 = hand(u_rcd)
        assert np.linalg.norm(t1 - t0) > 0
        np.testing.assert_allclose(dh1 - dh0, t1 - t0, rtol=0,
                                   atol=1e-8 * np.linalg.norm(t1 - t0))
        assert np.max(np.abs((dp1 - dp0) - (q1 - q0))) <= 1e-6 * np.max(np.abs(q1 - q0))


@pytest.mark.slow
def test_solar_pressure_needs_the_nonlinear_membrane(tmp_path):
    """Truth: the full plant (coarse sail, solar pressure on, Sun 17 deg off the spin axis,
    0.25 s steps), a held-out 0.01 N m x 10 s pulse about x, 600 s.  The pressure billows the
    film by millimetres, a strain of ~1e-5 against the film's ~1e-6 working strain, so the
    membrane linearized about the unloaded equilibrium misses the change of tension: 24 POD
    shapes, hub-rate NRMSE measured 8.6 % (bound >= 4 %, the diagnosis) where the nonlinear
    membrane hyper-reduced by ECSW is at 0.85 % (bound 1.5 %)."""
    from sailctrl.reduction.hub_pipeline import held_out_comparison, hub_frame_reduction
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2, "srp.enabled": True,
                                             "srp.rcd_width": 1.5, "simulation.dt": 0.25,
                                             "srp.sun_direction": [0.3, 0.0, 0.954]})
    kw = dict(t_train=120.0, magnitude=0.05, cache=tmp_path, executor="serial",
              progress=False)
    lin = hub_frame_reduction(plant, 24, method="pod", closure="none", **kw)
    nl = hub_frame_reduction(plant, 24, method="pod", linear_groups=(), hyper=True, **kw)
    sc = [{"name": "p", "type": "pulse", "axis": 0, "torque": 0.01, "t_on": 10.0,
           "t_off": 20.0}]
    # (no self-check: it would rerun the nonlinear model at 4x its many substeps, minutes)
    e = held_out_comparison(plant, {"lin": lin.rom, "nl": nl.rom}, sc, t_final=600.0,
                            cache=tmp_path, executor="serial", progress=False,
                            self_check=None)["scenarios"]["p"]
    assert e["lin"]["complete"] and e["nl"]["complete"]
    assert e["nl"]["nrmse_rates"] <= 0.015
    assert e["lin"]["nrmse_rates"] >= 0.04


def test_hyper_reduced_solar_pressure_matches_the_full_load(model):
    """Truths for the pressure's ECSW (sailctrl.reduction.srp_hyper): (1) the per-triangle
    contributions summed over all triangles are the film-frame model's own pressure torque and
    generalized force (the model with every triangle: its rates change with the reflectivity
    inputs, each device set alone, by the contributions' change, to 1e-8 / 1e-7); (2) all
    triangles at weight 1 through ``SRPLoad.subset`` give the plant's nodal force exactly;
    (3) the ECSW's few triangles (32 of 84 here)
    reproduce the sum on its training samples within its tolerance, keep triangles of every
    device set, and the hyper-reduced model's pressure terms (one set switched, or several)
    follow the full model's at other film states and sun angles within 5e-3 (measured 3e-4)."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from test_film_frame import _shapes
    from sailctrl.reduction.film_frame import FilmFrameModel, film_frame_basis, film_reference
    from sailctrl.reduction.srp_hyper import srp_contributions, srp_ecsw
    plant, _, rho_eq, m_node, _ = model
    s, srp = plant.structure, plant.srp
    hub = hub_nodes(s)
    om = equilibrium_frame(plant, hub)[1]
    film, _, r = film_reference(rho_eq, hub, m_node)
    Phi = film_frame_basis(_shapes(plant, 4), r, film, m_node)
    # (2) the subset of everything is the load itself
    q = rho_eq.reshape(-1) + Phi @ np.array([0.01, -0.02, 0.005, 0.01])
    allw = srp.subset(np.arange(len(srp.conn)), np.ones(len(srp.conn)))
    np.testing.assert_allclose(allw.force(q, [1.0, 0, 0.5, 0]), srp.force(q, [1.0, 0, 0.5, 0]),
                               rtol=1e-14, atol=1e-20)
    rng = np.random.default_rng(3)

    def sample():
        a = rng.uniform(0, 2 * np.pi)
        sun = np.array([0.3 * np.cos(a), 0.3 * np.sin(a), 0.954])
        return (rng.normal(0, 0.02, 3), rng.normal(0, 0.01, 4), sun / np.linalg.norm(sun))
    train = [sample() for _ in range(40)]
    full = FilmFrameModel(plant, Phi, rho_eq, om)
    V = full.V                                      # the model's own shapes (re-orthonormalized)
    hy = srp_ecsw(srp, rho_eq, hub, m_node, V, train, tol=2e-3)
    assert 0 < hy.n_selected < hy.n_elements == len(srp.conn) and hy.residual <= 2e-3
    assert np.all(hy.weights > 0)
    hyp = FilmFrameModel(plant, Phi, rho_eq, om, srp_hyper=hy)
    np.testing.assert_array_equal(hyp.V, V)
    # a subset of a weighted load keeps its weights; a loose fit that drops a device set
    # (its input would act on nothing) is refused
    half = allw.subset(np.arange(len(srp.conn)), np.full(len(srp.conn), 0.5))
    np.testing.assert_allclose(half.force(q), 0.5 * srp.force(q), rtol=1e-14, atol=1e-20)
    from sailctrl.errors import ParameterError
    with pytest.raises(ParameterError, match="no triangle of device set"):
        srp_ecsw(srp, rho_eq, hub, m_node, V, train[:3], tol=0.99)

    def pressure_rates(rom, g, eta, sun, u_rcd):
        # the state whose hub attitude turns the inertial sunlight into `sun`
        z = rom.z_eq.copy()
        axis = np.cross(srp.sun, sun)
        ang = np.arcsin(np.linalg.norm(axis))
        z[:4] = np.r_[np.cos(ang / 2), -np.sin(ang / 2) * axis / max(np.linalg.norm(axis), 1e-300)]
        z[7:10], z[10:14] = g, eta
        zd = lambda u: np.asarray(rom.f(z, np.r_[0.0, 0.0, 0.0, u])).ravel()  # noqa: E731
        return zd(u_rcd) - zd(np.zeros(4)), z
    # (1) the contributions of each device set's switch are the full model's change
    g, eta, sun = train[0]
    zs = ca.SX.sym("z", full.nstates)
    Jh = ca.Function("Jh", [zs], [ca.jacobian(full._p_om(zs), zs)])
    Jp = ca.Function("Jp", [zs], [ca.jacobian(ca.gradient(full._T(zs), zs[14:]), zs)])
    for kset in range(4):
        u_rcd = np.eye(4)[kset]
        dz, z = pressure_rates(full, g, eta, sun, u_rcd)
        Rb = quat_to_matrix(z[:4])
        G1 = srp_contributions(srp, rho_eq, hub, m_node, V, [(g, eta, Rb.T @ srp.sun)],
                               controls=(1.0,)).reshape(5, -1, len(srp.conn)).sum(axis=2)
        dG = G1[1 + kset] - G1[0]                   # (torque (3), Q on (g, eta) (7))
        assert np.linalg.norm(dG[:3]) > 0
        # the model's momentum rates: the kernel's forces, per input
        np.testing.assert_allclose(np.asarray(Jh(z)) @ dz, dG[:3], rtol=0,
                                   atol=1e-8 * np.linalg.norm(dG[:3]))
        # (the film rotation's column by central differences of the Cayley map: ~1e-10)
        np.testing.assert_allclose(np.asarray(Jp(z)) @ dz, dG[3:], rtol=0,
                                   atol=1e-7 * np.abs(dG[3:]).max())
    # every device set keeps triangles (its input acts)
    assert all(np.isin(idx, hy.elements).any() for idx in srp.sets)
    # (3) held-out states: the hyper-reduced pressure terms against the full ones
    errs = []
    for u_rcd in ([1.0, 0.0, 0.5, 1.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.7]):
        for _ in range(4):
            g, eta, sun = sample()
            a = pressure_rates(full, g, eta, sun, u_rcd)[0]
            b = pressure_rates(hyp, g, eta, sun, u_rcd)[0]
            errs.append(np.linalg.norm(a - b) / np.linalg.norm(a))
    assert max(errs) < 5e-3, errs
