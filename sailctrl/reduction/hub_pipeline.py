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
``dask.distributed`` cluster's).  The runs and their frames are in
:mod:`sailctrl.reduction.hub_runs`, the stages 1-4 (and the quadratic manifold's fit) in
:mod:`sailctrl.reduction.hub_stages`; this module resolves the options, strings the stages
together and builds the model (step 5).  :func:`~sailctrl.reduction.held_out.held_out_comparison`
(module :mod:`sailctrl.reduction.held_out`) runs scenarios that the reduction never saw on
both models and reports output NRMSE and wall-time ratios.  The public names of the three
modules stay importable from here.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import ClosureWarning, OrderError, ParameterError
from ..runcache import RunCache
from .closure import MAX_SHAPES, given_alpha, relaxed_membrane
from .floating import FloatingFrameModel, hub_nodes
from .film_frame import DAMPING
from .frame_terms import _hub_torques
# the runs, the stages and the held-out checks live in their own modules; their public names
# stay importable from here
from .held_out import default_scenarios, held_out_comparison, held_out_text
from .hub_runs import (COMPARED, LATER_KEYS, body_frame_displacements, film_frame_displacements,
                       full_run, plant_digest, scenario_initial_state)
from .hub_stages import (_tip_outputs, balanced_basis, equilibrium_frame, hyper_reduce,
                         input_shape_basis, pod_basis, quadratic_shapes, training_snapshots)

__all__ = ["HubFrameReduction", "hub_frame_reduction", "COMPARED", "LATER_KEYS", "full_run",
           "body_frame_displacements", "film_frame_displacements", "plant_digest",
           "scenario_initial_state", "default_scenarios", "held_out_comparison",
           "held_out_text", "equilibrium_frame"]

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


def hub_frame_reduction(plant, order=None, *, method="balanced", t_train=None, dt=None,
                        magnitude=None, n_obs=None, obs_scale=0.02, t_obs=None,
                        hyper_tol=2e-3, hyper=True, n_snapshots=80, cache=None,
                        executor=None, progress=True, run_budget_s=None, frame="film",
                        linear_groups=None, closure=None, closure_alpha=None,
                        hyper_srp=True, linear_tethers=None, manifold=None,
                        manifold_ridge=None, manifold_rank=None, damping=None,
                        input_shapes=None):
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

    damping : {"linear", "exact", "relaxed", "condensed"}, optional
        Film frame: the damping of the linearized elements (the membrane; the center tethers
        with ``linear_tethers``) about the equilibrium, on the exact strain rate of the
        model's nodes (their elastic forces stay the tangent, their dissipation is the plant's
        on the model's motion), or that with the membrane's second-order strain rate relaxed
        by the least-dissipating in-plane motion of the film, or by the in-plane motion that
        keeps it in elastic equilibrium
        (:class:`~sailctrl.reduction.film_frame.FilmFrameModel`'s ``damping``; README
        "Session 24", "Session 25"); default the model file's ``reduction.damping``, else
        "linear".
    input_shapes : bool, optional
        Film frame: append to the ``order`` balanced / POD shapes, for each hub torque axis,
        the film's quasi-static deformation under the inertial load of a unit angular
        acceleration about it, hub held (a load-dependent Ritz vector,
        :func:`~sailctrl.reduction.hub_stages.input_shape_basis`; ``info["input_shapes"]``):
        the film's in-plane compliance under the hub's torques, which the training runs'
        shapes rank low (README "Session 25").  The model then has up to ``order + 3``
        shapes.  Default the model file's ``reduction.input_shapes``, else False.

    Returns
    -------
    HubFrameReduction
    """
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
    if damping is not None and not (isinstance(damping, str) and damping in DAMPING):
        raise ParameterError(f"damping must be one of {DAMPING}, got {damping!r}")
    if frame == "hub" and damping not in (None, "linear"):
        raise ParameterError(f"damping={damping!r}: only the film frame (frame='film') "
                             "linearizes elements")
    if input_shapes is not None and not isinstance(input_shapes, (bool, np.bool_)):
        raise ParameterError(f"input_shapes must be True, False or None, got {input_shapes!r}")
    if frame == "hub" and input_shapes:
        raise ParameterError("input_shapes: only the film frame (frame='film') takes them")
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
    if damping is None:
        damping = red.get("damping", "linear") if frame == "film" else "linear"
    if input_shapes is None:
        input_shapes = frame == "film" and bool(red.get("input_shapes", False))
    torque_axes = _hub_torques(s, 0, "film-frame") if input_shapes else []
    n_inputs = len(torque_axes)
    if manifold is None:
        manifold = "quadratic" if frame == "film" and red.get("manifold") == "quadratic" \
            else "linear"
    if manifold_ridge is None:
        from .manifold import DEFAULT_RIDGE
        manifold_ridge = float(red.get("manifold_ridge", DEFAULT_RIDGE))
    if manifold_rank is None:
        from .manifold import DEFAULT_RANK
        manifold_rank = red.get("manifold_rank", DEFAULT_RANK)
    n_shapes = order + n_inputs              # at most (an input shape in the basis is not added)
    n_products = n_shapes * (n_shapes + 1) // 2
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
    if closure and not closure_from_file and n_shapes > MAX_SHAPES:
        raise ParameterError(f"closure='relaxed' is fitted for up to {MAX_SHAPES} shapes, got "
                             f"order {order}" + (f" + {n_inputs} input shapes" if n_inputs
                                                  else "")
                             + "; give closure='none' or a lower order")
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
    rho_eq, omega_eq, m_node, R_eq = equilibrium_frame(plant, hub)
    mq = np.repeat(m_node, 3)
    timings = {}

    # 1. training runs ------------------------------------------------------------------
    t0 = time.perf_counter()
    runs, D, Rhos, tilt = training_snapshots(plant, digest, magnitude, t_train, dt, frame,
                                             rho_eq, hub, m_node, cache, executor, progress,
                                             run_budget_s)
    timings["training_runs_s"] = time.perf_counter() - t0

    # 2. POD ------------------------------------------------------------------------------
    t0 = time.perf_counter()
    Phi_all, sv, rank = pod_basis(D, mq, hub, order)
    timings["pod_s"] = time.perf_counter() - t0

    hsv = None
    info = {"dof": s.ndof, "training_runs": len(runs), "t_train": t_train, "dt": dt,
            "magnitude": magnitude, "pod_rank": rank, "omega_eq": omega_eq.tolist(),
            "frame": frame}
    if tilt:
        info["training_film_tilt_max_deg"] = float(np.degrees(max(tilt)))
    if method == "pod":
        basis = Phi_all[:, :order]
    else:
        # 3. gramians in the POD subspace ------------------------------------------------
        basis, hsv, obs_info, timings["observability_runs_s"] = balanced_basis(
            plant, digest, runs, D, Phi_all, order, mq, R_eq,
            n_obs=int(min(2 * order, rank) if n_obs is None else n_obs),
            # (half the training horizon, on the sample grid)
            t_obs=float(dt * max(1, round(t_train / 2 / dt)) if t_obs is None else t_obs),
            dt=dt, magnitude=magnitude,
            obs_scale=obs_scale, cache=cache, executor=executor, progress=progress,
            run_budget_s=run_budget_s)
        info.update(obs_info)
    basis[(np.array(hub)[:, None] * 3 + np.arange(3)).ravel()] = 0.0
    if input_shapes:
        basis, info["input_shapes"] = input_shape_basis(s, basis, rho_eq, omega_eq, hub, m_node,
                                                        torque_axes)

    # 4. hyper-reduction --------------------------------------------------------------------
    t0 = time.perf_counter()
    hy, srp_hy, hyper_info = hyper_reduce(
        plant, basis, D, Rhos, runs, rho_eq, hub, m_node, frame=frame, hyper=hyper,
        hyper_srp=hyper_srp, linear_groups=linear_groups, hyper_tol=hyper_tol,
        n_snapshots=n_snapshots)
    info.update(hyper_info)
    timings["ecsw_s"] = time.perf_counter() - t0

    # 5. the model --------------------------------------------------------------------------
    t0 = time.perf_counter()
    if frame == "film":
        from .film_frame import FilmFrameModel
        args = (plant, basis, rho_eq, omega_eq)
        kw = dict(linear_groups=linear_groups, hyper=hy, srp_hyper=srp_hy,
                  linear_tethers=bool(linear_tethers),
                  damping=damping,
                  node_outputs=_tip_outputs(plant, rho_eq, hub),
                  name=f"{plant.name}_film{method[:3]}{order}")
        rom = FilmFrameModel(*args, **kw)
        skip = None          # the model file's choice that cannot apply: (warning, reason)
        if closure == "relaxed" and closure_from_file and not rom.linear_terms:
            skip = ("the model has no linearized group to correct", "no linearized group")
        elif closure == "relaxed" and closure_from_file and basis.shape[1] > MAX_SHAPES:
            skip = (f"the closure is fitted for up to {MAX_SHAPES} shapes, got "
                    f"{basis.shape[1]}; the model keeps the linearized membrane",
                    f"more than {MAX_SHAPES} shapes ({basis.shape[1]})")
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
            psi2, info["manifold"] = quadratic_shapes(rom, s, runs, D, omega_eq,
                                                      manifold_ridge, int(manifold_rank))
            rom = FilmFrameModel(*args, potential=pot, quadratic=psi2, **kw)
        rom.method = f"film_frame_{method}"
        info["linear_groups"] = list(rom.linear_groups)
        info["linear_tethers"] = rom.linear_tethers
        info["damping"] = rom.damping
        info.setdefault("manifold", {"kind": "linear"})
    else:
        rom = FloatingFrameModel(plant, basis, rho_eq, omega_eq, hyper=hy,
                                 node_outputs=_tip_outputs(plant, rho_eq, hub),
                                 name=f"{plant.name}_hub{method[:3]}{order}")
        rom.method = f"hub_frame_{method}"
    rom.hsv = hsv
    n_in = info.get("input_shapes", {}).get("added", 0)
    rom.notes.append(f"{frame}-frame {method} reduction, {order} flexible shapes"
                     + (f" + {n_in} input shapes" if n_in else "") + ", "
                     f"{len(runs)} training runs of {t_train:g} s"
                     + (f", ECSW {hy.n_selected}/{hy.n_elements} elements" if hy else "")
                     + (f", relaxed membrane (alpha {info['closure']['alpha']:.3g})"
                        if info.get("closure", {}).get("applied") else "")
                     + (", linearized tethers" if info.get("linear_tethers") else "")
                     + (f", damping on the {info['damping']} strain rate"
                        if info.get("damping", "linear") != "linear" else "")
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
