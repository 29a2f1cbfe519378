"""Held-out comparisons of hub-frame reduced models against the full plant.

:func:`held_out_comparison` runs scenarios the reduction never saw (:func:`default_scenarios`:
issue 5's torque pulses, 5 deg nutation and reflectivity pattern) on the full plant (cached,
in parallel) and on each reduced model, and reports per model the output NRMSE of
:data:`~sailctrl.reduction.hub_runs.COMPARED`, how long the hub rates stay within 2 % / 5 %,
the nutation's mean frequency against the truth's, the wall-time ratio and the model's run
against itself at more substeps; :func:`held_out_text` formats an entry for the console and
the reports.  (Split out of :mod:`sailctrl.reduction.hub_pipeline`, which re-exports these
names.)
"""

from __future__ import annotations

import json
import time

import numpy as np

from ..errors import ParameterError, positive_int
from ..runcache import RunCache, run_cached
from .hub_runs import COMPARED, _input, _task, full_run, plant_digest

__all__ = ["default_scenarios", "held_out_comparison", "held_out_text"]


HORIZON_FROM_S = 100.0
"""The held-out runs' 2 % / 5 % horizons are judged from this time on (a run's first samples
have no range to normalize by); a run this long or shorter has none (``None``)."""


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
    (``frequency``; "-" where the run holds fewer than three periods after 30 s) and its
    amplitude at the end against the truth's (``amplitude``; "-" where the run is shorter
    than eight periods after 30 s)."""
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
            # the envelope at the run's end against the truth's: a model that keeps an
            # oscillation the plant damps (amplitude-dependent dissipation) shows here
            "amplitude": "-" if not fr or fr.get("amplitude_ratio_end") is None else
            f"{fr['amplitude_ratio_end']:.2f}x (truth {fr['decay_ref']:.2f}x its start)",
            "within_2pct": (f"- (judged from {HORIZON_FROM_S:g} s on)"
                            if e.get("compared_until_s", np.inf) <= HORIZON_FROM_S else "-")
            if hz is None else (
                "whole run" if hz >= e.get("compared_until_s", np.inf) else
                f"{hz:.0f} s" if hz > HORIZON_FROM_S else f"< {HORIZON_FROM_S:g} s"),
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
        measurement varies by tens of per cent.  They follow a first, untimed run
        (``first_run_s``), which compiles the C step of any substep count the run is
        refined to (a model that stiffens along the run, ``CasadiRK.refined``: once per
        count, cached on disk) -- the cost of every later run, not of the compiler.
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
            # a first, untimed run: a model whose states stiffen on the way is rerun by
            # simulate at more substeps, and each new substep count compiles its C step once
            # (cached on disk); the runs timed after it pay the reruns, not the compiler
            for _ in range(repeats + 1):
                t0 = time.perf_counter()
                ufn = _input(rom, pulse, rom.ninputs)
                # the pulse depends on time only: one input sequence, one batch run
                useq = None if ufn is None else np.array([ufn(i * dt, None)
                                                          for i in range(full_len - 1)])
                res = simulate(rom, t_final, dt=dt, x0=rom.reduce_state(x0), u=useq)
                walls.append(time.perf_counter() - t0)
            first, walls = walls[0], walls[1:]
            wall = float(np.median(walls))
            yr = res.y[:, ri]
            m = _held_out_metrics(t_f, yr, yf, dt, full_len)
            entry[label] = {**{k: m[k] for k in ("nrmse_rates", "nrmse_nutation", "nrmse_tips")},
                            "wall_s": wall, "rates_horizon_s": m["rates_horizon_s"],
                            "wall_s_min": float(min(walls)), "repeats": int(repeats),
                            "compared_until_s": m["compared_until_s"],
                            "complete": m["complete"],
                            "prepare_s": prepare[label], "first_run_s": first,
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
    # how long the hub rates stay within 2 % / 5 % (judged from HORIZON_FROM_S on; the whole
    # comparison when they never leave it; None for a run no longer than that)
    judged = n >= 10 and (n - 1) * dt > HORIZON_FROM_S
    hz = {f"{int(100 * tol)}pct": (min(nrmse_horizon(t[:n], y[:n, :3], y_ref[:n, :3],
                                                     tol=tol, t_min=HORIZON_FROM_S),
                                       (n - 1) * dt) if judged else None)
          for tol in (0.02, 0.05)}
    return {"nrmse_rates": val(np.max(e[:3])), "nrmse_nutation": val(e[3]),
            "nrmse_tips": val(np.max(e[4:])), "rates_horizon_s": hz,
            "compared_until_s": float((n - 1) * dt),
            "complete": bool(n == full_len and len(y) == full_len),
            "nrmse": dict(zip(COMPARED, [val(v) for v in e])),
            "frequency": _frequency_metrics(t[:n], y[:n], y_ref[:n]) if n >= 10 else None}


def _frequency_metrics(t, y, y_ref, t_start=30.0, periods=4):
    """The nutation's mean frequency and amplitude against the reference's, on the transverse
    hub rate (wx or wy) with the larger reference range, from ``t_start`` on (after the
    held-out pulses): ``{"output", "period_ref_s", "frequency_error", "amplitude_ratio_end",
    "decay_ref"}`` (:func:`sailctrl.pipeline.oscillation_mismatch`).  ``amplitude_ratio_end``
    is the model's peak-to-peak over the reference's in the run's last ``periods`` reference
    periods (1: the envelope kept; > 1: the model keeps more of its oscillation - a damping it
    lacks), ``decay_ref`` the reference's own peak-to-peak there over that of its first
    ``periods`` periods after ``t_start`` (both None when the run holds fewer than
    ``2 periods`` periods after ``t_start``).  None when fewer than three oscillations are
    seen or an output is not finite."""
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
    out = {"output": COMPARED[j], "period_ref_s": o["period_ref"],
           "frequency_error": o["frequency_error"], "amplitude_ratio_end": None,
           "decay_ref": None}
    w = periods * o["period_ref"]
    ts, te = t[late][0], t[-1]
    if te - ts >= 2 * w:
        first, last = late & (t <= ts + w), t >= te - w
        p_ref, p, p_ref0 = (float(np.ptp(v[m])) for v, m in ((y_ref[:, j], last),
                                                             (y[:, j], last),
                                                             (y_ref[:, j], first)))
        if p_ref > 0 and p_ref0 > 0:
            out["amplitude_ratio_end"] = p / p_ref
            out["decay_ref"] = p_ref / p_ref0
    return out
