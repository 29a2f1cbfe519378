"""The full finite-element sail linearized about its spinning equilibrium (design.model =
"linearized"): every DOF kept, the hub cluster rigid, the nine rigid motions removed."""

import numpy as np
import pytest

import sailctrl
from sailctrl.control.design import load_controller
from sailctrl.control.linear import spin_linearization
from sailctrl.errors import ParameterError
from sailctrl.sail.linearized import linearized_plant
from sailctrl.sail.modes import spinning_modes


@pytest.fixture(scope="module")
def vsail():
    cfg = load_controller("attitude_mpc")
    return sailctrl.load_model(cfg["plant"]["model"], **cfg["plant"]["overrides"])


@pytest.fixture(scope="module")
def lp(vsail):
    return linearized_plant(vsail)


def test_rigid_motions_leave_the_rest_alone(vsail, lp):
    """Truths of the construction: rotating the whole spinning state or translating it is a
    motion of the plant, so the dynamics map that subspace into itself and no output sees it
    (relative to the dynamics of the rigid motions themselves: measured 8e-7 and 8e-16, round-
    off of entries up to 2e8); the hub is rigid, so its attitude output obeys
    phi' = dw - w_eq x phi; the model has every DOF (249, the 15 hub nodes as one rigid body:
    2 x 210 - 9 rest states); the spin rate is the plant's."""
    c = lp.checks
    assert c["rigid_invariance"] < 1e-5 and c["outputs_rigid"] < 1e-12
    assert c["attitude_kinematics"] < 1e-8
    lin = spin_linearization(lp)
    assert lin is lp.lin and lp.dof == vsail.ndof == 249
    assert lin.nrest == lp.nstates - 4 == 2 * (249 - 3 * 15 + 6) - 9
    assert np.linalg.norm(lin.w_eq) == pytest.approx(vsail.omega, rel=1e-6)


def test_body_angular_momentum_obeys_euler(lp):
    """Truths of a free spinning body: at the relative equilibrium H (hub axes) is along the
    spin (to 1e-9); a hub torque changes it at its own rate, C_H B = I, and without torque
    d(H_b)/dt = -w x H_b, linearized C_H A = -[w_eq x] C_H + [H_eq x] C_w (both to 1e-6;
    measured 4e-9 and 2e-9)."""
    from sailctrl.control.linear import skew
    lin = lp.lin
    H, w = lp.body_angular_momentum(lp.x_eq), lin.w_eq
    assert np.linalg.norm(np.cross(H, w)) < 1e-9 * np.linalg.norm(H) * np.linalg.norm(w)
    C_H = np.stack([lp.body_angular_momentum(lp.x_eq + np.r_[np.zeros(4), e])
                    - H for e in np.eye(lin.nrest)], axis=1)          # linear: exact rows
    assert np.abs(C_H @ lin.B[3:] - np.eye(3)).max() < 1e-6
    assert lp.checks["momentum_balance"] < 1e-6
    rhs = -skew(w) @ C_H + skew(H) @ lin.C_w
    assert np.abs(C_H @ lin.A[3:, 3:] - rhs).max() < 1e-6 * np.abs(rhs).max()


def test_frequencies_are_the_spinning_tangent_modes(vsail, lp):
    """The linearization's lightly damped frequencies are those of the rotating-frame tangent
    (sailctrl.sail.modes.spinning_modes, undamped, penalty-linked hub) to 1e-4 relative:
    measured 0.07607, 0.13731, 0.22533, ... rad/s in both."""
    ev = np.linalg.eigvals(lp.lin.A[3:, 3:])
    osc = np.sort(ev[(ev.imag > 0.01) & (-ev.real < 0.05)].imag)[:8]
    sm = spinning_modes(vsail, 8, damping=False, method="dense").frequencies[:8]
    np.testing.assert_allclose(osc, sm, rtol=1e-4)


def test_the_tangent_s_unstable_direction_is_kept_or_removed(vsail):
    """The V-tether sail's tangent has one statically unstable direction (an odd count of
    negative stiffnesses in the rotating frame: a real pole, measured +0.0337 1/s, about
    sqrt(0.00115) from the static eigenvalue); the default keeps it, keep_unstable=False
    removes it (stable part of the additive decomposition: every other pole unchanged)."""
    keep = linearized_plant(vsail)
    ev_k = np.linalg.eigvals(keep.lin.A[3:, 3:])
    growing = ev_k[ev_k.real > 1e-6]
    assert growing.size == 1 and abs(growing[0].imag) < 1e-9
    assert 0.02 < growing[0].real < 0.05
    lp = linearized_plant(vsail, keep_unstable=False)
    assert lp.checks["removed_unstable_poles"] == pytest.approx([growing[0].real], rel=1e-6)
    assert lp.lin.nrest == keep.lin.nrest - 1
    # the pole sits by the spin's zero mode with large residues: its removal breaks the
    # momentum balance C_H B = I (measured |C_H B - I| = 5.05; why the MPC needs it kept)
    assert lp.checks["momentum_balance"] > 1.0 and keep.checks["momentum_balance"] < 1e-6
    ev = np.linalg.eigvals(lp.lin.A[3:, 3:])
    assert ev.real.max() < 1e-6
    rest = np.sort_complex(ev_k[ev_k.real <= 1e-6])
    slow = np.abs(rest) < 5.0                    # the modes a controller sees, unchanged
    np.testing.assert_allclose(np.sort_complex(ev[np.abs(ev) < 5.0]), rest[slow], atol=1e-8)


def test_small_pulse_response_follows_the_finite_element_plant(vsail):
    """Truth: the nonlinear FE plant.  A 0.002 N m x 10 s torque pulse about x, 200 s: the
    stable part of the linearization (keep_unstable=False; the whole tangent grows away with
    its unstable pole, which the plant does not follow in open loop) gives transverse hub
    rates (exact zero-order-hold discretization) within 40 % NRMSE of the plant's, run at
    0.25 s steps (measured 34 / 36 %; 33 / 35 % against 0.0625 s steps, which the 0.25 s run
    follows to 2.4 %; at the default 0.5 s step the plant is 15-18 % off those and the
    linearization 22 / 25 % from it): the plant's tension-field membrane and slack-or-taut
    tethers are not smooth there, which a linearization cannot follow further (the 36-shape
    reduced model's own linearization grows away from it in the same run)."""
    lp = linearized_plant(vsail, keep_unstable=False)
    cfg = load_controller("attitude_mpc")["plant"]
    fine = sailctrl.load_model(cfg["model"], **cfg["overrides"], **{"simulation.max_step": 0.25})
    dt, T = 0.5, 200.0
    n = int(T / dt)
    U = np.zeros((n, 3))
    U[int(10 / dt):int(20 / dt), 0] = 0.002
    res = sailctrl.simulate(fine, T, dt=dt, u=U)
    labels = list(fine.output_labels)
    wi = [labels.index(k) for k in ("wx", "wy")]
    y_fe = np.asarray(res.y)[:, wi]
    lin = lp.lin
    Ad, Bd = lin.discretize(dt)
    rows = lin.output_rows(["wx", "wy"])
    z = np.zeros(lin.nstates)
    y_lin = [lin.y_eq[rows] + lin.C[rows] @ z]
    for k in range(n):
        z = Ad @ z + Bd @ U[k]
        y_lin.append(lin.y_eq[rows] + lin.C[rows] @ z)
    y_lin = np.asarray(y_lin)[:len(y_fe)]
    err = y_lin - y_fe
    scale = y_fe - y_fe.mean(axis=0)
    nrmse = np.sqrt(np.mean(err ** 2, axis=0)) / np.sqrt(np.mean(scale ** 2, axis=0))
    assert nrmse.max() < 0.40, nrmse


def test_refuses_a_plant_it_cannot_linearize(vsail):
    """Wrong plants are refused by name: not a finite-element sail, solar pressure on, no spin,
    and a rigid spin that is not a relative equilibrium (1.3 x the spin rate: the rigid motions
    are no longer a motion of the linearization)."""
    import types
    with pytest.raises(ParameterError, match="finite-element sail"):
        linearized_plant(sailctrl.load_model("rigid_sail"))
    with pytest.raises(ParameterError, match="solar pressure"):
        linearized_plant(sailctrl.load_model("ikaros", **{"mesh.n": 2, "srp.enabled": True}))
    names = ("structure", "h", "output_labels", "input_labels", "hub_rotation", "name")

    def proxy(rate):
        p = types.SimpleNamespace(**{k: getattr(vsail, k) for k in names})
        N = vsail.structure.ndof
        X = vsail.x_eq[:N].reshape(-1, 3)
        p.omega, p.srp = rate, None
        p.x_eq = np.r_[vsail.x_eq[:N], np.cross([0.0, 0.0, rate], X).ravel()]
        return p
    with pytest.raises(ParameterError, match="plant.omega"):
        linearized_plant(proxy(0.0))
    with pytest.raises(ParameterError, match="relative equilibrium"):
        linearized_plant(proxy(1.3 * vsail.omega))
    assert linearized_plant(proxy(vsail.omega)).checks["rigid_invariance"] < 1e-5
