"""Structure-preserving projection of mechanical systems (Lall, Krysl & Marsden 2003).

For a first-order mechanical system with state ``x = [q, v]`` (``q' = v``,
``M v' = F(q, v, u)``, ``M`` constant, e.g. lumped masses), projecting the
configuration only, ``q = q_eq + Phi r``, and reducing the Lagrangian gives
the second-order reduced model::

    (Phi^T M Phi) r'' = Phi^T F(q_eq + Phi r, Phi r', u)

It is the Petrov-Galerkin projection of the first-order system with the
block bases ``V = diag(Phi, Phi)`` and ``W = diag(Psi, Psi)``,
``Psi = M Phi (Phi^T M Phi)^{-1}``: the reduced state is ``z = [r, r']``,
``z[:k]' = z[k:]`` holds exactly, and the reduced kinetic energy is
``r'^T (Phi^T M Phi) r' / 2``.
"""

from __future__ import annotations

import numpy as np

from ..errors import ShapeError
from ..systems import as_symbolic
from .projection import _basis, petrov_galerkin_projection

__all__ = ["mechanical_projection"]


def mechanical_projection(sys, basis, mass=None, x_eq=None, u_eq=None, *, name=None):
    """Second-order (Lagrangian) reduction of a system with state ``[q, v]``.

    Parameters
    ----------
    sys : SymbolicSystem or control.StateSpace
        States ``x = [q (nq), v (nq)]`` with ``q' = v``.
    basis : array_like (nq, k)
        Configuration basis ``Phi`` (columns; need not be orthonormal).
    mass : array_like (nq, nq) or (nq,), optional
        Constant mass matrix, or the lumped masses (default identity, the
        plain Galerkin projection of positions and velocities).
    x_eq, u_eq : array_like, optional
        Offset (default ``sys.x_eq``); its velocity part should be zero.

    Returns
    -------
    ReducedModel
        ``method="mechanical"``; its state ``z = [r, r']`` (labels ``z1..z2k``:
        the first ``k`` are ``r``, the last ``k`` their rates).

    Examples
    --------
    >>> import numpy as np, control as ct
    >>> M, K = np.diag([1.0, 2.0]), np.array([[2.0, -1.0], [-1.0, 1.0]])
    >>> A = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(M, K), np.zeros((2, 2))]])
    >>> sys = ct.ss(A, np.zeros((4, 1)), np.eye(4)[:1], 0)
    >>> rom = mechanical_projection(sys, [[1.0], [1.0]], mass=[1.0, 2.0])
    >>> Ar = rom.linearize_matrices()[0]
    >>> float(Ar[0, 1]), float(Ar[1, 0])   # r' = dr,  3 dr' = -(1 - 1 + 1) r
    (1.0, -0.3333333333333333)
    """
    full = as_symbolic(sys, required=True)
    n = full.nstates
    if n % 2:
        raise ShapeError(f"sys must have an even number of states [q, v], got {n}")
    nq = n // 2
    Phi = _basis(basis, nq, "basis")
    k = Phi.shape[1]
    if mass is None:
        M = np.eye(nq)
    else:
        M = np.asarray(mass, dtype=float)
        if M.shape == (nq,):
            M = np.diag(M)
        if M.shape != (nq, nq):
            raise ShapeError(f"mass must have shape ({nq},) or ({nq}, {nq}), got {np.shape(mass)}")
    G = Phi.T @ M @ Phi
    if np.linalg.cond(G) > 1e12:
        raise ShapeError(f"basis columns must be independent in the mass inner product; "
                         f"cond(Phi^T M Phi) = {np.linalg.cond(G):.3g}")
    Psi = np.linalg.solve(G.T, (M @ Phi).T).T  # M Phi G^{-1}
    Z = np.zeros((nq, k))
    V = np.block([[Phi, Z], [Z, Phi]])
    W = np.block([[Psi, Z], [Z, Psi]])
    return petrov_galerkin_projection(sys, V, W, x_eq, u_eq, method="mechanical", name=name,
                                      meta={"reduced_mass": G.tolist()})
