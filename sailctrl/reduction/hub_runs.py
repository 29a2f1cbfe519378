"""Full-order runs of a spinning plant for the hub-frame reduction and its held-out checks.

A run is one :func:`full_run` of the energy-momentum plant from a scenario's initial state
(:func:`scenario_initial_state`: a torque impulse, a torque pulse, a nutation or a displaced
shape), keyed for the run cache by :func:`plant_digest` and the scenario (:func:`_task`).
:func:`body_frame_displacements` and :func:`film_frame_displacements` take its samples to the
hub frame and to the film's frame.  (Split out of :mod:`sailctrl.reduction.hub_pipeline`,
which re-exports these names.)
"""

from __future__ import annotations

import hashlib
import json
import time

import numpy as np

from ..errors import ParameterError
from ..runcache import array_digest
from .floating import hub_frame

__all__ = ["COMPARED", "LATER_KEYS", "plant_digest", "full_run", "body_frame_displacements",
           "film_frame_displacements", "scenario_initial_state"]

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
