"""Film-frame reduced models: the hub frame plus an exact rigid rotation of the film.

Why (issue 5's diagnosis, measured on the coarse sail): a linear basis in the
hub frame writes the film's tilt relative to the hub (up to 4 deg after a
1 N m s torque pulse) as ``u = theta x r``, which stretches the film by
``theta^2 / 2``: the reconstructed membrane then stores 100-1000x the true
strain energy, the stiff film's Kelvin-Voigt damping eats the hub-nutation
mode, and the second-order in-plane shortening that the center tethers feel
is lost.  The reduced model is right to 1.5 % at a 0.001 N m pulse and 35 %
off at 0.01 N m, where the full plant is still linear to 4 %.

Here the film nodes (every node not bound to the hub) are written::

    rho_i = c + R_f(g) (r_i + Phi_i eta),      r_i = rho_eq,i - c,

with ``c`` the film's mass centre at equilibrium (hub frame), ``R_f`` a
rotation parametrized by its Cayley-Gibbs-Rodrigues vector ``g`` (smooth at
zero, singular only at a half turn), and ``Phi`` film-frame shapes from which
the film's rigid rotations about ``c`` are removed (mass-orthogonal), so the
frame is a mean-axis (Tisserand-like) frame to first order.  The state is::

    z = [quaternion (4), omega (3), g (3), eta (k), g_dot (3), eta_dot (k)]

(``k`` shapes, ``3 + k`` flexible coordinates).  The kinetic energy is the
hub-frame model's (:mod:`sailctrl.reduction.floating`) with the film's mass
moments taken in the film frame, whose angular velocity is
``Omega = R_f^T omega + omega_f``: its cost does not grow with the mesh.
Element forces:

- elements inside the film are evaluated in the film frame on
  ``r + Phi eta`` (objective elements: no moment on the frame);
- elements between hub and film (the center tethers) on the exact
  hub-frame positions, their generalized forces ``-J^T f`` by reverse mode;
- ``linear_groups`` (default the membrane, see
  :class:`~sailctrl.reduction.floating.FloatingFrameModel`): force, tangent and
  damping matrix about the equilibrium, projected once.  The tangent is that of
  each element's regime at the equilibrium (taut, wrinkled or slack): the
  linearized film does not wrinkle or slacken further, and can carry compression
  where the nonlinear one would wrinkle.  That is the price of not stretching
  the film through a linear basis (issue 5's diagnosis above).
  ``linear_groups=()`` keeps the membrane nonlinear on ``r + Phi eta``,
  over the elements and weights of an ECSW (``hyper``) so that its cost does
  not grow with the mesh.

When the membrane must stay nonlinear (measured on the coarse sail, 2000 s,
against the full plant at a 0.25 s step): with solar pressure on (Sun 17 deg
off the spin axis) the pressure billows the film by millimetres, which
strains it by ~1e-5 against its ~1e-6 working strain, so the film's tension
and the pressure's torque follow the billow to second order.  The linearized
membrane misses that: hub-rate NRMSE 10 % after a 0.01 N m pulse and 10 %
after a 0.25 deg nutation (0.1 % without solar pressure), where the nonlinear
membrane (24 shapes, ECSW 44 of 84 triangles) is at 2.3 % and 3.7 %, and
1 % instead of 4 % for a reflectivity switch.  The price: a 200k-instruction
right-hand side (the linear model: 55k) and ~10x the wall time.

Angular momentum ``R dT/domega`` is conserved without input (the potential
depends on hub-frame positions only); energy without damping.

The frame's geometry (the Cayley rotation, the Kabsch fit, the film-frame shapes) is in
:mod:`sailctrl.reduction.film_geometry`; its public names are importable from here too.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ParameterError, ShapeError
from .film_geometry import (_cayley_vector, _checked_quadratic, _low_rank, cayley,
                            cayley_rate_matrix, film_frame_basis, film_frame_fit, film_reference,
                            film_rotation_fields)
from .floating import FloatingFrameModel, equilibrium_attitude
from .frame_terms import (_check_groups, _checked_frame_inputs, _generalized_force,
                          _geometric_damping, _hub_outputs, _hub_torques, _linearized_forces,
                          _moment_sum,
                          _selection, _srp_body_force, matrix_to_quat, quat_to_matrix)
from .kinetic import (film_mass_matrix, lagrange_rhs, mass_moments, moment_terms, skew,
                      state_equations)
from .manifold import quadratic_jacobian, quadratic_monomials

__all__ = ["FilmFrameModel", "cayley", "cayley_rate_matrix", "default_linear_groups",
           "film_frame_basis", "film_frame_fit", "film_reference", "film_rotation_fields"]


#: the damping of linearized elements a film-frame model can take (``FilmFrameModel(damping=)``)
DAMPING = ("linear", "exact", "relaxed", "condensed")


def film_scheme(nonlinear_membrane=False):
    """Default time integration of film-frame models (``sailctrl.simulate``): classical RK4,
    compiled, substeps with ``h rho(A) <= 1.5`` at the equilibrium.  Unlike hub-frame models
    they keep no stiff film modes (the coarse sail's 12-shape model: rho(A) = 3.8 rad/s, the
    membrane's in-plane modes are not in its film-frame shapes), so an explicit step is
    cheaper than the implicit midpoint rule: 600 s in 0.07 s compiled (0.53 s in CasADi's
    virtual machine) vs 1.25 s, and 14x closer to a fine reference.  At ``h rho = 1.5`` RK4
    damps the fastest mode itself (a 12-shape model's 5.1 rad/s mode loses ~9 % of its
    amplitude per second, about its physical damping); the hub rates' NRMSE against the full
    plant did not change between ``h rho`` 0.5 and 2.5 on the held-out scenarios.

    ``nonlinear_membrane``: ``h rho(A) <= 0.2`` at the equilibrium instead.  A nonlinear
    membrane stiffens as wrinkled film goes taut: along a 5 deg nutation of the coarse sail
    (12 shapes, ECSW) rho(A) went from 1.3 rad/s at the equilibrium to 9.2, and RK4 at the
    linear models' bound diverged within 30 s on the 0.1 N m pulses and the 5 deg nutation."""
    from ..integrate_batch import CasadiRK
    return CasadiRK("rk4", target=0.2 if nonlinear_membrane else 1.5)


def default_linear_groups(structure):
    """The groups a film-frame model linearizes by default: the membrane, when there is one."""
    return tuple(g.name for g in structure.groups if g.name == "membrane")


def _nonlinear_membrane(groups, linear_groups):
    """True when a membrane group of the structure is not among the linearized ones."""
    return any(g.name == "membrane" and g.name not in linear_groups for g in groups)


class FilmFrameModel(FloatingFrameModel):
    """Hub-frame reduced model with an exact film rotation (see module docstring).

    Parameters
    ----------
    plant, rho_eq, omega_eq, hyper, node_outputs, body, equilibrium_correction, name :
        as for :class:`~sailctrl.reduction.floating.FloatingFrameModel`.
    basis : array_like (ndof, k)
        Film-frame displacement shapes (hub rows zero); the film's rigid
        rotations about its mass centre are projected out (mass inner
        product) and the result mass-orthonormalized: ``V``.
    linear_groups : sequence of str
        Element groups (inside the film) taken as their tangent about the
        equilibrium; default ``("membrane",)`` when the structure has one;
        ``()``: none (the film's groups on ``r + Phi eta``, over ``hyper``'s
        elements and weights when given).
    srp_hyper : sailctrl.reduction.srp_hyper.SRPHyper, optional
        With solar pressure on: the few membrane triangles (and weights) the pressure is
        evaluated on; default all of them.
    linear_tethers : bool
        The elements between hub and film (the center tethers) taken as their tangent
        about the equilibrium in ``(g, eta)`` (``tether_terms``: force, stiffness and damping)
        instead of their exact kernel on the exact hub-frame positions (default False).  For
        tethers that stay taut (pretensioned): a linear basis moves the film's inner edge
        along straight lines, so the exact kernel stretches the tethers at second order where
        the plant's film moves in, and the model's nutation stiffens with amplitude far more
        than the plant's (README "Pretensioned center tethers").  Not for tethers that go
        slack (their tangent carries compression).
    quadratic : array_like (ndof, k (k + 1) / 2), optional
        Second-order shapes ``Psi2`` of a quadratic manifold (:mod:`sailctrl.reduction.manifold`):
        the film nodes at ``r + Phi eta + Psi2 q(eta)``, ``q`` the products ``eta_j eta_l``
        (``j <= l``, :func:`~sailctrl.reduction.manifold.quadratic_monomials`), made
        mass-orthogonal to ``Phi`` and the film's rigid rotations (so ``eta = W^T d`` stays
        exact).  The kinetic energy (its mass moments, quartic in ``eta``), the elements
        evaluated in the film frame and the center tethers then see the second-order motion;
        linearized groups keep their energy to second order in ``eta``
        (``f0 . (Phi eta + Psi2 q) + eta K eta / 2``).  The shapes' block of the mass matrix
        then depends on ``eta``.  Default None: a linear basis.
    damping : {"linear", "exact", "relaxed", "condensed"}
        The linearized elements' damping: about the equilibrium (default "linear"), or on
        the exact strain rate of the model's nodes ("exact": their elastic force stays the
        tangent, their dissipation is the plant's on the model's motion).  For the
        linearized groups (the membrane's Kelvin-Voigt damping, on the Green strain rate of
        ``r + Phi eta``) a damping matrix ``C0 + C1 . eta + C2 : eta eta``
        (``linear_terms["C1"]``, ``["C2"]``; sizes ``k^3``, ``k^4`` whatever the mesh), exactly
        the plant's damping of those elements on the shapes as long as they keep the regime
        of the equilibrium (a slack triangle does not damp).  An out-of-plane shape of a flat
        film strains it only at second order, so its damping about the equilibrium is nil
        where the plant's grows with the square of its amplitude.  "relaxed": the same with
        the second-order strain rate relaxed by the film's in-plane motion, which a linear
        basis lacks: the part of it that an in-plane velocity field of the film's nodes (in
        the plane normal to the spin axis) can cancel is removed, the one that dissipates
        least (the in-plane motion of a wrinkled film, free of elastic stiffness in
        compression) -- the least dissipation.  "condensed": relaxed instead by the in-plane
        motion that keeps the film in elastic equilibrium (the tangent moduli of each
        triangle's regime at the equilibrium; within what they leave free -- a wrinkled
        triangle's compression, a slack one -- the least-dissipating motion): the limit of the
        quasi-static in-plane balance for a retardation time short against the motion's
        period (0.01 s against 20-60 s), its dissipation no less than "relaxed"'s (README
        "Session 25").  With
        ``linear_tethers`` (both), the center tethers' damping is their exact kernel's on the
        exact hub-frame positions (taut only), less its value at rest: a twist of the film
        stretches them only at second order.  Forces on the flexible coordinates: angular
        momentum is kept, energy never grows.
    potential : callable or None
        An extra conservative potential ``potential(eta)`` of the shape coordinates (a CasADi
        expression of the symbol ``eta``), its gradient subtracted from the shapes'
        generalized force -- e.g. :class:`~sailctrl.reduction.closure.RelaxedMembrane`.
        Energy then includes ``potential(eta)``; angular momentum is unchanged.

    Attributes (besides those below): ``linear_terms`` -- ``{"f0", "K", "C"}``, the
    linearized groups' projected force, stiffness and damping (their energy is
    ``f0 . mu + mu K mu / 2`` with ``mu`` = :meth:`manifold_coordinates`, ``eta`` or on a
    quadratic manifold ``(eta, B q(eta))``, where K and C are zero outside the ``eta``
    block; with ``damping`` other than "linear" C is the whole damping matrix in ``mu``
    and ``"C1"``, ``"C2"`` its terms linear and quadratic in ``mu``), or None; ``quadratic`` --
    ``Psi2`` as used (or None); ``tether_terms`` -- with ``linear_tethers``,
    ``{"f0", "K", "C"}``: the hub-film elements' projected internal force at the equilibrium
    and their stiffness and damping in ``xi = (g, eta)`` (energy ``f0 . xi + xi K xi / 2``),
    else None.

    Attributes
    ----------
    V, W : ndarray (ndof, k)
        Film-frame shapes and their mass-weighted left inverse.
    c : ndarray (3,)
        Film mass centre at equilibrium, hub frame.
    film : ndarray of int
        Film nodes.
    k : int
        Shapes (columns of ``V``); the model has ``3 + k`` flexible coordinates.
    """

    def __init__(self, plant, basis, rho_eq, omega_eq, *, hyper=None, node_outputs=(),
                 body=0, equilibrium_correction=True, linear_groups=None, name=None,
                 potential=None, srp_hyper=None, linear_tethers=False, quadratic=None,
                 damping="linear"):
        s = plant.structure
        Phi, rho_eq, hub = _checked_frame_inputs(s, basis, rho_eq, body, "FilmFrameModel")
        nn = s.nnodes
        film, c, r = film_reference(rho_eq, hub, np.asarray(s.mass, float).reshape(nn, 3)[:, 0])
        if linear_groups is None:
            linear_groups = default_linear_groups(s)
        linear_groups = _check_groups(s, linear_groups)
        torques = _hub_torques(s, body, "film-frame")
        m_node = np.asarray(s.mass, dtype=float).reshape(nn, 3)[:, 0]
        mq = np.repeat(m_node, 3)
        Mt, Mf = m_node.sum(), m_node[film].sum()
        # film-frame shapes: rigid film rotations removed, mass-orthonormal
        Phi = film_frame_basis(Phi, r, film, m_node)
        k = Phi.shape[1]
        Psi2 = _checked_quadratic(quadratic, Phi, r, film, m_node)
        # the shapes' positions are linear in mu = (eta, B q(eta)), Psi2 = U B its exact
        # low-rank factorization (mass-weighted SVD): the augmented basis Psi = [Phi, U]
        # (U empty on a linear basis), k + rank(Psi2) coordinates in the kinetic terms
        U, Bq = _low_rank(Psi2, mq)
        Psi = np.hstack([Phi, U])
        kk = Psi.shape[1]
        Psin = Psi.reshape(nn, 3, kk)
        mf = np.where(np.isin(np.arange(nn), film), m_node, 0.0)
        moments = mass_moments(mf, r, Psin)          # the film's, in the film frame (about c)
        Mpp = Psi.T @ (mq[:, None] * Psi)
        Mee = Mpp[:k, :k]
        rh = rho_eq[hub]
        mh = m_node[hub]
        J_hub = np.eye(3) * np.einsum("i,id,id->", mh, rh, rh) - np.einsum("i,id,ie->de", mh, rh, rh)
        S_hub = mh @ rh

        qa = ca.SX.sym("quat", 4)
        om = ca.SX.sym("omega", 3)
        g = ca.SX.sym("g", 3)
        eta = ca.SX.sym("eta", k)
        gd = ca.SX.sym("g_dot", 3)
        etad = ca.SX.sym("eta_dot", k)
        srp = getattr(plant, "srp", None)
        nt = len(torques)
        n_rcd = len(srp.sets) if srp is not None else 0
        u = ca.SX.sym("u", nt + n_rcd)
        Rf = cayley(g)
        Bg = cayley_rate_matrix(g)
        om_f = ca.mtimes(Bg, gd)
        Om = ca.mtimes(Rf.T, om) + om_f
        if kk > k:
            mu = ca.vertcat(eta, ca.mtimes(ca.DM(Bq), quadratic_monomials(eta)))
            Dm = ca.jacobian(mu, eta)                 # kk x k, d mu / d eta
            mud = ca.mtimes(Dm, etad)
        else:
            mu, Dm, mud = eta, None, etad
        Jf, Af, Sf = moment_terms(moments, mu)
        S1 = moments[1]
        hrel, Sfd = ca.mtimes(Af, mud), ca.mtimes(ca.DM(S1), mud)
        a = ca.mtimes(Rf.T, ca.cross(om, ca.DM(c)))
        T_film = 0.5 * ca.dot(Om, ca.mtimes(Jf, Om)) + ca.dot(Om, hrel) \
            + 0.5 * ca.dot(mud, ca.mtimes(ca.DM(Mpp), mud)) + 0.5 * Mf * ca.dot(a, a) \
            + ca.dot(a, ca.cross(Om, Sf) + Sfd)
        S_tot = ca.DM(S_hub) + Mf * ca.DM(c) + ca.mtimes(Rf, Sf)
        corr = ca.cross(om, S_tot) + ca.mtimes(Rf, ca.cross(om_f, Sf) + Sfd)
        T = 0.5 * ca.dot(om, ca.mtimes(ca.DM(J_hub), om)) + T_film - ca.dot(corr, corr) / (2 * Mt)
        xi, xid = ca.vertcat(g, eta), ca.vertcat(gd, etad)
        p_om = ca.gradient(T, om)
        p_xi = ca.gradient(T, xid)

        # forces ------------------------------------------------------------------------------
        in_film = np.isin(np.arange(nn), film)
        internal, mixed = [], []
        for grp, idx, w in _selection(s, hyper):
            if grp.name in linear_groups:
                continue
            nodes_in = in_film[grp.conn[idx]]
            allf = nodes_in.all(axis=1)
            anyf = nodes_in.any(axis=1)
            if np.any(allf):
                internal.append((grp, idx[allf], w[allf]))
            if np.any(anyf & ~allf):
                mixed.append((grp, idx[anyf & ~allf], w[anyf & ~allf]))
        for grp in s.groups:
            if grp.name in linear_groups and not in_film[grp.conn].all():
                raise ParameterError(f"linear_groups: group {grp.name!r} has elements that touch "
                                     "the hub; only groups inside the film can be linearized")
        r_flat = r.reshape(-1)
        # generalized forces in mu, taken to eta by Dm^T (virtual work) at the end
        Q_eta = _generalized_force(s, Psi, r_flat, mu, mud, internal) + ca.DM.zeros(kk)
        self.linear_terms = None
        self.tether_terms = None
        if not isinstance(linear_tethers, (bool, np.bool_)):
            raise ParameterError(f"linear_tethers must be True or False, got {linear_tethers!r}")
        if not isinstance(damping, str) or damping not in DAMPING:
            raise ParameterError(f"damping must be one of {DAMPING}, got {damping!r}")
        exact_damping = damping != "linear"
        if exact_damping and not (linear_groups or linear_tethers):
            raise ParameterError(f"damping={damping!r}: the model linearizes no element (no "
                                 "linear_groups, no linear_tethers; its nonlinear elements "
                                 "already damp on the exact strain rate)")
        if linear_tethers and not mixed:
            raise ParameterError("linear_tethers: the structure has no elements between hub and "
                                 "film (center tethers) to linearize")
        if linear_groups:
            f0, Kq, Cq = _linearized_forces(s, Psi, r_flat, linear_groups)
            C_mu = Cq.copy()                 # the whole damping matrix in mu (exact damping)
            # on a quadratic manifold the linearized groups keep their energy to second order
            # in eta, f0 . (Phi eta + Psi2 q) + eta K eta / 2: the terms of K and C in Psi2
            # (cubic, quartic) would need the elements' higher derivatives, which cancel them
            # for an in-plane motion that keeps the film unstretched (measured with them, taut
            # sail: 48 % instead of 3.8 % after a 0.01 N m pulse)
            Kq[k:, :] = Kq[:, k:] = Cq[k:, :] = Cq[:, k:] = 0.0
            self.linear_terms = {"f0": f0, "K": Kq, "C": Cq}
            Q_eta = Q_eta - ca.DM(f0) - ca.mtimes(ca.DM(Kq), mu)
            if exact_damping and k:
                # the strain is quadratic in mu (the positions are linear in it), so is the
                # damping matrix: C(mu) = C0 + C1 . mu + C2 : mu mu, exact, on the manifold too
                C1, C2 = _geometric_damping(
                    s, Psi, r_flat, linear_groups,
                    relax_normal=omega_eq if damping in ("relaxed", "condensed") else None,
                    relax_weight="elastic" if damping == "condensed" else "damping")
                self.linear_terms.update(C=C_mu, C1=C1, C2=C2)
                # rows i * kk + j of the flattened tensors
                dC = ca.mtimes(ca.DM(C1.reshape(kk * kk, kk)), mu) \
                    + ca.mtimes(ca.DM(C2.reshape(kk * kk, kk * kk)), ca.kron(mu, mu))
                Q_eta = Q_eta - ca.mtimes(ca.DM(C_mu) + ca.reshape(dC, kk, kk).T, mud)
            else:
                Q_eta = Q_eta - ca.mtimes(ca.DM(Cq), mud)
        if Dm is not None:
            Q_eta = ca.mtimes(Dm.T, Q_eta)
        self.potential = potential
        if potential is not None:
            if not callable(potential):
                raise ParameterError(f"potential must be a callable of eta, got "
                                     f"{type(potential).__name__}")
            if not k:
                raise ParameterError("potential: the model has no shapes (eta) to act on")
            Q_eta = Q_eta - ca.gradient(potential(eta), eta)
        Q = ca.vertcat(ca.DM.zeros(3), Q_eta) if k else ca.DM.zeros(3)

        film_coords = {}

        def film_coord(i):
            """Film-frame position ``s_i = r_i + Psi_i mu`` of film node ``i`` (formed once)."""
            if i not in film_coords:
                film_coords[i] = ca.DM(r[i]) + ca.mtimes(ca.DM(Psin[i]), mu)
            return film_coords[i]

        def node_pos(i):
            if not in_film[i]:
                return ca.DM(rho_eq[i]), ca.DM.zeros(3)
            si = film_coord(i)
            return (ca.DM(c) + ca.mtimes(Rf, si),
                    ca.mtimes(Rf, ca.cross(om_f, si) + ca.mtimes(ca.DM(Psin[i]), mud)))
        # hub-film elements: -J^T f by the virtual displacement of a film node,
        # d rho_i = R_f (B dg x s_i + Psi_i Dm d eta), summed per node
        node_force = {}
        for grp, idx, w in mixed:
            Xs, Vs = [], []
            for e in idx:
                pv = [node_pos(int(n)) for n in grp.conn[e]]
                Xs.append(ca.vertcat(*[p for p, _ in pv]))
                Vs.append(ca.vertcat(*[v for _, v in pv]))
            X, Vv = ca.horzcat(*Xs), ca.horzcat(*Vs)
            fe = grp.casadi_function().map(len(idx))(X, Vv, ca.DM(grp.parameters()[:, idx]))
            fe = fe * ca.repmat(ca.DM(w).T, fe.size1(), 1)
            for col, e in enumerate(idx):
                for a, nd in enumerate(grp.conn[e]):
                    if in_film[nd]:
                        fa = fe[3 * a:3 * a + 3, col]
                        node_force[int(nd)] = node_force.get(int(nd), 0) + fa
        if node_force:
            q_rot, q_eta = 0, 0
            for nd, fn in node_force.items():
                fl = ca.mtimes(Rf.T, fn)                         # film axes
                q_rot = q_rot + ca.cross(film_coord(nd), fl)
                q_eta = q_eta + ca.mtimes(ca.DM(Psin[nd].T), fl)
            if Dm is not None:
                q_eta = ca.mtimes(Dm.T, q_eta)
            Qm = ca.vertcat(ca.mtimes(Bg.T, q_rot), q_eta)
            if linear_tethers:
                # their tangent about the equilibrium: Qm = dV/dxi exactly (virtual work of
                # the internal forces), so its Jacobian in xi is V's Hessian and the linear
                # force derives from V's quadratic expansion (conservative; the damping part
                # dissipates)
                q0, jx, jv = ca.Function("tethers_tangent", [xi, xid],
                                         [Qm, ca.jacobian(Qm, xi), ca.jacobian(Qm, xid)])(
                    np.zeros(3 + k), np.zeros(3 + k))
                if exact_damping:
                    # their damping on the exact strain rate: the exact kernel's force less
                    # its value at rest (rates zero), whose first order is jv xid
                    Qd = Qm - ca.substitute(Qm, xid, ca.DM.zeros(3 + k))
                    Qm = q0 + ca.mtimes(jx, xi) + Qd
                else:
                    Qm = q0 + ca.mtimes(jx, xi) + ca.mtimes(jv, xid)
                self.tether_terms = {"f0": np.asarray(q0).ravel(), "K": np.asarray(jx),
                                     "C": np.asarray(jv)}
            Q = Q - Qm
        tau = 0
        for ax, uj in zip(torques, ca.vertsplit(u)[:nt]):
            tau = tau + ca.DM(ax) * uj
        rhs_om, rhs_xi = lagrange_rhs(T, om, xi, xid, p_om, p_xi, tau, Q)
        self.residual_eq = 0.0
        if equilibrium_correction:
            res = ca.Function("res", [om, xi, xid], [rhs_xi])
            r0 = np.asarray(res(np.asarray(omega_eq, float), np.zeros(3 + k),
                                np.zeros(3 + k))).ravel()
            self.residual_eq = float(np.linalg.norm(r0))
            rhs_xi = rhs_xi - ca.DM(r0)
        self.srp_hyper = srp_hyper
        if srp is not None:
            # the pressure on the membrane triangles (all, or an ECSW's few with weights,
            # sailctrl.reduction.srp_hyper), evaluated on their nodes only; the uniform part
            # (the mass centre's acceleration, which the frame's origin does not follow)
            # removed through the craft's first mass moment S_tot
            sel = (np.arange(len(srp.conn)) if srp_hyper is None
                   else np.asarray(srp_hyper.elements, dtype=int))
            nodes = np.unique(srp.conn[sel])
            sub = srp.subset(sel, None if srp_hyper is None else srp_hyper.weights, nodes)
            rho_s = ca.vertcat(*[node_pos(int(i))[0] for i in nodes])
            fb = _srp_body_force(sub, qa, rho_s, u[nt:] if n_rcd else None)
            F_srp, c_m = ca.sum2(fb), S_tot / Mt
            rhs_om = rhs_om + _moment_sum(rho_s, fb) - ca.cross(c_m, F_srp)
            rhs_xi = rhs_xi + ca.jtimes(rho_s, xi, ca.vec(fb), True) \
                - ca.jtimes(c_m, xi, F_srp, True)
        if Dm is None:
            mass, D = film_mass_matrix(J_hub, Jf, Af, Sf, S1, Mee, Mf, Mt, c, S_tot, Rf, Bg)
        else:
            # the velocity maps through Dm: eta-dependent shapes' block, Cholesky of it all
            mass, D = film_mass_matrix(J_hub, Jf, ca.mtimes(Af, Dm), Sf,
                                       ca.mtimes(ca.DM(S1), Dm),
                                       ca.mtimes(Dm.T, ca.mtimes(ca.DM(Mpp), Dm)), Mf, Mt, c,
                                       S_tot, Rf, Bg)
        z, zdot = state_equations(qa, om, xi, xid, rhs_om, rhs_xi, mass, D)
        ys, labels = _hub_outputs(qa, om, p_om, omega_eq)
        for label, node, axis, offset in node_outputs:
            ax = ca.DM(np.asarray(axis, dtype=float))
            ys.append(ca.dot(ax, node_pos(int(node))[0]) - float(offset))
            labels.append(label)
        y = ca.vertcat(*ys)
        gl = ["film_g1", "film_g2", "film_g3"]
        el = [f"eta{i + 1}" for i in range(k)]
        states = ["q0", "q1", "q2", "q3", "wx", "wy", "wz"] + gl + el + \
            [f"{lab}_dot" for lab in gl + el]
        inputs = [i.name for i in s.inputs] + list(plant.input_labels[nt:nt + n_rcd])
        z_eq = np.concatenate([equilibrium_attitude(plant, rho_eq, hub, m_node),
                               np.asarray(omega_eq, float), np.zeros(2 * (3 + k))])
        from ..systems import SymbolicSystem
        zdot, y = ca.cse(zdot), ca.cse(y)
        SymbolicSystem.__init__(self, z, u, zdot, y, states=states, inputs=inputs,
                                outputs=labels, name=name or f"{plant.name}_filmframe", x_eq=z_eq,
                                u_eq=np.zeros(nt + n_rcd), dt_hint=plant.dt_hint)
        self._set_common(plant, z, z_eq, p_om, T, mass, Phi, Mee, rho_eq, omega_eq, hub,
                         m_node, hyper, "film_frame",
                         film_scheme(_nonlinear_membrane(s.groups, linear_groups)))
        self.film = film
        self.c = c
        self.linear_groups = linear_groups
        self.linear_tethers = bool(linear_tethers)
        self.damping = damping
        self.quadratic = Psi2 if Psi2.shape[1] else None
        self._mu_map = Bq

    # -- state maps -----------------------------------------------------------------------------
    def _r(self):
        r = self.rho_eq - self.c
        r[self.hub] = 0.0
        return r

    def reduce_state(self, x):
        """Film-frame reduced state of a full plant state (zero total linear momentum assumed;
        rows of full states give rows of reduced ones)."""
        if np.ndim(x) == 2:
            return np.array([self.reduce_state(row) for row in np.asarray(x, dtype=float)])
        k = self.k
        R, om, rho, rhod = self._hub_frame_of(x)
        r = self._r()
        Rf, sf = film_frame_fit(rho, r, self.film, self.m_node, self.c)
        d = sf - r
        d[self.hub] = 0.0
        eta = self.W.T @ d.reshape(-1)        # exact on a quadratic manifold too (Psi2 _|_ V)
        # R_f^T rho_dot_i = omega_f x s_i + P_i(eta) eta_dot: weighted least squares
        f = self.film
        Vf = (rhod @ Rf)[f]
        Phin = self._tangent(eta).reshape(-1, 3, k)[f]
        w = np.sqrt(np.repeat(self.m_node[f], 3))
        Am = np.concatenate([-skew(sf[f]), Phin], axis=2)
        sol = np.linalg.lstsq(Am.reshape(-1, 3 + k) * w[:, None], Vf.reshape(-1) * w,
                              rcond=None)[0]
        gv = _cayley_vector(Rf)
        gd = np.linalg.solve(cayley_rate_matrix(gv), sol[:3])
        return np.concatenate([matrix_to_quat(R), om, gv, eta, gd, sol[3:]])

    def reconstruct(self, z):
        """Full plant state (mass centre at the origin, at rest) of a reduced state (rows of
        reduced states give rows of full ones)."""
        z = np.asarray(z, dtype=float)
        if z.ndim == 2:
            return np.array([self.reconstruct(row) for row in z])
        k = self.k
        if z.shape != (self.nstates,):
            raise ShapeError(f"z must have shape ({self.nstates},), got {z.shape}")
        q = z[:4] / np.linalg.norm(z[:4])
        om = z[4:7]
        gv, eta = z[7:10], z[10:10 + k]
        gd, etad = z[10 + k:13 + k], z[13 + k:]
        Rf = cayley(gv)
        om_f = cayley_rate_matrix(gv) @ gd
        disp = self.V @ eta
        if getattr(self, "quadratic", None) is not None:
            disp = disp + self.quadratic @ quadratic_monomials(eta)
        sf = self._r() + disp.reshape(-1, 3)
        rho = self.rho_eq.copy()
        rho[self.film] = self.c + sf[self.film] @ Rf.T
        rhod = np.zeros_like(rho)
        rhod[self.film] = (np.cross(om_f, sf[self.film])
                           + (self._tangent(eta) @ etad).reshape(-1, 3)[self.film]) @ Rf.T
        return self._inertial_state(quat_to_matrix(q), om, rho, rhod)

    def manifold_coordinates(self, eta):
        """``mu``: the coordinates the kinetic and linearized terms are written in -- ``eta``,
        and on a quadratic manifold ``(eta, B q(eta))`` with ``Psi2 = U B`` (``U`` the
        mass-orthonormal range of ``Psi2``)."""
        eta = np.asarray(eta, dtype=float)
        B = getattr(self, "_mu_map", None)
        if B is None or not B.size:
            return eta
        return np.concatenate([eta, B @ quadratic_monomials(eta)])

    def _tangent(self, eta):
        """``d s / d eta`` (ndof x k): ``V``, plus ``Psi2 dq/deta`` on a quadratic manifold."""
        if getattr(self, "quadratic", None) is None:
            return self.V
        return self.V + self.quadratic @ quadratic_jacobian(eta)

    # -- persistence ------------------------------------------------------------------------
    def describe(self):
        info = super().describe()
        info["class"] = "film_frame"
        info["meta"] = {"residual_eq": self.residual_eq, "k": self.k,
                        "linear_groups": list(self.linear_groups),
                        "linear_tethers": bool(self.linear_tethers),
                        "damping": getattr(self, "damping", "linear"),
                        "quadratic": getattr(self, "quadratic", None) is not None}
        pot = getattr(self, "potential", None)
        if pot is not None:
            info["meta"]["potential"] = (pot.describe() if hasattr(pot, "describe")
                                         else {"kind": type(pot).__name__})
        elif getattr(self, "potential_info", None):     # a loaded model saved again
            info["meta"]["potential"] = self.potential_info
        hy = getattr(self, "srp_hyper", None)
        if hy is not None or getattr(self, "srp_hyper_info", None):
            info["meta"]["srp_hyper"] = hy.describe() if hy is not None else self.srp_hyper_info
        return info

    def extra_arrays(self):
        out = super().extra_arrays()
        out.update(c=self.c, film=np.asarray(self.film, dtype=float))
        if getattr(self, "quadratic", None) is not None:
            out["quadratic"] = self.quadratic
        return out

    @classmethod
    def from_saved(cls, fun, info, arrays):
        obj = super().from_saved(fun, info, arrays)
        obj.method = info.get("method") or "film_frame"
        obj.c = np.asarray(arrays["c"], dtype=float)
        obj.film = np.asarray(arrays["film"]).astype(int)
        obj.linear_groups = tuple(info.get("meta", {}).get("linear_groups", ()))
        obj.linear_tethers = bool(info.get("meta", {}).get("linear_tethers", False))
        obj.damping = info.get("meta", {}).get("damping", "linear")
        q = arrays.get("quadratic")
        obj.quadratic = None if q is None else np.asarray(q, dtype=float)
        obj._mu_map = None if q is None else _low_rank(obj.quadratic,
                                                       np.repeat(obj.m_node, 3))[1]
        # the potential is in the saved function; its description (not the callable) is kept
        obj.potential = None
        obj.potential_info = info.get("meta", {}).get("potential")
        obj.srp_hyper = None                  # the selected triangles are in the saved function
        obj.srp_hyper_info = info.get("meta", {}).get("srp_hyper")
        obj.integrator_hint = film_scheme("membrane" not in obj.linear_groups)
        return obj
