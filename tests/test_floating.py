"""Hub-frame reduced models.  Truths: the full finite-element plant (energy-momentum
integrator), conservation of angular momentum, exact state maps."""

import numpy as np
import pytest

import sailctrl
from sailctrl.integrate_batch import CasadiRK
from sailctrl.pipeline import nrmse
from sailctrl.reduction.floating import FloatingFrameModel, hub_nodes, relative_equilibrium

SPINNER = __import__("pathlib").Path(__file__).parent / "data" / "spinner.toml"


@pytest.fixture(scope="module")
def setup():
    plant = sailctrl.load_model(SPINNER)
    s = plant.structure
    omega = np.array([0.0, 0.0, 1.0])
    rho = relative_equilibrium(plant, omega)
    hub = hub_nodes(s)
    free = np.setdiff1d(np.arange(s.ndof), (np.array(hub)[:, None] * 3 + np.arange(3)).ravel())
    Phi = np.zeros((s.ndof, free.size))
    Phi[free, np.arange(free.size)] = 1.0
    rom = FloatingFrameModel(plant, Phi, rho, omega,
                             node_outputs=[("tip1_w", 4, [0.0, 0.0, 1.0], 0.0)])
    z0 = rom.z_eq.copy()
    z0[4] += 0.05                                   # transverse rate: nutation
    z0[7 + rom.k + list(free).index(4 * 3 + 2)] = 0.05   # out-of-plane tip velocity
    x0 = rom.reconstruct(z0)
    full = sailctrl.simulate(plant, 5.0, dt=1e-2, x0=x0)
    return plant, rom, z0, x0, full, Phi


def test_state_maps_and_invariants_agree_with_the_plant(setup):
    plant, rom, z0, x0, _, _ = setup
    np.testing.assert_allclose(rom.reduce_state(x0), z0, atol=1e-12)
    np.testing.assert_allclose(rom.angular_momentum(z0), plant.angular_momentum(x0), rtol=1e-12)
    kinetic_full = plant.energy(x0) - plant.structure.strain_energy(x0[:plant.ndof])
    assert abs(rom.kinetic_energy(z0) - kinetic_full) <= 1e-12 * kinetic_full
    assert np.linalg.norm(plant.linear_momentum(x0)) <= 1e-12


def test_equilibrium_is_a_relative_equilibrium(setup):
    """At z_eq the model is stationary (residual ~ round-off) and spins at omega_eq."""
    plant, rom, *_ = setup
    assert rom.residual_eq <= 1e-9
    zdot = rom.dynamics(0.0, rom.z_eq, np.zeros(3))
    assert np.max(np.abs(zdot[4:])) <= 1e-9
    # centrifugal stretch of the cables: the tips moved outwards
    assert np.all(np.linalg.norm(rom.rho_eq[4:8, :2], axis=1) > 2.0)


def test_full_basis_model_reproduces_the_finite_element_plant(setup):
    """With every flexible DOF kept, the hub-frame ODE (RK) and the inertial FE plant (EMM)
    are the same mechanics: hub rates agree to 1e-5 rad/s over 5 s (measured 5e-7)."""
    plant, rom, z0, x0, full, _ = setup
    red = sailctrl.simulate(rom, 5.0, dt=1e-2, x0=z0, integrator=CasadiRK())
    Zf = np.array([rom.reduce_state(x) for x in full.x])
    assert np.max(np.abs(Zf[:, 4:7] - red.x[:, 4:7])) <= 1e-5
    assert np.max(np.abs(Zf[:, 7:] - red.x[:, 7:])) <= 1e-4
    H = np.array([rom.angular_momentum(z) for z in red.x])
    assert np.max(np.abs(H - H[0])) <= 1e-10 * np.linalg.norm(H[0])
    # the nutation output is the angle between the body z axis and H
    y = red.y[0]
    h_body = np.asarray(rom._p_om(z0)).ravel()
    assert abs(y[rom.output_labels.index("nutation")]
               - np.arccos(h_body[2] / np.linalg.norm(h_body))) <= 1e-12


def test_pod_truncated_hub_frame_model_tracks_hub_rates(setup):
    """POD of the full run's body-frame displacements, 4 of 12 modes: hub-rate NRMSE <= 1 %."""
    plant, rom, z0, x0, full, Phi = setup
    Zf = np.array([rom.reduce_state(x) for x in full.x])
    U, _ = sailctrl.pod(Zf[:, 7:7 + rom.k].T, order=4, center=False)
    rom4 = FloatingFrameModel(plant, Phi @ U, rom.rho_eq, rom.omega_eq)
    z4 = rom4.reduce_state(x0)
    red = sailctrl.simulate(rom4, 5.0, dt=1e-2, x0=z4, integrator=CasadiRK())
    err = nrmse(red.x[:, 4:6], Zf[:, 4:6])
    assert np.all(err <= 0.01)
    H = np.array([rom4.angular_momentum(z) for z in red.x])
    assert np.max(np.abs(H - H[0])) <= 1e-10 * np.linalg.norm(H[0])


def test_save_load_and_c_export(setup, tmp_path):
    """The hub-frame model saves without pickles, reloads without the plant, and its generated
    C reproduces the Python model."""
    from sailctrl.export.codegen import check_c, export_c
    plant, rom, z0, x0, _, Phi = setup
    small = FloatingFrameModel(plant, Phi[:, :4], rom.rho_eq, rom.omega_eq)
    small.save(tmp_path / "rom")
    back = sailctrl.load_rom(tmp_path / "rom")
    z = small.reduce_state(x0)
    u = np.array([0.1, -0.2, 0.05])
    np.testing.assert_array_equal(back.dynamics(0.0, z, u), small.dynamics(0.0, z, u))
    np.testing.assert_array_equal(back.reduce_state(x0), z)
    np.testing.assert_array_equal(back.angular_momentum(z), small.angular_momentum(z))
    man = export_c(small, tmp_path / "c")
    assert check_c(tmp_path / "c", small) <= 1e-12
    # the manifest's equilibrium is the hub's (unit quaternion, equilibrium spin), the test
    # point its finite values there, x_eq the full equilibrium state
    np.testing.assert_array_equal(man["equilibrium"]["z_eq"], small.z_eq)
    # (the plant's hub attitude at its equilibrium, q0 >= 0: the two start alike)
    np.testing.assert_allclose(man["equilibrium"]["z_eq"][:4], small.reduce_state(plant.x_eq)[:4],
                               atol=1e-12)
    assert man["equilibrium"]["z_eq"][0] > 0
    assert len(man["equilibrium"]["x_eq"]) == plant.nstates
    np.testing.assert_allclose(man["equilibrium"]["x_eq"], small.reconstruct(small.z_eq))
    assert all(v is not None for v in man["test_point"]["y"])
    np.testing.assert_allclose(man["test_point"]["y"], small.output(0.0, small.z_eq, small.u_eq))
    assert man["units"]["inputs"]["tx"] == "N m" and man["units"]["outputs"]["wz"] == "rad/s"


def test_implicit_midpoint_default_is_second_order_and_keeps_momentum(setup):
    """Hub-frame models integrate by default with the implicit midpoint rule (stiff film
    modes): against DOP853 its error falls 4x when the step halves (second order), and the
    angular momentum it keeps is measured here (1e-6 relative over 5 s at 5 ms steps)."""
    from sailctrl.integrate_batch import ImplicitMidpoint
    plant, rom, z0, x0, full, Phi = setup
    rom4 = FloatingFrameModel(plant, Phi[:, :4], rom.rho_eq, rom.omega_eq)
    assert isinstance(rom4.integrator_hint, ImplicitMidpoint)
    z4 = rom4.reduce_state(x0)
    ref = sailctrl.simulate(rom4, 2.0, dt=0.1, x0=z4, integrator=CasadiRK())
    errs = []
    for sub in (2, 4):
        r = sailctrl.simulate(rom4, 2.0, dt=0.1, x0=z4, integrator=ImplicitMidpoint(sub))
        errs.append(np.max(np.abs(r.x[:, 4:7] - ref.x[:, 4:7])))
    assert 3.0 <= errs[0] / errs[1] <= 5.0
    r = sailctrl.simulate(rom4, 5.0, dt=1e-2, x0=z4)
    H = np.array([rom4.angular_momentum(z) for z in r.x])
    assert np.max(np.abs(H - H[0])) <= 1e-6 * np.linalg.norm(H[0])


def test_implicit_midpoint_runner_pickles_and_feedback_steps_agree(setup):
    """The runner goes to worker processes (pickled, compiled or serialized functions) and the
    feedback path (one sample per call) takes the same steps as the batch path."""
    import pickle

    from sailctrl.integrate_batch import ImplicitMidpoint
    plant, rom, z0, x0, full, Phi = setup
    rom4 = FloatingFrameModel(plant, Phi[:, :4], rom.rho_eq, rom.omega_eq)
    z4 = rom4.reduce_state(x0)
    im = ImplicitMidpoint(substeps=2)
    runner = im.prepare(rom4, 0.05, 40, rom4.z_eq, np.zeros(3))
    U = np.zeros((1, 40, 3))
    U[0, 5:10, 0] = 0.2
    X = runner(z4[None, :], U)[0]
    X2 = pickle.loads(pickle.dumps(runner))(z4[None, :], U)[0]
    np.testing.assert_allclose(X2, X, rtol=0, atol=1e-13)
    step = im.step_function(rom4, 0.05)
    x = z4.copy()
    for i in range(40):
        x = step(x, U[0, i])
        np.testing.assert_allclose(x, X[i + 1], rtol=0, atol=1e-13)
    assert np.all(np.isfinite(X)) and np.abs(X[-1, 4] - X[0, 4]) > 1e-6   # the pulse acted


def test_implicit_midpoint_halves_a_step_that_newton_cannot_take(setup):
    """A 1-iteration Newton cannot meet the tolerance: steps are halved (counted) and, with no
    halving allowed, the trajectory ends in NaN (reported, never silently continued)."""
    from sailctrl.integrate_batch import ImplicitMidpoint
    plant, rom, z0, x0, full, Phi = setup
    rom4 = FloatingFrameModel(plant, Phi[:, :4], rom.rho_eq, rom.omega_eq)
    z4 = rom4.reduce_state(x0)
    ref = ImplicitMidpoint(substeps=2).prepare(rom4, 0.05, 10, rom4.z_eq, np.zeros(3))(z4)[0]
    strict = ImplicitMidpoint(substeps=2, max_iter=2, max_cuts=0)
    out = strict.prepare(rom4, 0.05, 10, rom4.z_eq, np.zeros(3))(z4)[0]
    assert np.isnan(out[-1]).all()
    r = sailctrl.simulate(rom4, 0.5, dt=0.05, x0=z4, integrator=strict)
    assert r.status == -1 and "non-finite" in r.message and len(r.t) < 11
    halving = ImplicitMidpoint(substeps=2, max_iter=2, max_cuts=10)
    runner = halving.prepare(rom4, 0.05, 10, rom4.z_eq, np.zeros(3))
    out = runner(z4)[0]
    assert runner.cuts > 0 and np.all(np.isfinite(out))
    assert np.max(np.abs(out[:, 4:7] - ref[:, 4:7])) <= 1e-6
