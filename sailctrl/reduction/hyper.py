"""Hyper-reduction by energy-conserving sampling and weighting (ECSW).

For a configuration basis ``Phi`` (``q = q_eq + Phi r``) the reduced
internal force ``Phi^T f(q) = sum_e Phi_e^T f_e(q_e)`` costs a pass over
every element.  ECSW (Farhat, Avery, Chapman & Cortial 2014) keeps a few
elements ``e in E`` with non-negative weights ``w_e`` so that::

    sum_{e in E} w_e Phi_e^T f_e(q_s)  ~  Phi^T f(q_s)    for training snapshots q_s,

found by a greedy sparse non-negative least-squares solve (Lawson-Hanson
style, stopped at a relative residual ``tol``).  Non-negative weights keep
the reduced force the gradient of a weighted sum of element energies, so
the hyper-reduced model keeps an energy.  Penalty springs (few, and stiff)
stay exact.

The selected elements are evaluated with each family's CasADi kernel
(``casadi_function`` mapped over the selection), the same mathematics as
the full plant.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.optimize import nnls

from ..errors import ParameterError, ShapeError

__all__ = ["ECSW", "ecsw", "sparse_nnls", "hyper_reduced_mechanical_model"]


def sparse_nnls(G, b, tol=1e-3, max_terms=None):
    """Greedy sparse non-negative least squares: ``min |G w - b|, w >= 0``, few non-zeros.

    Adds at each pass the column most correlated with the residual, re-solves
    the non-negative problem on the active columns (dropping columns whose
    weight went to zero), and stops when ``|G w - b| <= tol |b|``.

    Returns
    -------
    w : ndarray (ncols,)
    residual : float
        Relative residual reached.
    """
    G = np.asarray(G, dtype=float)
    b = np.asarray(b, dtype=float)
    if G.ndim != 2 or b.shape != (G.shape[0],):
        raise ShapeError(f"G must be (m, n) and b (m,), got {G.shape} and {b.shape}")
    if not tol > 0:
        raise ParameterError(f"tol must be positive, got {tol!r}")
    n = G.shape[1]
    max_terms = n if max_terms is None else int(max_terms)
    nb = np.linalg.norm(b)
    w = np.zeros(n)
    if nb == 0.0:
        return w, 0.0
    active = []
    r = b.copy()
    while np.linalg.norm(r) > tol * nb and len(active) < max_terms:
        grad = G.T @ r
        grad[active] = -np.inf
        j = int(np.argmax(grad))
        if not grad[j] > 0:
            break
        active.append(j)
        z, _ = nnls(G[:, active], b, maxiter=50 * len(active))
        keep = z > 0
        active = [a for a, k in zip(active, keep) if k]
        w[:] = 0.0
        w[active] = z[keep]
        r = b - G @ w
    return w, float(np.linalg.norm(r) / nb)


@dataclass
class ECSW:
    """Selected elements and weights per element family.

    Attributes
    ----------
    selection : dict
        ``group index -> (element indices, weights)``.
    residual : float
        Relative training residual of the reduced force.
    n_selected, n_elements : int
    tol : float
    """

    selection: dict
    residual: float
    n_selected: int
    n_elements: int
    tol: float
    info: dict = field(default_factory=dict)

    def internal_force_expr(self, structure, q, v):
        """``sum_e w_e f_e`` (full-length vector, non-zero only on selected elements' DOFs)
        plus the penalty springs, as a CasADi MX expression of ``q``, ``v``."""
        Q = ca.reshape(q, structure.dim, structure.nnodes)
        Vn = ca.reshape(v, structure.dim, structure.nnodes)
        f = structure.springs.casadi_force(q)
        import scipy.sparse as sp
        for gi, (idx, w) in self.selection.items():
            g = structure.groups[gi]
            if len(idx) == 0:
                continue
            conn = g.conn[idx]
            Xe = ca.vertcat(*[Q[:, conn[:, a].tolist()] for a in range(g.nnode)])
            Ve = ca.vertcat(*[Vn[:, conn[:, a].tolist()] for a in range(g.nnode)])
            fe = g.casadi_function().map(len(idx))(Xe, Ve, ca.DM(g.parameters()[:, idx]))
            dofs = g.dofs[idx]
            vals = np.repeat(w, g.ndofe)
            A = sp.csc_matrix((vals, (dofs.ravel(), np.arange(dofs.size))),
                              shape=(structure.ndof, dofs.size))
            f = f + ca.mtimes(ca.DM(A), ca.vec(fe))
        return f


def ecsw(structure, basis, snapshots, tol=1e-3, q_eq=None, max_elements=None, groups=None):
    """Train ECSW weights on configuration snapshots.

    Parameters
    ----------
    structure : sailctrl.fem.Structure
    basis : array_like (ndof, k)
        Configuration basis ``Phi``.
    snapshots : array_like (ndof, S)
        Configurations ``q_s`` (absolute positions), columns.
    tol : float
        Relative residual of the reduced-force fit on the snapshots.
    max_elements : int, optional
        Cap on the number of selected elements.
    groups : sequence of str, optional
        Names of the element groups to sample (default all); the others are
        kept whole, every element at weight 1.

    Returns
    -------
    ECSW
    """
    Phi = np.asarray(basis, dtype=float)
    Qs = np.asarray(snapshots, dtype=float)
    nd = structure.ndof
    if Phi.ndim != 2 or Phi.shape[0] != nd:
        raise ShapeError(f"basis must have shape ({nd}, k), got {Phi.shape}")
    if Qs.ndim != 2 or Qs.shape[0] != nd:
        raise ShapeError(f"snapshots must have shape ({nd}, S) (configurations as columns), "
                         f"got {Qs.shape}")
    k, S = Phi.shape[1], Qs.shape[1]
    names = [g.name for g in structure.groups]
    if groups is not None:
        groups = [groups] if isinstance(groups, str) else list(groups)
        unknown = sorted(set(groups) - set(names))
        if unknown:
            raise ParameterError(f"groups: no element group named {unknown[0]!r} (groups: "
                                 f"{', '.join(names)})")
        if not groups:
            raise ParameterError("groups: empty (give the names of the groups to sample, or "
                                 "None for all)")
    sampled = [gi for gi, g in enumerate(structure.groups) if groups is None or g.name in groups]
    blocks, owners = [], []
    for gi in sampled:
        g = structure.groups[gi]
        Phi_e = Phi[g.dofs]                                   # nel x ndofe x k
        cols = np.empty((S * k, g.nel))
        for s in range(S):
            fe = g.element_forces(Qs[:, s])                   # nel x ndofe
            cols[s * k:(s + 1) * k] = np.einsum("eik,ei->ke", Phi_e, fe)
        blocks.append(cols)
        owners.extend((gi, e) for e in range(g.nel))
    G = np.hstack(blocks)
    b = G.sum(axis=1)
    # every snapshot counts alike: rows of snapshot s scaled by 1 / |b_s|
    bs = np.linalg.norm(b.reshape(S, k), axis=1)
    rw = np.repeat(np.where(bs > 0, 1.0 / np.where(bs > 0, bs, 1.0), 0.0), k)
    G *= rw[:, None]
    b = b * rw
    scale = np.linalg.norm(G, axis=0)
    scale[scale == 0] = 1.0
    w_scaled, res = sparse_nnls(G / scale, b, tol=tol, max_terms=max_elements)
    w = w_scaled / scale
    selection = {}
    for gi, g in enumerate(structure.groups):
        if gi not in sampled:
            selection[gi] = (np.arange(g.nel), np.ones(g.nel))
            continue
        sel = [e for (g_, e), wj in zip(owners, w) if g_ == gi and wj > 0]
        ws = np.array([wj for (g_, e), wj in zip(owners, w) if g_ == gi and wj > 0])
        selection[gi] = (np.array(sel, dtype=int), ws)
    n_sel = int(np.count_nonzero(w))
    return ECSW(selection, res, n_sel, len(owners), tol,
                {"snapshots": S, "basis_size": k})


def hyper_reduced_mechanical_model(plant, basis, hyper, *, name=None):
    """Second-order Galerkin model ``q = q_eq + Phi r`` with the ECSW internal force.

    ``r'' = (Phi^T M Phi)^{-1} Phi^T (f_ext(q, u) - f_ECSW(q, v))``, state
    ``z = [r, r']``, outputs of the full plant at ``x = x_eq + V z``.  The
    result is a :class:`~sailctrl.reduction.ReducedModel` with
    ``V = W``-consistent bases (mass-orthogonal projection), so
    ``reduce_state``/``reconstruct`` work as for other reduced models.
    """
    from .rom import ReducedModel
    s = plant.structure
    nd = s.ndof
    Phi = np.asarray(basis, dtype=float)
    if Phi.ndim != 2 or Phi.shape[0] != nd:
        raise ShapeError(f"basis must have shape ({nd}, k), got {Phi.shape}")
    k = Phi.shape[1]
    Mq = np.asarray(s.mass, dtype=float)
    Gm = Phi.T @ (Mq[:, None] * Phi)
    Psi = np.linalg.solve(Gm, (Mq[:, None] * Phi).T).T          # M Phi G^-1
    q_eq = np.asarray(plant.x_eq[:nd], dtype=float)
    z = ca.MX.sym("z", 2 * k)
    u = ca.MX.sym("u", plant.ninputs)
    r, rd = z[:k], z[k:]
    q = ca.DM(q_eq) + ca.mtimes(ca.DM(Phi), r)
    v = ca.mtimes(ca.DM(Phi), rd)
    f = hyper.internal_force_expr(s, q, v)
    fext = s.casadi_external_force(q, u) if s.ninputs else 0
    acc = ca.solve(ca.DM(Gm), ca.mtimes(ca.DM(Phi.T), fext - f))
    zdot = ca.vertcat(rd, acc)
    C, y0 = s.output_matrix()
    V = np.block([[Phi, np.zeros((nd, k))], [np.zeros((nd, k)), Phi]])
    W = np.block([[Psi, np.zeros((nd, k))], [np.zeros((nd, k)), Psi]])
    y = ca.mtimes(ca.DM(C @ V), z) + ca.DM(C @ plant.x_eq + y0)
    return ReducedModel(z, u, zdot, y, V=V, W=W, x_eq=plant.x_eq, u_eq=plant.u_eq,
                        method="ecsw_mechanical", inputs=list(plant.input_labels),
                        outputs=list(plant.output_labels), name=name or f"{plant.name}_ecsw",
                        dt_hint=plant.dt_hint, model_file=getattr(plant, "model_file", None),
                        meta={"ecsw_selected": hyper.n_selected,
                              "ecsw_elements": hyper.n_elements,
                              "ecsw_residual": hyper.residual})
