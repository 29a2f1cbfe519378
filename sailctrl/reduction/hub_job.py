"""``sailctrl reduce`` for spinning finite-element plants: the hub-frame pipeline and its products.

:func:`hub_reduce_job` runs :func:`~sailctrl.reduction.hub_pipeline.hub_frame_reduction`
(training runs, POD, position balancing in the POD subspace, ECSW) for a
balanced and a POD model, keeps the balanced one (or ``method``), saves it
(``sailctrl.load_rom(out)``), and writes:

* ``hankel_values.png`` -- Hankel values of the balancing and POD energies;
* ``held_out_<scenario>.png`` -- hub rates and a tip deflection, full vs reduced,
  on scenarios the reduction never saw (``held_out_comparison``);
* ``summary.json`` -- sizes, timings (training, cache reuse), NRMSE per
  scenario and output group, wall-time ratios.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..errors import ParameterError, finite_number
from .held_out import default_scenarios, held_out_comparison
from .hub_pipeline import COMPARED, hub_frame_reduction

__all__ = ["hub_reduce_job", "is_hub_plant"]


def is_hub_plant(plant):
    """True for 3-D finite-element plants with a rigid hub and hub-torque inputs."""
    s = getattr(plant, "structure", None)
    return bool(s is not None and getattr(s, "dim", 0) == 3 and getattr(s, "rigid_bodies", None)
                and all(i.kind == "torque" for i in s.inputs))


def _plots(out, red_b, red_p, cmp, order, plant_name):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    if red_b is not None and red_b.hsv is not None:
        h = red_b.hsv / red_b.hsv.sum()
        k = np.arange(1, len(h) + 1)
        axes[0].bar(k, h, color=["tab:blue" if i < order else "tab:gray" for i in range(len(h))])
        axes[0].axvline(order + 0.5, color="k", ls="--", lw=1, label=f"kept: {order}")
        axes[0].set_yscale("log")
        axes[0].set_xlabel("index $i$")
        axes[0].set_ylabel(r"$\sigma_i / \sum_j \sigma_j$ [-]")
        axes[0].set_title("Hankel values (position balancing in the POD subspace)", fontsize=9)
        axes[0].legend(fontsize=8)
        axes[0].grid(True, which="both", alpha=0.3)
    red = red_b or red_p
    e = red.pod_sv ** 2
    cum = 1.0 - np.cumsum(e) / e.sum()
    n = min(len(cum), 40)
    axes[1].semilogy(np.arange(1, n + 1), np.maximum(cum[:n], 1e-16), "o-", ms=3)
    axes[1].axvline(order, color="k", ls="--", lw=1)
    axes[1].set_xlabel("POD modes kept $r$")
    axes[1].set_ylabel(r"energy not captured $1 - \sum_{i \leq r} s_i^2 / \sum s_i^2$")
    axes[1].set_title("POD of the training snapshots (mass-weighted)", fontsize=9)
    axes[1].grid(True, which="both", alpha=0.3)
    fig.suptitle(f"{plant_name}: hub-frame reduction")
    fig.tight_layout()
    fig.savefig(out / "hankel_values.png", dpi=120)
    plt.close(fig)
    files = {}
    for name, ser in cmp["series"].items():
        t = ser["t"]
        fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
        panels = [(0, "wx", "$\\omega_x$ [rad/s]"), (1, "wy", "$\\omega_y$ [rad/s]"),
                  (4, "tip1_w", "tip 1 out-of-plane [m]")]
        for ax, (j, lab, ylab) in zip(axes, panels):
            ax.plot(t, ser["full"][:, j], "k", lw=2,
                    label="full order, truth step" if "plant" in ser else "full order")
            for label, y in ser.items():
                if label in ("t", "full"):
                    continue
                ax.plot(t[:len(y)], y[:, j], ":" if label == "plant" else "--", lw=1.2,
                        label="full order, its own step" if label == "plant" else label)
            ax.set_ylabel(ylab)
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize=8)
        axes[-1].set_xlabel("time [s]")
        axes[0].set_title(f"held-out scenario {name}: full plant vs reduced models")
        fig.tight_layout()
        fn = f"held_out_{name}.png"
        fig.savefig(out / fn, dpi=110)
        plt.close(fig)
        files[name] = fn
    return files


def _step_of(plant):
    """The energy-momentum step (s) a plant's runs take, when it says."""
    opts = getattr(plant, "integrator_options", None) or {}
    return {"dt_s": opts.get("max_step"), "tol": opts.get("tol")}


def order_for_tol(hsv, tol):
    """``{"tol", "order", "tail"}``: the smallest order ``k >= 1`` whose Hankel tail
    ``sum(hsv[k:]) / sum(hsv)`` is at most ``tol`` (hub-frame Hankel values: only their
    ratios mean something), at most ``len(hsv)``."""
    tol = finite_number("tol", tol, minimum=0.0, strict=True)
    h = np.asarray(hsv if hsv is not None else [], dtype=float)
    if not h.size or not h.sum() > 0:
        raise ParameterError("tol: the reduction has no Hankel values to choose the order from "
                             "(give an order)")
    tail = np.concatenate([np.cumsum(h[::-1])[::-1], [0.0]]) / h.sum()
    k = int(next(i for i in range(1, len(h) + 1) if tail[i] <= tol))
    return {"tol": tol, "order": k, "tail": float(tail[k])}


def hub_reduce_job(plant, out, *, order=None, method="balanced", compare_orders=None,
                   t_train=None, magnitude=None, t_held_out=None, scenarios=None,
                   hyper=False, cache=None, executor=None, progress=True, model_file=None,
                   reference=None, tol=None, dt=None):
    """Hub-frame reduction of ``plant`` with products under ``out`` (see module docstring).

    Parameters
    ----------
    plant : a spinning finite-element plant (:func:`is_hub_plant`)
    out : path
    order : int, optional
        Flexible coordinates of the saved model (default the model file's).
    method : {"balanced", "pod"}
        Which model is saved; both are compared on the held-out scenarios.
    compare_orders : list of int, optional
        Further orders compared on the held-out scenarios (balanced).
    t_train, magnitude : float, optional
        Training horizon (s) and torque impulse (N m s).
    dt : float, optional
        Sample step of the training runs (default the model file's ``reduction.dt``).
    tol : float, optional
        Instead of ``order``: the smallest order whose Hankel tail ``sum(hsv[k:]) /
        sum(hsv)`` is at most ``tol`` (``sailctrl reduce --tol``), among the Hankel values
        of a balancing at the model file's order (2x that order of them; the hub-frame
        Hankel values are of outputs normalized by their training RMS, so only their
        ratios mean something).  Said in ``summary["order_for_tol"]``.
    t_held_out : float, optional
        Horizon of the held-out scenarios (default the model file's
        ``simulation.t_final``).
    scenarios : list of dict, optional
        Held-out scenarios (default
        :func:`~sailctrl.reduction.held_out.default_scenarios`).
    hyper : bool
        ECSW hyper-reduction of the elastic forces (default False: on the sail's bases ECSW
        keeps 3-7 elements and shifts the frequencies, NRMSE ~50 %; README).
    cache : path, optional
        Run cache (default ``out/runs``): rerunning after an interruption
        reuses every finished full-order run.
    executor : concurrent.futures.Executor, optional
    progress : bool
    reference : plant, optional
        The held-out runs' truth when ``plant``'s own step is not converged: the same model
        at a finer step (``sailctrl reduce --truth-dt``); see
        :func:`~sailctrl.reduction.held_out.held_out_comparison`.

    Returns
    -------
    dict
        The summary (also ``out/summary.json``).
    """
    if not is_hub_plant(plant):
        raise ParameterError("hub_reduce_job needs a 3-D finite-element plant with a rigid hub "
                             "and hub-torque inputs (e.g. models/ikaros.toml)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "runs" if cache is None else cache
    cfg = getattr(plant, "config", {}) or {}
    red_cfg = cfg.get("reduction", {})
    order = int(red_cfg.get("order", 12) if order is None else order)
    t_held_out = float(cfg.get("simulation", {}).get("t_final", 2000.0)
                       if t_held_out is None else t_held_out)
    t0 = time.perf_counter()
    kw = dict(t_train=t_train, magnitude=magnitude, cache=cache, executor=executor,
              progress=progress, hyper=hyper, dt=dt)
    red_b = hub_frame_reduction(plant, order, method="balanced", **kw)
    by_tol = None
    if tol is not None:
        by_tol = order_for_tol(red_b.hsv, tol)
        if by_tol["order"] != order:
            order = by_tol["order"]
            red_b = hub_frame_reduction(plant, order, method="balanced", **kw)
    t_build = time.perf_counter() - t0
    red_p = hub_frame_reduction(plant, order, method="pod", **kw)
    roms = {f"balanced {order}": red_b.rom, f"POD {order}": red_p.rom}
    for k in sorted(set(compare_orders or red_cfg.get("compare_orders", []) or [])):
        if k != order:
            roms[f"balanced {k}"] = hub_frame_reduction(plant, k, method="balanced", **kw).rom
    saved = red_b if method == "balanced" else red_p
    saved.rom.model_file = model_file or getattr(plant, "model_file", None)
    saved.rom.save(out)
    scen = default_scenarios(plant, t_held_out) if scenarios is None else scenarios
    cmp = held_out_comparison(plant, roms, scen, t_final=t_held_out, cache=cache,
                              executor=executor, progress=progress, reference=reference)
    files = _plots(out, red_b, red_p, cmp, order, plant.name)
    summary = {
        "model": saved.rom.model_file, "full_states": plant.nstates, "dof": plant.structure.ndof,
        "saved": {"method": saved.method, "order": saved.order, "nstates": saved.rom.nstates,
                  "ecsw": saved.info.get("ecsw"), "closure": saved.info.get("closure"),
                  "linear_tethers": bool(saved.info.get("linear_tethers", False)),
                  "damping": saved.info.get("damping", "linear"),
                  "input_shapes": saved.info.get("input_shapes"),
                  "manifold": saved.info.get("manifold", {"kind": "linear"})},
        "order_for_tol": by_tol,
        "hsv": None if red_b.hsv is None else red_b.hsv.tolist(),
        "hsv_normalized": None if red_b.hsv is None else (red_b.hsv / red_b.hsv.sum()).tolist(),
        "pod_energy_not_captured": (1 - np.cumsum(red_b.pod_sv ** 2)
                                    / np.sum(red_b.pod_sv ** 2))[:40].tolist(),
        "choice": ("balanced (Hankel values rank shapes by input-to-output importance)"
                   if method == "balanced" else "POD (energy of the training snapshots)"),
        "build_seconds_balanced": t_build, "timings_balanced": red_b.timings,
        "cache": red_b.cache, "info": red_b.info,
        "held_out": {"t_final": t_held_out, "outputs": COMPARED, "scenarios": cmp["scenarios"],
                     "truth": _step_of(plant if reference is None else reference),
                     "plant_step": _step_of(plant)},
        "files": {"rom": ".", "hankel_plot": "hankel_values.png", "held_out_plots": files},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    return summary
