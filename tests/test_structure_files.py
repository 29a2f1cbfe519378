"""Structure files: the api.md format, every bad value named, built-in FE models."""

import pickle
import textwrap

import numpy as np
import pytest

import sailctrl
from sailctrl.errors import ModelFileError
from sailctrl.fem import FEPlant

API_EXAMPLE = """
kind = "structure"
dim = 3
[nodes]
position = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
mass = [0.1, 0.1, 0.1]
[[element]]
type = "truss"
nodes = [[0, 1]]
EA = 1.0e3
damping = 0.0
[[element]]
type = "membrane"
nodes = [[0, 1, 2]]
E = 3.5e9
nu = 0.3
thickness = 5.0e-6
wrinkling = true
[[constraint]]
type = "fixed"
nodes = [0]
[[input]]
name = "fx2"
node = 2
direction = [1.0, 0.0, 0.0]
[[output]]
name = "x1"
node = 1
quantity = "position"
direction = [1.0, 0.0, 0.0]
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_api_example_loads(tmp_path):
    plant = sailctrl.load_model(write(tmp_path, API_EXAMPLE))
    assert isinstance(plant, FEPlant)
    assert (plant.nstates, plant.ninputs, plant.noutputs) == (18, 1, 1)
    assert plant.input_labels == ["fx2"] and plant.output_labels == ["x1"]
    assert plant.output(0, plant.x_eq, [0.0])[0] == pytest.approx(1.0)
    # a unit force on node 2 for 1 ms: velocity impulse 1e-3 / 0.1 along x
    x1 = plant.impulse_state(plant.x_eq, [1e-3])
    assert plant.velocities(x1)[2] == pytest.approx([1e-2, 0.0, 0.0])
    assert plant.model_file.endswith("s.toml")


@pytest.mark.parametrize("old,new,message", [
    ("thickness = 5.0e-6", "thickness = -5e-06", "element[1].thickness: must be > 0, got -5e-06"),
    ("nodes = [[0, 1]]", "nodes = [[0, 7]]", "element[0].nodes: node index 7 out of range 0..2"),
    ("[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]", "[1.0, 0.0], [0.0, 1.0, 0.0]]",
     "nodes.position[1]: must be a list of 3 numbers"),
    ("EA = 1.0e3", "EA = 1.0e3\nthickness = 1e-3", "element[0].thickness: is not a key of a 'truss'"),
    ("EA = 1.0e3", "EAA = 1.0e3", "unknown key 'element[0].EAA' (did you mean 'EA'?)"),
    ("EA = 1.0e3", "", "element[0].EA: missing required key for a 'truss' element"),
    ("nu = 0.3", "nu = 0.7", "element[1].nu: must be in (-1, 0.5), got 0.7"),
    ('type = "fixed"', 'type = "glued"', "constraint[0].type: must be one of"),
    ('direction = [1.0, 0.0, 0.0]               # a force, N', 'direction = [1.0, 0.0]',
     "input[0].direction: must be a list of 3 numbers"),
    ('quantity = "position"', 'quantity = "acceleration"', "output[0].quantity: must be one of"),
    ("mass = [0.1, 0.1, 0.1]", "mass = [0.1, 0.1]", "nodes.mass: must have one entry per node (3)"),
    ("nodes = [0]", "nodes = [3]", "constraint[0].nodes: node index 3 out of range 0..2"),
    ("dim = 3", "dim = 4", "dim: must be one of [2, 3], got 4"),
    ('direction = [1.0, 0.0, 0.0]               # a force, N', 'direction = [0.0, 0.0, 0.0]',
     "input[0].direction: must be nonzero"),
    ('quantity = "position"\ndirection = [1.0, 0.0, 0.0]',
     'quantity = "position"\ndirection = [0.0, 0.0, 0.0]', "output[0].direction: must be nonzero"),
    ("EA = 1.0e3", "EA = inf", "element[0].EA: must be a finite number, got inf"),
    ("E = 3.5e9", "E = nan", "element[1].E: must be a finite number, got nan"),
    ("mass = [0.1, 0.1, 0.1]", "mass = [0.1, inf, 0.1]", "nodes.mass: must be a finite number"),
    ("EA = 1.0e3", "EA = 1.0e3\nrest_length = inf", "element[0].rest_length: must be a finite"),
    ("mass = [0.1, 0.1, 0.1]", 'mass = [0.1, 0.1, 0.1]\nlabels = ["a", "b", "a"]',
     "nodes.labels: must be distinct (they name the states), repeated: ['a']"),
])
def test_bad_values_name_the_key(tmp_path, old, new, message):
    text = API_EXAMPLE.replace("direction = [1.0, 0.0, 0.0]\n[[output]]",
                               "direction = [1.0, 0.0, 0.0]               # a force, N\n[[output]]")
    assert old in text
    p = write(tmp_path, text.replace(old, new, 1))
    with pytest.raises(ModelFileError) as info:
        sailctrl.load_model(p)
    assert message in str(info.value)
    assert str(p) in str(info.value)


def test_rigid_body_and_torque_input_2d(tmp_path):
    text = """
    kind = "structure"
    dim = 2
    [nodes]
    position = [[0.5, 0.0], [1.5, 0.0]]
    mass = [0.05, 0.05]
    [[element]]
    type = "cable"
    nodes = [[0, 1]]
    EA = 100.0
    [[rigid]]
    name = "hub"
    centre = [0.0, 0.0]
    mass = 2.0
    inertia = 0.1
    radius = 0.3
    nodes = [0]
    [[input]]
    name = "tau"
    rigid = "hub"
    [[output]]
    name = "tip_vy"
    node = 1
    quantity = "velocity"
    direction = [0.0, 1.0]
    """
    plant = sailctrl.load_model(write(tmp_path, text))
    s = plant.structure
    assert s.nnodes == 2 + 4 and s.node_labels[2:] == ["hub_c", "hub_r0", "hub_r1", "hub_r2"]
    m = s.node_mass[2:]
    X = s.X[2:]
    assert np.sum(m) == pytest.approx(2.0, rel=1e-14)
    assert np.allclose(m @ X, 0.0, atol=1e-15)                       # mass centre kept
    assert np.sum(m * np.sum(X ** 2, axis=1)) == pytest.approx(0.1, rel=1e-14)   # inertia kept
    x1 = plant.impulse_state(plant.x_eq, [0.01])
    assert plant.angular_momentum(x1) == pytest.approx(0.01, rel=1e-12)
    bad = text.replace('rigid = "hub"', 'rigid = "hbu"')
    with pytest.raises(ModelFileError, match=r"input\[0\]\.rigid: unknown rigid body 'hbu'"):
        sailctrl.load_model(write(tmp_path, bad, "b.toml"))
    bad = text.replace("radius = 0.3", "radius = 0.1")
    with pytest.raises(ModelFileError, match=r"rigid\[0\].*radius must be >"):
        sailctrl.load_model(write(tmp_path, bad, "c.toml"))


def test_rigid_body_3d_reproduces_inertia_tensor(tmp_path):
    text = """
    kind = "structure"
    dim = 3
    [nodes]
    position = [[2.0, 0.0, 0.0]]
    mass = [0.1]
    [[rigid]]
    name = "bus"
    centre = [0.0, 0.0, 0.0]
    mass = 300.0
    inertia = [[400.0, 0.0, 5.0], [0.0, 420.0, 0.0], [5.0, 0.0, 750.0]]
    nodes = [0]
    [[input]]
    name = "tz"
    rigid = "bus"
    axis = [0.0, 0.0, 1.0]
    """
    plant = sailctrl.load_model(write(tmp_path, text))
    s = plant.structure
    m, X = s.node_mass[1:], s.X[1:]
    J = sum(mi * (xi @ xi * np.eye(3) - np.outer(xi, xi)) for mi, xi in zip(m, X))
    assert np.allclose(J, [[400, 0, 5], [0, 420, 0], [5, 0, 750]], rtol=0, atol=1e-10)
    x1 = plant.impulse_state(plant.x_eq, [2.0])
    assert np.allclose(plant.angular_momentum(x1), [0.0, 0.0, 2.0], atol=1e-12)
    # the torque axis is fixed in the body: turn the body about y, the torque turns with it
    P = plant.positions(plant.x_eq)
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    x = plant.state_from(P @ R.T + [1.0, 2.0, 3.0])
    assert np.allclose(plant.angular_momentum(plant.impulse_state(x, [2.0])), [2.0, 0.0, 0.0],
                       atol=1e-12)


def test_builtin_fe_models():
    names = sailctrl.models.builtin_models()
    assert {"gossamer_case1", "gossamer_case2", "membrane10"} <= set(names)
    g1 = sailctrl.load_model("gossamer_case1")
    g2 = sailctrl.load_model("gossamer_case2")
    for g in (g1, g2):
        s = g.structure
        assert s.nnodes == 14 and g.nstates == 56
        assert g.input_labels == ["tau_z"]
        assert g.output_labels == ["node8_dx", "node8_dy", "node8_vx", "node8_vy"]
        assert s.X[8] == pytest.approx([np.sqrt(0.2 ** 2 - 0.05 ** 2) + 4.0, 0.05])
        hub = s.rigid_bodies[0]
        idx = [hub.centre_node] + hub.rim_nodes
        r = s.X[idx] - s.X[hub.centre_node]
        assert np.sum(s.node_mass[idx]) == pytest.approx(1.0)
        assert np.sum(s.node_mass[idx] * np.sum(r ** 2, 1)) == pytest.approx(0.5 * 1.0 * 0.2 ** 2)
    assert [gr.name for gr in g1.structure.groups] == ["truss", "cable", "link"]
    assert [gr.name for gr in g2.structure.groups] == ["truss", "link"]
    assert g1.structure.group("cable").nel == 8 and g2.structure.group("truss").nel == 20
    m = sailctrl.load_model("membrane10")
    s = m.structure
    assert (s.nnodes, s.dim, s.group("membrane").nel, m.nstates) == (121, 2, 200, 484)
    assert s.total_mass == pytest.approx(1.4e3 * 5e-6 * 1.0, rel=1e-12)
    assert s.springs.count == 11 and np.all(s.springs.fixed_nodes == np.arange(0, 121, 11))
    assert m.meta["node_A"] == 120 and m.meta["node_B"] == 10
    assert m.output_labels == ["xB", "yB"] and m.input_labels == ["fxA", "fyA"]
    x0 = m.meta["x0_excited"]
    assert m.positions(x0)[120] == pytest.approx([1.0005, 1.0005])
    with pytest.raises(ModelFileError, match=r"membrane\.thickness: must be > 0"):
        sailctrl.load_model("membrane10", **{"membrane.thickness": -5e-6})
    thin = sailctrl.load_model("membrane10", **{"membrane.nx": 2, "membrane.ny": 2})
    assert thin.structure.nnodes == 9
    # simulation.max_step: the energy-momentum step is min(dt, max_step), dt the sample step
    assert g1.integrator_options["max_step"] == g1.dt_hint == 1e-3
    fine = sailctrl.load_model("gossamer_case1", **{"simulation.max_step": 2.5e-4})
    assert fine.integrator_options["max_step"] == 2.5e-4 and fine.dt_hint == 1e-3
    wide = sailctrl.load_model("gossamer_case1", **{"simulation.max_step": 1.0})
    assert wide.integrator_options["max_step"] == 1e-3
    with pytest.raises(ModelFileError, match=r"simulation\.max_step: must be > 0, got 0\.0"):
        sailctrl.load_model("gossamer_case1", **{"simulation.max_step": 0.0})


def test_feplant_pickles():
    plant = sailctrl.load_model("gossamer_case1")
    clone = pickle.loads(pickle.dumps(plant))
    x = plant.impulse_state(plant.x_eq, [0.02])
    assert np.array_equal(plant.dynamics(0, x, [0.1]), clone.dynamics(0, x, [0.1]))
    assert clone.model_file == plant.model_file
    assert np.allclose(clone.free_response(x, 0.01, 1e-3), plant.free_response(x, 0.01, 1e-3))


POINT_MASS = """
kind = "structure"
dim = 2
[nodes]
position = [[0.0, 0.0]]
mass = [2.0]
[[input]]
name = "fx"
node = 0
direction = [1.0, 0.0]
[[output]]
name = "x"
node = 0
quantity = "position"
direction = [1.0, 0.0]
"""


def test_free_motion_is_not_taken_for_divergence(tmp_path):
    """A single free node pushed by a constant force, x = F t^2 / (2 m) (1 m after 2 s,
    far beyond 1000x the one-node structure's size), and a bar drifting 100x its length:
    both runs complete (the divergence test is about the mass centre)."""
    plant = sailctrl.load_model(write(tmp_path, POINT_MASS))
    r = sailctrl.simulate(plant, 2.0, dt=0.01, u=[1.0])
    assert r.success, r.message
    np.testing.assert_allclose(r.y[:, 0], r.t ** 2 / 4.0, atol=1e-12)
    bar = POINT_MASS.replace("[[0.0, 0.0]]", "[[0.0, 0.0], [0.01, 0.0]]").replace(
        "mass = [2.0]", "mass = [1.0, 1.0]\n[[element]]\ntype = \"truss\"\nnodes = [[0, 1]]\nEA = 1.0")
    plant = sailctrl.load_model(write(tmp_path, bar, "bar.toml"))
    x0 = plant.state_from(plant.positions(plant.x_eq), np.tile([1.0, 0.0], (2, 1)))
    r = sailctrl.simulate(plant, 1.0, dt=0.1, x0=x0)
    assert r.success, r.message
    np.testing.assert_allclose(plant.positions(r.x[-1]), [[1.0, 0.0], [1.01, 0.0]], atol=1e-12)


def test_feedback_input_is_called_once_per_sample_and_recorded_as_applied(tmp_path):
    """A stateful u(t, y): one call per step, ``result.u`` the inputs applied (the last
    sample repeats the held one), and the trajectory that of those inputs (a point mass
    under piecewise-constant forces, exact)."""
    plant = sailctrl.load_model(write(tmp_path, POINT_MASS))
    calls = []

    def counter(t, y):
        calls.append(t)
        return [float(len(calls))]

    r = sailctrl.simulate(plant, 0.05, dt=0.01, u=counter)
    assert len(calls) == 5
    np.testing.assert_array_equal(r.u[:, 0], [1, 2, 3, 4, 5, 5])
    x = v = 0.0
    xs = [0.0]
    for F in r.u[:-1, 0]:
        x, v = x + v * 0.01 + 0.5 * F / 2.0 * 0.01 ** 2, v + F / 2.0 * 0.01
        xs.append(x)
    np.testing.assert_allclose(r.y[:, 0], xs, atol=1e-15)
    with pytest.raises(sailctrl.errors.ShapeError, match=r"u\(t, y\) must return 1 finite"):
        sailctrl.simulate(plant, 0.05, dt=0.01, u=lambda t, y: [1.0, 2.0])


def test_structure_without_inputs_has_none(tmp_path):
    text = POINT_MASS.split("[[input]]")[0] + "[[output]]" + POINT_MASS.split("[[output]]")[1]
    plant = sailctrl.load_model(write(tmp_path, text))
    assert plant.ninputs == 0 and plant.input_labels == []
    A, B, C, D = plant.linearize_matrices()
    assert B.shape == (4, 0) and D.shape == (1, 0)
    r = sailctrl.simulate(plant, 0.1, dt=0.01)
    assert r.success and r.u.shape == (11, 0)
    with pytest.raises(sailctrl.errors.ParameterError, match="has no inputs"):
        sailctrl.empirical_gramians(plant, t_final=0.1, dt=0.01, executor="serial",
                                    progress=False)


@pytest.mark.parametrize("fixed", [False, True])
def test_prestressed_structure_rests_at_its_static_equilibrium(tmp_path, fixed):
    """A bar of rest length 0.5 between nodes 1 apart: x_eq has them 0.5 apart (free: about
    their mass centre, 0.25 / 0.75; node 0 fixed: node 1 at 0.5) and no force there."""
    text = POINT_MASS.replace("[[0.0, 0.0]]", "[[0.0, 0.0], [1.0, 0.0]]").replace(
        "mass = [2.0]", "mass = [1.0, 1.0]\n[[element]]\ntype = \"truss\"\nnodes = [[0, 1]]\n"
        "EA = 1.0\nrest_length = 0.5" + ("\n[[constraint]]\ntype = \"fixed\"\nnodes = [0]"
                                          if fixed else ""))
    plant = sailctrl.load_model(write(tmp_path, text))
    X = plant.positions(plant.x_eq)
    np.testing.assert_allclose(X[:, 0], [0.0, 0.5] if fixed else [0.25, 0.75], atol=1e-6)
    assert np.linalg.norm(X[1] - X[0]) == pytest.approx(0.5, abs=1e-10)
    assert np.max(np.abs(plant.dynamics(0, plant.x_eq, plant.u_eq))) < 1e-9


def test_overrides_index_arrays_of_tables(tmp_path):
    """``element[0].EA`` overrides the first element's stiffness (the bar's axial frequency
    sqrt(EA / (L m_red)) with it), and bad indices name the array's length."""
    text = POINT_MASS.replace("[[0.0, 0.0]]", "[[0.0, 0.0], [1.0, 0.0]]").replace(
        "mass = [2.0]", "mass = [1.0, 1.0]\n[[element]]\ntype = \"truss\"\nnodes = [[0, 1]]\n"
        "EA = 1.0")
    p = write(tmp_path, text)
    for EA in (1.0, 9.0):
        plant = sailctrl.load_model(p, **{"element[0].EA": EA})
        A = plant.linearize_matrices()[0]
        w = np.sqrt(np.max(-np.linalg.eigvals(A[4:, :4]).real))
        assert w == pytest.approx(np.sqrt(EA / 1.0 / 0.5), rel=1e-12)
    with pytest.raises(ModelFileError, match=r"'element' has 1 entries \(indices 0..0\), got \[2\]"):
        sailctrl.load_model(p, **{"element[2].EA": 2.0})
    with pytest.raises(ModelFileError, match="is an array of tables; index it"):
        sailctrl.load_model(p, **{"element.EA": 2.0})


def test_dynamics_names_a_wrong_size(tmp_path):
    plant = sailctrl.load_model(write(tmp_path, POINT_MASS))
    with pytest.raises(sailctrl.errors.ShapeError, match=r"u must have 1 entries"):
        plant.dynamics(0, np.zeros(4), [1.0, 2.0])
    with pytest.raises(sailctrl.errors.ShapeError, match=r"x must have 4 entries"):
        plant.output(0, np.zeros(3), [1.0])


SRP_PLATE = """
kind = "structure"
dim = 3
[nodes]
position = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]]
mass = [0.1, 0.1, 0.1, 0.1]
[[element]]
type = "membrane"
nodes = [[0, 1, 2], [0, 2, 3]]
E = 3.5e9
nu = 0.3
thickness = 7.5e-6
wrinkling = false
[srp]
enabled = true
sun_direction = [SUN]
"""


@pytest.mark.parametrize("theta_deg", [0.0, 30.0])
def test_solar_pressure_on_a_structure_files_flat_plate(tmp_path, theta_deg):
    """``[srp]`` in a structure file: a free flat 1 m2 plate (api.md: 'solar pressure ... in the
    same spirit').  Truth: the flat-plate model (physics.md section 8) summed over the plate,
    ``F_n = P A [(1 + r s) c^2 + B_f (1 - s) r c + (1 - r)(e_f B_f - e_b B_b)/(e_f + e_b) c]``
    along the normal and ``F_t = P A (1 - r s) c (sun - c n)``; the mass centre moves by
    ``F t^2 / (2 M)`` (linear momentum gains exactly the impulse), in the symbolic dynamics
    and in the energy-momentum run alike; without ``[srp]`` it does not move."""
    th = np.radians(theta_deg)
    sun = np.array([np.sin(th), 0.0, np.cos(th)])
    plant = sailctrl.load_model(write(tmp_path, SRP_PLATE.replace("SUN", ", ".join(map(str, sun)))))
    P, r, s, Bf, Bb, ef, eb = 4.56e-6, 0.91, 0.94, 0.79, 0.67, 0.025, 0.27
    c, n = np.cos(th), np.array([0.0, 0.0, 1.0])
    Fn = P * ((1 + r * s) * c * c + Bf * (1 - s) * r * c + (1 - r) * (ef * Bf - eb * Bb) / (ef + eb) * c)
    F = Fn * n + P * (1 - r * s) * c * (sun - c * n)
    M = 0.4
    xdot = plant.dynamics(0.0, plant.x_eq, [])
    acc = (plant.structure.mass * xdot[plant.ndof:]).reshape(-1, 3).sum(axis=0)
    np.testing.assert_allclose(acc, F, rtol=1e-12, atol=1e-20)
    T = 2.0
    res = sailctrl.simulate(plant, T, dt=1.0)
    assert res.status == 0
    cm = lambda x: (plant.positions(x) * 0.1).sum(axis=0) / M  # noqa: E731
    # (to 1e-4: the lumped load, a third of each triangle per node, is not uniform, so the
    # plate deforms and its normal turns a little: 6e-6 of the force over 20 s)
    d = F * T ** 2 / (2 * M)
    np.testing.assert_allclose(cm(res.x[-1]) - cm(res.x[0]), d, rtol=1e-4,
                               atol=1e-6 * np.linalg.norm(d))
    np.testing.assert_allclose(plant.linear_momentum(res.x[-1]), F * T, rtol=1e-4,
                               atol=1e-6 * np.linalg.norm(F * T))
    off = sailctrl.load_model(write(tmp_path, SRP_PLATE.replace("enabled = true", "enabled = false")
                                    .replace("SUN", "0.0, 0.0, 1.0"), "off.toml"))
    # (at rest to its equilibrium's tolerance: 2e-11 m/s2, a millionth of the pressure's)
    np.testing.assert_allclose(off.dynamics(0.0, off.x_eq, [])[off.ndof:], 0.0, atol=1e-9)


def test_solar_pressure_needs_membranes_in_3d(tmp_path):
    """``[srp] enabled`` without a membrane, in 2-D, or with a zero or misspelled key: named."""
    two_d = """
    kind = "structure"
    dim = 2
    [nodes]
    position = [[0.0, 0.0], [1.0, 0.0]]
    mass = [0.1, 0.1]
    [[element]]
    type = "truss"
    nodes = [[0, 1]]
    EA = 1.0e3
    [srp]
    enabled = true
    """
    with pytest.raises(ModelFileError, match=r"srp.enabled: solar pressure acts on membrane "
                                             r"triangles in 3-D, got dim = 2"):
        sailctrl.load_model(write(tmp_path, two_d))
    no_mem = API_EXAMPLE.replace('''[[element]]
type = "membrane"
nodes = [[0, 1, 2]]
E = 3.5e9
nu = 0.3
thickness = 5.0e-6
wrinkling = true
''', "") + "[srp]\nenabled = true\n"
    with pytest.raises(ModelFileError, match="srp.enabled: .*has none"):
        sailctrl.load_model(write(tmp_path, no_mem, "nomem.toml"))
    for sun, bad, says in (("0.0, 0.0, 0.0", "", "srp.sun_direction: must be nonzero"),
                           ("0.0, 0.0, 1.0", "reflectivty = 0.5", "unknown key 'srp.reflectivty' .did you mean 'reflectivity'"),
                           ("0.0, 0.0, 1.0", "pressure = -1.0", "srp.pressure")):
        text = SRP_PLATE.replace("SUN", sun) + bad + "\n"
        with pytest.raises(ModelFileError, match=says):
            sailctrl.load_model(write(tmp_path, text, "bad.toml"))
