"""``sailctrl run``: the whole chain on the sail, one report.

default sail (``models/ikaros.toml``, coarse mesh unless told otherwise) ->
hub-frame reduced model (:func:`~sailctrl.reduction.hub_job.hub_reduce_job`, held-out
comparisons) -> exported C (compiled, checked against Python, timed per right-hand side) ->
nutation damping closed loops against the finite-element sail: the LQG designed on the
reduced model vs the rate-feedback baseline (``controllers/nutation_lqr_sail.toml``,
``nutation_rate_sail.toml``; on the V-tether sail ``nutation_*_sail_vz.toml``) -> the 10 deg re-pointing with linear MPC designed on the reduced
model and on the rigid equivalent, on the default sail (``attitude_mpc_sail*.toml``: it does not
re-point) and on the sail with V-anchored tethers pointing the angular momentum
(``attitude_mpc.toml``, ``attitude_mpc_rigid.toml``: it does), there also by nonlinear MPC on the reduced model
(``attitude_mpc_sail_vz_nmpc.toml``: compiled real-time iteration) and by linear MPC on the full
FE sail linearized (``attitude_mpc_full.toml``, the offline reference) -> ``report.json`` and
``report.md`` listing every figure.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .errors import ParameterError

__all__ = ["run_job", "rhs_microseconds"]


def rhs_microseconds(c_dir, rom, prefix="rom", batch=2000, repeats=5):
    """Median time (us) of one right-hand-side evaluation of the compiled C model.

    The shared library of :func:`~sailctrl.export.codegen.check_c` is loaded with
    ``casadi.external`` and mapped over ``batch`` points per call, so the Python call
    overhead is spread over the batch; the best of ``repeats`` calls.
    """
    import casadi as ca
    lib = Path(c_dir) / f"lib{prefix}.so"
    if not lib.is_file():
        raise ParameterError(f"{lib} not found: run check_c first")
    f = ca.external(prefix, str(lib.resolve())).map(batch)
    z = np.tile(np.asarray(rom.x_eq, float).reshape(-1, 1), (1, batch))
    u = np.tile(np.asarray(rom.u_eq, float).reshape(-1, 1), (1, batch))
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(z, u)
        best = min(best, time.perf_counter() - t0)
    return 1e6 * best / batch


def run_job(out, *, mesh_n=2, order=12, t_held_out=200.0, check_c_code=False, progress=True,
            executor=None, mpc_t_final=120.0, repoint_t_final=800.0, nutation_t_final=1000.0):
    """Run the chain and write ``out/report.json`` and ``out/report.md``; return the report.

    Parameters
    ----------
    out : path
    mesh_n : int
        ``mesh.n`` of the sail (default 2: 249 DOF, the whole job in a few minutes; the
        default mesh 7 is 1509 DOF and far slower, README).
    order : int
        Flexible shapes of the reduced model.
    t_held_out : float
        Horizon of the held-out comparisons, s.
    check_c_code : bool
        Compile the exported C with gcc, compare it with Python and time one right-hand
        side (default False: gcc -O2 needs more than 5 minutes for a 12-shape model that
        keeps every element; with ECSW it takes seconds, ``sailctrl export``).
    mpc_t_final : float
        Horizon (s) of the two 10 deg re-pointing closed loops against the FE sail, linear
        MPC designed on the reduced model (``controllers/attitude_mpc_sail.toml``) and on the
        rigid equivalent (``attitude_mpc_sail_rigid.toml``); 0 leaves them out.
    repoint_t_final : float
        Horizon (s) of the re-pointing of the angular momentum on the sail with V-anchored
        two-row center tethers (``controllers/attitude_mpc.toml``,
        ``attitude_mpc_rigid.toml``, the nonlinear MPC ``attitude_mpc_sail_vz_nmpc.toml`` and
        the offline reference on the full FE sail linearized, ``attitude_mpc_full.toml``;
        their reduced model built from cached runs, about 20 s the first time; the nonlinear
        MPC's stage functions compiled once, about 60 s); 0 leaves them out.
    nutation_t_final : float
        Horizon (s) of the 5 deg nutation damping on the V-tether sail: the LQG designed on
        its reduced model (``controllers/nutation_lqr_sail_vz.toml``, measured below 0.1 deg
        from 496-579 s) against the rate-feedback baseline (``nutation_rate_sail_vz.toml``,
        680-708 s); 0 leaves them out.
    """
    from .control.design import design_job, load_controller
    if not mpc_t_final >= 0:
        raise ParameterError(f"mpc_t_final must be >= 0 s, got {mpc_t_final!r}")
    if not repoint_t_final >= 0:
        raise ParameterError(f"repoint_t_final must be >= 0 s, got {repoint_t_final!r}")
    if not nutation_t_final >= 0:
        raise ParameterError(f"nutation_t_final must be >= 0 s, got {nutation_t_final!r}")
    from .export.codegen import check_c, export_c
    from .models import load_model
    from .reduction.held_out import held_out_text
    from .reduction.hub_job import hub_reduce_job
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    plant = load_model("ikaros", **{"mesh.n": mesh_n})
    scen = [{"name": "pulse_x", "type": "pulse", "axis": 0, "torque": 0.02, "t_on": 10.0,
             "t_off": 20.0},
            {"name": "nutation_0p5deg", "type": "nutation", "deg": 0.5}]
    red = hub_reduce_job(plant, out / "rom", order=order, t_held_out=t_held_out, scenarios=scen,
                         progress=progress, executor=executor, model_file="ikaros")
    t_red = time.perf_counter() - t0
    from .export.files import load_rom
    rom = load_rom(out / "rom")
    export_c(rom, out / "c")
    c_err = us = None
    if check_c_code:
        c_err = check_c(out / "c", rom)
        us = rhs_microseconds(out / "c", rom)
    over = {"plant.overrides": {"mesh.n": mesh_n}}
    nut = {"lqr": design_job("nutation_lqr_sail", out / "lqr",
                             overrides={**over, "design.model": f"rom:{out / 'rom'}"},
                             progress=progress),
           "rate": design_job("nutation_rate_sail", out / "rate", overrides=over,
                              progress=progress)}
    nut_dirs = {"lqr": "lqr", "rate": "rate"}

    def on_v_sail(runs, t_final, summaries, dirs):
        """Design jobs on their own (V-tether) plant at this mesh, ``t_final`` seconds."""
        for label, name, d in runs:
            vz = {**load_controller(name)["plant"]["overrides"], "mesh.n": mesh_n}
            dirs[label] = d
            summaries[label] = design_job(name, out / d, overrides={"plant.overrides": vz,
                                                                   "run.t_final": t_final},
                                          progress=progress)
    if nutation_t_final > 0:
        on_v_sail((("lqr, V tethers", "nutation_lqr_sail_vz", "lqr_vz"),
                   ("rate, V tethers", "nutation_rate_sail_vz", "rate_vz")),
                  nutation_t_final, nut, nut_dirs)
    mpc, mpc_dirs = {}, {}     # label -> summary, label -> its output directory
    if mpc_t_final > 0:
        for label, name, extra in (("reduced", "attitude_mpc_sail", {"design.model":
                                                                   f"rom:{out / 'rom'}"}),
                                   ("rigid", "attitude_mpc_sail_rigid", {})):
            mpc_dirs[label] = f"mpc_{label}"
            mpc[label] = design_job(name, out / mpc_dirs[label],
                                    overrides={**over, **extra, "run.t_final": mpc_t_final},
                                    progress=progress)
    if repoint_t_final > 0:
        on_v_sail((("reduced, V tethers", "attitude_mpc", "mpc_vz"),
                   ("rigid, V tethers", "attitude_mpc_rigid", "mpc_vz_rigid"),
                   ("reduced, V tethers, nonlinear MPC", "attitude_mpc_sail_vz_nmpc",
                    "mpc_vz_nmpc"),
                   ("full model (linearized), V tethers", "attitude_mpc_full", "mpc_vz_full")),
                  repoint_t_final, mpc, mpc_dirs)

    report = {
        "plant": {"model": "ikaros", "mesh.n": mesh_n, "dof": plant.ndof},
        "reduced_model": {"states": rom.nstates, "flexible": red["saved"]["order"],
                          "method": red["saved"]["method"], "build_s": t_red,
                          "held_out": red["held_out"]["scenarios"]},
        "export": {"dir": "c", "max_abs_c_minus_python": c_err, "rhs_us": us},
        "nutation": {
            label: {"initial_deg": s["metrics"]["nutation_initial_deg"],
                    "final_deg": s["metrics"]["nutation_final_deg"],
                    "t_final": s["metrics"]["t_final"],
                    "plant_overrides": s["plant_overrides"],
                    "decay_time_s": s["metrics"]["nutation_decay_time_s"],
                    "tail_rms_deg": s["metrics"]["nutation_tail_rms_deg"],
                    "torque_impulse_Nms": s["torque_impulse_Nms"],
                    "torque_max_used": s["torque_max_used"]}
            for label, s in nut.items()},
        "repointing": {
            label: {"design_model": s["design_model"], "t_final": s["metrics"]["t_final"],
                    "plant_overrides": s["plant_overrides"],
                    "pointing": s["controller"]["pointing"],
                    "initial_deg": s["metrics"]["pointing_initial_deg"],
                    "final_error_deg": s["metrics"]["pointing_final_error_deg"],
                    "settling_time_s": s["metrics"]["pointing_settling_time_s"],
                    "momentum_final_error_deg": s["metrics"]["pointing_momentum_final_error_deg"],
                    "momentum_settling_time_s": s["metrics"]["pointing_momentum_settling_time_s"],
                    "tip_deflection_peak_m": s["metrics"].get("tip_deflection_peak_m"),
                    "tip_deflection_bound_m": s["tip_deflection_max"],
                    "torque_impulse_Nms": s["torque_impulse_Nms"],
                    "solve_time_ms_median": s["solve_time_ms_median"],
                    "solve_time_ms_max": s["solve_time_ms_max"]}
            for label, s in mpc.items()},
        "wall_s": time.perf_counter() - t0,
        "figures": ["rom/hankel_values.png"] + [f"rom/{f}" for f in
                                                red["files"]["held_out_plots"].values()]
                   + [f"{d}/closed_loop.png" for d in nut_dirs.values()]
                   + [f"{mpc_dirs[label]}/closed_loop.png" for label in mpc],
    }
    (out / "report.json").write_text(json.dumps(report, indent=2, default=float))
    lines = [f"# sailctrl run: IKAROS-class sail, mesh.n = {mesh_n} ({plant.ndof} DOF)", "",
             f"Reduced model: {rom.nstates} states ({red['saved']['order']} flexible, "
             f"{red['saved']['method']}), built in {t_red:.0f} s.", "",
             "| held-out scenario | model | NRMSE hub rates | rates within 2 % for | nutation | "
             "tips | nutation frequency vs plant | nutation amplitude at the end vs plant | "
             "cost ratio | its own rates at more substeps |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, sc in red["held_out"]["scenarios"].items():
        for label, e in sc.items():
            if isinstance(e, dict):
                r = held_out_text(e)
                lines.append(f"| {name} | {label} | {r['rates']}{r['note']} | "
                             f"{r['within_2pct']} | {r['nutation']} | {r['tips']} | "
                             f"{r['frequency']} | {r['amplitude']} | {r['cost']} | "
                             f"{r['self']} |")
    lines.append("")
    lines.append("(nutation frequency: the model's mean frequency of the transverse hub rate against "
                 "the plant's; \"-\" where the run holds fewer than three periods after 30 s. "
                 "Amplitude at the end: the model's peak-to-peak over the plant's in the last four "
                 "periods, and the plant's own over its first four after 30 s; \"-\" for runs "
                 "shorter than eight periods.)")
    ctext = ("generated in c/, not compiled (sailctrl run --check-c, or sailctrl export)"
             if c_err is None else f"max |C - Python| = {c_err:.2g}, {us:.1f} us per "
                                   "right-hand side")
    lines += ["", f"Exported C: {ctext}.",
              "", "| nutation damping (FE sail) | from | final | time to 0.1 deg | tail RMS | "
                  "impulse |", "|---|---|---|---|---|---|"]
    for label, n in report["nutation"].items():
        dt = "not reached" if n["decay_time_s"] is None else f"{n['decay_time_s']:.0f} s"
        lines.append(f"| {label} | {n['initial_deg']:.2f} deg | {n['final_deg']:.3f} deg | {dt} "
                     f"| {n['tail_rms_deg']:.3f} deg | {n['torque_impulse_Nms']:.2f} N m s |")
    if mpc:
        lines += ["", "| 10 deg re-pointing, MPC (FE sail; linear unless named) | run | hub error at the end "
                      "| hub settled | H error at the end | H settled | peak tip (bound) | "
                      "impulse | solve median / max |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for label, r in report["repointing"].items():
            st, sth = (("not settled" if v is None else f"{v:.0f} s")
                       for v in (r["settling_time_s"], r["momentum_settling_time_s"]))
            bound = r["tip_deflection_bound_m"]
            tip = ("-" if r["tip_deflection_peak_m"] is None else
                   f"{r['tip_deflection_peak_m']:.2f} m"
                   + (f" ({bound:g} m)" if bound else ""))
            lines.append(f"| designed on {label} ({r['design_model']}; points the "
                         f"{r['pointing']}) | {r['t_final']:g} s | "
                         f"{r['final_error_deg']:.2f} deg | {st} | "
                         f"{r['momentum_final_error_deg']:.2f} deg | {sth} | {tip} | "
                         f"{r['torque_impulse_Nms']:.1f} N m s | {r['solve_time_ms_median']:.2f} / "
                         f"{r['solve_time_ms_max']:.2f} ms |")
    lines += ["", "Figures: " + ", ".join(report["figures"]), ""]
    (out / "report.md").write_text("\n".join(lines))
    return report
