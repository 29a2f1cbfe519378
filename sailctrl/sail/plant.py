"""The sail plant: an :class:`~sailctrl.fem.FEPlant` with hub-frame outputs.

State ``x = [q; v]``: inertial absolute nodal positions and velocities of all
nodes (membrane, corners, tips, tether anchors, hub cluster), as for every
finite-element plant.  Inputs ``tx, ty, tz``: hub torque about the hub's body
axes (N m), applied as pure couples on the hub cluster (:mod:`sailctrl.fem.rigid`);
with solar pressure on and ``srp.rcd_width > 0`` also ``refl1..refl4``: the
state (0 reflective .. 1 diffuse) of the reflectivity-control strip along each
petal's outer edge (:mod:`sailctrl.sail.srp`).

Outputs (all CasADi expressions of ``x``, so ``plant.output`` and the
symbolic plant agree; :meth:`SailPlant.outputs` evaluates them on rows):

* ``q0..q3``: hub attitude, unit Hamilton quaternion (scalar first, ``q0 >= 0``)
  of the rotation ``R`` taking body to inertial coordinates.  ``R`` is read
  from the hub cluster's three axis-node pairs (``R = P(t) P_ref^T`` with the
  pair directions as columns of ``P``), the same construction the torque
  inputs use; the body axes are the reference x, y, z axes;
* ``wx, wy, wz``: hub body rates (rad/s), ``w = R^T 1/2 sum_i a_i x da_i/dt``
  over the unit pair directions ``a_i`` (exact for a rigid cluster);
* ``nutation``: angle (rad) between the hub's spin axis and the total
  angular momentum about the mass centre; the spin axis is the direction of
  the hub rates at the spinning equilibrium (body frame; with the hub's
  product of inertia tilted ``meta["equilibrium"]["hub_tilt_rad"]`` from
  body z), so the output is zero at equilibrium;
* ``tip1_w..tip4_w``: z coordinate (m) of each tip mass relative to the hub
  centre, in the hub body frame (out-of-plane deflection, positive along the
  spin axis);
* ``strain_energy``: elastic energy of membranes and tethers (J), without
  the hub's penalty links.

``x_eq`` is the spinning relative equilibrium at ``spin.rate_rpm`` at
``t = 0`` (positions of the rotating-frame equilibrium, velocities
``Omega e_z x r``); ``u_eq = 0``.  With a product of inertia the hub spins
slightly tilted at equilibrium: its spin axis is tilted from body z by
``plant.meta["equilibrium"]["hub_tilt_rad"]`` (1.04 deg for the default sail).

The plant's integrator is :class:`~sailctrl.sail.integrator.SailIntegrator`; the hub's
attitude and the angular momentum from nodal states are in :mod:`sailctrl.sail.kinematics`.
"""

from __future__ import annotations

import time
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ParameterError, ShapeError, finite_number
from ..fem.backend import CASADI
from ..fem.membrane import membrane_energy, membrane_strain
from ..fem.plant import FEPlant
from ..fem.schema import integration_step
from ..fem.truss import truss_energy, truss_strain
from ..systems import SymbolicSystem, check_vector
from .integrator import SailIntegrator
from .kinematics import (_quat_from_R, _rotation_expr, angular_momentum_expr,
                         hub_rotation_from_nodes)

__all__ = ["SailPlant", "OUTPUTS", "SailIntegrator", "angular_momentum_expr",
           "hub_rotation_from_nodes"]

_OUTPUT_CHUNK = 256       # samples per call of the compiled output map

OUTPUTS = ["q0", "q1", "q2", "q3", "wx", "wy", "wz", "nutation",
           "tip1_w", "tip2_w", "tip3_w", "tip4_w", "strain_energy"]

_EQ_CACHE = {}


def _rcd_sets(config, geometry, source):
    """Element sets of the reflectivity-control devices (checked before anything is built)."""
    from ..errors import ModelFileError
    from .srp import rcd_element_sets
    width = config["srp"]["rcd_width"]
    if not width > 0:
        return []
    if not config["srp"]["enabled"]:
        raise ModelFileError(f"{source}: srp.rcd_width: reflectivity-control devices act through "
                             f"solar pressure; set srp.enabled = true (or rcd_width = 0)")
    return rcd_element_sets(geometry, width, source)


class SailPlant(FEPlant):
    """The spinning square sail as a finite-element plant (see the module docstring).

    Build it with ``sailctrl.load_model("ikaros")``.

    Attributes
    ----------
    geometry : :class:`~sailctrl.sail.builder.SailGeometry`
    omega : float
        Spin rate of the relative equilibrium, rad/s.
    meta["equilibrium"] : dict
        How ``x_eq`` was found (method, iterations, residual, hub tilt).
    """

    def __init__(self, structure, geometry, config, *, x_eq, name=None, source="",
                 eq_info=None):
        s = structure
        self.structure = s
        self.geometry = geometry
        self.config = config
        self.source = source
        self._spec = None
        sim = config["simulation"]
        self.integrator_options = {"tol": sim["tol"], "max_step": integration_step(sim),
                                   "max_iter": 12}
        self.omega = config["spin"]["rate_rpm"] * 2 * np.pi / 60.0
        self.hub = s.rigid_bodies[0]
        #: the hub cluster and the tether anchors bound to it (one rigid body)
        self.rigid_nodes = np.array([self.hub.centre_node] + list(self.hub.rim_nodes)
                                    + list(geometry.anchor), dtype=int)
        self.srp = None
        sets = _rcd_sets(config, geometry, source)
        if config["srp"]["enabled"]:
            from .srp import SRPLoad
            mem = s.group("membrane")
            self.srp = SRPLoad(mem.conn, s.nnodes, config["srp"], control_sets=sets)
        #: membrane element indices of each reflectivity-control input (refl1..refl4)
        self.rcd_sets = sets
        nt = s.ninputs
        n, m = 2 * s.ndof, nt + len(sets)
        x = ca.MX.sym("x", n)
        u = ca.MX.sym("u", m)
        q, v = x[:s.ndof], x[s.ndof:]
        f = s.casadi_internal_force(q, v)
        fext = s.casadi_external_force(q, u[:nt])
        if self.srp is not None:
            fext = fext + self.srp.casadi_force(q, u[nt:] if sets else None)
        xdot = ca.vertcat(v, ca.DM(1.0 / s.mass) * (fext - f))
        # the hub's spin axis in body axes: the direction of the equilibrium's hub rates
        w_eq = np.asarray(ca.Function("w_b", [x], [self._output_expr(x)[4:7]])(x_eq)).ravel()
        self.spin_axis_body = w_eq / np.linalg.norm(w_eq)
        y = self._output_expr(x, self.spin_axis_body)
        lab = s.node_labels
        states = [f"{lab[i]}_{a}" for i in range(s.nnodes) for a in "xyz"] + \
                 [f"{lab[i]}_v{a}" for i in range(s.nnodes) for a in "xyz"]
        SymbolicSystem.__init__(self, x, u, xdot, y, states=states,
                                inputs=[i.name for i in s.inputs]
                                + [f"refl{k + 1}" for k in range(len(sets))],
                                outputs=list(OUTPUTS),
                                name=name, x_eq=x_eq, u_eq=np.zeros(m), dt_hint=sim["dt"],
                                meta={"config": config, "equilibrium": dict(eq_info or {})})
        self._integrator = None
        self.meta["dof"] = s.ndof
        self.meta["nodes"] = s.nnodes
        self.meta["elements"] = {g.name: g.nel for g in s.groups}
        yeq = self.outputs(self.x_eq)
        sb = self.spin_axis_body
        self.meta["equilibrium"]["hub_tilt_rad"] = float(np.arctan2(np.hypot(sb[0], sb[1]), sb[2]))
        self.meta["equilibrium"]["tip_w_m"] = yeq[8:12].tolist()
        self.meta["equilibrium"]["strain_energy_J"] = float(yeq[12])

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_config(cls, cfg, source="<solar_sail>"):
        """Build the structure, find the spinning equilibrium, return the plant."""
        import json

        from .builder import build_structure
        from .equilibrium import spinning_equilibrium
        s, geo, _ = build_structure(cfg, source)
        omega = cfg["spin"]["rate_rpm"] * 2 * np.pi / 60.0
        hub = s.rigid_bodies[0]
        rigid = np.array([hub.centre_node] + list(hub.rim_nodes) + list(geo.anchor))
        key = json.dumps({k: v for k, v in cfg.items() if k not in ("name", "description",
                                                                     "simulation", "reduction",
                                                                     "impulse")},
                         sort_keys=True, default=str)
        if key in _EQ_CACHE:
            q, info = _EQ_CACHE[key]
        else:
            eq = cfg["equilibrium"]
            t0 = time.perf_counter()
            q, info = spinning_equilibrium(s, omega, fixed_radial=rigid, rigid=rigid,
                                           tol=eq["tol"], max_iter=eq["max_iter"],
                                           prestretch=eq["prestretch"])
            info = dict(info.__dict__, wall_s=time.perf_counter() - t0)
            q = cls._align_spin_angle(s, hub, q)
            _EQ_CACHE[key] = (q, info)
        X = q.reshape(-1, 3)
        V = np.cross(np.array([0.0, 0.0, omega]), X)
        x_eq = np.concatenate([q, V.reshape(-1)])
        return cls(s, geo, cfg, x_eq=x_eq, name=cfg["name"], source=source, eq_info=info)

    @staticmethod
    def _align_spin_angle(s, hub, q):
        """Turn the equilibrium about z so the hub's x axis lies in the x-z plane (t = 0)."""
        X = q.reshape(-1, 3)
        P = np.stack([X[hub.rim_nodes[2 * i]] - X[hub.rim_nodes[2 * i + 1]] for i in range(3)],
                     axis=1)
        P /= np.linalg.norm(P, axis=0)
        R = P @ hub.axes_ref.T
        ex = R[:, 0]
        phi = np.arctan2(ex[1], ex[0])
        c, sn = np.cos(-phi), np.sin(-phi)
        Rz = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1.0]])
        return (X @ Rz.T).reshape(-1)

    # -- outputs --------------------------------------------------------------------------------
    def _output_expr(self, x, spin_axis=(0.0, 0.0, 1.0), energy=True):
        s = self.structure
        N = s.nnodes
        q, v = x[:s.ndof], x[s.ndof:]
        Q = ca.reshape(q, 3, N)
        V = ca.reshape(v, 3, N)
        hub = self.hub
        d = _rotation_expr(Q, hub)
        dv = _rotation_expr(V, hub)
        a = [di / ca.norm_2(di) for di in d]
        adot = [(dvi - ai * ca.dot(ai, dvi)) / ca.norm_2(di) for di, dvi, ai in zip(d, dv, a)]
        P = ca.horzcat(*a)
        R = ca.mtimes(P, ca.DM(hub.axes_ref.T))
        quat = _quat_from_R(R)
        w_in = 0.5 * (ca.cross(a[0], adot[0]) + ca.cross(a[1], adot[1]) + ca.cross(a[2], adot[2]))
        w_b = ca.mtimes(R.T, w_in)
        H = angular_momentum_expr(Q, V, s.node_mass)
        es = ca.mtimes(R, ca.DM(np.asarray(spin_axis, dtype=float)))
        es = es / ca.norm_2(es)
        nut = ca.atan2(ca.norm_2(ca.cross(es, H)), ca.dot(es, H))
        hc = Q[:, hub.centre_node]
        tips = [ca.dot(R[:, 2], Q[:, int(k)] - hc) / ca.dot(R[:, 2], R[:, 2])
                for k in self.geometry.tip]
        return ca.vertcat(quat, w_b, nut, *tips, *([self._strain_energy_expr(Q)] if energy else []))

    def _elastic_groups(self):
        """The element groups of the ``strain_energy`` output: all but the hub's links."""
        return [g for g in self.structure.groups if g.name != "link"]

    def _strain_energy_expr(self, Q):
        total = 0
        for g in self._elastic_groups():
            if g.nnode == 2:
                xe = ca.SX.sym("xe", 6)
                p = ca.SX.sym("p", 4)
                e, _ = truss_strain([xe[0], xe[1], xe[2]], [xe[3], xe[4], xe[5]], p[0])
                W = truss_energy(CASADI, e, p[1], p[2])
                fun = ca.Function("w", [xe, p], [W]).map(g.nel)
                Xe = ca.vertcat(Q[:, g.conn[:, 0].tolist()], Q[:, g.conn[:, 1].tolist()])
            else:
                xe = ca.SX.sym("xe", 9)
                p = ca.SX.sym("p", 11)
                xs = [[xe[3 * a + k] for k in range(3)] for a in range(3)]
                G = [[p[2 * a + i] for i in range(2)] for a in range(3)]
                (ea, eb, eg), _ = membrane_strain(xs, G)
                W = membrane_energy(CASADI, ea, eb, eg, p[6], p[7], p[8], p[9])
                fun = ca.Function("w", [xe, p], [W]).map(g.nel)
                Xe = ca.vertcat(*[Q[:, g.conn[:, a].tolist()] for a in range(3)])
            total = total + ca.sum2(fun(Xe, ca.DM(g.parameters())))
        return total

    def outputs(self, x, u=None):
        """Outputs of a state or of rows of states (numeric).

        The same expressions as the symbolic output ``h`` (which does not depend on
        ``u``): the hub attitude, rates, nutation and tip deflections from ``h``'s
        expressions expanded to scalar code and compiled once (cached; CasADi's virtual
        machine without a compiler), called on chunks of 256 samples through
        :class:`~sailctrl.compile.CompiledFunction`; the strain energy from the element
        kernels' numeric evaluator.  (``h`` itself, an MX function, took 0.7 ms per
        sample: 2.8 s of a 2000 s run's 4001 samples.)
        """
        x = self._x(x)
        if u is not None:
            np.broadcast_to(np.asarray(u, float).reshape(-1, self.ninputs),
                            (x.reshape(-1, self.nstates).shape[0], self.ninputs))  # shape check
        X = x.reshape(-1, self.nstates)
        kin = self._kinematic_outputs()
        Y = np.empty((X.shape[0], len(OUTPUTS)))
        for a in range(0, X.shape[0], _OUTPUT_CHUNK):
            chunk = X[a:a + _OUTPUT_CHUNK]
            k = chunk.shape[0]
            if k < _OUTPUT_CHUNK:              # the compiled map's fixed width: pad
                chunk = np.vstack([chunk, np.repeat(chunk[-1:], _OUTPUT_CHUNK - k, axis=0)])
            Y[a:a + k, :-1] = kin(chunk)[0][:k]
        nd = self.structure.ndof
        groups = self._elastic_groups()
        Y[:, -1] = [sum(g.strain_energy(q) for g in groups) for q in X[:, :nd]]
        return Y[0] if x.ndim == 1 else Y.reshape(x.shape[:-1] + (len(OUTPUTS),))

    def _kinematic_outputs(self):
        """``X (k x n) -> Y (k x 12)``: all outputs but the strain energy, for chunks of
        ``_OUTPUT_CHUNK`` samples (compiled when possible, else CasADi's VM)."""
        if getattr(self, "_kin", None) is None:
            from ..compile import FAST_FLAGS, CompiledFunction, compile_library
            x = ca.MX.sym("x", self.nstates)
            f = ca.Function("sail_kinematic_outputs", [x],
                            [self._output_expr(x, self.spin_axis_body, energy=False)]).expand()
            fm = f.map(_OUTPUT_CHUNK)
            so = compile_library([fm], "sail_outputs", flags=FAST_FLAGS)
            if so is None:
                self._kin = lambda X: [np.asarray(fm(X.T)).T]
            else:
                self._kin = CompiledFunction(fm, so)
        return self._kin

    def hub_rotation(self, x):
        """Rotation matrix body -> inertial of the hub (orthonormalized)."""
        return hub_rotation_from_nodes(self.hub, self.positions(x))

    def hub_frame_positions(self, x):
        """Nodal positions relative to the hub centre in the hub body frame, ``(nnodes, 3)``."""
        P = self.positions(x)
        return (P - P[self.hub.centre_node]) @ self.hub_rotation(x)

    def inertia_tensor(self, x):
        """Inertia tensor of the (deformed) craft about its mass centre, inertial axes (kg m2)."""
        s = self.structure
        P = self.positions(x)
        r = P - s.centre_of_mass(P.reshape(-1))
        m = s.node_mass
        return np.sum(m) * 0 + (np.eye(3) * np.sum(m * np.sum(r * r, 1))
                                - np.einsum("i,ij,ik->jk", m, r, r))

    def element_energy_density(self, x):
        """Strain energy per unit reference area of every membrane triangle (J/m2)."""
        g = self.structure.group("membrane")
        q = self._x(x)[:self.ndof]
        return g.energy(g.strain(g.gather(q))) / g.area

    # -- initial states -------------------------------------------------------------------------
    def initial_state(self, nutation_deg=0.0, transverse_rate=None):
        """The spinning equilibrium, optionally with an initial nutation.

        Parameters
        ----------
        nutation_deg : float
            Angle (deg) between the total angular momentum and the
            equilibrium spin axis (inertial z), set by adding a rigid
            transverse angular velocity ``w_t`` about the inertial x axis to
            the equilibrium's velocities, ``w_t`` solved from the deformed
            craft's inertia tensor ``I``: angle(``I (Omega e_z + w_t e_x)``, e_z).
            The ``nutation`` output (hub spin axis vs H) starts at that value
            to second order in the equilibrium tilt
            (``meta["equilibrium"]["hub_tilt_rad"]``).
        transverse_rate : float, optional
            Give ``w_t`` (rad/s) directly instead.
        """
        nd = finite_number("nutation_deg", nutation_deg)
        if not 0.0 <= nd < 60.0:
            raise ParameterError(f"nutation_deg must be in [0, 60), got {nutation_deg!r}")
        nutation_deg = nd
        if transverse_rate is not None:
            transverse_rate = finite_number("transverse_rate", transverse_rate)
            if nutation_deg:
                raise ParameterError(f"give nutation_deg or transverse_rate, not both (got "
                                     f"nutation_deg={nutation_deg!r}, "
                                     f"transverse_rate={transverse_rate!r})")
        x = self.x_eq.copy()
        if transverse_rate is None and nutation_deg == 0.0:
            return x
        I = self.inertia_tensor(x)
        Om = self.omega
        if transverse_rate is None:
            th = np.radians(nutation_deg)

            def angle(wt):
                H = I @ np.array([wt, 0.0, Om])
                return np.arctan2(np.hypot(H[0], H[1]), H[2])

            lo, hi = 0.0, Om * np.tan(th) * I[2, 2] / I[0, 0] * 4 + 1e-12
            a0 = angle(0.0)
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if (angle(mid) - a0) < th:     # measured from the equilibrium's own offset
                    lo = mid
                else:
                    hi = mid
            wt = 0.5 * (lo + hi)
        else:
            wt = float(transverse_rate)
        P = self.positions(x)
        c = self.structure.centre_of_mass(P.reshape(-1))
        V = self.velocities(x) + np.cross(np.array([wt, 0.0, 0.0]), P - c)
        return self.state_from(P, V)

    # -- reduction ------------------------------------------------------------------------------
    def reduced_model(self, order=None, method="balanced", **kw):
        """Hub-frame reduced model of this sail (``design.model = "reduced:<order>"``).

        :func:`~sailctrl.reduction.hub_pipeline.hub_frame_reduction` with the
        model file's ``[reduction]`` defaults, every element kept (``hyper=False``:
        ECSW on these bases shifts the frequencies, README) and the full-order runs
        cached under ``$SAILCTRL_CACHE/runs`` (a second call reuses them).
        """
        from ..compile import cache_dir
        from ..reduction.hub_pipeline import hub_frame_reduction
        kw.setdefault("cache", cache_dir() / "runs")
        kw.setdefault("progress", False)
        kw.setdefault("hyper", False)
        return hub_frame_reduction(self, order, method=method, **kw).rom

    # -- integration ----------------------------------------------------------------------------
    @property
    def integrator(self):
        if self._integrator is None:
            self._integrator = SailIntegrator(self.structure, self.srp,
                                              rigid_nodes=self.rigid_nodes,
                                              **self.integrator_options)
        return self._integrator

    def _simulate(self, t_final, dt, x0, u, progress=False):
        """Energy-momentum run (``sailctrl.simulate`` dispatches here)."""
        from tqdm.auto import tqdm

        from ..errors import ConvergenceError, TrajectoryDivergedError
        from ..simulation import SimulationResult
        nsteps = int(round(t_final / dt))
        x0 = check_vector(x0, self.nstates, "x0")
        ev = np.linalg.eigvalsh(self.inertia_tensor(x0))
        if not ev[0] > 1e-9 * max(ev[-1], 0.0):
            # the step's rigid-motion predictor solves with this tensor
            raise ShapeError(f"x0: its node positions have a singular inertia tensor (principal "
                             f"moments {ev.tolist()} kg m2: nodes collapsed onto a point or a "
                             f"line) - not a state of this sail; start from plant.x_eq or "
                             f"plant.initial_state()")
        m = self.ninputs
        X = np.full((nsteps + 1, self.nstates), np.nan)
        U = np.zeros((nsteps + 1, m))
        X[0] = x0
        integ = self.integrator
        stats0 = dict(integ.stats)
        iters = np.zeros(nsteps, dtype=int)
        status, message = 0, "ok"
        wall = time.perf_counter()
        bar = tqdm(total=nsteps, disable=not progress, desc=f"{self.name}: EMM", unit="step",
                   leave=False)
        k = 0
        x = x0
        try:
            if callable(u):
                uprev = np.zeros(m)
                for k in range(nsteps):
                    y = self.outputs(x, uprev)
                    uk = np.asarray(u(k * dt, y), dtype=float).reshape(-1)
                    if uk.shape != (m,) or not np.all(np.isfinite(uk)):
                        raise ShapeError(f"u(t, y) must return {m} finite values, got {uk!r} "
                                         f"at t = {k * dt:g} s")
                    res = integ.integrate(x, dt, dt, u=uk, t0=k * dt, run=self.name)
                    x = res.x[-1]
                    X[k + 1], U[k] = x, uk
                    iters[k] = res.newton_iterations.sum()
                    uprev = uk
                    bar.update(1)
                U[-1] = U[-2] if nsteps else 0.0
            else:
                uc = self.u_eq if u is None else check_vector(u, m, "u")
                U[:] = uc
                chunk = max(1, min(nsteps, 50))
                while k < nsteps:
                    nk = min(chunk, nsteps - k)
                    # keep the samples a failing chunk did reach (NaN rows after the failure)
                    res = integ.integrate(x, nk * dt, dt, u=uc, t0=k * dt, run=self.name,
                                          raise_errors=False)
                    X[k + 1:k + nk + 1] = res.x[1:]
                    iters[k:k + nk] = res.newton_iterations
                    if not res.success:
                        status, message = -1, f"{self.name}: {res.message}"
                        break
                    x = res.x[-1]
                    k += nk
                    bar.update(nk)
        except (ConvergenceError, TrajectoryDivergedError) as exc:
            status, message = -1, str(exc)
        finally:
            bar.close()
        wall = time.perf_counter() - wall
        t = dt * np.arange(nsteps + 1)
        good = np.all(np.isfinite(X), axis=1)
        last = nsteps + 1 if good.all() else int(np.argmin(good))
        X, U, t = X[:last], U[:last], t[:last]
        Y = self.outputs(X, U) if last else np.zeros((0, len(OUTPUTS)))
        per_sample = float(iters[:max(last - 1, 1)].mean()) if nsteps else 0.0
        substeps = integ.substeps(dt)
        info = {"method": "energy-momentum (implicit midpoint, strain-space discrete gradient)",
                "dt": dt, "max_step": integ.max_step, "substeps": substeps, "tol": integ.tol, "wall_s": wall,
                "newton_iterations": int(iters.sum()),
                "newton_per_sample": per_sample,
                "newton_per_step": per_sample / substeps,
                "step_cuts": integ.stats["cuts"] - stats0["cuts"],
                "gonzalez": integ.stats["gonzalez"] - stats0["gonzalez"],
                "regime_switches": integ.stats["switches"] - stats0["switches"],
                "dof": self.ndof}
        return SimulationResult(t, X, Y, U, list(self.state_labels), list(self.input_labels),
                                list(self.output_labels), status, message, info)

    # -- products -------------------------------------------------------------------------------
    def write_report(self, res, out):
        """Sail-specific products of a simulation in ``out`` (see :mod:`sailctrl.sail.report`)."""
        from .report import write_report
        return write_report(self, res, Path(out))

    # -- pickling -------------------------------------------------------------------------------
    def __getstate__(self):
        return {"config": self.config, "source": self.source, "x_eq": self.x_eq,
                "name": self.name, "eq": self.meta.get("equilibrium", {}),
                "model_file": getattr(self, "model_file", None)}

    def __setstate__(self, state):
        from .builder import build_structure
        s, geo, _ = build_structure(state["config"], state["source"])
        SailPlant.__init__(self, s, geo, state["config"], x_eq=state["x_eq"], name=state["name"],
                           source=state["source"], eq_info=state["eq"])
        if state.get("model_file"):
            self.model_file = state["model_file"]
