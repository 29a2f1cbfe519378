"""Controller files: their schema and ``load_controller`` (read, override, validate); the
design job that runs them is :mod:`sailctrl.control.design`.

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

"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ModelFileError
from ..modelfile import Field, apply_overrides, read_toml, validate

__all__ = ["BOUND_KEYS", "CONTROLLER_SCHEMA", "KINDS", "load_controller"]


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
