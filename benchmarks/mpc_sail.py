"""Benchmark: linear MPC solve time on the reduced sail, QP solver and tolerance (issue 6).

The problem of ``controllers/attitude_mpc_sail.toml``: 10 deg re-pointing, linear MPC on the
12-shape film-frame reduced model of the coarse sail (37 states, N = 30 at dt = 2 s, soft tip
bound 0.5 m), run closed loop against the coarse FE sail for ``--t-final`` seconds.  Only the
QP solver differs: the sparse QP by OSQP with its default settings (eps 1e-6, solution
polishing; the reference) and looser tolerances without polishing, and the condensed QP by DAQP
(the sail files' ``qp_solver = "daqp"``).  Reported per variant: median and max solve time,
their ratio to the OSQP reference measured in the same run, median QP iterations, and how far
the applied torques move from the reference's (max |u - u_ref|, N m).  Target (issue 6):
linear MPC under 1 ms median.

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

REFERENCE = "osqp (eps 1e-6, polish)"
VARIANTS = {
    REFERENCE: ("osqp", {}),
    "osqp eps 1e-4, no polish": ("osqp", {"eps_abs": 1e-4, "eps_rel": 1e-4, "polishing": False}),
    "osqp eps 1e-3, no polish": ("osqp", {"eps_abs": 1e-3, "eps_rel": 1e-3, "polishing": False}),
    "daqp (condensed)": ("daqp", {}),
}


def run(t_final=60.0, out=None):
    cfg = load_controller("attitude_mpc_sail")
    plant = sailctrl.load_model(cfg["plant"]["model"], **cfg["plant"]["overrides"])
    design = resolve_design_model(cfg, plant)
    b = cfg["bounds"]
    rows, ref = {}, None
    for name, (solver, settings) in VARIANTS.items():
        cfg["mpc"]["qp_solver"] = solver
        ctrl = build_controller(cfg, design, qp_settings=settings)
        res = run_closed_loop(plant, ctrl, t_final, x0=plant.x_eq,
                              actuators=Actuators(torque_max=b["torque_max"]),
                              target_axis=b["target_axis"])
        info = ctrl.info()
        ref = res.u if ref is None else ref
        rows[name] = {"qp_solver": solver, "settings": settings, "solves": info["solves"],
                      "qp_iterations_median": info["qp_iterations_median"],
                      "statuses": info["statuses"],
                      "solve_time_ms_median": info["solve_time_ms_median"],
                      "solve_time_ms_max": info["solve_time_ms_max"],
                      "max_abs_u_minus_reference_Nm": float(np.nanmax(np.abs(res.u - ref))),
                      "pointing_final_error_deg": res.metrics["pointing_final_error_deg"]}
    base = rows[REFERENCE]["solve_time_ms_median"]
    for r in rows.values():
        r["median_ratio_to_reference"] = r["solve_time_ms_median"] / base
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
