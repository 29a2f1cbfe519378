"""Finite-element plants: a :class:`Structure` as a CasADi-symbolic python-control system.

State ``x = [q; v]`` (nodal positions, node-major, then velocities),
``xdot = [v; M^-1 (f_ext(q, u) - f_int(q) - f_damp(q, v))]``.  The
right-hand side is a CasADi MX graph of mapped element kernels (the same
kernels the numeric engine evaluates), so python-control, the empirical
gramians, projection and C export all see one definition; full-order
trajectories are integrated by the energy-momentum method
(:meth:`FEPlant.free_response`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ConvergenceError, ParameterError, ShapeError, TrajectoryDivergedError
from ..systems import SymbolicSystem, check_vector

__all__ = ["FEPlant"]


class FEPlant(SymbolicSystem):
    """A finite-element structure as a ``control.NonlinearIOSystem``.

    Parameters
    ----------
    structure : Structure
    name : str, optional
    x_eq, u_eq : array_like, optional
        Equilibrium (default: the reference configuration at rest, zero input).
    dt_hint : float, optional
        Default step of simulations.
    meta : dict, optional
        Free information (the model file's configuration under ``"config"``).
    spec : dict, optional
        The validated structure description the plant was built from (used
        to pickle the plant cheaply).

    Attributes
    ----------
    structure : Structure
    x_eq, u_eq : ndarray
        Copies: editing a returned array leaves the plant unchanged (assign
        ``plant.x_eq = ...`` to change it).

    Examples
    --------
    >>> import sailctrl
    >>> plant = sailctrl.load_model("gossamer_case2")
    >>> X = plant.positions(plant.x_eq); X.shape[1]
    2
    """

    def __init__(self, structure, *, name=None, x_eq=None, u_eq=None, dt_hint=None, meta=None,
                 spec=None, integrator_options=None):
        s = structure
        self.structure = s
        self._spec = spec
        self.integrator_options = dict(integrator_options or {})
        n, m = 2 * s.ndof, s.ninputs
        x = ca.MX.sym("x", n)
        u = ca.MX.sym("u", m)
        q, v = x[:s.ndof], x[s.ndof:]
        f = s.casadi_internal_force(q, v)
        fext = s.casadi_external_force(q, u) if m or s.has_external_load else 0
        acc = ca.DM(1.0 / s.mass) * (fext - f)
        xdot = ca.vertcat(v, acc)
        C, y0 = s.output_matrix()
        y = ca.mtimes(ca.DM(C), x) + ca.DM(y0) if len(s.outputs) else ca.MX.zeros(0)
        axes = "xyz"[:s.dim]
        lab = s.node_labels
        states = [f"{lab[i]}_{a}" for i in range(s.nnodes) for a in axes] + \
                 [f"{lab[i]}_v{a}" for i in range(s.nnodes) for a in axes]
        inputs = [i.name for i in s.inputs]
        outputs = [o.name for o in s.outputs]
        xe = np.concatenate([s.q_ref, np.zeros(s.ndof)]) if x_eq is None else x_eq
        super().__init__(x, u, xdot, y, states=states, inputs=inputs, outputs=outputs, name=name,
                         x_eq=xe, u_eq=u_eq, dt_hint=dt_hint, meta=meta)
        self._C, self._y0 = C, y0
        self._integrator = None

    # -- conversions ------------------------------------------------------------------------
    @property
    def ndof(self):
        return self.structure.ndof

    @property
    def x_eq(self):
        """The equilibrium state, a copy (``nstates``)."""
        return self._x_eq.copy()

    @x_eq.setter
    def x_eq(self, value):
        self._x_eq = check_vector(value, self.nstates, "x_eq")      # a new array

    @property
    def u_eq(self):
        """The equilibrium input, a copy (``ninputs``)."""
        return self._u_eq.copy()

    @u_eq.setter
    def u_eq(self, value):
        self._u_eq = check_vector(value, self.ninputs, "u_eq")

    def state_from(self, positions, velocities=None):
        """State vector from nodal positions (and velocities), arrays ``nnodes x dim``."""
        s = self.structure
        P = np.asarray(positions, dtype=float)
        if P.shape != (s.nnodes, s.dim):
            raise ShapeError(f"positions must have shape ({s.nnodes}, {s.dim}), got {P.shape}")
        V = np.zeros_like(P) if velocities is None else np.asarray(velocities, dtype=float)
        if V.shape != P.shape:
            raise ShapeError(f"velocities must have shape ({s.nnodes}, {s.dim}), got {V.shape}")
        for name, A in (("positions", P), ("velocities", V)):
            bad = np.argwhere(~np.isfinite(A))
            if bad.size:
                i, d = bad[0]
                raise ShapeError(f"{name} must be finite, got {A[i, d]!r} at node {int(i)} "
                                 f"({s.node_labels[i]}), component {int(d)}")
        return np.concatenate([P.reshape(-1), V.reshape(-1)])

    def _x(self, x):
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != self.nstates:
            raise ShapeError(f"x must have {self.nstates} entries (last axis), got shape {x.shape}")
        return x

    def positions(self, x):
        """Nodal positions ``(nnodes, dim)`` of state ``x`` (``(..., nnodes, dim)`` for rows).

        A new array: editing it leaves ``x`` unchanged.
        """
        return self._nodal(x, slice(None, self.ndof))

    def velocities(self, x):
        """Nodal velocities ``(nnodes, dim)`` of state ``x`` (a new array, as :meth:`positions`)."""
        return self._nodal(x, slice(self.ndof, None))

    def _nodal(self, x, part):
        x = self._x(x)
        s = self.structure
        return x[..., part].reshape(x.shape[:-1] + (s.nnodes, s.dim)).copy()

    def _rows(self, x, fun):
        x = self._x(x)
        if x.ndim == 1:
            return fun(x)
        return np.array([fun(r) for r in x.reshape(-1, self.nstates)]).reshape(
            x.shape[:-1] + np.shape(fun(x.reshape(-1, self.nstates)[0])))

    # -- invariants -----------------------------------------------------------------------------
    def energy(self, x):
        """Kinetic + strain + penalty energy (J) of a state (or rows of states)."""
        return self._rows(x, self.structure.energy)

    def strain_energy(self, x):
        """Strain + penalty energy (J)."""
        return self._rows(x, lambda r: self.structure.strain_energy(r[:self.ndof]))

    def linear_momentum(self, x):
        """Total linear momentum (kg m/s), a dim-vector (rows for rows of states)."""
        return self._rows(x, self.structure.linear_momentum)

    def angular_momentum(self, x):
        """Angular momentum about the mass centre, inertial (scalar in 2-D, 3-vector in 3-D)."""
        return self._rows(x, self.structure.angular_momentum)

    def initial_state(self, nutation_deg=0.0):
        """The equilibrium state ``x_eq`` (no spin here: nutation must be 0)."""
        if nutation_deg:
            raise ParameterError(f"nutation_deg: this plant has no spinning equilibrium, so it must "
                                 f"be 0, got {nutation_deg!r}")
        return self.x_eq.copy()

    # -- impulses and trajectories --------------------------------------------------------------
    def impulse_state(self, x, du):
        """State just after an input impulse ``du`` (N s or N m s): ``x + [0; M^-1 B(q) du]``.

        Exact for this input-affine system: during an impulse the positions
        do not move, so only the velocities jump.
        """
        x = check_vector(x, self.nstates, "x")
        du = check_vector(du, self.ninputs, "du")
        s = self.structure
        extra = du[s.ninputs:]
        if np.any(extra):
            names = [self.input_labels[s.ninputs + i] for i in np.nonzero(extra)[0]]
            raise ParameterError(f"du: inputs {names} are not forces or torques and take no "
                                 f"impulse; got {extra[extra != 0].tolist()}")
        out = x.copy()
        if s.ninputs:
            out[s.ndof:] += (s.input_matrix(x[:s.ndof]) @ du[:s.ninputs]) / s.mass
        return out

    @property
    def integrator(self):
        """The plant's :class:`~sailctrl.integrate.EnergyMomentumIntegrator` (created once)."""
        if self._integrator is None:
            from ..integrate.energy_momentum import EnergyMomentumIntegrator
            self._integrator = EnergyMomentumIntegrator(self.structure, **self.integrator_options)
        return self._integrator

    def simulate_emm(self, x0, t_final, dt=None, u=None, raise_errors=True, run=""):
        """Energy-momentum trajectory from ``x0``; returns an :class:`EMMResult`."""
        dt = self.dt_hint if dt is None else dt
        if self.ninputs and u is None:
            u = self.u_eq
        return self.integrator.integrate(x0, t_final, dt, u=u, raise_errors=raise_errors, run=run)

    def _simulate(self, t_final, dt, x0, u=None, progress=False):
        """Hook of :func:`sailctrl.simulate`: an energy-momentum run as a SimulationResult.

        ``u`` is None (hold ``u_eq``), a constant input, or ``u(t, y)``
        evaluated at every sample from the current output and held (feedback).
        A Newton failure or divergence ends the arrays there (status -1,
        the message says why).
        """
        from ..simulation import SimulationResult
        x0 = check_vector(x0, self.nstates, "x0")
        s = self.structure
        C, y0 = self._C, self._y0
        applied = []                      # the callable's inputs, one per sample, as applied
        if s.ninputs == 0:
            uarg = None
        elif callable(u):
            m = self.ninputs

            def uarg(t, x):
                uk = np.asarray(u(t, C @ x + y0), dtype=float).reshape(-1)
                if uk.shape != (m,) or not np.all(np.isfinite(uk)):
                    raise ShapeError(f"u(t, y) must return {m} finite values, got {uk!r} at "
                                     f"t = {t:g} s")
                applied.append(uk)
                return uk
        else:
            uarg = self.u_eq if u is None else check_vector(u, self.ninputs, "u")
        res = self.integrator.integrate(x0, t_final, dt, u=uarg, raise_errors=False,
                                        run=self.name or "")
        good = np.all(np.isfinite(res.x), axis=1)
        last = res.x.shape[0] if good.all() else int(np.argmin(good))
        X, t = res.x[:last], res.t[:last]
        if s.ninputs == 0:
            U = np.zeros((last, self.ninputs))
        elif callable(u):
            # each sample's applied input (zero-order hold); the last sample, whose input no
            # step used, repeats the one before it - u is not called again
            U = np.array(applied[:last], dtype=float).reshape(-1, self.ninputs)
            if len(U) < last:
                U = np.vstack([U, U[-1:]])
        else:
            U = np.tile(uarg, (last, 1))
        Y = X @ C.T + y0 if len(s.outputs) else np.zeros((last, 0))
        status = 0 if res.success else -1
        return SimulationResult(
            t, X, Y, U, list(self.state_labels), list(self.input_labels),
            list(self.output_labels), status, "ok" if res.success else res.message,
            {"method": "energy-momentum", "dt": dt, "newton_iterations": res.newton_iterations,
             "step_cuts": res.step_cuts, "gonzalez": res.gonzalez,
             "regime_switches": res.regime_switches,
             "max_step": self.integrator.max_step})

    def free_response(self, X0, t_final, dt, u=None):
        """States of trajectories from initial states ``X0`` (rows) under constant input.

        Parameters
        ----------
        X0 : (k, n) or (n,) array
        t_final, dt : float
            Horizon and sample step (s); ``nsteps = round(t_final/dt)``.
        u : array_like, optional
            Constant input (default ``u_eq``).

        Returns
        -------
        (k, nsteps+1, n) float array

        Raises
        ------
        TrajectoryDivergedError
            A trajectory became non-finite or left the structure's neighbourhood.
        ConvergenceError
            The energy-momentum step's Newton iteration failed even after step cuts.
        """
        X0 = np.atleast_2d(np.asarray(X0, dtype=float))
        if X0.shape[1] != self.nstates:
            raise ShapeError(f"X0 must have {self.nstates} columns, got shape {X0.shape}")
        uc = self.u_eq if u is None else check_vector(u, self.ninputs, "u")
        if not self.structure.ninputs:
            uc = None
        out = None
        for i, x0 in enumerate(X0):
            run = f"{self.name or 'plant'} free response {i}"
            try:
                res = self.integrator.integrate(x0, t_final, dt, u=uc, raise_errors=True, run=run)
            except (ConvergenceError, TrajectoryDivergedError):
                raise
            if out is None:
                out = np.empty((X0.shape[0],) + res.x.shape)
            out[i] = res.x
        return out

    # -- pickling -------------------------------------------------------------------------------
    def __getstate__(self):
        if self._spec is None:
            return super().__getstate__()
        return {"spec": self._spec, "name": self.name, "x_eq": self.x_eq, "u_eq": self.u_eq,
                "dt_hint": self.dt_hint, "meta": self.meta,
                "integrator_options": self.integrator_options,
                "model_file": getattr(self, "model_file", None)}

    def __setstate__(self, state):
        if "spec" not in state:
            raise TypeError("an FEPlant built without a spec cannot be unpickled")
        from .files import structure_from_spec
        s = structure_from_spec(state["spec"])
        FEPlant.__init__(self, s, name=state["name"], x_eq=state["x_eq"], u_eq=state["u_eq"],
                         dt_hint=state["dt_hint"], meta=state["meta"], spec=state["spec"],
                         integrator_options=state["integrator_options"])
        if state.get("model_file"):
            self.model_file = state["model_file"]
