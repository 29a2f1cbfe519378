"""Rigid bodies as rigid clusters of point masses bound by stiff penalty links.

physics.md section 3: "a rigid cluster of point masses bound by stiff
penalty links whose masses reproduce any inertia tensor ... keeps one code
path".  A body of mass ``m`` and inertia ``J`` about its centre ``c`` becomes

* in 2-D (a disc, or any body with polar inertia ``Jz``): a centre node and
  three rim nodes at radius ``r``, 120 deg apart, each of mass
  ``Jz / (3 r^2)``, the centre carrying the rest (``r > sqrt(Jz/m)``);
* in 3-D: a centre node and six nodes at ``c +- r a_i`` on the principal
  axes ``a_i`` of ``J``, each pair of mass ``m_i = (tr J / 2 - J_i)/(2 r^2)``
  (``r > sqrt(tr J / (2 m))``).

Mass, mass centre and inertia tensor are reproduced exactly.  All cluster
node pairs, and every attached structure node to every cluster node, are
joined by stiff trusses.  A torque ``u`` about an axis is applied as a pure
couple of forces on the rim/axis nodes, ``F_k = u (a x r_k) / (c sum |r_k|^2)``
(``r_k`` from the nodes' centroid, ``c = 1`` in 2-D, ``2/3`` in 3-D), whose
resultant is exactly zero and whose moment is ``u a`` while the cluster is
rigid; in 3-D the axis ``a`` is given in the body frame and rotated with
the cluster.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import ParameterError

__all__ = ["RigidBody", "rigid_cluster"]


@dataclass
class RigidBody:
    """A rigid body realised as a cluster (node indices into the structure)."""

    name: str
    centre_node: int
    rim_nodes: list            # 2-D: 3 rim nodes; 3-D: 6 axis nodes (+a1, -a1, +a2, ...)
    attached: list             # structure nodes bound to the body
    mass: float
    inertia: np.ndarray
    axes_ref: np.ndarray = field(default=None)   # 3-D principal axes (columns) at reference
    radius: float = 0.0


def rigid_cluster(centre, mass, inertia, dim, radius=None, name="rigid"):
    """Positions and masses of the cluster nodes of a rigid body.

    Parameters
    ----------
    centre : (dim,) array
    mass : float
    inertia : float (2-D: polar moment) or (3,) principal moments or (3, 3) tensor (3-D)
    radius : float, optional
        Cluster radius; default 1.5 times the smallest admissible one.

    Returns
    -------
    X : (k, dim) array, first the centre node
    m : (k,) array
    axes : (3, 3) principal axes (3-D) or None
    radius : float
    """
    centre = np.asarray(centre, dtype=float)
    if dim == 2:
        J = float(np.asarray(inertia, dtype=float).reshape(-1)[0])
        rmin = np.sqrt(J / mass)
        r = 1.5 * rmin if radius is None else float(radius)
        if not r > rmin:
            raise ParameterError(f"rigid {name!r}: radius must be > sqrt(inertia/mass) = {rmin:.6g} "
                                 f"so the centre keeps a positive mass, got {r!r}")
        ang = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
        X = np.vstack([centre, centre + r * np.stack([np.cos(ang), np.sin(ang)], axis=1)])
        mr = J / (3 * r * r)
        return X, np.array([mass - 3 * mr, mr, mr, mr]), None, r
    J = np.asarray(inertia, dtype=float)
    if J.size == 3:
        J = np.diag(J.reshape(-1))
    if J.shape != (3, 3) or not np.allclose(J, J.T):
        raise ParameterError(f"rigid {name!r}: inertia must be 3 principal moments or a symmetric "
                             f"3 x 3 tensor, got {inertia!r}")
    Jp, axes = np.linalg.eigh(J)
    tr = float(np.sum(Jp))
    if np.any(tr / 2 - Jp < -1e-12 * tr) or np.any(Jp <= 0):
        raise ParameterError(f"rigid {name!r}: inertia {Jp.tolist()} violates the triangle "
                             f"inequality (not a physical body)")
    rmin = np.sqrt(tr / (2 * mass))
    r = 1.5 * rmin if radius is None else float(radius)
    if not r > rmin:
        raise ParameterError(f"rigid {name!r}: radius must be > sqrt(tr(inertia)/(2 mass)) = "
                             f"{rmin:.6g} so the centre keeps a positive mass, got {r!r}")
    X = [centre]
    m = [0.0]
    for i in range(3):
        mi = max(tr / 2 - Jp[i], 0.0) / (2 * r * r)
        X += [centre + r * axes[:, i], centre - r * axes[:, i]]
        m += [mi, mi]
    m[0] = mass - sum(m[1:])
    m = np.array(m)
    # a zero pair mass (a flat body) would make the mass matrix singular: floor it
    floor = 1e-9 * mass
    if np.any(m[1:] < floor):
        raise ParameterError(f"rigid {name!r}: inertia {Jp.tolist()} is that of a flat body; "
                             f"give all three principal moments strictly inside the triangle "
                             f"inequality")
    return np.array(X), m, axes, r


def torque_force_expr(body, Q, u, axis_body, dim):
    """CasADi forces (list of (node, dim-vector)) of a torque ``u`` about ``axis_body``."""
    rim = body.rim_nodes
    P = [Q[:, k] for k in rim]
    cbar = sum(P[1:], P[0]) / len(P)
    R = [p - cbar for p in P]
    s = 0
    for r in R:
        s = s + ca.dot(r, r)
    out = []
    if dim == 2:
        for k, r in zip(rim, R):
            out.append((k, u * ca.vertcat(-r[1], r[0]) / s))
        return out
    # current principal axes from the axis nodes, rotation R = P_now P_ref^T
    cols = []
    for i in range(3):
        d = Q[:, rim[2 * i]] - Q[:, rim[2 * i + 1]]
        cols.append(d / ca.norm_2(d))
    Pnow = ca.horzcat(*cols)
    a = ca.mtimes(Pnow, ca.mtimes(ca.DM(body.axes_ref.T), ca.DM(axis_body)))
    for k, r in zip(rim, R):
        out.append((k, u * ca.cross(a, r) / (2.0 / 3.0 * s)))
    return out
