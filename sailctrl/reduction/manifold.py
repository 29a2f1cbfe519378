"""Quadratic manifolds for the film-frame reduced models.

Why (issue 5, sessions 17-19): a linear basis moves every film node along a straight line,
``s = r + Phi eta``.  The film's out-of-plane motion shortens it in its plane at second
order (a node held by a taut tether swings on a sphere about the anchor, so it moves
inward by ``w^2 / (2 L)``); on a linear basis it cannot, so whatever is evaluated exactly on
the basis -- the center tethers' kernel, the membrane's quartic -- is stretched at second
order and the model's nutation stiffens with amplitude far beyond the plant's.  A quadratic
manifold adds the second-order motion as a function of the shapes' coordinates::

    s_i = r_i + Phi_i eta + Psi_i q(eta),   q(eta) = (eta_j eta_l, j <= l),

with ``Psi`` (``ndof x k (k + 1) / 2``) mass-orthogonal to ``Phi`` and to the film's rigid
rotations, so ``eta = W^T (s - r)`` still holds exactly and the film frame stays the same.

:func:`quadratic_monomials` is ``q`` (numpy and CasADi, ``np.triu_indices`` order);
:func:`fit_quadratic_manifold` fits ``Psi`` to training runs that come in ``+-`` pairs (the
same input with both signs): the pair's even part ``(d+ + d-) / 2`` holds only the
even orders of the response, and its part outside ``Phi`` is regressed on ``q`` of the odd
part's coordinates ``(eta+ - eta-) / 2`` (linear least squares, one solve per snapshot set).

Measured (session 20, README "A quadratic manifold"; in-plane, ridge 1e-2, rank 2): on the
default sail the model follows the plant's nutation backbone to 0.1 N m and 1 deg (frequency
within 0.36 %) and its hub-rate error falls 2-4x from 0.02 N m and 0.5 deg on, but doubles at
0.01 N m (0.9 -> 1.9 %); on the taut sail the linearized tethers stay better.  The fit moves
with its details (ridge, the order of the in-plane cut), so it is an option
(``reduction.manifold = "quadratic"``), not a default.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ParameterError, ShapeError

__all__ = ["DEFAULT_RANK", "DEFAULT_RIDGE", "fit_quadratic_manifold", "mass_projected_out",
           "mass_svd", "quadratic_monomials", "quadratic_jacobian"]

#: Default Tikhonov weight of :func:`fit_quadratic_manifold` (see README "A quadratic manifold").
DEFAULT_RIDGE = 1e-2
#: Default number of second-order shapes the reduction keeps (README "A quadratic manifold").
DEFAULT_RANK = 2


def quadratic_monomials(eta):
    """``q(eta)``: the ``k (k + 1) / 2`` products ``eta_j eta_l`` (``j <= l``, the order of
    ``np.triu_indices(k)``); ``eta`` a CasADi column or a numpy array (last axis ``k``)."""
    if isinstance(eta, (ca.SX, ca.MX)):
        k = eta.size1()
        ju, lu = np.triu_indices(k)
        return ca.vertcat(*[eta[int(j)] * eta[int(l)] for j, l in zip(ju, lu)])
    eta = np.asarray(eta, dtype=float)
    ju, lu = np.triu_indices(eta.shape[-1])
    return eta[..., ju] * eta[..., lu]


def quadratic_jacobian(eta):
    """``dq/deta`` (``k (k + 1) / 2 x k``) of :func:`quadratic_monomials` at a numpy ``eta``."""
    eta = np.asarray(eta, dtype=float)
    k = eta.size
    ju, lu = np.triu_indices(k)
    J = np.zeros((ju.size, k))
    rows = np.arange(ju.size)
    np.add.at(J, (rows, ju), eta[lu])
    np.add.at(J, (rows, lu), eta[ju])
    return J


def mass_projected_out(P, F, mq):
    """``P`` less its projection on the columns of ``F`` in the mass inner product
    (``mq`` the masses per degree of freedom)."""
    G = F.T @ (mq[:, None] * F)
    return P - F @ np.linalg.solve(G, F.T @ (mq[:, None] * P))


def mass_svd(P, mq):
    """``(U, s, Vt)`` with ``P = U diag(s) Vt``: the SVD of ``sqrt(M) P``, ``U`` taken back
    to displacements (mass-orthonormal columns; zero on massless rows)."""
    sq = np.sqrt(mq)
    Us, s, Vt = np.linalg.svd(sq[:, None] * P, full_matrices=False)
    return np.where(sq[:, None] > 0, Us / np.where(sq > 0, sq, 1.0)[:, None], 0.0), s, Vt


def fit_quadratic_manifold(pairs, Phi, mq, rotations=None, ridge=DEFAULT_RIDGE, normal=None,
                           rank=None):
    """Second-order shapes ``Psi`` of a quadratic manifold from ``+-`` pairs of runs.

    Parameters
    ----------
    pairs : sequence of (ndarray, ndarray)
        Film-frame displacement snapshots ``(d+, d-)`` of runs whose inputs differ only in
        sign, each ``(S_i, ndof)`` with equal sample times.
    Phi : ndarray (ndof, k)
        The first-order shapes, mass-orthonormal (``Phi^T M Phi = I``).
    mq : ndarray (ndof,)
        Nodal masses per degree of freedom (the mass inner product).
    rotations : ndarray (ndof, 3), optional
        Fields ``Psi`` must be mass-orthogonal to besides ``Phi`` (the film's rigid rotations).
    ridge : float
        Tikhonov weight relative to the largest eigenvalue of the monomials' Gram matrix
        (default :data:`DEFAULT_RIDGE`).  It shrinks the coefficients of the products the
        training runs hardly excite, whose fit is the noise of the dynamic (not slaved) part
        of the even response.
    normal : array_like (3,), optional
        Keep only the in-plane part of ``Psi``: projected, then each node's component along
        ``normal`` removed, then projected again (what the projections put back along
        ``normal`` stays).  The film's second-order kinematics -- the shortening of a
        deflected film -- is in its plane, while the even response's out-of-plane part is
        dynamic.
    rank : int, optional
        Keep the ``rank`` leading directions of ``Psi`` (mass-weighted SVD): the model's
        kinetic terms then carry ``k + rank`` coordinates instead of ``k (k + 3) / 2``.

    Returns
    -------
    Psi : ndarray (ndof, k (k + 1) / 2)
    info : dict
        ``explained`` (fraction of the even parts' mass-weighted energy outside ``Phi`` that
        ``Psi q`` reproduces), ``even_to_odd`` (rms even part over rms odd part),
        ``snapshots``, ``singular_values`` (of the mass-weighted ``Psi`` before any
        truncation, over the largest), ``rank``.
    """
    Phi = np.asarray(Phi, dtype=float)
    mq = np.asarray(mq, dtype=float)
    if Phi.ndim != 2 or mq.shape != (Phi.shape[0],):
        raise ShapeError(f"Phi must be (ndof, k) and mq (ndof,), got {Phi.shape} and {mq.shape}")
    if not pairs:
        raise ParameterError("pairs: at least one (+, -) pair of runs is needed")
    if not ridge >= 0:
        raise ParameterError(f"ridge must be >= 0, got {ridge!r}")
    if normal is not None:
        nv = np.asarray(normal, dtype=float)
        if nv.shape != (3,) or not np.linalg.norm(nv) > 0:
            raise ShapeError(f"normal must be a non-zero 3-vector, got {normal!r}")
        nv = nv / np.linalg.norm(nv)
    p = Phi.shape[1] * (Phi.shape[1] + 1) // 2
    if rank is not None and not (isinstance(rank, (int, np.integer)) and 1 <= rank <= p):
        raise ParameterError(f"rank must be an integer in [1, {p}], got {rank!r}")
    E, Q, odd_e = [], [], 0.0
    for n, (dp, dm) in enumerate(pairs):
        dp, dm = np.asarray(dp, dtype=float), np.asarray(dm, dtype=float)
        if dp.shape != dm.shape or dp.ndim != 2 or dp.shape[1] != Phi.shape[0]:
            raise ShapeError(f"pairs[{n}]: both runs must be (S, {Phi.shape[0]}), got "
                             f"{dp.shape} and {dm.shape}")
        odd, even = (dp - dm) / 2, (dp + dm) / 2
        eta = odd @ (mq[:, None] * Phi)
        E.append(even - (even @ (mq[:, None] * Phi)) @ Phi.T)
        Q.append(quadratic_monomials(eta))
        odd_e += float(np.sum(mq * odd ** 2))
    E, Q = np.vstack(E), np.vstack(Q)
    G = Q.T @ Q
    lam = ridge * max(np.linalg.eigvalsh(G).max(), 1e-300)
    Psi = np.linalg.solve(G + lam * np.eye(G.shape[0]), Q.T @ E).T
    F = Phi if rotations is None else np.hstack([Phi, np.asarray(rotations, dtype=float)])
    if normal is not None:
        Psi = mass_projected_out(Psi, F, mq)
        P3 = Psi.reshape(-1, 3, Psi.shape[1])
        Psi = (P3 - nv[None, :, None] * np.einsum("d,ndp->np", nv, P3)[:, None, :]).reshape(
            Psi.shape)
    Psi = mass_projected_out(Psi, F, mq)
    U, S, Vt = mass_svd(Psi, mq)
    if rank is not None:
        Psi = (U[:, :rank] * S[:rank]) @ Vt[:rank]
    res = E - Q @ Psi.T
    e_even = float(np.sum(mq * E ** 2))
    info = {"explained": 1.0 - float(np.sum(mq * res ** 2)) / e_even if e_even > 0 else 0.0,
            "even_to_odd": float(np.sqrt(e_even / odd_e)) if odd_e > 0 else 0.0,
            "snapshots": int(E.shape[0]),
            "singular_values": (S / S[0]).tolist() if S.size and S[0] > 0 else [],
            "rank": int(p if rank is None else rank)}
    return Psi, info
