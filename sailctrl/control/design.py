"""Controller files and the design job behind ``sailctrl design CONTROLLER_FILE --out DIR``.

The controller file itself (its keys, bounds and checks) is described in
:mod:`sailctrl.control.controller_file`.

``design_job`` builds the controller on the design model, runs it against
the plant (:func:`~sailctrl.control.closed_loop.run_closed_loop`) and writes
``closed_loop.npz`` (``t, y, u, output_labels, input_labels``; pointing manoeuvres also
``pointing_error_deg`` of the hub spin axis and, when the plant has ``angular_momentum(x)``,
``momentum_pointing_error_deg``, per sample; and ``nutation_deviation_deg``, the nutation
metrics' measure, when the plant has the angular momentum),
``summary.json`` (settling time, final error, torque used; MPC: solve times)
and ``closed_loop.png``.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

import numpy as np

from ..errors import ModelFileError, ParameterError, SailctrlError
from .closed_loop import Actuators, Sensors, run_closed_loop, spin_axis_of
# the file's schema and loader (their own module since session 26)
from .controller_file import CONTROLLER_SCHEMA, load_controller

__all__ = ["CONTROLLER_SCHEMA", "load_controller", "build_controller", "design_job",
           "rigid_equivalent"]


@contextlib.contextmanager
def _naming(cfg, key, value):
    """Re-raise a library error met while acting on a controller file's ``key`` with the file
    and the key in front of its message (the same error class)."""
    try:
        yield
    except SailctrlError as exc:
        msg = f"{cfg['_source']}: {key} = {value!r}: {exc}"
        try:
            new = type(exc)(msg)
        except TypeError:                    # a class with a richer constructor
            new = ModelFileError(msg)
        raise new from None


def rigid_equivalent(plant, name=None):
    """The plant frozen into one rigid body at its spinning equilibrium (``design.model = "rigid"``).

    A :class:`~sailctrl.plants.rigid.RigidSpacecraft` whose body frame is the plant's hub frame:
    inertia ``J = R^T I(x_eq) R`` (``I`` the deformed craft's inertia tensor about its mass
    centre in inertial axes, ``plant.inertia_tensor(x_eq)``; ``R`` the hub rotation at
    ``x_eq``) and the plant's spin rate.  Its spin axis (the major principal axis of ``J``) is
    then the hub-frame direction of the equilibrium's spin, tilted from hub z as in the plant.
    It has the hub outputs ``q0..q3, wx, wy, wz, nutation`` and no tips: it cannot see the film.
    A rigid plant (``RigidSpacecraft``) is its own rigid equivalent.
    """
    from ..plants.rigid import RigidSpacecraft
    if isinstance(plant, RigidSpacecraft):
        return plant
    for attr in ("inertia_tensor", "x_eq", "omega"):
        if not hasattr(plant, attr):
            raise ParameterError(f"design.model = 'rigid': the plant {type(plant).__name__} has "
                                 f"no {attr!r} (needs inertia_tensor(x), x_eq and omega)")
    x = np.asarray(plant.x_eq, float)
    I = np.asarray(plant.inertia_tensor(x), float)
    R = np.asarray(plant.hub_rotation(x), float) if hasattr(plant, "hub_rotation") else np.eye(3)
    J = R.T @ I @ R
    J = 0.5 * (J + J.T)
    return RigidSpacecraft(J, float(plant.omega),
                           name=name or f"rigid_{getattr(plant, 'name', 'plant')}")


def resolve_design_model(cfg, plant):
    """The design model named by ``design.model`` (``plant`` reuses the plant object)."""
    from ..models import load_model
    spec = cfg["design"]["model"]
    if spec == "plant":
        return plant
    if cfg["design"].get("plant_overrides") is not None and (
            spec in ("rigid", "linearized") or spec.startswith("reduced:")):
        plant = load_model(cfg["plant"]["model"], **cfg["design"]["plant_overrides"])
    if spec == "rigid":
        return rigid_equivalent(plant)
    if spec.startswith("reduced:"):
        order = int(spec.split(":", 1)[1])
        if hasattr(plant, "reduced_model"):   # a plant that knows its own (hub-frame) reduction
            return plant.reduced_model(order=order)
        from ..reduction import balanced_truncation
        return balanced_truncation(plant, order=order)
    if spec == "linearized":
        from ..sail.linearized import linearized_plant
        return linearized_plant(plant)
    if spec.startswith("rom:"):
        from ..export.files import load_rom
        d = Path(spec.split(":", 1)[1])
        if not d.is_absolute() and not d.exists():
            d = Path(cfg["_source"]).parent / d
        return load_rom(d)
    return load_model(spec, **cfg["design"]["overrides"])


def build_controller(cfg, design_model, qp_settings=None):
    """The controller a validated controller file describes, designed on ``design_model``.

    ``qp_settings`` (linear MPC only): the QP solver's settings over the shipped ones
    (benchmarks).
    """
    from .mpc_linear import LinearMPC
    from .nmpc import NonlinearMPC
    from .nutation import LQRNutation, RateFeedback
    kind, dt, b = cfg["kind"], cfg["run"]["dt"], cfg["bounds"]
    if kind == "nutation_rate":
        return RateFeedback(dt, cfg["rate"]["gain"], spin_axis=spin_axis_of(design_model))
    if kind == "nutation_lqr":
        q = cfg["lqr"]
        return LQRNutation.design(design_model, dt, q_transverse=q["q_transverse"],
                                  q_spin=q["q_spin"], q_states=q["q_states"], r=q["r"],
                                  q_nutation=q["q_nutation"], decay_rate=q["decay_rate"],
                                  estimator=q["estimator"], rate_noise=q["rate_noise"],
                                  process_noise=q["process_noise"], torque_max=b["torque_max"])
    m = cfg["mpc"]
    common = dict(horizon=m["horizon"], target_axis=b["target_axis"], torque_max=b["torque_max"],
                  q_pointing=m["q_pointing"], q_rate=m["q_rate"], r=m["r"],
                  terminal_weight=m["terminal_weight"], output_max=m["output_max"] or None,
                  tip_deflection_max=b["tip_deflection_max"], slack_weight=m["slack_weight"])
    if kind == "attitude_mpc":
        return LinearMPC.design(design_model, dt, q_states=m["q_states"], soft=m["soft"],
                                estimator=m["estimator"], rate_noise=m["rate_noise"],
                                process_noise=m["process_noise"], qp_solver=m["qp_solver"],
                                qp_settings=qp_settings, q_alignment=m["q_alignment"],
                                point=m["point"], **common)
    if m["solver"] == "rti":
        from .nmpc_rti import RealTimeIterationMPC
        return RealTimeIterationMPC.design(
            design_model, dt, compiled=m["compiled"], substeps=m["substeps"],
            sensitivities=m["sensitivities"], shooting=m["shooting"], integrator=m["integrator"],
            iterations=max(1, m["sqp_iterations"]), initial_iterations=m["initial_iterations"],
            point=m["point"], q_alignment=m["q_alignment"], rate_noise=m["rate_noise"],
            process_noise=m["process_noise"], **common)
    return NonlinearMPC.design(design_model, dt, solver=m["solver"], qpsol=m["qpsol"],
                               compiled=m["compiled"], hessian=m["hessian"],
                               sqp_iterations=m["sqp_iterations"],
                               substeps=m["substeps"],
                               max_iter=m["max_iter"], rate_noise=m["rate_noise"],
                               process_noise=m["process_noise"], point=m["point"],
                               q_alignment=m["q_alignment"], **common)


def _initial_state(plant, nutation_deg):
    if not hasattr(plant, "initial_state"):
        if nutation_deg:
            raise ParameterError("the plant has no initial_state(nutation_deg)")
        return None
    try:
        return plant.initial_state(nutation_deg=nutation_deg)
    except TypeError:
        if nutation_deg:
            raise
        return plant.initial_state()


def _json(v):
    if isinstance(v, dict):
        return {str(k): _json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def design_job(controller_file, out, *, overrides=None, progress=False):
    """Design the controller of ``controller_file``, run it against its plant, write the products.

    Parameters
    ----------
    controller_file : str or path
        A controller file (or a name in ``controllers/``).
    out : str or path
        Output directory: ``closed_loop.npz``, ``summary.json``, ``closed_loop.png``.
    overrides : dict, optional
        Dotted overrides of the controller file's keys.
    progress : bool

    Returns
    -------
    dict
        The summary written to ``summary.json``.

    Examples
    --------
    >>> import tempfile
    >>> s = design_job("controllers/nutation_rate.toml", tempfile.mkdtemp())  # doctest: +SKIP
    >>> s["nutation_final_deg"] < 0.1  # doctest: +SKIP
    True
    """
    from .. import plots
    from ..models import load_model, model_path
    cfg = load_controller(controller_file, **(overrides or {}))
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"out: {str(out)!r} exists and is not a directory")
    ov = cfg["plant"]["overrides"]
    # the model named under plant.model, then an override's typo under plant.overrides
    with _naming(cfg, "plant.model", cfg["plant"]["model"]):
        source = model_path(cfg["plant"]["model"])
        if not source.is_file():
            raise ModelFileError(f"no model file {str(source)!r}")
    with _naming(cfg, "plant.overrides" if ov else "plant.model",
                 ov if ov else cfg["plant"]["model"]):
        plant = load_model(cfg["plant"]["model"], **ov)
    t0 = time.perf_counter()
    with _naming(cfg, "design.model", cfg["design"]["model"]):
        design_model = resolve_design_model(cfg, plant)
        controller = build_controller(cfg, design_model)
    t_design = time.perf_counter() - t0
    with _naming(cfg, "plant.nutation_deg", cfg["plant"]["nutation_deg"]):
        x0 = _initial_state(plant, cfg["plant"]["nutation_deg"])
    out.mkdir(parents=True, exist_ok=True)
    b, s = cfg["bounds"], cfg["sensors"]
    pointing = cfg["kind"] in ("attitude_mpc", "attitude_nmpc")
    t1 = time.perf_counter()
    res = run_closed_loop(
        plant, controller, cfg["run"]["t_final"],
        x0=x0,
        sensors=Sensors(rate_noise=s["rate_noise"], attitude_noise=s["attitude_noise"],
                        delay=s["delay"], seed=s["seed"]),
        actuators=Actuators(torque_max=b["torque_max"]),
        target_axis=b["target_axis"] if pointing else None,
        nutation_tol_deg=cfg["metrics"]["nutation_tol_deg"],
        pointing_tol_deg=cfg["metrics"]["pointing_tol_deg"], progress=progress)
    t_run = time.perf_counter() - t1
    errors = res.series         # the metrics' error measures per sample (deg)
    np.savez(out / "closed_loop.npz", t=res.t, y=res.y, u=res.u,
             output_labels=np.array(res.output_labels), input_labels=np.array(res.input_labels),
             **errors)
    met = res.metrics
    if pointing:
        settling, final = met.get("pointing_settling_time_s"), met.get("pointing_final_error_deg")
    else:
        settling, final = met.get("nutation_decay_time_s"), met.get("nutation_final_deg")
    summary = {
        "controller_file": cfg["_source"], "kind": cfg["kind"], "name": cfg["name"],
        "plant": str(getattr(plant, "model_file", cfg["plant"]["model"])),
        "plant_overrides": cfg["plant"]["overrides"],
        "design_model": cfg["design"]["model"],
        "design_plant_overrides": cfg["design"].get("plant_overrides"),
        "sensors": dict(s),
        "settling_time_s": settling, "final_error_deg": final,
        "torque_max": b["torque_max"], "torque_max_used": met.get("torque_max_used"),
        "tip_deflection_max": b["tip_deflection_max"],
        "torque_impulse_Nms": met.get("torque_impulse_Nms"),
        "design_time_s": t_design, "run_time_s": t_run,
        "status": res.status, "message": res.message,
    }
    info = res.controller_info
    for k in ("solve_time_ms_median", "solve_time_ms_max"):
        if k in info:
            summary[k] = info[k]
    summary["metrics"] = met
    summary["controller"] = info
    summary = _json(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    # plot: nutation / pointing error, rates, torques
    series, ylabels = {}, []
    if "nutation" in res.output_labels:
        series["nutation"] = np.degrees(res.output("nutation"))
        ylabels.append("nutation [deg]")
    if pointing and "pointing_error_deg" in errors:
        series["pointing"] = ({"hub spin axis": errors["pointing_error_deg"],
                               "angular momentum": errors["momentum_pointing_error_deg"]}
                              if "momentum_pointing_error_deg" in errors
                              else errors["pointing_error_deg"])
        ylabels.append("pointing error [deg]")
    series["rates"] = {lab: res.output(lab) for lab in ("wx", "wy", "wz")
                       if lab in res.output_labels}
    ylabels.append("hub rates [rad/s]")
    series["torque"] = {lab: res.u[:, res.input_labels.index(lab)] for lab in ("tx", "ty", "tz")
                        if lab in res.input_labels}
    ylabels.append("hub torque [N m]")
    plots.time_series(res.t, series, out / "closed_loop.png", ylabels=ylabels,
                      title=f"{cfg['name']}: closed loop on {Path(summary['plant']).stem}")
    return summary
