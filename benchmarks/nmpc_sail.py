"""Benchmark: nonlinear MPC on the reduced sail, solve time per control step, side by side (issue 6).

The problem of ``controllers/attitude_mpc_sail_vz_nmpc.toml``: 10 deg re-pointing of the
angular momentum of the V-tether sail, nonlinear MPC on its 12-shape reduced model (37 states,
horizon 20 at dt = 2 s, 4 ROS2 substeps per stage since session 13 (RK4 before), soft tip bound
0.5 m).  Variants:

1. ``rti_compiled`` -- the file as shipped: :class:`~sailctrl.control.nmpc_rti.RealTimeIterationMPC`
   (one Gauss-Newton step per sample, condensed QP by DAQP), stage functions compiled (gcc -O3);
2. ``rti_casadi`` -- the same on CasADi's virtual machine (``compiled = false``);
3. ``ipopt`` -- the same NLP (:class:`~sailctrl.control.nmpc.NonlinearMPC`, multiple shooting,
   the same cost and soft bounds, RK4 stages: its only integrator) through CasADi with IPOPT
   (L-BFGS Hessian: the
   exact one of the 37-state RK4 stages is out of reach, see nmpc.py), solved at
   ``--ipopt-samples`` states taken from the ``rti_compiled`` run (default 1: one solve took
   7.5 minutes), warm-started from the RTI plan of that sample, ``--ipopt-max-iter`` iterations
   at most (``--ipopt-cold`` also solves from IPOPT's own cold guess, the torque-free roll-out).

Variants 1 and 2 run closed loop against the coarse FE sail for ``--t-final`` seconds; their
times are whole controller steps (estimator, linearization, condensing, QP).  IPOPT's times are
the solver call only.  Reported: median / max per step, the ratio to IPOPT's median measured in
the same run (target: compiled < 20 ms median, >= 5x faster than IPOPT), and how far IPOPT's
first torque lands from the RTI's at the same state.

Run: ``OMP_NUM_THREADS=1 python benchmarks/nmpc_sail.py [--t-final 200] [--ipopt-samples 1]``;
writes ``benchmarks/results/nmpc_sail.json``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import sailctrl
from _results import write_result
from sailctrl.control import Actuators, run_closed_loop
from sailctrl.control.design import build_controller, load_controller, resolve_design_model

FILE = "attitude_mpc_sail_vz_nmpc"


def _closed_loop(cfg, plant, design, t_final):
    ctrl = build_controller(cfg, design)
    states, plans, state_from = [], [], ctrl.state_from

    def recording(y):                  # the states the controller plans from, and its plans
        x = state_from(y)
        states.append(x.copy())
        return x
    ctrl.state_from = recording
    step = ctrl.step

    def recording_step(t, y):
        u = step(t, y)
        plans.append((ctrl._X.copy(), ctrl._U.copy()))
        return u
    ctrl.step = recording_step
    b = cfg["bounds"]
    t0 = time.perf_counter()
    res = run_closed_loop(plant, ctrl, t_final, x0=plant.initial_state(nutation_deg=0.0),
                          actuators=Actuators(torque_max=b["torque_max"]),
                          target_axis=b["target_axis"],
                          pointing_tol_deg=cfg["metrics"]["pointing_tol_deg"])
    wall = time.perf_counter() - t0
    return ctrl, res, states, plans, wall


def run(t_final=200.0, ipopt_samples=1, ipopt_max_iter=200, ipopt_cold=False, out=None):
    cfg = load_controller(FILE)
    plant = sailctrl.load_model(cfg["plant"]["model"], **cfg["plant"]["overrides"])
    design = resolve_design_model(cfg, plant)
    rows, runs = {}, {}
    for name, compiled in (("rti_compiled", True), ("rti_casadi", False)):
        c = load_controller(FILE, **{"mpc.compiled": compiled})
        ctrl, res, states, plans, wall = _closed_loop(c, plant, design, t_final)
        info = ctrl.info()
        runs[name] = (res, states, plans)
        rows[name] = {k: info[k] for k in (
            "solve_time_ms_median", "solve_time_ms_max", "solve_time_ms_max_after_first",
            "solve_time_ms_first_sample", "function_time_ms_median", "qp_time_ms_median",
            "qp_iterations_median", "compile_time_s", "fallbacks", "statuses", "max_slack")}
        rows[name]["closed_loop_wall_s"] = wall
        rows[name]["pointing_momentum_final_error_deg"] = res.metrics[
            "pointing_momentum_final_error_deg"]
        print(name, {k: rows[name][k] for k in ("solve_time_ms_median", "solve_time_ms_max")},
              flush=True)
    res, states, plans = runs["rti_compiled"]
    # IPOPT on the same NLP at states of the compiled run
    # (NonlinearMPC integrates its stages with RK4 only: the same NLP but for the stage
    # integrator when the file's RTI uses ROS2)
    c = load_controller(FILE, **{"mpc.solver": "ipopt", "mpc.sqp_iterations": 0, "mpc.shooting": "multiple",
                                 "mpc.integrator": "rk4",
                                 "mpc.compiled": False, "mpc.hessian": "limited-memory",
                                 "mpc.max_iter": ipopt_max_iter})
    t0 = time.perf_counter()
    ipopt = build_controller(c, design)
    build_s = time.perf_counter() - t0
    picks = np.linspace(len(states) // 4, len(states) - 1, ipopt_samples).astype(int)
    samples = []
    for k in picks:
        x = states[k]
        Xr, Ur = plans[k]
        for start in (("warm", "cold") if ipopt_cold else ("warm",)):
            w0 = None
            if start == "warm":            # the RTI's plan at this sample (slacks zero)
                w0 = np.concatenate([Xr.ravel(), Ur.ravel(), np.zeros(ipopt._nS)])
            sol, ok, status, ms = ipopt.solve(x, w0)
            u0 = (np.asarray(sol["x"]).reshape(-1)[ipopt._nX:ipopt._nX + 3]
                  if sol is not None else np.full(3, np.nan))
            samples.append({"sample": int(k), "t_s": float(k * cfg["run"]["dt"]),
                            "start": start, "ms": ms, "ok": bool(ok), "status": status,
                            "iterations": ipopt.iterations[-1] if ipopt.iterations else None,
                            "first_torque_minus_rti_Nm": float(np.max(np.abs(u0 - Ur[0])))})
            print("ipopt", samples[-1], flush=True)
    ms = [s["ms"] for s in samples]
    rows["ipopt"] = {"build_s": build_s, "solve_time_ms_median": float(np.median(ms)),
                     "solve_time_ms_max": float(np.max(ms)), "samples": samples,
                     "hessian": "limited-memory", "max_iter": ipopt_max_iter}
    base = rows["ipopt"]["solve_time_ms_median"]
    for r in rows.values():
        r["speedup_median_vs_ipopt"] = base / r["solve_time_ms_median"]
    fast = rows["rti_compiled"]
    report = {"problem": f"controllers/{FILE}.toml", "t_final": t_final,
              "design_states": int(design.nstates), "horizon": cfg["mpc"]["horizon"],
              "substeps": cfg["mpc"]["substeps"], "integrator": cfg["mpc"]["integrator"],
              "targets": {"compiled_median_under_20ms": fast["solve_time_ms_median"] < 20.0,
                          "compiled_median_under_5ms": fast["solve_time_ms_median"] < 5.0,
                          "compiled_5x_faster_than_ipopt": fast["speedup_median_vs_ipopt"] >= 5},
              "variants": rows}
    for name, r in rows.items():
        print(f"{name:14s} median {r['solve_time_ms_median']:10.2f} ms  max "
              f"{r['solve_time_ms_max']:10.2f} ms  x ipopt {r['speedup_median_vs_ipopt']:8.1f}")
    if out:
        write_result(report, out)
    return report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=200.0)
    ap.add_argument("--ipopt-samples", type=int, default=1)
    ap.add_argument("--ipopt-max-iter", type=int, default=200)
    ap.add_argument("--ipopt-cold", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "nmpc_sail.json"))
    a = ap.parse_args(argv)
    run(a.t_final, a.ipopt_samples, a.ipopt_max_iter, a.ipopt_cold, a.out)


if __name__ == "__main__":
    main()
