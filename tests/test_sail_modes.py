"""Natural frequencies about the spinning state against hand solutions (sailctrl/sail/modes.py)."""

import numpy as np
import pytest
import scipy.linalg as sla

import sailctrl
from sailctrl.errors import ParameterError
from sailctrl.fem import PenaltySprings, Structure, TrussGroup
from sailctrl.fem.files import SCHEMA as STRUCTURE_SCHEMA
from sailctrl.fem.files import structure_from_spec
from sailctrl.modelfile import validate
from sailctrl.sail.modes import damping_matrix, spinning_modes


def hub_structure(inertia, hub_mass, anchors=(), tips=(), tip_mass=0.5, EA=1.0e3, link_k=1.0e9,
                  damping=0.0):
    """A rigid hub (rigid cluster) with optional cables from anchor nodes to tip masses."""
    anchors, tips = [list(map(float, a)) for a in anchors], [list(map(float, t)) for t in tips]
    na = len(anchors)
    nodes = anchors + tips
    mass = [1.0] * na + [tip_mass] * len(tips)
    spec = {"kind": "structure", "name": "hub", "dim": 3,
            "nodes": {"position": nodes or [[0.0, 0.0, 0.0]], "mass": mass or [1e-3]},
            "element": [], "penalty": {"stiffness": link_k},
            "rigid": [{"name": "hub", "centre": [0.0, 0.0, 0.0], "mass": hub_mass,
                       "inertia": list(map(float, inertia)), "nodes": list(range(na)) or [0],
                       "stiffness": link_k}]}
    if tips:
        spec["element"].append({"type": "cable", "name": "tether", "EA": EA, "damping": damping,
                                "nodes": [[i, na + i] for i in range(len(tips))]})
    s = structure_from_spec(validate(spec, STRUCTURE_SCHEMA, source="<test>"), "<test>")
    hub = s.rigid_bodies[0]
    rigid = [hub.centre_node] + list(hub.rim_nodes) + list(range(na))
    return s, rigid


def newton_equilibrium(s, q, omega, iters=30):
    """Rotating-frame equilibrium ``f_int(q) = Omega^2 M P q`` by dense Newton (least squares)."""
    Pm = np.tile([1.0, 1.0, 0.0], s.nnodes)
    fscale = max(np.max(np.abs(omega ** 2 * s.mass * Pm * q)), 1e-300)
    for _ in range(iters):
        R = s.internal_force(q) - omega ** 2 * s.mass * Pm * q
        if np.max(np.abs(R)) <= 1e-12 * fscale:
            break
        J = s.tangent(q).toarray() - np.diag(omega ** 2 * s.mass * Pm)
        q = q - np.linalg.lstsq(J, R, rcond=1e-12)[0]
    R = s.internal_force(q) - omega ** 2 * s.mass * Pm * q
    # round-off floor of the stiff hub links (k eps |x|)
    assert np.max(np.abs(R)) <= 1e-8 * fscale
    return q


def inertia(s, q):
    """Inertia tensor of configuration ``q`` about its mass centre."""
    r = q.reshape(-1, 3) - s.centre_of_mass(q)
    return sum(mi * (ri @ ri * np.eye(3) - np.outer(ri, ri)) for mi, ri in zip(s.node_mass, r))


def spinning_pendulums(R=1.0, L0=2.0, m=0.5, EA=1.0e3, omega=0.5, damping=0.0):
    """Four tip masses on cables of rest length L0 from anchors at radius R on a heavy hub."""
    ang = np.pi / 2 * np.arange(4)
    e = np.stack([np.cos(ang), np.sin(ang), np.zeros(4)], axis=1)
    s, rigid = hub_structure([1e7, 1e7, 1.5e7], 1e7, R * e, (R + L0) * e, m, EA, damping=damping)
    X = s.X.copy()
    X[4:8, :2] *= 1.0 + 1e-3                  # the tips (nodes 4..7): cables start taut
    return s, newton_equilibrium(s, X.reshape(-1), omega)


# -- hand solution: tip masses on cables on a spinning hub ----------------------------------------
def test_spinning_cable_tip_mass_matches_hand_solution():
    R, L0, m, EA, Om = 1.0, 2.0, 0.5, 1.0e3, 0.5
    s, q = spinning_pendulums(R, L0, m, EA, Om)
    X = q.reshape(-1, 3)
    anchor, tip = X[0], X[4]
    Req = float(np.hypot(*anchor[:2]))
    l = float(np.linalg.norm(tip - anchor))
    N = float(s.group("cable").axial_force(q)[0])
    # the equilibrium: cable tension balances the tip's centrifugal force
    assert N == pytest.approx(m * Om ** 2 * (Req + l), rel=1e-9)
    # hand solution (hub infinitely heavy): out of plane z'' = -N/(m l) z; in plane
    #   x'' - 2 Om y' + (k_r/m - Om^2) x = 0,  y'' + 2 Om x' + (N/(m l) - Om^2) y = 0
    # with k_r = dN/dl = EA (3 l^2 - L0^2) / (2 L0^3) for the Green-strain cable
    w_out = np.sqrt(N / (m * l))
    kr = EA * (3 * l ** 2 - L0 ** 2) / (2 * L0 ** 3)
    a, b = kr / m - Om ** 2, N / (m * l) - Om ** 2
    disc = np.sqrt((a + b + 4 * Om ** 2) ** 2 - 4 * a * b)
    w_lag = np.sqrt(0.5 * (a + b + 4 * Om ** 2 - disc))
    w_axial = np.sqrt(0.5 * (a + b + 4 * Om ** 2 + disc))
    # inextensible limit of the lead-lag and out-of-plane frequencies
    assert w_lag == pytest.approx(Om * np.sqrt(Req / l), rel=2e-3)
    assert w_out == pytest.approx(Om * np.sqrt((Req + l) / l), rel=1e-9)
    res = spinning_modes(s, n_modes=16, q_eq=q, omega=Om, method="dense")
    w = res.frequencies
    assert np.allclose(w[:4], w_lag, rtol=1e-5)
    assert np.allclose(w[4:8], w_out, rtol=1e-5)
    # the axial (cable-stretch) modes, among the hub's stiff link modes
    axial = w[np.argsort(np.abs(w - w_axial))[:4]]
    assert np.allclose(axial, w_axial, rtol=1e-5)
    # the mode shapes solve the rotating-frame quadratic eigenproblem
    K = s.tangent(q).toarray()
    P = np.diag(np.tile([1.0, 1.0, 0.0], s.nnodes))
    J = np.kron(np.eye(s.nnodes), np.array([[0, -1, 0], [1, 0, 0], [0, 0, 0.0]]))
    M = np.diag(s.mass)
    for k in range(8):
        phi, wk = res.shapes[:, k], 1j * w[k]
        r = (wk ** 2 * M + wk * 2 * Om * M @ J + K - Om ** 2 * M @ P) @ phi
        assert np.linalg.norm(r) <= 1e-6 * np.linalg.norm(K @ phi)
        assert np.real(np.vdot(phi, M @ phi)) == pytest.approx(1.0, rel=1e-10)
    # the lead-lag modes move the tips in plane, the out-of-plane ones along z
    tipdofs = np.arange(12, 24).reshape(4, 3)
    lag = res.shapes[tipdofs, 0]
    out = res.shapes[tipdofs, 4]
    assert np.linalg.norm(lag[:, 2]) <= 1e-6 * np.linalg.norm(lag)
    assert np.linalg.norm(out[:, :2]) <= 1e-6 * np.linalg.norm(out)
    # rigid body: spin angle and axial translation at zero, in-plane translations and the
    # tilt of the spin axis at exactly Omega, the nutation of the (hub-dominated) craft at
    # (I_s/I_t - 1) Omega
    assert res.n_zero == 2
    assert res.n_rigid == 6
    rf = res.rigid_frequencies
    I = inertia(s, q)
    assert np.all(rf[:2] <= 1e-3 * Om)
    # (the hub cluster's own links, at ~30 rad/s, shift it by ~(Omega/30)^2 = 3e-4)
    assert rf[2] == pytest.approx((I[2, 2] / I[0, 0] - 1) * Om, rel=1e-3)
    assert np.allclose(rf[3:], Om, rtol=1e-3)
    assert res.max_real_part <= 1e-8 * Om


def test_sparse_shift_invert_equals_dense():
    s, q = spinning_pendulums()
    d = spinning_modes(s, n_modes=10, q_eq=q, omega=0.5, method="dense")
    sp_ = spinning_modes(s, n_modes=10, q_eq=q, omega=0.5, method="sparse")
    assert sp_.method == "shift-invert" and d.method == "dense"
    assert np.allclose(sp_.frequencies, d.frequencies, rtol=1e-8)
    assert sp_.n_zero == d.n_zero == 2
    assert np.allclose(sp_.frequencies_hz, sp_.frequencies / (2 * np.pi), rtol=1e-14)


# -- hand solution: a rigid body spinning about its major axis ------------------------------------
def test_rigid_body_nutation_and_rigid_mode_frequencies():
    Ix, Iy, Iz, Om = 400.0, 450.0, 800.0, 0.3
    # one light node on the spin axis (a structure needs a node of its own)
    s, rigid = hub_structure([Ix, Iy, Iz], 300.0, anchors=[[0.0, 0.0, 0.5]], link_k=1e7)
    q = newton_equilibrium(s, s.q_ref.copy(), Om)
    I = inertia(s, q)
    Ix, Iy, Iz = I[0, 0], I[1, 1], I[2, 2]
    lam = Om * np.sqrt((Iz - Ix) * (Iz - Iy) / (Ix * Iy))       # body-frame nutation frequency
    res = spinning_modes(s, n_modes=3, q_eq=q, omega=Om)
    assert res.n_zero == 2 and res.n_rigid == 6
    rf = res.rigid_frequencies
    assert np.all(rf[:2] <= 1e-3 * Om)
    assert lam == pytest.approx(rf[2], rel=1e-6)               # below Omega for these moments
    assert np.allclose(rf[3:], Om, rtol=1e-3)
    # the flexible modes are the stiff penalty links, far above the spin
    assert res.frequencies[0] > 100 * Om
    # zero spin: six rigid modes, all at zero frequency
    res0 = spinning_modes(s, n_modes=3, q_eq=s.q_ref, omega=0.0)
    assert res0.n_zero == 6 and res0.n_rigid == 6


# -- zero spin: K phi = w^2 M phi; a beaded taut string -------------------------------------------
def test_zero_spin_reduces_to_k_m_problem_and_beaded_string():
    N, a, m, EA, stretch = 8, 0.5, 0.2, 100.0, 0.01
    X = np.zeros((N + 2, 3))
    X[:, 0] = a * np.arange(N + 2)
    conn = [[i, i + 1] for i in range(N + 1)]
    tr = TrussGroup(conn, 3, X, EA=EA, rest_length=a / (1 + stretch), cable=True)
    kpen = 1e6                          # ends held by penalty springs (error ~ T/(a kpen))
    springs = PenaltySprings(3, N + 2, fixed=[(0, kpen, X[0]), (N + 1, kpen, X[N + 1])])
    s = Structure(X, np.full(N + 2, m), [tr], springs)
    q = X.reshape(-1)                   # straight and uniformly stretched: an equilibrium
    assert np.max(np.abs(s.internal_force(q)[3:-3])) <= 1e-10
    res = spinning_modes(s, n_modes=2 * N, q_eq=q, omega=0.0, method="dense")
    assert res.n_zero == 0
    lam = sla.eigh(s.tangent(q).toarray(), np.diag(s.mass), eigvals_only=True)
    w_km = np.sqrt(np.clip(lam, 0, None))
    assert np.allclose(res.frequencies, w_km[:2 * N], rtol=1e-8)
    # transverse modes (y and z, each twice): w_k = 2 sqrt(T/(m a)) sin(k pi / (2 (N + 1)))
    T = float(tr.axial_force(q)[0])
    k = np.arange(1, N + 1)
    w_string = 2 * np.sqrt(T / (m * a)) * np.sin(k * np.pi / (2 * (N + 1)))
    assert np.allclose(res.frequencies[0::2], w_string, rtol=1e-5)
    assert np.allclose(res.frequencies[1::2], w_string, rtol=1e-5)


def test_tether_damping_gives_decay_rates_of_the_damped_pendulum():
    # out-of-plane tip motion does not stretch the cable: undamped; in-plane motion is damped
    s, q = spinning_pendulums(damping=2.0)
    C = damping_matrix(s, q).toarray()
    assert np.allclose(C, C.T) and np.min(np.linalg.eigvalsh(C)) >= -1e-12
    V = np.cross([0.0, 0.0, 0.5], q.reshape(-1, 3)).reshape(-1)
    assert np.max(np.abs(C @ V)) <= 1e-9 * np.max(np.abs(C)) * np.max(np.abs(V))
    res = spinning_modes(s, n_modes=16, q_eq=q, omega=0.5, damping=True, method="dense")
    assert np.all(res.decay_rates[4:8] <= 1e-9)                 # out of plane
    assert np.all(res.decay_rates[:4] > 0) and np.all(res.decay_rates[8:] >= -1e-9)
    # the axial modes: a mass on a dashpot c (rotating frame, nearly decoupled): decay c/(2 m)
    axial = np.argsort(np.abs(res.frequencies - 31.6))[:4]
    assert np.allclose(res.decay_rates[axial], 2.0 / (2 * 0.5), rtol=1e-3)


# -- the sail -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sail2():
    return sailctrl.load_model("ikaros", **{"mesh.n": 2})


def test_sail_modes_coarse_mesh(sail2):
    p = sail2
    res = spinning_modes(p, n_modes=8)
    sp_ = spinning_modes(p, n_modes=8, method="sparse")
    assert np.allclose(res.frequencies, sp_.frequencies, rtol=1e-6)
    # free craft in the rotating frame: two zero modes, three rigid motions at exactly Omega
    assert res.n_zero == 2
    assert np.sum(np.abs(res.rigid_frequencies - p.omega) <= 1e-3 * p.omega) == 3
    # a stable conservative gyroscopic system: purely imaginary eigenvalues
    assert res.max_real_part <= 1e-6 * p.omega
    assert np.all(np.diff(res.frequencies) >= 0) and res.frequencies[0] > 0
    assert res.shapes.shape == (p.ndof, 8)
    summ = res.summary()
    assert summ["n_zero"] == 2 and len(summ["frequencies_hz"]) == 8


def test_bad_arguments_name_the_argument(sail2):
    with pytest.raises(ParameterError, match="n_modes"):
        spinning_modes(sail2, n_modes=0)
    with pytest.raises(ParameterError, match="method"):
        spinning_modes(sail2, method="lanczos")
    with pytest.raises(ParameterError, match="omega"):
        spinning_modes(sail2, omega=-1.0)
    with pytest.raises(ParameterError, match="q_eq"):
        spinning_modes(sail2.structure, omega=0.2)
    with pytest.raises(ParameterError, match="plant"):
        spinning_modes("ikaros")
