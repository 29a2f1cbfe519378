"""Truss and cable elements (two nodes, Green strain, axial stiffness EA).

Strain ``e = (l^2 - L0^2) / (2 L0^2)``; energy ``W = EA L0 e^2 / 2`` (a
cable: ``W = EA L0 max(e, 0)^2 / 2``, nothing while ``l < L0``); second
Piola-Kirchhoff-type axial stress resultant ``S = dW/de = EA L0 e`` (the
true axial force is ``S l / L0^2``).  Damping ``c`` (N s/m along the
element) acts on the strain rate, ``S_d = c L0^2 edot`` (for small strain
the force ``c ldot``), for a cable only while taut.

Rigid links (penalty constraints and rigid clusters) are trusses of large
``EA``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .backend import CASADI, NUMPY
from .base import ElementGroup

__all__ = ["Truss", "Cable", "TrussGroup", "truss_strain", "truss_energy", "truss_stress",
           "truss_tangent", "truss_force"]

# regime codes
TAUT, SLACK = 0, 1


# -- the kernel, written once (B = NUMPY or CASADI) -------------------------------------
def truss_strain(xi, xj, L0sq):
    """Green strain of the element from the coordinate components of its nodes."""
    d = [b - a for a, b in zip(xi, xj)]
    l2 = 0
    for c in d:
        l2 = l2 + c * c
    return (l2 - L0sq) / (2.0 * L0sq), d


def _slack(B, e, cable):
    return B.logical_and(cable > 0.5, e <= 0)


def truss_energy(B, e, k, cable):
    """``W = k e^2 / 2`` with ``k = EA L0`` (zero for a slack cable)."""
    return B.where(_slack(B, e, cable), 0.0, 0.5 * k * e * e)


def truss_stress(B, e, k, cable):
    """``S = dW/de``."""
    return B.where(_slack(B, e, cable), 0.0, k * e)


def truss_tangent(B, e, k, cable):
    """``D = d2W/de2``."""
    return B.where(_slack(B, e, cable), 0.0, k + 0.0 * e)


def truss_damping(B, e, c, cable):
    """Strain-rate damping coefficient (``S_d = c edot``), off for a slack cable."""
    return B.where(_slack(B, e, cable), 0.0, c + 0.0 * e)


def truss_force(B, xi, xj, vi, vj, L0sq, k, cable, c):
    """Nodal forces ``(fi, fj)`` (component lists) of one or many elements."""
    e, d = truss_strain(xi, xj, L0sq)
    edot = 0
    for dc, a, b in zip(d, vi, vj):
        edot = edot + dc * (b - a)
    edot = edot / L0sq
    S = truss_stress(B, e, k, cable) + truss_damping(B, e, c, cable) * edot
    fj = [S * dc / L0sq for dc in d]
    fi = [-f for f in fj]
    return fi, fj


class TrussGroup(ElementGroup):
    """All trusses, cables and rigid links of a structure (vectorized).

    Parameters
    ----------
    conn : (nel, 2) int array
    dim : int
    X : (nnodes, dim) array
        Reference nodal positions (for default rest lengths).
    EA : array_like
        Axial stiffness, N.
    rest_length : array_like or None
        Rest length ``L0`` (m); NaN or None entries take the reference distance.
    cable : array_like of bool
        Tension-only elements.
    damping : array_like
        Damping along the element, N s/m.
    mass_per_length : array_like
        Mass per unit rest length, kg/m, lumped half to each node.
    """

    name = "truss"
    nnode = 2
    nstrain = 1
    quadratic_regimes = (TAUT, SLACK)
    regime_names = {TAUT: "taut", SLACK: "slack"}

    def __init__(self, conn, dim, X, EA, rest_length=None, cable=False, damping=0.0,
                 mass_per_length=0.0, labels=None, name="truss"):
        self.name = name
        super().__init__(conn, dim, labels)
        n = self.nel
        X = np.asarray(X, dtype=float)
        d = X[self.conn[:, 1]] - X[self.conn[:, 0]]
        l2 = np.einsum("ei,ei->e", d, d)
        L0 = np.full(n, np.nan) if rest_length is None else np.broadcast_to(
            np.asarray(rest_length, dtype=float), (n,)).copy()
        L0sq = np.where(np.isnan(L0), l2, L0 ** 2)  # exactly l2: zero strain at reference
        self.L0sq = L0sq
        self.L0 = np.sqrt(L0sq)
        self.EA = np.broadcast_to(np.asarray(EA, dtype=float), (n,)).copy()
        self.k = self.EA * self.L0
        self.cable = np.broadcast_to(np.asarray(cable, dtype=float), (n,)).copy()
        self.c = np.broadcast_to(np.asarray(damping, dtype=float), (n,)) * L0sq
        self.mpl = np.broadcast_to(np.asarray(mass_per_length, dtype=float), (n,)).copy()
        self._hess = None

    # -- strain space ---------------------------------------------------------------
    def _split(self, Xe):
        return ([Xe[:, 0, i] for i in range(self.dim)], [Xe[:, 1, i] for i in range(self.dim)])

    def strain(self, Xe):
        xi, xj = self._split(Xe)
        e, _ = truss_strain(xi, xj, self.L0sq)
        return e[:, None]

    def strain_grad(self, Xe):
        d = (Xe[:, 1, :] - Xe[:, 0, :]) / self.L0sq[:, None]
        return np.concatenate([-d, d], axis=1)[:, None, :]

    def strain_hess(self):
        if self._hess is None:
            I = np.eye(self.dim)
            P = np.block([[I, -I], [-I, I]])
            self._hess = (P[None, None] / self.L0sq[:, None, None, None])
        return self._hess

    def _p(self, idx):
        return (self.k, self.cable) if idx is None else (self.k[idx], self.cable[idx])

    def energy(self, E, idx=None):
        return truss_energy(NUMPY, E[:, 0], *self._p(idx))

    def stress(self, E, idx=None):
        return truss_stress(NUMPY, E[:, 0], *self._p(idx))[:, None]

    def tangent(self, E, idx=None):
        return truss_tangent(NUMPY, E[:, 0], *self._p(idx))[:, None, None]

    def regime(self, E, idx=None):
        cable = self._p(idx)[1]
        return np.where((cable > 0.5) & (E[:, 0] <= 0), SLACK, TAUT)

    def damping(self, E):
        if not np.any(self.c):
            return None
        return truss_damping(NUMPY, E[:, 0], self.c, self.cable)[:, None]

    def extra_mass(self, nnodes):
        m = 0.5 * self.mpl * self.L0
        return np.bincount(self.conn.ravel(), np.repeat(m, 2), minlength=nnodes)

    def emm_terms(self, q0, q1, h, with_damping=True, cache=None):
        """Fast two-node specialisation of :meth:`ElementGroup.emm_terms` (same results).

        One strain per element: the algorithmic stress is ``S(em)`` on a
        smooth piece and ``(W1 - W0)/(e1 - e0)`` for a cable crossing the
        slack limit; ``dS/de1`` is ``D/2`` or ``(S1 - S_alg)/(e1 - e0)``.
        """
        if cache is None:
            cache = {}
        L0sq, k, cab = self.L0sq, self.k, self.cable > 0.5
        X1 = np.asarray(q1).reshape(-1, self.dim)
        if "d0" not in cache:
            X0 = np.asarray(q0).reshape(-1, self.dim)
            d0 = X0[self.conn[:, 1]] - X0[self.conn[:, 0]]
            e0 = (np.einsum("ei,ei->e", d0, d0) - L0sq) / (2.0 * L0sq)
            r0 = np.where(cab & (e0 <= 0), SLACK, TAUT)
            cache.update(d0=d0, e0=e0, r0=r0, W0=np.where(r0 == SLACK, 0.0, 0.5 * k * e0 * e0))
        d0, e0, r0, W0 = cache["d0"], cache["e0"], cache["r0"], cache["W0"]
        d1 = X1[self.conn[:, 1]] - X1[self.conn[:, 0]]
        e1 = (np.einsum("ei,ei->e", d1, d1) - L0sq) / (2.0 * L0sq)
        r1 = np.where(cab & (e1 <= 0), SLACK, TAUT)
        em = 0.5 * (e0 + e1)
        slack_m = cab & (em <= 0)
        S = np.where(slack_m, 0.0, k * em)
        dS = np.where(slack_m, 0.0, 0.5 * k)
        de = e1 - e0
        cross = (r0 != r1) & (de * de > 1e-16 * (e0 * e0 + e1 * e1) + 1e-300)
        if np.any(cross):
            W1 = np.where(r1 == SLACK, 0.0, 0.5 * k * e1 * e1)
            S1 = np.where(r1 == SLACK, 0.0, k * e1)
            with np.errstate(divide="ignore", invalid="ignore"):
                Sg = (W1 - W0) / de
                dSg = (S1 - Sg) / de
            S = np.where(cross, Sg, S)
            dS = np.where(cross, dSg, dS)
        if with_damping and np.any(self.c):
            c = np.where(r0 == SLACK, 0.0, self.c)     # on/off as at the step's start
            S = S + c * de / h
            dS = dS + c / h
        dm = 0.5 * (d0 + d1)
        fj = (S / L0sq)[:, None] * dm
        fe = np.concatenate([-fj, fj], axis=1)

        def tangents():
            I = np.eye(self.dim)
            blk = (0.5 * S / L0sq)[:, None, None] * I + (dS / (L0sq * L0sq))[:, None, None] * (
                dm[:, :, None] * d1[:, None, :])
            Ke = np.empty((self.nel, 2 * self.dim, 2 * self.dim))
            n = self.dim
            Ke[:, :n, :n] = blk
            Ke[:, n:, n:] = blk
            Ke[:, :n, n:] = -blk
            Ke[:, n:, :n] = -blk
            return Ke

        return fe, tangents, {"regime0": r0, "regime1": r1, "gonzalez": cross}

    def axial_force(self, q):
        """True axial force (N, tension positive) of every element at ``q``."""
        Xe = self.gather(q)
        E = self.strain(Xe)
        l = np.linalg.norm(Xe[:, 1] - Xe[:, 0], axis=1)
        return self.stress(E)[:, 0] * l / self.L0sq

    # -- symbolic --------------------------------------------------------------------
    def parameters(self):
        return np.vstack([self.L0sq, self.k, self.cable, self.c])

    def casadi_function(self):
        dim = self.dim
        xe = ca.SX.sym("xe", 2 * dim)
        ve = ca.SX.sym("ve", 2 * dim)
        p = ca.SX.sym("p", 4)
        fi, fj = truss_force(CASADI, [xe[i] for i in range(dim)], [xe[dim + i] for i in range(dim)],
                             [ve[i] for i in range(dim)], [ve[dim + i] for i in range(dim)],
                             p[0], p[1], p[2], p[3])
        return ca.Function(f"{self.name}_force", [xe, ve, p], [ca.vertcat(*fi, *fj)],
                           ["xe", "ve", "p"], ["fe"])


def Truss(conn, dim, X, EA, **kw):
    """A :class:`TrussGroup` of plain (tension and compression) trusses."""
    return TrussGroup(conn, dim, X, EA, cable=False, **kw)


def Cable(conn, dim, X, EA, **kw):
    """A :class:`TrussGroup` of tension-only cables."""
    kw.setdefault("name", "cable")
    return TrussGroup(conn, dim, X, EA, cable=True, **kw)
