"""Where does the default reduced model hold?  Issue 5's held-out runs swept in amplitude.

Not a speed benchmark.  The default sail's reduced model (the model file's ``[reduction]``:
balanced truncation, 6 shapes, relaxed membrane) against the plant at a finer step
(``--truth-step``, Newton 1e-8) after hub-torque pulses (``--torques`` N m x 10 s about each of
``--axes``) and initial nutations (``--nutations`` deg), ``--t-final`` s each, with three
numbers per run beside the model's error: the plant at its own 0.5 s step against the finer one
(is the plant a truth there?), the reduced run against itself at 4x its substeps (does its
own trajectory move with its step?), and, with ``--tethers``, the center tethers' least
tension and the fraction of 1 s samples at which one is slack in the plant (cables carry no
compression: where they go slack the dynamics are non-smooth).  Hub-rate NRMSE (worst
axis) over the whole run and how long it stays within 2 %, and (session 19) the nutation's
mean frequency against the truth's, for the model and the plant at its own step, drawn as the
nutation period against amplitude (the figure's third row).

Session 18 (README "Where the reduced model holds"): the center tethers carry 0.0036-0.026 N
at the spinning equilibrium and first go slack between 0.03 and 0.05 N m and between 0.5
and 1 deg; from there the plant's and the model's runs stop being determinate (the model's
own error leaves 2 % earlier: 12 % at 0.02 N m, 42 % at 0.5 deg, README).
``--model models/ikaros_taut.toml`` (tethers pretensioned): ``results/validity_taut.json``.

Session 20: ``--manifold quadratic [--manifold-ridge R] [--manifold-rank N]`` sweeps the
reduced model on a quadratic manifold (``results/validity_quadratic.json``, README "A quadratic
manifold").

Run: ``OMP_NUM_THREADS=1 python benchmarks/validity.py [--model FILE] [--set KEY=VALUE ...]
[--truth-step DT | 0] [--tethers] [--out FILE]``
(~40 min on 2 cores with an empty cache; plant runs cached in ``$SAILCTRL_CACHE/runs``, the
tether runs are not).  Result: ``benchmarks/results/validity.json``, figure
``docs/figures/validity.png``.
"""

from __future__ import annotations

import argparse
import json
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import sailctrl
from _results import write_result
from sailctrl.cli import _overrides
from sailctrl.compile import cache_dir
from sailctrl.reduction.hub_pipeline import (full_run, held_out_comparison, hub_frame_reduction,
                                             scenario_initial_state)

ROOT = Path(__file__).resolve().parent.parent


def scenarios(torques, axes, nutations):
    out = [{"name": f"pulse_{a}_{tq:g}", "type": "pulse", "axis": "xyz".index(a),
            "torque": float(tq), "t_on": 10.0, "t_off": 20.0} for a in axes for tq in torques]
    return out + [{"name": f"nutation_{d:g}deg", "type": "nutation", "deg": float(d)}
                  for d in nutations]


def tether_stats(model, scenario, t_final):
    """The plant (at its own step) on one scenario: the center tethers' least tension (N) and
    the fraction of 1 s samples at which each is slack."""
    warnings.simplefilter("ignore")
    plant = sailctrl.load_model(model)
    cables = plant.structure.group("cable")
    center = [i for i, lab in enumerate(cables.labels) if lab.startswith("center_tether")]
    pulse = None
    if scenario["type"] == "pulse":
        pulse = (scenario["axis"], scenario["torque"], scenario["t_on"], scenario["t_off"])
    run = full_run(plant, scenario_initial_state(plant, scenario), t_final, 1.0, pulse=pulse)
    ndof = plant.structure.ndof
    N = np.array([cables.axial_force(x[:ndof]) for x in run["x"]])[:, center]
    n_eq = cables.axial_force(np.asarray(plant.x_eq)[:ndof])[center]
    return {"name": scenario["name"], "tension_eq_N": [float(v) for v in n_eq],
            "tension_min_N": float(N.min()), "tension_max_N": float(N.max()),
            "slack_fraction": float((N <= 0.0).mean()),
            "tethers_ever_slack": int(np.sum((N <= 0.0).any(axis=0))),
            "tethers": len(center)}


def amplitude(sc):
    return sc["torque"] if sc["type"] == "pulse" else sc["deg"]


def plot(rows, path, plant_label="plant (0.5 s)", truth_is_plant=False):
    """The sweep drawn: NRMSE, 2 % horizon and nutation period against amplitude; the plant
    at its own step (``plant_label``) against the truth unless the truth is the plant."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    groups = {}
    for r in rows:
        groups.setdefault(r["group"], []).append(r)
    fig, axs = plt.subplots(3, len(groups), figsize=(4.2 * len(groups), 9.4), squeeze=False)
    for j, (g, rs) in enumerate(groups.items()):
        a = [r["amplitude"] for r in rs]
        ax = axs[0, j]
        for key, lab, st in (("model", "reduced model vs truth", "o-"),
                             ("self_check", "reduced model vs itself at 4x substeps", "s--"),
                             ("plant", f"{plant_label} vs truth", "^:"))[:3 - truth_is_plant]:
            ax.semilogy(a, [max(100 * (r[key] or np.nan), 1e-3) for r in rs], st, label=lab)
        ax.axhline(2.0, color="k", lw=0.8)
        for r in rs:
            if r.get("tethers_ever_slack"):
                ax.axvspan(r["amplitude"] * 0.97, r["amplitude"] * 1.03, color="r", alpha=0.15)
        ax.set_title(g + " (red: center tethers go slack)", fontsize=9)
        ax.set_ylabel("hub-rate NRMSE over the run, %")
        ax.legend(fontsize=7)
        ax = axs[1, j]
        ax.plot(a, [r["model_horizon_2pct_s"] for r in rs], "o-", label="reduced model")
        if not truth_is_plant:
            ax.plot(a, [r["plant_horizon_2pct_s"] for r in rs], "^:", label=plant_label)
        ax.set_ylabel("within 2 % of the truth until, s")
        ax.legend(fontsize=7)
        # the backbone: the nutation's period against amplitude, the model's from its
        # frequency error (2 % over 2000 s is a frequency error of a few 1e-4:
        # sailctrl.pipeline.oscillation_mismatch)
        ax = axs[2, j]
        per = lambda r, k: (np.nan if r["period_truth_s"] is None or r.get(k) is None  # noqa: E731
                            else r["period_truth_s"] / (1.0 + r[k]))
        ax.plot(a, [r["period_truth_s"] or np.nan for r in rs], "k.-", label="truth")
        ax.plot(a, [per(r, "frequency_error_model") for r in rs], "o-", label="reduced model")
        if not truth_is_plant:
            ax.plot(a, [per(r, "frequency_error_plant") for r in rs], "^:", label=plant_label)
        ax.set_xlabel("pulse torque, N m (10 s)" if "pulse" in g else "initial nutation, deg")
        ax.set_ylabel("nutation period (transverse hub rate), s")
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="ikaros")
    ap.add_argument("--torques", type=float, nargs="+",
                    default=[0.01, 0.02, 0.03, 0.05, 0.07, 0.1])
    ap.add_argument("--axes", nargs="+", default=["x", "y"], choices=["x", "y", "z"])
    ap.add_argument("--nutations", type=float, nargs="*", default=[0.25, 0.5, 1.0, 2.0, 5.0])
    ap.add_argument("--truth-step", type=float, default=0.25,
                    help="the truth's step (s); 0: the plant itself (its own step and tol)")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                    help="model-file overrides, as `sailctrl reduce --set` (repeatable)")
    ap.add_argument("--t-final", type=float, default=2000.0)
    ap.add_argument("--tethers", action="store_true",
                    help="also run the plant with every state kept for the tether tensions")
    ap.add_argument("--manifold", choices=["linear", "quadratic"], default=None,
                    help="the reduced model's manifold (default the model file's)")
    ap.add_argument("--manifold-ridge", type=float, default=None,
                    help="the quadratic manifold's fit ridge (default the model file's)")
    ap.add_argument("--manifold-rank", type=int, default=None,
                    help="second-order shapes kept (default the model file's)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "validity.json"))
    ap.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "validity.png"))
    args = ap.parse_args(argv)
    cache = str(cache_dir() / "runs")
    sets = _overrides(args.set)
    plant = sailctrl.load_model(args.model, **sets)
    truth = plant if args.truth_step <= 0 else sailctrl.load_model(
        args.model, **{**sets, "simulation.dt": args.truth_step, "simulation.tol": 1e-8})
    red = hub_frame_reduction(plant, cache=cache, progress=True, manifold=args.manifold,
                              manifold_ridge=args.manifold_ridge,
                              manifold_rank=args.manifold_rank)
    label = f"{red.method} {red.order}" + (", quadratic manifold"
                                           if red.info["manifold"]["kind"] == "quadratic" else "")
    scs = scenarios(args.torques, args.axes, args.nutations)
    cmp = held_out_comparison(plant, {label: red.rom}, scs, t_final=args.t_final, dt=1.0,
                              cache=cache, progress=True, reference=truth)
    tethers, carried, carried_eq = {}, {}, None
    if not args.tethers and Path(args.out).exists():
        # the tether pass is slow and not cached: keep its numbers from the last result for
        # the same model, truth and horizon (said so in the result)
        old = json.loads(Path(args.out).read_text())
        if (old.get("model"), old.get("truth_step_s"), old.get("t_final_s")) == \
                (args.model, args.truth_step, args.t_final):
            carried = {r["name"]: r for r in old.get("rows", []) if "slack_fraction" in r}
            carried_eq = old.get("tension_eq_N")
            if carried:
                print(f"tether tensions of {len(carried)} runs carried over from {args.out} "
                      f"(--tethers recomputes them)")
    if args.tethers:
        with ProcessPoolExecutor(2) as ex:
            futs = [ex.submit(tether_stats, args.model, sc, args.t_final) for sc in scs]
            tethers = {r["name"]: r for r in (f.result() for f in futs)}
    rows = []
    for sc in scs:
        e = cmp["scenarios"][sc["name"]]
        m, p = e[label], e["reference"]["plant_vs_reference"]
        row = {"name": sc["name"], "group": sc["name"].rsplit("_", 1)[0] if sc["type"] == "pulse"
               else "nutation", "amplitude": amplitude(sc), "model": m["nrmse_rates"],
               "model_axes": [m["nrmse"][k] for k in list(m["nrmse"])[:3]],
               "model_nutation": m["nrmse_nutation"],
               "model_horizon_2pct_s": m["rates_horizon_s"]["2pct"],
               "self_check": (m.get("self_check") or {}).get("nrmse_rates"),
               "plant": p["nrmse_rates"], "plant_horizon_2pct_s": p["rates_horizon_s"]["2pct"],
               "cost_ratio": m.get("cost_ratio"),
               # the nutation's mean frequency against the truth's (held-out "frequency")
               "period_truth_s": (m.get("frequency") or {}).get("period_ref_s"),
               "frequency_error_model": (m.get("frequency") or {}).get("frequency_error"),
               "frequency_error_plant": (p.get("frequency") or {}).get("frequency_error")}
        t = tethers.get(sc["name"]) or carried.get(sc["name"])
        if t:
            row.update(tension_min_N=t["tension_min_N"], slack_fraction=t["slack_fraction"],
                       tethers_ever_slack=t["tethers_ever_slack"])
        rows.append(row)
        pct = (lambda v: "   -  " if v is None else f"{100 * v:6.2f}")  # noqa: E731
        fpct = (lambda v: "-" if v is None else f"{100 * v:+.3f}")  # noqa: E731
        print(f"{sc['name']:22s} model {pct(row['model'])} % (axes "
              f"{' / '.join(pct(v).strip() for v in row['model_axes'])}; 2 % until "
              f"{row['model_horizon_2pct_s']:6.0f} s)  self {pct(row['self_check'])} %  plant "
              f"{pct(row['plant'])} % (until {row['plant_horizon_2pct_s']:6.0f} s)  frequency "
              f"model {fpct(row['frequency_error_model'])} % plant "
              f"{fpct(row['frequency_error_plant'])} % (period {row['period_truth_s'] or 0:.1f} s)"
              + (f"  tension min {row['tension_min_N']:.4f} N, slack "
                 f"{100 * row['slack_fraction']:.2f} % ({row['tethers_ever_slack']} tethers)"
                 if "slack_fraction" in row else ""), flush=True)
    write_result({"model": args.model, "overrides": sets, "reduced_model": label,
                  "truth_step_s": args.truth_step,  # 0: the plant itself
                  "t_final_s": args.t_final, "closure": red.info.get("closure", {}).get("alpha"),
                  "manifold": red.info["manifold"],
                  "tension_eq_N": next(iter(tethers.values()))["tension_eq_N"] if tethers else
                  carried_eq,
                  "tethers_carried_over": bool(carried and not tethers),
                  "rows": rows}, args.out)
    step = plant.integrator_options["max_step"]
    plot(rows, Path(args.figure), plant_label=f"plant ({step:g} s)",
         truth_is_plant=truth is plant)


if __name__ == "__main__":
    main()
