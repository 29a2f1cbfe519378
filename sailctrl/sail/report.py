"""Simulation products of the sail plant (``sailctrl simulate models/ikaros.toml``).

:func:`write_report` writes, under ``out``:

* ``sail_timeseries.npz``: ``t`` (s), every output by label, spin rate
  ``spin_rate_rpm`` (hub body z rate), ``nutation_deg``, energy, angular
  momentum (inertial, about the mass centre), conservation errors;
* ``sail_deformed_shape.png``: the deformed sail at the last sample in the hub
  frame (plan view coloured by out-of-plane deflection, and a side view);
* ``sail_strain_energy_density.png``: strain energy per unit area of every
  membrane triangle at the last sample (J/m2, log colour scale; the seed's
  Fig. 5);
* ``sail_spin_nutation.png``: spin rate (rpm) and nutation angle (deg) vs time
  (the seed's Fig. 6);
* ``sail_summary.json``: DOF, wall time, conservation errors, equilibrium info.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

__all__ = ["write_report"]


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def write_report(plant, res, out):
    """Write the sail products of a simulation result ``res`` into ``out``; return the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lab = list(res.output_labels)
    t = np.asarray(res.t)
    Y = np.asarray(res.y)
    paths = {}
    if len(t) == 0:
        return paths
    step = max(1, len(t) // 2000)
    E = plant.energy(res.x[::step])
    L = plant.angular_momentum(res.x[::step])
    spin = Y[:, lab.index("wz")] * 60 / (2 * np.pi)
    nut = np.degrees(Y[:, lab.index("nutation")])
    data = {"t": t, "spin_rate_rpm": spin, "nutation_deg": nut, "energy_t": t[::step],
            "energy_J": E, "angular_momentum_Nms": L}
    data.update({k: Y[:, i] for i, k in enumerate(lab)})
    p = out / "sail_timeseries.npz"
    np.savez(p, **data)
    paths["timeseries"] = p
    # spin rate and nutation
    fig, ax = plt.subplots(2, 1, figsize=(7.0, 5.5), sharex=True)
    ax[0].plot(t, spin, color="tab:blue")
    ax[0].set_ylabel("spin rate (hub $\\omega_z$) [rpm]")
    ax[0].grid(alpha=0.3)
    ax[1].plot(t, nut, color="tab:red")
    ax[1].set_ylabel("nutation (hub spin axis vs $H$) [deg]")
    ax[1].set_xlabel("time [s]")
    ax[1].grid(alpha=0.3)
    ax[0].set_title(f"{plant.name}: spin rate and nutation ({plant.ndof} DOF)")
    paths["spin_nutation"] = _save(fig, out / "sail_spin_nutation.png")
    # deformed shape, hub frame, last sample
    x = res.x[-1]
    Pb = plant.hub_frame_positions(x)
    mem = plant.structure.group("membrane")
    tri = mem.conn
    fig, ax = plt.subplots(1, 2, figsize=(11.0, 5.0), gridspec_kw={"width_ratios": [1.1, 1]})
    polys = Pb[tri][:, :, :2]
    wz = Pb[tri][:, :, 2].mean(axis=1)
    pc = PolyCollection(polys, array=wz, cmap="coolwarm", edgecolors="k", linewidths=0.2)
    ax[0].add_collection(pc)
    g = plant.geometry
    for a, b in np.vstack([g.tip_tethers, g.center_tethers]):
        ax[0].plot(Pb[[a, b], 0], Pb[[a, b], 1], color="tab:green", lw=1)
    ax[0].plot(Pb[g.tip, 0], Pb[g.tip, 1], "ko", ms=5, label="tip masses")
    ax[0].set_aspect("equal")
    ax[0].autoscale_view()
    ax[0].set_xlabel("hub x [m]")
    ax[0].set_ylabel("hub y [m]")
    fig.colorbar(pc, ax=ax[0], label="out-of-plane deflection (hub z) [m]")
    ax[0].set_title(f"deformed shape at t = {t[-1]:g} s (hub frame)")
    ax[0].legend(loc="upper right", fontsize=8)
    r = np.hypot(Pb[:, 0], Pb[:, 1])
    hub = plant.structure.rigid_bodies[0]
    sail = np.setdiff1d(np.arange(len(Pb)), [hub.centre_node] + list(hub.rim_nodes))
    ax[1].plot(r[sail], Pb[sail, 2], ".", ms=2, color="tab:blue", label="sail nodes")
    ax[1].plot(r[g.tip], Pb[g.tip, 2], "ko", label="tip masses")
    ax[1].set_xlabel("radius from the hub axis [m]")
    ax[1].set_ylabel("hub z [m]")
    ax[1].grid(alpha=0.3)
    ax[1].legend(fontsize=8)
    ax[1].set_title("side view (all azimuths)")
    paths["deformed_shape"] = _save(fig, out / "sail_deformed_shape.png")
    # strain energy density
    dens = plant.element_energy_density(x)
    pos = dens[dens > 0]
    fig, ax = plt.subplots(figsize=(6.6, 5.6))
    vmin = max(float(pos.min()) if pos.size else 1e-12, float(pos.max()) * 1e-6 if pos.size
               else 1e-12)
    pc = PolyCollection(Pb[tri][:, :, :2], array=np.maximum(dens, vmin), cmap="jet",
                        norm=LogNorm(vmin=vmin, vmax=max(float(dens.max()), vmin * 10)),
                        edgecolors="none")
    ax.add_collection(pc)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("hub x [m]")
    ax.set_ylabel("hub y [m]")
    fig.colorbar(pc, ax=ax, label="strain energy density [J/m$^2$]")
    ax.set_title(f"strain energy density, t = {t[-1]:g} s")
    paths["strain_energy_density"] = _save(fig, out / "sail_strain_energy_density.png")
    summ = {"dof": plant.ndof, "nodes": plant.structure.nnodes,
            "elements": plant.meta.get("elements"), "t_final": float(t[-1]),
            "status": res.status, "message": res.message[:500],
            "energy_rel_error_max": float(np.max(np.abs(E - E[0])) / abs(E[0])),
            "angular_momentum_rel_error_max": float(np.max(np.linalg.norm(L - L[0], axis=1))
                                                    / np.linalg.norm(L[0])),
            "spin_rate_rpm_start_end": [float(spin[0]), float(spin[-1])],
            "nutation_deg_start_end": [float(nut[0]), float(nut[-1])],
            "info": {k: v for k, v in res.info.items() if isinstance(v, (int, float, str))},
            "equilibrium": {k: v for k, v in plant.meta.get("equilibrium", {}).items()
                            if isinstance(v, (int, float, str, list))}}
    p = out / "sail_summary.json"
    p.write_text(json.dumps(summ, indent=2))
    paths["summary"] = p
    return paths
