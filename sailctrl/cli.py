"""The ``sailctrl`` command line (also ``python -m sailctrl``).

Every command writes its products under ``--out DIR`` and prints where
they are.  Errors of the user's making (a bad model file, a bad option)
print one line naming the problem and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import SailctrlError, finite_number

__all__ = ["main"]


def _overrides(items):
    out = {}
    for item in items or []:
        if "=" not in item:
            raise SystemExit(f"sailctrl: --set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        try:
            import tomllib
            out[key] = tomllib.loads(f"v = {value}")["v"]
        except Exception:  # noqa: BLE001 - plain strings are fine
            out[key] = value
    return out


def _jsonable(obj):
    """JSON fallback for numpy values in summaries."""
    import numpy as np
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def _executor(args):
    if getattr(args, "dask", None):
        try:
            from dask.distributed import Client
        except ImportError:
            raise SystemExit("sailctrl: --dask needs dask.distributed (pip install 'sailctrl[dask]')")
        return Client(args.dask).get_executor()
    return None


def _cmd_reduce_hub(args, plant):
    from .reduction.hub_job import _step_of, hub_reduce_job
    from .reduction.held_out import held_out_text
    reference = None
    if args.truth_dt is not None:
        from .models import load_model
        step = _step_of(plant)["dt_s"]
        if step is not None and not args.truth_dt < step:
            raise SystemExit(f"sailctrl reduce: --truth-dt must be finer than the plant's own "
                             f"step ({step:g} s), got {args.truth_dt:g}")
        reference = load_model(args.model, **{**_overrides(args.set),
                                              "simulation.dt": args.truth_dt})
    summary = hub_reduce_job(plant, args.out, order=args.order, method=args.method,
                             t_train=args.t_final, magnitude=(args.magnitudes or [None])[0],
                             t_held_out=args.held_out_t_final, executor=_executor(args),
                             hyper=args.ecsw, reference=reference, tol=args.tol, dt=args.dt,
                             progress=not args.quiet, model_file=args.model)
    out = Path(args.out)
    sv = summary["saved"]
    if summary.get("order_for_tol"):
        bt = summary["order_for_tol"]
        print(f"--tol {bt['tol']:g}: order {bt['order']} (Hankel tail sum(hsv[k:]) / sum(hsv) = "
              f"{bt['tail']:.3g})")
    print(f"reduced {summary['model']}: {summary['full_states']} states ({summary['dof']} DOF) -> "
          f"{sv['nstates']} (hub attitude + rates exact, {sv['order']} flexible coordinates, "
          f"{sv['method']})")
    ins = sv.get("input_shapes")
    if ins:
        print(f"input shapes (reduction.input_shapes): {ins['added']} of the shapes above, the "
              "film's quasi-static deformation under each hub torque's inertial load (in the "
              "balanced / POD shapes before: "
              + ", ".join(f"{100 * h:.1f} %" for h in ins["in_basis_before"]) + ")")
    cl = sv.get("closure")
    if cl:
        print(f"membrane: linearized + relaxed closure, alpha {cl['alpha']:.3g}"
              if cl.get("applied") else f"membrane: linearized (closure not applied: "
              f"{cl.get('reason')})")
    if sv.get("linear_tethers"):
        print("center tethers: linearized about the equilibrium (reduction.tethers)")
    if sv.get("damping", "linear") != "linear":
        print(f"damping of the linearized elements: on the {sv['damping']} strain rate "
              "(reduction.damping)")
    man = sv.get("manifold") or {}
    if man.get("kind") == "quadratic":
        print(f"quadratic manifold (reduction.manifold): in-plane second-order shapes fitted to "
              f"the training runs' even response, {100 * man['explained']:.1f} % of it "
              f"explained (ridge {man['ridge']:g}, {man['rank']} second-order shapes)")
    if summary["hsv_normalized"]:
        norm = summary["hsv_normalized"]
        print("normalized Hankel values: " + ", ".join(f"{v:.4f}" for v in norm[:6]) + " ...")
    step_txt = (lambda v: "?" if v is None else f"{v:g}")  # noqa: E731
    truth = step_txt(summary["held_out"]["truth"]["dt_s"])
    for name, sc in summary["held_out"]["scenarios"].items():
        if "reference" in sc:
            r = held_out_text(sc["reference"]["plant_vs_reference"])
            print(f"  {name}, the full plant at its "
                  f"{step_txt(summary['held_out']['plant_step']['dt_s'])} s step against its "
                  f"{truth} s truth: NRMSE hub rates {r['rates']} ({r['rates_axes']}; "
                  f"within 2 % for {r['within_2pct']}), nutation {r['nutation']}, tips "
                  f"{r['tips']}, frequency {r['frequency']}, amplitude at the end "
                  f"{r['amplitude']}{r['note']}")
        for label, e in sc.items():
            if isinstance(e, dict) and label != "reference":
                r = held_out_text(e)
                print(f"  {name}, {label}: NRMSE hub rates {r['rates']} ({r['rates_axes']}; "
                      f"within 2 % for {r['within_2pct']}), nutation {r['nutation']}, tips "
                      f"{r['tips']}, frequency {r['frequency']}, amplitude at the end "
                      f"{r['amplitude']}, "
                      f"cost ratio {r['cost']}{r['note']}; its own hub rates move "
                      f"{r['self']}")
    print(f"wrote the reduced model in {out} (sailctrl.load_rom('{out}')), {out / 'hankel_values.png'}, "
          f"held-out plots, {out / 'summary.json'}; full-order runs cached in {out / 'runs'}")


def _positive(args, *names):
    """Refuse a given option that is not a positive finite number (before any work)."""
    for name in names:
        v = getattr(args, name.replace("-", "_"))
        for x in (v if isinstance(v, list) else [v]):
            if x is not None:
                finite_number(f"--{name}", x, minimum=0, strict=True)


def _cmd_reduce(args):
    from .models import load_model
    from .pipeline import reduce_job
    from .reduction.hub_job import is_hub_plant
    if args.order is not None and args.tol is not None:
        raise SystemExit("sailctrl reduce: give --order or --tol, not both")
    _positive(args, "truth-dt", "tol", "t-final", "dt", "magnitudes", "held-out-t-final")
    plant = load_model(args.model, **_overrides(args.set))
    if is_hub_plant(plant):
        return _cmd_reduce_hub(args, plant)
    hub_only = [opt for opt, given in (("--truth-dt", args.truth_dt is not None),
                                       ("--method", args.method != "balanced"),
                                       ("--held-out-t-final", args.held_out_t_final is not None),
                                       ("--ecsw", args.ecsw)) if given]
    if hub_only:
        raise SystemExit(f"sailctrl reduce: {', '.join(hub_only)} "
                         f"{'is' if len(hub_only) == 1 else 'are'} for hub-frame models (a "
                         f"spinning finite-element sail); {args.model} is not one")
    summary = reduce_job(args.model, args.out, order=args.order, tol=args.tol,
                         overrides=_overrides(args.set), progress=not args.quiet,
                         magnitudes=args.magnitudes, t_final=args.t_final, dt=args.dt)
    out = Path(args.out)
    print(f"reduced {summary['model']}: {summary['full_states']} -> {summary['order']} states")
    norm = summary["hsv_normalized"]
    print("normalized Hankel values: " + ", ".join(f"{v:.4f}" for v in norm[:6])
          + (" ..." if len(norm) > 6 else ""))
    for label, e in summary["impulse_nrmse"].items():
        per = ", ".join(f"{name} {100 * v:.2f} %" for name, v in
                        zip(summary["output_labels"], e))
        print(f"  impulse-response NRMSE, {label}: {per}")
    print(f"wrote the reduced model in {out} (sailctrl.load_rom('{out}')), {out / 'hankel_values.png'}, "
          f"{out / 'impulse_response.png'}, {out / 'impulse_response.npz'}, {out / 'summary.json'}")


def _simulate_start(plant, args):
    """``(x0, u)`` of ``sailctrl simulate`` from ``--nutation-deg``, ``--excited`` and
    ``--u`` (None: the model's own initial state / held input)."""
    import numpy as np
    if args.nutation_deg is not None and args.excited:
        raise SystemExit("sailctrl simulate: give --nutation-deg or --excited, not both")
    x0 = None
    if args.nutation_deg is not None:
        finite_number("--nutation-deg", args.nutation_deg, minimum=0.0)
        if not hasattr(plant, "initial_state"):
            raise SystemExit(f"sailctrl simulate: --nutation-deg: {args.model!r} has no "
                             f"initial_state()")
        x0 = plant.initial_state(nutation_deg=args.nutation_deg)
    if args.excited:
        x0 = getattr(plant, "meta", {}).get("x0_excited")
        if x0 is None:
            raise SystemExit(f"sailctrl simulate: --excited: {args.model!r} has no excited "
                             f"state (membrane10 has: its [excitation] table)")
    u = None
    if args.u is not None:
        try:
            u = np.array([float(v) for v in args.u.split(",")])
        except ValueError:
            raise SystemExit(f"sailctrl simulate: --u must be numbers separated by commas, "
                             f"got {args.u!r}") from None
        if u.shape != (plant.ninputs,) or not np.all(np.isfinite(u)):
            raise SystemExit(f"sailctrl simulate: --u must give {plant.ninputs} finite "
                             f"values ({', '.join(plant.input_labels) or 'no inputs'}), got "
                             f"{args.u!r}")
    return x0, u


def _cmd_simulate(args):
    import numpy as np

    from . import plots
    from .models import load_model
    from .simulation import simulate
    plant = load_model(args.model, **_overrides(args.set))
    x0, u = _simulate_start(plant, args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)            # --out was checked before the run
    res = simulate(plant, args.t_final, dt=args.dt, x0=x0, u=u, progress=not args.quiet)
    np.savez(out / "simulation.npz", t=res.t, x=res.x, y=res.y, u=res.u,
             state_labels=res.state_labels, output_labels=res.output_labels,
             input_labels=res.input_labels)
    plots.time_series(res.t, {lab: res.y[:, i] for i, lab in enumerate(res.output_labels)},
                      out / "outputs.png", ylabels=res.output_labels,
                      title=f"{Path(str(getattr(plant, 'model_file', args.model))).stem}: outputs")
    (out / "summary.json").write_text(json.dumps(
        {"model": str(getattr(plant, "model_file", args.model)), "t_final": args.t_final,
         "start": {"nutation_deg": args.nutation_deg, "excited": bool(args.excited),
                   "u": None if u is None else u.tolist()},
         "status": res.status, "message": res.message, "info": res.info}, indent=2,
        default=_jsonable))
    written = [out / "simulation.npz", out / "outputs.png", out / "summary.json"]
    if hasattr(plant, "write_report"):
        written += list(plant.write_report(res, out).values())
    print(f"simulated {args.t_final:g} s: status {res.status} ({res.message})")
    print("wrote " + ", ".join(str(p) for p in written))


def _cmd_export(args):
    from .export.codegen import check_c, export_c
    from .export.files import load_rom
    rom = load_rom(args.rom)
    out = Path(args.out)
    export_c(rom, out)
    msg = ""
    if not args.no_check:
        err = check_c(out, rom)
        msg = f"; compiled with gcc, max |C - Python| = {err:.3g}"
    print(f"exported {rom.nstates}-state model to {out}{msg}")


def _cmd_run(args):
    from .run_job import run_job
    _positive(args, "t-held-out")
    rep = run_job(args.out, mesh_n=args.mesh_n, order=args.order, t_held_out=args.t_held_out,
                  check_c_code=args.check_c, progress=not args.quiet, executor=_executor(args),
                  mpc_t_final=args.mpc_t_final, repoint_t_final=args.repoint_t_final,
                  nutation_t_final=args.nutation_t_final)
    print((Path(args.out) / "report.md").read_text())
    print(f"wrote {Path(args.out) / 'report.json'} in {rep['wall_s']:.0f} s")


def _cmd_design(args):
    from .control.design import design_job
    s = design_job(args.controller_file, args.out, overrides=_overrides(args.set),
                   progress=not args.quiet)
    out = Path(args.out)
    settle = s.get("settling_time_s")
    print(f"designed {s['kind']} ({s['name']}) on {s['design_model']}, ran it against "
          f"{Path(s['plant']).stem}: settling time "
          f"{'not reached' if settle is None else f'{settle:g} s'}, final error "
          f"{s['final_error_deg']:.3g} deg, torque impulse {s['torque_impulse_Nms']:.3g} N m s")
    met = s.get("metrics", {})
    if "nutation_tail_max_deg" in met and "pointing_final_error_deg" not in met:
        print(f"  nutation over the second half: max {met['nutation_tail_max_deg']:.3g} deg, "
              f"RMS {met['nutation_tail_rms_deg']:.3g} deg")
    if "pointing_momentum_final_error_deg" in met:
        hs = met.get("pointing_momentum_settling_time_s")
        aim = s.get("controller", {}).get("pointing", "hub spin axis")
        if aim != "hub spin axis":
            print(f"  (settling and error above: the hub's spin axis; the MPC points the {aim})")
        print(f"  angular momentum: settling time {'not reached' if hs is None else f'{hs:g} s'}"
              f", final error {met['pointing_momentum_final_error_deg']:.3g} deg")
    if "pointing_final_error_deg" in met and "tip_deflection_peak_m" in met:
        print(f"  peak tip deflection {met['tip_deflection_peak_m']:.3g} m")
    if "solve_time_ms_median" in s:
        print(f"  solve time median {s['solve_time_ms_median']:.3g} ms, "
              f"max {s['solve_time_ms_max']:.3g} ms")
    for note in s.get("controller", {}).get("notes", []) or []:
        print(f"  note: {note}")
    print(f"wrote {out / 'closed_loop.npz'}, {out / 'summary.json'}, {out / 'closed_loop.png'}")


def build_parser():
    p = argparse.ArgumentParser(
        prog="sailctrl",
        description="Control design for spinning solar sails: finite-element plants, "
                    "empirical-gramian model reduction, CasADi export.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("reduce", help="empirical-gramian balanced truncation of a model file")
    r.add_argument("model", help="model name (e.g. rods5) or path to a model .toml")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--order", type=int, help="reduced order (default: the model file's)")
    g.add_argument("--tol", type=float,
                   help="Hankel-tail tolerance instead of an order: the smallest order k "
                        "with the linear error bound 2 sum(hsv[k:]) <= TOL (rods5, structure "
                        "files: absolute, in the outputs' units), or for the sail's "
                        "hub-frame models (outputs normalized by their training RMS) the "
                        "relative tail sum(hsv[k:]) / sum(hsv) <= TOL")
    r.add_argument("--magnitudes", type=float, nargs="+", help="perturbation magnitudes")
    r.add_argument("--t-final", type=float, help="gramian horizon, s")
    r.add_argument("--dt", type=float, help="gramian step, s")
    r.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a model-file key (dotted), e.g. rods.mass=2.0")
    r.add_argument("--method", choices=("balanced", "pod"), default="balanced",
                   help="hub-frame models: which reduced model is saved (both are compared)")
    r.add_argument("--held-out-t-final", type=float,
                   help="hub-frame models: horizon of the held-out comparisons, s "
                        "(default the model file's simulation.t_final)")
    r.add_argument("--truth-dt", type=float, metavar="DT",
                   help="hub-frame models: run the held-out full plant also at this "
                        "energy-momentum step (s) and judge the reduced models against it "
                        "(the plant's own step is then reported against it too)")
    r.add_argument("--ecsw", action="store_true",
                   help="hub-frame models: ECSW hyper-reduction of the elastic forces")
    r.add_argument("--dask", metavar="ADDRESS",
                   help="run the full-order runs on a dask.distributed scheduler at ADDRESS "
                        "(default: local processes)")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.set_defaults(func=_cmd_reduce)

    s = sub.add_parser("simulate", help="simulate a model from its initial state")
    s.add_argument("model")
    s.add_argument("--t-final", type=float, required=True, help="final time, s")
    s.add_argument("--dt", type=float, help="output step, s")
    s.add_argument("--set", action="append", metavar="KEY=VALUE")
    s.add_argument("--nutation-deg", type=float, metavar="DEG",
                   help="start with this nutation (spinning models: the sail, rigid_sail)")
    s.add_argument("--excited", action="store_true",
                   help="start from the model's excited state (membrane10: the seed's "
                        "displaced node, at rest)")
    s.add_argument("--u", metavar="U1,U2,...",
                   help="constant inputs, one per input in the model's order (N m, N); "
                        "a negative first value as --u=-0.1,0.2")
    s.add_argument("--out", required=True)
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_cmd_simulate)

    e = sub.add_parser("export", help="generate C code (CasADi) of a saved reduced model")
    e.add_argument("rom", help="directory written by `sailctrl reduce`")
    e.add_argument("--out", required=True)
    e.add_argument("--no-check", action="store_true", help="skip compiling and comparing")
    e.set_defaults(func=_cmd_export)

    d = sub.add_parser("design", help="design a controller file's controller and run the closed loop")
    d.add_argument("controller_file", help="controller .toml (e.g. controllers/nutation_lqr.toml)")
    d.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a controller-file key (dotted), e.g. bounds.torque_max=0.5")
    d.add_argument("--out", required=True, help="output directory")
    d.add_argument("--quiet", action="store_true", help="no progress bars")
    d.set_defaults(func=_cmd_design)
    rn = sub.add_parser("run", help="the whole chain on the sail: reduce, export, nutation "
                                    "damping and MPC re-pointing against the FE sail, one report")
    rn.add_argument("--out", required=True, help="output directory")
    rn.add_argument("--mesh-n", type=int, default=2,
                    help="mesh.n of the sail (default 2: 249 DOF, a few minutes; 7 = 1509 DOF)")
    rn.add_argument("--order", type=int, default=12, help="flexible shapes of the reduced model")
    rn.add_argument("--t-held-out", type=float, default=200.0,
                    help="horizon of the held-out comparisons, s")
    rn.add_argument("--check-c", action="store_true",
                    help="compile the exported C, check it against Python and time it (slow)")
    rn.add_argument("--mpc-t-final", type=float, default=120.0,
                    help="horizon of the 10 deg MPC re-pointing runs, s (0: leave them out)")
    rn.add_argument("--repoint-t-final", type=float, default=800.0,
                    help="horizon of the re-pointing of the angular momentum on the sail with "
                         "V-anchored tethers, s (0: leave it out)")
    rn.add_argument("--nutation-t-final", type=float, default=1000.0,
                    help="horizon of the 5 deg nutation damping (LQG vs rate feedback) on the "
                         "sail with V-anchored tethers, s (0: leave it out)")
    rn.add_argument("--dask", metavar="ADDRESS", help="full-order runs on a dask scheduler")
    rn.add_argument("--quiet", action="store_true")
    rn.set_defaults(func=_cmd_run)
    return p


def _outermost_missing(out):
    """The outermost directory of ``out`` that does not exist yet (None if ``out`` exists):
    what the command would create."""
    p = Path(out)
    if p.exists():
        return None
    while not p.parent.exists():
        p = p.parent
    return p


def _out_problem(out):
    """Why ``--out`` cannot be the output directory (None if it can): checked before any
    work, without creating anything."""
    import os
    p = Path(out)
    if p.exists():
        if not p.is_dir():
            return "exists and is not a directory"
        return None if os.access(p, os.W_OK | os.X_OK) else "is not writable"
    parent = _outermost_missing(p).parent
    if not parent.is_dir():
        return f"{str(parent)!r} is a file, not a directory"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"cannot be created: {str(parent)!r} is not writable"
    return None


def _remove_if_empty(out):
    """Remove ``out`` and the empty directories under it when the refused command left
    nothing in them (``out`` did not exist before)."""
    p = Path(out)
    if not p.is_dir():
        return
    for d in sorted((q for q in p.rglob("*") if q.is_dir()), key=lambda q: -len(q.parts)):
        if not any(d.iterdir()):
            d.rmdir()
    if not any(p.iterdir()):
        p.rmdir()


def main(argv=None):
    """Entry point of the ``sailctrl`` script."""
    args = build_parser().parse_args(argv)
    out = getattr(args, "out", None)
    problem = _out_problem(out) if out else None
    if problem:
        print(f"sailctrl {args.command}: error: --out {str(out)!r} {problem}", file=sys.stderr)
        return 2
    created = _outermost_missing(out) if out else None   # removed again if left empty
    try:
        args.func(args)
    except (SailctrlError, SystemExit, MemoryError) as exc:
        if isinstance(exc, SystemExit) and not isinstance(exc.code, str):
            raise
        msg = (str(exc) if isinstance(exc, SailctrlError) else
               f"out of memory ({exc or 'MemoryError'}): use a larger --dt or a shorter "
               f"horizon" if isinstance(exc, MemoryError) else exc.code)
        if isinstance(exc, SystemExit) and msg.startswith("sailctrl") and ": " in msg:
            msg = msg.split(": ", 1)[1]        # the command's own prefix, said once below
        print(f"sailctrl {args.command}: error: {msg}", file=sys.stderr)
        if created is not None:
            _remove_if_empty(created)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
