"""Benchmark: empirical gramians of rods5 (22 trajectories of 400 s at step 0.05).

Measured side by side in one run:

* baseline: the same 22 trajectories integrated one after another with
  scipy's ``solve_ivp`` (DOP853, rtol 1e-8, atol 1e-10) on the system's
  numeric ``dynamics`` -- what one writes first;
* sailctrl: ``empirical_gramians`` (RK4 on the CasADi expressions, the
  whole horizon one compiled C function), in one process and in two;
* accuracy of both against a reference (fixed-step DOP853 tableau, 8
  substeps, h = 0.00625 s): relative Frobenius error of W_c and W_o.

Run: ``python benchmarks/gramians.py`` (prints a table, writes
``benchmarks/results/gramians.json``).
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import shutil
import tempfile
import time
from pathlib import Path
import os

import numpy as np
from scipy.integrate import solve_ivp

import sailctrl
from sailctrl.gramians import impulse_state

T_FINAL, DT, MAG = 400.0, 0.05, 0.4


def baseline(plant, dt_q=DT):
    """Gramians from solve_ivp trajectories, written out plainly (the trapezoid rule on the
    quadrature grid ``dt_q`` sailctrl used: since session 27 it samples rods5 at DT / 6,
    its ``DT rho(A) = 0.53``)."""
    n = plant.nstates
    t_eval = np.arange(int(round(T_FINAL / dt_q)) + 1) * dt_q
    w = np.full(t_eval.size, dt_q)
    w[0] = w[-1] = dt_q / 2
    f = lambda t, x: plant.dynamics(t, x, [0.0])  # noqa: E731
    wc = np.zeros((n, n))
    for sign in (1, -1):
        x0 = impulse_state(plant, [sign * MAG])
        X = solve_ivp(f, (0, T_FINAL), x0, method="DOP853", t_eval=t_eval, rtol=1e-8,
                      atol=1e-10).y
        wc += (X * w) @ X.T / (2 * MAG**2)
    wo = np.zeros((n, n))
    for sign in (1, -1):
        Y = []
        for j in range(n):
            x0 = np.zeros(n)
            x0[j] = sign * MAG
            X = solve_ivp(f, (0, T_FINAL), x0, method="DOP853", t_eval=t_eval, rtol=1e-8,
                          atol=1e-10).y
            Y.append(np.array([plant.output(0, X[:, i], [0.0])[0] for i in range(X.shape[1])]))
        Y = np.array(Y)
        wo += (Y * w) @ Y.T / (2 * MAG**2)
    return wc, wo


def rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def main():
    plant = sailctrl.load_model("rods5")
    kw = dict(t_final=T_FINAL, dt=DT, magnitudes=[MAG], progress=False)
    cache = Path(tempfile.mkdtemp(prefix="sailctrl-bench-"))
    os.environ["SAILCTRL_CACHE"] = str(cache)

    t0 = time.perf_counter()
    g_ref = sailctrl.empirical_gramians(plant, integrator=sailctrl.CasadiRK(substeps=8),
                                        executor="serial", **kw)
    t_ref = time.perf_counter() - t0

    t0 = time.perf_counter()
    g1 = sailctrl.empirical_gramians(plant, executor="serial", **kw)   # includes gcc compile
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    g1 = sailctrl.empirical_gramians(plant, executor="serial", **kw)
    t_serial = time.perf_counter() - t0
    with cf.ProcessPoolExecutor(1) as pool:
        pool.submit(int).result()          # start the worker before timing
        t0 = time.perf_counter()
        sailctrl.empirical_gramians(plant, executor=pool, **kw)
        t_p1 = time.perf_counter() - t0
    with cf.ProcessPoolExecutor(2) as pool:
        list(pool.map(int, range(2)))
        t0 = time.perf_counter()
        g2 = sailctrl.empirical_gramians(plant, executor=pool, **kw)
        t_p2 = time.perf_counter() - t0
    assert np.array_equal(g1.wc, g2.wc) and np.array_equal(g1.wo, g2.wo)

    t0 = time.perf_counter()
    wc_b, wo_b = baseline(plant, g1.options["quadrature_dt"])
    t_base = time.perf_counter() - t0
    shutil.rmtree(cache, ignore_errors=True)

    runs = g1.options["runs"]
    res = {
        "trajectories": runs, "t_final": T_FINAL, "dt": DT,
        "substeps": g1.options["substeps"], "quadrature_dt": g1.options["quadrature_dt"],
        "baseline_solve_ivp_s": t_base, "baseline_per_trajectory_s": t_base / runs,
        "sailctrl_first_call_incl_compile_s": t_first,
        "sailctrl_serial_s": t_serial, "sailctrl_per_trajectory_ms": 1e3 * t_serial / runs,
        "sailctrl_1_process_s": t_p1, "sailctrl_2_processes_s": t_p2,
        "speedup_vs_baseline": t_base / t_serial,
        "speedup_2_vs_1_process": t_p1 / t_p2,
        "error_wc_sailctrl": rel(g1.wc, g_ref.wc), "error_wo_sailctrl": rel(g1.wo, g_ref.wo),
        "error_wc_baseline": rel(wc_b, g_ref.wc), "error_wo_baseline": rel(wo_b, g_ref.wo),
        "reference_s": t_ref,
    }
    print(f"rods5 empirical gramians: {runs} trajectories of {T_FINAL:g} s at dt = {DT} "
          f"(quadrature at {g1.options['quadrature_dt']:.4g} s)")
    print(f"  baseline solve_ivp DOP853 (rtol 1e-8), one after another: {t_base:8.2f} s "
          f"({t_base / runs:.3f} s per trajectory)")
    print(f"  sailctrl, 1 process (compiled 8th-order RK, {res['substeps']} substeps):  {t_serial:8.3f} s "
          f"({1e3 * t_serial / runs:.2f} ms per trajectory); first call with gcc: {t_first:.2f} s")
    print(f"  speedup vs baseline: {res['speedup_vs_baseline']:.0f}x")
    print(f"  process pool 1 worker: {t_p1:.3f} s, 2 workers: {t_p2:.3f} s "
          f"(speedup {res['speedup_2_vs_1_process']:.2f}x)")
    print(f"  error vs reference  W_c: sailctrl {res['error_wc_sailctrl']:.2e}, "
          f"baseline {res['error_wc_baseline']:.2e};  W_o: sailctrl {res['error_wo_sailctrl']:.2e}, "
          f"baseline {res['error_wo_baseline']:.2e}")
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    (out / "gramians.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
