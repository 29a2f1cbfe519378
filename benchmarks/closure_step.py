"""Does the relaxed-membrane closure depend on the training runs' integration step?

Not a speed benchmark.  The default reduced model (balanced truncation, 6 shapes, relaxed
membrane: ``models/ikaros.toml``) fits its closure's ``alpha`` on the training runs
(:func:`sailctrl.reduction.closure.relaxation_factor`).  This script builds that model from the
plant at each of ``--train-steps`` (``simulation.max_step``, s), with the fitted alpha, with
the linearized membrane and with each of ``--alphas`` given (``closure_alpha``), and compares
all of them on held-out runs against the plant at ``--truth-step`` (Newton 1e-8): a 0.01 and a
0.02 N m x 10 s pulse about x and a 0.25 deg initial nutation, 2000 s, hub-rate NRMSE (worst
axis).  Session 17: alpha 0.29 from 0.5 s runs, 0.46 from 0.25 s runs; the held-out runs want
0.25-0.29 on either basis, so the fitted model is 4x worse from 0.25 s runs (README "Time step").

Run: ``OMP_NUM_THREADS=1 python benchmarks/closure_step.py [--train-steps 0.5 0.25]
[--alphas 0 0.15 0.25 0.3 0.35 0.45] [--truth-step 0.125] [--out FILE]`` (~10 min on 2 cores
with an empty cache, plant runs cached in ``$SAILCTRL_CACHE/runs``).  Result:
``benchmarks/results/closure_step.json``.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import sailctrl
from _results import write_result
from sailctrl.compile import cache_dir
from sailctrl.errors import ClosureWarning
from sailctrl.reduction.hub_pipeline import held_out_comparison, hub_frame_reduction

SCENARIOS = [{"name": "pulse_x_0.01", "type": "pulse", "axis": 0, "torque": 0.01,
              "t_on": 10.0, "t_off": 20.0},
             {"name": "pulse_x_0.02", "type": "pulse", "axis": 0, "torque": 0.02,
              "t_on": 10.0, "t_off": 20.0},
             {"name": "nutation_0.25deg", "type": "nutation", "deg": 0.25}]


def training_plant(step):
    """The default sail at energy-momentum step ``step`` (``simulation.max_step``; samples stay
    at the model file's 0.5 s), or the model file's plant itself at its own 0.5 s step."""
    return sailctrl.load_model("ikaros", **({} if step == 0.5 else {"simulation.max_step": step}))


def truth_plant(step):
    """The plant as ``sailctrl reduce --truth-dt`` builds it: ``simulation.dt`` = ``step``
    (a finer sample step is a finer step), Newton 1e-8."""
    return sailctrl.load_model("ikaros", **{"simulation.dt": step, "simulation.tol": 1e-8})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--order", type=int, default=6)
    ap.add_argument("--train-steps", type=float, nargs="+", default=[0.5, 0.25])
    ap.add_argument("--alphas", type=float, nargs="*", default=[0.0, 0.15, 0.25, 0.3, 0.35, 0.45])
    ap.add_argument("--truth-step", type=float, default=0.125)
    ap.add_argument("--t-final", type=float, default=2000.0)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "closure_step.json"))
    args = ap.parse_args(argv)
    cache = str(cache_dir() / "runs")
    roms, fits = {}, {}
    for h in args.train_steps:
        plant = training_plant(h)
        kw = dict(cache=cache, progress=False)
        red = hub_frame_reduction(plant, args.order, closure="relaxed", **kw)
        fits[str(h)] = {k: red.info["closure"].get(k) for k in
                        ("alpha", "alpha_fitted", "regression_residual", "ray_margin",
                         "applied")}
        roms[f"train {h:g} s, fitted"] = red.rom
        roms[f"train {h:g} s, linearized"] = hub_frame_reduction(
            plant, args.order, closure="none", **kw).rom
        for a in args.alphas:
            if a == 0.0:
                continue                      # alpha 0 is the linearized model
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ClosureWarning)
                roms[f"train {h:g} s, alpha {a:g}"] = hub_frame_reduction(
                    plant, args.order, closure="relaxed", closure_alpha=a, **kw).rom
        print(f"trained at {h:g} s: alpha fitted {fits[str(h)]['alpha']:.3f} (regression "
              f"residual {fits[str(h)]['regression_residual']:.2f})", flush=True)
    truth = truth_plant(args.truth_step)
    cmp = held_out_comparison(truth, roms, SCENARIOS, t_final=args.t_final, dt=1.0,
                              cache=cache, progress=True)
    table = {sc["name"]: {k: cmp["scenarios"][sc["name"]][k]["nrmse_rates"] for k in roms}
             for sc in SCENARIOS}
    for name, row in table.items():
        print(name)
        for k, v in row.items():
            print(f"  {k:32s} {100 * v:6.2f} %")
    write_result({"order": args.order, "truth_step_s": truth.integrator_options["max_step"],
                  "t_final_s": args.t_final, "scenarios": SCENARIOS, "closure_fit": fits,
                  "nrmse_rates": table}, args.out)


if __name__ == "__main__":
    main()
