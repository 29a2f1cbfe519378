"""Is the full plant a truth at 2 % on the held-out runs of ``sailctrl reduce``?

Not a speed benchmark.  Issue 5 asks for hub-rate NRMSE <= 2 % against the full plant on the
default held-out runs (0.1 N m x 10 s pulses about x, y, z; a 5 deg initial nutation; 2000 s).
A model can only be judged at 2 % against a plant that is itself determinate to well below
2 %.  This script measures, on the default sail (``models/ikaros.toml``):

1. **step convergence**: each scenario at energy-momentum steps ``--steps`` (s; Newton
   tolerance 1e-8 from 0.125 s down, 1e-7 above), each against the finest: hub-rate NRMSE and how long it
   stays within 2 % (:func:`sailctrl.pipeline.nrmse_horizon`, judged from 100 s on);
2. **sensitivity**: the same scenario with its amplitude changed by each ``--perturb``
   (relative; torque or nutation angle), at the second-finest step (or
   ``--sensitivity-step``), against the unperturbed run at the
   same step: how far two plant runs that differ by that much in what they are told drift
   apart (a model's fitted amplitude error of that size costs at least as much);
3. with ``--orders``: the reduced models (balanced truncation, the model file's closure and the
   linearized membrane) against the plant at each step.

Run: ``OMP_NUM_THREADS=1 python benchmarks/truth_convergence.py [--steps 0.5 0.25 0.125 0.0625]
[--sensitivity-step 0.25] [--perturb 0.01 0.001 0.0001] [--scenarios pulse_x nutation_5deg]
[--orders 6] [--out FILE] [--figure FILE]`` (~1 h on 2 cores and an empty cache, plant runs
cached in ``$SAILCTRL_CACHE/runs``).  Result: ``benchmarks/results/truth_convergence.json`` and
a figure of the running NRMSE of each comparison (``--figure``, default beside ``--out``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import sailctrl
from _results import write_result
from sailctrl.compile import cache_dir
from sailctrl.pipeline import nrmse, nrmse_horizon, running_nrmse
from sailctrl.reduction.hub_pipeline import (default_scenarios, held_out_comparison,
                                             hub_frame_reduction)

ap = argparse.ArgumentParser()
ap.add_argument("--steps", type=float, nargs="+", default=[0.5, 0.25, 0.125, 0.0625],
                help="energy-momentum steps of the full plant, s (the last is the reference)")
ap.add_argument("--scenarios", nargs="+", default=None,
                help="names among sailctrl reduce's held-out runs (default: all)")
ap.add_argument("--perturb", type=float, nargs="+", default=[0.01, 0.001, 0.0001],
                help="relative amplitude changes of the sensitivity runs (one run each)")
ap.add_argument("--sensitivity-step", type=float, default=None,
                help="energy-momentum step of the sensitivity runs, s (default the "
                     "second-finest of --steps)")
ap.add_argument("--orders", type=int, nargs="*", default=[6],
                help="reduced models compared against each step (none: plant only)")
ap.add_argument("--t-final", type=float, default=2000.0)
ap.add_argument("--figure", default=None,
                help="running-NRMSE figure (default: --out with .png)")
ap.add_argument("--out", default=str(Path(__file__).parent / "results" /
                                     "truth_convergence.json"))
args = ap.parse_args()
if len(args.steps) < 2 or any(b >= a for a, b in zip(args.steps, args.steps[1:])):
    ap.error(f"--steps needs at least two steps, finest last (strictly decreasing), got "
             f"{args.steps}")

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
    # a Newton tolerance below the step's own error: 1e-8 from 0.125 s down (1e-7 above)
    tol = 1e-8 if h <= 0.125 else 1e-7
    return sailctrl.load_model("ikaros", **{"simulation.dt": h, "simulation.max_step": h, "simulation.tol": tol})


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
curves = {}                 # per scenario: (label, t, y, y_ref) of each comparison, for the figure
for sc in scenarios:
    name = sc["name"]
    t, ref, _, _ = runs[fine][name]
    row = {"plant_wall_s": {str(h): runs[h][name][3]["full_wall_s"] for h in args.steps},
           "plant_vs_finest": {str(h): compare(t, runs[h][name][1], ref)
                               for h in args.steps[:-1]},
           "models": {str(h): {k: compare(t, v, runs[h][name][1])
                               for k, v in runs[h][name][2].items()} for h in args.steps}}
    # sensitivity: the amplitude changed by each --perturb, at the second-finest step
    h2 = args.steps[-2] if args.sensitivity_step is None else args.sensitivity_step
    if h2 not in runs:
        runs[h2] = rates(plant_at(h2), scenarios, roms)
    key = ("value" if "value" in sc else "torque") if sc["type"] == "pulse" else "deg"
    row["sensitivity"] = []
    perts = [dict(sc, name=f"{name} x (1 + {eps:g})", **{key: sc[key] * (1.0 + eps)})
             for eps in args.perturb]
    got = rates(plant_at(h2), perts)                  # one call: the runs go in parallel
    for eps, pert in zip(args.perturb, perts):
        tp, yp, _, _ = got[pert["name"]]
        row["sensitivity"].append({"step_s": h2, "changed": key, "relative_change": eps,
                                   **compare(tp, yp, runs[h2][name][1])})
        curves.setdefault(name, []).append(
            (f"{key} x (1 + {eps:g}) vs {h2:g} s", tp, yp, runs[h2][name][1]))
    curves.setdefault(name, [])[:0] = [(f"plant at {h:g} s vs {fine:g} s", t, runs[h][name][1],
                                        ref) for h in args.steps[:-1]]
    curves[name] += [(f"{k} vs {fine:g} s", t, v, ref) for k, v in runs[fine][name][2].items()]
    result["scenarios"][name] = row
    print(f"{name}: plant vs {fine} s:", "  ".join(
        f"{h} s {100 * c['nrmse_rates']:.2f} % (2 % for {c['within_2pct_s']:.0f} s)"
        for h, c in row["plant_vs_finest"].items()), flush=True)
    for s in row["sensitivity"]:
        print(f"{name}: {key} x (1 + {s['relative_change']:g}) at {h2} s: "
              f"{100 * s['nrmse_rates']:.2f} % (2 % for {s['within_2pct_s']:.0f} s)", flush=True)
    for h, d in row["models"].items():
        if d:
            print(f"{name}: models vs plant at {h} s:", "  ".join(
                f"{k} {100 * c['nrmse_rates']:.1f} % (2 % for {c['within_2pct_s']:.0f} s)"
                for k, c in d.items()), flush=True)
write_result(result, args.out)


def worst_running_nrmse(t, y, y_ref):
    """Hub-rate NRMSE over [0, t_k] (worst of the three rates), as nrmse_horizon judges it."""
    n = min(len(y), len(y_ref))
    return t[:n], np.max(running_nrmse(y[:n], y_ref[:n]), axis=1)


import matplotlib  # noqa: E402
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, axes = plt.subplots(1, len(curves), figsize=(4.2 * len(curves), 3.8), squeeze=False,
                         sharey=True)
for ax, (name, cs) in zip(axes[0], curves.items()):
    for label, t, y, y_ref in cs:
        tt, e = worst_running_nrmse(t, y, y_ref)
        keep = tt >= 100.0
        ax.semilogy(tt[keep], e[keep], lw=1.2, label=label,
                    ls="-" if label.startswith("plant") else "--" if " x (1 + " in label
                    else "-.", color=None if label.startswith(("plant", "torque", "deg"))
                    else "k" if "model file" in label else "0.5")
    ax.axhline(0.02, color="k", lw=0.8, ls=":")
    ax.set_title(name, fontsize=9)
    ax.set_xlabel("t [s]")
    ax.grid(True, which="both", alpha=0.3)
axes[0, 0].set_ylabel("hub-rate NRMSE over [0, t] (worst axis)")
axes[0, 0].legend(fontsize=6.5)
fig.suptitle("The full plant against itself (step halved, amplitude changed) and the reduced "
             "models against it (2 % dotted)",
             fontsize=10)
fig.tight_layout()
fig_path = Path(args.out).with_suffix(".png") if args.figure is None else Path(args.figure)
fig.savefig(fig_path, dpi=110)
print(f"wrote {fig_path}")
