"""Hyper-reduction of the solar-pressure load of film-frame models (ECSW over triangles).

Why (issue 5, session 17): a film-frame model with solar pressure on evaluated the pressure
kernel on every membrane triangle (each reconstructed node ``c + R_f (r + Phi eta)``, then
the generalized force by reverse mode): 0.7-1.2 s per 2000 s run on the default mesh (844
triangles), 40-150x less than the full plant where the model without pressure is 1000x - the
one part of the model whose cost still grew with the mesh.  Here a few triangles with
non-negative weights stand for all of them (energy-conserving sampling and weighting,
:func:`~sailctrl.reduction.hyper.sparse_nnls`), trained on what the model needs of the load:
for film configurations ``(g, eta)`` and body-frame sunlight directions of the training runs,
with the reflectivity devices off and each device set alone at 1/2 and 1 (so that every
set's own torque is kept, not only all sets' together), the torque about the hub-frame
origin and the generalized force on ``(g, eta)``, each with the uniform part (the mass
centre's acceleration, which the frame's origin does not follow) removed::

    tau  = sum_i rho_i x f_i - c_m x F,      Q = sum_i J_i^T f_i - J_cm^T F,

``f_i`` the lumped nodal forces, ``F`` their sum, ``c_m`` the craft's mass centre and ``J``
the derivatives of the positions by ``(g, eta)``.  Both are sums over triangles, so the
weights that reproduce them on the training samples reproduce the model's load there; the
same kernel (:func:`~sailctrl.sail.srp.srp_triangle_force`) is then evaluated on the selected
triangles only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, ShapeError
from .hyper import sparse_nnls

__all__ = ["SRPHyper", "srp_contributions", "srp_ecsw"]

#: control values of the reflectivity devices the weights are trained at (the kernel is
#: quadratic in the control value): all devices at 0, then each device set alone at these
CONTROLS = (0.5, 1.0)


@dataclass
class SRPHyper:
    """Selected membrane triangles and their weights for the solar-pressure load.

    Attributes
    ----------
    elements : ndarray of int
        Indices into the plant's ``srp.conn``.
    weights : ndarray
        Positive weights, one per selected triangle.
    residual : float
        Relative residual on the training samples.
    n_elements : int
        Triangles of the full load.
    """

    elements: np.ndarray
    weights: np.ndarray
    residual: float
    n_elements: int
    tol: float
    info: dict = field(default_factory=dict)

    @property
    def n_selected(self):
        return int(len(self.elements))

    def describe(self):
        return {"selected": self.n_selected, "elements": self.n_elements,
                "residual": self.residual, "tol": self.tol, **self.info}


def _cayley_derivatives(g, h=1e-6):
    """``dR/dg_j`` (3, 3, 3) of :func:`~sailctrl.reduction.film_frame.cayley` at ``g``
    (central differences; the map is a rational function, smooth near 0)."""
    from .film_frame import cayley
    out = np.empty((3, 3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        out[j] = (cayley(g + e) - cayley(g - e)) / (2 * h)
    return out


def srp_contributions(srp, rho_eq, hub, m_node, Phi, samples, controls=CONTROLS):
    """Per-triangle contributions to the film-frame model's pressure torque and generalized
    force (module docstring).

    Parameters
    ----------
    srp : sailctrl.sail.srp.SRPLoad
        The plant's load (all triangles).
    rho_eq : ndarray (nnodes, 3)
        Hub-frame equilibrium.
    hub : sequence of int
        Hub nodes (they do not move in the hub frame).
    m_node : ndarray (nnodes,)
    Phi : ndarray (ndof, k)
        Film-frame shapes (hub rows zero), as the model uses them.
    samples : sequence of (g, eta, sun)
        Film rotation (Cayley vector), shape coordinates and the unit sunlight direction in
        the hub frame.
    controls : sequence of float
        Control values at which each of the load's device sets is switched alone (besides
        all devices off).

    Returns
    -------
    G : ndarray (len(samples) * (1 + len(controls) * n_sets) * (6 + k), nel)
    """
    from .film_frame import cayley, film_reference
    nn = len(m_node)
    Phi = np.asarray(Phi, dtype=float)
    k = Phi.shape[1]
    if Phi.shape[0] != 3 * nn:
        raise ShapeError(f"Phi must have {3 * nn} rows, got {Phi.shape}")
    film, c, r = film_reference(rho_eq, hub, m_node)
    Phin = Phi.reshape(nn, 3, k)
    in_film = np.isin(np.arange(nn), film)
    conn = srp.conn
    nel = len(conn)
    # device patterns: all off, then each set alone at each control value
    patterns = [np.zeros(nel)]
    for idx in srp.sets:
        for cv in controls:
            c_el = np.zeros(nel)
            c_el[idx] = float(cv)
            patterns.append(c_el)
    Mt = m_node.sum()
    rows = []
    for g, eta, sun in samples:
        g, eta, sun = (np.asarray(v, dtype=float) for v in (g, eta, sun))
        if eta.shape != (k,) or g.shape != (3,) or sun.shape != (3,):
            raise ShapeError(f"samples: each must be (g (3,), eta ({k},), sun (3,)), got "
                             f"{g.shape}, {eta.shape}, {sun.shape}")
        R, dR = cayley(g), _cayley_derivatives(g)
        s_film = r + np.einsum("idk,k->id", Phin, eta)
        rho = np.where(in_film[:, None], c + s_film @ R.T, rho_eq)
        # J_i = d rho_i / d (g, eta): (nn, 3, 3 + k), zero on the hub
        J = np.zeros((nn, 3, 3 + k))
        J[:, :, :3] = np.einsum("jab,ib->iaj", dR, s_film)
        J[:, :, 3:] = np.einsum("ab,ibk->iak", R, Phin)
        J[~in_film] = 0.0
        c_m = m_node @ rho / Mt
        J_cm = np.einsum("i,iaj->aj", m_node, J) / Mt
        for c_el in patterns:
            F = srp.element_forces(rho, sun=sun, c=c_el)                           # (nel, 3)
            tau = (np.cross(rho[conn[:, 0]], F) + np.cross(rho[conn[:, 1]], F)
                   + np.cross(rho[conn[:, 2]], F)) / 3.0 - np.cross(c_m, F)
            Jsum = (J[conn[:, 0]] + J[conn[:, 1]] + J[conn[:, 2]]) / 3.0           # (nel, 3, 3+k)
            Q = np.einsum("eaj,ea->ej", Jsum, F) - F @ J_cm                        # (nel, 3+k)
            rows.append(np.hstack([tau, Q]).T)                                     # (6+k, nel)
    return np.vstack(rows)


def srp_ecsw(srp, rho_eq, hub, m_node, Phi, samples, tol=2e-3, controls=CONTROLS):
    """:class:`SRPHyper` for the pressure load of a film-frame model: the fewest triangles
    with non-negative weights whose contributions (:func:`srp_contributions`) sum to the full
    load's on ``samples`` within ``tol`` (relative; each of the ``6 + k`` components scaled
    by its RMS over the samples, so the torque and the shapes' forces count alike).
    ParameterError when a device set keeps no triangle (its input would do nothing)."""
    if not tol > 0:
        raise ParameterError(f"tol must be > 0, got {tol!r}")
    if len(samples) < 1:
        raise ParameterError("samples: at least one (g, eta, sun) is needed")
    G = srp_contributions(srp, rho_eq, hub, m_node, Phi, samples, controls)
    ncomp = 6 + np.asarray(Phi).shape[1]
    b = G.sum(axis=1)
    scale = np.sqrt(np.mean(b.reshape(-1, ncomp) ** 2, axis=0))
    # a component that vanishes (to round-off, by symmetry) is not fitted to its round-off
    scale = np.where(scale > 1e-9 * scale.max(), scale, max(scale.max(), 1e-300))
    Gs = G / np.tile(scale, len(b) // ncomp)[:, None]
    w, res = sparse_nnls(Gs, Gs.sum(axis=1), tol=tol)
    sel = np.nonzero(w > 0)[0]
    empty = [k + 1 for k, idx in enumerate(srp.sets) if not np.isin(idx, sel).any()]
    if empty:
        raise ParameterError(f"srp_ecsw: no triangle of device set(s) {empty} was selected "
                             f"(residual {res:.2g}); their inputs would act on nothing - give "
                             "a smaller tol or train on more samples")
    return SRPHyper(sel, w[sel], res, len(srp.conn), float(tol),
                    {"samples": int(len(samples)), "controls": list(controls),
                     "patterns": 1 + len(controls) * len(srp.sets)})
