"""Hub-frame (floating-frame) reduced models of spinning finite-element structures.

A spinning sail's inertial nodal coordinates are not low-dimensional for
large attitude changes (physics.md section 3).  Here the hub -- a rigid
cluster of the finite-element structure -- carries a body frame; every node
is written ``x_i = x_o + R rho_i`` with ``rho_i = rho_eq,i + Phi_i eta``
(hub nodes fixed in the frame, ``Phi_i = 0``), and the state is::

    z = [quaternion (4, scalar first, body -> inertial), omega (3, body rates),
         eta (k), eta_dot (k)]

The hub attitude and rates stay exact; only the flexible coordinates are
reduced.  The equations are Lagrange's (Euler-Poincare for the rotation),
derived symbolically by CasADi from the kinetic energy::

    T = 1/2 sum_i m_i |omega x rho_i + rho_dot_i|^2 - |omega x S + S_dot|^2 / (2 M),
    S = sum_i m_i rho_i,

(the second term eliminates the frame origin's motion at zero total linear
momentum: Routh reduction of the cyclic translation), and the generalized
elastic and damping forces ``Q = -Phi^T f_int(rho, rho_dot)`` of the same
element kernels as the full plant, over all elements or over an ECSW
selection (:mod:`sailctrl.reduction.hyper`).  The mass moments of ``T`` are
precomputed, so the model's cost grows with ``k`` and the number of sampled
elements only.  The rotating-frame (centrifugal, Coriolis, Euler) terms are
all in ``T``.  Angular momentum about the mass centre, ``R dT/domega``, is
conserved without input; energy ``T + V`` without damping.

The terms both this model and the film-frame model use (the hub's frame, quaternions, the
element forces on a basis, the hub torques, solar pressure, outputs) are in
:mod:`sailctrl.reduction.frame_terms`; the public ones are importable from here too.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ConvergenceError, ParameterError, ShapeError
from ..systems import SymbolicSystem
from .frame_terms import (_check_groups, _checked_frame_inputs, _generalized_force,
                          _hub_outputs, _hub_torques, _linearized_forces, _selection,
                          _srp_terms, hub_frame, hub_nodes, matrix_to_quat, quat_to_matrix)
from .kinetic import lagrange_rhs as _lagrange_rhs
from .kinetic import mass_moments as _mass_moments
from .kinetic import moment_terms
from .kinetic import state_equations as _state_equations

__all__ = ["FloatingFrameModel", "hub_nodes", "hub_frame", "quat_to_matrix",
           "matrix_to_quat", "relative_equilibrium"]


def equilibrium_attitude(plant, rho_eq, hub, m_node):
    """The hub's unit quaternion (scalar first, ``q0 >= 0``) at ``plant.x_eq``: the attitude
    part of a reduced sail model's ``z_eq``, so that its default run starts where the plant's
    does (with solar pressure the Sun's angle depends on it).  Identity for a plant without
    ``x_eq``."""
    x = getattr(plant, "x_eq", None)
    if x is None:
        return np.array([1.0, 0.0, 0.0, 0.0])
    x = np.asarray(x, dtype=float)
    nd = x.size // 2
    P, V = x[:nd].reshape(-1, 3), x[nd:].reshape(-1, 3)
    hub = np.asarray(hub)
    R = hub_frame(P[hub], V[hub], np.asarray(rho_eq, dtype=float).reshape(-1, 3)[hub],
                  np.asarray(m_node, dtype=float)[hub])[0]
    return matrix_to_quat(R)


def _stiff_scheme():
    """Default time integration of hub-frame models (``sailctrl.simulate``): they keep film
    and tether modes of ~100 rad/s next to the 0.1 rad/s nutation, so an A-stable implicit
    midpoint rule at two steps per sample instead of hundreds of explicit substeps."""
    from ..integrate_batch import ImplicitMidpoint
    return ImplicitMidpoint(substeps=2)


class FloatingFrameModel(SymbolicSystem):
    """Hub-frame reduced model (see module docstring).

    Parameters
    ----------
    plant : sailctrl.fem.FEPlant
        A 3-D finite-element plant with a rigid hub; its structure's inputs
        must be hub torques (body axes).  A plant with solar pressure
        (``plant.srp``) brings it along, with its reflectivity inputs: the
        same kernel on the reconstructed film, the sunlight turned into the
        body frame, the mass centre's share removed (every triangle is
        evaluated; ECSW does not cover it).
    basis : array_like (ndof, k)
        Flexible basis ``Phi`` of body-frame displacements (rows of hub
        nodes must be zero).
    rho_eq : array_like (nnodes, 3)
        Body-frame nodal positions of the spinning relative equilibrium.
    omega_eq : array_like (3,)
        Body rates at that equilibrium.
    hyper : ECSW, optional
        Element selection and weights (default every element).
    node_outputs : list of (label, node, axis, offset)
        Extra outputs ``axis . rho_node - offset`` (e.g. tip out-of-plane
        deflection in the hub frame).
    body : int
        Which rigid body is the hub.
    equilibrium_correction : bool
        Subtract the reduced residual at ``(eta, omega) = (0, omega_eq)`` so the
        equilibrium is exact (its size is ``self.residual_eq``).

    Attributes
    ----------
    V, W : ndarray (ndof, k)
        Flexible basis and its mass-weighted left inverse (``W^T V = I``):
        ``eta = W^T (rho - rho_eq)``.
    """

    def __init__(self, plant, basis, rho_eq, omega_eq, *, hyper=None, node_outputs=(),
                 body=0, equilibrium_correction=True, linear_groups=(), name=None):
        s = plant.structure
        Phi, rho_eq, hub = _checked_frame_inputs(s, basis, rho_eq, body, "FloatingFrameModel")
        nn = s.nnodes
        k = Phi.shape[1]
        torques = _hub_torques(s, body, "hub-frame")
        m_node = np.asarray(s.mass, dtype=float).reshape(nn, 3)[:, 0]
        Phin = Phi.reshape(nn, 3, k)
        Mt = m_node.sum()
        moments = _mass_moments(m_node, rho_eq, Phin)
        Mee = Phi.T @ (np.asarray(s.mass)[:, None] * Phi)

        qa = ca.SX.sym("quat", 4)
        om = ca.SX.sym("omega", 3)
        eta = ca.SX.sym("eta", k)
        etad = ca.SX.sym("eta_dot", k)
        srp = getattr(plant, "srp", None)
        nt = len(torques)
        n_rcd = len(srp.sets) if srp is not None else 0
        u = ca.SX.sym("u", nt + n_rcd)
        J, A, S = moment_terms(moments, eta)
        hrel, Sd = ca.mtimes(A, etad), ca.mtimes(ca.DM(moments[1]), etad)
        corr = ca.cross(om, S) + Sd
        T = 0.5 * ca.dot(om, ca.mtimes(J, om)) + ca.dot(om, hrel) \
            + 0.5 * ca.dot(etad, ca.mtimes(ca.DM(Mee), etad)) - ca.dot(corr, corr) / (2 * Mt)
        p_om = ca.gradient(T, om)
        p_eta = ca.gradient(T, etad)
        linear_groups = _check_groups(s, linear_groups)
        selection = [(g, idx, w) for g, idx, w in _selection(s, hyper)
                     if g.name not in linear_groups]
        Qg = _generalized_force(s, Phi, rho_eq.reshape(-1), eta, etad, selection)
        if linear_groups:
            f0, Kq, Cq = _linearized_forces(s, Phi, rho_eq.reshape(-1), linear_groups)
            Qg = Qg - ca.DM(f0) - ca.mtimes(ca.DM(Kq), eta) - ca.mtimes(ca.DM(Cq), etad)
        tau = 0
        for a, uj in zip(torques, ca.vertsplit(u)[:nt]):
            tau = tau + ca.DM(a) * uj
        rhs_om, rhs_eta = _lagrange_rhs(T, om, eta, etad, p_om, p_eta, tau, Qg)
        self.residual_eq = 0.0
        if equilibrium_correction:
            res = ca.Function("res", [om, eta, etad], [rhs_eta])
            r0 = np.asarray(res(np.asarray(omega_eq, float), np.zeros(k), np.zeros(k))).ravel()
            self.residual_eq = float(np.linalg.norm(r0))
            rhs_eta = rhs_eta - ca.DM(r0)
        if srp is not None:
            # solar pressure (and reflectivity control) on the reconstructed film
            rho = ca.DM(rho_eq.reshape(-1)) + ca.mtimes(ca.DM(Phi), eta)
            tau_srp, fb = _srp_terms(srp, qa, rho, u[nt:] if n_rcd else None, m_node)
            rhs_om = rhs_om + tau_srp
            rhs_eta = rhs_eta + ca.mtimes(ca.DM(Phi.T), ca.vec(fb))
        mass = ca.jacobian(ca.vertcat(p_om, p_eta), ca.vertcat(om, etad))
        z, zdot = _state_equations(qa, om, eta, etad, rhs_om, rhs_eta, mass)
        ys, labels = _hub_outputs(qa, om, p_om, omega_eq)
        for label, node, axis, offset in node_outputs:
            a = np.asarray(axis, dtype=float)
            row = a @ Phin[node]
            ys.append(float(a @ rho_eq[node] - offset) + ca.dot(ca.DM(row), eta))
            labels.append(label)
        y = ca.vertcat(*ys)
        states = ["q0", "q1", "q2", "q3", "wx", "wy", "wz"] + [f"eta{i + 1}" for i in range(k)] + \
                 [f"eta{i + 1}_dot" for i in range(k)]
        inputs = [i.name for i in s.inputs] + list(plant.input_labels[nt:nt + n_rcd])
        z_eq = np.concatenate([equilibrium_attitude(plant, rho_eq, hub, m_node),
                               np.asarray(omega_eq, float), np.zeros(2 * k)])
        super().__init__(z, u, zdot, y, states=states, inputs=inputs, outputs=labels,
                         name=name or f"{plant.name}_hubframe", x_eq=z_eq,
                         u_eq=np.zeros(nt + n_rcd), dt_hint=plant.dt_hint)
        self._set_common(plant, z, z_eq, p_om, T, mass, Phi, Mee, rho_eq, omega_eq, hub,
                         m_node, hyper, "hub_frame", _stiff_scheme())

    def _set_common(self, plant, z, z_eq, p_om, T, mass, Phi, Mee, rho_eq, omega_eq, hub,
                    m_node, hyper, method, integrator_hint):
        """The attributes every reduced sail model carries (after SymbolicSystem.__init__)."""
        self.z_eq = z_eq
        self.integrator_hint = integrator_hint
        self._p_om = ca.Function("h_body", [z], [p_om])
        self._T = ca.Function("kinetic", [z], [T])
        self._mass = ca.Function("mass", [z], [ca.densify(mass)])
        self.plant = plant
        self.ndof = Phi.shape[0]
        self.hsv = None
        self.error_bound = None
        self.method = method
        self.notes = []
        self.model_file = getattr(plant, "model_file", None)
        self.model_overrides = dict(getattr(plant, "model_overrides", None) or {})
        self.full_state_labels = list(plant.state_labels)
        self.V = Phi
        self.W = (np.asarray(plant.structure.mass)[:, None] * Phi) @ np.linalg.inv(Mee)
        self.rho_eq = rho_eq
        self.omega_eq = np.asarray(omega_eq, dtype=float)
        self.hub = hub
        self.m_node = m_node
        self.hyper = hyper
        self.k = Phi.shape[1]

    # -- state maps -----------------------------------------------------------------------------
    def reduce_state(self, x):
        """Hub-frame reduced state of a full plant state (zero total linear momentum assumed;
        rows of full states give rows of reduced ones)."""
        if np.ndim(x) == 2:
            return np.array([self.reduce_state(row) for row in np.asarray(x, dtype=float)])
        R, om, rho, rhod = self._hub_frame_of(x)
        eta = self.W.T @ (rho - self.rho_eq).reshape(-1)
        etad = self.W.T @ rhod.reshape(-1)
        return np.concatenate([matrix_to_quat(R), om, eta, etad])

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
        om, eta, etad = z[4:7], z[7:7 + k], z[7 + k:]
        rho = self.rho_eq + (self.V @ eta).reshape(-1, 3)
        rhod = (self.V @ etad).reshape(-1, 3)
        return self._inertial_state(quat_to_matrix(q), om, rho, rhod)

    def _hub_frame_of(self, x):
        """``(R, omega, rho, rho_dot)``: hub attitude and rates, and the body-frame nodal
        positions and velocities (relative to the frame) of a full plant state."""
        x = np.asarray(x, dtype=float)
        nd = self.ndof
        if x.shape != (2 * nd,):
            raise ShapeError(f"x must have shape ({2 * nd},) (a full plant state), got {x.shape}")
        P = x[:nd].reshape(-1, 3)
        Vn = x[nd:].reshape(-1, 3)
        R, x_o, v_o, om = hub_frame(P[self.hub], Vn[self.hub], self.rho_eq[self.hub],
                                    self.m_node[self.hub])
        rho = (P - x_o) @ R
        return R, om, rho, (Vn - v_o) @ R - np.cross(om, rho)

    def _inertial_state(self, R, om, rho, rhod):
        """Full plant state of body-frame positions and relative velocities (mass centre at
        the origin, at rest)."""
        Mt = self.m_node.sum()
        S = self.m_node @ rho
        Sd = self.m_node @ rhod
        x_o = -R @ S / Mt
        v_o = -R @ (np.cross(om, S) + Sd) / Mt
        P = x_o + rho @ R.T
        V = v_o + (np.cross(om, rho) + rhod) @ R.T
        return np.concatenate([P.reshape(-1), V.reshape(-1)])

    # -- persistence (sailctrl.load_rom reads it back, export_c generates its C) ----------
    @property
    def full_nstates(self):
        return 2 * self.ndof

    def describe(self):
        """JSON-compatible metadata; the extra functions as CasADi serializations."""
        return {"class": "hub_frame", "name": self.name, "method": self.method,
                "nstates": self.nstates, "full_nstates": self.full_nstates,
                "ninputs": self.ninputs, "noutputs": self.noutputs,
                "state_labels": list(self.state_labels), "input_labels": list(self.input_labels),
                "output_labels": list(self.output_labels),
                "full_state_labels": self.full_state_labels, "error_bound": None,
                "dt_hint": self.dt_hint, "notes": list(self.notes), "model_file": self.model_file,
                "model_overrides": getattr(self, "model_overrides", {}),
                "meta": {"residual_eq": self.residual_eq, "k": self.k},
                "h_body": self._p_om.serialize(), "kinetic": self._T.serialize(),
                "mass": self._mass.serialize() if self._mass is not None else None}

    def extra_arrays(self):
        """Arrays beyond V, W, x_eq, u_eq that the state maps need."""
        return {"rho_eq": self.rho_eq, "omega_eq": self.omega_eq, "m_node": self.m_node,
                "hub": np.asarray(self.hub, dtype=float), "z_eq": self.z_eq}

    def save(self, path):
        """Save to directory ``path`` (arrays, JSON, CasADi serialization; no pickles)."""
        from ..export.files import save_rom
        return save_rom(self, path)

    def __getstate__(self):
        """Pickled as :meth:`save` writes it (function, description, arrays), so a worker
        process gets the whole reduced model back (state maps, integrator; no plant)."""
        arrays = {"V": self.V, "W": self.W, "x_eq": self.x_eq,
                  "u_eq": np.asarray(self.u_eq, dtype=float), "hsv": self.hsv}
        arrays.update(self.extra_arrays())
        return {"fun": self.to_casadi().serialize(), "info": self.describe(), "arrays": arrays}

    def __setstate__(self, state):
        obj = type(self).from_saved(ca.Function.deserialize(state["fun"]), state["info"],
                                    state["arrays"])
        self.__dict__.update(obj.__dict__)

    @classmethod
    def from_saved(cls, fun, info, arrays):
        """Rebuild from :func:`sailctrl.load_rom`'s pieces (no plant needed)."""
        obj = cls.__new__(cls)
        z = ca.SX.sym("z", fun.size1_in(0)) if fun.is_a("SXFunction") else ca.MX.sym(
            "z", fun.size1_in(0))
        u = (ca.SX if fun.is_a("SXFunction") else ca.MX).sym("u", fun.size1_in(1))
        zdot, y = fun(z, u)
        SymbolicSystem.__init__(obj, z, u, zdot, y, states=info["state_labels"],
                                inputs=info["input_labels"], outputs=info["output_labels"],
                                name=info["name"], x_eq=arrays["z_eq"], u_eq=arrays["u_eq"],
                                dt_hint=info.get("dt_hint"))
        obj.plant = None
        obj.integrator_hint = _stiff_scheme()
        obj.V, obj.W = arrays["V"], arrays["W"]
        obj.ndof = obj.V.shape[0]
        obj.k = obj.V.shape[1]
        obj.rho_eq, obj.omega_eq = arrays["rho_eq"], arrays["omega_eq"]
        obj.m_node, obj.z_eq = arrays["m_node"], arrays["z_eq"]
        obj.hub = [int(h) for h in arrays["hub"]]
        obj.hsv, obj.error_bound = arrays.get("hsv"), None
        obj.method = info.get("method") or "hub_frame"
        obj.notes, obj.model_file = list(info.get("notes", [])), info.get("model_file")
        obj.model_overrides = dict(info.get("model_overrides") or {})
        obj.full_state_labels = info.get("full_state_labels")
        obj.residual_eq = info.get("meta", {}).get("residual_eq", 0.0)
        obj.hyper = None
        obj._p_om = ca.Function.deserialize(info["h_body"])
        obj._T = ca.Function.deserialize(info["kinetic"])
        obj._mass = ca.Function.deserialize(info["mass"]) if info.get("mass") else None
        return obj

    def angular_momentum(self, z):
        """Inertial angular momentum about the mass centre, ``R(q) dT/domega``."""
        z = np.asarray(z, dtype=float)
        R = quat_to_matrix(z[:4] / np.linalg.norm(z[:4]))
        return R @ self.body_angular_momentum(z)

    @property
    def body_momentum_function(self):
        """CasADi function ``h(z)``: the angular momentum about the mass centre in hub axes."""
        return self._p_om

    def body_angular_momentum(self, z):
        """Angular momentum about the mass centre in hub axes, ``dT/domega`` (N m s)."""
        z = np.asarray(z, dtype=float)
        if z.shape != (self.nstates,):
            raise ShapeError(f"z must be one state of shape ({self.nstates},), got {z.shape}")
        return np.asarray(self._p_om(z)).ravel()

    def mass_matrix(self, z):
        """Mass matrix at state ``z`` in the velocities ``[omega (3), q_dot (nq)]`` (``nq =
        (nstates - 7) / 2``: ``eta_dot`` here, ``[g_dot, eta_dot]`` for film-frame models),
        ``(3 + nq, 3 + nq)``: the Hessian of the kinetic energy in them, the matrix the
        accelerations are solved with."""
        z = np.asarray(z, dtype=float)
        if z.shape != (self.nstates,):
            raise ShapeError(f"z must be one state of shape ({self.nstates},), got {z.shape}")
        if self._mass is None:
            raise ParameterError(f"{self.name}: saved without its mass matrix (an older file); "
                                 "rebuild the reduced model")
        return np.asarray(self._mass(z), dtype=float)

    def kinetic_energy(self, z):
        return float(self._T(np.asarray(z, dtype=float)))


def relative_equilibrium(plant, omega, *, body=0, tol=1e-10, max_iter=50):
    """Body-frame shape of a free structure spinning steadily at body rates ``omega``.

    Newton on the hub-frame equations with every flexible DOF as a
    coordinate (``Phi`` = identity on non-hub DOFs), starting from the
    reference shape.  Returns ``rho_eq (nnodes, 3)``.
    """
    s = plant.structure
    nd = s.ndof
    hub = hub_nodes(s, body)
    free = np.setdiff1d(np.arange(nd), (np.array(hub)[:, None] * 3 + np.arange(3)).ravel())
    Phi = np.zeros((nd, free.size))
    Phi[free, np.arange(free.size)] = 1.0
    rho = s.X.astype(float).copy()             # the body frame is the reference frame
    omega = np.asarray(omega, dtype=float)
    for it in range(max_iter):
        model = FloatingFrameModel(plant, Phi, rho, omega, equilibrium_correction=False)
        k = model.k
        z, u, zdot, _ = model.symbols()
        eta = z[7:7 + k]
        f = ca.Function("eq", [z, u], [zdot[7 + k:], ca.jacobian(zdot[7 + k:], eta)])
        r, Jm = f(model.z_eq, np.zeros(model.ninputs))
        r = np.asarray(r).ravel()
        if np.linalg.norm(r) <= tol * max(1.0, np.linalg.norm(omega) ** 2):
            return rho
        d = np.linalg.solve(np.asarray(Jm), -r)
        rho = rho + (Phi @ d).reshape(-1, 3)
    raise ConvergenceError(f"relative_equilibrium: Newton did not converge in {max_iter} "
                           f"iterations (residual {np.linalg.norm(r):.3g})")
