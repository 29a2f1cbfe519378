"""Terms shared by the hub-frame and film-frame reduced models: the hub's nodes and frame,
quaternions, the generalized forces of the element kernels on a basis (all elements, an ECSW
selection, or linearized groups), the hub torques, the solar pressure's body force and moment,
the hub outputs and the checks of a model's inputs.

(Split out of :mod:`sailctrl.reduction.floating` in session 21, which re-exports the public
names.)
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..errors import ParameterError, ShapeError
from .kinetic import skew

__all__ = ["hub_nodes", "hub_frame", "quat_to_matrix", "matrix_to_quat"]


def hub_nodes(structure, body=0):
    """Node indices rigidly bound to rigid body ``body`` (centre, cluster, attached)."""
    b = structure.rigid_bodies[body]
    return sorted(set([b.centre_node] + list(b.rim_nodes) + list(b.attached)))


def quat_to_matrix(q):
    """Rotation matrix of a scalar-first unit quaternion (numpy or CasADi)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    if isinstance(q, (ca.SX, ca.MX)):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def matrix_to_quat(R):
    """Scalar-first unit quaternion (w >= 0) of a rotation matrix."""
    R = np.asarray(R, dtype=float)
    K = np.array([[R[0, 0] - R[1, 1] - R[2, 2], R[1, 0] + R[0, 1], R[2, 0] + R[0, 2], R[2, 1] - R[1, 2]],
                  [R[1, 0] + R[0, 1], R[1, 1] - R[0, 0] - R[2, 2], R[2, 1] + R[1, 2], R[0, 2] - R[2, 0]],
                  [R[2, 0] + R[0, 2], R[2, 1] + R[1, 2], R[2, 2] - R[0, 0] - R[1, 1], R[1, 0] - R[0, 1]],
                  [R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], R[0, 0] + R[1, 1] + R[2, 2]]]) / 3
    vals, vecs = np.linalg.eigh(K)
    x, y, z, w = vecs[:, np.argmax(vals)]
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def hub_frame(P, V, rho_hub, m_hub):
    """Frame of a rigid node cluster: ``(R, x_o, v_o, omega)`` from positions/velocities.

    Weighted Kabsch fit of ``x_i = x_o + R rho_i`` over the cluster, then a
    least-squares fit of ``v_i = v_o + R (omega x rho_i)``.
    """
    w = m_hub / m_hub.sum()
    cb = w @ P
    rb = w @ rho_hub
    H = ((P - cb) * w[:, None]).T @ (rho_hub - rb)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    x_o = cb - R @ rb
    # v_i = v_o + R (omega x rho_i):  R^T v_i = V_o - [rho_i]x omega
    A = np.zeros((3 * len(P), 6))
    b = (V @ R).reshape(-1)
    for i, r in enumerate(rho_hub):
        A[3 * i:3 * i + 3, :3] = np.eye(3)
        A[3 * i:3 * i + 3, 3:] = -skew(r)
    sol = np.linalg.lstsq(A * np.repeat(np.sqrt(w), 3)[:, None], b * np.repeat(np.sqrt(w), 3),
                          rcond=None)[0]
    return R, x_o, R @ sol[:3], sol[3:]


def _selection(structure, hyper):
    """``[(group, element indices, weights)]``: every element at weight 1, or an ECSW."""
    if hyper is None:
        return [(g, np.arange(g.nel), np.ones(g.nel)) for g in structure.groups]
    return [(structure.groups[gi], idx, w) for gi, (idx, w) in hyper.selection.items()
            if len(idx)]


def _generalized_force(structure, Phi, rho_eq_flat, eta, etad, selection):
    """``-Phi^T f_int(rho, rho_dot)`` over the selected elements (SX)."""
    Q = 0
    for g, idx, w in selection:
        dofs = g.dofs[idx]                                     # nsel x ndofe
        Phi_e = Phi[dofs]                                      # nsel x ndofe x k
        if not np.any(Phi_e):
            continue                                           # elements inside the hub
        nsel, nde = dofs.shape
        Xe = _rows(rho_eq_flat, Phi, dofs, eta)
        Ve = _rows(np.zeros_like(rho_eq_flat), Phi, dofs, etad)
        fe = g.casadi_function().map(nsel)(Xe, Ve, ca.DM(g.parameters()[:, idx]))  # nde x nsel
        B = np.einsum("e,eik->kei", w, Phi_e).reshape(Phi.shape[1], -1)    # k x (nsel nde)
        Q = Q - ca.mtimes(ca.DM(sp.csc_matrix(B)), ca.vec(fe))
    return Q


def _check_groups(structure, names):
    names = tuple(names)
    known = [g.name for g in structure.groups]
    for n in names:
        if n not in known:
            raise ParameterError(f"linear_groups: no element group {n!r} (the structure has "
                                 f"{known})")
    return names


def _linearized_forces(structure, Phi, rho_eq_flat, names):
    """``(Phi^T f0, Phi^T K Phi, Phi^T C Phi)`` of the named groups' forces, tangent
    stiffness and damping matrix at the equilibrium ``rho_eq`` (body frame)."""
    k = Phi.shape[1]
    f0, Kq, Cq = np.zeros(k), np.zeros((k, k)), np.zeros((k, k))
    for g in structure.groups:
        if g.name not in names or g.nel == 0:
            continue
        Phi_e = Phi[g.dofs]                                    # nel x ndofe x k
        f0 += np.einsum("eik,ei->k", Phi_e, g.element_forces(rho_eq_flat))
        Kq += np.einsum("eik,eij,ejl->kl", Phi_e, g.element_tangents(rho_eq_flat), Phi_e)
        damped = _damped_strain(g, Phi_e, rho_eq_flat)
        if damped is not None:
            c, _, BP = damped
            Cq += np.einsum("ekl,ek,ekm->lm", BP, c, BP)
    return f0, 0.5 * (Kq + Kq.T), Cq


def _damped_strain(g, Phi_e, rho_eq_flat):
    """``(c, B, B Phi)`` of group ``g`` at the equilibrium: its strain-rate damping
    coefficients (nel x ns), strain gradient (nel x ns x ndofe) and that on the shapes
    ``Phi_e`` (nel x ns x k); None when the group does not damp."""
    Xe = g.gather(rho_eq_flat)
    c = g.damping(g.strain(Xe))
    if c is None:
        return None
    Bm = g.strain_grad(Xe)
    return c, Bm, np.einsum("eki,eil->ekl", Bm, Phi_e)


def _geometric_damping(structure, Phi, rho_eq_flat, names, relax_normal=None,
                       relax_weight="damping"):
    """The named groups' Kelvin-Voigt damping on the exact (Green) strain rate of
    ``rho_eq + Phi eta``: ``(C1, C2)`` with the damping matrix
    ``C(eta) = C0 + C1 . eta + C2 : eta eta`` (``C0`` that of :func:`_linearized_forces`).

    The strain is quadratic in the positions, so its rate ``E_dot = (B0 + H eta) eta_dot``
    (``B0 = B(rho_eq) Phi``, ``H_jl = Phi_j . d2E/dq2 . Phi_l``) and the dissipation
    ``eta_dot C(eta) eta_dot = sum c E_dot^2 >= 0`` are exact polynomials: ``C1[i, j, l] =
    sum c (B0_i H_jl + H_il B0_j)``, ``C2[i, j, l, m] = sum c H_il H_jm`` (sums over elements
    and strain components), their size ``k^3`` and ``k^4`` whatever the mesh.  The element's
    coefficients ``c`` stay those of its regime at the equilibrium (a slack one does not
    damp).  A force on the shapes only: it keeps angular momentum.

    ``relax_normal`` (a vector): the second-order rate ``H eta eta_dot`` relaxed by an
    in-plane velocity field ``v`` of the group's nodes (the plane normal to it): ``H`` is
    replaced by ``H - B_p A^-1 B_p^T c H``, ``B_p`` the strain rate of in-plane nodal
    velocities at the equilibrium and ``A = B_p^T c B_p`` (regularized by 1e-9 of its mean
    diagonal, for the in-plane rigid motions and undamped nodes), the field that dissipates
    least (a c-orthogonal projection, so ``C(eta)`` stays ``G^T c G``).

    ``relax_weight="elastic"``: the in-plane field instead keeps the film in elastic
    equilibrium (static condensation of the in-plane motion: ``c`` replaced by the
    elements' tangent moduli ``D`` at the equilibrium in ``A`` and ``B_p^T c H``, plus 1e-6
    of ``c`` so that, within the motions ``D`` does not resist -- a wrinkled triangle's
    compression, a slack one -- the field is the least-dissipating one): the limit
    ``beta omega -> 0`` of the quasi-static in-plane balance ``B_p^T (D E + c E_dot) = 0``
    (``beta`` the retardation time, ``omega`` the motion's frequency).  ``C(eta)`` stays
    ``G^T c G`` (positive semi-definite) and dissipates no less than the relaxation by ``c``
    (the least over in-plane fields); it may dissipate more than the unrelaxed rate."""
    k = Phi.shape[1]
    C1, C2 = np.zeros((k, k, k)), np.zeros((k, k, k, k))
    for g in structure.groups:
        if g.name not in names or g.nel == 0:
            continue
        Phi_e = Phi[g.dofs]                                    # nel x ndofe x k
        damped = _damped_strain(g, Phi_e, rho_eq_flat)
        if damped is None:
            continue
        c, Bm, B0 = damped
        H = np.einsum("eaj,ekab,ebl->ekjl", Phi_e, g.strain_hess(), Phi_e, optimize=True)
        if relax_normal is not None:
            W = c if relax_weight == "damping" else _condensation_weight(g, c, rho_eq_flat)
            H = _relaxed_rate(g, Bm, W, H, relax_normal, Phi.shape[0])
        cB0 = c[:, :, None] * B0
        C1 += np.einsum("eki,ekjl->ijl", cB0, H) + np.einsum("ekil,ekj->ijl", H, cB0)
        C2 += np.einsum("ek,ekil,ekjm->ijlm", c, H, H, optimize=True)
    return C1, C2


def _condensation_weight(g, c, rho_eq_flat):
    """``D + 1e-6 diag(c)`` (nel x ns x ns): the weight of the elastic in-plane relaxation,
    the group's tangent moduli at the equilibrium (see :func:`_geometric_damping`)."""
    D = g.tangent(g.strain(g.gather(rho_eq_flat)))
    D = np.nan_to_num(np.broadcast_to(D, (g.nel,) + D.shape[1:]))
    return D + 1e-6 * c[:, :, None] * np.eye(c.shape[1])


def _relaxed_rate(g, Bm, W, H, normal, ndof):
    """``H`` (nel x ns x k x k) less the part an in-plane nodal velocity field can cancel:
    the field minimizing ``sum E_dot . W E_dot`` (``W`` nel x ns the diagonal damping
    coefficients, or nel x ns x ns a full weight; see :func:`_geometric_damping`)."""
    import scipy.sparse.linalg as spl
    nel, ns, nde = Bm.shape
    k = H.shape[2]
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    E = np.stack([e1, np.cross(n, e1)], axis=1)                # 3 x 2, the plane
    rows = np.repeat(np.arange(nel * ns), nde)
    cols = np.repeat(g.dofs[:, None, :], ns, axis=1).reshape(-1)
    Bg = sp.csr_matrix((Bm.reshape(-1), (rows, cols)), shape=(nel * ns, ndof))
    nodes = np.unique(g.conn)
    Pm = sp.kron(sp.identity(len(nodes)), sp.csr_matrix(E))    # node dofs -> in-plane
    Bp = (Bg[:, (nodes[:, None] * 3 + np.arange(3)).ravel()] @ Pm).tocsc()
    if W.ndim == 2:
        Wm = sp.diags(W.reshape(-1))
    else:                                                      # nel blocks ns x ns
        r = np.arange(nel * ns).reshape(nel, ns)
        Wm = sp.csr_matrix((W.reshape(-1), (np.repeat(r, ns, axis=1).reshape(-1),
                                            np.tile(r, (1, ns)).reshape(-1))),
                           shape=(nel * ns, nel * ns))
    A = (Bp.T @ Wm @ Bp).tocsc()
    # the in-plane rigid motions strain nothing (the right-hand side has no part along
    # them); the regularization stays well below the 1e-6 c of an elastic weight
    reg = 1e-9 if W.ndim == 2 else 1e-13
    A = A + reg * A.diagonal().mean() * sp.identity(A.shape[0], format="csc")
    Hf = H.reshape(nel * ns, k * k)
    X = spl.splu(A).solve(np.asarray(Bp.T @ (Wm @ Hf)))
    return (Hf - Bp @ X).reshape(nel, ns, k, k)


def _rows(base, Phi, dofs, coeff):
    """``base[dofs] + Phi[dofs] coeff`` as an (ndofe x nsel) column-major SX block."""
    flat = dofs.reshape(-1)                                    # element-major
    M = sp.csc_matrix(Phi[flat])
    col = ca.DM(base[flat]) + ca.mtimes(ca.DM(M), coeff)
    return ca.reshape(col, dofs.shape[1], dofs.shape[0])


def _hub_torques(structure, body, model):
    """Axes of the structure's inputs, which must all be torques on rigid body ``body``."""
    axes = []
    for inp in structure.inputs:
        if inp.kind != "torque" or inp.body != body:
            raise ParameterError(f"input {inp.name!r}: only torques on the hub are supported "
                                 f"by the {model} model")
        axes.append(np.asarray(inp.axis, dtype=float))
    return axes


def _srp_body_force(srp, qa, rho, u_rcd):
    """Solar-pressure nodal forces (3 x ``srp.nnodes``, SX) on body-frame positions ``rho``
    of the load's nodes, the sunlight turned into the body frame by the quaternion ``qa``."""
    Rb = quat_to_matrix(qa / ca.norm_2(qa))
    return ca.reshape(srp.casadi_force(rho, u_rcd, sun=ca.mtimes(Rb.T, ca.DM(srp.sun))),
                      3, srp.nnodes)


def _moment_sum(rho, f):
    """``sum_i rho_i x f_i`` of nodal positions ``rho`` (3 n, stacked) and forces ``f``
    (3 x n), SX."""
    rh = ca.reshape(rho, 3, f.size2())
    return ca.sum2(ca.vertcat(rh[1, :] * f[2, :] - rh[2, :] * f[1, :],
                              rh[2, :] * f[0, :] - rh[0, :] * f[2, :],
                              rh[0, :] * f[1, :] - rh[1, :] * f[0, :]))


def _srp_terms(srp, qa, rho, u_rcd, m_node):
    """Solar pressure (and reflectivity control) on body-frame nodal positions ``rho`` (SX,
    3 nnodes), the sunlight turned into the body frame: ``(torque about the origin, forces
    (3 x nnodes))``, the uniform part (the mass centre's acceleration) removed, as the frame
    origin's motion is eliminated."""
    fb = _srp_body_force(srp, qa, rho, u_rcd)
    fb = fb - ca.mtimes(ca.sum2(fb), ca.DM(m_node / m_node.sum()).T)
    return _moment_sum(rho, fb), fb


def _hub_outputs(qa, om, p_om, omega_eq):
    """Outputs shared by the reduced sail models: unit quaternion, body rates and the
    nutation (hub spin axis, the equilibrium rates' direction as in the FE plant, vs H)."""
    w_eq = np.asarray(omega_eq, dtype=float)
    e_s = ca.DM(w_eq / np.linalg.norm(w_eq))
    nut = ca.atan2(ca.norm_2(ca.cross(e_s, p_om)), ca.dot(e_s, p_om))
    # the unit quaternion with q0 >= 0, as the plant's output (kinematics.quaternion_expr):
    # q and -q are one attitude, and the two models' q0..q3 are then one signal
    qn = qa / ca.norm_2(qa)
    return ([ca.if_else(qn[0] < 0, -qn, qn), om, nut],
            ["q0", "q1", "q2", "q3", "wx", "wy", "wz", "nutation"])


def _checked_frame_inputs(structure, basis, rho_eq, body, model):
    """``(Phi, rho_eq, hub)`` of a reduced sail model's arguments, checked: a 3-D structure,
    ``basis`` (ndof, k) with zero hub rows, ``rho_eq`` (nnodes, 3); ShapeError naming them."""
    s = structure
    if s.dim != 3:
        raise ShapeError(f"{model} needs a 3-D structure, got dim = {s.dim}")
    nd, nn = s.ndof, s.nnodes
    Phi = np.asarray(basis, dtype=float)
    if Phi.ndim != 2 or Phi.shape[0] != nd:
        raise ShapeError(f"basis must have shape ({nd}, k), got {Phi.shape}")
    hub = hub_nodes(s, body)
    hub_dofs = (np.array(hub)[:, None] * 3 + np.arange(3)).ravel()
    if np.any(Phi[hub_dofs]):
        raise ShapeError("basis rows of hub nodes must be zero (the hub is the frame)")
    rho_eq = np.asarray(rho_eq, dtype=float)
    if rho_eq.shape != (nn, 3):
        raise ShapeError(f"rho_eq must have shape ({nn}, 3), got {rho_eq.shape}")
    return Phi, rho_eq, hub
