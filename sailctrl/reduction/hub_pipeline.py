"""Hub-frame reduction of a spinning finite-element plant, from full-order runs.

The pipeline of issue 5 (physics.md sections 6-7, the seed's Sec. 4) on a
plant with a rigid hub and hub-torque inputs (the IKAROS-class sail):

1. **Training (controllability) runs**: a torque impulse ``+-c`` about each
   hub body axis from the spinning equilibrium, ``t_train`` seconds of the
   full energy-momentum plant each.  Every sample is taken to the hub frame
   (:func:`~sailctrl.reduction.floating.hub_frame`): body-frame nodal
   displacements from the equilibrium shape ``d = rho - rho_eq``.
2. **POD** of the mass-weighted displacement snapshots (``Phi^T M Phi = I``):
   the energies ``sv**2`` say how many shapes the runs excite.
3. **Empirical gramians in the POD subspace** (balanced truncation only):
   the controllability gramian of the modal displacements
   ``a = Phi^T M d`` from the training runs, and an observability gramian
   from free runs started from the equilibrium displaced by ``+-c_o`` along
   each of the first ``n_obs`` POD shapes (the seed restricts observability
   perturbations to a subspace in the same way), outputs hub rates and tip
   deflections, each output normalized by its RMS over the training runs.
   Both gramians are of positions only (a position balancing of the
   second-order system); their Hankel values ``sqrt(eig(Wc Wo))`` rank the
   balanced shapes, and the kept ones, mass-orthonormalized, are the basis.
4. **Hyper-reduction** (ECSW, :func:`~sailctrl.reduction.hyper.ecsw`) of the
   elastic and damping forces on body-frame training configurations.
5. The :class:`~sailctrl.reduction.floating.FloatingFrameModel`: attitude
   and body rates exact, the flexible part on the basis.

Every full-order run is cached on disk (:mod:`sailctrl.runcache`) as it
finishes; runs go to local processes by default or to any executor (a
``dask.distributed`` cluster's).  :func:`held_out_comparison` runs scenarios
that the reduction never saw on both models and reports output NRMSE and
wall-time ratios.
"""

from __future__ import annotations

import hashlib
import json
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import ClosureWarning, OrderError, ParameterError, positive_int
from ..gramians import _trapezoid_weights
from ..runcache import RunCache, array_digest, run_cached
from .closure import MAX_SHAPES, given_alpha, relaxed_membrane
from .floating import FloatingFrameModel, hub_frame, hub_nodes

__all__ = ["HubFrameReduction", "hub_frame_reduction", "held_out_comparison", "full_run",
           "body_frame_displacements", "film_frame_displacements", "plant_digest", "scenario_initial_state"]

#: outputs compared between the full plant and the hub-frame model
COMPARED = ["wx", "wy", "wz", "nutation", "tip1_w", "tip2_w", "tip3_w", "tip4_w"]


#: Model-file keys added after runs were cached, with the default at which a plant is the plant
#: of before (:func:`plant_digest` leaves them out there): ``simulation.max_step`` (session 17)
#: and ``tethers.center_pretension`` (session 18).
LATER_KEYS = {("simulation", "max_step"): None, ("tethers", "center_pretension"): 0.0}


def plant_digest(plant):
    """Identity of a plant for run keys: its validated configuration, class and the
    integrator's :data:`~sailctrl.integrate.energy_momentum.REVISION`."""
    from ..integrate.energy_momentum import REVISION
    cfg = getattr(plant, "config", None)
    if isinstance(cfg, dict):
        # how a plant is reduced is not the plant: runs keep their key across reduction settings
        cfg = {k: v for k, v in cfg.items() if k != "reduction"}
        for (table, key), default in LATER_KEYS.items():
            sub = cfg.get(table)
            if isinstance(sub, dict) and key in sub and sub[key] == default:
                # a key added after runs were cached, at its default: earlier runs keep their key
                cfg[table] = {k: v for k, v in sub.items() if k != key}
    text = json.dumps({"class": type(plant).__name__, "config": cfg, "integrator": REVISION},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _input(plant, pulse, m):
    """Zero-order-hold input function of a torque pulse ``(axis, torque, t_on, t_off)``."""
    if pulse is None:
        return None
    axis, torque, t_on, t_off = pulse

    def u(t, y):
        out = np.zeros(m)
        if t_on - 1e-9 <= t < t_off - 1e-9:
            out[int(axis)] = torque
        return out
    return u


def full_run(plant, x0, t_final, dt, pulse=None, stride=1, budget=None):
    """One run of the full plant (top level, so process pools can pickle it).

    ``budget``: wall-clock seconds after which an energy-momentum run stops
    (status -1; the result is marked transient, so the run cache redoes it).
    Returns a dict: ``t``, ``y`` (every sample), ``x`` (every ``stride``-th
    sample), ``wall_s``, ``status`` and ``message``.
    """
    from ..simulation import simulate
    t0 = time.perf_counter()
    integ = getattr(plant, "integrator", None) if budget is not None else None
    if not hasattr(integ, "deadline"):             # no budget, or a plant without one
        integ = None
    if integ is not None:
        integ.deadline = t0 + float(budget)
    try:
        res = simulate(plant, t_final, dt=dt, x0=x0, u=_input(plant, pulse, plant.ninputs))
    finally:
        if integ is not None:
            integ.deadline = None
    wall = time.perf_counter() - t0
    return {"t": res.t, "y": res.y, "x": res.x[::stride], "x_stride": np.array(stride),
            "wall_s": np.array(wall), "status": np.array(res.status),
            "message": np.array(res.message[:2000]),
            "_transient": np.array("wall-clock budget" in res.message)}


def body_frame_displacements(X, rho_eq, hub, m_node):
    """Hub-frame nodal displacements ``rho - rho_eq`` of full states (rows of ``X``).

    Returns ``(D, rho)``: ``D`` (S x ndof) with the hub rows exactly zero
    and the body-frame configurations ``rho`` (S x ndof).
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    nd = rho_eq.size
    D = np.empty((X.shape[0], nd))
    Rh = np.empty_like(D)
    for s, x in enumerate(X):
        P, V = x[:nd].reshape(-1, 3), x[nd:].reshape(-1, 3)
        R, x_o, _, _ = hub_frame(P[hub], V[hub], rho_eq[hub], m_node[hub])
        rho = (P - x_o) @ R
        Rh[s] = rho.reshape(-1)
        d = rho - rho_eq
        d[hub] = 0.0
        D[s] = d.reshape(-1)
    return D, Rh


def film_frame_displacements(X, rho_eq, hub, m_node):
    """Film-frame nodal displacements of full states (rows of ``X``): each sample taken to
    the hub frame, then the film's rigid rotation about its mass centre removed
    (:func:`~sailctrl.reduction.film_frame.film_frame_fit`).

    Returns ``(D, rho, angles)``: ``D`` (S x ndof, hub rows zero), the hub-frame
    configurations ``rho`` (S x ndof) and the film's tilt against the hub (rad, S).
    """
    from .film_frame import film_frame_fit, film_reference
    Dh, Rh = body_frame_displacements(X, rho_eq, hub, m_node)
    film, c, r = film_reference(rho_eq, hub, m_node)
    D = np.empty_like(Dh)
    ang = np.empty(len(Dh))
    for i, rho in enumerate(Rh):
        R, s = film_frame_fit(rho.reshape(-1, 3), r, film, m_node, c)
        d = s - r
        d[hub] = 0.0
        D[i] = d.reshape(-1)
        ang[i] = np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))
    return D, Rh, ang


def scenario_initial_state(plant, scenario):
    """Initial full state of a scenario dict (``impulse``, ``pulse``, ``nutation``, ``mode``)."""
    kind = scenario.get("type")
    x_eq = np.asarray(plant.x_eq, dtype=float)
    if kind == "impulse":
        du = np.zeros(plant.ninputs)
        du[int(scenario["axis"])] = float(scenario["magnitude"])
        return plant.impulse_state(x_eq, du)       # a velocity jump M^-1 B du
    if kind == "pulse":
        return x_eq.copy()
    if kind == "nutation":
        return plant.initial_state(nutation_deg=float(scenario["deg"]))
    if kind == "mode":
        x0 = x_eq.copy()
        x0[:plant.structure.ndof] += np.asarray(scenario["_dx"], dtype=float)
        return x0
    raise ParameterError(f"scenario type must be 'impulse', 'pulse', 'nutation' or 'mode', got "
                         f"{kind!r} in {scenario!r}")


def _task(plant, digest, scenario, t_final, dt, stride, budget=None):
    spec = {"plant": digest, "scenario": {k: v for k, v in scenario.items() if k != "_dx"},
            "t_final": float(t_final), "dt": float(dt), "stride": int(stride)}
    if "_dx" in scenario:
        spec["dx"] = array_digest(scenario["_dx"])
    pulse = None
    if scenario.get("type") == "pulse":
        value = scenario["value"] if "value" in scenario else scenario["torque"]
        pulse = (scenario["axis"], value, scenario["t_on"], scenario["t_off"])
    return spec, (plant, scenario_initial_state(plant, scenario), t_final, dt, pulse, stride,
                  budget)


@dataclass
class HubFrameReduction:
    """Result of :func:`hub_frame_reduction`.

    Attributes
    ----------
    rom : FloatingFrameModel
    method : str
        ``"balanced"`` or ``"pod"``.
    order : int
        Flexible coordinates kept.
    pod_sv : ndarray
        Singular values of the mass-weighted training snapshots.
    hsv : ndarray or None
        Hankel values of the position balancing in the POD subspace (descending).
    hyper : ECSW or None
    timings : dict
        Wall seconds per stage (training runs, observability runs, POD, ECSW, model).
    cache : dict
        ``hits``/``misses`` of the run cache.
    status : int
        0 on success.
    message : str
    info : dict
        Sizes, options, equilibrium.
    """

    rom: FloatingFrameModel
    method: str
    order: int
    pod_sv: np.ndarray
    hsv: np.ndarray | None
    hyper: object
    timings: dict = field(default_factory=dict)
    cache: dict = field(default_factory=dict)
    status: int = 0
    message: str = "ok"
    info: dict = field(default_factory=dict)


def _equilibrium_frame(plant, hub):
    s = plant.structure
    nd = s.ndof
    m_node = np.asarray(s.mass, dtype=float).reshape(-1, 3)[:, 0]
    x = np.asarray(plant.x_eq, dtype=float)
    P, V = x[:nd].reshape(-1, 3), x[nd:].reshape(-1, 3)
    ref = np.asarray(s.X, dtype=float)[hub]
    R, x_o, v_o, om = hub_frame(P[hub], V[hub], ref, m_node[hub])
    rho = (P - x_o) @ R
    rho[hub] = ref                           # the hub is the frame (rigid to the links' stretch)
    return rho, om, m_node, R


def _srp_hyper(plant, basis, rho_eq, hub, m_node, configs, outputs, tol):
    """:func:`~sailctrl.reduction.srp_hyper.srp_ecsw` of a plant's solar pressure on hub-frame
    configurations (rows of ``configs``) with the plant's outputs in them (the hub
    quaternion gives the sunlight in the hub frame)."""
    from .film_frame import _cayley_vector, film_frame_basis, film_frame_fit, film_reference
    from .floating import quat_to_matrix
    from .srp_hyper import srp_ecsw
    film, c, r = film_reference(rho_eq, hub, m_node)
    Phi_f = film_frame_basis(basis, r, film, m_node)
    mq = np.repeat(m_node, 3)
    qi = [plant.output_labels.index(f"q{i}") for i in range(4)]
    samples = []
    for rho, y in zip(configs, outputs):
        R, sf = film_frame_fit(rho.reshape(-1, 3), r, film, m_node, c)
        d = sf - r
        d[hub] = 0.0
        q = np.asarray(y, dtype=float)[qi]
        Rb = np.asarray(quat_to_matrix(q / np.linalg.norm(q)), dtype=float)
        samples.append((_cayley_vector(R), Phi_f.T @ (mq * d.reshape(-1)), Rb.T @ plant.srp.sun))
    return srp_ecsw(plant.srp, rho_eq, hub, m_node, Phi_f, samples, tol=tol)


def _tip_outputs(plant, rho_eq, hub):
    geo = getattr(plant, "geometry", None)
    if geo is None or not hasattr(geo, "tip"):
        return []
    centre = plant.structure.rigid_bodies[0].centre_node
    return [(f"tip{i + 1}_w", int(n), (0.0, 0.0, 1.0), float(rho_eq[centre, 2]))
            for i, n in enumerate(geo.tip)]


def _mass_orthonormal(B, mq):
    """Columns of ``B`` made orthonormal in the mass inner product (``B^T M B = I``)."""
    sq = np.sqrt(mq)
    Q, r = np.linalg.qr(sq[:, None] * B)
    keep = np.abs(np.diag(r)) > 1e-12 * np.abs(np.diag(r)).max()
    return Q[:, keep] / sq[:, None]


def hub_frame_reduction(plant, order=None, *, method="balanced", t_train=None, dt=None,
                        magnitude=None, n_obs=None, obs_scale=0.02, t_obs=None,
                        hyper_tol=2e-3, hyper=True, n_snapshots=80, cache=None,
                        executor=None, progress=True, run_budget_s=None, frame="film",
                        linear_groups=None, closure=None, closure_alpha=None,
                        hyper_srp=True, linear_tethers=None):
    """Reduce a spinning finite-element plant in its hub frame (see module docstring).

    Parameters
    ----------
    plant : sailctrl.fem.FEPlant
        3-D plant with a rigid hub (``structure.rigid_bodies[0]``), inputs hub
        torques, ``x_eq`` a spinning relative equilibrium (e.g. the sail).
    order : int, optional
        Flexible coordinates to keep (default the model file's
        ``reduction.order``, else 12).
    method : {"balanced", "pod"}
        Balanced shapes (Hankel values in the POD subspace) or the leading
        POD shapes.
    t_train, dt : float, optional
        Horizon and sample step of the training runs (default the model
        file's ``[reduction]`` ``t_final``/``dt``, else 400 s / 1 s).
    magnitude : float, optional
        Torque impulse of the training runs, N m s (default the model
        file's first ``reduction.magnitudes``, else 1).
    n_obs : int, optional
        POD shapes spanning the observability perturbations (default
        ``min(2 order, POD rank)``); ``2 n_obs`` free runs of ``t_obs``
        (default ``t_train / 2``).
    obs_scale : float
        Size of the observability perturbation along POD shape ``j``, in units
        of the RMS of that shape's coordinate over the training runs (the
        seed's per-coordinate perturbation scales: each shape is perturbed
        by as much as the inputs move it, not by a common length -- an
        in-plane shape displaced by a centimetre would strain the film a
        thousand times more than spinning does).
    hyper_tol : float
        ECSW training tolerance (relative residual of the reduced force).
    hyper : bool
        Hyper-reduce the elastic forces (default True) by ECSW; False keeps every
        element.  Film frame: only the film-internal groups left nonlinear are
        sampled (the membrane with ``linear_groups=()``); the tethers stay whole.
    hyper_srp : bool
        With solar pressure on, film frame: the pressure's triangles sampled by ECSW at
        ``hyper_tol`` (default True, whatever ``hyper`` says; :mod:`sailctrl.reduction.srp_hyper`,
        ``info["srp_ecsw"]``; default mesh: 34 of 844 triangles, 0.65 s -> 0.085 s per
        2000 s run, hub-rate NRMSE against the plant as with every triangle: 40.2 % after a
        0.1 N m pulse about x, 17.1 % with petal 1's devices diffuse).  False: every
        triangle.
    n_snapshots : int
        Configurations (body frame; film frame for film-frame models) the ECSW
        is trained on.
    cache : str, path or RunCache, optional
        Directory of finished runs (resumes an interrupted reduction).
    executor : concurrent.futures.Executor or "serial", optional
        Where the full-order runs go (default a local process pool; e.g.
        ``dask.distributed.Client(address).get_executor()``).
    progress : bool
    run_budget_s : float, optional
        Wall-clock seconds per full-order run; a run that exceeds it stops and
        the reduction fails with a message naming the run (instead of hanging
        on one hard run; such a run is not cached, so a rerun with more time
        redoes it).
    frame : {"film", "hub"}
        ``"film"`` (default): the film's rigid rotation against the hub is an
        exact coordinate and the shapes are film-frame displacements
        (:class:`~sailctrl.reduction.film_frame.FilmFrameModel`; the membrane is
        taken as its tangent about the equilibrium, ``linear_groups``).
        ``"hub"``: hub-frame shapes only
        (:class:`~sailctrl.reduction.floating.FloatingFrameModel`, the model of
        earlier releases: on the sail it is right only for tiny motions, since
        a linear basis stretches the tilting film).
    linear_groups : sequence of str, optional
        Film element groups taken as their tangent about the equilibrium
        (film frame only; default the membrane, or none when the model file
        says ``reduction.membrane = "nonlinear"``).  With the film frame the
        remaining nonlinear elements (the tethers) are all kept: the linearized
        membrane is projected once, so the model's cost does not grow with the
        mesh.  ``()`` keeps the membrane nonlinear (tension field, finite
        strain; needed with solar pressure, whose millimetre billow strains the
        film beyond its ~1e-6 working strain), hyper-reduced by ECSW.
    closure : {None, "none", "relaxed"}, optional
        ``"none"``: the linearized membrane alone (whatever the model file says).  ``"relaxed"``: the linearized membrane gets back the fraction ``alpha`` of its
        cubic and quartic energy along the shapes that the full plant keeps after in-plane
        relaxation, ``alpha`` fitted to the plant's membrane force on the training runs
        (:mod:`sailctrl.reduction.closure`; ``info["closure"]``).  Default the model
        file's ``reduction.membrane = "relaxed"``, else None (the tangent alone).  Film
        frame with linearized groups only; up to 12 shapes.  Not applied (a
        :class:`~sailctrl.errors.ClosureWarning`, ``info["closure"]["applied"]`` False) where
        the membrane's energy along the shapes is not a polynomial at the training
        amplitudes (wrinkled triangles switching regime) or alpha comes out at 0; the model
        file's choice is also skipped that way above 12 shapes or without a linearized group.
    closure_alpha : float, optional
        The relaxed closure's ``alpha`` (in [0, 1]) instead of the fit (still reported,
        ``info["closure"]["alpha_fitted"]``); needs the relaxed closure (given or the model
        file's).  The fit explains little of the projected membrane force and moves with the
        training runs' integration step (README "Time step").
    linear_tethers : bool, optional
        Film frame: the elements between hub and film (the center tethers) taken as their
        tangent about the equilibrium (:class:`~sailctrl.reduction.film_frame.FilmFrameModel`);
        default the model file's ``reduction.tethers = "linear"``, else False (their exact
        kernel).  For taut (pretensioned) tethers, where the exact kernel on a linear basis
        stiffens the nutation with amplitude far beyond the plant (``models/ikaros_taut.toml``:
        hub-rate wx / wy NRMSE after a 0.1 N m pulse 39 % -> 7 %); not for tethers that go
        slack (the default sail: 0.9 % -> 18 % at 0.01 N m).

    Returns
    -------
    HubFrameReduction
    """
    from .hyper import ecsw
    if method not in ("balanced", "pod"):
        raise ParameterError(f"method must be 'balanced' or 'pod', got {method!r}")
    if frame not in ("film", "hub"):
        raise ParameterError(f"frame must be 'film' or 'hub', got {frame!r}")
    if frame == "hub" and linear_groups:
        raise ParameterError("linear_groups: only the film frame (frame='film') linearizes groups")
    if linear_tethers is not None and not isinstance(linear_tethers, (bool, np.bool_)):
        raise ParameterError(f"linear_tethers must be True, False or None, got "
                             f"{linear_tethers!r}")
    if frame == "hub" and linear_tethers:
        raise ParameterError("linear_tethers: only the film frame (frame='film') linearizes "
                             "the tethers")
    s = plant.structure
    if s.dim != 3 or not s.rigid_bodies:
        raise ParameterError("plant must be a 3-D finite-element plant with a rigid hub")
    red = (getattr(plant, "config", None) or {}).get("reduction", {})
    order = int(red.get("order", 12) if order is None else order)
    t_train = float(red.get("t_final", 400.0) if t_train is None else t_train)
    dt = float(red.get("dt", 1.0) if dt is None else dt)
    magnitude = float((red.get("magnitudes") or [1.0])[0] if magnitude is None else magnitude)
    if linear_tethers is None:
        linear_tethers = frame == "film" and red.get("tethers") == "linear"
    lg_from_file = linear_groups is None and frame == "film" and red.get("membrane") == "nonlinear"
    if lg_from_file:
        linear_groups = ()                   # the model file's choice (reduction.membrane)
    closure_from_file = False
    if closure is None and frame == "film" and red.get("membrane") == "relaxed" \
            and (linear_groups is None or linear_groups):
        closure = "relaxed"                  # the model file's (not with linear_groups=())
        closure_from_file = True
    if closure not in (None, "none", "relaxed"):
        raise ParameterError(f"closure must be None, 'none' or 'relaxed', got {closure!r}")
    closure = None if closure == "none" else closure
    if closure_alpha is not None:
        closure_alpha = given_alpha(closure_alpha, "closure_alpha")
        if closure != "relaxed":
            raise ParameterError(f"closure_alpha={closure_alpha!r} sets the relaxed closure's "
                                 f"alpha: give closure='relaxed' (got closure={closure!r})")
    if closure and not closure_from_file and order > MAX_SHAPES:
        raise ParameterError(f"closure='relaxed' is fitted for up to {MAX_SHAPES} shapes, got "
                             f"order {order}; give closure='none' or a lower order")
    if closure and (frame != "film" or (linear_groups is not None and not linear_groups)):
        why = ("the model file's reduction.membrane = 'nonlinear'" if lg_from_file
               else "linear_groups=()")
        raise ParameterError(f"closure='relaxed' corrects a linearized membrane: it needs "
                             f"frame='film' and linear groups (got frame={frame!r}"
                             + ("" if frame != "film" else f", {why}") + ")")
    if not (t_train > 0 and dt > 0 and magnitude > 0 and obs_scale > 0):
        raise ParameterError(f"t_train, dt, magnitude and obs_scale must be > 0, got "
                             f"{t_train!r}, {dt!r}, {magnitude!r}, {obs_scale!r}")
    if order < 1:
        raise OrderError(f"order must be >= 1, got {order}")
    cache = cache if isinstance(cache, RunCache) else RunCache(cache)
    digest = plant_digest(plant)
    hub = hub_nodes(s)
    rho_eq, omega_eq, m_node, R_eq = _equilibrium_frame(plant, hub)
    mq = np.repeat(m_node, 3)
    timings = {}

    # 1. training runs ------------------------------------------------------------------
    t0 = time.perf_counter()
    # hub torques only: reflectivity inputs (solar pressure, ~1e-4 N m) enter the model
    # through the projected SRP kernel; their responses would not register in the snapshots
    scen = [{"type": "impulse", "axis": i, "magnitude": sg * magnitude}
            for i in range(s.ninputs) for sg in (1.0, -1.0)]
    runs = run_cached(full_run, [_task(plant, digest, sc, t_train, dt, 1, run_budget_s)
                                 for sc in scen], cache, executor, progress, "training runs")
    timings["training_runs_s"] = time.perf_counter() - t0
    bad = [sc for sc, r in zip(scen, runs) if int(r["status"]) != 0]
    if bad:
        raise ParameterError(f"training run {bad[0]} failed: {runs[scen.index(bad[0])]['message']}")
    Ds, Rhos, tilt = [], [], []
    for r in runs:
        if frame == "film":
            D, Rh, ang = film_frame_displacements(r["x"], rho_eq, hub, m_node)
            tilt.append(ang.max())
        else:
            D, Rh = body_frame_displacements(r["x"], rho_eq, hub, m_node)
        Ds.append(D)
        Rhos.append(Rh)
    D = np.vstack(Ds)

    # 2. POD ------------------------------------------------------------------------------
    t0 = time.perf_counter()
    sq = np.sqrt(mq)
    U, sv, _ = np.linalg.svd((D * sq).T, full_matrices=False)
    rank = int(np.sum(sv > 1e-10 * sv[0])) if sv.size and sv[0] > 0 else 0
    if rank < order:
        raise OrderError(f"order {order} exceeds the rank {rank} of the training snapshots; "
                         "lower order or add training runs")
    Phi_all = U[:, :rank] / sq[:, None]                     # Phi^T M Phi = I
    Phi_all[(np.array(hub)[:, None] * 3 + np.arange(3)).ravel()] = 0.0
    timings["pod_s"] = time.perf_counter() - t0

    hsv = None
    info = {"dof": s.ndof, "training_runs": len(scen), "t_train": t_train, "dt": dt,
            "magnitude": magnitude, "pod_rank": rank, "omega_eq": omega_eq.tolist(),
            "frame": frame}
    if tilt:
        info["training_film_tilt_max_deg"] = float(np.degrees(max(tilt)))
    if method == "pod":
        basis = Phi_all[:, :order]
    else:
        # 3. gramians in the POD subspace ------------------------------------------------
        n_obs = int(min(2 * order, rank) if n_obs is None else n_obs)
        if not order <= n_obs <= rank:
            raise OrderError(f"n_obs must be between order ({order}) and the POD rank ({rank}), "
                             f"got {n_obs}")
        t_obs = float(t_train / 2 if t_obs is None else t_obs)
        Phi = Phi_all[:, :n_obs]
        A = (D * mq) @ Phi                                   # modal displacements, S x n_obs
        W_t = np.concatenate([_trapezoid_weights(len(runs[0]["t"]), dt)] * len(runs))
        Wc = (A * W_t[:, None]).T @ A / (2 * magnitude ** 2)   # 2 rotations (+-)
        yi = [plant.output_labels.index(c) for c in COMPARED if c in plant.output_labels]
        Ytr = np.vstack([r["y"][:, yi] for r in runs])
        y_scale = np.sqrt(np.mean((Ytr - Ytr.mean(0)) ** 2, axis=0))
        y_scale[y_scale == 0] = 1.0
        t0 = time.perf_counter()
        obs = []
        cj = []
        a_rms = np.sqrt(np.mean(A ** 2, axis=0))
        for j in range(n_obs):
            shape = Phi[:, j].reshape(-1, 3)
            c = obs_scale * float(a_rms[j])
            cj.append(c)
            for sg in (1.0, -1.0):
                dx = (sg * c * shape @ R_eq.T).reshape(-1)     # body-frame shape, inertial axes
                obs.append({"type": "mode", "index": j, "sign": sg, "scale": c, "_dx": dx})
        oruns = run_cached(full_run, [_task(plant, digest, sc, t_obs, dt, 10 ** 9, run_budget_s)
                                      for sc in obs], cache, executor, progress,
                           "observability runs")
        bad = [j for j, r in enumerate(oruns) if int(r["status"]) != 0]
        if bad:
            sc = obs[bad[0]]
            raise ParameterError(
                f"observability run along POD shape {sc['index'] + 1} (sign {sc['sign']:+g}, "
                f"scale {sc['scale']:.3g}) failed: {oruns[bad[0]]['message']}; lower obs_scale "
                f"or n_obs, or give the runs more time (run_budget_s)")
        timings["observability_runs_s"] = time.perf_counter() - t0
        y_eq = np.asarray(plant.outputs(plant.x_eq))[yi]
        wo_t = _trapezoid_weights(len(oruns[0]["t"]), dt)
        Wo = np.zeros((n_obs, n_obs))
        Z = []
        for j in range(n_obs):
            # +- pair: the difference halves the even (quadratic) part of the response
            yp = (oruns[2 * j]["y"][:, yi] - y_eq) / y_scale
            ym = (oruns[2 * j + 1]["y"][:, yi] - y_eq) / y_scale
            Z.append((yp, ym))
        for i in range(n_obs):
            for j in range(i, n_obs):
                v = sum(float(np.sum(wo_t[:, None] * Z[i][k] * Z[j][k])) for k in (0, 1))
                Wo[i, j] = Wo[j, i] = v / (2 * cj[i] * cj[j])
        Lc = np.linalg.cholesky(Wc + 1e-14 * np.trace(Wc) * np.eye(n_obs))
        ew, ev = np.linalg.eigh(Wo)
        Lo = ev * np.sqrt(np.clip(ew, 0, None))
        Uh, hs, Vh = np.linalg.svd(Lo.T @ Lc)
        hsv = hs
        T = Lc @ Vh.T[:, :order] / np.sqrt(np.where(hs[:order] > 0, hs[:order], 1.0))
        basis = _mass_orthonormal(Phi @ T, mq)
        info.update(n_obs=n_obs, t_obs=t_obs, obs_scale=obs_scale,
                    obs_perturbation_max_m=[float(c * np.max(np.linalg.norm(
                        Phi[:, j].reshape(-1, 3), axis=1))) for j, c in enumerate(cj)],
                    output_scales=dict(zip([plant.output_labels[i] for i in yi],
                                           y_scale.tolist())))
    basis[(np.array(hub)[:, None] * 3 + np.arange(3)).ravel()] = 0.0

    # 4. hyper-reduction --------------------------------------------------------------------
    hy = None
    t0 = time.perf_counter()
    # the ECSW's training configurations: n_snapshots evenly over all training samples
    pick = np.linspace(0, len(D) - 1, min(n_snapshots, len(D))).round().astype(int)
    if hyper and frame == "hub":
        hy = ecsw(s, basis, np.vstack(Rhos)[pick].T, tol=hyper_tol)
        info["ecsw"] = {"selected": hy.n_selected, "elements": hy.n_elements,
                        "residual": hy.residual, "tol": hyper_tol}
    elif hyper and frame == "film":
        # the film-internal groups left nonlinear (the membrane, with linear_groups=()) are
        # sampled on film-frame configurations with the film-frame shapes; the tethers stay whole
        from .film_frame import default_linear_groups, film_frame_basis, film_reference
        lin = default_linear_groups(s) if linear_groups is None else tuple(linear_groups)
        film, _, r = film_reference(rho_eq, hub, m_node)
        in_film = np.isin(np.arange(s.nnodes), film)
        sampled = [g.name for g in s.groups if g.name not in lin and in_film[g.conn].all()]
        if sampled:
            Phi_f = film_frame_basis(basis, r, film, m_node)
            hy = ecsw(s, Phi_f, r.reshape(-1)[:, None] + D[pick].T, tol=hyper_tol,
                      groups=sampled)
            info["ecsw"] = {"selected": hy.n_selected, "elements": hy.n_elements,
                            "residual": hy.residual, "tol": hyper_tol, "groups": sampled}
    srp_hy = None
    if hyper_srp and frame == "film" and getattr(plant, "srp", None) is not None:
        # the pressure's triangles, sampled on the same configurations and the sunlight
        # the hub saw in them (sailctrl.reduction.srp_hyper)
        srp_hy = _srp_hyper(plant, basis, rho_eq, hub, m_node, np.vstack(Rhos)[pick],
                            np.vstack([r["y"] for r in runs])[pick], hyper_tol)
        info["srp_ecsw"] = srp_hy.describe()
    timings["ecsw_s"] = time.perf_counter() - t0

    # 5. the model --------------------------------------------------------------------------
    t0 = time.perf_counter()
    if frame == "film":
        from .film_frame import FilmFrameModel
        args = (plant, basis, rho_eq, omega_eq)
        kw = dict(linear_groups=linear_groups, hyper=hy, srp_hyper=srp_hy,
                  linear_tethers=bool(linear_tethers),
                  node_outputs=_tip_outputs(plant, rho_eq, hub),
                  name=f"{plant.name}_film{method[:3]}{order}")
        rom = FilmFrameModel(*args, **kw)
        skip = None          # the model file's choice that cannot apply: (warning, reason)
        if closure == "relaxed" and closure_from_file and not rom.linear_terms:
            skip = ("the model has no linearized group to correct", "no linearized group")
        elif closure == "relaxed" and closure_from_file and order > MAX_SHAPES:
            skip = (f"the closure is fitted for up to {MAX_SHAPES} shapes, got {order}; the "
                    "model keeps the linearized membrane", f"more than {MAX_SHAPES} shapes "
                    f"({order})")
        if skip:
            warnings.warn(f"reduction.membrane = 'relaxed' not applied: {skip[0]}",
                          ClosureWarning, stacklevel=2)
            info["closure"] = {"kind": "relaxed_membrane", "applied": False, "reason": skip[1]}
        elif closure == "relaxed":
            t1 = time.perf_counter()
            pot = relaxed_membrane(rom, s, D, alpha=closure_alpha)
            info["closure"] = pot.describe()
            if pot.info["applied"]:
                rom = FilmFrameModel(*args, potential=pot, **kw)
            else:
                warnings.warn(f"closure='relaxed' not applied: {pot.info['reason']}; the "
                              "model keeps the linearized membrane", ClosureWarning,
                              stacklevel=2)
            timings["closure_s"] = time.perf_counter() - t1
        rom.method = f"film_frame_{method}"
        info["linear_groups"] = list(rom.linear_groups)
        info["linear_tethers"] = rom.linear_tethers
    else:
        rom = FloatingFrameModel(plant, basis, rho_eq, omega_eq, hyper=hy,
                                 node_outputs=_tip_outputs(plant, rho_eq, hub),
                                 name=f"{plant.name}_hub{method[:3]}{order}")
        rom.method = f"hub_frame_{method}"
    rom.hsv = hsv
    rom.notes.append(f"{frame}-frame {method} reduction, {order} flexible shapes, "
                     f"{len(scen)} training runs of {t_train:g} s"
                     + (f", ECSW {hy.n_selected}/{hy.n_elements} elements" if hy else "")
                     + (f", relaxed membrane (alpha {info['closure']['alpha']:.3g})"
                        if info.get("closure", {}).get("applied") else "")
                     + (", linearized tethers" if info.get("linear_tethers") else ""))
    timings["model_s"] = time.perf_counter() - t0
    info["residual_eq"] = rom.residual_eq
    return HubFrameReduction(rom=rom, method=method, order=basis.shape[1], pod_sv=sv,
                             hsv=hsv, hyper=hy, timings=timings,
                             cache={"hits": cache.hits, "misses": cache.misses,
                                    "directory": None if cache.dir is None else str(cache.dir)},
                             info=info)


def default_scenarios(plant, t_final=2000.0):
    """Held-out scenarios of issue 5: a torque pulse about each hub axis, a 5 deg nutation,
    and (when the plant has reflectivity inputs) petal 1's devices switched diffuse."""
    torque = 0.1
    out = [{"name": f"pulse_{a}", "type": "pulse", "axis": i, "torque": torque,
            "t_on": 10.0, "t_off": 20.0} for i, a in enumerate("xyz")]
    out.append({"name": "nutation_5deg", "type": "nutation", "deg": 5.0})
    refl = [i for i, lab in enumerate(plant.input_labels) if lab.startswith("refl")]
    if refl:
        # a reflectivity-control pattern: petal 1's devices diffuse for the whole run
        out.append({"name": "reflectivity_refl1", "type": "pulse", "axis": refl[0],
                    "value": 1.0, "t_on": 0.0, "t_off": t_final})
    return out


def held_out_text(e):
    """Strings of one model's held-out entry: NRMSE in percent ("-" when not compared; the hub
    rates' worst axis and, ``rates_axes``, each axis), the cost ratio ("-" unless both runs
    were complete), a note when a run ended early, the hub rates' self-check (``self``: the
    run against itself at more substeps, "-" without) and the nutation's frequency error
    (``frequency``; "-" where the run holds fewer than three periods after 30 s)."""
    pct = lambda v: "-" if v is None else f"{100 * v:.1f} %"  # noqa: E731
    cost = e.get("cost_ratio")
    note = "" if e.get("complete", True) else \
        f" (compared to {e.get('compared_until_s', 0):.0f} s: a run ended early)"
    hz = (e.get("rates_horizon_s") or {}).get("2pct")
    sc = e.get("self_check")
    axes = [(e.get("nrmse") or {}).get(c) for c in COMPARED[:3]]
    fr = e.get("frequency")
    return {"self": "-" if not sc else f"{pct(sc['nrmse_rates'])} at {sc['substeps']} substeps",
            "rates": pct(e["nrmse_rates"]), "nutation": pct(e["nrmse_nutation"]),
            # per axis: the worst is often wz, whose range (the spin-rate ripple, ~1e-4 rad/s
            # on the default sail) is a fraction of the transverse rates'
            "rates_axes": "-" if None in axes else
            "wx / wy / wz " + " / ".join(f"{100 * v:.1f}" for v in axes) + " %",
            "tips": pct(e["nrmse_tips"]), "cost": "-" if cost is None else f"{cost:.2g}x",
            # the nutation's mean frequency against the truth's: over a long run the
            # hub-rate NRMSE is mostly this error's phase drift (2 % over 2000 s of a 47 s
            # nutation at 3.7e-4; sailctrl.pipeline.oscillation_mismatch)
            "frequency": "-" if not fr else
            f"{100 * fr['frequency_error']:+.3f} % ({fr['output']}, period "
            f"{fr['period_ref_s']:.1f} s)",
            "within_2pct": "-" if hz is None else (
                "whole run" if hz >= e.get("compared_until_s", np.inf) else
                f"{hz:.0f} s" if hz > 100.0 else "< 100 s"),
            "note": note}


def held_out_comparison(plant, roms, scenarios=None, *, t_final=2000.0, dt=1.0, cache=None,
                        executor=None, progress=True, repeats=1, reference=None,
                        self_check=4):
    """Full plant vs reduced models on scenarios the reduction did not see.

    Parameters
    ----------
    plant : the full plant
    roms : dict label -> FloatingFrameModel
    scenarios : list of dict, optional
        Default :func:`default_scenarios` (torque pulses about x, y, z; a 5
        deg initial nutation).
    t_final, dt : float
        Horizon and sample step, s.
    cache, executor, progress : as for :func:`hub_frame_reduction`
    repeats : int
        Reduced runs timed per scenario (default 1); ``wall_s`` is their median
        (``wall_s_min`` the fastest): a reduced run takes milliseconds, where one
        measurement varies by tens of per cent.
    reference : plant, optional
        The truth, when ``plant`` itself is not converged: the same structure with other
        integration settings (e.g. ``load_model(file, **{"simulation.dt": 0.25})``: the default
        sail's 0.5 s step moves the hub rates by 2-4 % after small pulses and nutations, by
        10-20 % at 0.1 N m and 5 deg; README).  Its runs are what the reduced models and
        ``plant`` are compared against; the cost ratios stay against ``plant``.
    self_check : int or None
        Each reduced run is repeated at this many times the substeps it took (default 4;
        None or 0: not), and the run is reported against that one (``self_check``): where a
        reduced model's own trajectory moves with its time step, as the full plant's does
        after the 0.1 N m pulses (session 17: the default model's hub rates at 4x its RK4
        substeps move by 10-24 % there and 21 % at 5 deg, 0.001 % after a 0.01 N m pulse),
        no step makes the comparison a measure of the model.

    Returns
    -------
    dict
        ``scenarios``: per scenario the full plant's wall time and status and,
        per ROM, NRMSE of hub rates (max over wx, wy, wz), nutation and tip
        deflections (max over the four) over the samples both runs reached
        (``compared_until_s``; ``complete`` is False when either ended early,
        and the NRMSE is None below 10 samples), ``rates_horizon_s`` (``{"2pct", "5pct"}``:
        how long the hub rates' NRMSE so far stays within 2 % / 5 %,
        :func:`~sailctrl.pipeline.nrmse_horizon` judged from 100 s on: 100 when they are out
        by then, ``compared_until_s`` when they never leave), the ROM's wall time (its first,
        compiling run is done before and reported as ``prepare_s``), status
        and the cost ratio (None unless both ran the whole horizon); with ``reference``,
        ``reference``: its wall time, status and the same NRMSE / horizon entry for ``plant``
        against it (``plant_vs_reference``); per ROM ``self_check``: ``substeps`` of the
        repeated run and the same NRMSE / horizon entry of the run against it (None when the
        model's scheme has no ``with_substeps``);
        ``series``: time series for plots (``full``: the truth; ``plant`` beside it when a
        reference is given).
    """
    from ..simulation import simulate
    repeats = positive_int("repeats", repeats)
    self_check = positive_int("self_check", self_check) if self_check else None
    scenarios = default_scenarios(plant, t_final) if scenarios is None else scenarios
    taken = sorted({"t", "full", "plant", "reference"} & set(roms))
    if taken:
        raise ParameterError(f"roms: the labels {taken} are taken by the comparison's own "
                             "series and entries; name the models otherwise")
    if reference is not None:
        _check_reference(plant, reference)
    full_len = int(round(t_final / dt)) + 1
    digest = plant_digest(plant)
    ref_digest = None if reference is None else plant_digest(reference)
    tasks = [_task(plant, digest, sc, t_final, dt, 10 ** 9) for sc in scenarios]
    same = ref_digest == digest
    ref_tasks = [] if reference is None or same else [
        _task(reference, ref_digest, sc, t_final, dt, 10 ** 9) for sc in scenarios]
    runs = run_cached(full_run, tasks + ref_tasks, cache, executor, progress,
                      "held-out full runs")
    # a reference identical to the plant: its runs are the plant's (not computed twice)
    fulls = runs[:len(tasks)]
    refs = fulls if same else (runs[len(tasks):] or [None] * len(tasks))
    yi = [plant.output_labels.index(c) for c in COMPARED]
    # a reduced model's first run compiles its step (gcc, once per model, cached on disk):
    # done here, so the wall times compared are those of the runs
    prepare = {}
    for label, rom in roms.items():
        t0 = time.perf_counter()
        simulate(rom, dt, dt=dt, x0=rom.z_eq if hasattr(rom, "z_eq") else None)
        prepare[label] = time.perf_counter() - t0
    report, series = {}, {}
    for sc, (spec, args), fr, rr in zip(scenarios, tasks, fulls, refs):
        name = sc.get("name", RunCache.key(spec)[:8])
        yp = fr["y"][:, yi]
        entry = {"full_wall_s": float(fr["wall_s"]), "full_status": int(fr["status"]),
                 "full_message": str(fr["message"]), "samples": int(len(fr["t"]))}
        yf, t_f = yp, fr["t"]                        # the truth: the plant, or the reference
        if rr is not None:
            yf, t_f = rr["y"][:, yi], rr["t"]
            entry["reference"] = {"full_wall_s": float(rr["wall_s"]),
                                  "full_status": int(rr["status"]),
                                  "full_message": str(rr["message"]),
                                  "plant_vs_reference": _held_out_metrics(t_f, yp, yf, dt,
                                                                          full_len)}
        series[name] = {"t": t_f, "full": yf}
        if rr is not None:
            series[name]["plant"] = yp
        x0 = args[1]
        pulse = args[4]
        for label, rom in roms.items():
            ri = [rom.output_labels.index(c) for c in COMPARED]
            walls = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                ufn = _input(rom, pulse, rom.ninputs)
                # the pulse depends on time only: one input sequence, one batch run
                useq = None if ufn is None else np.array([ufn(i * dt, None)
                                                          for i in range(full_len - 1)])
                res = simulate(rom, t_final, dt=dt, x0=rom.reduce_state(x0), u=useq)
                walls.append(time.perf_counter() - t0)
            wall = float(np.median(walls))
            yr = res.y[:, ri]
            m = _held_out_metrics(t_f, yr, yf, dt, full_len)
            entry[label] = {**{k: m[k] for k in ("nrmse_rates", "nrmse_nutation", "nrmse_tips")},
                            "wall_s": wall, "rates_horizon_s": m["rates_horizon_s"],
                            "wall_s_min": float(min(walls)), "repeats": int(repeats),
                            "compared_until_s": m["compared_until_s"],
                            "complete": m["complete"],
                            "prepare_s": prepare[label],
                            "cost_ratio": (float(fr["wall_s"]) / wall
                                           if wall > 0 and len(yr) == full_len
                                           and len(yp) == full_len else None),
                            "status": int(res.status), "message": res.message,
                            "substeps": res.info.get("substeps"),
                            "substep_retries": res.info.get("substep_retries", 0),
                            "nrmse": m["nrmse"], "frequency": m["frequency"],
                            "self_check": _self_check(rom, res, self_check, t_final, dt,
                                                      x0, useq, ri, full_len)}
            series[name][label] = yr
        report[name] = entry
    return {"scenarios": report, "series": series, "outputs": COMPARED}


def _self_check(rom, res, factor, t_final, dt, x0, useq, ri, full_len):
    """A reduced run against the same model at ``factor`` times its substeps (None when not
    asked, or when the model's scheme cannot be refined)."""
    from ..simulation import simulate
    scheme = getattr(rom, "integrator_hint", None)
    used = res.info.get("substeps")
    if not factor or not used or not hasattr(scheme, "with_substeps"):
        return None
    # simulate(substeps=) runs the model's own scheme (scheme.with_substeps) at those substeps
    fine = simulate(rom, t_final, dt=dt, x0=rom.reduce_state(x0), u=useq,
                    substeps=factor * int(used))
    m = _held_out_metrics(fine.t, res.y[:, ri], fine.y[:, ri], dt, full_len)
    return {"substeps": factor * int(used), "status": int(fine.status),
            **{k: m[k] for k in ("nrmse_rates", "nrmse_nutation", "nrmse_tips",
                                 "rates_horizon_s", "compared_until_s", "complete")}}


def _check_reference(plant, reference):
    """A reference plant must be the same structure with its own integration settings."""
    same = (getattr(reference, "output_labels", None) == plant.output_labels
            and getattr(reference, "ninputs", None) == plant.ninputs
            and getattr(getattr(reference, "structure", None), "ndof", None)
            == plant.structure.ndof
            and np.shape(getattr(reference, "x_eq", None)) == np.shape(plant.x_eq))
    if not same:
        raise ParameterError(
            "reference must be the same plant with other integration settings (same "
            f"structure, inputs and outputs); got {getattr(reference, 'name', reference)!r} "
            f"({getattr(getattr(reference, 'structure', None), 'ndof', '?')} DOF) for "
            f"{plant.name!r} ({plant.structure.ndof} DOF)")
    # another step, not another sail: the configurations may differ in how they are
    # integrated (and named, described, reduced) only
    ca, cb = getattr(plant, "config", None), getattr(reference, "config", None)
    if isinstance(ca, dict) and isinstance(cb, dict):
        free = {"simulation", "reduction", "name", "description"}
        diff = sorted(_config_differences({k: v for k, v in ca.items() if k not in free},
                                          {k: v for k, v in cb.items() if k not in free}))
        if diff:
            raise ParameterError(f"reference must differ from {plant.name!r} in [simulation] "
                                 f"only (another step, not another sail); it differs in "
                                 f"{', '.join(diff[:8])}{' ...' if len(diff) > 8 else ''}")
    if np.max(np.abs(reference.x_eq - plant.x_eq)) > 1e-9 * max(np.max(np.abs(plant.x_eq)), 1.0):
        raise ParameterError(f"reference: its equilibrium differs from {plant.name!r}'s "
                             "(another sail, not another step)")


def _config_differences(a, b, prefix=""):
    """Dotted keys where two nested configuration dicts differ."""
    out = []
    for key in set(a) | set(b):
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _config_differences(va, vb, f"{prefix}{key}.")
        elif json.dumps(va, sort_keys=True, default=str) != json.dumps(vb, sort_keys=True,
                                                                       default=str):
            out.append(f"{prefix}{key}")
    return out


def _held_out_metrics(t, y, y_ref, dt, full_len):
    """NRMSE of ``y`` against ``y_ref`` (columns :data:`COMPARED`) over the samples both
    reached, hub rates' 2 % / 5 % horizons, how far compared and whether complete."""
    from ..pipeline import nrmse, nrmse_horizon
    val = (lambda v: None if not np.isfinite(v) else float(v))  # noqa: E731
    n = min(len(y), len(y_ref))
    # compared over the samples both runs reached; a run that ended early is said so
    # (and a comparison over fewer than 10 samples is no comparison)
    e = nrmse(y[:n], y_ref[:n]) if n >= 10 else np.full(len(COMPARED), np.nan)
    # how long the hub rates stay within 2 % / 5 % (judged from 100 s on; the whole
    # comparison when they never leave it)
    hz = {f"{int(100 * tol)}pct": (min(nrmse_horizon(t[:n], y[:n, :3], y_ref[:n, :3],
                                                     tol=tol, t_min=100.0),
                                       (n - 1) * dt) if n >= 10 else None)
          for tol in (0.02, 0.05)}
    return {"nrmse_rates": val(np.max(e[:3])), "nrmse_nutation": val(e[3]),
            "nrmse_tips": val(np.max(e[4:])), "rates_horizon_s": hz,
            "compared_until_s": float((n - 1) * dt),
            "complete": bool(n == full_len and len(y) == full_len),
            "nrmse": dict(zip(COMPARED, [val(v) for v in e])),
            "frequency": _frequency_metrics(t[:n], y[:n], y_ref[:n]) if n >= 10 else None}


def _frequency_metrics(t, y, y_ref, t_start=30.0):
    """The nutation's mean frequency against the reference's, on the transverse hub rate
    (wx or wy) with the larger reference range, from ``t_start`` on (after the held-out
    pulses): ``{"output", "period_ref_s", "frequency_error"}``
    (:func:`sailctrl.pipeline.oscillation_mismatch`); None when fewer than three
    oscillations are seen or an output is not finite."""
    from ..pipeline import oscillation_mismatch
    late = t >= t_start
    if np.count_nonzero(late) < 10 or not (np.all(np.isfinite(y[late, :2]))
                                           and np.all(np.isfinite(y_ref[late, :2]))):
        return None
    j = int(np.argmax(np.ptp(y_ref[late, :2], axis=0)))
    o = oscillation_mismatch(t, y[:, j], y_ref[:, j], window=t[-1] - t[0] + 1.0,
                             t_start=t_start)
    if not np.isfinite(o["frequency_error"]):
        return None
    return {"output": COMPARED[j], "period_ref_s": o["period_ref"],
            "frequency_error": o["frequency_error"]}
