"""The spinning relative equilibrium of a free structure, found in the rotating frame.

In a frame turning at the constant rate ``Omega`` about the inertial z axis
through the mass centre, a relative equilibrium is a configuration ``q``
with

    R(q) = f_int(q) - Omega^2 M P q = 0,        P = diag(1, 1, 0) per node,

(internal forces balance the centrifugal loads; damping forces vanish for a
rigid rotation since the strain rates are zero).  Its velocities are then
``v = Omega e_z x q``.

physics.md section 10: at low spin the slack and wrinkled membrane makes
the static tangent singular, and the centrifugal term makes it indefinite
in-plane, so plain Newton fails.  We use **pseudo-transient continuation** (a damped, implicit dynamic
relaxation in the rotating frame):

    (K(q) - Omega^2 M P + M / tau^2) dq = -R(q),

where ``K`` is the exact sparse tangent of the internal forces.  Globalization:

* a backtracking (Armijo) line search on the rotating-frame effective
  potential ``V(q) = W(q) - Omega^2/2 sum m (x^2 + y^2)`` (the equilibrium is
  its minimum for a major-axis spinner, once the mass centre is held on the
  axis); a residual-norm merit failed here, because the membrane is floppy
  out of plane at the flat state and stiffens violently once deflected;
* ``tau`` doubles after a full step and halves after a cut (capped at
  ``1e6 / Omega``), so the iteration turns into Newton's method near the
  solution;
* the hub cluster (and its tether anchors) is moved rigidly: the rigid part
  of ``dq`` on those nodes is fitted and its rotation applied exactly
  (Rodrigues), since a linearized 1 deg turn of the hub would stretch its
  penalty links by 1e-4;
* Jacobian-only gauge terms for the free spin angle; the ``M / tau^2`` term
  regularizes the singular directions (slack regions, axial translation)
  without changing the fixed point;
* after every update the mass centre is moved back onto the spin axis
  (translations do not change internal forces; the in-plane translation is
  the one unstable direction of the centrifugal potential).

Convergence is measured by the largest residual acceleration ``|R_i|/m_i``
relative to the largest centrifugal acceleration.  On the default sail it
reaches ~4e-6 in ~16 iterations (0.5 s); below that, Newton on the
non-smooth (wrinkle/slack) energy stalls at that level, whose forces are
~1e-8 N, so the model file asks for 1e-5 and ``plant.meta["equilibrium"]``
reports the value reached.

The reference is first stretched radially by ``prestretch`` (default 1e-6,
the order of the centrifugal strains at 1 rpm) so that the membranes and
tethers start taut rather than exactly at the slack limit, where their
tangent is zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ConvergenceError

__all__ = ["spinning_equilibrium", "EquilibriumInfo", "rotating_residual"]


@dataclass
class EquilibriumInfo:
    """How the relative equilibrium was found."""

    method: str
    iterations: int
    residual: float          # max |R| / max |centrifugal force|
    line_search_cuts: int
    tau_final: float
    omega: float


def rotating_residual(s, q, omega):
    """``R(q) = f_int(q) - Omega^2 M P q`` (mass centre assumed on the axis)."""
    f = s.internal_force(q)
    c = omega * omega * s.mass * q
    c[2::3] = 0.0
    return f - c


def _recentre(s, q):
    X = q.reshape(-1, 3)
    return (X - s.centre_of_mass(q)).reshape(-1)


def _rotate(v, w):
    """Rotate the rows of ``v`` by the rotation vector ``w`` (Rodrigues)."""
    th = float(np.linalg.norm(w))
    if th < 1e-300:
        return v
    k = w / th
    return (v * np.cos(th) + np.cross(k, v) * np.sin(th)
            + np.outer(v @ k, k) * (1 - np.cos(th)))


def _update(q, dq, rigid):
    """``q + dq`` with the rigid part of ``dq`` on the node set ``rigid`` applied exactly.

    The linearized rotation of a stiff cluster stretches its links to second
    order (a 1 deg turn of the hub by ``dq`` strains its penalty links by
    1.5e-4, thousands of newtons); fitting ``dq`` on the cluster by
    ``t + w x r`` and applying the rotation ``w`` exactly keeps the links at
    their strain while the hub turns.
    """
    qn = q + dq
    if rigid is None or len(rigid) < 3:
        return qn
    X = q.reshape(-1, 3)[rigid]
    D = dq.reshape(-1, 3)[rigid]
    c = X.mean(axis=0)
    r = X - c
    # least squares D_i = t + w x r_i = t - [r_i]x w
    A = np.zeros((3 * len(rigid), 6))
    A[:, :3] = np.tile(np.eye(3), (len(rigid), 1))
    for i, ri in enumerate(r):
        A[3 * i:3 * i + 3, 3:] = -np.array([[0, -ri[2], ri[1]], [ri[2], 0, -ri[0]],
                                             [-ri[1], ri[0], 0]])
    sol = np.linalg.lstsq(A, D.reshape(-1), rcond=None)[0]
    t, w = sol[:3], sol[3:]
    lin = t + np.cross(w, r)
    Xn = qn.reshape(-1, 3).copy()
    Xn[rigid] = c + t + _rotate(r, w) + (D - lin)
    return Xn.reshape(-1)


def spinning_equilibrium(s, omega, *, q0=None, fixed_radial=(), rigid=None, tol=1e-11, max_iter=300,
                         prestretch=1e-6, tau0=0.01, verbose=False):
    """Relative equilibrium of structure ``s`` spinning at ``omega`` (rad/s) about z.

    Parameters
    ----------
    s : Structure (3-D, free: no fixed supports)
    omega : float
    q0 : array, optional
        Start (default: the reference, prestretched radially).
    fixed_radial : sequence of int
        Nodes not prestretched (the rigid hub cluster).
    tol : float
        Convergence on ``max |R| / max |Omega^2 m r|``.

    Returns
    -------
    q : (ndof,) array, info : EquilibriumInfo
    """
    if q0 is None:
        X = s.X.copy()
        scale = np.full(s.nnodes, 1.0 + prestretch)
        scale[list(fixed_radial)] = 1.0
        X[:, :2] *= scale[:, None]
        q = X.reshape(-1)
    else:
        q = np.asarray(q0, dtype=float).copy()
    q = _recentre(s, q)
    Md = s.mass
    Pm = np.ones(s.ndof)
    Pm[2::3] = 0.0
    # merit: the largest residual acceleration relative to the largest centrifugal one
    aref = float(np.max(np.abs(omega * omega * Pm * q)))
    merit = lambda R: float(np.max(np.abs(R) / Md)) / aref  # noqa: E731
    R = rotating_residual(s, q, omega)
    r = merit(R)
    # Jacobian-only gauge terms (they change the Newton direction, never the fixed point):
    # the spin angle (tangential dof of one node) and the axial translation are free
    kg = float(np.max(Md)) * omega * omega * 1e2
    Xn = q.reshape(-1, 3)
    far = int(np.argmax(np.hypot(Xn[:, 0], Xn[:, 1])))
    ex, ey = Xn[far, 0], Xn[far, 1]
    t = np.array([-ey, ex]) / np.hypot(ex, ey)
    rows = [3 * far, 3 * far, 3 * far + 1, 3 * far + 1]
    cols = [3 * far, 3 * far + 1, 3 * far, 3 * far + 1]
    vals = [t[0] * t[0], t[0] * t[1], t[1] * t[0], t[1] * t[1]]
    gauge = sp.csc_matrix((np.array(vals) * kg * 1e2, (rows, cols)), shape=(s.ndof, s.ndof))
    tau = tau0 / omega
    tau_max = 1e6 / omega
    cuts = 0
    it = 0

    def potential(qq):
        X = qq.reshape(-1, 3)
        return s.strain_energy(qq) - 0.5 * omega * omega * float(
            s.node_mass @ (X[:, 0] ** 2 + X[:, 1] ** 2))

    V = potential(q)
    for it in range(1, max_iter + 1):
        if r <= tol:
            it -= 1
            break
        K = s.tangent(q)
        J = (K + gauge + sp.diags(Md / (tau * tau) - omega * omega * Md * Pm)).tocsc()
        try:
            dq = spla.spsolve(J, -R)
        except RuntimeError:
            dq = np.full(s.ndof, np.nan)
        slope = float(R @ dq)
        alpha, accepted = 1.0, False
        if np.all(np.isfinite(dq)) and slope < 0:
            for _ in range(30):
                qn = _recentre(s, _update(q, alpha * dq, rigid))
                Vn = potential(qn)
                if np.isfinite(Vn) and Vn <= V + 1e-4 * alpha * slope:
                    accepted = True
                    break
                alpha *= 0.5
        if not accepted:
            # no descent at all (round-off level): fall back to the residual test
            qn = _recentre(s, _update(q, dq, rigid)) if np.all(np.isfinite(dq)) else q
            Rn = rotating_residual(s, qn, omega)
            if merit(Rn) < r:
                q, R, r, V = qn, Rn, merit(Rn), potential(qn)
                continue
            tau = max(0.25 * tau, 1e-4 / omega)
            cuts += 1
            continue
        Rn = rotating_residual(s, qn, omega)
        rn = merit(Rn)
        tau = min(tau * 2.0, tau_max) if alpha == 1.0 else max(tau * 0.5, 1e-4 / omega)
        cuts += alpha < 1.0
        if verbose:
            print(f"  relax {it:3d}: residual {rn:.3e}  step {alpha:.3g}  tau {tau * omega:.3g}/omega")
        q, R, r, V = qn, Rn, rn, Vn
    if r > tol:
        raise ConvergenceError(
            f"spinning equilibrium at {omega:.6g} rad/s: no convergence in {max_iter} relaxation "
            f"iterations, relative residual {r:.3g} (tolerance {tol:g}); raise "
            f"equilibrium.max_iter or equilibrium.tol")
    return q, EquilibriumInfo("pseudo-transient continuation (implicit dynamic relaxation in the "
                              "rotating frame)", it, r, cuts, tau, omega)
