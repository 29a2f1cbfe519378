"""The full finite-element sail linearized about its spinning relative equilibrium.

Every degree of freedom of the plant is kept (no reduction): the offline reference design
model of the controller comparisons (``design.model = "linearized"``).

In the frame turning with the spin ``Omega e_z`` the nodal displacements ``d`` from the
equilibrium obey (the tangent of :func:`~sailctrl.sail.modes.spinning_modes`)::

    M d'' + (2 Omega M [e_z x] + C) d' + (K_T - Omega^2 M P) d = B u

with ``K_T`` the structure's tangent stiffness (elements, tethers, penalty links) at the
equilibrium, ``C`` the linearized strain-rate damping, ``P`` the projection on the spin
plane and ``B`` the hub torques' nodal forces.  The state ``z = (d, d')`` still holds the
craft's rigid motions: three rotations of the whole spinning state (which do not change the
hub rates, the shape in the hub frame or the body angular momentum: a relative equilibrium
family) and six uniform translations (the mass centre's motion).  Both subspaces are
invariant, so coordinates ``rho`` on a complement that annihilates them evolve on their own
(checked: :attr:`LinearizedSpinningPlant.checks`), and with the hub's attitude error
``phi`` (from the plant's quaternion output) the model takes the form of
:class:`~sailctrl.control.linear.SpinLinearization`: ``phi' = dw - w_eq x phi``,
``rho' = A rho + B u``.  Outputs (hub rates, tips, strain energy) and the body angular
momentum are the plant's own, differentiated exactly (CasADi) or by central differences.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ..control.linear import RATES, NONSMOOTH, SpinLinearization, skew
from ..errors import ParameterError
from ..plants.rigid import quat_multiply
from .modes import damping_matrix, spin_cross_matrix
from .kinematics import angular_momentum_expr

__all__ = ["LinearizedSpinningPlant", "linearized_plant"]

QUAT = ("q0", "q1", "q2", "q3")


class LinearizedSpinningPlant:
    """A sail plant linearized about its spinning equilibrium, every DOF kept.

    Build it with :func:`linearized_plant`.  It is a design model: controllers read
    :meth:`spin_linearization` and :meth:`body_angular_momentum`; its state is
    ``[q0..q3, rho]`` (``rho`` the flexible/rate coordinates, zero at the equilibrium).

    Attributes
    ----------
    lin : SpinLinearization
    checks : dict
        Relative sizes that must be round-off: ``rigid_invariance`` (the rigid motions'
        subspace mapped out of itself by the dynamics), ``outputs_rigid`` (outputs seen
        by a rigid motion), ``attitude_kinematics`` (the quaternion output's rate against
        ``dw - w_eq x phi``; round-off with the hub cluster rigid), ``momentum_balance``
        (``|C_H B - I|``: a hub torque changes the body angular momentum at its own rate;
        round-off for the whole tangent, not for its stable part).
    dof : int
        Degrees of freedom of the plant.
    """

    def __init__(self, lin, C_H, H_eq, q_eq, name, dof, checks):
        self.lin = lin
        self.name = name
        self.dof = int(dof)
        self.checks = dict(checks)
        self._C_H, self._H_eq = np.asarray(C_H, float), np.asarray(H_eq, float)
        nr = lin.nrest
        self.state_labels = list(QUAT) + [f"rho{i + 1}" for i in range(nr)]
        self.nstates = 4 + nr
        self.attitude_states = [0, 1, 2, 3]
        self.input_labels = list(lin.input_labels)
        self.output_labels = list(QUAT) + list(lin.output_labels)
        self.ninputs, self.noutputs = len(self.input_labels), len(self.output_labels)
        self.x_eq = np.r_[np.asarray(q_eq, float), np.zeros(nr)]
        self.u_eq = np.asarray(lin.u_eq, float)
        self._q_eq = np.asarray(q_eq, float)

    def spin_linearization(self):
        """The :class:`~sailctrl.control.linear.SpinLinearization` (computed once)."""
        return self.lin

    def body_angular_momentum(self, x):
        """Angular momentum in hub axes, linear in ``rho`` (N m s)."""
        x = np.asarray(x, float).reshape(-1)
        return self._H_eq + self._C_H @ x[4:]

    def _split(self, x, u):
        x = np.asarray(x, float).reshape(-1)
        u = self.u_eq if u is None else np.asarray(u, float).reshape(-1)
        if x.shape != (self.nstates,) or u.shape != (self.ninputs,):
            raise ParameterError(f"x must have shape ({self.nstates},) and u ({self.ninputs},), "
                                 f"got {x.shape} and {u.shape}")
        return x[:4], x[4:], u - self.u_eq

    def dynamics(self, t, x, u=None):
        """``[q', rho']``: quaternion kinematics with ``w = w_eq + C_w rho``, linear rest."""
        q, rho, du = self._split(x, u)
        lin = self.lin
        w = lin.w_eq + lin.C_w @ rho
        qd = 0.5 * quat_multiply(q, np.r_[0.0, w])
        return np.r_[qd, lin.A[3:, 3:] @ rho + lin.B[3:] @ du]

    def output(self, t, x, u=None):
        """``[q, y_eq + C rho]`` (the nonsmooth nutation row is that of the equilibrium)."""
        q, rho, du = self._split(x, u)
        return np.r_[q, self.lin.y_eq + self.lin.C[:, 3:] @ rho + self.lin.D @ du]

    def __repr__(self):
        return (f"LinearizedSpinningPlant({self.name!r}: {self.dof} DOF -> "
                f"{self.lin.nstates} states)")


def _rigid_subspace(r, a_axes, om):
    """Columns of the 9 rigid motions in ``(d, d')`` (rotating frame): three rotations of
    the whole spinning state about the body axes ``a_axes`` (inertial components), three
    uniform displacements inertially at rest, three uniform velocities."""
    n = r.shape[0]
    ez = np.array([0.0, 0.0, 1.0])
    cols = []
    for a in a_axes:
        d = np.cross(a, r)
        v = np.cross(np.cross(a, om * ez), r)      # (a x W) x r: the rotated spin, less W x d
        cols.append(np.r_[d.ravel(), v.ravel()])
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        cols.append(np.r_[np.tile(e, n), np.tile(-np.cross(om * ez, e), n)])
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        cols.append(np.r_[np.zeros(3 * n), np.tile(e, n)])
    return np.stack(cols, axis=1)


def _stable_part(A, B, C, tol):
    """Stable part of ``(A, B, C)`` by the additive decomposition ``G = G_s + G_u``.

    Real Schur form ordered stable first, ``A = Q [[T11, T12], [0, T22]] Q^T``; the Sylvester
    solution ``T11 X - X T22 + T12 = 0`` block-diagonalizes it, and the stable part is
    ``(T11, B1 - X B2, C Q1)`` in coordinates ``y1 = (Q1^T - X Q2^T) rho``.  Returns
    ``(A_s, B_s, (C_s, Z_s), unstable_poles)`` with ``Z_s`` the map ``y1 -> rho`` of the
    stable subspace (``rho = Q1 y1`` on it, so rows acting on ``rho`` become ``@ Q1``).
    """
    T, Q, sdim = sla.schur(A, output="real", sort=lambda x, y: x <= tol)
    n = A.shape[0]
    if sdim == n:
        return A, B, (C, np.eye(n)), np.zeros(0)
    T11, T12, T22 = T[:sdim, :sdim], T[:sdim, sdim:], T[sdim:, sdim:]
    Q1 = Q[:, :sdim]
    X = sla.solve_sylvester(T11, -T22, -T12)
    Bq = Q.T @ B
    Bs = Bq[:sdim] - X @ Bq[sdim:]
    return T11, Bs, (C @ Q1, Q1), np.linalg.eigvals(T22)


def linearized_plant(plant, *, keep_unstable=True, unstable_tol=1e-6):
    """Linearize a spinning finite-element sail about its equilibrium, every DOF kept.

    Parameters
    ----------
    plant : sailctrl.sail.SailPlant
        3-D plant spinning about inertial +z at ``plant.x_eq`` (``sailctrl.load_model``),
        inputs the hub torques (solar pressure off: it depends on the attitude).
    keep_unstable : bool
        Keep poles with a real part above ``unstable_tol`` (1/s; the default), or remove them
        (``False``: the stable part of the additive decomposition, every other pole exact).
        The tension-field membrane and the slack-or-taut tethers are nonsmooth at the
        equilibrium, and their tangent can hold a statically unstable direction: on the
        V-tether sail one real pole at +0.034 1/s (an odd count of negative stiffnesses in
        the rotating frame) that the finite-element plant does not follow in open loop (it
        keeps the hub-film offset at micrometres over 600 s).  Measured on the 10 deg
        re-pointing: the MPC designed on the whole tangent works (H within 0.5 deg from
        624 s), the one on its stable part does not (H still 10.6 deg off at 200 s, tips at
        0.96 m): the pole sits next to the spin's zero mode with large residues, so dropping
        it breaks the momentum balance (``checks["momentum_balance"]`` = ``|C_H B - I|``
        about 5 instead of round-off).  So it is kept.  The removed poles are in ``checks``
        and ``lin.notes``.
    Returns
    -------
    LinearizedSpinningPlant
    """
    s = getattr(plant, "structure", None)
    if s is None or getattr(plant, "omega", None) is None or s.dim != 3:
        raise ParameterError(f"plant must be a 3-D spinning finite-element sail (with "
                             f".structure and .omega), got {type(plant).__name__}")
    if getattr(plant, "srp", None) is not None:
        raise ParameterError("linearized_plant: solar pressure makes the dynamics depend on "
                             "the attitude; switch it off (srp.enabled = false)")
    if len(plant.input_labels) != s.ninputs or any(i.kind != "torque" for i in s.inputs):
        raise ParameterError(f"linearized_plant: the inputs must all be hub torques (a force "
                             f"fixed in inertial axes is not one in the spinning frame), got "
                             f"{[(i.name, i.kind) for i in s.inputs]}")
    N, om = s.ndof, float(plant.omega)
    if not (np.isfinite(om) and om > 0):
        raise ParameterError(f"plant.omega must be a spin rate > 0 rad/s, got {om!r}")
    x_eq = np.asarray(plant.x_eq, float)
    q_eq, v_eq = x_eq[:N], x_eq[N:]
    ez = np.array([0.0, 0.0, 1.0])
    X = q_eq.reshape(-1, 3)
    Vspin = np.cross(om * ez, X).ravel()
    if np.abs(v_eq - Vspin).max() > 1e-9 * max(1.0, np.abs(Vspin).max()):
        raise ParameterError("plant.x_eq is not a rigid spin about +z (its velocities are not "
                             "Omega e_z x positions)")
    u_eq = np.zeros(s.ninputs)
    # the hub cluster rigid (its penalty links' modes, ~1e6 rad/s, are constraint artifacts
    # that would swamp the rest in floating point): hub nodes d_i = t + theta x (X_i - c_h)
    from ..reduction.floating import hub_nodes
    hub = hub_nodes(s)
    c_h = X[s.rigid_bodies[0].centre_node]
    free = [i for i in range(N // 3) if i not in set(hub)]
    nf = 3 * len(free)
    Gam = np.zeros((N, nf + 6))
    for k, i in enumerate(free):
        Gam[3 * i:3 * i + 3, 3 * k:3 * k + 3] = np.eye(3)
    for i in hub:
        Gam[3 * i:3 * i + 3, nf:nf + 3] = np.eye(3)
        Gam[3 * i:3 * i + 3, nf + 3:] = -skew(X[i] - c_h)
    # rotating-frame dynamics of z = (p, p'), d = Gam p
    m = np.asarray(s.mass, float)
    K = s.tangent(q_eq)
    K = (0.5 * (K + K.T)).toarray()
    Pm = np.ones(N)
    Pm[2::3] = 0.0
    Jz = spin_cross_matrix(N // 3).toarray()               # v -> e_z x v per node
    Cd = damping_matrix(s, q_eq).toarray()
    Mr = Gam.T @ (m[:, None] * Gam)
    Kr = Gam.T @ (K - np.diag(om * om * m * Pm)) @ Gam
    Gr = Gam.T @ (2.0 * om * m[:, None] * Jz + Cd) @ Gam
    nr2 = Gam.shape[1]
    Minv = np.linalg.inv(Mr)
    A = np.zeros((2 * nr2, 2 * nr2))
    A[:nr2, nr2:] = np.eye(nr2)
    A[nr2:, :nr2] = -Minv @ Kr
    A[nr2:, nr2:] = -Minv @ Gr
    Bq = np.asarray(s.input_matrix(q_eq), float)
    B = np.vstack([np.zeros((nr2, s.ninputs)), Minv @ (Gam.T @ Bq)])
    Gam2 = np.zeros((2 * N, 2 * nr2))
    Gam2[:N, :nr2], Gam2[N:, nr2:] = Gam, Gam
    # outputs: exact Jacobian of the plant's output function, (d, d') -> inertial state
    xs = ca.SX.sym("x", 2 * N)
    ys = plant.h(xs, ca.DM(u_eq))
    Cin = np.asarray(ca.Function("J", [xs], [ca.jacobian(ys, xs)])(x_eq))
    y_eq = np.asarray(plant.h(x_eq, u_eq)).ravel()
    G = np.eye(2 * N)
    G[N:, :N] = om * Jz
    G = G @ Gam2                                            # (p, p') -> inertial state
    Crot = Cin @ G
    labels = list(plant.output_labels)
    qi = [labels.index(k) for k in QUAT]
    q0 = y_eq[qi]
    R0 = plant.hub_rotation(x_eq)                           # body -> inertial
    # phi (body axes) = 2 vec(q_eq^* dq)
    conj = np.r_[q0[0], -q0[1:]]
    Lq = np.stack([quat_multiply(conj, e)[1:] for e in np.eye(4)], axis=1) * 2.0
    C_phi = Lq @ Crot[qi]
    # rigid motions and a complement
    c = s.centre_of_mass(q_eq)
    S_full = _rigid_subspace(X - c, [R0[:, k] for k in range(3)], om)
    S = np.linalg.lstsq(Gam2, S_full, rcond=None)[0]
    if np.abs(Gam2 @ S - S_full).max() > 1e-9 * np.abs(S_full).max():
        raise ParameterError("linearized_plant: the rigid motions do not keep the hub rigid")
    Zc = sla.null_space(S.T)
    T = np.hstack([S, Zc])
    Ti = np.linalg.inv(T)
    Pi = Ti[9:]                                             # rho = Pi z, Pi S = 0
    A_r, B_r = Pi @ A @ Zc, Pi @ B
    inv_err = np.abs(Pi @ A @ S).max() / np.abs(A @ S).max()
    if inv_err > 1e-5:
        raise ParameterError(f"plant.x_eq is not a relative equilibrium spinning at plant.omega: "
                             f"the rigid motions are not a motion of the linearization (relative "
                             f"violation {inv_err:.3g})")
    keep = [i for i, lab in enumerate(labels) if lab not in QUAT]
    Cy = Crot[keep]
    out_err = np.abs(Cy @ S).max() / max(np.abs(Cy).max(), 1e-300)
    C_y = Cy @ Zc
    wi = [labels.index(k) for k in RATES]
    w_eq = y_eq[wi]
    C_wz = Crot[wi]
    C_w = C_wz @ Zc
    # hub-attitude kinematics: phi' = C_phi A z against C_w z - w_eq x phi
    lhs = C_phi @ A
    rhs = C_wz - skew(w_eq) @ C_phi
    kin_err = np.abs(lhs - rhs).max() / max(np.abs(rhs).max(), 1e-300)
    C_phi_S = C_phi @ S[:, :3]
    if np.abs(C_phi_S - np.eye(3)).max() > 1e-4:
        raise ParameterError(f"linearized_plant: the hub's attitude output does not follow a "
                             f"rigid rotation of the craft (C_phi V_phi = {C_phi_S.round(6)})")
    for i, lab in enumerate(keep):
        if labels[lab] in NONSMOOTH:
            C_y[i] = 0.0
    # the stable part (additive decomposition): the tangent of the nonsmooth elements can
    # have a statically unstable direction the plant itself does not follow
    removed = np.zeros(0)
    if not keep_unstable:
        A_r, B_r, (C_s, Zs), removed = _stable_part(A_r, B_r, np.vstack([C_y, C_w]),
                                                    unstable_tol)
        C_y, C_w = C_s[:len(keep)], C_s[len(keep):]
    else:
        Zs = np.eye(Zc.shape[1])
    nr = A_r.shape[0]
    Aa = np.zeros((3 + nr, 3 + nr))
    Aa[:3, :3] = -skew(w_eq)
    Aa[:3, 3:] = C_w
    Aa[3:, 3:] = A_r
    Ba = np.vstack([np.zeros((3, s.ninputs)), B_r])
    Ca = np.hstack([np.zeros((len(keep), 3)), C_y])
    omega = float(np.linalg.norm(w_eq))
    q_full = np.r_[q0, np.zeros(nr)]
    notes = [f"full finite-element plant linearized in the spinning frame: {N} DOF, the hub "
             f"cluster rigid ({nr2} DOF) -> {3 + nr} states (9 rigid motions removed)"]
    if removed.size:
        notes.append(f"{removed.size} unstable pole(s) of the tangent removed (stable part): "
                     f"{np.round(removed, 6).tolist()} 1/s")
    lin = SpinLinearization(Aa, Ba, Ca, np.zeros((len(keep), s.ninputs)),
                            [labels[i] for i in keep], list(plant.input_labels), y_eq[keep],
                            u_eq, w_eq, omega, w_eq / omega, np.arange(4, 4 + nr), q_full,
                            C_w, notes)
    # body angular momentum rows, exact: H_b = R^T H_in, R = R0 (I + [phi x])
    Hs = angular_momentum_expr(ca.reshape(xs[:N], 3, N // 3), ca.reshape(xs[N:], 3, N // 3),
                               s.node_mass)
    Hfun = ca.Function("H", [xs], [Hs, ca.jacobian(Hs, xs)])
    H_in, Hr = (np.asarray(v) for v in Hfun(x_eq))
    H_eq = R0.T @ H_in.ravel()
    C_H = (R0.T @ Hr @ G + skew(H_eq) @ C_phi) @ Zc @ Zs
    bal = float(np.abs(C_H @ B_r - np.eye(s.ninputs)).max())
    checks = {"rigid_invariance": float(inv_err), "outputs_rigid": float(out_err),
              "attitude_kinematics": float(kin_err), "momentum_balance": bal,
              "removed_unstable_poles": [complex(p) if abs(np.imag(p)) > 0 else float(np.real(p))
                                         for p in removed]}
    return LinearizedSpinningPlant(lin, C_H, H_eq, q0, f"{plant.name}_linearized", N, checks)
