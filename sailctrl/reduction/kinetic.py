"""Kinetic-energy terms of the reduced sail models (hub frame and film frame).

One place for the inertia of a flexible body written on a linear basis, ``rho_i = r_i +
Phi_i eta`` about a frame origin: the numeric mass moments (:func:`mass_moments`), their
symbolic evaluation at ``eta`` (:func:`moment_terms`: polynomial in ``eta``, every
distinct monomial formed once), the film-frame model's mass matrix assembled from them
(:func:`film_mass_matrix`), and the Lagrange / Euler-Poincare right-hand sides and the
accelerations (:func:`lagrange_rhs`, :func:`state_equations`, :func:`spd_solve`).

Why the mass matrix is assembled and not differentiated (issue 5, the reduced model's
cost): the kinetic energy ``T`` is quadratic in the velocities, so its Hessian in them,
the mass matrix, is a sum of products of a few 3 x n velocity maps with the moments.
Taken by AD (the Jacobian of the gradient of ``T``) it was 10,400 of the default sail's
31,000 right-hand-side instructions; assembled, its share is a few thousand.  The two are
the same mathematics: ``tests/test_kinetic.py`` compares them at random states.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sp

__all__ = ["film_mass_matrix", "lagrange_rhs", "mass_moments", "moment_terms",
           "schur_solve", "skew", "spd_solve", "state_equations"]


def skew(v):
    """``[v]x`` (numpy or CasADi), so that ``skew(a) b = a x b``; a numpy ``(..., 3)`` array
    gives the ``(..., 3, 3)`` stack."""
    if isinstance(v, (ca.SX, ca.MX)):
        return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]),
                          ca.horzcat(-v[1], v[0], 0))
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def mass_moments(m, r, Phin):
    """Numeric moments of nodes ``m_i`` at ``r_i + Phi_i eta`` about the frame origin:
    ``(S0, S1, I0, I1, I2, A0, A1)`` (first and second moments, and the coupling
    ``sum m_i r_i x Phi_i`` in its constant and linear parts).

    Shapes: ``m (n,)``, ``r (n, 3)``, ``Phin (n, 3, k)``; ``S0 (3,)``, ``S1 (3, k)``,
    ``I0 (3, 3)``, ``I1 (k, 3, 3)``, ``I2 (k, k, 3, 3)``, ``A0 (3, k)``, ``A1 (k, 3, k)``."""
    S0 = m @ r
    S1 = np.einsum("i,idk->dk", m, Phin)
    I0 = np.einsum("i,id,ie->de", m, r, r)
    I1 = np.einsum("i,id,iek->kde", m, r, Phin)
    I2 = np.einsum("i,idk,iel->klde", m, Phin, Phin)
    skew_r = skew(r)
    A0 = np.einsum("i,ide,iek->dk", m, skew_r, Phin)
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1
    A1 = np.einsum("i,dfe,ifj,iek->jdk", m, eps, Phin, Phin)   # (a x b)_d = eps_dfe a_f b_e
    return S0, S1, I0, I1, I2, A0, A1


_SYM = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


def moment_terms(moments, eta):
    """Symbolic ``(J, A, S)`` of :func:`mass_moments` at ``eta``: the inertia about the
    origin, ``J = tr(Srr) I - Srr`` with ``Srr = sum m_i rho_i rho_i^T``; the coupling
    ``A = sum m_i rho_i x Phi_i`` (3 x k; the relative angular momentum is ``A eta_dot``);
    the first moment ``S = S0 + S1 eta`` (its rate is ``S1 eta_dot``).

    ``Srr``'s six distinct entries are polynomials of degree two in ``eta``: each distinct
    monomial ``eta_j eta_l`` with a non-zero coefficient is formed once, and the entries are
    sparse products with the coefficients (a basis with node-local columns, such as the
    identity of :func:`~sailctrl.reduction.floating.relative_equilibrium`, keeps few)."""
    S0, S1, I0, I1, I2, A0, A1 = moments
    k = S1.shape[1]
    c1 = np.stack([(I1[:, d, e] + I1[:, e, d]) for d, e in _SYM])           # 6 x k
    ju, lu = np.triu_indices(k)
    I2s = I2 + np.transpose(I2, (1, 0, 2, 3))
    c2 = np.stack([np.where(ju == lu, I2[ju, lu, d, e], I2s[ju, lu, d, e]) for d, e in _SYM])
    keep = np.flatnonzero(np.any(c2 != 0, axis=0))
    mono = ca.vertcat(*[eta[int(ju[p])] * eta[int(lu[p])] for p in keep]) if keep.size \
        else ca.SX(0, 1)
    ent = ca.DM([I0[d, e] for d, e in _SYM]) + ca.mtimes(ca.DM(sp.csc_matrix(c1)), eta)
    if keep.size:
        ent = ent + ca.mtimes(ca.DM(sp.csc_matrix(c2[:, keep])), mono)
    Srr = ca.vertcat(ca.horzcat(ent[0], ent[1], ent[2]), ca.horzcat(ent[1], ent[3], ent[4]),
                     ca.horzcat(ent[2], ent[4], ent[5]))
    J = (ent[0] + ent[3] + ent[5]) * ca.DM.eye(3) - Srr
    # vec(A) (column-major 3 x k) = vec(A0) + G eta, G[(d, c), j] = A1[j, d, c]
    G = np.transpose(A1, (2, 1, 0)).reshape(3 * k, k)
    A = ca.reshape(ca.DM(A0.reshape(-1, order="F")) + ca.mtimes(ca.DM(sp.csc_matrix(G)), eta),
                   3, k)
    S = ca.DM(S0) + ca.mtimes(ca.DM(sp.csc_matrix(S1)), eta)
    return J, A, S


def film_mass_matrix(J_hub, Jf, Af, Sf, S1, Mee, Mf, Mt, c, S_tot, Rf, B):
    """Mass matrix of the film-frame model (see :func:`_film_mass_terms`) with its
    ``eta_dot`` block as the numeric constant it is: ``Mee - S1^T S1 / Mt`` (the shapes'
    modal mass less their share of the frame origin's motion; ``R_f`` is orthogonal).
    Returns ``(M, D)``: ``M`` ``(6 + k, 6 + k)`` SX, ``D`` its constant block (numpy)."""
    M = _film_mass_terms(J_hub, Jf, Af, Sf, S1, Mee, Mf, Mt, c, S_tot, Rf, B)
    if _symbolic(S1) or _symbolic(Mee):
        return M, None          # a quadratic manifold: the shapes' block depends on eta
    D = np.asarray(Mee, dtype=float) - S1.T @ S1 / Mt
    return ca.blockcat(M[:6, :6], M[:6, 6:], M[6:, :6], ca.DM(D)), D


def _film_mass_terms(J_hub, Jf, Af, Sf, S1, Mee, Mf, Mt, c, S_tot, Rf, B):
    """Mass matrix of the film-frame model in its velocities ``v = [omega, g_dot, eta_dot]``.

    The kinetic energy (:class:`~sailctrl.reduction.film_frame.FilmFrameModel`) is, with
    the film's angular velocity ``Om = L v``, the frame origin's velocity in film axes
    ``a = Ca v``, the shapes' rate ``eta_dot = E v``, the first moment's rate ``s = Se v``
    and the linear momentum relative to the hub frame's origin ``corr = Kc v``::

        T = omega J_hub omega / 2 + Om Jf Om / 2 + Om Af eta_dot + eta_dot Mee eta_dot / 2
            + Mf |a|^2 / 2 + a . (Om x Sf) + a . s - |corr|^2 / (2 Mt),
        L = [Rf^T, B, 0],  Ca = [-Rf^T [c]x, 0, 0],  Se = [0, 0, S1],
        Kc = [-[S_tot]x, -Rf [Sf]x B, Rf S1],

    so its Hessian in ``v`` is the sum of the products below (``(n, n)`` SX, n = 6 + k).
    ``S1`` and ``Mee`` may be symbolic (a quadratic manifold's ``S1 dq/deta`` and
    ``dq/deta^T Mee dq/deta``, :mod:`sailctrl.reduction.manifold`).
    """
    k = S1.shape[1]
    Z3k = ca.SX(3, k)
    Z33 = ca.SX(3, 3)
    S1d = S1 if _symbolic(S1) else ca.DM(S1)
    L = ca.horzcat(Rf.T, B, Z3k)
    Ca = ca.horzcat(-ca.mtimes(Rf.T, ca.DM(skew(c))), Z33, Z3k)
    Se = ca.horzcat(Z33, Z33, S1d)
    RS1 = ca.mtimes(Rf, S1d)
    Kc = ca.horzcat(-skew(S_tot), -ca.mtimes(Rf, ca.mtimes(skew(Sf), B)), RS1)
    LA = ca.mtimes(L.T, Af)                                  # n x k
    cross_a = ca.mtimes(Ca.T, ca.mtimes(-skew(Sf), L)) + ca.mtimes(Ca.T, Se)
    Mv = (ca.diagcat(ca.DM(J_hub), ca.SX(3 + k, 3 + k))
          + ca.mtimes(L.T, ca.mtimes(Jf, L))
          + ca.horzcat(ca.SX(6 + k, 6), LA) + ca.vertcat(ca.SX(6, 6 + k), LA.T)
          + ca.diagcat(ca.SX(6, 6), Mee if _symbolic(Mee) else ca.DM(Mee))
          + Mf * ca.mtimes(Ca.T, Ca) + cross_a + cross_a.T
          - ca.mtimes(Kc.T, Kc) / Mt)
    return Mv


def _symbolic(a):
    return isinstance(a, (ca.SX, ca.MX))


def lagrange_rhs(T, om, q, qd, p_om, p_q, tau, Q):
    """Right-hand sides of the Euler-Poincare (rotation) and Lagrange (flexible) equations,
    ``d p_om/dt + om x p_om = tau`` and ``d p_q/dt - dT/dq = Q``, less the acceleration terms:
    ``(tau - om x p_om - (dp_om/dq) qd, Q + dT/dq - (dp_q/dq) qd)``; the products with ``qd``
    by forward-mode directional derivatives (no Jacobian is formed)."""
    rhs_om = tau - ca.cross(om, p_om) - ca.jtimes(p_om, q, qd)
    rhs_q = Q + ca.gradient(T, q) - ca.jtimes(p_q, q, qd)
    return rhs_om, rhs_q


def state_equations(qa, om, q, qd, rhs_om, rhs_q, mass, const_block=None):
    """``(z, z_dot)`` of the reduced sail models, ``z = [quaternion, omega, q, q_dot]``: the
    accelerations from the mass matrix in the velocities ``(omega, q_dot)`` and the
    right-hand sides of :func:`lagrange_rhs`, the quaternion's kinematics from ``omega``.
    ``const_block``: the numeric trailing block of ``mass`` when it is constant
    (:func:`schur_solve`; Cholesky of the whole matrix otherwise)."""
    b = ca.vertcat(rhs_om, rhs_q)
    if const_block is not None and np.asarray(const_block).size:
        n1 = mass.size1() - np.asarray(const_block).shape[0]
        acc = schur_solve(mass[:n1, :n1], mass[n1:, :n1], np.linalg.inv(const_block), b)
    else:
        acc = spd_solve(mass, b)
    w0, v = qa[0], qa[1:]
    qdot = 0.5 * ca.vertcat(-ca.dot(v, om), w0 * om + ca.cross(v, om))
    return ca.vertcat(qa, om, q, qd), ca.vertcat(qdot, acc[:3], qd, acc[3:])


def schur_solve(P, C, D_inv, b):
    """``[[P, C^T], [C, D]]^-1 b`` for a symmetric positive definite matrix whose trailing
    block ``D`` is constant (``D_inv`` its numeric inverse): ``G = D^-1 C``, the Schur
    complement ``S = P - C^T G`` by Cholesky, ``x_2 = D^-1 b_2 - G x_1``.  On the film-frame
    models ``P`` is 6 x 6 (hub and film rotations) and ``D`` the shapes' k x k block: the
    sequential part (the factorization) is 6 long instead of 6 + k."""
    n1 = P.size1()
    b1, b2 = b[:n1], b[n1:]
    Di = ca.DM(D_inv)
    G = ca.mtimes(Di, C)
    S = P - ca.mtimes(C.T, G)
    x1 = spd_solve(S, b1 - ca.mtimes(G.T, b2))
    return ca.vertcat(x1, ca.mtimes(Di, b2) - ca.mtimes(G, x1))


def spd_solve(A, b):
    """``A^-1 b`` for a symmetric positive definite symbolic ``A`` (SX) by an unrolled
    Cholesky factorization (n^3/6 operations; CasADi's generic SX solve is a QR, about 5x
    more code); the n reciprocals of the diagonal are formed once (n divisions, not n^2)."""
    n = A.size1()
    L = [[None] * n for _ in range(n)]
    inv = [None] * n
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k]
        inv[j] = 1 / ca.sqrt(s)
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s * inv[j]
    y = [None] * n
    for i in range(n):
        s = b[i]
        for k in range(i):
            s = s - L[i][k] * y[k]
        y[i] = s * inv[i]
    x = [None] * n
    for i in reversed(range(n)):
        s = y[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * x[k]
        x[i] = s * inv[i]
    return ca.vertcat(*x)
