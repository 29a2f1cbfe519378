"""The jobs behind the command line, as functions returning report dictionaries.

``reduce_job``: model file -> empirical gramians -> balanced truncation ->
saved reduced model, Hankel-value plot, full-vs-reduced impulse-response
plot and a JSON summary.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .errors import OrderError, ParameterError, ShapeError, finite_number
from .gramians import empirical_gramians, impulse_state
from .simulation import simulate
from .systems import operating_point

__all__ = ["nrmse", "nrmse_horizon", "running_nrmse", "oscillation_mismatch", "impulse_comparison", "reduce_job"]


def nrmse(y, y_ref):
    """Normalized RMS error: ``rms(y - y_ref) / (max(y_ref) - min(y_ref))`` per column."""
    y, y_ref = np.atleast_1d(np.asarray(y, float)), np.atleast_1d(np.asarray(y_ref, float))
    if y.shape != y_ref.shape:
        raise ParameterError(f"y and y_ref must have the same shape, got {y.shape} and {y_ref.shape}")
    span = np.ptp(y_ref, axis=0)
    rms = np.sqrt(np.mean((y - y_ref) ** 2, axis=0))
    return rms / np.where(span > 0, span, 1.0)


def running_nrmse(y, y_ref):
    """NRMSE over the samples so far, ``(n, m)``: row ``k`` is :func:`nrmse` of rows
    ``0..k`` with each column normalized by its reference's range so far (``inf`` where
    that range is still zero and the error is not; 0 where both are)."""
    y = np.asarray(y, dtype=float)
    y_ref = np.asarray(y_ref, dtype=float)
    ms = np.cumsum((y - y_ref) ** 2, axis=0) / np.arange(1, len(y) + 1)[:, None]
    span = np.maximum.accumulate(y_ref, axis=0) - np.minimum.accumulate(y_ref, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(span > 0, np.sqrt(ms) / np.where(span > 0, span, 1.0),
                        np.where(ms > 0, np.inf, 0.0))


def nrmse_horizon(t, y, y_ref, *, tol=0.02, t_min=0.0):
    """How long a model stays within ``tol``: the first time ``t_k`` at which the NRMSE over
    ``[t_0, t_k]`` (:func:`nrmse` of the samples so far, per column, each normalized by its
    reference's range so far) exceeds ``tol`` in any column; ``inf`` when it never does.

    The NRMSE over a whole run of a lightly damped oscillation is mostly its phase drift
    piling up; this says over which horizon the model is as good as the target (what a
    controller that predicts a few hundred seconds needs).  Samples before ``t_min`` are
    not judged (a run's first samples have no range to normalize by).  A non-finite output
    counts as out of tolerance.

    Raises
    ------
    ShapeError
        ``t`` not 1-D and increasing, or ``y`` and ``y_ref`` not of one shape with ``len(t)``
        rows.
    ParameterError
        ``tol`` not a positive number.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    y_ref = np.asarray(y_ref, dtype=float)
    if y.ndim == 1:
        y, y_ref = y[:, None], (y_ref[:, None] if y_ref.ndim == 1 else y_ref)
    if t.ndim != 1 or y.shape != y_ref.shape or y.ndim != 2 or len(y) != len(t):
        raise ShapeError(f"t must be 1-D and y, y_ref of one shape with len(t) rows, got "
                         f"shapes {t.shape}, {y.shape} and {y_ref.shape}")
    if np.any(np.diff(t) <= 0):
        raise ShapeError("t must be increasing")
    tol = finite_number("tol", tol, minimum=0, strict=True)
    t_min = finite_number("t_min", t_min)
    if not len(t):
        return float("inf")
    e = running_nrmse(y, y_ref)
    # a non-finite error (the model's output went NaN) is out of tolerance
    bad = np.nonzero(~np.all(e <= tol, axis=1) & (t >= t_min))[0]
    return float(t[bad[0]]) if bad.size else float("inf")


def oscillation_mismatch(t, y, y_ref, *, window, t_start=0.0):
    """Where an oscillating output and its reference part: amplitude and phase over time.

    An NRMSE over a long run mixes two errors of a lightly damped oscillation (a
    nutation): its amplitude (an envelope that decays or beats differently) and its
    phase (a frequency a fraction of a per cent off, piling up).  This separates them.

    Parameters
    ----------
    t : (N,) array
        Sample times, increasing.
    y, y_ref : (N,) arrays
        The output and its reference at ``t``.
    window : float
        Length of the windows the envelopes are taken over (> 0; a few periods).
    t_start : float
        Crossings before this time are ignored (e.g. during an input pulse).

    Returns
    -------
    dict
        ``window_start`` (s), ``ptp`` and ``ptp_ref`` (peak-to-peak of each in each
        window; NaN for a window that holds no sample), ``crossing_t`` (the reference's upward mean crossings, s) and
        ``lag`` (how much later ``y`` crosses upward than ``y_ref`` at the same
        crossing, s; positive: ``y`` is slow), paired in order over the crossings
        both have; ``period_ref`` (s) and ``frequency_error`` (``y``'s mean frequency over
        the reference's, minus one; each mean frequency is its crossings' count less one over
        the time from its first to its last, so it needs no pairing), NaN with fewer than
        three crossings in either.  Over ``N`` periods a ``frequency_error`` ``e`` alone drifts
        the phase by ``phi = 2 pi N e`` and gives an NRMSE of ``phi / (2 sqrt 6)`` (the
        error's RMS ``A phi / sqrt 6`` over the range ``2 A``): 2 % over 2000 s of a 47 s
        nutation is ``e = 3.7e-4``, so a hub-rate target over a long run is a frequency
        target.

    Raises
    ------
    ShapeError
        ``t``, ``y``, ``y_ref`` not 1-D of one length, or ``t`` not increasing.
    ParameterError
        ``window`` not a positive number, or ``t_start`` after the last sample but one.
    """
    t, y, y_ref = (np.asarray(a, dtype=float) for a in (t, y, y_ref))
    if t.ndim != 1 or y.shape != t.shape or y_ref.shape != t.shape:
        raise ShapeError(f"t, y and y_ref must be 1-D of one length, got shapes {t.shape}, "
                         f"{y.shape} and {y_ref.shape}")
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise ShapeError("t must hold at least two increasing sample times")
    try:
        ok = not isinstance(window, str) and bool(np.isfinite(float(window))
                                                  and float(window) > 0)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ParameterError(f"window must be a positive number of seconds, got {window!r}")
    window = float(window)
    if np.count_nonzero(t >= t_start) < 2:
        raise ParameterError(f"t_start = {t_start!r} leaves fewer than two samples (t ends at "
                             f"{t[-1]:g})")
    starts = np.arange(t[0], t[-1], window)
    ptp, ptp_ref = [], []
    for a in starts:
        m = (t >= a) & (t < a + window)          # a window between two samples: NaN
        ptp.append(float(np.ptp(y[m])) if m.any() else np.nan)
        ptp_ref.append(float(np.ptp(y_ref[m])) if m.any() else np.nan)

    def crossings(v):
        late = t >= t_start
        d = v - np.mean(v[late])
        i = np.where((d[:-1] < 0) & (d[1:] >= 0) & late[:-1])[0]
        return t[i] - d[i] * (t[i + 1] - t[i]) / (d[i + 1] - d[i])
    c, c_ref = crossings(y), crossings(y_ref)
    n = min(len(c), len(c_ref))

    def mean_period(v):
        return (v[-1] - v[0]) / (len(v) - 1) if len(v) >= 3 else np.nan
    p, p_ref = mean_period(c), mean_period(c_ref)
    return {"window_start": starts, "ptp": np.array(ptp), "ptp_ref": np.array(ptp_ref),
            "crossing_t": c_ref[:n], "lag": c[:n] - c_ref[:n], "period_ref": float(p_ref),
            "frequency_error": float(p_ref / p - 1.0)}


def impulse_comparison(full, roms, *, magnitude, t_impulse, t_start, t_end, dt, input_index=0):
    """Impulse at ``t_impulse`` on one input; outputs of ``full`` and each ROM on [t_start, t_end].

    Returns ``(t, y_full, {label: y_rom})``; outputs are zero before the impulse
    (every system starts at rest at its equilibrium).
    """
    du = np.zeros(full.ninputs)
    du[input_index] = magnitude
    horizon = t_end - t_impulse
    nb = int(round((t_impulse - t_start) / dt))
    t = t_start + dt * np.arange(nb + int(round(horizon / dt)) + 1)

    def run(sys):
        x0 = impulse_state(sys, du)
        res = simulate(sys, horizon, dt=dt, x0=x0)
        y_eq = np.asarray(sys.output(0.0, *operating_point(sys))).reshape(1, -1)
        y = np.vstack([np.repeat(y_eq, nb, axis=0), res.y])
        return y[: len(t)]

    y_full = run(full)
    return t, y_full, {label: run(rom) for label, rom in roms.items()}


def reduce_job(model, out, *, order=None, tol=None, overrides=None, progress=True,
               executor=None, magnitudes=None, t_final=None, dt=None):
    """Reduce a model file and write the products under ``out``.

    Returns the summary dictionary (also written as ``out/summary.json``).
    """
    from . import plots
    from .models import load_config, load_model
    from .reduction import balanced_truncation

    config, path = load_config(model, **(overrides or {}))
    plant = load_model(model, **(overrides or {}))
    red = config.get("reduction", {})
    # None means the model file's value; a given 0 is an error of the gramians' (not the default)
    opts = dict(t_final=red.get("t_final", 400.0) if t_final is None else t_final,
                dt=red.get("dt", 0.05) if dt is None else dt,
                magnitudes=red.get("magnitudes", [0.4]) if magnitudes is None else magnitudes,
                rotations=red.get("rotations", "pm"))
    if order is None and tol is None:
        order = red.get("order", 2)
    if order is not None and not 1 <= order <= plant.nstates:
        raise OrderError(f"order must be between 1 and {plant.nstates} (the state count), got {order}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    g = empirical_gramians(plant, **opts, executor=executor, progress=progress)
    t_gram = time.perf_counter() - t0
    rom = balanced_truncation(plant, order=order, tol=tol, gramians=g)
    rom.save(out)
    hsv = np.asarray(rom.hsv)
    ref = config.get("reference", {})
    plots.hankel_values(hsv, out / "hankel_values.png", order=rom.nstates,
                        reference=ref.get("hankel") or None,
                        reference_label="published: " + (ref.get("source") or "reference").split(",")[0],
                        title=f"{config.get('name', Path(path).stem)}: empirical Hankel values "
                              f"(magnitudes {opts['magnitudes']})")
    compare = sorted(set([rom.nstates] + [k for k in red.get("compare_orders", []) if k <= plant.nstates]))
    roms = {f"{k} states": (rom if k == rom.nstates else balanced_truncation(plant, order=k, gramians=g))
            for k in compare}
    imp = config.get("impulse", {})
    t_imp = imp.get("time", 0.0)
    t, y_full, y_roms = impulse_comparison(
        plant, roms, magnitude=imp.get("magnitude", 1.0), t_impulse=t_imp,
        t_start=imp.get("t_start", 0.0), t_end=imp.get("t_end", t_imp + opts["t_final"]),
        dt=opts["dt"])
    errors = {label: nrmse(y, y_full).tolist() for label, y in y_roms.items()}
    ylabel = f"{plant.output_labels[0]}"
    if config.get("kind") == "rods":
        ylabel = "horizontal tip displacement [m]"
    plots.response_comparison(
        t, y_full[:, 0], {f"{label} (NRMSE {100 * errors[label][0]:.2f} %)": y[:, 0]
                          for label, y in y_roms.items()},
        out / "impulse_response.png", ylabel=ylabel,
        title=f"Impulse {imp.get('magnitude', 1.0):g} on {plant.input_labels[0]} at t = {t_imp:g} s: "
              f"full ({plant.nstates} states) vs reduced")
    np.savez(out / "impulse_response.npz", t=t, y_full=y_full,
             **{f"y_{label.split()[0]}": y for label, y in y_roms.items()})
    norm = hsv / hsv.sum()
    summary = {
        "model": str(path), "full_states": plant.nstates, "order": rom.nstates,
        "gramian_options": {**g.options}, "gramian_seconds": t_gram,
        "hsv": hsv.tolist(), "hsv_normalized": norm.tolist(),
        "reference_hankel": ref.get("hankel") or None,
        "error_bound_linear": float(2 * hsv[rom.nstates:].sum()),
        "impulse_nrmse": errors, "output_labels": list(plant.output_labels),
        "files": {"rom": ".", "hankel_plot": "hankel_values.png",
                  "impulse_plot": "impulse_response.png", "impulse_data": "impulse_response.npz"},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
