"""The controller comparisons of the README as figures: closed loops against the FE sail.

Runs (or, with ``--reuse``, reads) the design jobs of the V-tether sail's controller files and
plots them side by side:

* ``sail_repointing.png`` -- the 10 deg re-pointing: linear MPC designed on the reduced model
  (``attitude_mpc``), on the rigid equivalent (``attitude_mpc_rigid``), on the full FE sail
  linearized (``attitude_mpc_full``, the offline reference) and nonlinear MPC on the reduced
  model (``..._vz_nmpc``): the angular momentum's and the hub axis' pointing errors, the
  largest tip deflection against its 0.5 m bound, the torque.
* ``sail_nutation.png`` -- 5 deg nutation damping: the LQG designed on the reduced model
  (``nutation_lqr_sail_vz``) against the rate-feedback baseline (``nutation_rate_sail_vz``),
  and both on the plant with the hub inertia +10 % and sensor noise (``..._robust``): the
  nutation (angle of H in hub axes from the spin axis) and the torque.

Run: ``python examples/sail_control_figures.py [--out out/control] [--figures docs/figures]
[--reuse]`` (about 8 minutes on 2 cores: eight closed loops of 800-1500 s against the FE sail and
one compile of the nonlinear MPC's stage functions).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sailctrl.control.design import design_job  # noqa: E402

REPOINT = {"attitude_mpc": "linear MPC on the reduced model",
           "attitude_mpc_rigid": "linear MPC on the rigid equivalent",
           "attitude_mpc_sail_vz_nmpc": "nonlinear MPC (RTI) on the reduced model",
           "attitude_mpc_full": "linear MPC on the full FE model (linearized)"}
NUTATION = {"nutation_lqr_sail_vz": "LQG on the reduced model",
            "nutation_rate_sail_vz": "rate feedback (baseline)",
            "nutation_lqr_sail_vz_robust": "LQG, hub +10 %, noise",
            "nutation_rate_sail_vz_robust": "rate feedback, hub +10 %, noise"}


def _run(name, out, reuse):
    d = Path(out) / name
    if not (reuse and (d / "closed_loop.npz").is_file()):
        design_job(name, d, progress=True)
    data = dict(np.load(d / "closed_loop.npz"))
    summary = json.loads((d / "summary.json").read_text())
    return data, summary


def _torque_norm(data):
    return np.linalg.norm(data["u"][:, :3], axis=1)


def _finish(fig, axes, title, path, fontsize):
    """Time axis, grid, legends and title of a stacked figure; save it."""
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=fontsize)
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def repointing_figure(runs, path, bound=0.5):
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 9.0), sharex=True)
    for name, (data, summ) in runs.items():
        t, lab = data["t"], REPOINT[name]
        m = summ["metrics"]
        axes[0].semilogy(t, np.maximum(data["momentum_pointing_error_deg"], 1e-3),
                         label=f"{lab} (settles {m['pointing_momentum_settling_time_s']} s)")
        axes[1].semilogy(t, np.maximum(data["pointing_error_deg"], 1e-3), label=lab)
        labels = list(data["output_labels"])
        tips = [labels.index(k) for k in labels if k.startswith("tip") and k.endswith("_w")]
        axes[2].plot(t, np.abs(data["y"][:, tips]).max(axis=1),
                     label=f"{lab} (peak {m['tip_deflection_peak_m']:.2f} m)")
        axes[3].plot(t, _torque_norm(data), lw=0.8,
                     label=f"{lab} ({summ['torque_impulse_Nms']:.1f} N m s)")
    for ax in axes[:2]:
        ax.axhline(0.5, color="k", ls=":", lw=0.8)
    axes[2].axhline(bound, color="r", ls="--", lw=0.8, label="tip bound (soft)")
    axes[0].set_ylabel("H pointing error [deg]")
    axes[1].set_ylabel("hub axis error [deg]")
    axes[2].set_ylabel("largest |tip w| [m]")
    axes[3].set_ylabel("|torque| [N m]")
    _finish(fig, axes, "10 deg re-pointing of the V-tether sail, closed loop on the FE sail",
            path, fontsize=7)


def nutation_figure(runs, path, tol=0.1):
    """Nominal pair (top), the pair on the hub +10 % / noisy plant (middle), torques (bottom)."""
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    for name, (data, summ) in runs.items():
        t, lab = data["t"], NUTATION[name]
        m = summ["metrics"]
        when = m["nutation_decay_time_s"]
        when = f"from {when} s" if when is not None else "not within the run"
        ax = axes[1] if name.endswith("_robust") else axes[0]
        ax.semilogy(t, np.maximum(data["nutation_deviation_deg"], 1e-3),
                    label=f"{lab} (below {tol} deg {when})")
        axes[2].plot(t, _torque_norm(data), lw=0.8,
                     label=f"{lab} ({summ['torque_impulse_Nms']:.1f} N m s)")
    for ax in axes[:2]:
        ax.axhline(tol, color="k", ls=":", lw=0.8)
    axes[0].set_ylabel("nutation [deg]")
    axes[1].set_ylabel("nutation [deg]\n(hub +10 %, noise)")
    axes[2].set_ylabel("|torque| [N m]")
    _finish(fig, axes, "5 deg nutation damping of the V-tether sail (0.2 N m per axis), FE sail",
            path, fontsize=8)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/control", help="design-job directories")
    ap.add_argument("--figures", default="docs/figures", help="where the figures go")
    ap.add_argument("--reuse", action="store_true", help="reuse existing design-job outputs")
    a = ap.parse_args(argv)
    fig_dir = Path(a.figures)
    fig_dir.mkdir(parents=True, exist_ok=True)
    rep = {n: _run(n, a.out, a.reuse) for n in REPOINT}
    repointing_figure(rep, fig_dir / "sail_repointing.png")
    nut = {n: _run(n, a.out, a.reuse) for n in NUTATION}
    nutation_figure(nut, fig_dir / "sail_nutation.png")
    print(f"wrote {fig_dir / 'sail_repointing.png'}, {fig_dir / 'sail_nutation.png'}")


if __name__ == "__main__":
    main()
