"""Center-tether geometry and the hub-sail twist ("in-plane") mode it damps.

Radial center tethers meet a twist of the hub against the sail at right angles: they stretch
only to second order, so their damping hardly acts on that mode.  With
``tethers.center_anchor_angle`` the anchors are turned about the spin axis (a V per petal)
and a twist stretches every tether to first order, ``dl/dtheta = g``.  Hand solution for the
small-amplitude twist mode (tethers taut, sail rigid in its plane, relative coordinate
theta = hub - sail rotation): ``I_eff theta'' + c_t theta' + k_t theta = 0`` with
``I_eff = I_hub I_sail / (I_hub + I_sail)``,
``k_t = sum EA/L0 g^2 + sum T ((|dA|^2 - g^2)/l + d.(A - h)_xy)`` (axial plus geometric
stiffness: ``d^2 l/dtheta^2``, the last term from the anchor's circular path; ``d`` the unit
vector from anchor to sail node, ``h`` the hub centre), ``c_t = sum c g^2``; so ``omega = sqrt(k_t / I_eff)`` and
the amplitude decays at ``sigma = c_t / (2 I_eff)``.

A tilt of the hub against the sail moves in-plane anchors out of the tethers' plane: second
order again.  ``tethers.center_anchor_z`` puts a petal's anchors alternately above and below
the sail plane (two rows on the hub's side), which couples hub and sail in tilt to first order.
"""

import numpy as np
import pytest
from scipy.optimize import curve_fit

import sailctrl
from conftest import center_tethers

EZ = np.array([0.0, 0.0, 1.0])


def test_anchor_angle_turns_anchors_in_mirror_pairs():
    """Truth: anchors stay on the hub rim at z = 0, turned by +-angle from their petal node's
    azimuth, the pair of each petal mirror-symmetric; angle 0 is the radial layout."""
    for ang in (0.0, 20.0):
        p = sailctrl.load_model("ikaros", **{"mesh.n": 2, "tethers.center_anchor_angle": ang,
                                             "tethers.center_anchor_z": 0.3 if ang else 0.0})
        X = p.structure.X
        cab, idx = center_tethers(p.structure)
        turns = []
        for i in idx:
            node, anchor = cab.conn[i]
            A, P = X[anchor], X[node]
            assert np.hypot(A[0], A[1]) == pytest.approx(p.config["hub"]["radius"], rel=1e-12)
            assert abs(A[2]) == pytest.approx(0.3 if ang else 0.0, abs=1e-12)
            d = np.degrees(np.arctan2(P[0] * A[1] - P[1] * A[0], P[:2] @ A[:2]))
            turns.append(d)
        assert np.allclose(np.abs(turns), ang, atol=1e-9)
        assert np.allclose(np.array(turns[0::2]) + np.array(turns[1::2]), 0.0, atol=1e-9)
        za = X[cab.conn[idx, 1], 2]
        assert np.allclose(za[0::2] + za[1::2], 0.0, atol=1e-12)
    # the V pulls the hub without a net twist at equilibrium: the tethers' torque about the
    # spin axis cancels pair by pair, and the hub tilt is that of the radial layout
    p0 = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    p1 = sailctrl.load_model("ikaros", **{"mesh.n": 2, "tethers.center_anchor_angle": 20.0})
    X1 = p1.x_eq[:p1.ndof].reshape(-1, 3)
    hc = X1[p1.structure.node_labels.index("hub_c")]
    cab, idx = center_tethers(p1.structure)
    EA = np.broadcast_to(cab.EA, (cab.nel,))
    tz, scale = 0.0, 0.0
    for i in idx:
        P, A = X1[cab.conn[i, 0]], X1[cab.conn[i, 1]]
        lng = np.linalg.norm(P - A)
        f = EA[i] * (lng - cab.L0[i]) / cab.L0[i] * (P - A) / lng     # pull on the anchor
        tz += np.cross(A - hc, f)[2]
        scale += np.linalg.norm(A - hc) * np.linalg.norm(f)
    assert scale > 0 and abs(tz) < 1e-6 * scale
    assert p1.meta["equilibrium"]["hub_tilt_rad"] == pytest.approx(
        p0.meta["equilibrium"]["hub_tilt_rad"], rel=0.05)


def twist_hand_solution(p, c):
    """omega, sigma of the hub-sail twist mode from the equilibrium geometry (module doc)."""
    s = p.structure
    X = p.x_eq[:p.ndof].reshape(-1, 3)
    hc = X[s.node_labels.index("hub_c")]
    cab, idx = center_tethers(p.structure)
    EA = np.broadcast_to(cab.EA, (cab.nel,))
    k = ct = 0.0
    for i in idx:
        P, A = X[cab.conn[i, 0]], X[cab.conn[i, 1]]
        d = P - A
        lng = np.linalg.norm(d)
        dA = np.cross(EZ, A - hc)
        g = -(d / lng) @ dA
        T = EA[i] * (lng - cab.L0[i]) / cab.L0[i]
        assert T > 0                                        # taut at equilibrium
        r = A - hc
        k += EA[i] / cab.L0[i] * g * g + T * ((dA @ dA - g * g) / lng + (d / lng)[:2] @ r[:2])
        ct += c * g * g
    Ih = np.asarray(p.config["hub"]["inertia"])[2, 2]
    Is = p.inertia_tensor(p.x_eq)[2, 2] - Ih
    Ieff = Ih * Is / (Ih + Is)
    return np.sqrt(k / Ieff), ct / (2.0 * Ieff), hc


def twisted_state(p, dw, hc):
    """x_eq with the hub (cluster and anchors) turning dw rad/s faster than the sail."""
    x = p.x_eq.copy()
    X = x[:p.ndof].reshape(-1, 3)
    V = x[p.ndof:].reshape(-1, 3)
    for i, lab in enumerate(p.structure.node_labels):
        if lab.startswith(("hub", "anchor")):
            V[i] += dw * np.cross(EZ, X[i] - hc)
    return x


def test_twist_mode_frequency_and_decay_match_hand_solution():
    """Truth: the hand solution of the module doc.  Coarse sail, anchors turned 20 deg,
    5 N s/m, a 2e-5 rad/s twist (stretch 6 um, below the tethers' pre-stretch: taut), 0.1 s
    steps (the midpoint rule's phase error (w h)^2/12 is 0.2 %): a damped cosine fitted to
    the hub's spin rate has the hand frequency (measured 1.573 vs 1.542 rad/s) and decay rate
    (0.0545 vs 0.0553 1/s); angular momentum is conserved (the damping is internal)."""
    c = 5.0
    p = sailctrl.load_model("ikaros", **{"mesh.n": 2, "tethers.center_anchor_angle": 20.0,
                                         "tethers.center_damping": c, "simulation.dt": 0.1})
    w, sigma, hc = twist_hand_solution(p, c)
    res = sailctrl.simulate(p, 120.0, x0=twisted_state(p, 2e-5, hc), dt=0.1)
    assert res.success, res.message
    t, y = res.t, res.output("wz")
    y = y - np.mean(y)

    def f(t, a, s, om, ph, b):
        return a * np.exp(-s * t) * np.cos(om * t + ph) + b

    fit, _ = curve_fit(f, t, y, p0=[np.max(np.abs(y)), sigma, w, 0.0, 0.0], maxfev=20000)
    print(f"twist mode: omega {fit[2]:.4f} (hand {w:.4f}) rad/s, sigma {fit[1]:.5f} "
          f"(hand {sigma:.5f}) 1/s")
    assert fit[2] == pytest.approx(w, rel=0.05)
    assert fit[1] == pytest.approx(sigma, rel=0.10)
    L = p.angular_momentum(res.x[::50])
    assert np.max(np.linalg.norm(L - L[0], axis=1)) <= 1e-10 * np.linalg.norm(L[0])


def _swing(res, a, b):
    m = (res.t >= a) & (res.t < b)
    return float(np.ptp(res.output("wz")[m]))


@pytest.mark.slow
def test_in_plane_oscillation_decays_over_about_1000_s_with_v_tethers():
    """The seed: after deployment "the in-plane oscillation continues for a while [and] gets
    small around one thousand seconds after the second stage starts because of the damping
    of the center tethers".  Coarse sail, the hub turning 0.005 rad/s (2.4 % of the spin)
    faster than the sail, 1000 s.  Anchors turned 20 deg, 0.5 N s/m: the hub's spin-rate swing
    falls to below a quarter by 900-1000 s (measured 8.5e-3 -> 1.2e-3 rad/s), energy falls
    monotonically, angular momentum is conserved.  Radial tethers (5 N s/m, ten times the
    damping) do not do it: the swing still exceeds 40 % of its start (measured 4.8e-3; the
    twist energy goes into nutation, which grows to 1.8 deg)."""
    runs = {}
    for ang, c in ((20.0, 0.5), (0.0, 5.0)):
        p = sailctrl.load_model("ikaros", **{"mesh.n": 2, "tethers.center_anchor_angle": ang,
                                             "tethers.center_damping": c})
        hc = p.structure.X[p.structure.node_labels.index("hub_c")]
        res = sailctrl.simulate(p, 1000.0, x0=twisted_state(p, 0.005, hc))
        assert res.success, res.message
        first, last = _swing(res, 0.0, 100.0), _swing(res, 900.0, 1000.0)
        print(f"anchor angle {ang:g} deg, {c:g} N s/m: wz swing {first:.3e} -> {last:.3e} rad/s")
        runs[ang] = (first, last)
        if ang:
            E = p.energy(res.x[::10])
            assert np.all(np.diff(E) <= 1e-9 * E[0]) and E[-1] < E[0]
            L = p.angular_momentum(res.x[::50])
            assert np.max(np.linalg.norm(L - L[0], axis=1)) <= 1e-10 * np.linalg.norm(L[0])
    assert runs[20.0][1] < 0.25 * runs[20.0][0]
    assert runs[0.0][1] > 0.4 * runs[0.0][0]


def _amplitude(res, label, a, b):
    m = (res.t >= a) & (res.t < b)
    return 0.5 * float(np.ptp(res.output(label)[m]))


@pytest.mark.slow
def test_nutation_decays_by_the_energy_sink_with_two_row_anchors():
    """Truth (physics.md section 9, the energy sink): at constant |H| the nutation energy is
    ``E_nut = H^2/2 sin^2(theta) (1/I_t - 1/I_s)``; internal dissipation Delta E shrinks it, so
    for a major-axis spinner (I_s/I_t = 1.9) the nutation amplitude falls as
    ``(A1/A0)^2 = 1 - Delta E / E_nut(theta0)``.  Coarse sail, 1 deg nutation, 1000 s.
    Anchors 0.3 m above and below the sail plane: energy falls 4.0e-3 J of E_nut = 5.2e-3 J,
    the hub's transverse-rate amplitude falls from 1.39e-2 to 7.1e-3 rad/s,
    (A1/A0)^2 = 0.26 against 1 - Delta E / E_nut = 0.22.  The dissipation is the film's
    (with center_damping = 0 it is 3.9e-3 J): the stiff tilt coupling makes the nutation
    work the membrane.  In-plane anchors (the default): the amplitude does not fall
    (1.05e-2 -> 1.09e-2 rad/s over the same 1000 s)."""
    ratios = {}
    for z in (0.3, 0.0):
        p = sailctrl.load_model("ikaros", **{"mesh.n": 2, "tethers.center_anchor_z": z,
                                             "tethers.center_anchor_angle": 0.0})
        x0 = p.initial_state(nutation_deg=1.0)
        res = sailctrl.simulate(p, 1000.0, x0=x0)
        assert res.success, res.message
        a0, a1 = _amplitude(res, "wx", 0.0, 100.0), _amplitude(res, "wx", 900.0, 1000.0)
        E = p.energy(res.x[::10])
        assert np.all(np.diff(E) <= 1e-9 * E[0])
        L = p.angular_momentum(res.x[::50])
        assert np.max(np.linalg.norm(L - L[0], axis=1)) <= 1e-10 * np.linalg.norm(L[0])
        I = p.inertia_tensor(p.x_eq)
        H = np.linalg.norm(L[0])
        E_nut = 0.5 * H * H * np.sin(np.radians(1.0)) ** 2 * (
            2.0 / (I[0, 0] + I[1, 1]) - 1.0 / I[2, 2])
        dE = float(E[0] - E[-1])
        print(f"anchor z {z:g} m: wx amplitude {a0:.3e} -> {a1:.3e} rad/s, (A1/A0)^2 "
              f"{(a1 / a0) ** 2:.3f}; energy drop {dE:.3e} J of E_nut {E_nut:.3e} J, "
              f"1 - dE/E_nut = {1 - dE / E_nut:.3f}")
        ratios[z] = (a1 / a0, dE / E_nut)
    r, f = ratios[0.3]
    assert r < 0.6
    assert r * r == pytest.approx(1.0 - f, abs=0.1)
    assert ratios[0.0][0] > 0.85


@pytest.mark.slow
def test_v_and_two_row_layout_shows_both_seed_behaviours():
    """One layout with both seed behaviours (coarse sail, 1000 s each): anchors turned 20 deg
    and 0.1 m off the plane, 0.5 N s/m.  The 0.005 rad/s twist's spin-rate swing falls below a
    quarter (measured 6.7e-3 over the first 100 s -> 1.2e-3 rad/s over 900-1000 s) and a 1 deg
    nutation decays (transverse-rate amplitude 1.38e-2 -> 8.6e-3 rad/s) with the energy
    monotone.  Not the default (README: the reduced models and the undamped runs change)."""
    over = {"mesh.n": 2, "tethers.center_anchor_angle": 20.0, "tethers.center_anchor_z": 0.1,
            "tethers.center_damping": 0.5}
    p = sailctrl.load_model("ikaros", **over)
    hc = p.structure.X[p.structure.node_labels.index("hub_c")]
    res = sailctrl.simulate(p, 1000.0, x0=twisted_state(p, 0.005, hc))
    assert res.success, res.message
    first, last = _swing(res, 0.0, 100.0), _swing(res, 900.0, 1000.0)
    print(f"in-plane swing {first:.3e} -> {last:.3e} rad/s")
    assert last < 0.25 * first
    res = sailctrl.simulate(p, 1000.0, x0=p.initial_state(nutation_deg=1.0))
    assert res.success, res.message
    a0, a1 = _amplitude(res, "wx", 0.0, 100.0), _amplitude(res, "wx", 900.0, 1000.0)
    print(f"nutation: wx amplitude {a0:.3e} -> {a1:.3e} rad/s")
    assert a1 < 0.7 * a0
    E = p.energy(res.x[::10])
    assert np.all(np.diff(E) <= 1e-9 * E[0]) and E[-1] < E[0]


def test_radial_twist_mode_hand_solution_matches_the_modal_analysis():
    """Truth: with radial tethers the twist stiffness is geometric only (g = 0: T times the
    anchor-path and transverse terms of the module doc), so the hand frequency is that of the
    hub-twist mode of the gyroscopic eigenproblem about the spinning state
    (:func:`sailctrl.sail.spinning_modes`, an independent code path: the FE tangent).
    Coarse sail: 0.0463 vs 0.0463 rad/s; that mode is 95 % hub twist."""
    from sailctrl.sail.modes import spinning_modes
    p = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    w, sigma, hc = twist_hand_solution(p, 5.0)
    assert sigma < 1e-6          # radial: no first-order damping (0.055 1/s with the 20 deg V)
    md = spinning_modes(p, n_modes=4)
    t = (twisted_state(p, 1.0, hc) - p.x_eq)[p.ndof:]      # the hub's unit twist velocity
    M = np.asarray(p.structure.mass)
    content = np.abs((t * M) @ md.shapes) / np.sqrt(np.sum(M * t * t))
    k = int(np.argmax(content))
    assert content[k] > 0.9
    assert md.frequencies[k] == pytest.approx(w, rel=0.01)


def test_center_pretension_is_carried_and_stiffens_the_twist_as_by_hand():
    """``tethers.center_pretension``: the rest length that makes the cable kernel carry the
    tension at the reference length (hand: ``EA e l / L0`` with the Green strain), and at the
    spinning equilibrium the twist mode's hand solution (geometric stiffness from each tether's
    own tension) still matches the modal analysis, at a frequency raised by the tension (coarse
    sail, 0.3 N: tensions 0.2996-0.3027 N at the equilibrium instead of 0.0056-0.0229 N, twist
    0.2125 rad/s by hand and 0.21255 in the modes, instead of 0.0463; the lowest mode is then
    another one, 0.1205).  0 leaves the plant as it was."""
    from sailctrl.errors import ModelFileError
    from sailctrl.fem import TrussGroup
    from sailctrl.sail.builder import pretensioned_length
    from sailctrl.sail.modes import spinning_modes
    L = np.array([0.5, 0.7544728, 1.3])
    L0 = pretensioned_length(L, 100.0, 0.3)
    X = np.zeros((6, 3))
    X[1::2, 0] = L
    cab = TrussGroup(np.arange(6).reshape(3, 2), 3, X, 100.0, rest_length=L0, cable=True)
    np.testing.assert_allclose(cab.axial_force(X.reshape(-1)), 0.3, rtol=1e-12)
    e = (L ** 2 - L0 ** 2) / (2 * L0 ** 2)
    np.testing.assert_allclose(100.0 * e * L / L0, 0.3, rtol=1e-12)

    base = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    zero = sailctrl.load_model("ikaros", **{"mesh.n": 2, "tethers.center_pretension": 0.0})
    np.testing.assert_array_equal(zero.x_eq, base.x_eq)
    p = sailctrl.load_model("ikaros", **{"mesh.n": 2, "tethers.center_pretension": 0.3})
    cab, idx = center_tethers(p.structure)
    T = cab.axial_force(p.x_eq[:p.ndof])[idx]
    T0 = base.structure.group("cable").axial_force(base.x_eq[:base.ndof])[idx]
    assert np.all(T > 3 * T0.max()) and np.all(T < 0.3 * 1.05)
    w, _, _ = twist_hand_solution(p, 5.0)
    w0, _, _ = twist_hand_solution(base, 5.0)
    md = spinning_modes(p, n_modes=6)
    assert np.min(np.abs(md.frequencies - w)) <= 0.01 * w
    assert w > 1.5 * w0
    with pytest.raises(ModelFileError, match="tethers.center_pretension"):
        sailctrl.load_model("ikaros", **{"mesh.n": 2, "tethers.center_pretension": -0.1})
