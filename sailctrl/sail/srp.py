"""Solar radiation pressure on the membrane triangles (physics.md section 8).

Non-ideal flat plate (McInnes) per triangle of current area ``A`` and unit
normal ``n`` (oriented so that ``n . s >= 0`` with ``s`` the direction of the
sunlight, Sun -> sail), Sun angle ``theta`` (``cos theta = n . s``):

    F_n = P A [(1 + r s_p) cos^2 + B_f (1 - s_p) r cos + (1 - r)(e_f B_f - e_b B_b)/(e_f + e_b) cos]
    F_t = P A (1 - r s_p) cos sin

The normal component pushes along ``n`` (away from the Sun), the tangential
one along the in-plane projection of ``s``; ``F_n n + F_t t`` with
``F_t t = P A (1 - r s_p) cos (s - cos n)``.  Each triangle's force is lumped
a third per node.  The kernel is written once on coordinate components
(numpy arrays over all triangles, or CasADi scalars of one triangle).

Reflectivity control: an element with control value ``c`` in [0, 1] has
``r -> r (1 - c) + r_off c`` and ``s_p -> s_p (1 - c)`` (``c = 1``: the
device switched to its diffuse, low-reflectivity state, ``r_off`` =
``srp.reflectivity_off``, default 0.3).  On the sail the devices are strips
``srp.rcd_width`` wide along each petal's outer edge, one input per petal
(``refl1..refl4``, :func:`rcd_element_sets`).
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError, ShapeError

__all__ = ["srp_triangle_force", "SRPLoad", "rcd_element_sets"]

R_OFF = 0.3


def srp_triangle_force(B, x0, x1, x2, sun, P, r, sp, Bf, Bb, ef, eb, c=0.0, r_off=R_OFF):
    """Force components (list of 3) on one or many triangles (not yet lumped)."""
    d1 = [b - a for a, b in zip(x0, x1)]
    d2 = [b - a for a, b in zip(x0, x2)]
    nx = d1[1] * d2[2] - d1[2] * d2[1]
    ny = d1[2] * d2[0] - d1[0] * d2[2]
    nz = d1[0] * d2[1] - d1[1] * d2[0]
    nn = B.sqrt(nx * nx + ny * ny + nz * nz)
    A = 0.5 * nn
    n = [nx / nn, ny / nn, nz / nn]
    cs = n[0] * sun[0] + n[1] * sun[1] + n[2] * sun[2]
    sgn = B.where(cs >= 0, 1.0, -1.0)
    n = [sgn * v for v in n]
    cs = sgn * cs
    rr = r * (1.0 - c) + r_off * c
    ss = sp * (1.0 - c)
    Fn = P * A * ((1.0 + rr * ss) * cs * cs + Bf * (1.0 - ss) * rr * cs
                  + (1.0 - rr) * (ef * Bf - eb * Bb) / (ef + eb) * cs)
    Ft = P * A * (1.0 - rr * ss) * cs
    return [Fn * n[k] + Ft * (sun[k] - cs * n[k]) for k in range(3)]


class SRPLoad:
    """Numeric SRP nodal forces of the membrane triangles of a structure."""

    def __init__(self, conn, nnodes, cfg, control_sets=(), weights=None):
        self.conn = np.asarray(conn, dtype=int)
        self.nnodes = nnodes
        self.cfg = cfg
        # per-triangle weights (ECSW: a few triangles standing for all; default 1 each)
        self.weights = None if weights is None else np.asarray(weights, dtype=float)
        if self.weights is not None and self.weights.shape != (len(self.conn),):
            raise ShapeError(f"weights must have one entry per triangle ({len(self.conn)}), "
                             f"got shape {self.weights.shape}")
        s = np.asarray(cfg["sun_direction"], dtype=float)
        self.sun = s / np.linalg.norm(s)
        self.par = (cfg["pressure"], cfg["reflectivity"], cfg["specular"], cfg["B_front"],
                    cfg["B_back"], cfg["emissivity_front"], cfg["emissivity_back"])
        self.r_off = float(cfg.get("reflectivity_off", R_OFF))
        # control_sets: list of element-index arrays, one per control input
        self.sets = [np.asarray(c, dtype=int) for c in control_sets]

    def subset(self, elements, weights, nodes=None):
        """The load of the triangles ``elements`` (indices into ``conn``), each counted
        ``weights`` times; with ``nodes`` (sorted node indices covering them) on those nodes
        alone, numbered 0.. in that order.  Control sets are kept per input (possibly
        empty)."""
        elements = np.asarray(elements, dtype=int)
        conn = self.conn[elements]
        nn = self.nnodes
        if nodes is not None:
            nodes = np.asarray(nodes, dtype=int)
            conn = np.minimum(np.searchsorted(nodes, conn), len(nodes) - 1)
            if not len(nodes) or not np.array_equal(nodes[conn], self.conn[elements]):
                raise ParameterError("nodes must cover the selected triangles' nodes")
            nn = len(nodes)
        if self.weights is not None:            # a weighted load's subset keeps its weights
            weights = self.weights[elements] * (1.0 if weights is None
                                                else np.asarray(weights, dtype=float))
        pos = {int(e): i for i, e in enumerate(elements)}
        sets = [np.array([pos[int(e)] for e in idx if int(e) in pos], dtype=int)
                for idx in self.sets]
        out = SRPLoad(conn, nn, self.cfg, sets, weights=weights)
        out.sun = self.sun.copy()                # the load's own sunlight, as it is now
        return out

    def element_forces(self, q, sun=None, c=0.0):
        """Unlumped force (nel x 3) on each triangle at positions ``q`` (sunlight ``sun`` in
        the coordinates of ``q``, default the inertial one; control values ``c`` per
        triangle or one for all), weights not applied."""
        from ..fem.backend import NUMPY
        X = np.asarray(q).reshape(-1, 3)
        x = [[X[self.conn[:, a], d] for d in range(3)] for a in range(3)]
        sun = self.sun if sun is None else np.asarray(sun, dtype=float)
        return np.stack(srp_triangle_force(NUMPY, *x, sun, *self.par, c=c, r_off=self.r_off),
                        axis=1)

    def element_control(self, u_rcd):
        """Control value per triangle of the inputs ``u_rcd`` (one per device set; none: all
        devices off)."""
        c = np.zeros(len(self.conn))
        u_rcd = np.atleast_1d(np.asarray(u_rcd, dtype=float))
        if len(u_rcd) == 0:
            return c
        if len(u_rcd) != len(self.sets):
            raise ShapeError(f"u_rcd must have one value per device set ({len(self.sets)}), "
                             f"got {len(u_rcd)}")
        for k, idx in enumerate(self.sets):
            c[idx] = np.clip(u_rcd[k], 0.0, 1.0)
        return c

    def force(self, q, u_rcd=()):
        F = self.element_forces(q, c=self.element_control(u_rcd) if len(self.sets) else 0.0)
        if self.weights is not None:
            F = F * self.weights[:, None]
        f = np.zeros((self.nnodes, 3))
        for d in range(3):
            for a in range(3):
                f[:, d] += np.bincount(self.conn[:, a], F[:, d] / 3.0, minlength=self.nnodes)
        return f.reshape(-1)

    def casadi_force(self, q, u_rcd=None, sun=None):
        """The same nodal force as a CasADi expression (mapped over the triangles).

        ``sun``: a symbolic unit sunlight direction in the coordinates of ``q``
        (e.g. ``R^T s`` for body-frame positions); default the fixed inertial one.
        """
        import casadi as ca
        import scipy.sparse as sps

        from ..fem.backend import CASADI
        xe = ca.SX.sym("xe", 9)
        ce = ca.SX.sym("c", 1)
        se = ca.SX.sym("sun", 3)
        F = srp_triangle_force(CASADI, [xe[0], xe[1], xe[2]], [xe[3], xe[4], xe[5]],
                               [xe[6], xe[7], xe[8]], [se[0], se[1], se[2]], *self.par, c=ce,
                               r_off=self.r_off)
        fe = ca.vertcat(*[F[d] / 3.0 for _ in range(3) for d in range(3)])
        nel = len(self.conn)
        sun_all = ca.repmat(ca.DM(self.sun) if sun is None else sun, 1, nel)
        fun = ca.Function("srp", [xe, ce, se], [fe]).map(nel)
        Q = ca.reshape(q, 3, self.nnodes)
        Xe = ca.vertcat(*[Q[:, self.conn[:, a].tolist()] for a in range(3)])
        if u_rcd is not None and len(self.sets):
            S = np.zeros((len(self.conn), len(self.sets)))
            for k, idx in enumerate(self.sets):
                S[idx, k] = 1.0
            c = ca.transpose(ca.mtimes(ca.DM(S), u_rcd))
        else:
            c = ca.DM.zeros(1, len(self.conn))
        fe_all = fun(Xe, c, sun_all)
        if self.weights is not None:
            fe_all = fe_all * ca.repmat(ca.DM(self.weights).T, fe_all.size1(), 1)
        dofs = (self.conn[:, :, None] * 3 + np.arange(3)[None, None, :]).reshape(len(self.conn), -1)
        A = sps.csc_matrix((np.ones(dofs.size), (dofs.ravel(), np.arange(dofs.size))),
                           shape=(3 * self.nnodes, dofs.size))
        return ca.mtimes(ca.DM(A), ca.vec(fe_all))


def rcd_element_sets(geometry, width, source="<solar_sail>"):
    """Petal triangles of the reflectivity-control strips: one index array per petal.

    A triangle belongs to petal ``k``'s strip when its centroid lies within
    ``width`` of the petal's outer edge (the sail's outer square side);
    indices count the membrane group's elements (petals come first).
    """
    from ..errors import ModelFileError
    tri = geometry.petal_tri
    X = geometry.X
    per = len(tri) // 4
    sets = []
    for k in range(4):
        e = np.array([np.cos(0.5 * np.pi * k), np.sin(0.5 * np.pi * k), 0.0])
        cen = X[tri[k * per:(k + 1) * per]].mean(axis=1) @ e
        idx = k * per + np.nonzero(cen >= geometry.b - width)[0]
        if len(idx) == 0:
            row = (geometry.b - geometry.a) / geometry.n
            raise ModelFileError(
                f"{source}: srp.rcd_width: {width:g} m covers no triangle of petal {k + 1} at "
                f"mesh.n = {geometry.n} (outer element row centroids lie {row / 3:.3g}-"
                f"{2 * row / 3:.3g} m from the edge); use a wider strip or a finer mesh")
        sets.append(idx)
    return sets
