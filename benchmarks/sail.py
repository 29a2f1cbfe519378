"""Benchmark: wall time of the full-order IKAROS-class sail and where it goes.

Loads ``models/ikaros.toml`` (default mesh unless ``--n``), simulates
``--t-final`` seconds (default 2000 s, the seed's horizon) from
``initial_state(nutation_deg=--nutation)`` with the energy-momentum
integrator on one core, and prints/writes (``benchmarks/results/sail.json``):
DOF, build + equilibrium time, simulation wall time, Newton iterations per
step, step cuts and damped-Newton fallbacks, conservation errors, the time to
build or load the compiled kernels, the speed ratios of the implementations over
``--baseline-t`` s measured in the same run (NumPy kernels + SuperLU, + the compiled
block LU, + the compiled membrane kernel), and a cProfile summary of the functions the
time goes to (``--profile``).

Target (issue 4): default mesh >= 1500 DOF, 2000 s in < 60 s on one core.

Run: ``OMP_NUM_THREADS=1 python benchmarks/sail.py [--t-final 2000] [--n 7] [--profile]``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import time
from pathlib import Path

import numpy as np

import sailctrl
from _results import write_result


def baselines(plant, x0, t):
    """Wall time of ``t`` s with each implementation, measured in this run: NumPy element
    kernels + SuperLU (the implementation before the compiled kernels), + the compiled block
    LU, + the compiled membrane kernel (the default); ratios to the first."""
    mem = plant.structure.group("membrane")
    rows = {}
    for name, solver, compiled in (("numpy kernels + SuperLU", "superlu", False),
                                   ("numpy kernels + block LU", "block", False),
                                   ("compiled kernel + block LU (default)", "block", True)):
        plant.integrator_options["linear_solver"] = solver
        plant._integrator = None
        mem.compiled = compiled
        t0 = time.perf_counter()
        plant.simulate_emm(x0, t, dt=plant.integrator.max_step)
        rows[name] = {"wall_s": time.perf_counter() - t0,
                      "factorizations": plant.integrator.stats.get("factorizations", 0)}
    plant.integrator_options.pop("linear_solver")
    plant._integrator = None
    mem.compiled = True
    ref = rows["numpy kernels + SuperLU"]["wall_s"]
    for r in rows.values():
        r["speedup"] = ref / r["wall_s"]
    print(json.dumps({"baselines_over_s": t, **rows}, indent=2))
    return {"t_s": t, **rows}


def run(t_final, n=None, nutation=1.0, profile=False, out=None, baseline_t=200.0,
        max_step=None):
    over = {} if n is None else {"mesh.n": n}
    if max_step is not None:
        over["simulation.max_step"] = max_step
    t0 = time.perf_counter()
    plant = sailctrl.load_model("ikaros", **over)
    t_build = time.perf_counter() - t0
    x0 = plant.initial_state(nutation_deg=nutation)
    # compiled kernels (block LU, membrane EMM terms, outputs): built or loaded from the cache
    t0 = time.perf_counter()
    plant.simulate_emm(x0, 2 * plant.integrator.max_step, dt=plant.integrator.max_step)
    plant.outputs(x0)
    t_kernels = time.perf_counter() - t0
    base = baselines(plant, x0, baseline_t) if baseline_t else None
    prof = cProfile.Profile() if profile else None
    t0 = time.perf_counter()
    if prof:
        prof.enable()
    res = sailctrl.simulate(plant, t_final, x0=x0, progress=True)
    if prof:
        prof.disable()
    wall = time.perf_counter() - t0
    E = plant.energy(res.x[::max(1, len(res.t) // 500)])
    L = plant.angular_momentum(res.x[::max(1, len(res.t) // 500)])
    row = {
        "dof": plant.ndof, "nodes": plant.structure.nnodes, "elements": plant.meta["elements"],
        "mesh_n": plant.config["mesh"]["n"], "t_final": t_final, "dt": res.info["dt"],
        "max_step": res.info["max_step"],
        "status": res.status, "message": res.message[:300], "samples": len(res.t),
        "build_and_equilibrium_s": t_build, "equilibrium": plant.meta["equilibrium"],
        "kernels_build_or_load_s": t_kernels, "baselines": base,
        "simulate_wall_s": wall, "wall_per_simulated_s": wall / max(res.t[-1], 1e-9),
        "extrapolated_2000s_wall_s": wall / max(res.t[-1], 1e-9) * 2000.0,
        "newton_per_step": res.info["newton_per_step"],
        "newton_per_sample": res.info["newton_per_sample"], "step_cuts": res.info["step_cuts"],
        "damped_newton_fallbacks": plant.integrator.stats.get("damped", 0),
        "regime_switches": res.info["regime_switches"],
        "energy_rel_drift": float(np.max(np.abs(E - E[0])) / E[0]),
        "angular_momentum_rel_drift": float(np.max(np.linalg.norm(L - L[0], axis=1))
                                            / np.linalg.norm(L[0])),
        "target": "default mesh >= 1500 DOF, 2000 s in < 60 s on one core",
    }
    print(json.dumps({k: v for k, v in row.items() if k != "equilibrium"}, indent=2))
    if prof:
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(12)
        text = s.getvalue()
        print(text)
        row["profile_top"] = text.splitlines()[:40]
    if out:
        write_result(row, out)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=2000.0)
    ap.add_argument("--n", type=int, default=None, help="mesh.n (default: the model file's)")
    ap.add_argument("--nutation", type=float, default=1.0, help="initial nutation, deg")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--baseline-t", type=float, default=200.0,
                    help="s simulated with each implementation for the speed ratios (0: skip)")
    ap.add_argument("--max-step", type=float, default=None,
                    help="energy-momentum step, s (default the model file's: dt = 0.5 s); samples "
                         "stay at dt (0.25: results/sail_max_step025.json)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "sail.json"))
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    run(args.t_final, args.n, args.nutation, args.profile, args.out, args.baseline_t,
        args.max_step)


if __name__ == "__main__":
    main()
