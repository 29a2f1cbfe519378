"""The seed's Fig. 13: POD (empirical eigenvectors) of the square membrane, full vs 1/2 vs 1/4 modes.

Yamazaki & Miyazaki (2010), Sec. 4.2.2: a 1 m x 1 m membrane, 10 x 10 mesh,
one edge fixed; node A (a free corner) displaced 0.5 mm in x and y, then
released; the horizontal displacement of node B (the other free corner)
over 0.1 s, full model vs reduced models with half and a quarter of the
POD modes.

Here: the full model is integrated by the energy-momentum method; its
configuration snapshots (deviations of the nodal positions from the flat
reference, every sample) give the POD basis (242 configuration modes);
the reduced models keep 121 (half) and 60 (a quarter) of them, projected
by the Lagrangian Galerkin projection (q = q_eq + Phi r) and integrated
(a) by the reduced energy-momentum step (energy-consistent) and
(b) by fixed-step Runge-Kutta (DOP853, the seed's choice for reduced models),
which is tried on a shorter window first (``--rk-window``) because the
explicit scheme must resolve the in-plane waves the basis keeps.

Run:  python examples/membrane10_pod.py [--out DIR]   (default out/membrane10_pod)
Writes DIR/membrane10_pod.png, DIR/membrane10_pod.json (and the same under
docs/ with --docs).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # small dense algebra: threads only contend

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import sailctrl  # noqa: E402
from sailctrl.pipeline import nrmse  # noqa: E402
from sailctrl.reduction import configuration_pod, reduced_energy_momentum  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _nr(y, y_ref):
    return float(np.atleast_1d(nrmse(y, y_ref))[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(Path("out") / "membrane10_pod"))
    ap.add_argument("--t-final", type=float, default=0.1)
    ap.add_argument("--dt", type=float, default=1e-4, help="sample step (EMM sub-steps to 2e-5 s)")
    ap.add_argument("--rk-window", type=float, default=0.01,
                    help="horizon of the Runge-Kutta runs (s); 0 skips them")
    ap.add_argument("--docs", action="store_true", help="also write docs/figures, docs/results")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    plant = sailctrl.load_model("membrane10")
    nq = plant.ndof
    A, B = plant.meta["node_A"], plant.meta["node_B"]
    x0 = plant.meta["x0_excited"]
    T, dt = args.t_final, args.dt
    report = {"model": "membrane10", "states": plant.nstates, "configuration_dofs": nq,
              "node_A": int(A), "node_B": int(B), "t_final": T, "dt_sample": dt,
              "emm_max_step": plant.integrator.max_step, "output": "xB (horizontal displacement "
              "of node B, m)", "runs": {}}

    t0 = time.perf_counter()
    full = sailctrl.simulate(plant, T, dt=dt, x0=x0)
    t_full = time.perf_counter() - t0
    if not full.success:
        raise SystemExit(f"full model failed: {full.message}")
    yB = full.output("xB")
    E_full = plant.energy(full.x)
    report["runs"]["full"] = {"method": "energy-momentum", "wall_time_s": t_full,
                              "energy_drift_rel": float(np.max(np.abs(E_full - E_full[0])) / E_full[0]),
                              "xB_range_m": [float(yB.min()), float(yB.max())]}
    print(f"full EMM: {t_full:.1f} s, xB in [{yB.min():.3g}, {yB.max():.3g}] m")

    Phi_all, sv = configuration_pod(plant, full.x)
    frac = np.cumsum(sv ** 2) / np.sum(sv ** 2)
    report["pod"] = {"snapshots": int(full.x.shape[0]), "centered": False,
                     "modes_available": int(Phi_all.shape[1]),
                     "energy_captured": {str(k): float(frac[k - 1]) for k in (5, 10, 30, 60, 121)}}
    curves = {}
    for label, k in (("half", nq // 2), ("quarter", nq // 4)):
        remm = reduced_energy_momentum(plant, Phi_all[:, :k])
        z0 = remm.reduce_state(x0)
        t0 = time.perf_counter()
        res = sailctrl.simulate(remm, T, dt=dt, x0=z0)
        w = time.perf_counter() - t0
        n = len(res.t)
        E = remm.energy(res.x)
        entry = {"modes": k, "reduced_states": 2 * k, "method": "reduced energy-momentum",
                 "status": "ok" if res.success else res.message, "samples": n,
                 "wall_time_s": w, "cost_ratio_vs_full": w / t_full,
                 "nrmse_xB": _nr(res.output("xB"), yB[:n]),
                 "energy_initial_J": float(E[0]), "energy_full_initial_J": float(E_full[0]),
                 "energy_drift_rel": float(np.max(np.abs(E - E[0])) / E[0]),
                 "newton_per_sample": float(np.mean(res.info["newton_iterations"])),
                 "step_cuts": int(res.info["step_cuts"])}
        curves[f"{k} POD modes ({label}), reduced EMM"] = (res.t, res.output("xB"))
        print(f"{label}: {k} modes, reduced EMM {w:.1f} s (x{w / t_full:.2f}), "
              f"NRMSE {100 * entry['nrmse_xB']:.2f} %, energy drift {entry['energy_drift_rel']:.2e}")
        if args.rk_window > 0:
            Tr = min(args.rk_window, T)
            t0 = time.perf_counter()
            rk = sailctrl.simulate(remm.rk_model, Tr, dt=dt, x0=z0)
            wr = time.perf_counter() - t0
            nr = len(rk.t)
            # full-model EMM wall time over the same window, for the cost ratio
            t_full_win = t_full * Tr / T
            entry["runge_kutta"] = {
                "method": rk.info.get("method"), "substeps_per_sample": rk.info.get("substeps"),
                "t_final": Tr, "status": "ok" if rk.success else rk.message, "samples": nr,
                "wall_time_s": wr, "cost_ratio_vs_full_same_window": wr / t_full_win,
                "nrmse_xB_window": _nr(rk.output("xB"), yB[:nr]),
                "nrmse_xB_window_reduced_emm": _nr(res.output("xB")[:nr], yB[:nr])}
            curves[f"{k} POD modes ({label}), Runge-Kutta"] = (rk.t, rk.output("xB"))
            print(f"  RK over {Tr:g} s: {wr:.1f} s, {rk.info.get('substeps')} substeps/sample, "
                  f"status {rk.status}, NRMSE {100 * entry['runge_kutta']['nrmse_xB_window']:.2f} %")
        report["runs"][label] = entry

    _plot(full.t, yB, curves, out / "membrane10_pod.png", report)
    (out / "membrane10_pod.json").write_text(json.dumps(report, indent=2))
    if args.docs:
        (ROOT / "docs" / "figures").mkdir(parents=True, exist_ok=True)
        (ROOT / "docs" / "results").mkdir(parents=True, exist_ok=True)
        _plot(full.t, yB, curves, ROOT / "docs" / "figures" / "membrane10_pod.png", report)
        (ROOT / "docs" / "results" / "membrane10_pod.json").write_text(json.dumps(report, indent=2))
    print(f"wrote {out / 'membrane10_pod.png'} and {out / 'membrane10_pod.json'}")
    return report


def _plot(t, y_full, curves, path, report):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [2, 1]})
    for ax, tmax in zip(axes, (t[-1], report["runs"].get("half", {}).get(
            "runge_kutta", {}).get("t_final", t[-1] / 10))):
        m = t <= tmax + 1e-12
        ax.plot(t[m] * 1e3, y_full[m] * 1e3, "k", lw=2.2, label="full order (EMM, 484 states)")
        styles = ["--", "-s", ":", "-."]
        for i, (label, (tt, yy)) in enumerate(curves.items()):
            mm = tt <= tmax + 1e-12
            st = styles[i % len(styles)]
            kw = dict(marker="s", markevery=max(1, mm.sum() // 12), ms=4, ls="-") if st == "-s" \
                else dict(ls=st)
            ax.plot(tt[mm] * 1e3, yy[mm] * 1e3, lw=1.4, label=label, **kw)
        ax.set_xlabel("time [ms]")
        ax.set_ylabel("horizontal displacement of node B [mm]")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("membrane10: node A displaced 0.5 mm (x, y) and released")
    axes[1].set_title("first %.0f ms (Runge-Kutta window)" % (1e3 * axes[1].get_xlim()[1] / 1e3))
    axes[0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    main()
