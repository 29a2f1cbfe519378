"""The second-stage deployment of the sail: spin rate vs opening at conserved angular momentum.

The seed (Sec. 2.2, Fig. 3 and Fig. 6): in the first stage the petals form a
compact cross held by stoppers; in the second stage the stoppers release and
the petals open under centrifugal force to the square, while the spin rate
falls because the spin-axis inertia grows at constant angular momentum.

**Fold model (simplified, as the seed argues is acceptable).**  A fold
fraction ``lam`` pulls every sail node (membrane, corners, tip tethers and
tip masses; not the hub or its tether anchors) radially inward toward the
hub, ``rho = r_a + lam (r - r_a)`` with ``r_a = hub.radius`` (the anchor
radius); ``lam = 1`` is the deployed sail.  Nodal masses are unchanged, so
the folded craft has the same mass at a smaller radius.

Two scenarios are provided.

* :func:`deployment` (**quasi-static**, the default and the one whose
  numbers are reported).  A sequence of partially deployed *spinning
  relative equilibria* ``lam_0 < lam_1 < ... < 1``: at stage ``k`` the sail
  is the structure whose stress-free reference is the folded geometry (the
  folded-away material carries no load and the stopper holds the sail at
  that extent), its equilibrium is found in the rotating frame by
  :func:`~sailctrl.sail.equilibrium.spinning_equilibrium`, and its spin rate
  is the one that gives the angular momentum of the initial state, found by
  the fixed point ``Omega <- |H_0| / |I(q_eq(Omega)) e_z|`` (the inertia
  depends on ``Omega`` only through the centrifugal stretch).  The time axis
  is a **prescribed** opening schedule ``lam(t)`` (a half-cosine from
  ``lam_0`` to 1 over ``deploy_time``), not computed dynamics: the result is
  the locus of rigidly spinning states through which a damped deployment
  passes, i.e. the spin rate once each stage's oscillation has settled.
* :func:`deployment_release` (**dynamic**, for the first seconds only).  The
  deployed structure is started from the folded positions (membrane
  compressed, hence slack in the tension-field model; tethers slack) in
  rigid rotation at the initial rate and released; the plant's
  energy-momentum integrator (:class:`~sailctrl.sail.integrator.SailIntegrator`)
  carries it while the sail flies open.  Angular momentum is conserved to
  round-off, but the Newton iteration meets the membrane and tethers
  snapping taut on almost every step (damped-Newton fallbacks and step
  cuts), and on the ``mesh.n = 3`` sail it fails a few seconds after the
  release when the rebounding sail goes slack again; with no membrane
  damping it would also take ~1000 s of such steps to settle.  That is why
  the reported deployment is the quasi-static one.

Spin rate: the craft's rate ``Omega`` about the inertial spin axis, and the
hub's body z rate (the ``wz`` output of the plant, here from the hub
cluster's axis nodes: ``Omega`` times the cosine of the hub's small
equilibrium tilt due to its product of inertia).  Spin-axis inertia:
``I_zz`` of the deformed craft about its mass centre.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from .kinematics import hub_rotation_from_nodes
from ..fem.files import SCHEMA as STRUCTURE_SCHEMA
from ..fem.files import structure_from_spec
from ..modelfile import validate

__all__ = ["DeploymentResult", "deployment", "deployment_release", "fold_positions",
           "folded_structure"]

RPM = 60.0 / (2.0 * np.pi)


@dataclass
class DeploymentResult:
    """Time series of a deployment scenario.

    Attributes
    ----------
    t : (k,) array
        Time, s (quasi-static: the prescribed opening schedule).
    fold : (k,) array
        Fold fraction ``lam`` (1 = deployed) (dynamic: NaN, the sail is free).
    spin_rate : (k,) array
        Spin rate about the inertial spin axis, rad/s (dynamic: ``|H| / I_zz``
        is not a rate of anything during the transient; this is the hub's
        inertial z rate).
    hub_rate : (k,) array
        Hub body z rate, rad/s.
    inertia : (k,) array
        Spin-axis inertia ``I_zz`` of the craft about its mass centre, kg m2.
    angular_momentum : (k, 3) array
        Total angular momentum from the nodal states, N m s.
    energy : (k,) array
        Total mechanical energy, J.
    method : str
        ``"quasi-static"`` or ``"dynamic"``.
    status : str
        ``"success"`` or ``"failed"`` (dynamic: the step that failed).
    info : dict
    x_final : (2 ndof,) array
        The last state (quasi-static: the deployed spinning equilibrium, a state
        of the deployed plant ``sailctrl.load_model(..)`` of the same configuration).
    """

    t: np.ndarray
    fold: np.ndarray
    spin_rate: np.ndarray
    hub_rate: np.ndarray
    inertia: np.ndarray
    angular_momentum: np.ndarray
    energy: np.ndarray
    method: str
    status: str = "success"
    info: dict = field(default_factory=dict)
    x_final: np.ndarray = None

    @property
    def spin_rpm(self):
        """Spin rate, rpm."""
        return self.spin_rate * RPM

    @property
    def hub_rpm(self):
        """Hub body z rate, rpm."""
        return self.hub_rate * RPM

    @property
    def rate_ratio(self):
        """Final over initial hub body z rate."""
        return float(self.hub_rate[-1] / self.hub_rate[0])

    @property
    def inertia_ratio(self):
        """Initial over final spin-axis inertia."""
        return float(self.inertia[0] / self.inertia[-1])

    def summary(self):
        """A JSON-ready dict of the series and the conservation check."""
        H = np.linalg.norm(self.angular_momentum, axis=1)
        return {
            "method": self.method, "status": self.status,
            "t_s": self.t.tolist(), "fold": self.fold.tolist(),
            "spin_rate_rpm": self.spin_rpm.tolist(), "hub_rate_rpm": self.hub_rpm.tolist(),
            "inertia_zz_kg_m2": self.inertia.tolist(), "angular_momentum_N_m_s": H.tolist(),
            "energy_J": self.energy.tolist(),
            "rate_ratio_final_over_initial": self.rate_ratio,
            "inertia_ratio_initial_over_final": self.inertia_ratio,
            "relative_difference": self.rate_ratio / self.inertia_ratio - 1.0,
            "angular_momentum_relative_drift": float(np.max(np.abs(H - H[0])) / H[0]),
            "info": self.info,
        }


# -- geometry ----------------------------------------------------------------------------------
def _config(plant_or_config):
    cfg = getattr(plant_or_config, "config", plant_or_config)
    if not (isinstance(cfg, dict) and cfg.get("kind") == "solar_sail"):
        raise ParameterError(f"plant_or_config must be a SailPlant or a validated solar_sail "
                             f"configuration (plant.config), got {type(plant_or_config).__name__}")
    return cfg


def _check_fold(fold, name="fold"):
    fold = float(fold)
    if not (np.isfinite(fold) and 0.0 < fold <= 1.0):
        raise ParameterError(f"{name} must be in (0, 1] (1 = deployed), got {fold!r}")
    return fold


def fold_positions(X, sail_nodes, r_a, fold):
    """Pull ``sail_nodes`` of ``X`` radially toward the hub: ``rho = r_a + fold (r - r_a)``.

    Parameters
    ----------
    X : (nnodes, 3) array
    sail_nodes : int array
    r_a : float
        Radius that stays fixed (the hub's tether anchors), m.
    fold : float
        Fold fraction in (0, 1]; 1 leaves ``X`` unchanged.

    Returns
    -------
    (nnodes, 3) array
    """
    X = np.array(X, dtype=float)
    P = X[sail_nodes]
    r = np.hypot(P[:, 0], P[:, 1])
    if np.any(r <= r_a):
        raise ParameterError(f"every sail node must lie outside the anchor radius r_a = {r_a!r} m")
    rho = r_a + fold * (r - r_a)
    X[sail_nodes, :2] = P[:, :2] * (rho / r)[:, None]
    return X


def _sail_nodes(geo):
    return np.setdiff1d(np.arange(geo.nnodes), geo.anchor)


def folded_structure(plant_or_config, fold):
    """The sail structure whose stress-free reference is the geometry folded to ``fold``.

    Nodal masses are those of the deployed sail (the folded membrane keeps
    its mass); element rest geometry (membranes, center and tip tethers) is
    the folded one.

    Returns
    -------
    structure : Structure
    geometry : SailGeometry
    rigid : int array
        The hub cluster and its tether anchors.
    """
    from .builder import build_structure, sail_spec
    cfg = _config(plant_or_config)
    fold = _check_fold(fold)
    s_dep, geo, _ = build_structure(cfg, "<deployment>")
    spec, geo = sail_spec(cfg, "<deployment>")
    spec = copy.deepcopy(spec)
    X = fold_positions(np.asarray(spec["nodes"]["position"]), _sail_nodes(geo),
                       cfg["hub"]["radius"], fold)
    spec["nodes"]["position"] = X.tolist()
    spec = validate(spec, STRUCTURE_SCHEMA, source="<deployment>")
    s = structure_from_spec(spec, "<deployment>")
    # the same nodal masses as deployed (element densities would lump the folded areas)
    s.node_mass = s_dep.node_mass.copy()
    s.mass = s_dep.mass.copy()
    hub = s.rigid_bodies[0]
    rigid = np.array([hub.centre_node] + list(hub.rim_nodes) + list(geo.anchor), dtype=int)
    return s, geo, rigid


def _inertia(s, q):
    X = np.asarray(q).reshape(-1, 3)
    r = X - s.centre_of_mass(q)
    m = s.node_mass
    return np.eye(3) * np.sum(m * np.sum(r * r, 1)) - np.einsum("i,ij,ik->jk", m, r, r)


def _hub_rotation(s, q):
    return hub_rotation_from_nodes(s.rigid_bodies[0], q)


def _hub_body_rate(s, x):
    """Hub body angular velocity from the cluster's axis nodes (as the plant's ``wx, wy, wz``)."""
    q, v = s.split(x)
    P, V = np.asarray(q).reshape(-1, 3), np.asarray(v).reshape(-1, 3)
    hub = s.rigid_bodies[0]
    w = np.zeros(3)
    for i in range(3):
        d = P[hub.rim_nodes[2 * i]] - P[hub.rim_nodes[2 * i + 1]]
        dv = V[hub.rim_nodes[2 * i]] - V[hub.rim_nodes[2 * i + 1]]
        L = np.linalg.norm(d)
        a = d / L
        w += 0.5 * np.cross(a, (dv - a * (a @ dv)) / L)
    return _hub_rotation(s, q).T @ w


def _spin_state(q, omega):
    X = np.asarray(q).reshape(-1, 3)
    return np.concatenate([q, np.cross([0.0, 0.0, omega], X).reshape(-1)])


# -- quasi-static ------------------------------------------------------------------------------
def deployment(plant_or_config, initial_rpm=10.0, *, fold=0.35, stages=12, deploy_time=5.0,
               rate_tol=1e-10, max_fixed_point=20, verbose=False):
    """Quasi-static second-stage deployment at conserved angular momentum (see module doc).

    Parameters
    ----------
    plant_or_config : SailPlant or dict
        The sail (``sailctrl.load_model("ikaros", **{"mesh.n": 3})``) or its
        validated configuration (``plant.config``).
    initial_rpm : float
        Spin rate of the folded first-stage configuration, rpm; it sets the
        angular momentum ``H_0`` kept through the deployment.
    fold : float
        Fold fraction of the first stage, in (0, 1) (0.35: the corners at
        ~40 % of their deployed radius).
    stages : int
        Number of partially deployed equilibria after the first (>= 1).
    deploy_time : float
        Duration of the prescribed opening schedule, s (labels the stages only).
    rate_tol : float
        Convergence of the fixed point on the spin rate (relative).
    max_fixed_point : int
    verbose : bool

    Returns
    -------
    DeploymentResult
        With ``method = "quasi-static"``; ``info`` holds the equilibrium residuals
        and the fixed-point iterations per stage.

    Raises
    ------
    ParameterError
        Bad ``initial_rpm``, ``fold``, ``stages`` or ``deploy_time``.
    ConvergenceError
        An equilibrium or the spin-rate fixed point does not converge.
    """
    from ..errors import ConvergenceError
    from .equilibrium import spinning_equilibrium
    cfg = _config(plant_or_config)
    initial_rpm = float(initial_rpm)
    if not (np.isfinite(initial_rpm) and initial_rpm > 0):
        raise ParameterError(f"initial_rpm must be a rate > 0 rpm, got {initial_rpm!r}")
    fold = _check_fold(fold)
    if not fold < 1.0:
        raise ParameterError(f"fold must be < 1 (a folded first stage), got {fold!r}")
    if isinstance(stages, bool) or not isinstance(stages, (int, np.integer)) or stages < 1:
        raise ParameterError(f"stages must be an integer >= 1, got {stages!r}")
    deploy_time = float(deploy_time)
    if not (np.isfinite(deploy_time) and deploy_time > 0):
        raise ParameterError(f"deploy_time must be > 0 s, got {deploy_time!r}")
    eq = cfg["equilibrium"]
    s_phase = np.linspace(0.0, 1.0, stages + 1)
    lams = fold + (1.0 - fold) * 0.5 * (1.0 - np.cos(np.pi * s_phase))
    t = deploy_time * s_phase
    rows, info = [], {"stages": [], "fold_model": "radial: rho = r_a + fold (r - r_a), "
                      "r_a = hub.radius; folded reference stress-free, deployed nodal masses"}
    omega = initial_rpm / RPM
    H0 = None
    wall = time.perf_counter()
    for k, lam in enumerate(lams):
        s, geo, rigid = folded_structure(cfg, lam)
        q0 = None                  # each stage starts from its own (prestretched) reference
        it_fp = 0
        for it_fp in range(1, max_fixed_point + 1):
            q, einfo = spinning_equilibrium(s, omega, q0=q0, fixed_radial=rigid, rigid=rigid,
                                            tol=eq["tol"], max_iter=eq["max_iter"],
                                            prestretch=eq["prestretch"])
            q0 = q
            I = _inertia(s, q)
            if H0 is None:
                H0 = float(np.linalg.norm(I[:, 2])) * omega
                break
            new = H0 / float(np.linalg.norm(I[:, 2]))
            done = abs(new - omega) <= rate_tol * omega
            omega = new            # |I(q) e_z| omega = H0 exactly for the state recorded
            if done:
                break
        else:
            raise ConvergenceError(f"deployment stage {k} (fold {lam:.4g}): the spin rate fixed "
                                   f"point did not converge in {max_fixed_point} iterations")
        x = _spin_state(q, omega)
        I = _inertia(s, q)
        wb = _hub_body_rate(s, x)
        rows.append((lam, omega, wb[2], I[2, 2], s.angular_momentum(x), s.energy(x)))
        info["stages"].append({"fold": float(lam), "equilibrium_residual": float(einfo.residual),
                               "equilibrium_iterations": int(einfo.iterations),
                               "fixed_point_iterations": int(it_fp)})
        if verbose:
            print(f"  stage {k:2d}: fold {lam:.3f}  Omega {omega * RPM:.4f} rpm  "
                  f"I_zz {I[2, 2]:.2f} kg m2")
    info["wall_s"] = time.perf_counter() - wall
    info["initial_rpm"] = initial_rpm
    info["H0_N_m_s"] = H0
    info["mesh_n"] = cfg["mesh"]["n"]
    lam_, om, wz, Izz, H, E = (np.array(c) for c in zip(*rows))
    return DeploymentResult(t=t, fold=lam_, spin_rate=om, hub_rate=wz, inertia=Izz,
                            angular_momentum=np.array(H), energy=E, method="quasi-static",
                            info=info, x_final=x)


# -- dynamic release ---------------------------------------------------------------------------
def deployment_release(plant_or_config, initial_rpm=10.0, *, fold=0.35, t_final=2.0, dt=0.1,
                       max_step=0.02, center_damping=None, tip_damping=None, tol=None,
                       verbose=False):
    """Dynamic release of the folded sail with the energy-momentum integrator (see module doc).

    The deployed structure starts from the folded positions (membrane
    compressed, i.e. slack; tethers slack) in rigid rotation at
    ``initial_rpm`` and is released with zero input.

    Parameters
    ----------
    plant_or_config : SailPlant or dict
    initial_rpm : float
        Initial spin rate, rpm.
    fold : float
        Fold fraction in (0, 1).
    t_final, dt : float
        Horizon and sample step, s.
    max_step : float
        Largest energy-momentum step, s.
    center_damping, tip_damping : float, optional
        Tether damping, N s/m (default: the model's ``tethers.*_damping``).
    tol : float, optional
        Newton tolerance (default the model's ``simulation.tol``).
    verbose : bool

    Returns
    -------
    DeploymentResult
        With ``method = "dynamic"``; on a Newton failure ``status = "failed"``,
        the series ends at the last good sample and ``info["message"]`` says why.
    """
    from .builder import build_structure
    from .integrator import SailIntegrator
    cfg = copy.deepcopy(_config(plant_or_config))
    initial_rpm = float(initial_rpm)
    if not (np.isfinite(initial_rpm) and initial_rpm > 0):
        raise ParameterError(f"initial_rpm must be a rate > 0 rpm, got {initial_rpm!r}")
    fold = _check_fold(fold)
    for name, val in (("t_final", t_final), ("dt", dt), ("max_step", max_step)):
        if not (np.isfinite(val) and val > 0):
            raise ParameterError(f"{name} must be > 0 s, got {val!r}")
    for name, val in (("center_damping", center_damping), ("tip_damping", tip_damping)):
        if val is not None:
            if not (np.isfinite(val) and val >= 0):
                raise ParameterError(f"{name} must be >= 0 N s/m, got {val!r}")
            cfg["tethers"][name] = float(val)
    s, geo, _ = build_structure(cfg, "<deployment>")
    hub = s.rigid_bodies[0]
    rigid = np.array([hub.centre_node] + list(hub.rim_nodes) + list(geo.anchor), dtype=int)
    X = fold_positions(s.X, _sail_nodes(geo), cfg["hub"]["radius"], fold)
    x = _spin_state(X.reshape(-1), initial_rpm / RPM)
    integ = SailIntegrator(s, None, rigid_nodes=rigid,
                           tol=cfg["simulation"]["tol"] if tol is None else float(tol),
                           max_step=float(max_step), max_iter=12)
    nsteps = int(round(t_final / dt))
    rows = []

    def record(tk, xk):
        q = s.split(xk)[0]
        wb = _hub_body_rate(s, xk)
        R = _hub_rotation(s, q)
        rows.append((tk, (R @ wb)[2], wb[2], _inertia(s, q)[2, 2], s.angular_momentum(xk),
                     s.energy(xk)))

    record(0.0, x)
    status, message = "success", f"{nsteps} samples of {dt:g} s"
    wall = time.perf_counter()
    for k in range(nsteps):
        res = integ.integrate(x, dt, dt, raise_errors=False, run="deployment")
        if not res.success:
            status, message = "failed", res.message
            break
        x = res.x[-1]
        record((k + 1) * dt, x)
        if verbose:
            print(f"  t = {(k + 1) * dt:7.2f} s  hub {rows[-1][2] * RPM:.4f} rpm  "
                  f"I_zz {rows[-1][3]:.2f}  ({time.perf_counter() - wall:.1f} s)")
    t, om, wz, Izz, H, E = (np.array(c) for c in zip(*rows))
    info = {"message": message, "wall_s": time.perf_counter() - wall, "initial_rpm": initial_rpm,
            "fold": fold, "mesh_n": cfg["mesh"]["n"], "max_step": max_step,
            "step_cuts": integ.stats["cuts"],
            "damped_newton_fallbacks": integ.stats.get("damped", 0),
            "center_damping": cfg["tethers"]["center_damping"],
            "tip_damping": cfg["tethers"]["tip_damping"]}
    return DeploymentResult(t=t, fold=np.full(t.size, np.nan), spin_rate=om, hub_rate=wz,
                            inertia=Izz, angular_momentum=np.array(H), energy=E, method="dynamic",
                            status=status, info=info, x_final=x)
