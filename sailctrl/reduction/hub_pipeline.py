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
``dask.distributed`` cluster's).  :func:`~sailctrl.reduction.held_out.held_out_comparison`
(module :mod:`sailctrl.reduction.held_out`, its names still importable from here) runs
scenarios that the reduction never saw on both models and reports output NRMSE and
wall-time ratios.
"""

from __future__ import annotations

import hashlib
import json
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import ClosureWarning, OrderError, ParameterError
from ..gramians import _trapezoid_weights
from ..runcache import RunCache, array_digest, run_cached
from .closure import MAX_SHAPES, given_alpha, relaxed_membrane
from .floating import FloatingFrameModel, hub_frame, hub_nodes

__all__ = ["HubFrameReduction", "hub_frame_reduction", "full_run",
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
                        hyper_srp=True, linear_tethers=None, manifold=None,
                        manifold_ridge=None, manifold_rank=None):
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
    manifold : {"linear", "quadratic"}, optional
        Film frame: the shapes on a linear basis, or on a quadratic manifold whose
        second-order (in-plane) shapes are fitted to the training runs' even response
        (:func:`~sailctrl.reduction.manifold.fit_quadratic_manifold`, ``info["manifold"]``);
        default the model file's ``reduction.manifold``, else "linear".  Measured in the
        README ("A quadratic manifold"): on the default sail it moves the hub-rate error
        after 0.05 N m pulses about x / y from 38 / 30 % to 11 / 10 %, doubles it at 0.01 N m
        (0.9 -> 1.9 %) and costs 1.4x the instructions.
    manifold_ridge : float, optional
        The fit's Tikhonov weight (default the model file's ``reduction.manifold_ridge``, else
        :data:`~sailctrl.reduction.manifold.DEFAULT_RIDGE`).
    manifold_rank : int, optional
        The second-order shapes kept (default the model file's ``reduction.manifold_rank``,
        else :data:`~sailctrl.reduction.manifold.DEFAULT_RANK`).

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
    if manifold not in (None, "linear", "quadratic"):
        raise ParameterError(f"manifold must be 'linear' or 'quadratic', got {manifold!r}")
    if frame == "hub" and manifold == "quadratic":
        raise ParameterError("manifold='quadratic': only the film frame (frame='film') has "
                             "a quadratic manifold")
    if manifold_ridge is not None and not (isinstance(manifold_ridge, (int, float))
                                           and manifold_ridge >= 0):
        raise ParameterError(f"manifold_ridge must be a number >= 0, got {manifold_ridge!r}")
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
    if manifold is None:
        manifold = "quadratic" if frame == "film" and red.get("manifold") == "quadratic" \
            else "linear"
    if manifold_ridge is None:
        from .manifold import DEFAULT_RIDGE
        manifold_ridge = float(red.get("manifold_ridge", DEFAULT_RIDGE))
    if manifold_rank is None:
        from .manifold import DEFAULT_RANK
        manifold_rank = red.get("manifold_rank", DEFAULT_RANK)
    n_products = order * (order + 1) // 2
    if manifold == "quadratic" and not (isinstance(manifold_rank, (int, np.integer))
                                        and 1 <= manifold_rank <= n_products):
        raise ParameterError(f"manifold_rank must be an integer in [1, {n_products}] for order "
                             f"{order}, got {manifold_rank!r}")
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
        pot = None
        if closure == "relaxed" and not skip:
            # fitted on the linear basis (its polynomial is the membrane's along Phi eta)
            t1 = time.perf_counter()
            pot = relaxed_membrane(rom, s, D, alpha=closure_alpha)
            info["closure"] = pot.describe()
            if pot.info["applied"]:
                if manifold != "quadratic":          # else built once, below
                    rom = FilmFrameModel(*args, potential=pot, **kw)
            else:
                pot = None
                warnings.warn(f"closure='relaxed' not applied: {info['closure']['reason']}; "
                              "the model keeps the linearized membrane", ClosureWarning,
                              stacklevel=2)
            timings["closure_s"] = time.perf_counter() - t1
        if manifold == "quadratic":
            psi2, info["manifold"] = _quadratic_shapes(rom, s, runs, D, omega_eq,
                                                       manifold_ridge, int(manifold_rank))
            rom = FilmFrameModel(*args, potential=pot, quadratic=psi2, **kw)
        rom.method = f"film_frame_{method}"
        info["linear_groups"] = list(rom.linear_groups)
        info["linear_tethers"] = rom.linear_tethers
        info.setdefault("manifold", {"kind": "linear"})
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
                     + (", linearized tethers" if info.get("linear_tethers") else "")
                     + (f", quadratic manifold (ridge {manifold_ridge:g}, rank "
                        f"{manifold_rank})"
                        if manifold == "quadratic" else ""))
    timings["model_s"] = time.perf_counter() - t0
    info["residual_eq"] = rom.residual_eq
    return HubFrameReduction(rom=rom, method=method, order=basis.shape[1], pod_sv=sv,
                             hsv=hsv, hyper=hy, timings=timings,
                             cache={"hits": cache.hits, "misses": cache.misses,
                                    "directory": None if cache.dir is None else str(cache.dir)},
                             info=info)


def _quadratic_shapes(rom, structure, runs, D, omega_eq, ridge, rank):
    """Second-order shapes of a quadratic manifold for a film-frame model ``rom`` from the
    training runs (``+-`` pairs per input, their film-frame snapshots stacked in ``D``),
    in the film's plane (normal: the spin axis); ``(Psi2, info)``."""
    from .film_frame import film_reference, film_rotation_fields
    from .manifold import fit_quadratic_manifold
    n = len(runs[0]["t"])
    pairs = [(D[2 * i * n:(2 * i + 1) * n], D[(2 * i + 1) * n:(2 * i + 2) * n])
             for i in range(len(runs) // 2)]
    film, _, r = film_reference(rom.rho_eq, rom.hub, rom.m_node)
    psi2, fit = fit_quadratic_manifold(
        pairs, rom.V, np.repeat(rom.m_node, 3),
        rotations=film_rotation_fields(r, film, structure.nnodes), ridge=ridge,
        normal=np.asarray(omega_eq, dtype=float), rank=rank)
    return psi2, {"kind": "quadratic", "ridge": ridge, **fit}


#: Public names that moved to :mod:`sailctrl.reduction.held_out` (session 19), still
#: importable here.
_HELD_OUT = ("default_scenarios", "held_out_comparison", "held_out_text")


def __getattr__(name):
    # a lazy re-export: held_out imports this module, so it cannot be imported at the top
    if name in _HELD_OUT:
        from . import held_out
        return getattr(held_out, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
