"""The film frame's geometry: the Cayley-Gibbs-Rodrigues rotation of the film, its rigid
rotation fields, the Kabsch fit of a configuration to the equilibrium film, the film-frame
shapes of a basis and the checked second-order shapes of a quadratic manifold.

Used by :class:`~sailctrl.reduction.film_frame.FilmFrameModel` (split out of
:mod:`sailctrl.reduction.film_frame` in session 21, which re-exports these names) and by the
pipeline's stages.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ParameterError, ShapeError
from .kinetic import skew
from .manifold import mass_projected_out, mass_svd

__all__ = ["cayley", "cayley_rate_matrix", "film_frame_basis", "film_frame_fit",
           "film_reference", "film_rotation_fields"]


def cayley(g):
    """Rotation (film axes -> hub axes) of a Cayley-Gibbs-Rodrigues vector ``g`` (numpy or
    CasADi): ``((1 - g.g) I + 2 g g^T + 2 [g]x) / (1 + g.g)``; ``g = tan(angle / 2) axis``."""
    if isinstance(g, (ca.SX, ca.MX)):
        n = ca.dot(g, g)
        return ((1 - n) * ca.DM.eye(3) + 2 * ca.mtimes(g, g.T) + 2 * skew(g)) / (1 + n)
    g = np.asarray(g, dtype=float)
    n = g @ g
    return ((1 - n) * np.eye(3) + 2 * np.outer(g, g) + 2 * skew(g)) / (1 + n)


def cayley_rate_matrix(g):
    """``B(g)`` with ``omega_f = B(g) g_dot`` (film-axes angular velocity of ``cayley(g)``):
    ``2 (I - [g]x) / (1 + g.g)``."""
    if isinstance(g, (ca.SX, ca.MX)):
        return 2 * (ca.DM.eye(3) - skew(g)) / (1 + ca.dot(g, g))
    g = np.asarray(g, dtype=float)
    return 2 * (np.eye(3) - skew(g)) / (1 + g @ g)


def _cayley_vector(R):
    """Inverse of :func:`cayley`: ``vee(R - R^T) / (1 + tr R)``."""
    return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (1 + np.trace(R))


def film_rotation_fields(r, film, nnodes):
    """``(3 nnodes, 3)`` infinitesimal rotations ``e_a x r_i`` of the film nodes (0 elsewhere)."""
    F = np.zeros((nnodes, 3, 3))
    for a in range(3):
        e = np.zeros(3)
        e[a] = 1.0
        F[film, :, a] = np.cross(e, r[film])
    return F.reshape(-1, 3)


def film_frame_fit(rho, r, film, m_node, c):
    """Film rotation ``R_f`` and film-frame positions ``s = R_f^T (rho - c)`` of hub-frame
    positions ``rho`` (nnodes x 3): the mass-weighted Kabsch fit of the film nodes about
    their centroids to the equilibrium film ``r``."""
    w = m_node[film]
    P, Q = rho[film], r[film]
    cp, cq = w @ P / w.sum(), w @ Q / w.sum()
    H = ((P - cp) * w[:, None]).T @ (Q - cq)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    return R, (rho - c) @ R


def film_reference(rho_eq, hub, m_node):
    """``(film, c, r)``: the film's nodes (all but the hub's), their mass centre ``c`` at the
    equilibrium and the equilibrium film about it, ``r = rho_eq - c`` (zero on the hub)."""
    nn = len(m_node)
    film = np.setdiff1d(np.arange(nn), hub)
    c = m_node[film] @ rho_eq[film] / m_node[film].sum()
    r = rho_eq - c
    r[hub] = 0.0
    return film, c, r


def film_frame_basis(basis, r, film, m_node):
    """Film-frame shapes of a displacement basis: the film's rigid rotations (about ``c``)
    projected out, then mass-orthonormal (``Phi^T M Phi = I``); ShapeError when the columns
    are dependent after that (a column was a rigid rotation of the film)."""
    nn = len(m_node)
    mq = np.repeat(m_node, 3)
    F = film_rotation_fields(r, film, nn)
    Phi = mass_projected_out(basis, F, mq)
    sq = np.sqrt(mq)
    Q, rr = np.linalg.qr(sq[:, None] * Phi)
    d = np.abs(np.diag(rr))
    if d.size == 0 or np.any(d <= 1e-9 * max(d.max(), 1e-300)):
        raise ShapeError("basis: after removing the film's rigid rotations its columns are "
                         "linearly dependent (a column was a rigid rotation of the film?)")
    return np.where(sq[:, None] > 0, Q / np.where(sq > 0, sq, 1.0)[:, None], 0.0)


def _low_rank(P, mq, rtol=1e-10):
    """``(U, B)`` with ``P = U B`` to rounding: the mass-weighted SVD of ``P`` (ndof x p) cut
    at ``rtol`` of its largest singular value; ``U`` mass-orthonormal (ndof x rank)."""
    if P.shape[1] == 0:
        return P, np.zeros((0, 0))
    U, S, Vt = mass_svd(P, mq)
    rank = int(np.sum(S > rtol * S[0])) if S[0] > 0 else 0
    return U[:, :rank], S[:rank, None] * Vt[:rank]


def _checked_quadratic(quadratic, Phi, r, film, m_node):
    """The second-order shapes ``Psi2`` (ndof x k (k + 1) / 2) of a quadratic manifold, made
    mass-orthogonal to ``Phi`` and to the film's rigid rotations, hub rows zero; an empty
    ``(ndof, 0)`` array for ``None``."""
    ndof, k = Phi.shape
    if quadratic is None:
        return np.zeros((ndof, 0))
    P = np.asarray(quadratic, dtype=float)
    p = k * (k + 1) // 2
    if P.shape != (ndof, p):
        raise ShapeError(f"quadratic must have shape ({ndof}, {p}) (one column per product "
                         f"eta_j eta_l, j <= l, of the {k} shapes), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ParameterError("quadratic: non-finite entries")
    mq = np.repeat(m_node, 3)
    F = np.hstack([Phi, film_rotation_fields(r, film, len(m_node))])
    P = mass_projected_out(P, F, mq)
    P[np.repeat(~np.isin(np.arange(len(m_node)), film), 3)] = 0.0
    return P
