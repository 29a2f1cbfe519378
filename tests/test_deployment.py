"""Second-stage deployment (sailctrl/sail/deployment.py): conservation of angular momentum."""

import numpy as np
import pytest

import sailctrl
from sailctrl.errors import ParameterError
from sailctrl.sail.deployment import deployment, deployment_release, fold_positions


@pytest.fixture(scope="module")
def sail2():
    return sailctrl.load_model("ikaros", **{"mesh.n": 2})


@pytest.fixture(scope="module")
def quasi_static(sail2):
    return deployment(sail2, initial_rpm=10.0, fold=0.35, stages=6, deploy_time=5.0)


def test_spin_rate_falls_as_the_sail_opens_at_conserved_angular_momentum(quasi_static):
    r = quasi_static
    assert r.method == "quasi-static" and r.status == "success"
    assert r.fold[0] == pytest.approx(0.35) and r.fold[-1] == pytest.approx(1.0)
    assert r.spin_rpm[0] == pytest.approx(10.0, rel=1e-12)
    # the sail opens: spin-axis inertia grows, spin rate falls, monotonically
    assert np.all(np.diff(r.inertia) > 0) and np.all(np.diff(r.hub_rate) < 0)
    assert r.inertia[-1] > 3 * r.inertia[0]
    # angular momentum of every stage's state (nodal masses x velocities) is the initial one
    H = np.linalg.norm(r.angular_momentum, axis=1)
    assert np.max(np.abs(H / H[0] - 1)) <= 1e-12
    # final/initial hub spin rate = initial/final spin-axis inertia; the hub rate (from the
    # hub's axis nodes) differs from H/I_zz only through the hub's small equilibrium tilt
    # (product of inertia: cos(0.018 rad) - 1 = -1.6e-4 on both ends) and |I e_z| vs I_zz
    assert r.rate_ratio == pytest.approx(r.inertia_ratio, rel=1e-4)
    # the energy H Omega / 2 (+ strain energy, < 1 % of it) falls in the ratio of the rates:
    # what a damped deployment must dissipate
    assert r.energy[-1] / r.energy[0] == pytest.approx(r.spin_rate[-1] / r.spin_rate[0], rel=1e-2)


def test_deployed_state_is_a_relative_equilibrium_of_the_energy_momentum_dynamics(sail2,
                                                                                  quasi_static):
    # the last stage is the deployed sail: its state, integrated by the plant's own
    # energy-momentum integrator, keeps spinning at the deployed rate
    r = quasi_static
    sim = sailctrl.simulate(sail2, 20.0, x0=r.x_final, dt=1.0)
    assert sim.status == 0
    wz = sim.y[:, sail2.output_labels.index("wz")]
    assert wz[0] == pytest.approx(r.hub_rate[-1], rel=1e-9)
    assert np.max(np.abs(wz / r.hub_rate[-1] - 1)) <= 1e-5
    H = np.array([sail2.structure.angular_momentum(x) for x in sim.x])
    assert np.max(np.abs(H - H[0])) <= 1e-10 * np.linalg.norm(H[0])
    assert np.linalg.norm(H[0]) == pytest.approx(np.linalg.norm(r.angular_momentum[0]), rel=1e-12)


def test_dynamic_release_conserves_angular_momentum_while_the_sail_flies_open(sail2):
    d = deployment_release(sail2, initial_rpm=10.0, fold=0.35, t_final=0.6, dt=0.1)
    assert d.method == "dynamic" and d.status == "success"
    assert d.hub_rpm[0] == pytest.approx(10.0, rel=1e-9)
    H = np.array(d.angular_momentum)
    assert np.max(np.linalg.norm(H - H[0], axis=1)) <= 1e-11 * np.linalg.norm(H[0])
    # released from the fold, the sail moves outward: the spin-axis inertia grows
    assert np.all(np.diff(d.inertia) > 0)
    # undamped membrane, slack tethers: energy is conserved to the Newton tolerance
    assert np.max(np.abs(d.energy - d.energy[0])) <= 1e-6 * d.energy[0]


def test_fold_map_and_bad_arguments(sail2):
    X = np.array([[2.0, 0.0, 0.0], [0.0, 3.0, 1.0], [0.5, 0.0, 0.0]])
    Y = fold_positions(X, np.array([0, 1]), 1.0, 0.5)
    assert np.allclose(Y, [[1.5, 0.0, 0.0], [0.0, 2.0, 1.0], [0.5, 0.0, 0.0]])
    assert np.allclose(fold_positions(X, np.array([0, 1]), 1.0, 1.0), X)
    with pytest.raises(ParameterError, match="fold"):
        deployment(sail2, fold=1.5)
    with pytest.raises(ParameterError, match="fold"):
        deployment(sail2, fold=1.0)
    with pytest.raises(ParameterError, match="initial_rpm"):
        deployment(sail2, initial_rpm=-1.0)
    with pytest.raises(ParameterError, match="stages"):
        deployment(sail2, stages=0)
    with pytest.raises(ParameterError, match="plant_or_config"):
        deployment("ikaros")
    with pytest.raises(ParameterError, match="center_damping"):
        deployment_release(sail2, center_damping=-1.0)
