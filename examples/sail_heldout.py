"""Held-out comparison of reduced sail models against the full FE sail (issue 5).

Run:  python examples/sail_heldout.py [--mesh 2] [--t-final 2000] [--balanced 6 12]
      [--pod 6 12 24] [--frame film|hub] [--ecsw 12 (hub frame only)]
      [--membrane linear|relaxed|nonlinear] [--srp-triangles ecsw|all] [--json FILE]
      [--figure FILE]

Builds the sail (``mesh.n`` = --mesh; solar pressure on, Sun 17 deg off the spin axis,
reflectivity-control strips 1.5 m wide so the models carry refl1..refl4), reduces it
(:func:`sailctrl.reduction.hub_pipeline.hub_frame_reduction`: balanced and POD models at
the given orders: film-frame models by default, hub-frame ones with ``--frame hub``,
plus one with ECSW there), and compares
each model with the full plant on the held-out scenarios of
:func:`~sailctrl.reduction.hub_pipeline.default_scenarios` (torque pulses about x, y, z,
a 5 deg nutation, petal 1's devices diffuse), --t-final s each.  Writes
``docs/results/sail_heldout.json`` (NRMSE of hub rates / nutation / tips, wall times and
cost ratios, build times) and ``docs/figures/sail_heldout.png``.  Full-order runs are
cached on disk ($SAILCTRL_CACHE/runs), so a rerun or an interrupted run resumes.
"""

import argparse
import json
import time
from pathlib import Path


import sailctrl
from sailctrl.reduction.hub_pipeline import (COMPARED, default_scenarios, held_out_comparison,
                                              hub_frame_reduction)

ROOT = Path(__file__).resolve().parents[1]
ap = argparse.ArgumentParser()
ap.add_argument("--mesh", type=int, default=2)
ap.add_argument("--t-final", type=float, default=2000.0)
ap.add_argument("--t-train", type=float, default=120.0)
ap.add_argument("--balanced", type=int, nargs="*", default=[6, 12])
ap.add_argument("--pod", type=int, nargs="*", default=[6, 12, 24])
ap.add_argument("--ecsw", type=int, default=0,
                help="order of an ECSW model (hub frame only; 0: none)")
ap.add_argument("--frame", choices=("film", "hub"), default="film",
                help="film: exact film rotation + linearized membrane (default); hub: the "
                     "hub-frame linear basis of earlier releases")
ap.add_argument("--membrane", choices=("linear", "relaxed", "nonlinear"), default="linear",
                help="film frame: the membrane linearized about the equilibrium (default), "
                     "linearized plus the relaxed-membrane closure (the model file's default "
                     "since session 15) or nonlinear, hyper-reduced by ECSW (what solar "
                     "pressure needs)")
ap.add_argument("--srp-triangles", choices=("ecsw", "all"), default="ecsw",
                help="film frame: the solar pressure on an ECSW's few triangles (default, "
                     "since session 17) or on every triangle")
ap.add_argument("--cache", default=None)
ap.add_argument("--serial", action="store_true", help="one process (default: a local pool)")
ap.add_argument("--json", default=str(ROOT / "docs/results/sail_heldout.json"))
ap.add_argument("--figure", default=str(ROOT / "docs/figures/sail_heldout.png"))
args = ap.parse_args()
if args.cache is None:                   # the documented default: $SAILCTRL_CACHE/runs
    from sailctrl.compile import cache_dir
    args.cache = str(cache_dir() / "runs")

plant = sailctrl.load_model("ikaros", **{"mesh.n": args.mesh, "srp.enabled": True,
                                         "srp.rcd_width": 1.5,
                                         "srp.sun_direction": [0.3, 0.0, 0.954]})
executor = "serial" if args.serial else None
kw = dict(t_train=args.t_train, magnitude=0.05, cache=args.cache, executor=executor,
          progress=True, frame=args.frame, hyper_srp=args.srp_triangles == "ecsw")
if args.membrane != "linear" and args.frame != "film":
    ap.error(f"--membrane {args.membrane} needs --frame film")
if args.membrane == "relaxed":
    from sailctrl.reduction.closure import MAX_SHAPES
    big = [k for k in args.balanced + args.pod if k > MAX_SHAPES]
    if big:      # said before any model is built (the closure is fitted up to MAX_SHAPES)
        ap.error(f"--membrane relaxed: the closure is fitted for up to {MAX_SHAPES} shapes; "
                 f"drop the orders {big} (e.g. --pod 6 12)")
if args.membrane == "nonlinear":
    kw["linear_groups"] = ()
elif args.frame == "film":
    # said explicitly: the model file's [reduction] membrane would apply otherwise
    kw["closure"] = "relaxed" if args.membrane == "relaxed" else "none"
if args.ecsw and args.frame == "film":
    ap.error("--ecsw needs --frame hub (film-frame models project the linearized membrane once)")
roms, builds = {}, {}
for method, orders in (("balanced", args.balanced), ("pod", args.pod)):
    for order in orders:
        t0 = time.perf_counter()
        red = hub_frame_reduction(plant, order, method=method,
                                  hyper=args.membrane == "nonlinear", **kw)
        label = f"{method[:3]}{order}"
        roms[label] = red.rom
        builds[label] = {"wall_s": time.perf_counter() - t0, "timings": red.timings,
                         "cache": red.cache, "ecsw": red.info.get("ecsw"), "srp_ecsw": red.info.get("srp_ecsw"),
                         "hsv": None if red.hsv is None else
                         [float(v) for v in red.hsv[:order + 4]]}
mid = args.ecsw
if mid:
    method = "balanced" if mid in args.balanced else "pod"
    t0 = time.perf_counter()
    red = hub_frame_reduction(plant, mid, method=method, hyper=True, **kw)
    roms[f"{method[:3]}{mid}_ecsw"] = red.rom
    builds[f"{method[:3]}{mid}_ecsw"] = {"wall_s": time.perf_counter() - t0,
                                         "timings": red.timings, "ecsw": red.info.get("ecsw")}
scen = default_scenarios(plant, args.t_final)
# the reduced runs' self-check (each repeated at 4x its substeps) costs 4x a reduced run:
# milliseconds for the linearized / relaxed membrane, minutes for the nonlinear one
out = held_out_comparison(plant, roms, scen, t_final=args.t_final, dt=1.0, cache=args.cache,
                          executor=executor,
                          self_check=None if args.membrane == "nonlinear" else 4)
report = {"mesh_n": args.mesh, "frame": args.frame, "membrane": args.membrane, "dof": plant.ndof, "t_final": args.t_final,
          "t_train": args.t_train, "builds": builds, "scenarios": out["scenarios"],
          "outputs": COMPARED}
Path(args.json).parent.mkdir(parents=True, exist_ok=True)
Path(args.json).write_text(json.dumps(report, indent=1, default=float))
fmt = lambda v, w=8, p=3: f"{v:{w}.{p}f}" if v is not None else f"{'-':>{w}s}"  # noqa: E731
print(f"{'scenario':22s} {'model':12s} {'rates':>8s} {'nut':>8s} {'tips':>8s} {'cost x':>8s}"
      f" {'compared to':>12s}")
for name, e in out["scenarios"].items():
    for lab in roms:
        if lab in e:
            r = e[lab]
            print(f"{name:22s} {lab:12s} {fmt(r['nrmse_rates'])} {fmt(r['nrmse_nutation'])} "
                  f"{fmt(r['nrmse_tips'])} {fmt(r['cost_ratio'], 8, 1)} "
                  f"{r['compared_until_s']:10.0f} s" + ("" if r["complete"] else "  (ended early)"))
    print(f"{name:22s} full: status {e['full_status']} samples {e['samples']} "
          f"wall {e['full_wall_s']:.1f} s")
try:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(out["series"])
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.4 * len(names)), squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        s = out["series"][name]
        ax.plot(s["t"], s["full"][:, 1], "k", lw=1.5, label="full FE")
        for lab in [lb for lb in roms if lb in ("bal12", "pod12") or lb.endswith("_ecsw")]:
            if lab in s:
                n = min(len(s[lab]), len(s["t"]))
                ax.plot(s["t"][:n], s[lab][:n, 1], lw=0.9, label=lab)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("wy (rad/s)")
    axes[-1, 0].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7, ncol=4)
    fig.tight_layout()
    fig.savefig(args.figure, dpi=110)
    print(f"wrote {args.figure}")
except Exception as exc:  # plotting is a convenience
    print(f"no figure: {exc}")
print(f"wrote {args.json}")
