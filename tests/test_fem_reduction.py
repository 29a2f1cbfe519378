"""Reduction of finite-element plants: reduced energy-momentum step, POD, balanced truncation.

Numbers quoted in the asserts were measured on the shipped models (see
docs/results/*.json for the benchmark runs the examples write).
"""

import pickle

import numpy as np
import pytest

import sailctrl
from sailctrl.pipeline import nrmse
from sailctrl.reduction import (ReducedEMM, balanced_configuration_basis, configuration_pod,
                                reduced_energy_momentum)


@pytest.fixture(scope="module")
def undamped_case1():
    plant = sailctrl.load_model("gossamer_case1", **{"lattice.rod_damping": 0.0,
                                                     "lattice.cable_damping": 0.0})
    x1 = plant.impulse_state(plant.x_eq, [0.05])
    full = sailctrl.simulate(plant, 0.2, dt=1e-3, x0=x1)
    assert full.success
    return plant, x1, full


def test_full_basis_reproduces_full_emm(undamped_case1):
    plant, x1, full = undamped_case1
    remm = reduced_energy_momentum(plant, np.eye(plant.ndof))
    assert isinstance(remm, ReducedEMM) and remm.nstates == plant.nstates
    z0 = remm.reduce_state(x1)
    assert np.allclose(remm.reconstruct(z0), x1, atol=1e-15)
    res = sailctrl.simulate(remm, 0.2, dt=1e-3, x0=z0)
    assert res.success and res.info["method"] == "reduced energy-momentum"
    X = remm.reconstruct(res.x)
    span = np.max(np.abs(full.x - plant.x_eq))
    # Newton tolerance 1e-13 x structure size per step, 200 steps (measured 1.8e-11 m)
    assert np.max(np.abs(X - full.x)) <= 1e-9 * span
    assert np.allclose(res.y, full.y, rtol=0, atol=1e-9 * np.max(np.abs(full.y)))


def test_truncated_basis_conserves_energy_undamped(undamped_case1):
    plant, x1, full = undamped_case1
    Phi, sv = configuration_pod(plant, full.x, order=8)
    remm = reduced_energy_momentum(plant, Phi)
    res = sailctrl.simulate(remm, 0.2, dt=1e-3, x0=remm.reduce_state(x1))
    assert res.success and res.info["regime_switches"] > 0      # cables switch in the ROM too
    E = remm.energy(res.x)
    # energy of the full model at the reconstructed states; measured drift 3.4e-12 E0
    assert np.max(np.abs(E - E[0])) <= 1e-9 * E[0]
    # no conservation of angular momentum is claimed for a truncated basis: just finite
    assert np.all(np.isfinite(plant.angular_momentum(remm.reconstruct(res.x))))


def test_damped_reduced_emm_dissipates_and_pickles():
    plant = sailctrl.load_model("gossamer_case2")
    x1 = plant.impulse_state(plant.x_eq, [0.05])
    X = plant.free_response(x1, 0.05, 1e-3)[0]
    Phi, _ = configuration_pod(plant, X, order=6)
    remm = reduced_energy_momentum(plant, Phi)
    res = remm.integrate(remm.reduce_state(x1), 0.05, 1e-3)
    E = remm.energy(res.x)
    assert res.success and np.all(np.diff(E) <= 1e-12 * E[0])
    clone = pickle.loads(pickle.dumps(remm))
    again = clone.integrate(clone.reduce_state(x1), 0.05, 1e-3)
    assert np.allclose(again.x, res.x, rtol=0, atol=1e-14)
    # the same continuous model integrated by Runge-Kutta (the seed's choice)
    rk = sailctrl.simulate(remm.rk_model, 0.05, dt=1e-3, x0=remm.reduce_state(x1))
    assert rk.success and rk.info["method"].startswith("dop853")


def test_pod_of_fe_run_captures_stated_energy(undamped_case1):
    plant, x1, full = undamped_case1
    for frac in (0.9, 0.999, 0.99999):
        Phi, sv = configuration_pod(plant, full.x, energy=frac)
        k = Phi.shape[1]
        captured = np.sum(sv[:k] ** 2) / np.sum(sv ** 2)
        assert captured >= frac * (1 - 1e-12)
        assert k == 1 or np.sum(sv[:k - 1] ** 2) / np.sum(sv ** 2) < frac   # the smallest such k
        D = (full.x[:, :plant.ndof] - plant.x_eq[:plant.ndof]).T
        resid = D - Phi @ (Phi.T @ D)
        assert np.sum(resid ** 2) == pytest.approx(np.sum(sv[k:] ** 2), rel=1e-6,
                                                   abs=1e-12 * np.sum(sv ** 2))


def test_balanced_truncation_of_gossamer_case2_tracks_node8_velocity():
    """Empirical balanced truncation (EMM runs) of case 2, order 4, Runge-Kutta ROM.

    Cheap variant of examples/gossamer_reduction.py: horizon 0.2 s, the
    observability perturbations restricted to the 8 leading POD modes of the
    controllability runs (16 + 2 energy-momentum runs).  Measured NRMSE of
    the node-8 velocity: vx 0.208, vy 0.270 (displacements 0.294, 0.269).
    That is rough tracking, not a close fit: the seed's "case 2 still
    approximates with 9/10 removed" is only loosely reproduced by our
    lattice (see docs/results/gossamer_reduction.json); the bound 0.35 is
    the measured value plus a margin for platform round-off in the
    gramian's eigenvectors, not a claim of accuracy.  Order 6 of these
    gramians diverges (the Petrov-Galerkin ROM is unstable).
    """
    plant = sailctrl.load_model("gossamer_case2")
    c, T = 0.05, 0.2
    x1 = plant.impulse_state(plant.x_eq, [c])
    opts = dict(t_final=T, dt=1e-3, magnitudes=[c], progress=False, executor="serial")
    # controllability runs first; their POD restricts the observability perturbations
    gc = sailctrl.empirical_gramians(plant, which="wc", snapshot_stride=2, **opts)
    Phi, _ = sailctrl.pod(gc.snapshots, order=8, center=False)
    go = sailctrl.empirical_gramians(plant, which="wo", subspace=Phi, **opts)
    rom = sailctrl.balanced_truncation(plant, order=4, gramians=(gc.wc, go.wo))
    full = sailctrl.simulate(plant, T, dt=1e-3, x0=x1)
    red = sailctrl.simulate(rom, T, dt=1e-3, x0=rom.reduce_state(x1))
    assert red.success and red.y.shape == full.y.shape
    err = nrmse(red.y, full.y)
    iv = [plant.output_labels.index("node8_vx"), plant.output_labels.index("node8_vy")]
    assert np.all(err[iv] <= 0.35), err
    assert np.all(np.isfinite(err)) and np.all(err <= 0.4), err
    # the balanced bases as a configuration basis of the reduced energy-momentum step
    Phc = balanced_configuration_basis(rom, 2)
    assert Phc.shape == (plant.ndof, 2) and np.allclose(Phc.T @ Phc, np.eye(2), atol=1e-12)
    remm = reduced_energy_momentum(plant, Phc)
    res = remm.integrate(remm.reduce_state(x1), T, 1e-3)
    E = remm.energy(res.x)
    assert res.success and np.all(np.diff(E) <= 1e-12 * E[0])


@pytest.mark.slow
def test_membrane10_pod_half_and_quarter_modes_track_node_B():
    """The seed's Fig. 13 (examples/membrane10_pod.py): NRMSE of xB with 121 of 242 POD modes
    and with 60, reduced EMM; energy drift below 1e-10 E0.

    The wrinkling film's reduced trajectory is sensitive at round-off: measured (session 12)
    121 modes 2.2 % (the session-11 code), 3.0 % (NumPy kernels), 3.7 % (compiled kernel),
    4.0-4.1 % with x0 perturbed by 1e-13; 60 modes 4.2-5.4 % (sessions before: 1.48 % and
    3.33 %, one realization each).  The bounds are the spread plus a margin, not one run."""
    plant = sailctrl.load_model("membrane10")
    x0 = plant.meta["x0_excited"]
    full = sailctrl.simulate(plant, 0.1, dt=1e-4, x0=x0)
    assert full.success
    Phi, _ = configuration_pod(plant, full.x)
    for k, bound in ((121, 0.055), (60, 0.075)):
        remm = reduced_energy_momentum(plant, Phi[:, :k])
        res = sailctrl.simulate(remm, 0.1, dt=1e-4, x0=remm.reduce_state(x0))
        assert res.success
        assert float(np.atleast_1d(nrmse(res.output("xB"), full.output("xB")))[0]) <= bound
        E = remm.energy(res.x)
        assert np.max(np.abs(E - E[0])) <= 1e-9 * E[0]
