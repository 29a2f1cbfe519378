"""Common machinery of element families: gather, strain-space forces, EMM stress.

An element family (:class:`ElementGroup`) holds all elements of one type in
arrays: connectivity ``conn`` (nel x nnode) and per-element parameters.
Every family is described in *strain space*:

* ``strain(Xe)``: Green strain components ``E`` (nel x ns), quadratic in
  the nodal positions ``Xe`` (nel x nnode x dim);
* ``strain_grad(Xe)``: ``B = dE/dq_e`` (nel x ns x ndofe), linear in ``Xe``;
* ``strain_hess()``: the constant ``d2E/dq_e2`` (nel x ns x ndofe x ndofe);
* ``energy(E)``, ``stress(E) = dW/dE``, ``tangent(E) = d2W/dE2`` of the
  element (reference volume included), and ``regime(E)``, an integer code of
  the smooth piece of ``W`` the strain lies on.

The internal force is ``f_e = B^T S`` and the tangent
``K_e = B^T D B + sum_k S_k d2E_k/dq2``.  The energy-momentum integrator
uses :meth:`ElementGroup.algorithmic_stress` (Simo-Tarnow mean-strain
stress on quadratic pieces, Gonzalez's discrete gradient elsewhere,
physics.md section 5).
"""

from __future__ import annotations

import numpy as np

from .backend import NUMPY

__all__ = ["ElementGroup", "discrete_gradient"]


def discrete_gradient(B, E0, E1, W0, W1, Sm, Dm, S1, needed):
    """Gonzalez's discrete gradient of an element's energy, written once (B = NUMPY or CASADI).

    ``E0, E1, Sm, S1`` are lists of the ``ns`` strain/stress components (start, end,
    ``S`` at the mean strain, ``S`` at ``E1``), ``Dm`` the nested ``ns x ns`` tangent at
    the mean strain, ``W0, W1`` the end energies.  Where ``needed`` (and the strain
    moved: ``|a|^2 > 1e-16 (|E0|^2 + |E1|^2)``, ``a = E1 - E0``) the stress is
    ``Sm + [W1 - W0 - Sm.a] a / (a.a)``, so that ``S_alg . a = W1 - W0``; elsewhere the
    mean-strain stress ``Sm``.  Returns ``(S, dS, used)``: the stress, its derivative
    ``dS/dE1`` (nested) and the condition that the correction was applied.  The numeric
    :meth:`ElementGroup.algorithmic_stress` and the compiled membrane kernel
    (:func:`sailctrl.fem.membrane.membrane_emm_kernel`) both evaluate it.
    """
    ns = len(E0)
    a = [E1[k] - E0[k] for k in range(ns)]
    den = sum(a[k] * a[k] for k in range(ns))
    scale = sum(E0[k] * E0[k] + E1[k] * E1[k] for k in range(ns))
    used = B.logical_and(needed, den > 1e-16 * scale + 1e-300)
    den = B.where(used, den, 1.0)
    c = (W1 - W0 - sum(Sm[k] * a[k] for k in range(ns))) / den
    dc = [(S1[k] - Sm[k] - 0.5 * sum(Dm[k][m] * a[m] for m in range(ns)) - 2.0 * c * a[k]) / den
          for k in range(ns)]
    S = [B.where(used, Sm[k] + c * a[k], Sm[k]) for k in range(ns)]
    dS = [[0.5 * Dm[k][m] + B.where(used, a[k] * dc[m] + (c if k == m else 0.0), 0.0)
           for m in range(ns)] for k in range(ns)]
    return S, dS, used


class ElementGroup:
    """Base class of a vectorized element family (see module docstring).

    Parameters
    ----------
    conn : (nel, nnode) int array
        Node indices of each element.
    dim : int
        Spatial dimension (2 or 3).
    labels : list of str, optional
        Element labels for messages (default ``"<name>[i]"``).
    """

    name = "element"
    nnode = 2
    nstrain = 1
    #: regime codes on which the energy is exactly quadratic (or zero)
    quadratic_regimes = (0,)
    regime_names = {0: "smooth"}

    def __init__(self, conn, dim, labels=None):
        self.conn = np.asarray(conn, dtype=int).reshape(-1, self.nnode)
        self.dim = int(dim)
        self.labels = list(labels) if labels is not None else [
            f"{self.name}[{i}]" for i in range(self.nel)]
        d = np.arange(self.dim)
        self.dofs = (self.conn[:, :, None] * self.dim + d[None, None, :]).reshape(self.nel, -1)

    # -- sizes -------------------------------------------------------------------
    @property
    def nel(self):
        return self.conn.shape[0]

    @property
    def ndofe(self):
        return self.nnode * self.dim

    # -- to be provided by the families ---------------------------------------------
    def strain(self, Xe):  # pragma: no cover - abstract
        raise NotImplementedError

    def strain_grad(self, Xe):  # pragma: no cover - abstract
        raise NotImplementedError

    def strain_hess(self):  # pragma: no cover - abstract
        raise NotImplementedError

    # energy, stress, tangent, regime take ``idx`` (element indices of the rows of
    # ``E``) when evaluated on a subset of the elements
    def energy(self, E, idx=None):  # pragma: no cover - abstract
        raise NotImplementedError

    def stress(self, E, idx=None):  # pragma: no cover - abstract
        raise NotImplementedError

    def tangent(self, E, idx=None):  # pragma: no cover - abstract
        raise NotImplementedError

    def stress_tangent(self, E, idx=None):
        """``(stress(E), tangent(E))`` (families may share the work)."""
        return self.stress(E, idx), self.tangent(E, idx)

    def regime(self, E, idx=None):
        """Integer code of the smooth piece of ``W`` at ``E`` (default 0)."""
        return np.zeros(E.shape[0], dtype=int)

    def damping(self, E):
        """Strain-rate damping coefficients ``c`` (nel x ns) or None: ``S_d = c * Edot``."""
        return None

    def extra_mass(self, nnodes):
        """Lumped mass (per node) the elements add (density), default none."""
        return np.zeros(nnodes)

    def casadi_function(self):  # pragma: no cover - abstract
        """``casadi.Function (xe, ve, p) -> fe`` of one element (internal + damping)."""
        raise NotImplementedError

    def parameters(self):  # pragma: no cover - abstract
        """Parameter matrix (np x nel) matching :meth:`casadi_function`'s ``p``."""
        raise NotImplementedError

    # -- numeric evaluation ------------------------------------------------------------
    def gather(self, q):
        """Nodal positions ``(nel, nnode, dim)`` from the flat node-major vector ``q``."""
        return np.asarray(q).reshape(-1, self.dim)[self.conn]

    def strain_energy(self, q):
        """Total strain energy of the family at ``q``."""
        if self.nel == 0:
            return 0.0
        return float(np.sum(self.energy(self.strain(self.gather(q)))))

    def element_forces(self, q, v=None):
        """Element internal (+ damping, if ``v``) forces ``(nel, ndofe)``."""
        Xe = self.gather(q)
        E = self.strain(Xe)
        Bm = self.strain_grad(Xe)
        S = self.stress(E)
        if v is not None:
            c = self.damping(E)
            if c is not None:
                Edot = np.einsum("eki,ei->ek", Bm, np.asarray(v)[self.dofs])
                S = S + c * Edot
        return np.einsum("eki,ek->ei", Bm, S)

    def element_tangents(self, q):
        """Element tangent stiffness ``(nel, ndofe, ndofe)`` (no damping)."""
        Xe = self.gather(q)
        E = self.strain(Xe)
        Bm = self.strain_grad(Xe)
        S = self.stress(E)
        D = self.tangent(E)
        K = np.matmul(np.matmul(np.swapaxes(Bm, 1, 2), D), Bm)
        K += np.einsum("ek,ekij->eij", S, self.strain_hess())
        return K

    # -- energy-momentum ------------------------------------------------------------------
    def algorithmic_stress(self, E0, E1, W0=None, W1=None, r0=None):
        """Algorithmic stress and its derivative with respect to ``E1``.

        On a quadratic piece of ``W`` containing both ``E0`` and ``E1`` the
        mean-strain stress ``S((E0 + E1)/2)`` (Simo-Tarnow) is exact; anywhere
        else the Gonzalez discrete gradient
        ``S(Em) + [W1 - W0 - S(Em).dE] dE / (dE.dE)`` is used (for a
        one-strain element that is ``(W1 - W0) / (e1 - e0)``), so that
        ``S_alg . (E1 - E0) = W(E1) - W(E0)`` for every element.

        Returns
        -------
        S : (nel, ns) array
        dS : (nel, ns, ns) array, ``dS_alg / dE1`` (for Newton)
        gonzalez : (nel,) bool array, elements that needed the correction
        regime1 : (nel,) int array, regimes at ``E1``
        """
        S, D = self.stress_tangent(0.5 * (E0 + E1))
        r0 = self.regime(E0) if r0 is None else r0
        r1 = self.regime(E1)
        quad = np.zeros(max(self.regime_names) + 1, dtype=bool)
        quad[list(self.quadratic_regimes)] = True
        mask = (r0 != r1) | ~quad[r0]
        if not mask.any():
            return S, 0.5 * D, mask, r1
        idx = np.nonzero(mask)[0]
        sub0, sub1 = E0[idx], E1[idx]
        w0 = self.energy(sub0, idx) if W0 is None else W0[idx]
        w1 = self.energy(sub1, idx) if W1 is None else W1[idx]
        Sg, dSg, used = discrete_gradient(NUMPY, list(sub0.T), list(sub1.T), w0, w1,
                                          list(S[idx].T), [list(r) for r in np.moveaxis(D[idx], 0, -1)],
                                          list(self.stress(sub1, idx).T), True)
        S[idx] = np.stack(Sg, axis=1)
        dS = 0.5 * D
        dS[idx] = np.moveaxis(np.array(dSg), -1, 0)
        gon = np.zeros_like(mask)
        gon[idx] = used
        return S, dS, gon, r1

    def geometric_stiffness(self, S):
        """``sum_k S_k d2E_k/dq2`` (nel x ndofe x ndofe) for stresses ``S`` (nel x ns)."""
        H = self.strain_hess()
        return np.matmul(S[:, None, :], H.reshape(self.nel, self.nstrain, -1)).reshape(
            H.shape[0], H.shape[2], H.shape[3])

    def emm_terms(self, q0, q1, h, with_damping=True, cache=None):
        """Element algorithmic forces and their Jacobians with respect to ``q1``.

        Returns ``(fe, Ke, info)`` with ``fe`` (nel x ndofe), ``Ke`` a
        callable returning the Jacobians (nel x ndofe x ndofe; formed only
        when called: Newton's last residual needs none) and ``info`` a dict
        with the regimes at both ends and the Gonzalez mask.  ``cache`` (a
        dict kept over the Newton iterations of one step) stores what depends
        on ``q0`` only.
        """
        if cache is None:
            cache = {}
        if "E0" not in cache:
            X0 = self.gather(q0)
            E0 = self.strain(X0)
            cache.update(X0=X0, E0=E0, W0=self.energy(E0), r0=self.regime(E0),
                         B0=self.strain_grad(X0))
        E0 = cache["E0"]
        X1 = self.gather(q1)
        E1 = self.strain(X1)
        B1 = self.strain_grad(X1)
        Bm = 0.5 * (cache["B0"] + B1)       # B is linear in the positions
        S, dS, gon, r1 = self.algorithmic_stress(E0, E1, W0=cache["W0"], r0=cache["r0"])
        if with_damping:
            # the damping's on/off state (slack elements carry none) is that of the step's
            # start: known before the step, so the step's equations stay continuous in q1
            if "c0" not in cache:
                cache["c0"] = self.damping(E0)
            c = cache["c0"]
            if c is not None:
                S = S + c * (E1 - E0) / h
                dS = dS + np.einsum("ek,kl->ekl", c / h, np.eye(self.nstrain))
        fe = np.einsum("eki,ek->ei", Bm, S)

        def tangents():
            Ke = 0.5 * self.geometric_stiffness(S)
            Ke += np.matmul(np.swapaxes(Bm, 1, 2), np.matmul(dS, B1))
            return Ke

        return fe, tangents, {"regime0": cache["r0"], "regime1": r1, "gonzalez": gon}
