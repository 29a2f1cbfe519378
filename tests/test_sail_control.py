"""Issue 6 on the coarse finite-element sail (mesh.n = 2, 249 DOF): pointing MPC designed on the
reduced model vs on the rigid-body equivalent, and robustness of the reduced-model LQG.

Fast tests check the rigid-body design model and the nominal-design/perturbed-plant wiring
against hand truths; the slow ones run closed loops against the FE sail (each under ~3 min on
2 busy cores).  Numbers measured in full runs are in README.md and docs/results/sail_mpc.json.
"""

import json

import numpy as np
import pytest

import sailctrl
from sailctrl.control import Actuators, run_closed_loop
from sailctrl.control.design import (build_controller, design_job, load_controller,
                                     resolve_design_model, rigid_equivalent)
from sailctrl.control.linear import spin_linearization
from sailctrl.systems import operating_point

HUB_PLUS_10 = [[72.6, 0.0, 0.55], [0.0, 75.9, 0.0], [0.55, 0.0, 100.1]]


@pytest.fixture(scope="module")
def sail():
    return sailctrl.load_model("ikaros", **{"mesh.n": 2})


def test_vector_nutation_measure_is_zero_at_equilibrium_and_the_initial_nutation(sail):
    """Truth: at the spinning relative equilibrium H lies along the spin axis (the hub rates'
    direction, 1.04 deg off body z), so the vector measure and the ``nutation`` output (hub
    spin axis vs H) read 0 there; from ``initial_state(nutation_deg=2)`` both read 2 deg to
    the tilt's second order (the initial state sets the cone-angle difference)."""
    from sailctrl.control.closed_loop import nutation_deviation_deg, spin_axis_of
    s = spin_axis_of(sail)
    lab = sail.output_labels
    X = np.vstack([sail.x_eq, sail.initial_state(nutation_deg=2.0)])
    Y = np.vstack([sail.outputs(x) for x in X])
    dev = nutation_deviation_deg(sail, X, Y, lab, s)
    assert dev[0] < 1e-5
    assert np.degrees(sail.meta["equilibrium"]["hub_tilt_rad"]) == pytest.approx(1.04, abs=0.01)
    assert np.degrees(Y[0, lab.index("nutation")]) < 1e-5
    assert dev[1] == pytest.approx(2.0, abs=0.02)
    assert np.degrees(Y[1, lab.index("nutation")]) == pytest.approx(dev[1], abs=1e-6)


def test_rigid_equivalent_has_the_sail_inertia_and_spin(sail):
    """The rigid design model: inertia = R^T I(x_eq) R of the deformed craft, spin rate and spin
    axis those of the FE equilibrium (the hub rates at x_eq), so its relative equilibrium is the
    sail's."""
    rig = rigid_equivalent(sail)
    x = sail.x_eq
    I = sail.inertia_tensor(x)
    assert np.allclose(np.linalg.eigvalsh(rig.inertia), np.linalg.eigvalsh(I), rtol=1e-12)
    y = sail.outputs(x)
    w = y[[sail.output_labels.index(k) for k in ("wx", "wy", "wz")]]
    assert abs(rig.spin_rate - np.linalg.norm(w)) < 1e-6 * rig.spin_rate
    assert np.linalg.norm(rig.spin_axis - w / np.linalg.norm(w)) < 1e-6
    lin = spin_linearization(rig)          # a relative equilibrium of its own (strict check)
    assert np.allclose(lin.w_eq, w, atol=1e-7)


def test_design_plant_overrides_design_on_the_nominal_sail(tmp_path):
    """design.plant_overrides: the design model comes from the nominal sail while the loop runs
    on the perturbed one (hub inertia x 1.1): the rigid design models differ by the hub's
    added 10 % (6.6 / 6.9 / 9.1 kg m2 on the diagonal, hub frame), not by zero."""
    f = tmp_path / "c.toml"
    base = ('kind = "nutation_rate"\n[plant]\nmodel = "ikaros"\n'
            'overrides = {"mesh.n" = 2, "hub.inertia" = %s}\n'
            '[design]\nmodel = "rigid"\n%s[bounds]\ntorque_max = 0.2\n')
    f.write_text(base % (json.dumps(HUB_PLUS_10), 'plant_overrides = {"mesh.n" = 2}\n'))
    cfg = load_controller(f)
    pert = sailctrl.load_model("ikaros", **cfg["plant"]["overrides"])
    nominal = resolve_design_model(cfg, pert)
    f.write_text(base % (json.dumps(HUB_PLUS_10), ""))
    own = resolve_design_model(load_controller(f), pert)
    d = np.diag(own.inertia - nominal.inertia)
    assert np.allclose(d, [6.6, 6.9, 9.1], rtol=0.02)


def _series(out):
    z = np.load(out / "closed_loop.npz")
    lab = list(z["output_labels"])
    tips = z["y"][:, [lab.index(f"tip{k}_w") for k in range(1, 5)]]
    return z, lab, tips


@pytest.mark.slow
def test_rigid_design_mpc_overshoots_the_tip_bound_on_the_fe_sail(tmp_path):
    """The MPC designed on the rigid equivalent cannot see the film (it notes that the tip bound
    is not applied); against the FE sail its first 6 s swing the tips far past the 0.5 m bound
    (measured: 1.50 m at 6 s, 2.16 m at 10 s, integrator failure at 18.9 s in the full run).
    Its torque stays inside the 0.5 N m bound."""
    s = design_job("attitude_mpc_sail_rigid", tmp_path / "rig", overrides={"run.t_final": 6.0})
    assert any("not applied" in n for n in s["controller"]["notes"])
    z, lab, tips = _series(tmp_path / "rig")
    bound = 0.5
    assert np.all(np.abs(z["u"]) <= 0.5 + 1e-12)
    assert np.nanmax(np.abs(tips)) > 2 * bound


@pytest.mark.slow
def test_reduced_design_mpc_on_the_fe_sail_keeps_the_tips_near_the_bound(tmp_path):
    """The MPC designed on the 12-shape reduced model, first 40 s against the FE sail: every QP
    solved, torque inside 0.5 N m, and the tips stay within twice the 0.5 m bound (measured
    peak 0.536 m over the full run, i.e. 7 % over the bound while the MPC's predicted slack is
    ~0: the reduced model's tip prediction errs by that much), far below the rigid design's
    2.16 m."""
    s = design_job("attitude_mpc_sail", tmp_path / "red", overrides={"run.t_final": 40.0})
    assert s["status"] == 0
    info = s["controller"]
    assert info["bounded_outputs"] == ["tip1_w", "tip2_w", "tip3_w", "tip4_w"]
    assert all(st.startswith("solved") for st in info["statuses"])   # daqp: "solved, soft bound active"
    z, lab, tips = _series(tmp_path / "red")
    assert np.all(np.abs(z["u"]) <= 0.5 + 1e-12)
    assert np.max(np.abs(tips)) <= 2 * (0.5 + info["max_slack"])


@pytest.mark.slow
def test_linear_mpc_repoints_the_rigid_equivalent(sail):
    """Sanity of the MPC itself: designed on the rigid equivalent and run against that rigid
    model, the 10 deg re-pointing settles below 0.5 deg within the 300 s run."""
    cfg = load_controller("attitude_mpc_sail_rigid")
    rig = rigid_equivalent(sail)
    ctrl = build_controller(cfg, rig)
    res = run_closed_loop(rig, ctrl, 300.0, x0=rig.x_eq, actuators=Actuators(torque_max=0.5),
                          target_axis=cfg["bounds"]["target_axis"], pointing_tol_deg=0.5)
    assert res.metrics["pointing_initial_deg"] == pytest.approx(10.0, abs=1.1)
    assert res.metrics["pointing_settling_time_s"] is not None
    assert res.metrics["pointing_final_error_deg"] < 0.5
    assert np.all(np.abs(res.u) <= 0.5 + 1e-12)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="measured: the linear MPC on the 12-shape reduced model "
                   "does not re-point even its own design model (pointing error 6-10 deg for "
                   "160 s, 95 N m s): with the tip bound active it holds the tips on the bound "
                   "instead of slewing the craft; see README, 'MPC on the sail'")
def test_reduced_mpc_repoints_its_own_design_model(sail):
    """The reduced-model MPC run against the reduced model it was designed on (no model error):
    should settle below 0.5 deg in 200 s.  It does not (xfail, strict: passing would be news)."""
    cfg = load_controller("attitude_mpc_sail")
    rom = resolve_design_model(cfg, sail)
    ctrl = build_controller(cfg, rom)
    x0, _ = operating_point(rom)
    res = run_closed_loop(rom, ctrl, 200.0, x0=x0, actuators=Actuators(torque_max=0.5),
                          target_axis=cfg["bounds"]["target_axis"], pointing_tol_deg=0.5)
    assert res.metrics["pointing_final_error_deg"] < 0.5


@pytest.mark.slow
def test_reduced_lqg_with_hub_inertia_10_percent_off_and_noise(tmp_path):
    """Robustness: the LQG designed on the nominal reduced sail, run against an FE sail with the
    hub inertia 10 % above the design and gyro/star-tracker noise (1e-4 rad/s, 1e-4 rad): the
    2 deg nutation falls below 0.5 deg within 30 s and stays below 1 deg after 100 s (the
    criteria of the nominal test in test_control.py), inside the 0.2 N m bound."""
    s = design_job("nutation_lqr_sail_robust", tmp_path / "rob")
    assert s["status"] == 0
    assert s["design_plant_overrides"] == {"mesh.n": 2}
    assert s["sensors"]["rate_noise"] > 0
    z, lab, _ = _series(tmp_path / "rob")
    assert np.all(np.abs(z["u"]) <= 0.2 + 1e-12)
    dev = np.abs(np.degrees(z["y"][:, lab.index("nutation")])
                 - s["metrics"]["nutation_offset_deg"])
    assert abs(dev[0] - 2.0) < 0.05
    assert np.min(dev[:31]) < 0.5
    assert np.max(dev[100:]) < 1.0


@pytest.mark.slow
def test_reduced_model_lqg_beats_the_rate_feedback_on_the_v_anchored_sail(tmp_path):
    """On the sail with V-anchored two-row center tethers (20 deg, 0.1 m, 0.5 N s/m), 5 deg of
    nutation falls below 0.1 deg and stays there (the vector measure, hold window 150 s) within
    the 1500 s run, inside the same 0.2 N m bound, against the FE sail, and the LQG designed on
    the film-frame reduced model (decay_rate 0.003/s) gets there before the best rate feedback
    (gain 6).  Measured: LQG 571 s / 25.1 N m s (546 s with the default BLAS threads: the last
    crossing of 0.1 deg moves with round-off), rate feedback 708 s / 24.3 N m s.  On the default
    radial tethers neither gets there (README)."""
    m = {}
    for name in ("nutation_lqr_sail_vz", "nutation_rate_sail_vz"):
        s = design_job(name, tmp_path / name)
        assert s["status"] == 0
        m[name] = s["metrics"]
        assert m[name]["nutation_initial_deg"] == pytest.approx(5.0, abs=0.01)
        assert m[name]["nutation_decay_time_s"] is not None
        assert m[name]["nutation_tail_rms_deg"] < 0.1
        assert max(m[name]["torque_max_used"]) <= 0.2 + 1e-12
    lqg, rate = m["nutation_lqr_sail_vz"], m["nutation_rate_sail_vz"]
    assert rate["nutation_decay_time_s"] <= 1100.0
    assert lqg["nutation_decay_time_s"] < 0.9 * rate["nutation_decay_time_s"]
    assert lqg["torque_impulse_Nms"] < 1.25 * rate["torque_impulse_Nms"]


@pytest.mark.slow
def test_reduced_mpc_repoints_the_angular_momentum_of_the_v_anchored_sail(tmp_path):
    """The 10 deg re-pointing the default radial sail cannot do: on the sail with V two-row
    center tethers, linear MPC on the film-frame reduced model pointing the craft's angular
    momentum with the hub axis weighted onto it (controllers/attitude_mpc.toml) against
    the FE sail: H comes within 0.5 deg and stays (measured 570 s, 0.11 deg at 800 s), the hub
    follows (620 s), the tips stay near their 0.5 m soft bound (measured 0.543 m), and the torque
    impulse is below four times the 31 N m s that turning |H| = 179 N m s by 10 deg takes at the
    least (measured 53.2 N m s)."""
    s = design_job("attitude_mpc", tmp_path / "vz")
    m = s["metrics"]
    assert s["status"] == 0 and s["controller"]["pointing"] == "angular momentum"
    assert m["pointing_momentum_initial_deg"] == pytest.approx(10.0, abs=0.05)
    assert m["pointing_momentum_settling_time_s"] is not None
    assert m["pointing_momentum_settling_time_s"] < 700.0
    assert m["pointing_momentum_final_error_deg"] < 0.5
    assert m["pointing_settling_time_s"] is not None          # the hub settles on H too
    assert m["tip_deflection_peak_m"] < 1.2 * 0.5
    assert 31.0 < m["torque_impulse_Nms"] < 120.0
    assert max(m["torque_max_used"]) <= 0.5 + 1e-12


@pytest.mark.slow
def test_full_model_reference_mpc_repoints_and_keeps_the_tip_bound(tmp_path):
    """The offline reference (attitude_mpc_full.toml: the same MPC designed on the full FE sail
    linearized about its spinning equilibrium, every DOF kept, 414 states) re-points as the
    12-shape design does and keeps the tips nearer their soft bound, as the full model
    predicts them (measured: H 624 vs 570 s, tips 0.501 vs 0.543 m, 57.0 vs 53.2 N m s)."""
    s = design_job("attitude_mpc_full", tmp_path / "full")
    m = s["metrics"]
    assert s["status"] == 0 and s["design_model"] == "linearized"
    assert m["pointing_momentum_settling_time_s"] is not None
    assert m["pointing_momentum_settling_time_s"] < 700.0
    assert m["pointing_momentum_final_error_deg"] < 0.5
    assert m["tip_deflection_peak_m"] < 1.05 * 0.5
    assert 31.0 < m["torque_impulse_Nms"] < 120.0


@pytest.mark.slow
def test_nonlinear_mpc_repoints_the_angular_momentum_of_the_v_anchored_sail(tmp_path):
    """The same manoeuvre by nonlinear MPC on the reduced model (attitude_mpc_sail_vz_nmpc.toml:
    real-time iteration on the 37-state CasADi ODE, ROS2 stages, compiled, condensed QP by
    DAQP) against the FE sail: H within 0.5 deg to stay (measured 528 s, 0.11 deg at 800 s), the
    hub follows (618 s), tips near the 0.5 m soft bound (0.578 m), impulse 56.4 N m s (least
    possible 31), every sample solved (no fallback; with RK4 stages 50-133 of 400 roll-outs
    went non-finite, session 12).  Its speed is measured in benchmarks/nmpc_sail.py, not here."""
    s = design_job("attitude_mpc_sail_vz_nmpc", tmp_path / "vzn")
    m, c = s["metrics"], s["controller"]
    assert s["status"] == 0 and c["pointing"] == "angular momentum" and c["compiled"]
    assert c["solver"] == "rti-daqp" and c["fallbacks"] == 0 and c["integrator"] == "ros2"
    assert m["pointing_momentum_settling_time_s"] is not None
    assert m["pointing_momentum_settling_time_s"] < 700.0
    assert m["pointing_momentum_final_error_deg"] < 0.5
    assert m["pointing_settling_time_s"] is not None
    assert m["tip_deflection_peak_m"] < 1.2 * 0.5
    assert 31.0 < m["torque_impulse_Nms"] < 120.0
    assert max(m["torque_max_used"]) <= 0.5 + 1e-12


@pytest.mark.slow
def test_nonlinear_mpc_with_hub_inertia_10_percent_off_and_noise(tmp_path):
    """Robustness of the nonlinear MPC (attitude_mpc_sail_vz_nmpc_robust.toml: designed on the
    nominal reduced model, FE sail with the hub inertia +10 %, gyro and star-tracker noise): H
    still within 0.5 deg to stay (measured 530 s), tips 0.528 m, 55.7 N m s, every sample
    solved (ROS2 stages; with RK4 stages 17 of 400 samples fell back on a diverged roll-out and
    the tips reached 0.644 m)."""
    s = design_job("attitude_mpc_sail_vz_nmpc_robust", tmp_path / "vznr")
    m, c = s["metrics"], s["controller"]
    assert s["status"] == 0 and s["sensors"]["rate_noise"] > 0
    assert m["pointing_momentum_settling_time_s"] is not None
    assert m["pointing_momentum_settling_time_s"] < 700.0
    assert m["tip_deflection_peak_m"] < 1.2 * 0.5
    assert c["fallbacks"] == 0
    assert max(m["torque_max_used"]) <= 0.5 + 1e-12


@pytest.mark.slow
def test_rigid_design_mpc_breaks_the_tip_bound_on_the_v_anchored_sail(tmp_path):
    """The same MPC designed on the rigid equivalent (attitude_mpc_rigid.toml): it
    re-points H as well (measured 468 s) but, blind to the film, swings the tips to more than
    twice the bound the reduced design keeps (measured 1.22 m vs 0.543 m)."""
    s = design_job("attitude_mpc_rigid", tmp_path / "vzr")
    m = s["metrics"]
    assert s["status"] == 0
    assert m["pointing_momentum_settling_time_s"] is not None
    assert m["tip_deflection_peak_m"] > 2.0 * 0.5


@pytest.mark.slow
def test_v_anchored_lqg_with_hub_inertia_10_percent_off_and_noise(tmp_path):
    """Robustness on the V-tether sail: the LQG designed on the nominal reduced model, run against
    an FE sail with the hub inertia 10 % above the design and gyro/star-tracker noise (1e-4 rad/s,
    1e-4 rad), still brings 5 deg below 0.1 deg to stay within the 1500 s run (measured 623 s,
    tail RMS 0.033 deg; nominal 546-571 s; 1018 s before decay_rate), inside the 0.2 N m
    bound."""
    s = design_job("nutation_lqr_sail_vz_robust", tmp_path / "vzrob")
    m = s["metrics"]
    assert s["status"] == 0 and s["sensors"]["rate_noise"] > 0
    assert m["nutation_initial_deg"] == pytest.approx(5.0, abs=0.05)
    assert m["nutation_decay_time_s"] is not None and m["nutation_decay_time_s"] <= 900.0
    assert m["nutation_tail_rms_deg"] < 0.1
    assert max(m["torque_max_used"]) <= 0.2 + 1e-12
