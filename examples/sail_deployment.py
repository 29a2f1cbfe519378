"""Second-stage deployment of the IKAROS-class sail: spin rate falls as the sail opens (seed Fig. 6).

Run:  python examples/sail_deployment.py [--mesh 3] [--initial-rpm 10] [--release-time 2]

* Quasi-static deployment (:func:`sailctrl.sail.deployment.deployment`): a
  sequence of partially deployed spinning equilibria (fold fraction 0.35 ->
  1) at the angular momentum of the folded craft spinning at
  ``--initial-rpm``; the time axis is the prescribed opening schedule.
* The first seconds of the dynamic release
  (:func:`sailctrl.sail.deployment.deployment_release`) with the plant's
  energy-momentum integrator, for comparison (it is not carried to the
  settled state: see the module docstring).

Writes ``docs/results/sail_deployment.json`` and ``docs/figures/sail_deployment.png``.
"""

import argparse
import json
from pathlib import Path

import numpy as np

import sailctrl
from sailctrl.sail.deployment import deployment, deployment_release

ROOT = Path(__file__).resolve().parents[1]

parser = argparse.ArgumentParser()
parser.add_argument("--mesh", type=int, default=3)
parser.add_argument("--initial-rpm", type=float, default=10.0)
parser.add_argument("--fold", type=float, default=0.35)
parser.add_argument("--stages", type=int, default=20)
parser.add_argument("--deploy-time", type=float, default=5.0)
parser.add_argument("--release-time", type=float, default=2.0,
                    help="seconds of dynamic release to compute (0: skip)")
parser.add_argument("--json", default=str(ROOT / "docs/results/sail_deployment.json"))
parser.add_argument("--figure", default=str(ROOT / "docs/figures/sail_deployment.png"))
args = parser.parse_args()

plant = sailctrl.load_model("ikaros", **{"mesh.n": args.mesh})
qs = deployment(plant, args.initial_rpm, fold=args.fold, stages=args.stages,
                deploy_time=args.deploy_time)
S = qs.summary()
print(f"quasi-static, mesh.n = {args.mesh} ({plant.ndof} DOF), {qs.info['wall_s']:.1f} s wall")
print(f"  spin {qs.hub_rpm[0]:.4f} -> {qs.hub_rpm[-1]:.4f} rpm (hub body z rate); "
      f"I_zz {qs.inertia[0]:.2f} -> {qs.inertia[-1]:.2f} kg m2")
print(f"  rate ratio final/initial {qs.rate_ratio:.6f}, inertia ratio initial/final "
      f"{qs.inertia_ratio:.6f}, relative difference {S['relative_difference']:.2e}; "
      f"|H| drift {S['angular_momentum_relative_drift']:.1e}")
out = {"what": "second-stage deployment of the IKAROS-class sail at conserved angular momentum",
       "model": f"ikaros, mesh.n = {args.mesh}, {plant.ndof} DOF",
       "quasi_static": S}
dyn = None
if args.release_time > 0:
    dyn = deployment_release(plant, args.initial_rpm, fold=args.fold, t_final=args.release_time,
                             dt=0.1)
    D = dyn.summary()
    print(f"dynamic release: {dyn.status} over {dyn.t[-1]:.1f} s ({dyn.info['wall_s']:.1f} s wall, "
          f"{dyn.info['step_cuts']} step cuts, {dyn.info['damped_newton_fallbacks']} damped-Newton "
          f"fallbacks); hub {dyn.hub_rpm[-1]:.3f} rpm, I_zz {dyn.inertia[-1]:.1f} kg m2, |H| drift "
          f"{D['angular_momentum_relative_drift']:.1e}")
    out["dynamic_release"] = D
Path(args.json).parent.mkdir(parents=True, exist_ok=True)
Path(args.json).write_text(json.dumps(out, indent=2) + "\n")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True)
a1.plot(qs.t, qs.hub_rpm, "o-", ms=3, label="quasi-static (prescribed opening schedule)")
a2.plot(qs.t, qs.inertia, "o-", ms=3, label="quasi-static")
if dyn is not None:
    a1.plot(dyn.t, dyn.hub_rpm, "-", label="dynamic release, hub (first seconds)")
    a2.plot(dyn.t, dyn.inertia, "-", label="dynamic release")
H0 = np.linalg.norm(qs.angular_momentum[0])
a1.axhline(H0 / qs.inertia[-1] * 60 / (2 * np.pi), color="k", ls=":", lw=1,
           label="$H_0 / I_{zz}$ of the deployed sail")
a1.set_ylabel("spin rate (hub body z) [rpm]")
a2.set_ylabel("spin-axis inertia $I_{zz}$ [kg m$^2$]")
a2.set_xlabel("time after stopper release [s]")
a1.set_title(f"Second-stage deployment, |H| = {H0:.1f} N m s conserved (mesh.n = {args.mesh})",
             fontsize=10)
for a in (a1, a2):
    a.grid(alpha=0.3)
    a.legend(fontsize=8)
fig.tight_layout()
Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
fig.savefig(args.figure, dpi=130)
print(f"wrote {args.json} and {args.figure}")
