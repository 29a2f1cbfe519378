"""Is the full plant a truth at 2 % on the held-out runs of ``sailctrl reduce``?

Not a speed benchmark.  Issue 5 asks for hub-rate NRMSE <= 2 % against the full plant on the
default held-out runs (0.1 N m x 10 s pulses about x, y, z; a 5 deg initial nutation; 2000 s).
A model can only be judged at 2 % against a plant that is itself determinate to well below
2 %.  This script measures, on the default sail (``models/ikaros.toml``):

1. **step convergence**: each scenario at energy-momentum steps ``--steps`` (s; the finest
   with a Newton tolerance of 1e-8), each against the finest: hub-rate NRMSE and how long it
   stays within 2 % (:func:`sailctrl.pipeline.nrmse_horizon`, judged from 100 s on);
2. **sensitivity**: the same scenario with its amplitude changed by ``--perturb`` (relative;
   torque or nutation angle), at the second-finest step, against the unperturbed run at the
   same step: how far two plant runs that differ by that much in what they are told drift
   apart (a model's fitted amplitude error of that size costs at least as much);
3. with ``--orders``: the reduced models (balanced truncation, the model file's closure and the
   linearized membrane) against the plant at each step.

Run: ``OMP_NUM_THREADS=1 python benchmarks/truth_convergence.py [--steps 0.5 0.25 0.125]
[--scenarios pulse_x nutation_5deg] [--orders 6] [--out FILE]`` (~35 min on an empty cache, plant
runs cached in ``$SAILCTRL_CACHE/runs``).  Result: ``benchmarks/results/truth_convergence.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import sailctrl
from _results import write_result
from sailctrl.compile import cache_dir
from sailctrl.pipeline import nrmse, nrmse_horizon
from sailctrl.reduction.hub_pipeline import (default_scenarios, held_out_comparison,
                                             hub_frame_reduction)

ap = argparse.ArgumentParser()
ap.add_argument("--steps", type=float, nargs="+", default=[0.5, 0.25, 0.125],
                help="energy-momentum steps of the full plant, s (the last is the reference)")
ap.add_argument("--scenarios", nargs="+", default=None,
                help="names among sailctrl reduce's held-out runs (default: all)")
ap.add_argument("--perturb", type=float, default=0.01,
                help="relative amplitude change of the sensitivity runs")
ap.add_argument("--orders", type=int, nargs="*", default=[6],
                help="reduced models compared against each step (none: plant only)")
ap.add_argument("--t-final", type=float, default=2000.0)
ap.add_argument("--out", default=str(Path(__file__).parent / "results" /
                                     "truth_convergence.json"))
args = ap.parse_args()
if len(args.steps) < 2:
    ap.error("--steps needs at least two steps")

cache = str(cache_dir() / "runs")
T = args.t_final
base = sailctrl.load_model("ikaros")
scenarios = default_scenarios(base, T)
if args.scenarios:
    known = [s["name"] for s in scenarios]
    bad = [n for n in args.scenarios if n not in known]
    if bad:
        ap.error(f"--scenarios: unknown {bad}; known {known}")
    scenarios = [s for s in scenarios if s["name"] in args.scenarios]


def plant_at(h):
    tol = 1e-8 if h == args.steps[-1] else 1e-7
    return sailctrl.load_model("ikaros", **{"simulation.dt": h, "simulation.tol": tol})


def rates(plant, scs, roms=None):
    """Hub-rate series (t, full (n, 3), {label: (n, 3)}) and wall times per scenario."""
    cmp = held_out_comparison(plant, roms or {}, scs, t_final=T, dt=1.0, cache=cache,
                              progress=False)
    return {name: (ser["t"], ser["full"][:, :3], {k: v[:, :3] for k, v in ser.items()
                                                  if k not in ("t", "full")},
                   cmp["scenarios"][name])
            for name, ser in cmp["series"].items()}


def compare(t, y, ref):
    n = min(len(y), len(ref))
    if n < 10:
        return {"nrmse_rates": None, "within_2pct_s": None, "compared_until_s": 0.0}
    e = nrmse(y[:n], ref[:n])
    hz = min(nrmse_horizon(t[:n], y[:n], ref[:n], tol=0.02, t_min=100.0), t[n - 1])
    return {"nrmse_rates": float(np.max(e)), "nrmse_wx_wy_wz": e.tolist(),
            "within_2pct_s": float(hz), "compared_until_s": float(t[n - 1])}


roms = {}
if args.orders:
    for o in args.orders:
        roms[f"balanced {o} (model file)"] = hub_frame_reduction(
            base, o, method="balanced", cache=cache, progress=False).rom
        roms[f"balanced {o} linear"] = hub_frame_reduction(
            base, o, method="balanced", closure="none", cache=cache, progress=False).rom

result = {"t_final_s": T, "dof": base.structure.ndof, "steps": args.steps,
          "perturb": args.perturb, "scenarios": {}}
runs = {}
for h in args.steps:
    runs[h] = rates(plant_at(h), scenarios, roms)
    for name, (_, _, _, e) in runs[h].items():
        print(f"{name}: plant at {h} s in {e['full_wall_s']:.0f} s", flush=True)
fine = args.steps[-1]
for sc in scenarios:
    name = sc["name"]
    t, ref, _, _ = runs[fine][name]
    row = {"plant_wall_s": {str(h): runs[h][name][3]["full_wall_s"] for h in args.steps},
           "plant_vs_finest": {str(h): compare(t, runs[h][name][1], ref)
                               for h in args.steps[:-1]},
           "models": {str(h): {k: compare(t, v, runs[h][name][1])
                               for k, v in runs[h][name][2].items()} for h in args.steps}}
    # sensitivity: the amplitude changed by --perturb, at the second-finest step
    h2 = args.steps[-2]
    pert = dict(sc, name=name + " perturbed")
    key = "torque" if sc["type"] == "pulse" else "deg"
    pert[key] = sc[key] * (1.0 + args.perturb)
    tp, yp, _, _ = rates(plant_at(h2), [pert])[pert["name"]]
    row["sensitivity"] = {"step_s": h2, "changed": key, **compare(tp, yp, runs[h2][name][1])}
    result["scenarios"][name] = row
    print(f"{name}: plant vs {fine} s:", "  ".join(
        f"{h} s {100 * c['nrmse_rates']:.2f} % (2 % for {c['within_2pct_s']:.0f} s)"
        for h, c in row["plant_vs_finest"].items()), flush=True)
    s = row["sensitivity"]
    print(f"{name}: {key} x (1 + {args.perturb:g}) at {h2} s: {100 * s['nrmse_rates']:.2f} % "
          f"(2 % for {s['within_2pct_s']:.0f} s)", flush=True)
    for h, d in row["models"].items():
        if d:
            print(f"{name}: models vs plant at {h} s:", "  ".join(
                f"{k} {100 * c['nrmse_rates']:.1f} % (2 % for {c['within_2pct_s']:.0f} s)"
                for k, c in d.items()), flush=True)
write_result(result, args.out)
