"""Benchmark: linear MPC (OSQP) solve time on the reduced sail vs solver tolerance (issue 6).

The problem of ``controllers/attitude_mpc_sail.toml``: 10 deg re-pointing, linear MPC on the
12-shape hub-frame reduced model of the coarse sail (31 states, N = 30 at dt = 2 s, soft tip
bound 0.5 m), run closed loop against the coarse FE sail for ``--t-final`` seconds.  Only the
OSQP settings differ: the shipped ones (eps 1e-6, solution polishing) against looser tolerances
without polishing.  Reported per variant: median and max solve time, their ratio to the
shipped settings measured in the same run, and how far the applied torques move from the
shipped settings' (max |u - u_ref|, N m).  Target (issue 6): linear MPC under 1 ms median.

Run: ``OMP_NUM_THREADS=1 python benchmarks/mpc_sail.py [--t-final 60]``; writes
``benchmarks/results/mpc_sail.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import sailctrl
from _results import write_result
from sailctrl.control import Actuators, run_closed_loop
from sailctrl.control.design import build_controller, load_controller, resolve_design_model

VARIANTS = {
    "shipped (eps 1e-6, polish)": {},
    "eps 1e-4, no polish": {"eps_abs": 1e-4, "eps_rel": 1e-4, "polishing": False},
    "eps 1e-3, no polish": {"eps_abs": 1e-3, "eps_rel": 1e-3, "polishing": False},
}


def run(t_final=60.0, out=None):
    cfg = load_controller("attitude_mpc_sail")
    plant = sailctrl.load_model(cfg["plant"]["model"], **cfg["plant"]["overrides"])
    design = resolve_design_model(cfg, plant)
    b = cfg["bounds"]
    rows, ref = {}, None
    for name, settings in VARIANTS.items():
        ctrl = build_controller(cfg, design, osqp_settings=settings)
        res = run_closed_loop(plant, ctrl, t_final, x0=plant.x_eq,
                              actuators=Actuators(torque_max=b["torque_max"]),
                              target_axis=b["target_axis"])
        info = ctrl.info()
        ref = res.u if ref is None else ref
        rows[name] = {"settings": settings, "solves": info["solves"],
                      "statuses": info["statuses"],
                      "solve_time_ms_median": info["solve_time_ms_median"],
                      "solve_time_ms_max": info["solve_time_ms_max"],
                      "max_abs_u_minus_shipped_Nm": float(np.nanmax(np.abs(res.u - ref))),
                      "pointing_final_error_deg": res.metrics["pointing_final_error_deg"]}
    base = rows["shipped (eps 1e-6, polish)"]["solve_time_ms_median"]
    for r in rows.values():
        r["median_ratio_to_shipped"] = r["solve_time_ms_median"] / base
        print(json.dumps({k: v for k, v in r.items() if k != "settings"}))
    report = {"problem": "controllers/attitude_mpc_sail.toml", "t_final": t_final,
              "design_states": int(design.nstates), "horizon": cfg["mpc"]["horizon"],
              "target": "linear MPC < 1 ms median", "variants": rows}
    if out:
        write_result(report, out)
    return report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=60.0)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "mpc_sail.json"))
    a = ap.parse_args(argv)
    run(a.t_final, a.out)


if __name__ == "__main__":
    main()
