"""Hub-frame reduction of the sail from full-order runs (issue 5).

Truths: the full finite-element plant (its natural frequencies about the spinning state from
the tangent, :func:`sailctrl.sail.modes.spinning_modes`, and its time responses), exact state
maps, and the run cache's bookkeeping.  Coarse mesh (``mesh.n = 2``, 249 DOF) and small
amplitudes keep the full runs to a fraction of a second each.
"""

import concurrent.futures as cf
import json
import subprocess
import sys

import numpy as np
import pytest

import sailctrl
from sailctrl.pipeline import nrmse
from sailctrl.reduction.held_out import _frequency_metrics
from sailctrl.reduction.hub_pipeline import (COMPARED, held_out_comparison, held_out_text,
                                             hub_frame_reduction)
from sailctrl.runcache import RunCache, run_cached


def _square(a, b):
    return {"y": np.array([a * a + b])}


def test_run_cache_reuses_finished_runs_and_redoes_broken_ones(tmp_path):
    tasks = [({"a": a}, (a, 1.0)) for a in range(5)]
    first = run_cached(_square, tasks, tmp_path, executor="serial", progress=False)
    assert [float(r["y"][0]) for r in first] == [a * a + 1.0 for a in range(5)]
    cache = RunCache(tmp_path)
    # an interrupted campaign: one run missing, one cut short mid-write
    (tmp_path / f"{RunCache.key({'a': 1})}.npz").unlink()
    (tmp_path / f"{RunCache.key({'a': 3})}.npz").write_bytes(b"PK\x03\x04 truncated")
    with cf.ThreadPoolExecutor(2) as ex:        # any concurrent.futures executor
        again = run_cached(_square, tasks, cache, executor=ex, progress=False)
    assert (cache.hits, cache.misses) == (3, 2)
    assert [float(r["y"][0]) for r in again] == [float(r["y"][0]) for r in first]
    third = RunCache(tmp_path)
    run_cached(_square, tasks, third, executor="serial", progress=False)
    assert (third.hits, third.misses) == (5, 0)


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    cache = tmp_path_factory.mktemp("runs")
    kw = dict(t_train=40.0, magnitude=0.05, hyper=False, cache=cache, executor="serial",
              progress=False)
    bt = hub_frame_reduction(plant, 12, method="balanced", **kw)
    pod = hub_frame_reduction(plant, 12, method="pod", **kw)
    return plant, bt, pod, cache


def test_state_maps_and_equilibrium(coarse):
    plant, bt, _, _ = coarse
    rom = bt.rom
    z = rom.reduce_state(plant.x_eq)
    np.testing.assert_allclose(z[4:], rom.z_eq[4:], atol=1e-7)     # rates, eta, eta_dot
    y_full = plant.outputs(plant.x_eq)
    q_full = y_full[:4] * np.sign(y_full[0])
    np.testing.assert_allclose(z[:4] * np.sign(z[0]), q_full, atol=1e-9)   # same attitude
    y_rom = np.asarray(rom.output(0.0, rom.z_eq, np.zeros(3))).ravel()
    for c in COMPARED:
        assert abs(y_rom[rom.output_labels.index(c)] - y_full[plant.output_labels.index(c)]) <= 1e-8
    # the balanced shapes are mass-orthonormal with zero hub rows
    Mq = np.asarray(plant.structure.mass)
    np.testing.assert_allclose(rom.V.T @ (Mq[:, None] * rom.V), np.eye(rom.k), atol=1e-9)
    assert bt.hsv is not None and np.all(np.diff(bt.hsv) <= 1e-12 * bt.hsv[0])
    assert bt.info["n_obs"] == 24 and bt.cache["misses"] == 6 + 2 * 24


def test_reduced_model_runs_as_a_closed_loop_plant(coarse):
    """A reduced model is a plant like any other for the closed-loop harness: the vector
    nutation measure (H in hub axes vs the spin axis, from the model's own angular momentum)
    reads 0.5 deg from the reduced 0.5 deg initial state (truth: the full plant's initial
    nutation; the reduction keeps the hub's rates exactly) and the rate feedback keeps the
    torque inside its bound."""
    from sailctrl.control import Actuators, RateFeedback, run_closed_loop
    from sailctrl.control.closed_loop import spin_axis_of
    plant, bt, _, _ = coarse
    rom = bt.rom
    z0 = rom.reduce_state(plant.initial_state(nutation_deg=0.5))
    res = run_closed_loop(rom, RateFeedback(1.0, 20.0, spin_axis=spin_axis_of(rom)), 10.0,
                          x0=z0, actuators=Actuators(torque_max=0.2))
    m = res.metrics
    assert m["nutation_measure"] == "angle(H in hub axes, spin axis)"
    assert m["nutation_initial_deg"] == pytest.approx(0.5, abs=0.02)
    assert max(m["torque_max_used"]) <= 0.2 + 1e-12
    with pytest.raises(sailctrl.errors.ShapeError, match="one state"):
        rom.body_angular_momentum(np.vstack([z0, z0]))


def test_reduced_frequencies_match_the_full_tangent(coarse):
    """The linearized reduced model's first four flexible frequencies (rad/s) are natural
    frequencies of the full plant about the spinning state (gyroscopic eigenproblem of the FE
    tangent), to 0.2 %.  The sail's symmetric pair at 0.083 rad/s is a double mode; the
    torque-impulse training excites one of the two."""
    from sailctrl.sail.modes import spinning_modes
    plant, bt, pod, _ = coarse
    full = np.asarray(spinning_modes(plant, n_modes=10).frequencies)
    for red in (bt, pod):
        A = np.asarray(red.rom.linearize_matrices()[0])[4:, 4:]    # rates + flexible part
        ev = np.linalg.eigvals(A)
        w = np.sort(np.abs(ev.imag[ev.imag > 1e-6]))[:4]
        rel = [np.min(np.abs(full - wi)) / wi for wi in w]
        assert max(rel) <= 2e-3, (w, full)
        assert abs(w[0] - full[0]) <= 2e-3 * full[0]                # the lowest mode itself


def test_held_out_nutation_against_the_full_plant(coarse):
    """A 0.2 deg nutation (not a training scenario), 40 s, 12 shapes trained on 40 s impulse
    runs: NRMSE against the full plant, measured hub rates / tips: balanced 7.9 % / 4.3 %, POD
    5.1 % / 3.3 % (bound 12 %).  (24 POD shapes from 60 s runs over 100 s: 1.7 % / 1.3 %.)"""
    plant, bt, pod, cache = coarse
    cmp = held_out_comparison(plant, {"bt": bt.rom, "pod": pod.rom},
                              [{"name": "nut", "type": "nutation", "deg": 0.2}], t_final=40.0,
                              cache=cache, executor="serial", progress=False)
    e = cmp["scenarios"]["nut"]
    assert e["full_status"] == 0
    for label in ("bt", "pod"):
        assert e[label]["status"] == 0 and e[label]["complete"]
        assert e[label]["compared_until_s"] == 40.0 and e[label]["cost_ratio"] > 0
        assert e[label]["nrmse_rates"] <= 0.12
        assert e[label]["nrmse_tips"] <= 0.12
        # the console's per-axis hub rates: each axis' NRMSE recomputed from the series, the
        # worst of them the entry's nrmse_rates
        ser = cmp["series"]["nut"]
        axes = nrmse(ser[label][:, :3], ser["full"][:, :3])
        assert np.max(axes) == pytest.approx(e[label]["nrmse_rates"], rel=1e-12)
        assert held_out_text(e[label])["rates_axes"] == \
            "wx / wy / wz " + " / ".join(f"{100 * v:.1f}" for v in axes) + " %"
        # the nutation frequency entry is that of the series (None: 40 s hold too few periods)
        assert e[label]["frequency"] == _frequency_metrics(ser["t"], ser[label], ser["full"])


def test_frequency_metrics_pick_the_swinging_rate_and_recover_the_error():
    """Synthetic hub rates (the COMPARED columns): wy swings 3x wx, the model's nutation 0.1 %
    fast.  Truth: the entry is wy's, the error 1e-3 (to 1e-6), the period 47 s; a model that
    went NaN, or a run too short for three oscillations after 30 s, has none."""
    t = np.arange(0.0, 2000.0 + 1e-9, 1.0)
    w = 2 * np.pi / 47.0
    ref = np.zeros((len(t), len(COMPARED)))
    ref[:, 0], ref[:, 1] = 0.001 * np.cos(w * t), 0.003 * np.sin(w * t)
    y = ref.copy()
    y[:, 0], y[:, 1] = 0.001 * np.cos(w * 1.001 * t), 0.003 * np.sin(w * 1.001 * t)
    fr = _frequency_metrics(t, y, ref)
    assert fr["output"] == "wy"
    assert fr["frequency_error"] == pytest.approx(1e-3, abs=1e-6)
    assert fr["period_ref_s"] == pytest.approx(47.0, rel=1e-5)
    assert "+0.100 % (wy, period 47.0 s)" == held_out_text(
        {"nrmse_rates": 0.0, "nrmse_nutation": 0.0, "nrmse_tips": 0.0, "frequency": fr})["frequency"]
    # the same envelope: the amplitude ratio at the end and the truth's own are 1, to the 1 s
    # sampling of the peaks (1 - cos(w / 2) = 2.2e-3)
    assert fr["amplitude_ratio_end"] == pytest.approx(1.0, abs=5e-3)
    assert fr["decay_ref"] == pytest.approx(1.0, abs=5e-3)
    # a truth that loses two thirds of its swing at 1000 s, a model that keeps it: 3x at the
    # end (the same sinusoid scaled, exact), the truth's end against its start 1/3 (to the
    # 1 s sampling of the 47 s period's peaks)
    damped = ref.copy()
    damped[t >= 1000.0, :2] /= 3.0
    fd = _frequency_metrics(t, ref, damped)
    assert fd["output"] == "wy"
    assert fd["amplitude_ratio_end"] == pytest.approx(3.0, rel=1e-12)
    assert fd["decay_ref"] == pytest.approx(1 / 3, rel=5e-3)
    assert held_out_text({"nrmse_rates": 0.0, "nrmse_nutation": 0.0, "nrmse_tips": 0.0,
                          "frequency": fd})["amplitude"] == "3.00x (truth 0.33x its start)"
    # a run of fewer than eight periods after 30 s has a frequency but no end amplitude
    fs = _frequency_metrics(t[:400], y[:400], ref[:400])
    assert fs["amplitude_ratio_end"] is None and held_out_text(
        {"nrmse_rates": 0.0, "nrmse_nutation": 0.0, "nrmse_tips": 0.0,
         "frequency": fs})["amplitude"] == "-"
    bad = y.copy()
    bad[500:, 1] = np.nan
    assert _frequency_metrics(t, bad, ref) is None
    assert _frequency_metrics(t[:100], y[:100], ref[:100]) is None


def test_held_out_self_check_is_the_run_against_itself_at_more_substeps(coarse):
    """``self_check``: each reduced run is repeated at 4x (here 3x) its substeps and judged
    against that run.  Truth: the entry is the NRMSE of the two runs recomputed here, the
    finer run is RK4 at the stated substeps, and at 0.2 deg RK4's own error is small (under
    1e-3 of the hub rates' swing); None turns it off; a bad factor is named."""
    from sailctrl.integrate_batch import CasadiRK
    from sailctrl.pipeline import nrmse
    plant, bt, _, cache = coarse
    sc = [{"name": "nut", "type": "nutation", "deg": 0.2}]
    kw = dict(t_final=40.0, cache=cache, executor="serial", progress=False)
    cmp = held_out_comparison(plant, {"bt": bt.rom}, sc, self_check=3, **kw)
    e, yr = cmp["scenarios"]["nut"]["bt"], cmp["series"]["nut"]["bt"]
    chk = e["self_check"]
    assert chk["substeps"] == 3 * e["substeps"] and chk["status"] == 0 and chk["complete"]
    x0 = bt.rom.reduce_state(plant.initial_state(nutation_deg=0.2))
    fine = sailctrl.simulate(bt.rom, 40.0, dt=1.0, x0=x0,
                             integrator=CasadiRK("rk4", substeps=chk["substeps"]))
    yf = fine.y[:, [bt.rom.output_labels.index(c) for c in COMPARED]]
    d = nrmse(yr, yf)
    assert chk["nrmse_rates"] == pytest.approx(d[:3].max(), rel=1e-9)
    assert chk["nrmse_tips"] == pytest.approx(d[4:].max(), rel=1e-9)
    assert 0.0 < chk["nrmse_rates"] < 1e-3
    # simulate(..., substeps=N) keeps the model's own scheme (RK4 here), at N substeps
    mine = sailctrl.simulate(bt.rom, 40.0, dt=1.0, x0=x0, substeps=chk["substeps"])
    np.testing.assert_array_equal(mine.x, fine.x)
    assert mine.info["method"] == "rk4" and mine.info["substeps"] == chk["substeps"]
    off = held_out_comparison(plant, {"bt": bt.rom}, sc, self_check=None, **kw)
    assert off["scenarios"]["nut"]["bt"]["self_check"] is None
    with pytest.raises(ValueError, match="self_check"):
        held_out_comparison(plant, {"bt": bt.rom}, sc, self_check=-2, **kw)


def test_held_out_against_a_reference_plant(coarse):
    """``reference``: the truth of a comparison.  The same plant as reference gives exactly
    the comparison without one and a zero plant-vs-reference error; the plant at half its
    step is judged by the NRMSE of the two runs themselves, and the reduced model against
    the reference run (recomputed here from the series)."""
    from sailctrl.pipeline import nrmse
    plant, bt, _, cache = coarse
    sc = [{"name": "nut", "type": "nutation", "deg": 0.2}]
    kw = dict(t_final=40.0, cache=cache, executor="serial", progress=False)
    plain = held_out_comparison(plant, {"bt": bt.rom}, sc, **kw)
    same = held_out_comparison(plant, {"bt": bt.rom}, sc, reference=plant, **kw)
    pv = same["scenarios"]["nut"]["reference"]["plant_vs_reference"]
    assert pv["nrmse_rates"] == 0.0 and pv["complete"] and pv["compared_until_s"] == 40.0
    timing = {"wall_s", "wall_s_min", "prepare_s", "first_run_s", "cost_ratio"}
    assert plain["scenarios"]["nut"]["bt"]["first_run_s"] > 0      # the untimed first run
    assert ({k: v for k, v in same["scenarios"]["nut"]["bt"].items() if k not in timing}
            == {k: v for k, v in plain["scenarios"]["nut"]["bt"].items() if k not in timing})
    half = sailctrl.load_model("ikaros", **{"mesh.n": 2, "simulation.dt": 0.25})
    cmp = held_out_comparison(plant, {"bt": bt.rom}, sc, reference=half, **kw)
    e, ser = cmp["scenarios"]["nut"], cmp["series"]["nut"]
    np.testing.assert_array_equal(ser["plant"], plain["series"]["nut"]["full"])
    d = nrmse(ser["plant"], ser["full"])
    assert e["reference"]["plant_vs_reference"]["nrmse_rates"] == pytest.approx(d[:3].max())
    assert 0.0 < d[:3].max() < 0.05              # the step matters, a little, at 0.2 deg
    r = nrmse(ser["bt"], ser["full"])
    assert e["bt"]["nrmse_rates"] == pytest.approx(r[:3].max())
    assert e["bt"]["nrmse_tips"] == pytest.approx(r[4:].max())
    assert e["bt"]["cost_ratio"] == pytest.approx(e["full_wall_s"] / e["bt"]["wall_s"])
    with pytest.raises(ValueError, match="reference must be the same plant"):
        held_out_comparison(plant, {}, sc, reference=sailctrl.load_model("rods5"), **kw)
    # another sail with the same structure and equilibrium (solar pressure does not move it)
    srp = sailctrl.load_model("ikaros", **{"mesh.n": 2, "srp.enabled": True})
    with pytest.raises(ValueError, match=r"in \[simulation\] only .* differs in srp.enabled"):
        held_out_comparison(plant, {}, sc, reference=srp, **kw)
    with pytest.raises(ValueError, match="labels \\['plant'\\] are taken"):
        held_out_comparison(plant, {"plant": bt.rom}, sc, **kw)


def test_saved_hub_model_reloads_and_maps_full_states(coarse, tmp_path):
    plant, bt, _, _ = coarse
    bt.rom.save(tmp_path / "rom")
    back = sailctrl.load_rom(tmp_path / "rom")
    x = plant.initial_state(nutation_deg=0.5)
    np.testing.assert_array_equal(back.reduce_state(x), bt.rom.reduce_state(x))
    z = back.reduce_state(x)
    np.testing.assert_array_equal(back.dynamics(0.0, z, np.zeros(3)),
                                  bt.rom.dynamics(0.0, z, np.zeros(3)))


def test_bad_arguments_are_named(coarse):
    plant, *_ = coarse
    with pytest.raises(ValueError, match="method"):
        hub_frame_reduction(plant, 4, method="krylov", progress=False)
    with pytest.raises(ValueError, match="obs_scale"):
        hub_frame_reduction(plant, 4, obs_scale=-1.0, progress=False)
    with pytest.raises(ValueError, match="rank"):
        hub_frame_reduction(plant, 10 ** 5, method="pod", t_train=2.0, cache=None,
                            executor="serial", progress=False)


def test_sailctrl_reduce_command_on_the_sail(tmp_path):
    """``sailctrl reduce models/ikaros.toml`` runs the hub-frame pipeline end to end."""
    out = tmp_path / "rom"
    cmd = [sys.executable, "-m", "sailctrl", "reduce", "ikaros", "--set", "mesh.n=2",
           "--set", "reduction.magnitudes=[0.05]", "--order", "4", "--t-final", "20",
           "--held-out-t-final", "20", "--truth-dt", "0.25", "--out", str(out), "--quiet"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    # the held-out truth at a 0.25 s step, the plant's own 0.5 s step reported against it
    assert summary["held_out"]["truth"]["dt_s"] == 0.25
    assert summary["held_out"]["plant_step"]["dt_s"] == 0.5
    pv = summary["held_out"]["scenarios"]["pulse_x"]["reference"]["plant_vs_reference"]
    assert 0.0 < pv["nrmse_rates"] < 0.5 and pv["complete"]
    assert "against its 0.25 s truth" in res.stdout
    assert summary["saved"]["order"] == 4 and summary["dof"] == 249
    assert set(summary["held_out"]["scenarios"]) == {"pulse_x", "pulse_y", "pulse_z",
                                                      "nutation_5deg"}
    for f in ["hankel_values.png", "held_out_pulse_x.png"]:
        assert (out / f).stat().st_size > 10_000
    rom = sailctrl.load_rom(out)
    assert rom.nstates == 7 + 2 * (3 + 4) and rom.k == 4      # film rotation + 4 shapes


def test_sailctrl_reduce_names_a_bad_truth_step(tmp_path):
    """--truth-dt: a step that is not positive, or a model that is not a spinning sail, is
    refused with the option named, before anything runs or is written."""
    for model, dt, says in (("ikaros", "-0.25", "--truth-dt must be a positive number"),
                            ("ikaros", "nan", "--truth-dt must be a positive number"),
                            ("ikaros", "0.5", "must be finer than the plant's own step (0.5 s)"),
                            ("rods5", "0.1", "--truth-dt is for hub-frame models")):
        out = tmp_path / f"{model}{dt}"
        extra = ["--set", "mesh.n=2"] if model == "ikaros" else []
        res = subprocess.run([sys.executable, "-m", "sailctrl", "reduce", model, *extra,
                              "--truth-dt", dt, "--out", str(out), "--quiet"],
                             capture_output=True, text=True, timeout=300)
        assert res.returncode != 0 and says in res.stderr, res.stderr[-1000:]
        assert not out.exists()


@pytest.mark.slow
def test_sailctrl_reduce_with_solar_pressure_runs_the_reflectivity_pattern(tmp_path):
    """The issue's fifth held-out run from the command line: the coarse sail with solar
    pressure and reflectivity devices (``models/ikaros_srp.toml``, which extends the default
    sail; ``--set mesh.n=2``).  Truth: the full plant over 200 s
    with petal 1's devices diffuse - the 6-shape model within 3 % (measured 1.1 %), its own run
    at 4x the substeps within 1e-3 of it (measured 3e-5, a smooth run); the pressure is
    hyper-reduced (fewer than the 84 triangles), the saved model carries refl1..refl4."""
    out = tmp_path / "rom"
    cmd = [sys.executable, "-m", "sailctrl", "reduce", "ikaros_srp", "--set", "mesh.n=2",
           "--order", "6", "--t-final", "60",
           "--held-out-t-final", "200", "--out", str(out), "--quiet"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    hy = summary["info"]["srp_ecsw"]
    assert 0 < hy["selected"] < hy["elements"] == 84 and hy["residual"] <= 2e-3
    e = summary["held_out"]["scenarios"]["reflectivity_refl1"]["balanced 6"]
    assert e["complete"] and e["nrmse_rates"] <= 0.03
    assert e["self_check"]["nrmse_rates"] <= 1e-3
    rom = sailctrl.load_rom(out)
    assert rom.input_labels == ["tx", "ty", "tz", "refl1", "refl2", "refl3", "refl4"]


@pytest.mark.slow
def test_sailctrl_run_writes_one_report(tmp_path):
    """``sailctrl run``: reduce the coarse sail (held-out hub rates within 2 % of the full
    plant), export its C, run the LQG designed on the reduced model and the rate-feedback
    baseline against the FE sail (default sail, 2 deg; V-tether sail, 5 deg), and the 10 deg MPC
    re-pointing designed on the reduced model and on the rigid equivalent (default sail and
    V-tether sail); one report.
    The rigid design's weakness is measured, not assumed: it cannot see the film, and its
    tips swing past the 0.5 m bound (2.2 m measured within 20 s), while the design on the
    reduced model keeps them near it (0.54 m)."""
    out = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "sailctrl", "run", "--out", str(out),
                          "--t-held-out", "60", "--mpc-t-final", "60", "--quiet"],
                         capture_output=True, text=True, timeout=1200)
    assert res.returncode == 0, res.stderr[-2000:]
    rep = json.loads((out / "report.json").read_text())
    # film frame: attitude, rates, film rotation and 12 shapes, with their rates
    assert rep["plant"]["dof"] == 249 and rep["reduced_model"]["states"] == 7 + 2 * (3 + 12)
    # truth: the full plant on the held-out pulse and nutation (measured 0.4 / 0.8 % at 200 s)
    rates = [e["nrmse_rates"] for sc in rep["reduced_model"]["held_out"].values()
             for e in sc.values() if isinstance(e, dict) and "nrmse_rates" in e]
    assert len(rates) == 4 and max(rates) <= 0.02
    for label in ("lqr", "rate"):
        n = rep["nutation"][label]
        assert abs(n["initial_deg"] - 2.0) <= 1e-6          # the requested initial nutation
        assert max(n["torque_max_used"]) <= 0.2 + 1e-12     # inside the actuator bound
        assert n["final_deg"] < 0.5                         # damped in the FE sail
    # the V-tether sail (default --nutation-t-final 1000 s): 5 deg below 0.1 deg, the LQG on
    # the reduced model first (measured 546-571 s vs 708 s), same 0.2 N m bound
    nl, nr = rep["nutation"]["lqr, V tethers"], rep["nutation"]["rate, V tethers"]
    for n in (nl, nr):
        assert abs(n["initial_deg"] - 5.0) <= 0.01 and n["decay_time_s"] is not None
        assert max(n["torque_max_used"]) <= 0.2 + 1e-12
    assert nl["decay_time_s"] < nr["decay_time_s"]
    rp = rep["repointing"]
    assert rp["rigid"]["tip_deflection_peak_m"] > 2.0 * rp["rigid"]["tip_deflection_bound_m"]
    assert rp["reduced"]["tip_deflection_peak_m"] < 1.25 * rp["reduced"]["tip_deflection_bound_m"]
    for r in rp.values():
        assert abs(r["initial_deg"] - 10.0) < 0.1
    # the V-tether sail (default --repoint-t-final 800 s): the reduced design re-points the
    # angular momentum (measured: within 0.5 deg from 570 s) with the tips near the bound; the
    # rigid one swings them past twice the bound (1.22 m)
    vz, vzr = rp["reduced, V tethers"], rp["rigid, V tethers"]
    assert vz["pointing"] == "angular momentum"
    assert vz["momentum_settling_time_s"] is not None and vz["momentum_final_error_deg"] < 0.5
    assert vz["tip_deflection_peak_m"] < 1.25 * vz["tip_deflection_bound_m"]
    assert vzr["tip_deflection_peak_m"] > 2.0 * vzr["tip_deflection_bound_m"]
    # and by nonlinear MPC on the reduced model (ROS2 stages since session 13: measured 528 s,
    # tips 0.578 m, no fallback; with RK4 stages 50-133 of 400 roll-outs went non-finite)
    vzn = rp["reduced, V tethers, nonlinear MPC"]
    assert vzn["momentum_settling_time_s"] is not None and vzn["momentum_final_error_deg"] < 0.5
    assert vzn["tip_deflection_peak_m"] < 1.25 * vzn["tip_deflection_bound_m"]
    # and on the full FE sail linearized, the offline reference (measured 624 s, tips 0.501 m)
    vzf = rp["full model (linearized), V tethers"]
    assert vzf["design_model"] == "linearized"
    assert vzf["momentum_settling_time_s"] is not None and vzf["momentum_final_error_deg"] < 0.5
    assert vzf["tip_deflection_peak_m"] < 1.1 * vzf["tip_deflection_bound_m"]
    assert (out / "c" / "rom.c").stat().st_size > 1000
    for f in rep["figures"]:
        assert (out / f).stat().st_size > 10_000
    assert "nutation damping" in (out / "report.md").read_text()


def test_run_budget_stops_a_run_reports_it_and_caches_nothing(tmp_path):
    """A wall-clock budget per full-order run: the reduction fails with a message naming the
    budget instead of hanging, and the stopped runs are not cached (a rerun redoes them)."""
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    with pytest.raises(sailctrl.errors.ParameterError, match="wall-clock budget"):
        hub_frame_reduction(plant, 4, method="pod", t_train=20.0, magnitude=0.05, hyper=False,
                            cache=tmp_path, executor="serial", progress=False,
                            run_budget_s=0.0)
    assert not list(tmp_path.glob("*.npz"))
    assert plant.integrator.deadline is None                 # the budget does not linger
    red = hub_frame_reduction(plant, 4, method="pod", t_train=20.0, magnitude=0.05,
                              hyper=False, cache=tmp_path, executor="serial", progress=False,
                              run_budget_s=600.0)
    assert red.cache["misses"] == 6 and len(list(tmp_path.glob("*.npz"))) == 6


def test_order_for_tol_is_the_smallest_order_with_a_small_enough_hankel_tail():
    """``sailctrl reduce --tol`` on a hub-frame model: the smallest ``k`` with ``sum(hsv[k:])
    / sum(hsv) <= tol`` (hand values: hsv 4, 2, 1, 1 sum to 8; tails 4/8, 2/8, 1/8, 0)."""
    from sailctrl.reduction.hub_job import order_for_tol
    hsv = [4.0, 2.0, 1.0, 1.0]
    for tol, k, tail in ((0.6, 1, 0.5), (0.5, 1, 0.5), (0.3, 2, 0.25), (0.2, 3, 0.125),
                         (0.1, 4, 0.0), (1e-12, 4, 0.0)):
        got = order_for_tol(hsv, tol)
        assert (got["order"], got["tail"], got["tol"]) == (k, pytest.approx(tail), tol)
    for bad in (0.0, -1.0, float("nan"), "0.1"):
        with pytest.raises(ValueError, match="tol"):
            order_for_tol(hsv, bad)
    with pytest.raises(ValueError, match="no Hankel values.*give an order"):
        order_for_tol(None, 0.1)


def test_a_held_out_run_of_100_s_or_less_has_no_horizon():
    """The 2 % / 5 % horizons are judged from 100 s on: a 50 s comparison has none (it said
    'within 2 % for whole run' beside a 26 % NRMSE), a 300 s one that never leaves 2 % has
    the whole run."""
    from sailctrl.reduction.held_out import _held_out_metrics, held_out_text
    from sailctrl.reduction.hub_runs import COMPARED
    for t_end, off, hz, text in ((50.0, 0.3, None, "- (judged from 100 s on)"),
                                 (300.0, 0.0, 300.0, "whole run")):
        t = np.arange(0.0, t_end + 0.5, 1.0)
        ref = np.column_stack([np.sin(0.1 * t + k) for k in range(len(COMPARED))])
        y = ref.copy()
        y[:, :3] = np.sin(0.1 * t[:, None] + off + np.arange(3))
        m = _held_out_metrics(t, y, ref, 1.0, len(t))
        assert m["rates_horizon_s"]["2pct"] == hz and m["rates_horizon_s"]["5pct"] == hz
        assert held_out_text(m)["within_2pct"] == text
