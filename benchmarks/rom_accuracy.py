"""Diagnosis: why the reduced sail model misses the 2 % hub-rate target after a torque pulse.

Not a speed benchmark: it measures, on the default sail (``models/ikaros.toml``), what the
reduced model's error after a ``--torque`` N m x 10 s pulse about x (2000 s) is made of
(issue 5; the README's "What limits the 2000 s accuracy"):

1. the full plant's own convergence: the same run at energy-momentum steps ``--steps``
   (s; the finest with a Newton tolerance of 1e-8), each against the finest, and the
   reduced models (``--orders`` shapes, balanced truncation, film frame) against each;
2. amplitude vs phase (:func:`sailctrl.pipeline.oscillation_mismatch` of the roll rate
   against the finest plant): the nutation's peak-to-peak per 200 s window and how late the
   reduced model's roll rate crosses its mean;
3. with ``--variants``: the plant's nutation envelope with the film's damping / 10, without
   the centre tethers' damping and without wrinkling (is the decay dissipation?);
4. the plant's film-frame displacements projected on its spinning modes (which modes take the
   energy) and the linear frequencies of plant and reduced models;
5. with ``--magnitudes``: hub-rate NRMSE on held-out runs of growing amplitude (0.01 and 0.02
   N m pulses, 0.25 and 1 deg nutations) for models trained at those impulses;
6. with ``--backbone``: the nutation frequency (roll rate's mean crossings, first and last
   seven periods) against amplitude, 0.0025-0.03 N m pulses about x, plant at the second
   step (and the relaxed-membrane models with ``--closure``);
7. with ``--closure``: the models with the relaxed-membrane closure
   (:mod:`sailctrl.reduction.closure`) against the linearized ones on held-out runs (plant at
   the second step; the 0.1 N m pulses and 5 deg nutation of ``sailctrl reduce`` at the
   model file's step): hub-rate NRMSE, the roll and spin rates' own, how long the rates stay
   within 2 %, and the reduced run's wall time.

Run: ``OMP_NUM_THREADS=1 python benchmarks/rom_accuracy.py [--torque 0.02] [--orders 6 12]
[--variants] [--magnitudes 0.05 0.2 0.5] [--backbone] [--closure] [--out FILE]`` (~3 min;
~5 with ``--variants``, ~10 with ``--backbone --closure`` on an empty cache; full runs cached in
``$SAILCTRL_CACHE/runs``).  Result: ``benchmarks/results/rom_accuracy.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import sailctrl
from _results import write_result
from sailctrl.compile import cache_dir
from sailctrl.pipeline import nrmse, oscillation_mismatch
from sailctrl.reduction.floating import hub_nodes
from sailctrl.reduction.hub_pipeline import (default_scenarios, equilibrium_frame,
                                             film_frame_displacements, full_run,
                                             held_out_comparison, hub_frame_reduction)
from sailctrl.sail.modes import spinning_modes

ap = argparse.ArgumentParser()
ap.add_argument("--torque", type=float, default=0.02, help="pulse torque about x, N m (10-20 s)")
ap.add_argument("--orders", type=int, nargs="+", default=[6, 12])
ap.add_argument("--steps", type=float, nargs="+", default=[0.5, 0.25, 0.125],
                help="energy-momentum steps of the full plant, s (the last is the reference)")
ap.add_argument("--t-final", type=float, default=2000.0)
ap.add_argument("--window", type=float, default=200.0, help="envelope window, s")
ap.add_argument("--variants", action="store_true",
                help="also run the plant with less damping and without wrinkling")
ap.add_argument("--magnitudes", type=float, nargs="*", default=[],
                help="also: held-out NRMSE by amplitude for models trained at these impulses "
                     "(N m s; e.g. 0.05 0.2 0.5: the README's table, ~10 min)")
ap.add_argument("--backbone", action="store_true",
                help="nutation frequency against pulse amplitude, plant and models")
ap.add_argument("--closure", action="store_true",
                help="also the relaxed-membrane models, compared with the linearized ones")
ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "rom_accuracy.json"))
args = ap.parse_args()

cache = str(cache_dir() / "runs")
T, tq = args.t_final, args.torque


def pulse(torque, axis, name=None):
    """A held-out hub-torque pulse, 10-20 s."""
    return {"name": name or f"{torque:g} N m about {'xyz'[axis]}", "type": "pulse",
            "axis": axis, "torque": torque, "t_on": 10.0, "t_off": 20.0}


def nutation(deg):
    return {"name": f"{deg:g} deg nutation", "type": "nutation", "deg": deg}


scenario = [pulse(tq, 0, "pulse_x")]
base = sailctrl.load_model("ikaros")
# the linearized membrane (closure="none", whatever the model file says; --closure adds the
# relaxed-membrane models)
roms = {f"balanced {o}": hub_frame_reduction(base, o, method="balanced", closure="none",
                                             cache=cache, progress=False).rom
        for o in args.orders}
result = {"torque_N_m": tq, "t_final_s": T, "dof": base.structure.ndof, "steps": {}}
series = {}
for h in args.steps:
    tol = 1e-8 if h == args.steps[-1] else 1e-7
    plant = sailctrl.load_model("ikaros", **{"simulation.dt": h, "simulation.max_step": h, "simulation.tol": tol})
    cmp = held_out_comparison(plant, roms, scenario, t_final=T, dt=1.0, cache=cache,
                              progress=False)
    e = cmp["scenarios"]["pulse_x"]
    series[h] = cmp["series"]["pulse_x"]
    result["steps"][str(h)] = {"newton_tol": tol, "full_wall_s": e["full_wall_s"],
                               "rom_nrmse_rates": {k: e[k]["nrmse_rates"] for k in roms}}
    print(f"plant step {h} s: full {e['full_wall_s']:.0f} s;",
          ", ".join(f"{k} {100 * e[k]['nrmse_rates']:.1f} %" for k in roms), flush=True)
ref = series[args.steps[-1]]
t = ref["t"]
for h in args.steps[:-1]:
    d = nrmse(series[h]["full"][:, :3], ref["full"][:, :3])
    result["steps"][str(h)]["plant_vs_finest_nrmse_rates"] = float(d.max())
    print(f"plant at {h} s vs {args.steps[-1]} s: hub rates {100 * d.max():.2f} %")

mis = {}
for lab in ["full"] + list(roms):      # "full": the plant at the coarsest step
    m = oscillation_mismatch(t, series[args.steps[0]][lab][:, 0], ref["full"][:, 0],
                             window=args.window, t_start=50.0)
    mis[lab] = {"ptp_wx": m["ptp"].tolist(), "lag_s": m["lag"][::5].tolist(),
                "lag_at_s": m["crossing_t"][::5].tolist()}
    print(f"{lab:12s} wx peak-to-peak per {args.window:g} s (ref {args.steps[-1]} s):",
          " ".join(f"{v * 1e3:.2f}" for v in m["ptp"]), "mrad/s; lag",
          " ".join(f"{v:+.1f}" for v in m["lag"][::5]), "s")
mis["reference_ptp_wx"] = m["ptp_ref"].tolist()
print(f"{'reference':12s} wx peak-to-peak per {args.window:g} s:",
      " ".join(f"{v * 1e3:.2f}" for v in m["ptp_ref"]), "mrad/s")
mis["window_start_s"] = m["window_start"].tolist()
result["roll_rate_vs_finest"] = mis

if args.variants:
    result["variants"] = {}
    for key, val in [("membrane.damping", 0.001), ("tethers.center_damping", 0.0),
                     ("membrane.wrinkling", False)]:
        p = sailctrl.load_model("ikaros", **{"simulation.dt": args.steps[1], "simulation.max_step": args.steps[1], key: val})
        r = full_run(p, p.x_eq, T, 1.0, pulse=(0, tq, 10.0, 20.0))
        m = oscillation_mismatch(r["t"], r["y"][:, p.output_labels.index("wx")],
                                 ref["full"][:, 0], window=args.window)
        result["variants"][f"{key}={val}"] = {"ptp_wx": m["ptp"].tolist()}
        print(f"plant with {key} = {val}: wx peak-to-peak",
              " ".join(f"{v * 1e3:.2f}" for v in m["ptp"]), "mrad/s")

# which plant modes take the energy: film-frame displacements on the spinning modes
s = base.structure
hub = hub_nodes(s)
rho_eq, _, m_node, R_eq = equilibrium_frame(base, hub)
modes = spinning_modes(base, n_modes=12)
r = full_run(base, base.x_eq, T, 1.0, pulse=(0, tq, 10.0, 20.0), stride=5)
D, _, _ = film_frame_displacements(r["x"], rho_eq, hub, m_node)
ts = r["t"][::5][:len(D)]
Phi = np.stack([(modes.shapes[:, j].reshape(-1, 3) @ R_eq).reshape(-1)
                for j in range(len(modes.frequencies))], 1)
amp = np.abs((D * np.repeat(m_node, 3)) @ Phi.conj())
first, last = ts < args.window, ts >= T - args.window
result["plant_modes"] = [{"rad_s": float(f), "rigid_content": float(rc),
                          "amplitude_first": float(amp[first, j].max()),
                          "amplitude_last": float(amp[last, j].max())}
                         for j, (f, rc) in enumerate(zip(modes.frequencies, modes.rigid_content))]
print("plant modes (rad/s): modal amplitude in the first and last window")
for row in result["plant_modes"]:
    print(f"  {row['rad_s']:.5f}  {row['amplitude_first']:.2e} -> {row['amplitude_last']:.2e}")
result["rom_linear_rad_s"] = {}
for lab, rom in roms.items():
    ev = np.linalg.eigvals(np.asarray(rom.linearize_matrices(rom.z_eq)[0]))
    result["rom_linear_rad_s"][lab] = np.sort(ev.imag[ev.imag > 1e-6]).tolist()
    print(f"{lab} linear frequencies (rad/s):",
          " ".join(f"{v:.5f}" for v in result["rom_linear_rad_s"][lab][:10]))
if args.magnitudes:
    held = [pulse(0.01, 1), nutation(0.25)] + [pulse(0.02, i) for i in range(3)] \
        + [nutation(1.0)]
    trained = {f"balanced {o}, {mag:g} N m s": hub_frame_reduction(
        base, o, method="balanced", magnitude=mag, closure="none", cache=cache,
        progress=False).rom
        for o in args.orders for mag in args.magnitudes}
    cmp = held_out_comparison(base, trained, held, t_final=T, dt=1.0, cache=cache,
                              progress=False)
    result["by_amplitude"] = {name: {k: e[k]["nrmse_rates"] for k in trained}
                              for name, e in cmp["scenarios"].items()}
    for name, row in result["by_amplitude"].items():
        print(f"{name:18s}", "  ".join(f"{k}: {100 * v:.1f} %" for k, v in row.items()))


def nutation_rate(t, y, n=7):
    """Nutation frequency (rad/s) of a roll rate from its first / last ``n`` mean crossings."""
    c = oscillation_mismatch(t, y, y, window=args.window, t_start=50.0)["crossing_t"]
    return 2 * np.pi / np.mean(np.diff(c[:n])), 2 * np.pi / np.mean(np.diff(c[-n:]))


relaxed = {}
if args.closure:
    reds = {f"balanced {o} relaxed": hub_frame_reduction(
        base, o, method="balanced", closure="relaxed", cache=cache, progress=False)
        for o in args.orders}
    relaxed = {k: r.rom for k, r in reds.items()}
    result["closure_alpha"] = {k: r.info["closure"]["alpha"] for k, r in reds.items()}
    print("relaxed-membrane alpha:", result["closure_alpha"])
models = {**roms, **relaxed}
fine = sailctrl.load_model("ikaros", **{"simulation.dt": args.steps[1], "simulation.max_step": args.steps[1], "simulation.tol": 1e-7})
if args.backbone:
    result["backbone"] = []
    for a in (0.0025, 0.005, 0.01, 0.02, 0.03):
        sc = [pulse(a, 0, "b")]
        ser = held_out_comparison(fine, models, sc, t_final=T, dt=1.0, cache=cache,
                                  progress=False)["series"]["b"]
        row = {"torque_N_m": a}
        for lab in ["full"] + list(models):
            if len(ser[lab]) == len(ser["t"]):
                row[lab] = nutation_rate(ser["t"], ser[lab][:, 0])
        result["backbone"].append(row)
        print(f"{a:g} N m: nutation rad/s (first / last periods)",
              "  ".join(f"{k} {v[0]:.5f}/{v[1]:.5f}" for k, v in row.items() if k != "torque_N_m"),
              flush=True)
if args.closure:
    held = [(sc, fine) for sc in [pulse(0.01, 1)] + [pulse(0.02, i) for i in range(3)]
            + [pulse(0.03, 0), nutation(0.25), nutation(1.0)]]
    held += [({**sc, "name": sc["name"] + " (default step)"}, base)
             for sc in default_scenarios(base, T)]
    result["closure"] = {}
    for sc, plant in held:
        e = held_out_comparison(plant, models, [sc], t_final=T, dt=1.0, cache=cache,
                                progress=False)["scenarios"][sc["name"]]
        result["closure"][sc["name"]] = {
            k: {"nrmse_rates": e[k]["nrmse_rates"], "nrmse_wx": e[k]["nrmse"]["wx"],
                "nrmse_wz": e[k]["nrmse"]["wz"], "within_2pct_s": e[k]["rates_horizon_s"]["2pct"],
                "wall_s": e[k]["wall_s"]} for k in models}
        print(f"{sc['name']:30s}", "  ".join(
            f"{k}: {100 * v['nrmse_rates']:.1f} % (wx {100 * v['nrmse_wx']:.1f}, wz "
            f"{100 * v['nrmse_wz']:.1f}; 2 % for {v['within_2pct_s']:.0f} s; {v['wall_s']:.3f} s)"
            for k, v in result["closure"][sc["name"]].items()), flush=True)
write_result(result, args.out)
