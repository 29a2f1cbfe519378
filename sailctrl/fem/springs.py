"""Penalty constraints: point masses fixed in space and pins joining two nodes.

Both are linear springs, ``W = k |x_a - x_b|^2 / 2`` (a pin: two nodes held
together, free to rotate relative to each other) or
``W = k |x_a - X_a|^2 / 2`` (a fixed node held at its reference position
``X_a``).  The energy is quadratic, so the midpoint force is the exact
discrete gradient; a pin is frame invariant and keeps momentum, a fixed
node is an external support.  Rigid links are stiff trusses
(:class:`~sailctrl.fem.truss.TrussGroup`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sp

__all__ = ["PenaltySprings"]


class PenaltySprings:
    """Fixed nodes and pins as linear penalty springs (vectorized).

    Parameters
    ----------
    dim, nnodes : int
    fixed : list of (node, stiffness, target)
        ``target`` is a dim-vector (the reference position).
    pins : list of (node_a, node_b, stiffness)
    labels_fixed, labels_pins : list of str, optional
    """

    def __init__(self, dim, nnodes, fixed=(), pins=(), labels_fixed=None, labels_pins=None):
        self.dim, self.nnodes = dim, nnodes
        self.fixed_nodes = np.array([f[0] for f in fixed], dtype=int)
        self.fixed_k = np.array([f[1] for f in fixed], dtype=float)
        self.fixed_target = np.array([f[2] for f in fixed], dtype=float).reshape(-1, dim)
        self.pin_a = np.array([p[0] for p in pins], dtype=int)
        self.pin_b = np.array([p[1] for p in pins], dtype=int)
        self.pin_k = np.array([p[2] for p in pins], dtype=float)
        self.labels_fixed = labels_fixed or [f"fixed[{i}]" for i in range(len(fixed))]
        self.labels_pins = labels_pins or [f"pin[{i}]" for i in range(len(pins))]
        n = nnodes * dim
        rows, cols, vals = [], [], []
        b = np.zeros(n)
        d = np.arange(dim)
        for node, k, X in zip(self.fixed_nodes, self.fixed_k, self.fixed_target):
            idx = node * dim + d
            rows += list(idx); cols += list(idx); vals += [k] * dim
            b[idx] += k * X
        for a, bb, k in zip(self.pin_a, self.pin_b, self.pin_k):
            ia, ib = a * dim + d, bb * dim + d
            rows += list(ia) + list(ib) + list(ia) + list(ib)
            cols += list(ia) + list(ib) + list(ib) + list(ia)
            vals += [k] * (2 * dim) + [-k] * (2 * dim)
        self.K = sp.csc_matrix((vals, (rows, cols)), shape=(n, n))
        self.b = b

    @property
    def count(self):
        return len(self.fixed_nodes) + len(self.pin_a)

    def energy(self, q):
        """Penalty energy at ``q`` (J), computed from differences (no cancellation)."""
        X = np.asarray(q).reshape(-1, self.dim)
        W = 0.0
        if len(self.fixed_nodes):
            r = X[self.fixed_nodes] - self.fixed_target
            W += 0.5 * float(np.sum(self.fixed_k * np.einsum("ei,ei->e", r, r)))
        if len(self.pin_a):
            r = X[self.pin_a] - X[self.pin_b]
            W += 0.5 * float(np.sum(self.pin_k * np.einsum("ei,ei->e", r, r)))
        return W

    def force(self, q):
        """Internal force ``K q - b`` (the gradient of :meth:`energy`).

        Computed from the spring elongations, not as ``K q - b``: with stiff
        penalties and absolute coordinates the latter loses digits to
        cancellation, which would bound the energy conservation of the
        integrator.
        """
        q = np.asarray(q, dtype=float)
        f = np.zeros(q.size)
        X = q.reshape(-1, self.dim)
        d = np.arange(self.dim)
        if len(self.fixed_nodes):
            F = self.fixed_k[:, None] * (X[self.fixed_nodes] - self.fixed_target)
            f += np.bincount((self.fixed_nodes[:, None] * self.dim + d).ravel(), F.ravel(),
                             minlength=q.size)
        if len(self.pin_a):
            F = self.pin_k[:, None] * (X[self.pin_a] - X[self.pin_b])
            f += np.bincount((self.pin_a[:, None] * self.dim + d).ravel(), F.ravel(),
                             minlength=q.size)
            f -= np.bincount((self.pin_b[:, None] * self.dim + d).ravel(), F.ravel(),
                             minlength=q.size)
        return f

    def casadi_force(self, q):
        """The same force as a CasADi expression of the column ``q``."""
        if self.count == 0:
            return ca.MX.zeros(q.shape[0]) if isinstance(q, ca.MX) else 0 * q
        return ca.mtimes(ca.DM(self.K), q) - ca.DM(self.b)
