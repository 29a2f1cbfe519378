"""Hub attitude and angular momentum from nodal positions and velocities (numpy and CasADi):
the rotation of the hub's axis-node pairs, its quaternion, the angular momentum about the
mass centre.  Used by the sail plant's outputs, the deployment and the linearized sail.

(Split out of :mod:`sailctrl.sail.plant` in session 21, which re-exports these names.)
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["hub_rotation_from_nodes", "angular_momentum_expr"]


def hub_rotation_from_nodes(hub, P):
    """Rotation body -> inertial of a rigid cluster ``hub`` from nodal positions ``P`` (n x 3).

    The cluster's three axis-node pairs, normalized and fitted to their reference
    directions (``hub.axes_ref``) by an SVD (the nearest rotation).
    """
    P = np.asarray(P, dtype=float).reshape(-1, 3)
    D = np.stack([P[hub.rim_nodes[2 * i]] - P[hub.rim_nodes[2 * i + 1]] for i in range(3)],
                 axis=1)
    D /= np.linalg.norm(D, axis=0)
    U, _, Vt = np.linalg.svd(D @ hub.axes_ref.T)
    return U @ Vt


def _rotation_expr(Q, body):
    rim = body.rim_nodes
    cols = []
    for i in range(3):
        d = Q[:, rim[2 * i]] - Q[:, rim[2 * i + 1]]
        cols.append(d)
    return cols


def _quat_from_R(R):
    """Hamilton quaternion (scalar first, q0 >= 0) of a rotation matrix (CasADi, Shepperd)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    eps = 1e-300
    # four candidates, pick the best conditioned
    s0 = ca.sqrt(ca.fmax(1 + tr, eps)) * 2
    qa = ca.vertcat(0.25 * s0, (R[2, 1] - R[1, 2]) / s0, (R[0, 2] - R[2, 0]) / s0,
                    (R[1, 0] - R[0, 1]) / s0)
    s1 = ca.sqrt(ca.fmax(1 + R[0, 0] - R[1, 1] - R[2, 2], eps)) * 2
    qb = ca.vertcat((R[2, 1] - R[1, 2]) / s1, 0.25 * s1, (R[0, 1] + R[1, 0]) / s1,
                    (R[0, 2] + R[2, 0]) / s1)
    s2 = ca.sqrt(ca.fmax(1 - R[0, 0] + R[1, 1] - R[2, 2], eps)) * 2
    qc = ca.vertcat((R[0, 2] - R[2, 0]) / s2, (R[0, 1] + R[1, 0]) / s2, 0.25 * s2,
                    (R[1, 2] + R[2, 1]) / s2)
    s3 = ca.sqrt(ca.fmax(1 - R[0, 0] - R[1, 1] + R[2, 2], eps)) * 2
    qd = ca.vertcat((R[1, 0] - R[0, 1]) / s3, (R[0, 2] + R[2, 0]) / s3,
                    (R[1, 2] + R[2, 1]) / s3, 0.25 * s3)
    m = ca.fmax(ca.fmax(tr, R[0, 0]), ca.fmax(R[1, 1], R[2, 2]))
    q = ca.if_else(tr >= m, qa, ca.if_else(R[0, 0] >= m, qb, ca.if_else(R[1, 1] >= m, qc, qd)))
    q = q / ca.norm_2(q)
    return ca.if_else(q[0] < 0, -q, q)


def angular_momentum_expr(Q, V, node_mass):
    """Angular momentum about the mass centre (CasADi) of nodal positions and velocities
    ``Q``, ``V`` (3 x nnodes): ``sum m_i (q_i - c) x v_i``."""
    m = ca.DM(np.asarray(node_mass, float).reshape(1, -1))
    c = ca.mtimes(Q, m.T) / float(np.sum(node_mass))
    r = Q - ca.repmat(c, 1, Q.size2())
    return ca.vertcat(ca.mtimes(r[1, :] * V[2, :] - r[2, :] * V[1, :], m.T),
                      ca.mtimes(r[2, :] * V[0, :] - r[0, :] * V[2, :], m.T),
                      ca.mtimes(r[0, :] * V[1, :] - r[1, :] * V[0, :], m.T))
