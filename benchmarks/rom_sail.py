"""Benchmark: the reduced sail model against the full plant, wall time and accuracy.

Builds the default sail (``models/ikaros.toml``, ``mesh.n`` = ``--n``, default the model
file's), reduces it (film frame, ``--method`` balanced truncation (the default) or POD,
``--order`` shapes (default the model file's), 0.05 N m s training impulses of ``--t-train``
s; full-order runs cached in ``$SAILCTRL_CACHE/runs``), and runs one held-out scenario for
``--t-final`` s on both (default a 0.02 N m x 10 s torque pulse about x, the ``sailctrl run``
scenario; ``--nutation DEG`` instead starts from that nutation).  Reports
(``benchmarks/results/rom_sail.json``): DOF, reduced states, the wall times of both runs and
their ratio (both measured in this process, one after the other; the reduced run's is the
median of ``--repeats`` runs and includes its preparation; the gcc compile of its step is done
before and reported separately), hub-rate / nutation / tip NRMSE, the build time, and the
microseconds per right-hand-side evaluation of the reduced model in CasADi's virtual machine
(and, with ``--c``, of the exported C model, gcc -O2, after checking it against Python).

Target (issue 5): >= 1000x on the default mesh, hub-rate NRMSE <= 2 % at the default order.

Run: ``OMP_NUM_THREADS=1 python benchmarks/rom_sail.py [--n 7] [--order 6] [--t-final 2000]
[--method pod] [--rk4-target 2.5] [--membrane linear|relaxed|nonlinear] [--truth-dt 0.25] [--c]
[--out FILE]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import sailctrl
from _results import write_result
from sailctrl.compile import cache_dir
from sailctrl.reduction.hub_pipeline import held_out_comparison, hub_frame_reduction

ap = argparse.ArgumentParser()
ap.add_argument("--n", type=int, default=None, help="mesh.n (default: the model file's)")
ap.add_argument("--order", type=int, default=None,
                help="flexible shapes (default: the model file's reduction.order, 6)")
ap.add_argument("--method", choices=("balanced", "pod"), default="balanced",
                help="reduction (default: balanced truncation, the library's default)")
ap.add_argument("--t-train", type=float, default=120.0)
ap.add_argument("--t-final", type=float, default=2000.0)
ap.add_argument("--torque", type=float, default=0.02, help="pulse torque, N m (10-20 s)")
ap.add_argument("--nutation", type=float, default=None, help="initial nutation (deg) instead")
ap.add_argument("--rk4-target", type=float, default=None,
                help="RK4 bound on h rho(A) per substep (default the model's, 1.5; 2.5 takes 2 "
                     "substeps instead of 3 on the default sail: 88 %% of RK4's stability limit)")
ap.add_argument("--membrane", choices=("linear", "relaxed", "nonlinear"), default=None,
                help="the model file's reduction.membrane (default: the file's)")
ap.add_argument("--truth-dt", type=float, default=None,
                help="run the full plant of the comparison at this energy-momentum step (s; "
                     "default the model file's, 0.5; 0.25 is converged to 0.35-0.8 %% on the "
                     "default sail) - the reduction is built from the default plant either way")
ap.add_argument("--c", action="store_true",
                help="also export the C model, check it against Python and time one right-hand "
                     "side of the compiled library (gcc -O2, portable; a few minutes of gcc)")
ap.add_argument("--repeats", type=int, default=7,
                help="reduced runs timed (the median is reported; one run takes ~20-60 ms and "
                     "varies by tens of per cent)")
ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "rom_sail.json"))
args = ap.parse_args()

over = {} if args.n is None else {"mesh.n": args.n}
if args.membrane:
    over["reduction.membrane"] = args.membrane
plant = sailctrl.load_model("ikaros", **over)
cache = str(cache_dir() / "runs")
t0 = time.perf_counter()
red = hub_frame_reduction(plant, args.order, method=args.method, t_train=args.t_train,
                          magnitude=0.05, cache=cache, progress=True)
build = time.perf_counter() - t0
rom = red.rom
if args.rk4_target is not None:
    from sailctrl.integrate_batch import CasadiRK
    rom.integrator_hint = CasadiRK("rk4", target=args.rk4_target)
if args.nutation is None:
    sc = {"name": "pulse_x", "type": "pulse", "axis": 0, "torque": args.torque, "t_on": 10.0,
          "t_off": 20.0}
else:
    sc = {"name": "nutation", "type": "nutation", "deg": args.nutation}
# a first reduced run compiles its step (gcc, cached on disk): time it apart
t0 = time.perf_counter()
sailctrl.simulate(rom, 10.0, dt=1.0, x0=rom.z_eq)
first = time.perf_counter() - t0
# both runs in this process, one after the other (no run cache: the ratio is of runs
# measured under the same load)
truth = plant if args.truth_dt is None else sailctrl.load_model(
    "ikaros", **{**over, "simulation.dt": args.truth_dt})
cmp = held_out_comparison(truth, {"rom": rom}, [sc], t_final=args.t_final, dt=1.0, cache=None,
                          repeats=args.repeats)
e = cmp["scenarios"][sc["name"]]
r = e["rom"]
z = rom.z_eq.copy()
u = np.zeros(rom.ninputs)
n_eval = 2000
t0 = time.perf_counter()
for _ in range(n_eval):
    rom.f(z, u)
us = 1e6 * (time.perf_counter() - t0) / n_eval
c_info = None
if args.c:
    import tempfile
    from sailctrl.export.codegen import check_c, export_c
    from sailctrl.run_job import rhs_microseconds
    cdir = Path(tempfile.mkdtemp(prefix="rom-c-"))
    t0 = time.perf_counter()
    export_c(rom, cdir)
    c_err = check_c(cdir, rom)
    c_info = {"max_abs_c_minus_python": c_err, "rhs_us": rhs_microseconds(cdir, rom),
              "export_and_check_s": time.perf_counter() - t0}
result = {"dof": plant.ndof, "mesh_n": plant.config["mesh"]["n"], "order": rom.k,
          "method": args.method,
          "reduced_states": rom.nstates, "scenario": sc, "t_final": args.t_final,
          "truth_dt_s": truth.integrator_options["max_step"],
          "full_wall_s": e["full_wall_s"], "reduced_wall_s": r["wall_s"],
          "reduced_wall_s_min": r["wall_s_min"], "reduced_repeats": r["repeats"],
          "ratio_full_over_reduced": r["cost_ratio"], "first_reduced_run_s": first,
          "nrmse": r["nrmse"], "nrmse_rates": r["nrmse_rates"], "complete": r["complete"],
          "build_s": build, "build_timings": red.timings, "cache": red.cache,
          "rhs_us_vm": us, "rhs_instructions": rom.f.n_instructions(),
          "reduced_substeps": r.get("substeps"),
          "substep_retries": r.get("substep_retries"),
          "rk4_target": getattr(rom.integrator_hint, "target", None),
          "membrane": plant.config["reduction"].get("membrane", "linear"),
          "ecsw": red.info.get("ecsw"), "c_export": c_info}
print(f"{plant.ndof} DOF -> {rom.nstates} states; full {e['full_wall_s']:.1f} s, reduced "
      f"{r['wall_s']:.3f} s: {r['cost_ratio']:.0f}x; hub-rate NRMSE {100 * r['nrmse_rates']:.2f} %")
write_result(result, args.out)
