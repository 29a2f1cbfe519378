"""Controller files and the design job behind ``sailctrl design CONTROLLER_FILE --out DIR``.

A controller file (TOML, validated on load; errors name the dotted key)::

    kind = "nutation_lqr"          # nutation_rate | nutation_lqr | attitude_mpc | attitude_nmpc
    name = "nutation_lqr"
    [plant]                        # the plant the closed loop runs against
    model = "rigid_sail"           # a model name or file (ikaros once it exists)
    overrides = {}                 # dotted model-file overrides
    nutation_deg = 5.0             # initial nutation of the run (plant.initial_state)
    [design]                       # plant_overrides = {...}: see CONTROLLER_SCHEMA
    model = "plant"                # "plant" (the plant itself), a model name or file,
                                   # "reduced:<order>" (plant.reduced_model(order=...) if the
                                   # plant has one, else balanced truncation of the plant),
                                   # "rom:<dir>" (a saved reduced model), "rigid" (the
                                   # plant frozen into one rigid body: rigid_equivalent)
                                   # or "linearized" (the FE plant linearized about its
                                   # spinning equilibrium, every DOF: linearized_plant)
    [run]
    t_final = 400.0                # s
    dt = 1.0                       # controller sample time, s
    [bounds]                       # the bound keys may also stand at the top level or in
                                   # any other table; a key given twice needs one value
    torque_max = 0.2               # N m per axis
    target_axis = [0.17, 0.0, 0.98]   # desired spin axis, inertial (pointing manoeuvres)
    tip_deflection_max = 0.5       # m (MPC; ignored with a note when the model has no tips)
    [sensors]  rate_noise, attitude_noise, delay, seed
    [rate]     gain
    [lqr]      q_transverse, q_spin, q_states, q_nutation, decay_rate, r, estimator, rate_noise,
               process_noise
    [mpc]      horizon, q_pointing, q_rate, r, terminal_weight, soft, slack_weight,
               output_max, point ("hub" | "momentum"), q_alignment,
               qp_solver ("osqp" | "daqp", linear MPC), estimator, solver, qpsol, compiled,
               hessian, sqp_iterations, substeps, max_iter, shooting, sensitivities,
               initial_iterations
                                   # NMPC: solver = "ipopt" | "sqpmethod" (qpsol "qrqp" |
                                   # "osqp"); hessian = "auto" | "exact" | "gauss-newton"
                                   # (sqpmethod) | "limited-memory"; sqp_iterations = 0
                                   # (converge) or k >= 1 (real-time iteration: k SQP
                                   # steps per sample, sqpmethod); compiled = true: the
                                   # NLP functions as C (gcc, cached).  solver = "rti":
                                   # RealTimeIterationMPC (Gauss-Newton RTI, condensed
                                   # QP by DAQP; shooting, sensitivities,
                                   # initial_iterations; compiled: the stage functions)
    [metrics]  nutation_tol_deg, pointing_tol_deg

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
from ..modelfile import Field, apply_overrides, read_toml, validate
from .closed_loop import Actuators, Sensors, run_closed_loop, spin_axis_of

__all__ = ["CONTROLLER_SCHEMA", "load_controller", "build_controller", "design_job",
           "rigid_equivalent"]

KINDS = ("nutation_rate", "nutation_lqr", "attitude_mpc", "attitude_nmpc")


def _axis(v):
    if not (isinstance(v, list) and len(v) == 3 and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)):
        return f"must be a list of 3 numbers, got {v!r}"
    if not np.all(np.isfinite(np.asarray(v, float))):
        return f"must be finite, got {v!r}"
    if not np.linalg.norm(np.asarray(v, float)) > 0:
        return f"must be a non-zero vector, got {v!r}"
    return None


def _design_model(v):
    if v == "plant" or not v.startswith(("reduced:", "rom:")):
        return None
    if v.startswith("reduced:"):
        try:
            return None if int(v.split(":", 1)[1]) >= 1 else "the order must be >= 1"
        except ValueError:
            return f"'reduced:<order>' needs an integer order, got {v!r}"
    return None if v.split(":", 1)[1] else "'rom:<dir>' needs a directory"


def _estimator(v):
    return None if v in ("auto", "kalman", "none") else "must be 'auto', 'kalman' or 'none'"


CONTROLLER_SCHEMA = {
    "kind": Field(str, choices=KINDS, doc="controller family"),
    "name": Field(str, default="controller", doc="name"),
    "description": Field(str, default="", doc="free text"),
    "plant": {
        "model": Field(str, default="rigid_sail", doc="plant model name or file"),
        "overrides": Field(dict, default={}, doc="dotted model-file overrides of the plant"),
        "nutation_deg": Field(float, default=0.0, nonnegative=True,
                              doc="initial nutation of the run, deg"),
    },
    "design": {
        "model": Field(str, default="plant", check=_design_model,
                       doc="'plant', a model name/file, 'reduced:<order>', 'rom:<dir>', "
                           "'rigid' or 'linearized'"),
        "overrides": Field(dict, default={}, doc="dotted overrides of a named design model"),
        "plant_overrides": Field(dict, default=None,
                                 doc="'reduced:<order>', 'rigid' and 'linearized': build the "
                                     "design model "
                                     "from plant.model with these overrides instead of the "
                                     "closed-loop plant (robustness: design on the nominal "
                                     "plant, run against a perturbed one)"),
    },
    "run": {
        "t_final": Field(float, positive=True, default=400.0, doc="closed-loop duration, s"),
        "dt": Field(float, positive=True, default=1.0, doc="controller sample time, s"),
    },
    "bounds": {
        "torque_max": Field(float, positive=True, doc="hub torque bound per axis, N m"),
        "target_axis": Field(list, default=None, check=_axis,
                             doc="desired spin-axis direction, inertial"),
        "tip_deflection_max": Field(float, default=None, positive=True,
                                    doc="tip out-of-plane deflection bound, m"),
    },
    "sensors": {
        "rate_noise": Field(float, default=0.0, nonnegative=True, doc="gyro noise, rad/s"),
        "attitude_noise": Field(float, default=0.0, nonnegative=True,
                                doc="star-tracker noise, rad"),
        "delay": Field(int, default=0, minimum=0, doc="measurement delay, samples"),
        "seed": Field(int, default=0, doc="noise seed"),
    },
    "rate": {
        "gain": Field(float, default=20.0, positive=True, doc="transverse-rate gain, N m s/rad"),
    },
    "lqr": {
        "q_transverse": Field(float, default=1e4, positive=True,
                              doc="weight on transverse rates, 1/(rad/s)^2"),
        "q_spin": Field(float, default=1e4, positive=True, doc="weight on the spin rate"),
        "q_states": Field(float, default=1e-6, positive=True, doc="weight on every state"),
        "q_nutation": Field(float, default=0.0, nonnegative=True,
                            doc="weight on the nutation angle (transverse body angular "
                                "momentum / |H|), 1/rad^2; needs body_angular_momentum"),
        "decay_rate": Field(float, default=0.0, nonnegative=True,
                            doc="prescribed degree of stability of the state feedback on "
                                "the design model, 1/s (LQR on exp(alpha dt) (A, B))"),
        "r": Field(float, default=1.0, positive=True, doc="torque weight, 1/(N m)^2"),
        "estimator": Field(str, default="auto", check=_estimator, doc="Kalman filter use"),
        "rate_noise": Field(float, default=1e-4, positive=True, doc="KF gyro noise, rad/s"),
        "process_noise": Field(float, default=1e-5, positive=True,
                                doc="KF process noise per state per sample"),
    },
    "mpc": {
        "horizon": Field(int, default=30, minimum=1, doc="prediction steps"),
        "q_pointing": Field(float, default=1e3, positive=True, doc="pointing weight, 1/rad^2"),
        "q_rate": Field(float, default=1e3, nonnegative=True, doc="rate weight, 1/(rad/s)^2"),
        "q_states": Field(float, default=1e-6, nonnegative=True, doc="weight on every state"),
        "r": Field(float, default=1.0, positive=True, doc="torque weight, 1/(N m)^2"),
        "terminal_weight": Field(float, default=10.0, positive=True, doc="last-stage multiplier"),
        "soft": Field(bool, default=True, doc="output bounds soft (slack) or hard"),
        "slack_weight": Field(float, default=1e4, positive=True, doc="slack weight"),
        "output_max": Field(dict, default={}, doc="output label -> bound (linear outputs)"),
        "point": Field(str, default="hub", choices=("hub", "momentum"),
                       doc="MPC: point the hub's spin axis or the angular momentum"),
        "q_alignment": Field(float, default=0.0, nonnegative=True,
                             doc="point = 'momentum': weight on the hub axis "
                                 "being off the angular momentum, 1/rad^2"),
        "qp_solver": Field(str, default="osqp", choices=("osqp", "daqp"),
                           doc="linear MPC: sparse QP by OSQP or condensed QP by DAQP"),
        "estimator": Field(str, default="auto", check=_estimator, doc="Kalman filter use"),
        "rate_noise": Field(float, default=1e-4, positive=True, doc="KF gyro noise, rad/s"),
        "process_noise": Field(float, default=1e-5, positive=True,
                                doc="KF process noise per state per sample"),
        "solver": Field(str, default="ipopt", choices=("ipopt", "sqpmethod", "rti"),
                        doc="NMPC solver: CasADi's ipopt or sqpmethod on the NLP, or 'rti' "
                            "(RealTimeIterationMPC: Gauss-Newton real-time iteration, each "
                            "step a condensed QP for DAQP)"),
        "shooting": Field(str, default="multiple", choices=("multiple", "single"),
                          doc="NMPC solver = 'rti': multiple shooting (the stages from the "
                              "plan's states) or single (from the roll-out of the torques)"),
        "sensitivities": Field(str, default="midpoint", choices=("midpoint", "exact"),
                               doc="NMPC solver = 'rti': the model's Jacobian at each stage's "
                                   "midpoint (one per stage) or AD through the RK4 substeps"),
        "initial_iterations": Field(int, default=5, minimum=1,
                                    doc="NMPC solver = 'rti': SQP steps at the first sample"),
        "qpsol": Field(str, default="qrqp", choices=("qrqp", "osqp"), doc="QP solver of sqpmethod"),
        "compiled": Field(bool, default=False,
                          doc="NMPC: generate the NLP functions (constraints, Jacobian, "
                              "Hessian) as C and compile them (gcc, cached)"),
        "hessian": Field(str, default="auto",
                         choices=("auto", "exact", "gauss-newton", "limited-memory"),
                         doc="NMPC Hessian (auto: exact unless compiled and > 10 states; "
                             "gauss-newton: sqpmethod only)"),
        "sqp_iterations": Field(int, default=0, minimum=0,
                                doc="NMPC, sqpmethod: 0 iterates to convergence; k >= 1 is "
                                    "the real-time iteration (k full SQP steps per sample); "
                                    "rti: SQP steps per sample (0 means 1)"),
        "substeps": Field(int, default=1, minimum=1, doc="NMPC: integrator steps per sample"),
        "integrator": Field(str, default="rk4", choices=("rk4", "ros2"),
                            doc="NMPC solver = 'rti': stage integrator, RK4 or the L-stable "
                                "Rosenbrock ROS2 (W from the model's Jacobian)"),
        "max_iter": Field(int, default=100, minimum=1, doc="NMPC: iteration limit per solve"),
    },
    "metrics": {
        "nutation_tol_deg": Field(float, default=0.1, positive=True, doc="nutation tolerance"),
        "pointing_tol_deg": Field(float, default=0.5, positive=True, doc="pointing tolerance"),
    },
}


BOUND_KEYS = tuple(CONTROLLER_SCHEMA["bounds"])
_TABLES = ("bounds",) + tuple(k for k, spec in CONTROLLER_SCHEMA.items()
                              if isinstance(spec, dict) and k != "bounds")


def _checked_bound(value, where, source):
    """A bound's value validated where it was found (the ``[bounds]`` field's checks).

    Parameters
    ----------
    value : object
        The value as given.
    where : str
        Its dotted place: ``"torque_max"`` (top level) or ``"<table>.torque_max"``.
    source : str
        The file, for messages.

    Returns
    -------
    object
        The value after the field's type conversion (``float`` for an int).

    Raises
    ------
    ModelFileError
        Naming ``where``, as :func:`~sailctrl.modelfile.validate` does.
    """
    key = where.rsplit(".", 1)[-1]
    prefix = where[:-len(key)]
    return validate({key: value}, {key: CONTROLLER_SCHEMA["bounds"][key]}, source, prefix)[key]


def _one_value(key, seen, source, what):
    """The single value of bound ``key`` given at the places ``seen`` (``[(where, value)]``).

    Raises
    ------
    ModelFileError
        When two places give different values; the message names the key, each place
        (``what`` after it: ``""`` or ``" (override)"``) and its value.
    """
    if any(value != seen[0][1] for _, value in seen[1:]):
        places = ", ".join(f"{where}{what} = {value!r}" for where, value in seen)
        raise ModelFileError(f"{source}: {key}: given in more than one place with different "
                             f"values: {places}")
    return seen[0][1]


def _merged_bounds(found, source, what=""):
    """One value per bound key from ``found`` (``[(where, key, value)]``, first kept)."""
    seen = {}
    for where, key, value in found:
        seen.setdefault(key, []).append((where, _checked_bound(value, where, source)))
    return {key: _one_value(key, places, source, what) for key, places in seen.items()}


def _gather_bounds(data, source):
    """The parsed controller file with its bound keys collected into ``[bounds]``.

    ``torque_max``, ``target_axis`` and ``tip_deflection_max`` may stand at the top level or
    in any table of :data:`CONTROLLER_SCHEMA` (``[bounds]`` is their documented home); the
    free-form values (``plant.overrides``, ``mpc.output_max``, ...) are not searched.

    Parameters
    ----------
    data : dict
        The parsed file (not modified).
    source : str
        The file, for messages.

    Returns
    -------
    dict
        A new dict: ``data`` with each bound key once, in ``bounds``.  A file whose
        ``bounds`` is not a table is returned as it is (:func:`validate` reports it).

    Raises
    ------
    ModelFileError
        A bound given in two places with different values, or a bad bound value (named
        where it was found).
    """
    if not isinstance(data.get("bounds", {}), dict):
        return data
    places = [(f"{table}.", data.get(table)) for table in _TABLES]
    places.insert(1, ("", data))                    # [bounds] first, then the top level
    found = [(prefix + key, key, node[key]) for prefix, node in places
             if isinstance(node, dict) for key in BOUND_KEYS if key in node]
    if not found:
        return data
    merged = _merged_bounds(found, source)
    out = {k: v for k, v in data.items() if k not in BOUND_KEYS}
    for table in _TABLES:
        if isinstance(out.get(table), dict):
            out[table] = {k: v for k, v in out[table].items() if k not in BOUND_KEYS}
    out["bounds"] = {**out.get("bounds", {}), **merged}
    return out


def _bound_overrides(overrides, source):
    """Dotted overrides with each bound key (``torque_max``, ``rate.torque_max``, ...)
    renamed ``bounds.<key>``, so that it replaces the bound wherever the file gives it.

    Raises
    ------
    ModelFileError
        Two overrides of the same bound with different values.
    """
    out, found = {}, []
    for dotted, value in (overrides or {}).items():
        parts = dotted.split(".")
        if parts[-1] in BOUND_KEYS and (len(parts) == 1 or (len(parts) == 2
                                                            and parts[0] in _TABLES)):
            found.append((dotted, parts[-1], value))
        else:
            out[dotted] = value
    merged = _merged_bounds(found, source, " (override)")
    out.update({f"bounds.{key}": value for key, value in merged.items()})
    return out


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


def load_controller(path, **overrides):
    """Read, override (dotted keys) and validate a controller file; return the config dict.

    The bound keys (:data:`BOUND_KEYS`) are collected into ``cfg["bounds"]`` from wherever
    the file gives them (:func:`_gather_bounds`); an override of one (``torque_max``,
    ``bounds.torque_max``, ...) replaces it wherever it stands.
    """
    path = Path(path)
    if not path.exists() and not path.suffix:
        from ..models import _data_dir
        cand = _data_dir("controllers") / f"{path}.toml"
        path = cand if cand.is_file() else path
    data = _gather_bounds(read_toml(path, what="controller file"), str(path))
    data = apply_overrides(data, _bound_overrides(overrides, str(path)), source=str(path))
    cfg = validate(data, CONTROLLER_SCHEMA, source=str(path))
    if cfg["kind"] in ("attitude_mpc", "attitude_nmpc") and cfg["bounds"]["target_axis"] is None:
        raise ModelFileError(f"{path}: bounds.target_axis: missing required key for kind "
                             f"{cfg['kind']!r}")
    dt, tf = cfg["run"]["dt"], cfg["run"]["t_final"]
    if dt > tf:
        raise ModelFileError(f"{path}: run.dt: the controller sample time {dt!r} s "
                             f"is longer than the run (run.t_final = {tf!r} s)")
    if abs(round(tf / dt) * dt - tf) > 1e-9 * tf:
        raise ModelFileError(f"{path}: run.t_final: {tf!r} s must be a whole number of "
                             f"controller samples (run.dt = {dt!r} s)")
    for lab, v in cfg["mpc"]["output_max"].items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
            raise ModelFileError(f"{path}: mpc.output_max.{lab}: must be a number > 0, got {v!r}")
    if cfg["kind"] == "attitude_nmpc" and cfg["mpc"]["solver"] == "ipopt":
        for key, bad in (("sqp_iterations", cfg["mpc"]["sqp_iterations"] > 0),
                         ("hessian", cfg["mpc"]["hessian"] == "gauss-newton")):
            if bad:
                raise ModelFileError(f"{path}: mpc.{key}: {cfg['mpc'][key]!r} needs "
                                     f"mpc.solver = 'sqpmethod' or 'rti' (got "
                                     f"{cfg['mpc']['solver']!r})")
    if cfg["kind"] == "attitude_nmpc":
        m = cfg["mpc"]
        if m["solver"] == "rti":       # keys of CasADi's NLP solvers that rti would ignore
            bad = (("hessian", m["hessian"] not in ("auto", "gauss-newton")),
                   ("qpsol", m["qpsol"] != "qrqp"), ("soft", not m["soft"]))
            need = "another mpc.solver ('rti' is Gauss-Newton, DAQP, soft output bounds)"
        else:                          # keys of the real-time iteration only
            bad = (("shooting", m["shooting"] != "multiple"),
                   ("sensitivities", m["sensitivities"] != "midpoint"),
                   ("initial_iterations", m["initial_iterations"] != 5),
                   ("integrator", m["integrator"] != "rk4"))
            need = "mpc.solver = 'rti'"
        for key, is_bad in bad:
            if is_bad:
                raise ModelFileError(f"{path}: mpc.{key}: {m[key]!r} needs {need} (got "
                                     f"mpc.solver = {m['solver']!r})")
    cfg["_source"] = str(path)
    return cfg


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
    from ..models import load_model
    cfg = load_controller(controller_file, **(overrides or {}))
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"out: {str(out)!r} exists and is not a directory")
    with _naming(cfg, "plant.model", cfg["plant"]["model"]):
        plant = load_model(cfg["plant"]["model"], **cfg["plant"]["overrides"])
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
