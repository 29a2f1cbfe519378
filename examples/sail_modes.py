"""Natural frequencies of the spinning IKAROS-class sail and their mesh convergence.

Run:  python examples/sail_modes.py [--meshes 3 5 7] [--modes 6]

For each mesh resolution ``mesh.n`` builds ``sailctrl.load_model("ikaros")``
(spinning relative equilibrium at ``spin.rate_rpm``, 2 rpm by default), solves
the rotating-frame quadratic eigenproblem about ``x_eq``
(:func:`sailctrl.sail.modes.spinning_modes`: tangent ``K_T - Omega^2 M P``,
gyroscopic ``G = 2 Omega M [e_z]x``) and writes

* ``docs/results/sail_modes.json``: the first flexible frequencies (rad/s,
  Hz, multiples of the spin rate), the rigid-body modes found, DOF, wall time;
* ``docs/figures/sail_modes.png``: frequency vs mesh resolution.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

import sailctrl
from sailctrl.sail.modes import spinning_modes

ROOT = Path(__file__).resolve().parents[1]

parser = argparse.ArgumentParser()
parser.add_argument("--meshes", type=int, nargs="+", default=[3, 5, 7])
parser.add_argument("--modes", type=int, default=6)
parser.add_argument("--json", default=str(ROOT / "docs/results/sail_modes.json"))
parser.add_argument("--figure", default=str(ROOT / "docs/figures/sail_modes.png"))
args = parser.parse_args()

rows = []
for n in args.meshes:
    t0 = time.perf_counter()
    plant = sailctrl.load_model("ikaros", **{"mesh.n": n})
    t1 = time.perf_counter()
    res = spinning_modes(plant, n_modes=args.modes, method="sparse", damping=False)
    damped = spinning_modes(plant, n_modes=args.modes, method="sparse", damping=True)
    t2 = time.perf_counter()
    row = dict(res.summary(), mesh_n=n, spin_rpm=plant.config["spin"]["rate_rpm"],
               damping_ratios_with_tether_damping=[float(z) for z in damped.damping_ratios],
               equilibrium_residual=plant.meta["equilibrium"]["residual"],
               build_s=round(t1 - t0, 2), eig_s=round(t2 - t1, 2))
    rows.append(row)
    print(f"mesh.n = {n}: {res.ndof} DOF, zero modes {res.n_zero}, rigid {res.n_rigid} "
          f"(at {np.round(res.rigid_frequencies / plant.omega, 4)} x Omega), "
          f"mechanisms {res.n_mechanisms}")
    print("   flexible w/Omega:", np.round(res.frequencies / plant.omega, 4))
    print("   flexible f [mHz]:", np.round(1e3 * res.frequencies_hz, 3))
    print("   rigid content   :", np.round(res.rigid_content, 3))

out = {
    "what": "first flexible natural frequencies of the IKAROS-class sail about its spinning "
            "relative equilibrium (rotating frame, gyroscopic, undamped), per mesh resolution",
    "model": "ikaros (models/ikaros.toml)",
    "method": "sailctrl.sail.modes.spinning_modes: (s^2 M + s G + K_T - Omega^2 M P) phi = 0, "
              "G = 2 Omega M [e_z]x, shift-invert Arnoldi",
    "rigid_modes_note": "rigid-body modes are identified by shape (M-weighted projection on the "
                        "six rigid motions of q_eq): in the rotating frame the spin angle and "
                        "the axial translation have zero frequency, the two in-plane "
                        "translations and the tilt of the spin axis exactly Omega",
    "meshes": rows,
}
Path(args.json).parent.mkdir(parents=True, exist_ok=True)
Path(args.json).write_text(json.dumps(out, indent=2) + "\n")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, ax = plt.subplots(figsize=(6.4, 4.4))
ns = [r["mesh_n"] for r in rows]
F = np.array([r["frequencies_hz"] for r in rows]) * 1e3
omega = rows[0]["omega_rad_s"]
for k in range(F.shape[1]):
    ax.plot(ns, F[:, k], "o-", label=f"mode {k + 1}")
ax.axhline(1e3 * omega / (2 * np.pi), color="k", ls=":", lw=1,
           label="spin rate (rigid modes at $\\Omega$)")
ax.set_xlabel("mesh resolution mesh.n (elements across a petal)")
ax.set_ylabel("natural frequency [mHz]")
ax.set_xticks(ns)
ax.set_xticklabels([f"{n}\n({r['ndof']} DOF)" for n, r in zip(ns, rows)])
sec = ax.secondary_yaxis("right", functions=(lambda f: f * 2 * np.pi / 1e3 / omega,
                                             lambda r: r * omega * 1e3 / (2 * np.pi)))
sec.set_ylabel("frequency / spin rate [-]")
ax.set_title(f"IKAROS-class sail at {rows[0]['spin_rpm']:g} rpm: flexible modes, rotating frame")
ax.legend(fontsize=7, ncol=2)
ax.grid(alpha=0.3)
fig.tight_layout()
Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
fig.savefig(args.figure, dpi=130)
print(f"wrote {args.json} and {args.figure}")
