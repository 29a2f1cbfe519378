"""Rigid spinning spacecraft (sailctrl/plants/rigid.py) against analytic truths."""

import pickle

import numpy as np
import pytest

import sailctrl
from sailctrl.errors import ModelFileError
from sailctrl.plants.rigid import RigidSpacecraft


@pytest.fixture(scope="module")
def craft():
    return sailctrl.load_model("rigid_sail")


def test_model_file_and_labels(craft):
    """rigid_sail carries the sail plant's labels where they mean something (api.md)."""
    assert list(craft.input_labels) == ["tx", "ty", "tz"]
    assert list(craft.output_labels) == ["q0", "q1", "q2", "q3", "wx", "wy", "wz", "nutation"]
    I = np.linalg.eigvalsh(craft.inertia)
    assert 700 < I[2] < 800 and 380 < I[0] < I[1] < 420          # IKAROS-class, slight asymmetry
    assert np.degrees(np.arccos(craft.spin_axis[2])) < 1.0        # products tilt the axis a little
    assert craft.spin_rate == pytest.approx(1.5 * 2 * np.pi / 60)
    # x_eq is a relative equilibrium: the rates do not change
    assert np.abs(craft.dynamics(0, craft.x_eq, craft.u_eq)[4:]).max() < 1e-15


def test_initial_nutation_exact(craft):
    """initial_state(nutation_deg) puts the angle between the spin axis and J w at that value."""
    for deg in (0.0, 1.0, 5.0, 20.0):
        x = craft.initial_state(nutation_deg=deg)
        assert np.degrees(craft.output(0, x, np.zeros(3))[7]) == pytest.approx(deg, abs=1e-9)
        assert x[4:] @ craft.spin_axis == pytest.approx(craft.spin_rate)


def test_torque_free_conservation(craft):
    """Torque-free: inertial angular momentum and kinetic energy are constant, |q| = 1."""
    x0 = craft.initial_state(nutation_deg=5.0)
    res = sailctrl.simulate(craft, 600.0, dt=0.5, x0=x0)
    H = craft.angular_momentum(res.x)
    T = craft.energy(res.x)
    assert np.abs(H - H[0]).max() < 1e-9 * np.linalg.norm(H[0])
    assert np.abs(T - T[0]).max() < 1e-10 * T[0]
    assert np.abs(np.linalg.norm(res.x[:, :4], axis=1) - 1).max() < 1e-12
    # the nutation stays near 5 deg (asymmetry makes it oscillate a little, no decay)
    nut = np.degrees(res.output("nutation"))
    assert 4.9 < nut.min() and nut.max() < 5.5


def test_nutation_frequency_axisymmetric():
    """Axisymmetric body: transverse body rate turns at lambda = (I_s/I_t - 1) Omega (physics.md 9)."""
    Om = 1.5 * 2 * np.pi / 60
    sc = RigidSpacecraft(np.diag([400.0, 400.0, 750.0]), Om)
    res = sailctrl.simulate(sc, 300.0, dt=0.25, x0=sc.initial_state(nutation_deg=5.0))
    phase = np.unwrap(np.angle(res.output("wx") + 1j * res.output("wy")))
    slope = np.polyfit(res.t, phase, 1)[0]
    lam = (750.0 / 400.0 - 1.0) * Om
    assert slope == pytest.approx(lam, rel=1e-8)
    assert sc.nutation_frequency() == pytest.approx(lam)
    # the nutation angle of an axisymmetric body is constant
    assert np.ptp(res.output("nutation")) < 1e-10


def test_quaternion_norm_with_torque(craft):
    """|q| stays 1 under a large torque (the norm term removes round-off drift only)."""
    res = sailctrl.simulate(craft, 200.0, dt=0.5, u=lambda t, y: [0.5 * np.sin(0.1 * t), 0.3, -0.2])
    assert np.abs(np.linalg.norm(res.x[:, :4], axis=1) - 1).max() < 1e-10


def test_bad_file_names_the_key(tmp_path):
    """Model-file errors name the key."""
    with pytest.raises(ModelFileError, match="inertia.Ixx"):
        sailctrl.load_model("rigid_sail", **{"inertia.Ixx": -1.0})
    with pytest.raises(ModelFileError, match="spin.rate_rmp"):
        sailctrl.load_model("rigid_sail", **{"spin.rate_rmp": 1.0})
    with pytest.raises(ModelFileError, match="triangle"):
        sailctrl.load_model("rigid_sail", **{"inertia.Izz": 2000.0})


def test_pickle_roundtrip(craft):
    c2 = pickle.loads(pickle.dumps(craft))
    x = craft.initial_state(nutation_deg=3.0)
    assert np.allclose(c2.dynamics(0, x, [0.1, 0, 0]), craft.dynamics(0, x, [0.1, 0, 0]))
    assert np.allclose(c2.spin_axis, craft.spin_axis)
