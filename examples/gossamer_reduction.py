"""The seed's Figs. 10 and 11: empirical balanced truncation of the 2-D gossamer lattice.

Yamazaki & Miyazaki (2010), Sec. 4.1.5: a rigid hub with a lattice of rods
(case 1: rigid + truss + cable elements; case 2: rigid + truss only); an
impulsive torque on the hub at t = 0; the velocity of node 8 over 0.5 s,
full model (energy-momentum) vs reduced models (Runge-Kutta).  The seed:
case 1 "begins to diverge when the total number of modes is reduced by
3/4"; case 2 "even if the total number of modes is reduced by 9/10, it is
possible to approximate".

Here, for each case (56 states):

* empirical gramians from energy-momentum runs (impulse 0.05 N m s on the
  hub torque, rotations {I, -I}); the observability perturbations are scaled
  per state as the seed scales them per node type: a position perturbation
  of dof i stores the impulse's energy E in the diagonal stiffness,
  ``c D_i = sqrt(2 E / K_ii)``, a velocity perturbation carries it,
  ``c D_i = sqrt(2 E / m_i)`` (so stiff penalty/hub dofs are perturbed
  little, lattice dofs more);
* balanced truncation keeping 1/4 (14) and 1/10 (6) of the states, also 1/2
  (28) for reference, integrated by fixed-step Runge-Kutta (DOP853,
  ``sailctrl.simulate``) with its automatic step, and again with 20 substeps
  per sample when that diverges;
* the energy-consistent alternative: the reduced energy-momentum step on a
  configuration basis with the same number of states (7 and 3 configuration
  modes), from (a) the balanced bases (``balanced_configuration_basis``) and
  (b) POD of the full impulse response (the test trajectory itself: an
  optimistic basis, as in the seed's Sec. 4.2).

Run:  python examples/gossamer_reduction.py [--out DIR] [--docs]
(default out/gossamer_reduction; about 5-10 minutes on 2 cores, mostly the
gramians: 114 energy-momentum runs per case).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # small dense algebra: threads only contend

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import sailctrl  # noqa: E402
from sailctrl.pipeline import nrmse  # noqa: E402
from sailctrl.reduction import (HankelPairWarning, balanced_configuration_basis,  # noqa: E402
                                configuration_pod, reduced_energy_momentum)

ROOT = Path(__file__).resolve().parents[1]


def energy_state_scales(plant, magnitude, x_impulse):
    """Per-state perturbation scales: each perturbation carries the impulse's energy."""
    s = plant.structure
    E = float(plant.energy(x_impulse) - plant.energy(plant.x_eq))
    K = s.tangent(plant.x_eq[:s.ndof]).diagonal()
    K = np.maximum(K, 1e-9 * K.max())
    return np.concatenate([np.sqrt(2 * E / K), np.sqrt(2 * E / s.mass)]) / magnitude


def run_case(case, out, orders=(6, 14, 28), emm_orders=(6, 14, 28), executor=None):
    plant = sailctrl.load_model(case)
    n = plant.nstates
    c = 0.05
    x1 = plant.impulse_state(plant.x_eq, [c])
    t0 = time.perf_counter()
    full = sailctrl.simulate(plant, 0.5, dt=1e-3, x0=x1)
    t_full = time.perf_counter() - t0
    assert full.success, full.message
    iv = [plant.output_labels.index("node8_vx"), plant.output_labels.index("node8_vy")]
    rep = {"model": case, "states": n, "impulse_N_m_s": c, "dt": 1e-3, "t_final": 0.5,
           "full": {"method": "energy-momentum", "wall_time_s": t_full,
                    "regime_switches": int(full.info["regime_switches"])},
           "nrmse_definition": "rms(y - y_full) / (max y_full - min y_full), per output",
           "balanced_truncation_rk": {}, "reduced_emm": {}}
    Dx = energy_state_scales(plant, c, x1)
    t0 = time.perf_counter()
    cache = out / f"{case}_gramians.npz"
    if cache.exists():           # the gramians of an earlier run with the same settings
        with np.load(cache) as d:
            g = (d["wc"], d["wo"])
            runs, cached = int(d["runs"]), True
    else:
        g = sailctrl.empirical_gramians(plant, t_final=0.5, dt=1e-3, magnitudes=[c],
                                        rotations="pm", state_scales=Dx, progress=False,
                                        executor=executor)
        runs, cached = g.options["runs"], False
        np.savez(cache, wc=g.wc, wo=g.wo, runs=runs)
    rep["gramians"] = {"wall_time_s": time.perf_counter() - t0, "runs": runs, "cached": cached,
                       "state_scales": "energy-equivalent per dof (see docstring)"}
    print(f"{case}: gramians {rep['gramians']['wall_time_s']:.0f} s")
    curves = {}
    roms = {}
    for k in orders:
        with warnings.catch_warnings(record=True) as wlist:
            warnings.simplefilter("always", HankelPairWarning)
            rom = sailctrl.balanced_truncation(plant, order=k, gramians=g)
        roms[k] = rom
        A = rom.linearize_matrices()[0]
        ev = np.linalg.eigvals(A)
        z0 = rom.reduce_state(x1)
        entry = {"order": k, "fraction_kept": k / n,
                 "linearized_max_real_eig": float(ev.real.max()),
                 "hankel_pair_warning": bool(wlist)}
        for label, sub in (("auto", None), ("substeps20", 20)):
            t0 = time.perf_counter()
            res = sailctrl.simulate(rom, 0.5, dt=1e-3, x0=z0, substeps=sub)
            w = time.perf_counter() - t0
            m = len(res.t)
            ok = res.success and np.all(np.abs(res.y) < 1e3)
            e = {"substeps": res.info.get("substeps"), "diverged": not ok,
                 "diverged_at_s": None if ok else float(res.t[-1]), "wall_time_s": w,
                 "nrmse": dict(zip(plant.output_labels, nrmse(res.y, full.y[:m]).tolist()))
                 if ok else None}
            entry[label] = e
            if ok or label == "auto":
                curves.setdefault(k, {})[f"BT {k} states, RK ({label})"] = (res.t, res.y[:, iv])
            print(f"  BT order {k} RK {label}: substeps {e['substeps']}, "
                  f"{'diverged at %.3f s' % e['diverged_at_s'] if not ok else 'ok'}"
                  f"{'' if not ok else ', NRMSE vx %.3f vy %.3f' % (e['nrmse']['node8_vx'], e['nrmse']['node8_vy'])}")
            if ok and label == "auto":
                break
        rep["balanced_truncation_rk"][str(k)] = entry
    rep["hsv_normalized"] = (roms[orders[0]].hsv / roms[orders[0]].hsv.sum()).tolist()
    for k in emm_orders:
        kq = k // 2
        for basis_name in ("balanced", "pod"):
            if basis_name == "balanced":
                Phi = balanced_configuration_basis(roms[k], kq) if k in roms else None
                if Phi is None:
                    continue
            else:
                Phi, _ = configuration_pod(plant, full.x, order=kq)
            remm = reduced_energy_momentum(plant, Phi)
            z0 = remm.reduce_state(x1)
            t0 = time.perf_counter()
            res = sailctrl.simulate(remm, 0.5, dt=1e-3, x0=z0)
            w = time.perf_counter() - t0
            m = len(res.t)
            E = remm.energy(res.x)
            e = {"reduced_states": k, "configuration_modes": kq, "basis": basis_name,
                 "status": "ok" if res.success else res.message, "diverged": not res.success,
                 "wall_time_s": w, "cost_ratio_vs_full": w / t_full,
                 "energy_nonincreasing": bool(np.all(np.diff(E) <= 1e-12 * E[0])),
                 "nrmse": dict(zip(plant.output_labels, nrmse(res.y, full.y[:m]).tolist())),
                 "step_cuts": int(res.info["step_cuts"])}
            rep["reduced_emm"][f"{basis_name}_{k}"] = e
            curves.setdefault(k, {})[f"reduced EMM, {kq} {basis_name} config. modes ({k} states)"] = (
                res.t, res.y[:, iv])
            print(f"  reduced EMM {basis_name} {kq} modes: {e['status'][:60]}, NRMSE vx "
                  f"{e['nrmse']['node8_vx']:.3f} vy {e['nrmse']['node8_vy']:.3f}, {w:.1f} s")
    # undamped energy check of the reduced EMM on this case (the conservation claim)
    und = sailctrl.load_model(case, **{"lattice.rod_damping": 0.0, "lattice.cable_damping": 0.0})
    Phi, _ = configuration_pod(plant, full.x, order=7)
    remm = reduced_energy_momentum(und, Phi)
    res = sailctrl.simulate(remm, 0.5, dt=1e-3, x0=remm.reduce_state(und.impulse_state(und.x_eq, [c])))
    E = remm.energy(res.x)
    rep["reduced_emm_undamped_energy_drift_rel"] = float(np.max(np.abs(E - E[0])) / E[0])
    _plot(full.t, full.y[:, iv], curves, out / f"{case}.png", case)
    return rep


def _plot(t, yfull, curves, path, case):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ks = sorted(curves)
    fig, axes = plt.subplots(2, len(ks), figsize=(4.8 * len(ks), 7), sharex=True, squeeze=False)
    for j, k in enumerate(ks):
        for i, comp in enumerate(("x", "y")):
            ax = axes[i, j]
            ax.plot(t, yfull[:, i], "k", lw=2.2, label="full order (EMM, 56 states)")
            for (label, (tt, yy)), st in zip(curves[k].items(), ["--", "-.", ":", (0, (5, 1))]):
                yy = np.where(np.abs(yy) < 10 * np.max(np.abs(yfull)), yy, np.nan)
                ax.plot(tt, yy[:, i], ls=st, lw=1.4, label=label)
            ax.set_ylim(1.6 * np.min(yfull[:, i]), 1.6 * np.max(yfull[:, i]))
            ax.set_ylabel(f"velocity of node 8, v{comp} [m/s]")
            ax.grid(True, alpha=0.3)
            if i == 0:
                ax.set_title(f"{case}: {k} of 56 states kept")
            else:
                ax.set_xlabel("time [s]")
        axes[0, j].legend(fontsize=6.5, loc="lower left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(Path("out") / "gossamer_reduction"))
    ap.add_argument("--cases", nargs="+", default=["gossamer_case1", "gossamer_case2"])
    ap.add_argument("--docs", action="store_true", help="also write docs/figures, docs/results")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {}
    for case in args.cases:
        report[case] = run_case(case, out)
        (out / "gossamer_reduction.json").write_text(json.dumps(report, indent=2))
        if args.docs:
            import shutil
            (ROOT / "docs" / "figures").mkdir(parents=True, exist_ok=True)
            (ROOT / "docs" / "results").mkdir(parents=True, exist_ok=True)
            shutil.copy(out / f"{case}.png", ROOT / "docs" / "figures" / f"{case}.png")
            (ROOT / "docs" / "results" / "gossamer_reduction.json").write_text(
                json.dumps(report, indent=2))
    print(f"wrote {out}")
    return report


if __name__ == "__main__":
    main()
