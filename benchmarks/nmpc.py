"""Benchmark: solve time per control step of the nonlinear MPC, side by side (issue 6).

The SAME problem for every variant: ``controllers/attitude_mpc_rigid_nmpc.toml``
(10 deg spin-axis re-pointing of the rigid model ``rigid_sail``, horizon 20 at
dt = 2 s, its weights and bounds), run closed loop for 200 s against the
rigid plant.  Only the solver keys differ:

1. ``ipopt``          CasADi + IPOPT, exact Hessian, to convergence (the baseline; the file as shipped)
2. ``rti``            real-time iteration: sqpmethod + qrqp, Gauss-Newton Hessian,
                      one full SQP step per sample, primal and dual warm start
                      shifted by one stage; CasADi's virtual machine (SX)
3. ``rti_compiled``   the same, with the NLP functions generated as C and compiled
                      (gcc -O2; ``controllers/attitude_mpc_rigid_nmpc_rti.toml``)

4. ``rti_daqp``, ``rti_daqp_compiled``  the real-time iteration of
                      :class:`~sailctrl.control.nmpc_rti.RealTimeIterationMPC` (``solver =
                      "rti"``: Gauss-Newton step, condensed QP by DAQP, midpoint
                      sensitivities, multiple shooting), on the virtual machine and compiled
                      (``benchmarks/nmpc_sail.py`` runs it on the reduced sail)

and, for context, ``ipopt_compiled`` (IPOPT on the compiled functions),
``sqp_compiled`` (sqpmethod iterated to convergence, compiled),
``rti_exact_compiled`` (RTI with the exact Hessian) and the linear MPC
(OSQP) on the same manoeuvre at the same horizon.

The variants run interleaved (round-robin, ``--repeats`` rounds) so load from
other processes hits them alike; the per-step times of all rounds are pooled.
"Solve" is the solver call only (what ``summary.json`` reports); "step" is the
whole ``controller.step`` (shift of the warm start, Python overhead).  The
first sample of a run is a cold start (no previous plan): the max is reported
with and without it.  Compile times are measured in a fresh cache directory.

Run: ``OMP_NUM_THREADS=1 python benchmarks/nmpc.py [--repeats 3]``; writes
``benchmarks/results/nmpc.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import write_result

ROOT = Path(__file__).resolve().parent.parent
BASE = ROOT / "controllers" / "attitude_mpc_rigid_nmpc.toml"
RTI_FILE = ROOT / "controllers" / "attitude_mpc_rigid_nmpc_rti.toml"

RTI = {"mpc.solver": "sqpmethod", "mpc.qpsol": "qrqp", "mpc.hessian": "gauss-newton",
       "mpc.sqp_iterations": 1}
VARIANTS = {
    "ipopt": {},
    "rti": {**RTI, "mpc.compiled": False},
    "rti_compiled": {**RTI, "mpc.compiled": True},
    "ipopt_compiled": {"mpc.compiled": True},
    "sqp_compiled": {**RTI, "mpc.sqp_iterations": 0, "mpc.compiled": True},
    "rti_exact_compiled": {**RTI, "mpc.hessian": "exact", "mpc.compiled": True},
    "rti_daqp": {"mpc.solver": "rti", "mpc.compiled": False},
    "rti_daqp_compiled": {"mpc.solver": "rti", "mpc.compiled": True},
}
REQUIRED = ("ipopt", "rti", "rti_compiled")
SOLVER_KEYS = ("solver", "qpsol", "compiled", "hessian", "sqp_iterations", "max_iter",
               "shooting", "sensitivities", "initial_iterations")


def _problem(cfg):
    """The problem a controller file poses (everything except the solver keys)."""
    c = {k: v for k, v in cfg.items() if k not in ("name", "description", "_source")}
    c["mpc"] = {k: v for k, v in cfg["mpc"].items() if k not in SOLVER_KEYS}
    return c


def _timed(ctrl):
    """Wrap ``ctrl.step`` to time the whole step (not only the solver call)."""
    times, step = [], ctrl.step

    def timed_step(t, y):
        t0 = time.perf_counter()
        u = step(t, y)
        times.append(1e3 * (time.perf_counter() - t0))
        return u
    ctrl.step = timed_step
    return times


def _stats(a):
    a = np.asarray(a, float)
    return {"median": float(np.median(a)), "max": float(np.max(a)),
            "p95": float(np.percentile(a, 95)), "mean": float(np.mean(a))}


def run(repeats=3, out=None, fresh_cache=True):
    if fresh_cache:
        os.environ["SAILCTRL_CACHE"] = tempfile.mkdtemp(prefix="sailctrl-nmpc-bench-")
    import casadi as ca

    import sailctrl
    from sailctrl.control import LinearMPC, run_closed_loop
    from sailctrl.control.design import build_controller, load_controller

    base = load_controller(BASE)
    if _problem(load_controller(RTI_FILE)) != _problem(base):
        raise SystemExit(f"{RTI_FILE.name} does not pose the problem of {BASE.name}")
    plant = sailctrl.load_model(base["plant"]["model"])
    design_model = sailctrl.load_model(base["design"]["model"])
    x0 = plant.initial_state(nutation_deg=base["plant"]["nutation_deg"])
    b = base["bounds"]
    t_final, dt, N = base["run"]["t_final"], base["run"]["dt"], base["mpc"]["horizon"]

    builders, build_info = {}, {}
    for name, ov in VARIANTS.items():
        cfg = load_controller(BASE, **ov)
        assert _problem(cfg) == _problem(base)
        builders[name] = (lambda cfg=cfg: build_controller(cfg, design_model))
        t0 = time.perf_counter()
        c = builders[name]()      # the first build compiles (fresh cache): its time is reported
        build_info[name] = {"build_s": time.perf_counter() - t0,
                            "compile_time_s": getattr(c, "compile_time_s", 0.0),
                            "settings": {k: cfg["mpc"][k] for k in SOLVER_KEYS}}
        print(f"built {name}: {build_info[name]['build_s']:.1f} s", flush=True)
    m = base["mpc"]
    builders["linear_mpc"] = lambda: LinearMPC.design(
        design_model, dt, horizon=N, target_axis=b["target_axis"], torque_max=b["torque_max"],
        q_pointing=m["q_pointing"], q_rate=m["q_rate"], r=m["r"],
        terminal_weight=m["terminal_weight"], tip_deflection_max=b["tip_deflection_max"],
        slack_weight=m["slack_weight"], q_states=m["q_states"], soft=m["soft"])
    build_info["linear_mpc"] = {"settings": {"solver": "osqp", "horizon": N}}

    pooled = {k: {"solve": [], "solve_warm": [], "step": [], "first": []} for k in builders}
    runs = {}
    for rep in range(repeats):
        for name, build in builders.items():
            ctrl = build()
            steps = _timed(ctrl)
            res = run_closed_loop(plant, ctrl, t_final, x0=x0, target_axis=b["target_axis"],
                                  actuators=sailctrl.control.Actuators(
                                      torque_max=b["torque_max"]),
                                  pointing_tol_deg=base["metrics"]["pointing_tol_deg"])
            solve = list(ctrl.solve_times_ms)
            p = pooled[name]
            p["solve"] += solve
            p["solve_warm"] += solve[1:]
            p["first"].append(solve[0])
            p["step"] += steps
            info, met = res.controller_info, res.metrics
            runs[name] = {
                "settling_time_s": met.get("pointing_settling_time_s"),
                "final_error_deg": met.get("pointing_final_error_deg"),
                "torque_impulse_Nms": met.get("torque_impulse_Nms"),
                "torque_max_used": met.get("torque_max_used"),
                "status": res.status,
                "statuses": info.get("statuses"), "fallbacks": info.get("fallbacks"),
                "iterations_median": info.get("iterations_median"),
                "u": res.u,
            }
            print(f"round {rep + 1}/{repeats} {name:20s} solve median "
                  f"{np.median(solve):7.3f} ms  max {np.max(solve):7.3f} ms", flush=True)

    ref = runs["ipopt"]["u"]
    rows = {}
    for name in builders:
        p = pooled[name]
        s, sw, st = _stats(p["solve"]), _stats(p["solve_warm"]), _stats(p["step"])
        r = {k: v for k, v in runs[name].items() if k != "u"}
        u = runs[name]["u"]
        r["max_torque_difference_vs_ipopt_Nm"] = (float(np.max(np.abs(u - ref)))
                                                   if u.shape == ref.shape else None)
        rows[name] = {
            **build_info[name],
            "solve_time_ms_median": s["median"], "solve_time_ms_max": s["max"],
            "solve_time_ms_p95": s["p95"],
            "solve_time_ms_max_after_first": sw["max"],
            "solve_time_ms_first_sample": float(np.median(p["first"])),
            "step_time_ms_median": st["median"], "step_time_ms_max": st["max"],
            "samples": len(p["solve"]),
            "closed_loop": r,
        }
    b0 = rows["ipopt"]
    for name, row in rows.items():
        row["speedup_median_vs_ipopt"] = b0["solve_time_ms_median"] / row["solve_time_ms_median"]
        row["speedup_max_vs_ipopt"] = b0["solve_time_ms_max"] / row["solve_time_ms_max"]
    fast = rows["rti_compiled"]
    result = {
        "problem": {"controller_file": str(BASE.relative_to(ROOT)),
                    "fast_controller_file": str(RTI_FILE.relative_to(ROOT)),
                    "model": base["design"]["model"], "horizon": N, "dt": dt,
                    "t_final": t_final, "torque_max": b["torque_max"],
                    "target_axis": b["target_axis"], "repeats": repeats},
        "targets": {
            "compiled_nmpc_median_under_20ms": fast["solve_time_ms_median"] < 20.0,
            "compiled_nmpc_median_under_5ms": fast["solve_time_ms_median"] < 5.0,
            "compiled_nmpc_5x_faster_than_ipopt": fast["speedup_median_vs_ipopt"] >= 5.0,
            "linear_mpc_median_under_1ms": rows["linear_mpc"]["solve_time_ms_median"] < 1.0,
        },
        "variants": rows,
        "machine": {"python": platform.python_version(), "casadi": ca.__version__,
                    "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "load_average_end": os.getloadavg(),
                    "omp_num_threads": os.environ.get("OMP_NUM_THREADS")},
    }
    print(f"\n{'variant':20s} {'median':>8s} {'max':>8s} {'max>1st':>8s} {'x ipopt':>8s} "
          f"{'settle s':>8s} {'final deg':>10s}")
    for name, row in rows.items():
        cl = row["closed_loop"]
        print(f"{name:20s} {row['solve_time_ms_median']:8.3f} {row['solve_time_ms_max']:8.3f} "
              f"{row['solve_time_ms_max_after_first']:8.3f} "
              f"{row['speedup_median_vs_ipopt']:8.1f} {cl['settling_time_s'] or float('nan'):8.1f} "
              f"{cl['final_error_deg']:10.2e}")
    print(json.dumps(result["targets"], indent=1))
    if out:
        write_result(result, out)
    return result


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "nmpc.json"))
    ap.add_argument("--keep-cache", action="store_true",
                    help="use the normal compile cache (compile times then show cache hits)")
    a = ap.parse_args()
    run(a.repeats, a.out, fresh_cache=not a.keep_cache)
