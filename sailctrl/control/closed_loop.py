"""The closed loop: any controller against any plant, through sensors and actuators.

``run_closed_loop`` calls :func:`sailctrl.simulate` with the feedback form
``u(t, y)``: at every controller sample the plant's outputs pass through the
sensors (hub gyro rates and attitude, optional noise with a seed, a delay in
samples), the controller computes its command, and the actuators saturate it
(hub torque per axis; reflectivity inputs to [0, 1]) before it is held on
the plant until the next sample.  Metrics (nutation decay, pointing error,
torque used) are computed from the plant's true outputs.
"""

from __future__ import annotations

import warnings
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..errors import (ControlWarning, ParameterError, direction, finite_number,
                      positive_per_axis)
from ..simulation import simulate
from ..systems import operating_point

__all__ = ["Sensors", "Actuators", "ClosedLoopResult", "run_closed_loop", "spin_axis_of",
           "settling_time", "quat_rotate", "quat_rotate_inverse", "nutation_deviation_deg",
           "momentum_pointing_error_deg", "hub_pointing_error_deg"]

_Q = ("q0", "q1", "q2", "q3")
_W = ("wx", "wy", "wz")
_T = ("tx", "ty", "tz")


def quat_rotate(q, v):
    """``R(q) v`` for rows of quaternions ``q`` (scalar first, body -> inertial)."""
    q = np.atleast_2d(q)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    q0, qv = q[:, :1], q[:, 1:]
    t = 2.0 * np.cross(qv, v)
    return v + q0 * t + np.cross(qv, t)


def spin_axis_of(plant):
    """Body-frame spin axis of a plant.

    Its ``spin_axis`` attribute if it has one; else the direction of the hub
    rates ``wx, wy, wz`` at its operating point (the spinning relative
    equilibrium: with products of inertia slightly tilted from body z); else body z.
    """
    s = getattr(plant, "spin_axis", None)
    if s is None and all(w in plant.output_labels for w in _W):
        try:
            x, u = operating_point(plant)
            y = np.asarray(plant.output(0.0, x, u), float).reshape(-1)
            w = y[[list(plant.output_labels).index(lab) for lab in _W]]
            s = w if np.all(np.isfinite(w)) and np.linalg.norm(w) > 0 else None
        except Exception:  # noqa: BLE001 - a plant that cannot evaluate its output here
            s = None
    return np.array([0.0, 0.0, 1.0]) if s is None else np.asarray(s, float) / np.linalg.norm(s)


def settling_time(t, err, tol, min_hold=0.0):
    """First time after which ``err`` stays within ``tol`` (None if it ends outside).

    ``min_hold`` (s): the stay inside must last at least that long before the run ends
    (None otherwise): an oscillation passing through the band in the last samples has not
    settled.
    """
    err = np.asarray(err)
    outside = np.nonzero(~(err <= tol))[0]          # NaN (a failed run's rows) counts outside
    if len(outside) == 0:
        return float(t[0])
    if outside[-1] == len(err) - 1:
        return None
    ts = float(t[outside[-1] + 1])
    return ts if float(t[-1]) - ts >= min_hold else None


def quat_rotate_inverse(q, v):
    """``R(q)^T v`` for rows of quaternions ``q`` and rows (or one) of vectors ``v``."""
    q = np.atleast_2d(np.asarray(q, dtype=float)).copy()
    q[:, 1:] *= -1.0
    return quat_rotate(q, v)


def hub_pointing_error_deg(y, output_labels, spin_axis, target_axis):
    """Angle between the hub's spin axis ``R(q) s`` and ``target_axis``, deg, per sample (None
    without a target or quaternion outputs)."""
    if target_axis is None or not all(q in output_labels for q in _Q):
        return None
    a_star = np.asarray(target_axis, float) / np.linalg.norm(target_axis)
    Q = np.asarray(y)[:, [list(output_labels).index(q) for q in _Q]]
    a = quat_rotate(Q, np.asarray(spin_axis, float))
    return np.degrees(np.arccos(np.clip(a @ a_star, -1.0, 1.0)))


def momentum_pointing_error_deg(plant, x, target_axis):
    """Angle between the craft's inertial angular momentum and ``target_axis``, deg, per
    sample (None when the plant has no ``angular_momentum(x)``).  A flexible sail's spin axis
    is where its angular momentum points once the nutation is gone, whatever the hub does."""
    fun = getattr(plant, "angular_momentum", None)
    if fun is None or x is None or target_axis is None:
        return None
    X = np.asarray(x, dtype=float)
    a = np.asarray(target_axis, dtype=float) / np.linalg.norm(target_axis)
    out = np.full(len(X), np.nan)
    for i, r in enumerate(X):
        if np.all(np.isfinite(r)):
            h = np.asarray(fun(r), dtype=float).reshape(3)
            out[i] = np.degrees(np.arctan2(np.linalg.norm(np.cross(h, a)), h @ a))
    return out


def nutation_deviation_deg(plant, x, y, output_labels, spin_axis):
    """Angle between the angular momentum in hub axes and the hub's spin axis, deg, per sample.

    The nutation measured as a vector: at the spinning relative equilibrium H lies along the
    spin axis ``s`` (the direction of the equilibrium's hub rates), so this angle is zero
    there and grows with any nutation, whichever way the hub's body z axis is tilted.  (The
    difference of the ``nutation`` output and its equilibrium value is a difference of cone
    angles: it passes through zero every cycle when the nutation is smaller than the tilt.)
    None when the plant has no ``angular_momentum(x)`` or no quaternion outputs.
    """
    fun = getattr(plant, "angular_momentum", None)
    if fun is None or x is None or not all(q in output_labels for q in _Q):
        return None
    X = np.asarray(x, dtype=float)
    ok = np.all(np.isfinite(X), axis=1)
    H = np.full((len(X), 3), np.nan)
    # one state at a time: every plant's angular_momentum takes one (a reduced model's only one)
    H[ok] = [np.asarray(fun(r), dtype=float).reshape(3) for r in X[ok]]
    Q = np.asarray(y, dtype=float)[:, [list(output_labels).index(q) for q in _Q]]
    out = np.full(len(X), np.nan)
    hb = quat_rotate_inverse(Q[ok], H[ok])
    hb /= np.linalg.norm(hb, axis=1, keepdims=True)
    s = np.asarray(spin_axis, dtype=float) / np.linalg.norm(spin_axis)
    out[ok] = np.degrees(np.arctan2(np.linalg.norm(np.cross(hb, s), axis=1), hb @ s))
    return out


@dataclass
class Sensors:
    """Hub sensors: the plant outputs a controller reads, with noise and delay.

    Parameters
    ----------
    rate_noise : float
        Gyro white-noise standard deviation per axis, rad/s.
    attitude_noise : float
        Star-tracker noise, rad per axis (a small random rotation of the true attitude).
    other_noise : dict
        ``label -> standard deviation`` for any other output a controller reads.
    delay : int
        Measurement delay in controller samples.
    seed : int or None
        Seed of the noise generator (reproducible runs).
    """

    rate_noise: float = 0.0
    attitude_noise: float = 0.0
    other_noise: dict = field(default_factory=dict)
    delay: int = 0
    seed: int | None = 0

    def __post_init__(self):
        self.rate_noise = finite_number("rate_noise", self.rate_noise, minimum=0)
        self.attitude_noise = finite_number("attitude_noise", self.attitude_noise, minimum=0)
        for lab, v in dict(self.other_noise).items():
            finite_number(f"other_noise[{lab!r}]", v, minimum=0)
        try:
            ok = (not isinstance(self.delay, (bool, str)) and self.delay >= 0
                  and int(self.delay) == self.delay)
        except (TypeError, ValueError, OverflowError):      # NaN, inf, a list
            ok = False
        if not ok:
            raise ParameterError(f"delay must be a whole number of samples >= 0, got "
                                 f"{self.delay!r}")
        self.delay = int(self.delay)

    def reader(self, plant_labels, labels):
        """A function ``y_plant -> reading`` (in ``labels`` order), with its own noise and delay."""
        missing = [lab for lab in labels if lab not in plant_labels]
        if missing:
            raise ParameterError(f"the controller reads {missing}, which the plant does not output "
                                 f"(outputs: {list(plant_labels)})")
        idx = [list(plant_labels).index(lab) for lab in labels]
        labels = list(labels)
        qi = [labels.index(q) for q in _Q] if all(q in labels for q in _Q) else None
        std = np.array([self.rate_noise if lab in _W else float(self.other_noise.get(lab, 0.0))
                        for lab in labels])
        rng = np.random.default_rng(self.seed)
        buf = deque(maxlen=self.delay + 1)

        def read(y):
            r = np.asarray(y, float)[idx].copy()
            r += std * rng.standard_normal(len(r))
            if qi is not None:
                q = r[qi]
                if self.attitude_noise > 0:
                    dth = self.attitude_noise * rng.standard_normal(3)
                    ang = np.linalg.norm(dth)
                    dq = np.concatenate([[np.cos(ang / 2)], np.sinc(ang / (2 * np.pi)) * dth / 2])
                    q = np.concatenate([[q[0] * dq[0] - q[1:] @ dq[1:]],
                                        q[0] * dq[1:] + dq[0] * q[1:] + np.cross(q[1:], dq[1:])])
                r[qi] = q / np.linalg.norm(q)
            buf.append(r)
            return buf[0].copy()
        return read


@dataclass
class Actuators:
    """Actuator limits applied to every command before it reaches the plant.

    Parameters
    ----------
    torque_max : float or sequence of 3, optional
        Hub torque saturation per body axis, N m (``None``: unbounded).
    bounds : dict
        ``input label -> (low, high)`` for any other input.  Inputs whose label
        contains ``"refl"`` (reflectivity control devices) default to ``(0, 1)``.
    """

    torque_max: float | list | None = None
    bounds: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.torque_max is not None:
            self.torque_max = positive_per_axis("torque_max", self.torque_max)
        if not isinstance(self.bounds, dict):
            raise ParameterError(f"bounds must be a dict of input label -> (low, high), got "
                                 f"{self.bounds!r}")
        for lab, b in self.bounds.items():
            try:
                lo, hi = (float(v) for v in b)
                ok = not any(isinstance(v, (bool, str)) for v in b) and lo <= hi
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ParameterError(f"bounds[{lab!r}] must be (low, high) numbers with "
                                     f"low <= high, got {b!r}")

    def limits(self, labels):
        """``(low, high)`` arrays for the inputs ``labels`` (ParameterError for a bound on a
        label that is not among them)."""
        unknown = [lab for lab in self.bounds if lab not in labels]
        if unknown:
            raise ParameterError(f"bounds name {unknown}, which are not plant inputs "
                                 f"(inputs: {list(labels)})")
        lo = np.full(len(labels), -np.inf)
        hi = np.full(len(labels), np.inf)
        tm = self.torque_max                  # None or (3,), from __post_init__
        for i, lab in enumerate(labels):
            if lab in _T and tm is not None:
                lo[i], hi[i] = -tm[_T.index(lab)], tm[_T.index(lab)]
            elif "refl" in lab:
                lo[i], hi[i] = 0.0, 1.0
            if lab in self.bounds:
                lo[i], hi[i] = self.bounds[lab]
        return lo, hi


@dataclass
class ClosedLoopResult:
    """Time series and metrics of a closed-loop run (rows are samples).

    Attributes
    ----------
    t, y, u : ndarray
        Time, plant outputs and plant inputs as applied (after saturation).
    output_labels, input_labels : list of str
    metrics : dict
        JSON-compatible: nutation (initial/final deg, decay time to the tolerance),
        pointing (final error, settling time) when a target axis is given, torque
        (max per axis, impulse), sample counts.
    controller_info : dict
        The controller's own report (solve times, solver statuses...).
    status : int
        The simulation's status (0 success).
    message : str
    x : ndarray or None
        The plant's states (None when the simulation does not return them).
    series : dict
        The metrics' error measures per sample, deg (those that apply to the run):
        ``pointing_error_deg`` (hub spin axis vs target), ``momentum_pointing_error_deg``
        (inertial angular momentum vs target), ``nutation_deviation_deg`` (H in hub axes vs
        the spin axis).
    """

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    output_labels: list
    input_labels: list
    metrics: dict
    controller_info: dict
    status: int = 0
    message: str = "ok"
    x: np.ndarray | None = None
    series: dict = field(default_factory=dict)

    def output(self, label):
        return self.y[:, self.output_labels.index(label)]


def run_closed_loop(plant, controller, t_final, *, x0=None, sensors=None, actuators=None,
                    target_axis=None, spin_axis=None, nutation_tol_deg=0.1,
                    pointing_tol_deg=0.5, progress=False):
    """Run ``controller`` against ``plant`` for ``t_final`` seconds.

    Parameters
    ----------
    plant : control.NonlinearIOSystem
        Any plant whose outputs include the controller's ``output_labels`` and
        whose inputs include its ``input_labels`` (other inputs stay at ``u_eq``).
    controller : Controller
    t_final : float
        Duration, s (a multiple of ``controller.dt``).
    x0 : array_like, optional
        Initial plant state (default: ``plant.initial_state()`` if present).
    sensors : Sensors, optional
        Default: noise-free, no delay.
    actuators : Actuators, optional
        Default: no saturation (reflectivity inputs still in [0, 1]).
    target_axis : array_like (3,), optional
        Desired inertial spin-axis direction, for the pointing metrics.
    spin_axis : array_like (3,), optional
        Body-frame spin axis for the pointing metrics (default :func:`spin_axis_of`).
    nutation_tol_deg, pointing_tol_deg : float
        Tolerances of the decay and settling times.

    Returns
    -------
    ClosedLoopResult

    Examples
    --------
    >>> import sailctrl
    >>> from sailctrl.control import RateFeedback, run_closed_loop, Actuators
    >>> plant = sailctrl.load_model("rigid_sail")
    >>> res = run_closed_loop(plant, RateFeedback(dt=1.0, gain=20.0), 200.0,
    ...                       x0=plant.initial_state(nutation_deg=5.0),
    ...                       actuators=Actuators(torque_max=0.5))
    >>> res.metrics["nutation_final_deg"] < 0.1
    True
    """
    sensors = sensors or Sensors()
    actuators = actuators or Actuators()
    if target_axis is not None:
        target_axis = direction("target_axis", target_axis)
    if spin_axis is not None:
        spin_axis = direction("spin_axis", spin_axis)
    nutation_tol_deg = finite_number("nutation_tol_deg", nutation_tol_deg, minimum=0,
                                     strict=True)
    pointing_tol_deg = finite_number("pointing_tol_deg", pointing_tol_deg, minimum=0,
                                     strict=True)
    out_labels = list(plant.output_labels)
    in_labels = list(plant.input_labels)
    missing = [lab for lab in controller.input_labels if lab not in in_labels]
    if missing:
        raise ParameterError(f"the controller drives {missing}, which are not plant inputs "
                             f"(inputs: {in_labels})")
    read = sensors.reader(out_labels, controller.output_labels)
    cidx = [in_labels.index(lab) for lab in controller.input_labels]
    _, u_eq = operating_point(plant)
    lo, hi = actuators.limits(in_labels)
    state = {"started": False, "nonfinite": 0}

    def feedback(t, y):
        r = read(y)
        if not state["started"]:
            controller.reset(t, r)
            state["started"] = True
        c = np.asarray(controller.step(t, r), float).reshape(-1)
        if c.shape != (len(cidx),):
            raise ParameterError(f"{type(controller).__name__}.step returned shape {c.shape}, "
                                 f"expected ({len(cidx)},)")
        u = u_eq.copy()
        bad = ~np.isfinite(c)
        if bad.any():
            # a failed solve: hold zero command on those inputs, counted and warned once
            if not state["nonfinite"]:
                warnings.warn(f"{type(controller).__name__}.step returned a non-finite command "
                              f"at t = {t:g} s ({c!r}); applied as 0 there (the run's metrics "
                              f"count such samples: nonfinite_commands)", ControlWarning,
                              stacklevel=3)
            state["nonfinite"] += 1
        u[cidx] = np.where(bad, 0.0, c)
        return np.clip(u, lo, hi)

    res = simulate(plant, t_final, dt=controller.dt, x0=x0, u=feedback, progress=progress)
    s_axis = spin_axis_of(plant)
    x_run = getattr(res, "x", None)
    nd = nutation_deviation_deg(plant, x_run, res.y, out_labels, s_axis)
    metrics = closed_loop_metrics(res.t, res.y, res.u, out_labels, in_labels,
                                  target_axis=target_axis,
                                  spin_axis=s_axis if spin_axis is None else spin_axis,
                                  nutation_tol_deg=nutation_tol_deg,
                                  pointing_tol_deg=pointing_tol_deg,
                                  nutation_offset_deg=_equilibrium_nutation_deg(plant),
                                  nutation_deviation=nd)
    hp = momentum_pointing_error_deg(plant, x_run, target_axis)
    series = {"pointing_error_deg": hub_pointing_error_deg(
                  res.y, out_labels, s_axis if spin_axis is None else spin_axis, target_axis),
              "momentum_pointing_error_deg": hp, "nutation_deviation_deg": nd}
    series = {k: np.asarray(v, float) for k, v in series.items() if v is not None}
    if hp is not None and "pointing_initial_deg" in metrics:
        hold = max(5.0 * controller.dt, 0.1 * (float(res.t[-1]) - float(res.t[0])))
        metrics["pointing_momentum_initial_deg"] = float(hp[0])
        metrics["pointing_momentum_final_error_deg"] = float(hp[-1])
        metrics["pointing_momentum_settling_time_s"] = settling_time(
            res.t, hp, pointing_tol_deg, hold)
    metrics["status"] = int(res.status)
    metrics["nonfinite_commands"] = int(state["nonfinite"])
    if res.status != 0:
        # a run cut short has not settled, however its last samples look
        for key in ("nutation_decay_time_s", "pointing_settling_time_s",
                    "pointing_momentum_settling_time_s"):
            if key in metrics:
                metrics[key] = None
    return ClosedLoopResult(res.t, res.y, res.u, out_labels, in_labels, metrics,
                            controller.info(), res.status, res.message, x_run, series)


def _equilibrium_nutation_deg(plant):
    """The ``nutation`` output at the plant's spinning equilibrium, deg (0 if none).

    Zero for plants that measure the nutation about their spin axis (the shipped rigid, FE
    and reduced sail models); a plant measuring it about a body axis that is tilted from the
    spin axis reads that tilt at rest, and the fallback measure subtracts it.
    """
    labels = list(getattr(plant, "output_labels", []))
    if "nutation" not in labels or getattr(plant, "x_eq", None) is None:
        return 0.0
    try:
        y = np.asarray(plant.output(0.0, *operating_point(plant))).reshape(-1)
    except Exception:  # noqa: BLE001 - a plant without a usable output at x_eq
        return 0.0
    return float(np.degrees(y[labels.index("nutation")]))


def closed_loop_metrics(t, y, u, output_labels, input_labels, *, target_axis=None,
                        spin_axis=(0.0, 0.0, 1.0), nutation_tol_deg=0.1, pointing_tol_deg=0.5,
                        nutation_offset_deg=0.0, nutation_deviation=None):
    """The metrics of :class:`ClosedLoopResult` from time series (JSON-compatible).

    The nutation metrics measure ``nutation_deviation`` (deg per sample, the vector measure
    of :func:`nutation_deviation_deg`) when given, else ``|nutation - nutation_offset_deg|``:
    the nutation output's deviation from its value at the spinning equilibrium (see
    ``_equilibrium_nutation_deg``); ``nutation_measure`` says which.  Decay and settling
    times need the stay in the band to last ``max(5 dt, t_final / 10)``.
    """
    m = {"t_final": float(t[-1]), "samples": int(len(t))}
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    ti = [input_labels.index(lab) for lab in _T if lab in input_labels]
    if ti:
        U = u[:-1, ti] if len(u) > 1 else u[:, ti]
        m["torque_max_used"] = [float(v) for v in np.abs(U).max(axis=0)]
        m["torque_impulse_Nms"] = float(np.abs(U).sum() * dt)
        m["torque_rms"] = float(np.sqrt(np.mean(np.sum(U**2, axis=1))))
    hold = max(5.0 * dt, 0.1 * (float(t[-1]) - float(t[0]))) if len(t) > 1 else 0.0
    if "nutation" in output_labels:
        nut = np.abs(np.degrees(y[:, output_labels.index("nutation")]) - nutation_offset_deg)
        m["nutation_measure"] = "|nutation - nutation_offset_deg|"
        if nutation_deviation is not None:
            nut = np.asarray(nutation_deviation, dtype=float)
            m["nutation_measure"] = "angle(H in hub axes, spin axis)"
        m["nutation_offset_deg"] = float(nutation_offset_deg)
        m["nutation_initial_deg"] = float(nut[0])
        m["nutation_final_deg"] = float(nut[-1])
        # the last sample alone can be small in passing through an oscillation: the second
        # half's RMS and largest deviation say whether the nutation is gone
        tail = nut[len(nut) // 2:]
        m["nutation_tail_rms_deg"] = float(np.sqrt(np.mean(tail ** 2)))
        m["nutation_tail_max_deg"] = float(np.max(tail))
        m["nutation_decay_time_s"] = settling_time(t, nut, nutation_tol_deg, hold)
        m["nutation_tol_deg"] = float(nutation_tol_deg)
    tips = [i for i, lab in enumerate(output_labels) if lab.startswith("tip") and lab.endswith("_w")]
    if tips:
        # the largest out-of-plane tip deflection of the run (hub frame), against MPC bounds
        m["tip_deflection_peak_m"] = float(np.nanmax(np.abs(y[:, tips])))
    err = hub_pointing_error_deg(y, output_labels, spin_axis, target_axis)
    if err is not None:
        m["pointing_initial_deg"] = float(err[0])
        m["pointing_final_error_deg"] = float(err[-1])
        m["pointing_settling_time_s"] = settling_time(t, err, pointing_tol_deg, hold)
        m["pointing_tol_deg"] = float(pointing_tol_deg)
    return m
