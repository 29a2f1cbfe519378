"""Inputs and outputs are not shared: accessors return copies, ragged inertias and NumPy
overrides are handled with the project's errors."""

import pickle
import textwrap

import numpy as np
import pytest

import sailctrl
from sailctrl.fem import FEPlant
from sailctrl.errors import ModelFileError, SailctrlError

CHAIN = """
kind = "structure"
dim = 2
[nodes]
position = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
mass = [0.1, 0.1, 0.1]
[[element]]
type = "truss"
nodes = [[0, 1], [1, 2]]
EA = 1.0e3
[[constraint]]
type = "fixed"
nodes = [0]
[[input]]
name = "fx2"
node = 2
direction = [1.0, 0.0]
"""

BODY = """
kind = "structure"
dim = 3
[nodes]
position = [[2.0, 0.0, 0.0]]
mass = [0.1]
[[rigid]]
name = "bus"
centre = [0.0, 0.0, 0.0]
mass = 300.0
inertia = INERTIA
nodes = [0]
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    return sailctrl.load_model(write(tmp_path_factory.mktemp("chain"), CHAIN))


# -- 1. plant accessors return copies -----------------------------------------------------------
def test_editing_positions_leaves_x_eq_unchanged(chain):
    x0 = chain.x_eq.copy()
    X = chain.positions(chain.x_eq)
    X[1, 0] += 0.1
    np.testing.assert_array_equal(chain.x_eq, x0)
    np.testing.assert_array_equal(chain.positions(chain.x_eq), [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert X[1, 0] == pytest.approx(1.1)


def test_editing_velocities_leaves_the_state_unchanged(chain):
    x = chain.state_from(chain.positions(chain.x_eq), [[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])
    x0 = x.copy()
    V = chain.velocities(x)
    V[2, 1] = 7.0
    np.testing.assert_array_equal(x, x0)
    np.testing.assert_array_equal(chain.velocities(x), [[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])


def test_rows_of_states_give_copies(chain):
    X = np.tile(chain.x_eq, (2, 1))
    P = chain.positions(X)
    assert P.shape == (2, 3, 2)
    P[:] = 0.0
    np.testing.assert_array_equal(X, np.tile(chain.x_eq, (2, 1)))


def test_x_eq_and_u_eq_are_copies(chain):
    x0, u0 = chain.x_eq.copy(), chain.u_eq.copy()
    chain.x_eq[2] += 1.0
    chain.u_eq[0] = 5.0
    np.testing.assert_array_equal(chain.x_eq, x0)
    np.testing.assert_array_equal(chain.u_eq, u0)


def test_x_eq_given_to_the_plant_is_copied(chain):
    given = chain.x_eq + 0.0
    plant = FEPlant(chain.structure, x_eq=given)
    given[2] = 99.0
    np.testing.assert_array_equal(plant.x_eq, chain.x_eq)


def test_x_eq_can_still_be_assigned_and_is_checked(chain):
    plant = pickle.loads(pickle.dumps(chain))
    np.testing.assert_array_equal(plant.x_eq, chain.x_eq)
    new = chain.x_eq + 0.0
    new[2] = 1.5
    plant.x_eq = new
    assert plant.positions(plant.x_eq)[1, 0] == 1.5
    assert pickle.loads(pickle.dumps(plant)).x_eq[2] == 1.5
    with pytest.raises(ValueError, match="x_eq must have shape"):
        plant.x_eq = [1.0, 2.0]


# -- 2. rigid-body inertia ------------------------------------------------------------------------
@pytest.mark.parametrize("inertia", [
    "[[12.0, 0, 0], 10.0, 20.0]",                   # ragged: was numpy's 'inhomogeneous shape'
    "[12.0, [10.0], 20.0]",
    "[[12.0, 0.0], [0.0, 10.0], [0.0, 0.0]]",       # rows of 2
    "[12.0, 10.0]",
    "[12.0, 10.0, 20.0, 1.0]",
    "[12.0, true, 20.0]",
    "['a', 'b', 'c']",
    "[12.0, nan, 20.0]",
    "[[12.0, 0, 0], [0, inf, 0], [0, 0, 20.0]]",
    "12.0",
])
def test_bad_inertia_names_the_file_the_key_and_the_value(tmp_path, inertia):
    p = write(tmp_path, BODY.replace("INERTIA", inertia))
    with pytest.raises(ModelFileError) as info:
        sailctrl.load_model(p)
    assert isinstance(info.value, SailctrlError) and isinstance(info.value, ValueError)
    msg = str(info.value)
    assert str(p) in msg and "rigid[0].inertia" in msg
    if inertia == "[[12.0, 0, 0], 10.0, 20.0]":
        assert "[[12.0, 0, 0], 10.0, 20.0]" in msg


def test_unsymmetric_inertia_is_the_projects_error(tmp_path):
    p = write(tmp_path, BODY.replace("INERTIA", "[[12.0, 1.0, 0], [0, 10.0, 0], [0, 0, 20.0]]"))
    with pytest.raises(ModelFileError, match=r"rigid\[0\].*inertia must be .*symmetric"):
        sailctrl.load_model(p)


@pytest.mark.parametrize("inertia", ["[12.0, 10.0, 20.0]", "[12, 10, 20]",
                                     "[[12.0, 0, 0], [0, 10.0, 0], [0, 0, 20.0]]"])
def test_good_inertias_still_load(tmp_path, inertia):
    plant = sailctrl.load_model(write(tmp_path, BODY.replace("INERTIA", inertia)))
    s = plant.structure
    m, X = s.node_mass[1:], s.X[1:]
    J = sum(mi * (xi @ xi * np.eye(3) - np.outer(xi, xi)) for mi, xi in zip(m, X))
    np.testing.assert_allclose(J, np.diag([12.0, 10.0, 20.0]), rtol=0, atol=1e-10)


def test_bad_2d_polar_moment(tmp_path):
    text = CHAIN + '[[rigid]]\nname = "hub"\ncentre = [-1.0, 0.0]\nmass = 2.0\ninertia = INERTIA\n'
    for bad in ("[0.1]", "-0.1", "inf"):
        p = write(tmp_path, text.replace("INERTIA", bad))
        with pytest.raises(ModelFileError, match=r"rigid\[0\]\.inertia: must be .*got "
                           + bad.replace("[", r"\[").replace("]", r"\]")):
            sailctrl.load_model(p)


# -- 3. NumPy values as dotted overrides -------------------------------------------------------
def _same_rods(a, b):
    assert a.meta == b.meta
    x, u = np.linspace(0.1, 1.0, a.nstates), np.ones(a.ninputs)
    np.testing.assert_array_equal(a.dynamics(0.0, x, u), b.dynamics(0.0, x, u))


@pytest.mark.parametrize("key, numpy_value, python_value", [
    ("reduction.magnitudes", np.array([0.4, 0.8]), [0.4, 0.8]),
    ("reduction.magnitudes", [np.float32(0.5)], [0.5]),
    ("rods.mass", np.float32(2.0), 2.0),
    ("rods.mass", np.int64(2), 2),
    ("rods.mass", np.array(2.0), 2.0),
    ("rods.spring", np.int32(4), 4.0),
    ("rods.count", np.int64(4), 4),
])
def test_numpy_override_is_the_python_value(rods5, key, numpy_value, python_value):
    a = sailctrl.load_model("rods5", **{key: numpy_value})
    b = sailctrl.load_model("rods5", **{key: python_value})
    _same_rods(a, b)
    assert type(a.meta["config"][key.split(".")[0]][key.split(".")[1]]) is type(
        b.meta["config"][key.split(".")[0]][key.split(".")[1]])


def test_numpy_bool_is_a_bool(tmp_path):
    base = write(tmp_path, CHAIN.replace("[[input]]", "[[rigid]]\nname = \"hub\"\n"
                                         "centre = [-1.0, 0.0]\nmass = 2.0\ninertia = 0.1\n"
                                         "fixed = false\n[[input]]"))
    a = sailctrl.load_model(base, **{"rigid[0].fixed": np.bool_(True)})
    b = sailctrl.load_model(base, **{"rigid[0].fixed": True})
    assert a.meta["config"]["rigid"][0]["fixed"] is True
    np.testing.assert_array_equal(a.structure.internal_force(a.structure.q_ref + 0.01),
                                  b.structure.internal_force(b.structure.q_ref + 0.01))


@pytest.mark.parametrize("key, value, message", [
    ("rods.mass", np.bool_(True), "rods.mass: expected float, got True"),
    ("rods.mass", True, "rods.mass: expected float, got True"),
    ("rods.mass", np.str_("2"), "rods.mass: expected float, got str '2'"),
    ("rods.mass", np.array([2.0]), "rods.mass: expected float, got list [2.0]"),
    ("rods.mass", np.complex64(2.0), "rods.mass: expected float, got complex (2+0j)"),
    ("rods.count", np.float32(4.0), "rods.count: expected int, got float 4.0"),
    ("rods.count", 4.0, "rods.count: expected int, got float 4.0"),
    ("rods.mass", np.float32(-1.0), "rods.mass: must be > 0, got -1.0"),
    ("reduction.magnitudes", np.float64(0.4), "reduction.magnitudes: expected list, got float 0.4"),
])
def test_wrong_numpy_values_are_still_rejected(key, value, message):
    with pytest.raises(ModelFileError) as info:
        sailctrl.load_model("rods5", **{key: value})
    assert isinstance(info.value, ValueError)
    assert message in str(info.value)
