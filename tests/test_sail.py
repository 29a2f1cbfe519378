"""The IKAROS-class sail plant: model file, equilibrium, conservation, spin, nutation, damping.

Default tests use a coarse mesh (``mesh.n = 3``, ~400 DOF) so the whole file
runs in a couple of minutes; the 2000 s runs of the default mesh (about 90 minutes each on
2 shared cores) are ``@pytest.mark.manual`` (run by hand: ``pytest -m manual``).
"""

import numpy as np
import pytest

import sailctrl
from sailctrl.errors import ModelFileError, ParameterError, ShapeError
from sailctrl.sail import OUTPUTS, SailPlant

COARSE = {"mesh.n": 3}
UNDAMPED = {"tethers.center_damping": 0.0, "tethers.tip_damping": 0.0, "membrane.damping": 0.0}


@pytest.fixture(scope="module")
def default_plant():
    return sailctrl.load_model("ikaros")


@pytest.fixture(scope="module")
def coarse_undamped():
    return sailctrl.load_model("ikaros", **COARSE, **UNDAMPED)


def spin_axis_inertia(plant, x):
    """Inertia of the deformed craft about the axis of H (kg m2), and |H|."""
    I = plant.inertia_tensor(x)
    H = plant.angular_momentum(x)
    h = H / np.linalg.norm(H)
    return float(h @ I @ h), float(np.linalg.norm(H))


def test_default_model_sizes_labels_and_mass(default_plant):
    p = default_plant
    assert isinstance(p, SailPlant)
    assert p.ndof >= 1500 and p.nstates == 2 * p.ndof
    assert p.input_labels == ["tx", "ty", "tz"]
    assert p.output_labels == OUTPUTS
    assert p.output_labels[:8] == ["q0", "q1", "q2", "q3", "wx", "wy", "wz", "nutation"]
    s = p.structure
    # hub 290 kg + tips 4 x 0.5 + membranes (petals 0.08 kg/m2, bridges bare film)
    mem = s.group("membrane")
    assert s.total_mass == pytest.approx(290 + 2.0 + float(np.sum(mem.rho * mem.V)), rel=1e-12)
    assert 12.0 < float(np.sum(mem.rho * mem.V)) < 16.0
    I = p.inertia_tensor(p.x_eq)
    assert 700 < I[2, 2] < 900 and 1.7 < I[2, 2] / I[0, 0] < 2.1      # major-axis spinner
    # the hub as a whole (cluster + anchors) keeps hub.mass and hub.inertia
    hub = s.rigid_bodies[0]
    idx = [hub.centre_node] + hub.rim_nodes + list(p.geometry.anchor)
    m, X = s.node_mass[idx], s.X[idx]
    assert np.sum(m) == pytest.approx(290.0, rel=1e-12)
    J = sum(mi * (xi @ xi * np.eye(3) - np.outer(xi, xi)) for mi, xi in zip(m, X))
    assert np.allclose(J, [[66, 0, 0.5], [0, 69, 0], [0.5, 0, 91]], atol=1e-9)


def test_equilibrium_is_a_spinning_relative_equilibrium(default_plant):
    """Truth: x_eq = rotating-frame equilibrium at 2 rpm; tethers taut, membrane partly wrinkled."""
    p = default_plant
    eq = p.meta["equilibrium"]
    assert eq["residual"] <= 1e-5 and "pseudo-transient" in eq["method"]
    s = p.structure
    q = p.x_eq[:s.ndof]
    cab = s.group("cable")
    assert np.all(cab.axial_force(q) > 0)                             # every tether taut
    mem = s.group("membrane")
    reg = mem.regime(mem.strain(mem.gather(q)))
    assert np.count_nonzero(reg == 0) > 0 and np.count_nonzero(reg == 1) > 0   # taut + wrinkled
    y = p.output(0.0, p.x_eq, np.zeros(3))
    assert np.linalg.norm(y[:4]) == pytest.approx(1.0, abs=1e-12)
    assert y[6] == pytest.approx(2 * 2 * np.pi / 60, rel=1e-3)        # wz = 2 rpm
    assert 0 < y[7] < np.radians(2.0)         # hub tilted by its product of inertia
    assert y[12] > 0
    # the spin rate equals H / spin-axis inertia of the deformed craft
    Is, H = spin_axis_inertia(p, p.x_eq)
    assert H / Is == pytest.approx(p.omega, rel=1e-9)


def test_spin_override_and_nutation_initial_state():
    p = sailctrl.load_model("ikaros", **{"spin.rate_rpm": 1.5, **COARSE})
    assert p.omega == pytest.approx(1.5 * 2 * np.pi / 60)
    assert p.output(0, p.x_eq, np.zeros(3))[6] == pytest.approx(p.omega, rel=1e-3)
    x = p.initial_state(nutation_deg=3.0)
    H = p.angular_momentum(x)
    assert np.degrees(np.arctan2(np.hypot(H[0], H[1]), H[2])) == pytest.approx(3.0, abs=1e-6)
    assert np.allclose(p.linear_momentum(x), 0.0, atol=1e-10)
    assert np.array_equal(p.initial_state(), p.x_eq)


@pytest.mark.parametrize("key,value,message", [
    ("membrane.thickness", -7.5e-6, "membrane.thickness: must be > 0"),
    ("tip.mass", 0.0, "tip.mass: must be > 0"),
    ("mesh.n", 0, "mesh.n: must be >= 1"),
    ("membrane.thicknes", 1e-6, "unknown key 'membrane.thicknes' (did you mean 'thickness'?)"),
    ("bridge.width", 5.0, "bridge.width: must be <"),
    ("hub.radius", 2.0, "hub.radius: must be smaller"),
    ("hub.inertia", [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 5.0]], "hub.inertia: principal moments"),
    ("membrane.damping", -0.01, "membrane.damping: must be >= 0"),
    ("tethers.center_anchor_angle", 75.0, "tethers.center_anchor_angle: must be within [-60, 60]"),
    ("srp.rcd_width", 1.0, "srp.rcd_width: reflectivity-control devices act through solar"),
    ("reduction.compare_orders", [12, 0], "reduction.compare_orders: must be >= 1, got 0"),
    ("reduction.compare_orders", ["12"], "reduction.compare_orders: expected numbers, got '12'"),
    ("simulation.max_step", -0.25, "simulation.max_step: must be > 0, got -0.25"),
    ("srp.sun_direction", [float("inf"), 0.0, 1.0],
     "srp.sun_direction: must be a list of 3 finite numbers, got [inf, 0.0, 1.0]"),
    ("srp.reflectivity", 1.5, "srp.reflectivity: must be in [0, 1] (a fraction of the light)"),
    ("srp.emissivity_back", 3.0, "srp.emissivity_back: must be in [0, 1]"),
    ("hub.inertia", [["66", 0, 0.5], [0, 69, 0], [0.5, 0, 91]],
     "hub.inertia: must hold 9 finite numbers"),
    ("hub.inertia", [[True, 0, 0.5], [0, 69, 0], [0.5, 0, 91]],
     "hub.inertia: must hold 9 finite numbers"),
])
def test_bad_model_files_name_the_key(key, value, message):
    with pytest.raises(ModelFileError) as info:
        sailctrl.load_model("ikaros", **{key: value})
    assert message in str(info.value) and "ikaros.toml" in str(info.value)


def test_bad_file_on_disk(tmp_path):
    text = (sailctrl.models.MODELS_DIR / "ikaros.toml").read_text()
    p = tmp_path / "bad.toml"
    p.write_text(text.replace("thickness = 7.5e-6      # m\n", "thickness = -7.5e-6\n", 1))
    with pytest.raises(ModelFileError, match=r"bad\.toml: membrane\.thickness: must be > 0"):
        sailctrl.load_model(p)
    with pytest.raises(ModelFileError, match="is a directory, not a TOML file"):
        sailctrl.load_model(tmp_path)


def test_numeric_outputs_equal_the_symbolic_output(coarse_undamped):
    """outputs() (compiled kinematic part + numeric strain energy, chunks of 256 with a
    padded last chunk) equals the CasADi output h on every row."""
    import casadi as ca
    p = coarse_undamped
    rng = np.random.default_rng(3)
    x = p.initial_state(nutation_deg=3.0)
    X = x + 1e-3 * rng.normal(size=(300, p.nstates)) * np.abs(x).max()
    Y = p.outputs(X)
    ref = np.asarray(p.h.map(X.shape[0])(ca.DM(X.T), ca.DM.zeros(p.ninputs, X.shape[0]))).T
    assert Y.shape == (300, 13)
    assert np.allclose(Y, ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max(axis=0))
    assert np.allclose(p.outputs(X[7]), ref[7], rtol=1e-12, atol=1e-14 * np.abs(ref).max())


def test_outputs_match_numeric_hub_frame(coarse_undamped):
    p = coarse_undamped
    x = p.initial_state(nutation_deg=5.0)
    # turn the whole state by a large rotation about an oblique axis: outputs follow
    th, k = 2.5, np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    Rg = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    xr = p.state_from(p.positions(x) @ Rg.T, p.velocities(x) @ Rg.T)
    y, yr = p.output(0, x, np.zeros(3)), p.output(0, xr, np.zeros(3))
    assert np.allclose(yr[4:], y[4:], rtol=1e-9, atol=1e-12)          # rates, nutation, tips, W
    q0, q1, q2, q3 = yr[:4]
    R = np.array([[1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
                  [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)],
                  [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)]])
    assert np.allclose(R, p.hub_rotation(xr), atol=1e-9)
    assert np.allclose(R, Rg @ p.hub_rotation(x), atol=1e-9)
    # body rates: R w_body = hub angular velocity from the cluster's velocities
    w_in = R @ yr[4:7]
    hub = p.structure.rigid_bodies[0]
    P, V = p.positions(xr), p.velocities(xr)
    c = hub.centre_node
    for k_ in hub.rim_nodes:
        assert np.allclose(V[k_] - V[c], np.cross(w_in, P[k_] - P[c]), atol=1e-6)
    # strain energy output = elastic energy without the hub's penalty links
    s = p.structure
    W = sum(g.strain_energy(x[:s.ndof]) for g in s.groups if g.name != "link")
    assert y[12] == pytest.approx(W, rel=1e-10)


def test_torque_impulse_changes_angular_momentum_along_body_axis(coarse_undamped):
    p = coarse_undamped
    x = p.x_eq
    R = p.hub_rotation(x)
    x1 = p.impulse_state(x, [0.0, 2.0, 0.0])
    assert np.allclose(p.angular_momentum(x1) - p.angular_momentum(x), 2.0 * R[:, 1], atol=1e-9)
    assert np.allclose(p.linear_momentum(x1), p.linear_momentum(x), atol=1e-12)



def nutation_frequency(t, w):
    """Frequency (rad/s) of the dominant oscillation of ``w(t)`` (fine periodogram peak)."""
    w = w - np.mean(w)
    om = np.linspace(0.01, 1.0, 20000)
    P = np.abs(np.exp(-1j * np.outer(om, t)) @ (w * np.hanning(len(t))))
    return float(om[np.argmax(P)])


@pytest.fixture(scope="module")
def nutating_run(coarse_undamped):
    """Undamped coarse sail, 1 deg initial nutation, 240 s (module-shared run)."""
    p = coarse_undamped
    return sailctrl.simulate(p, 240.0, dt=1.0, x0=p.initial_state(nutation_deg=1.0))


def test_conservation_undamped_run_and_spin_rate(coarse_undamped, nutating_run):
    """Truth: no damping, input or SRP: L conserved to round-off, E to the Newton tolerance.

    And at every sample the hub's spin rate equals |H| / (spin-axis inertia of
    the deformed craft) to the nutation's share (the transverse rate is ~2 %
    of the spin at 1 deg of nutation on this craft).
    """
    p, res = coarse_undamped, nutating_run
    assert res.success, res.message
    E = p.energy(res.x)
    L = p.angular_momentum(res.x)
    P = p.linear_momentum(res.x)
    assert np.max(np.linalg.norm(L - L[0], axis=1)) <= 1e-10 * np.linalg.norm(L[0])
    assert np.max(np.linalg.norm(P, axis=1)) <= 1e-10 * np.linalg.norm(L[0])
    assert np.max(np.abs(E - E[0])) <= 1e-8 * E[0]
    wz = res.output("wz")
    for k in range(0, len(res.t), 40):
        Is, H = spin_axis_inertia(p, res.x[k])
        assert wz[k] == pytest.approx(H / Is, rel=0.03)


def test_extrapolated_guess_changes_the_iterations_not_the_trajectory():
    """Truth: the Newton guess does not change the step's equations.  40 s of the coarse sail
    at 1 deg of nutation with the deformation extrapolated in the turning frame and with the
    rigid-motion + h vdef guess: the states agree to the Newton tolerance (1e-9 m here), and
    the extrapolated guess is actually used (the first guesses differ)."""
    runs = []
    for extrapolate in (True, False):
        p = sailctrl.load_model("ikaros", **COARSE, **{"simulation.tol": 1e-10})
        integ = p.integrator
        integ.extrapolate = extrapolate
        res = sailctrl.simulate(p, 40.0, dt=1.0, x0=p.initial_state(nutation_deg=1.0))
        assert res.success, res.message
        # the guess for the next step from the last two states of the run
        q0, v0 = res.x[-1][:p.ndof], res.x[-1][p.ndof:]
        runs.append((res, integ._predict(q0, v0, integ.max_step)))
    (a, ga), (b, gb) = runs
    assert np.max(np.abs(a.x[:, :a.x.shape[1] // 2] - b.x[:, :b.x.shape[1] // 2])) < 1e-9
    assert np.max(np.abs(ga - gb)) > 1e-6


def test_max_step_is_the_step_and_dt_the_sample():
    """Truth: ``simulation.max_step`` sub-steps the sample step ``dt``, so a plant with
    ``dt = 0.5, max_step = 0.25`` runs the same energy-momentum steps as one with
    ``dt = 0.25`` (20 s of the coarse sail at 1 deg, sampled at 1 s: equal to the Newton
    tolerance; bitwise here), and both differ from 0.5 s steps (by 3 cm); a ``dt`` finer than ``max_step`` is the
    step (``min(dt, max_step)``)."""
    kw = {**COARSE, "simulation.tol": 1e-10}
    runs = {}
    for name, over in {"sub": {"simulation.dt": 0.5, "simulation.max_step": 0.25},
                       "fine": {"simulation.dt": 0.25, "simulation.max_step": None},
                       "coarse": {"simulation.dt": 0.5, "simulation.max_step": 0.5}}.items():
        p = sailctrl.load_model("ikaros", **kw, **{k: v for k, v in over.items() if v})
        runs[name] = sailctrl.simulate(p, 20.0, dt=1.0, x0=p.initial_state(nutation_deg=1.0))
        assert runs[name].success, runs[name].message
    assert p.dt_hint == 0.5
    q = {k: r.x[:, :r.x.shape[1] // 2] for k, r in runs.items()}
    assert np.max(np.abs(q["sub"] - q["fine"])) < 1e-8
    assert np.max(np.abs(q["sub"] - q["coarse"])) > 1e-5
    p = sailctrl.load_model("ikaros", **COARSE, **{"simulation.dt": 0.1, "simulation.max_step": 0.25})
    assert p.integrator_options["max_step"] == 0.1 and p.dt_hint == 0.1


def test_damped_fallback_converges_or_gives_up_within_its_budget():
    """The damped-Newton fallback takes the engine's step (same equations: it converges to
    the plain Newton solution within the tolerance) and, with too small a budget, gives up
    (the engine then cuts the step) instead of iterating on."""
    from sailctrl.integrate.energy_momentum import _NewtonFailure
    p = sailctrl.load_model("ikaros", **COARSE)
    integ = p.integrator
    x = p.initial_state(nutation_deg=2.0)
    q0, v0 = x[:p.ndof], x[p.ndof:]
    h, u = integ.max_step, np.zeros(integ.ninputs)
    guess = integ._predict(q0, v0, h)
    q1, _, _, _ = integ.step(q0, v0, h, u)
    counts = []
    orig = integ._residual

    def counting(*args):
        counts.append(1)
        return orig(*args)

    integ._residual = counting
    integ.damped_budget = 1000
    qd, _, _, _ = integ._damped_step(q0, v0, h, u, guess)
    assert np.max(np.abs(qd - q1)) <= 20 * integ.tol * integ.L
    n_needed = len(counts)
    assert n_needed > 2
    integ.damped_budget = 1
    counts.clear()
    with pytest.raises(_NewtonFailure, match="within 1 residual evaluations|no decrease"):
        integ._damped_step(q0, v0, h, u, guess)
    assert len(counts) <= 11                      # the first iteration's line search at most


def test_nutation_frequency_vs_rigid_body(coarse_undamped, nutating_run):
    """Body-frame nutation frequency of the hub vs the rigid craft's (I_s/I_t - 1) Omega.

    Truth (physics.md section 9): a rigid axisymmetric body spinning at Omega
    nutates in its body frame at lambda = (I_s/I_t - 1) Omega.  For the whole
    craft as a rigid body (deformed inertia, I_s/I_t ~ 1.9) that is ~0.19 rad/s
    at 2 rpm; for the hub alone (91 / 67.5) it is ~0.07 rad/s.  The sail is
    not rigid: it hangs on compliant center tethers and is stiffened out of
    plane only by centrifugal tension, so the hub does not carry the sail
    along as a rigid body would.  The dominant oscillation of the hub's
    transverse rates is the coupled hub-nutation mode, which lies between the
    two rigid limits (measured ~0.099 rad/s = 0.53 x the rigid-craft value,
    1.36 x the hub-alone value on the coarse mesh); a weaker peak near Omega
    (~0.21 rad/s) carries the sail's own tilt mode.
    """
    p, res = coarse_undamped, nutating_run
    I = p.inertia_tensor(p.x_eq)
    lam_rigid = (I[2, 2] / (0.5 * (I[0, 0] + I[1, 1])) - 1.0) * p.omega
    J = np.asarray(p.config["hub"]["inertia"])
    lam_hub = (J[2, 2] / (0.5 * (J[0, 0] + J[1, 1])) - 1.0) * p.omega
    lam = nutation_frequency(res.t, res.output("wx"))
    print(f"nutation frequency: measured {lam:.4f} rad/s, rigid craft {lam_rigid:.4f} rad/s "
          f"(ratio {lam / lam_rigid:.3f}), hub alone {lam_hub:.4f} rad/s")
    assert lam_hub < lam < lam_rigid
    assert lam == pytest.approx(0.53 * lam_rigid, rel=0.15)
    assert nutation_frequency(res.t, res.output("wy")) == pytest.approx(lam, rel=0.02)


@pytest.mark.manual
def test_default_sail_2000s_conservation():
    """Truth: the default mesh (>= 1500 DOF), undamped, 2000 s: L to round-off, E to the tolerance."""
    p = sailctrl.load_model("ikaros", **UNDAMPED)
    res = sailctrl.simulate(p, 2000.0, dt=1.0, x0=p.initial_state(nutation_deg=1.0))
    assert res.success, res.message
    E = p.energy(res.x[::10])
    L = p.angular_momentum(res.x[::10])
    assert np.max(np.linalg.norm(L - L[0], axis=1)) <= 1e-10 * np.linalg.norm(L[0])
    assert np.max(np.abs(E - E[0])) <= 1e-5 * E[0]


def test_solar_radiation_pressure_flat_plate():
    """Truth: physics.md section 8 flat plate, face-on: F = P A [(1 + r s) + B_f (1 - s) r + (1 - r) k]."""
    p = sailctrl.load_model("ikaros", **COARSE, **{"srp.enabled": True})
    s = p.structure
    x = p.x_eq
    f = p.srp.force(x[:s.ndof]).reshape(-1, 3)
    F = f.sum(axis=0)
    mem = s.group("membrane")
    A = float(np.sum(mem.area))
    c = p.config["srp"]
    k = (c["emissivity_front"] * c["B_front"] - c["emissivity_back"] * c["B_back"]) / (
        c["emissivity_front"] + c["emissivity_back"])
    r, sp = c["reflectivity"], c["specular"]
    Fn = c["pressure"] * A * ((1 + r * sp) + c["B_front"] * (1 - sp) * r + (1 - r) * k)
    assert F[2] == pytest.approx(Fn, rel=2e-3)            # the sail is nearly face-on
    assert abs(F[0]) + abs(F[1]) < 1e-3 * F[2]
    # the symbolic plant carries the same force
    q, v = x[:s.ndof], x[s.ndof:]
    acc = p.dynamics(0.0, x, np.zeros(3))[s.ndof:]
    ref = (p.srp.force(q) - s.internal_force(q, v)) / s.mass
    assert np.allclose(acc, ref, rtol=1e-8, atol=1e-9 * np.abs(ref).max())
    # and the energy-momentum run: linear momentum grows by the impulse of the midpoint forces
    h = p.integrator.max_step                            # samples = steps (the midpoints)
    res = sailctrl.simulate(p, 20.0, dt=h)
    Q = res.x[:, :s.ndof]
    imp = sum(p.srp.force(0.5 * (Q[k] + Q[k + 1])).reshape(-1, 3).sum(axis=0) * h
              for k in range(len(res.t) - 1))
    P = p.linear_momentum(res.x[-1])
    assert np.allclose(P, imp, rtol=0, atol=1e-6 * np.linalg.norm(imp))
    assert P[2] == pytest.approx(F[2] * 20.0, rel=3e-2)
    assert not sailctrl.load_model("ikaros", **COARSE).config["srp"]["enabled"]


def test_sail_plant_pickles_cheaply(coarse_undamped):
    import pickle
    p = coarse_undamped
    blob = pickle.dumps(p)
    assert len(blob) < 100_000                    # rebuilt from the config, x_eq carried over
    c = pickle.loads(blob)
    x = p.initial_state(nutation_deg=1.0)
    assert np.array_equal(c.x_eq, p.x_eq)
    assert np.array_equal(p.dynamics(0, x, [0, 0, 0.1]), c.dynamics(0, x, [0, 0, 0.1]))
    assert np.allclose(p.output(0, x, np.zeros(3)), c.output(0, x, np.zeros(3)), rtol=0, atol=0)


def _strip_integral(b, d, delta, power):
    """Integral of 2 (x - d) x^power dx over the outer element row [b - delta, b] of a petal."""
    F = lambda x: 2 * (x ** (power + 2) / (power + 2) - d * x ** (power + 1) / (power + 1))  # noqa
    return F(b) - F(b - delta)


def test_reflectivity_control_inputs_hand_solution_and_angular_momentum_balance():
    """Truth: switching petal 1's edge strip (an element row of the trapezoid) to diffuse lowers
    its face-on pressure from P C_on to P C_off, C = (1 + r s) + B_f (1 - s) r + (1 - r) k, so
    on the flat reference the hub-frame torque changes by -(C_off - C_on) P int 2 (x - d) x dx
    about y and not at all about x, z; in the energy-momentum run the angular momentum about
    the origin changes by exactly the impulse of the midpoint torque."""
    p = sailctrl.load_model("ikaros", **COARSE, **{"srp.enabled": True, "srp.rcd_width": 1.5})
    assert p.input_labels == ["tx", "ty", "tz", "refl1", "refl2", "refl3", "refl4"]
    s, g, c = p.structure, p.geometry, p.config["srp"]
    q = s.X.reshape(-1)                                       # flat reference, z = 0
    X = s.X

    def torque(u_rcd):
        f = p.srp.force(q, np.asarray(u_rcd, float)).reshape(-1, 3)
        return np.sum(np.cross(X, f), axis=0)

    k = (c["emissivity_front"] * c["B_front"] - c["emissivity_back"] * c["B_back"]) / (
        c["emissivity_front"] + c["emissivity_back"])
    C = lambda r, sp: (1 + r * sp) + c["B_front"] * (1 - sp) * r + (1 - r) * k  # noqa: E731
    dC = C(c["reflectivity_off"], 0.0) - C(c["reflectivity"], c["specular"])
    delta = (g.b - g.a) / g.n                               # one row (centroids 0.6, 1.2 m in)
    arm = _strip_integral(g.b, g.d, delta, 1)
    area = _strip_integral(g.b, g.d, delta, 0)
    assert sum(s.group("membrane").area[i] for i in p.rcd_sets[0]) == pytest.approx(area, 1e-12)
    dtau = torque([1, 0, 0, 0]) - torque([0, 0, 0, 0])
    assert dtau[1] == pytest.approx(-dC * c["pressure"] * arm, rel=1e-10)
    assert abs(dtau[0]) + abs(dtau[2]) <= 1e-9 * abs(dtau[1])
    # petal 2 (on +y) turns the torque a quarter turn; half-on is between off and on
    dtau2 = torque([0, 1, 0, 0]) - torque([0, 0, 0, 0])
    assert dtau2 == pytest.approx([-dtau[1], 0.0, 0.0], abs=1e-9 * abs(dtau[1]))
    mid = torque([0.5, 0, 0, 0]) - torque([0, 0, 0, 0])
    assert 0 < mid[1] / dtau[1] < 1
    # dynamics: the symbolic plant and the EMM carry the same input
    u = np.array([0, 0, 0, 1.0, 0, 0, 0])
    x = p.x_eq
    acc = p.dynamics(0.0, x, u)[s.ndof:]
    ref = (p.srp.force(x[:s.ndof], u[3:]) - s.internal_force(x[:s.ndof], x[s.ndof:])) / s.mass
    assert np.allclose(acc, ref, rtol=1e-8, atol=1e-9 * np.abs(ref).max())
    h = p.integrator.max_step                            # samples = steps (the midpoints)
    res = sailctrl.simulate(p, 10.0, dt=h, u=u)
    assert res.success, res.message
    m = s.node_mass
    Q = res.x[:, :s.ndof].reshape(len(res.t), -1, 3)
    V = res.x[:, s.ndof:].reshape(len(res.t), -1, 3)
    L = np.einsum("i,tij->tj", m, np.cross(Q, V))
    imp = sum(np.sum(np.cross(0.5 * (Q[j] + Q[j + 1]),
                              p.srp.force(0.5 * (Q[j] + Q[j + 1]).reshape(-1), u[3:])
                              .reshape(-1, 3)), axis=0) * h for j in range(len(res.t) - 1))
    assert np.allclose(L[-1] - L[0], imp, rtol=0, atol=1e-6 * np.linalg.norm(imp))
    with pytest.raises(sailctrl.errors.ParameterError, match="refl1"):
        p.impulse_state(x, [0, 0, 0, 1.0, 0, 0, 0])
    with pytest.raises(ModelFileError, match="srp.rcd_width: 0.1 m covers no triangle"):
        sailctrl.load_model("ikaros", **COARSE, **{"srp.enabled": True, "srp.rcd_width": 0.1})


@pytest.mark.slow
def test_large_nutation_run_completes_dissipates_and_keeps_angular_momentum():
    """5 deg of nutation on the coarse sail, 100 s (until the damping's on/off state was taken
    at the step's start, Newton cycled on a slack/wrinkled pair and the run stopped at 40 s).
    Truth: damped and unforced, angular momentum is conserved to the Newton tolerance
    (the line-search fallback accepts stagnated iterates within 10 x tol) and the energy
    never rises by more than the step's energy tolerance."""
    p = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    res = sailctrl.simulate(p, 100.0, dt=1.0, x0=p.initial_state(nutation_deg=5.0))
    assert res.success, res.message
    L = p.angular_momentum(res.x)
    assert np.max(np.linalg.norm(L - L[0], axis=1)) <= 1e-8 * np.linalg.norm(L[0])
    E = p.energy(res.x)
    assert np.all(np.diff(E) <= 1e-9 * E[0]) and E[-1] < E[0]


def test_failed_run_is_reported_with_its_time_and_keeps_its_samples():
    """A run whose Newton iteration cannot converge (one iteration allowed, no step cuts):
    status -1, a message naming the failure time, and every sample before it kept."""
    import re
    p = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    integ = p.integrator
    res0 = sailctrl.simulate(p, 3.0, dt=1.0, x0=p.initial_state(nutation_deg=5.0))
    assert res0.success
    integ.max_iter, integ.max_cuts = 1, 0
    res = sailctrl.simulate(p, 100.0, dt=1.0, x0=res0.x[-1])
    assert res.status == -1
    t_fail = float(re.search(r"failed at t = ([0-9.eE+-]+) s", res.message).group(1))
    assert res.t[-1] <= t_fail < res.t[-1] + 1.0 + 1e-9
    assert len(res.t) == int(round(res.t[-1])) + 1 and np.all(np.isfinite(res.x))


def test_initial_state_refuses_what_it_cannot_honour():
    """nutation_deg and transverse_rate together (one would be dropped), a non-finite rate,
    a string angle: ParameterError naming the argument; one of them alone is honoured."""
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    with pytest.raises(ParameterError, match="give nutation_deg or transverse_rate, not both"):
        plant.initial_state(nutation_deg=5.0, transverse_rate=0.0)
    with pytest.raises(ParameterError, match="transverse_rate must be a finite number, got nan"):
        plant.initial_state(transverse_rate=float("nan"))
    with pytest.raises(ParameterError, match="nutation_deg must be a finite number, got 'abc'"):
        plant.initial_state(nutation_deg="abc")
    x = plant.initial_state(transverse_rate=0.01)
    assert not np.array_equal(x, plant.x_eq)
    with pytest.raises(ShapeError, match="x0: its node positions have a singular inertia"):
        sailctrl.simulate(plant, 2.0, dt=1.0, x0=np.zeros(plant.nstates))
    with pytest.raises(ShapeError, match=rf"u\(t, y\) must return {plant.ninputs} finite "
                       r"values, got array\(\[nan"):
        sailctrl.simulate(plant, 2.0, dt=1.0,
                          u=lambda t, y: np.full(plant.ninputs, np.nan))


def test_numpy_integer_override_is_an_integer():
    """An override computed with NumPy (np.int64) is the whole number it holds: the same
    plant as the plain int, recorded as an int."""
    a = sailctrl.load_model("ikaros", **{"mesh.n": np.int64(2)})
    b = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    assert a.ndof == b.ndof and np.array_equal(a.x_eq, b.x_eq)
    assert type(a.meta["config"]["mesh"]["n"]) is int
