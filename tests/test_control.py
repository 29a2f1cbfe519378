"""Controllers and the closed loop (sailctrl/control) on the rigid model rigid_sail.

Truths: a 5 deg nutation is damped below 0.1 deg; the MPC's torques never exceed
their bound; a 10 deg re-pointing ends within tolerance; an infeasible hard bound
is relaxed, not fatal; a Kalman filter's error falls below the measurement noise.
"""

import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import sailctrl
from sailctrl.control import (Actuators, Controller, LinearMPC, LQRNutation, NonlinearMPC,
                              RateFeedback, Sensors, design_kalman, run_closed_loop,
                              spin_linearization)
from sailctrl.control.design import build_controller, design_job, load_controller
from sailctrl.errors import ModelFileError, ParameterError

from sailctrl.systems import SymbolicSystem

CONTROLLERS = Path(__file__).resolve().parent.parent / "controllers"
TH = np.radians(10.0)
TARGET = np.array([np.sin(TH), 0.0, np.cos(TH)])


@pytest.fixture(scope="module")
def plant():
    return sailctrl.load_model("rigid_sail")



def flexible_spinner(spin_rpm=1.5, m=2.0, R=7.0, f_ratio=3.0, zeta=0.02,
                     J_hub=(200.0, 200.0, 360.0)):
    """A stand-in with the ikaros labels: a hub pinned at its centre and four 2 kg tip masses at
    7 m on out-of-plane springs (mode at 3 Omega, 2 % damping), Euler-Poincare/Lagrange
    equations by CasADi.  States q0..q3, wx, wy, wz, eta1..4, eta1..4_dot (the hub-frame
    reduced model's layout); outputs q0..q3, wx, wy, wz, nutation, tip1_w..tip4_w,
    strain_energy.  The flexible states are not measured: controllers need a Kalman filter."""
    Om = spin_rpm * 2 * np.pi / 60
    wf = f_ratio * Om
    k, c = m * wf**2, 2 * zeta * m * wf
    q = ca.SX.sym("q", 4); w = ca.SX.sym("w", 3); z = ca.SX.sym("z", 4); zd = ca.SX.sym("zd", 4)
    tau = ca.SX.sym("tau", 3)
    Jh = ca.DM(np.diag(J_hub))
    T = 0.5 * ca.dot(w, ca.mtimes(Jh, w))
    for i in range(4):
        th = i * np.pi / 2
        p = ca.vertcat(R * np.cos(th), R * np.sin(th), z[i])
        v = ca.cross(w, p) + ca.vertcat(0, 0, zd[i])
        T += 0.5 * m * ca.sumsqr(v)
    V = 0.5 * k * ca.sumsqr(z)
    vel = ca.vertcat(w, zd)
    pm = ca.gradient(T, vel)
    M = ca.jacobian(pm, vel)
    pw = pm[:3]
    rhs = ca.vertcat(tau - ca.cross(w, pw), ca.gradient(T, z) - k * z - c * zd) \
        - ca.mtimes(ca.jacobian(pm, z), zd)
    acc = ca.solve(M, rhs)
    qdot = 0.5 * ca.vertcat(-ca.dot(q[1:], w), q[0] * w + ca.cross(q[1:], w)) \
        + 0.1 * (1 - ca.sumsqr(q)) * q
    x = ca.vertcat(q, w, z, zd)
    xdot = ca.vertcat(qdot, acc[:3], zd, acc[3:])
    ez = ca.DM([0, 0, 1.0])
    nut = ca.atan2(ca.norm_2(ca.cross(ez, pw)), ca.dot(ez, pw))
    y = ca.vertcat(q, w, nut, z, V)
    x_eq = np.r_[1.0, 0, 0, 0, 0, 0, Om, np.zeros(8)]
    sys = SymbolicSystem(
        x, tau, xdot, y,
        states=["q0", "q1", "q2", "q3", "wx", "wy", "wz"] + [f"eta{i}" for i in range(1, 5)]
        + [f"eta{i}_dot" for i in range(1, 5)],
        inputs=["tx", "ty", "tz"],
        outputs=["q0", "q1", "q2", "q3", "wx", "wy", "wz", "nutation", "tip1_w", "tip2_w",
                 "tip3_w", "tip4_w", "strain_energy"],
        name="flexible_spinner", x_eq=x_eq, dt_hint=0.5)
    Jtot = np.diag(J_hub) + m * R**2 * np.diag([2.0, 2.0, 4.0])

    def initial_state(nutation_deg=0.0):
        th = np.radians(nutation_deg)
        h = np.linalg.solve(Jtot, np.array([np.sin(th), 0, np.cos(th)]))
        return np.r_[1.0, 0, 0, 0, Om * h / h[2], np.zeros(8)]
    sys.initial_state = initial_state
    sys.J_total = Jtot
    return sys


@pytest.fixture(scope="module")
def flex():
    return flexible_spinner()


def _shipped(name, plant, **over):
    cfg = load_controller(CONTROLLERS / f"{name}.toml", **over)
    return cfg, build_controller(cfg, plant)


def test_spin_linearization(plant):
    """The LTI model [phi, dw]: eigenvalues +-i Omega (attitude) and +-i lambda (nutation)."""
    lin = spin_linearization(plant)
    ev = np.sort(np.abs(np.linalg.eigvals(lin.A).imag))
    assert ev[-1] == pytest.approx(plant.spin_rate, rel=1e-9)
    lam = np.linalg.eigvals(lin.rate_part()[0])
    assert np.sort(np.abs(lam.imag))[-1] == pytest.approx(plant.nutation_frequency(), rel=2e-3)
    assert np.allclose(lin.spin_axis, plant.spin_axis)
    assert lin.notes == []


def test_nutation_damped_rate_and_lqr(plant):
    """Rate feedback and LQR (shipped files, 0.2 N m) damp 5 deg below 0.1 deg; LQR is faster.

    Measured: rate feedback (k = 20 N m s/rad) 86 s, LQR (q = 1e4, r = 1) 45 s. The LQR's
    gain is about 88 N m s/rad on the transverse rates; rate feedback with k = 80 takes 46 s,
    so at a matched gain the two are equally fast (both saturate: near bang-bang).
    """
    x0 = plant.initial_state(nutation_deg=5.0)
    times = {}
    for name in ("nutation_rate", "nutation_lqr"):
        cfg, ctrl = _shipped(name, plant)
        tm = cfg["bounds"]["torque_max"]
        res = run_closed_loop(plant, ctrl, cfg["run"]["t_final"], x0=x0,
                              actuators=Actuators(torque_max=tm))
        m = res.metrics
        assert m["nutation_initial_deg"] == pytest.approx(5.0, abs=1e-6)
        assert m["nutation_final_deg"] < 0.1
        # gone, not passing through zero: the second half stays below the tolerance
        assert m["nutation_tail_max_deg"] < 0.1
        assert m["nutation_tail_rms_deg"] <= m["nutation_tail_max_deg"]
        assert max(m["torque_max_used"]) <= tm + 1e-12
        times[name] = m["nutation_decay_time_s"]
    assert times["nutation_lqr"] < times["nutation_rate"]


def test_nutation_weight_uses_the_body_angular_momentum(plant):
    """Truth: for a rigid body the hub-axes angular momentum is ``J w``, so its rows along the
    rate subsystem are ``J C_w``; an LQR weighting the nutation angle (``q_nutation``, the
    transverse momentum over |H|) alone damps 5 deg below 0.1 deg in the 0.2 N m bound; a
    design model without ``body_angular_momentum`` is refused by name."""
    from sailctrl.control.linear import body_momentum_rows
    lin = spin_linearization(plant)
    assert np.allclose(body_momentum_rows(plant, lin), plant.inertia @ lin.C_w, rtol=1e-7,
                       atol=1e-6)
    ctrl = LQRNutation.design(plant, 1.0, q_transverse=1e-6, q_spin=1e4, q_nutation=1e6,
                              r=1.0, torque_max=0.2)
    res = run_closed_loop(plant, ctrl, 400.0, x0=plant.initial_state(nutation_deg=5.0),
                          actuators=Actuators(torque_max=0.2))
    assert res.metrics["nutation_tail_max_deg"] < 0.1

    class NoMomentum:
        def __getattr__(self, name):
            if name == "body_angular_momentum":
                raise AttributeError(name)
            return getattr(plant, name)

    with pytest.raises(ParameterError, match="body_angular_momentum"):
        body_momentum_rows(NoMomentum(), lin)


def test_lqg_with_noise_and_delay(plant):
    """LQG (Kalman filter forced) with gyro noise and a one-sample delay still damps the nutation."""
    ctrl = LQRNutation.design(plant, 1.0, q_transverse=1e4, q_spin=1e4, r=1.0,
                              estimator="kalman", rate_noise=2e-4, process_noise=1e-5,
                              torque_max=0.2)
    res = run_closed_loop(plant, ctrl, 400.0, x0=plant.initial_state(nutation_deg=5.0),
                          sensors=Sensors(rate_noise=2e-4, attitude_noise=1e-4, delay=1, seed=3),
                          actuators=Actuators(torque_max=0.2))
    assert res.controller_info["controller"] == "lqg"
    nut = np.degrees(res.output("nutation"))
    assert nut[res.t > 300].max() < 0.1


def test_kalman_filter_converges(plant):
    """Kalman filter on the rate subsystem: from a wrong start, its error falls below the noise."""
    lin = spin_linearization(plant)
    dt, sigma = 1.0, 1e-3
    kf = design_kalman(lin, dt, rate_noise=sigma, process_noise=1e-4)
    assert np.all(np.abs(np.linalg.eigvals(kf.A - kf.A @ kf.M @ kf.C)) < 1)
    res = sailctrl.simulate(plant, 300.0, dt=dt, x0=plant.initial_state(nutation_deg=5.0))
    rng = np.random.default_rng(0)
    W = res.y[:, 4:7] - lin.w_eq
    meas = W + sigma * rng.standard_normal(W.shape)
    kf.reset()
    est = np.array([(kf.update(z, np.zeros(3)), kf.predict(np.zeros(3)))[0] for z in meas])
    err = np.linalg.norm(est - W, axis=1)
    assert err[0] > 0.01                                   # starts 0.026 rad/s off
    raw = np.sqrt(np.mean(np.sum((meas - W)[50:] ** 2, axis=1)))
    assert np.sqrt(np.mean(err[50:] ** 2)) < 0.6 * raw


@pytest.mark.parametrize("qp_solver", ["osqp", "daqp"])
def test_linear_mpc_repoints_within_bounds(plant, qp_solver):
    """Linear MPC (shipped attitude_mpc_rigid_craft.toml): |u| <= torque_max exactly, re-points 10 deg,
    with either QP backend."""
    cfg, ctrl = _shipped("attitude_mpc_rigid_craft", plant, **{"mpc.qp_solver": qp_solver})
    assert ctrl.info()["solver"] == qp_solver
    tm = cfg["bounds"]["torque_max"]
    res = run_closed_loop(plant, ctrl, cfg["run"]["t_final"], x0=plant.initial_state(),
                          actuators=Actuators(torque_max=None), target_axis=TARGET)
    # no actuator saturation in this run: the bound comes from the MPC alone
    assert np.abs(res.u).max() <= tm
    assert np.abs(res.u).max() > 0.9 * tm                 # the bound is active
    m, info = res.metrics, res.controller_info
    assert m["pointing_initial_deg"] > 9.5
    assert m["pointing_final_error_deg"] < 0.1
    assert m["pointing_settling_time_s"] is not None and m["pointing_settling_time_s"] < 120
    assert info["statuses"].get("solved", 0) == info["solves"]
    assert info["solve_time_ms_median"] > 0 and info["solve_time_ms_max"] >= info["solve_time_ms_median"]
    assert any("tip_deflection_max" in n for n in info["notes"])   # no tips on the rigid model


def test_linear_mpc_points_the_angular_momentum(plant):
    """``mpc.point = "momentum"``: the cost is on the direction of the craft's angular
    momentum (from the design model's body_angular_momentum) instead of the hub axis.  On the
    rigid spinner both end at the target (truth: a rigid body at rest in its spin has H along
    the spin axis); the momentum measure of the closed loop (angle of the inertial H to the
    target) settles within 60 s (measured 36 s) and ends below 0.01 deg."""
    cfg, ctrl = _shipped("attitude_mpc_rigid_craft", plant, **{"mpc.point": "momentum"})
    assert ctrl.pointing == "angular momentum" and ctrl.info()["pointing"] == "angular momentum"
    res = run_closed_loop(plant, ctrl, cfg["run"]["t_final"], x0=plant.initial_state(),
                          target_axis=TARGET)
    m = res.metrics
    assert m["pointing_momentum_initial_deg"] > 9.5
    assert m["pointing_momentum_final_error_deg"] < 0.01
    assert m["pointing_momentum_settling_time_s"] is not None
    assert m["pointing_momentum_settling_time_s"] < 60.0
    assert m["pointing_final_error_deg"] < 0.1                # the hub follows its momentum
    with pytest.raises(ParameterError, match="point must be 'hub' or 'momentum'"):
        LinearMPC.design(plant, 2.0, horizon=5, target_axis=TARGET, torque_max=0.5,
                         point="sail")
    with pytest.raises(ParameterError, match="q_alignment needs point = 'momentum'"):
        LinearMPC.design(plant, 2.0, horizon=5, target_axis=TARGET, torque_max=0.5,
                         q_alignment=10.0)
    with pytest.raises(ParameterError, match="q_alignment must be a finite number >= 0, got -1"):
        LinearMPC.design(plant, 2.0, horizon=5, target_axis=TARGET, torque_max=0.5,
                         point="momentum", q_alignment=-1.0)


def test_alignment_weight_is_the_nutation_of_the_rigid_spinner(plant):
    """``q_alignment`` weighs ``P_t C_H dx / |H|``: for a rigid spinner (C_H = J on the rates)
    that is the linearized nutation angle vector, so at the equilibrium plus a transverse rate
    dw the added stage cost is q_alignment |P_t J dw|^2 / |H|^2 (a hand value)."""
    kw = dict(horizon=5, target_axis=TARGET, torque_max=0.5, point="momentum")
    base = LinearMPC.design(plant, 2.0, **kw)
    al = LinearMPC.design(plant, 2.0, q_alignment=250.0, **kw)
    Q0, Q1 = base.qp.prob.Q, al.qp.prob.Q
    lin = al.lin
    J = plant.inertia
    H = J @ lin.w_eq
    s = H / np.linalg.norm(H)
    Pt = np.eye(3) - np.outer(s, s)
    dw = np.array([1e-3, -2e-3, 5e-4])
    xi = np.concatenate([np.zeros(3), np.linalg.solve(lin.C_w, dw)])
    added = xi @ (Q1 - Q0) @ xi
    assert added == pytest.approx(250.0 * np.sum((Pt @ J @ dw) ** 2) / (H @ H), rel=1e-6)


@pytest.mark.parametrize("qp_solver", ["osqp", "daqp"])
def test_infeasible_hard_bound_is_relaxed(plant, qp_solver):
    """A hard output bound that cannot hold (|wx| <= 1e-5 rad/s with a 5 deg nutation) is
    reported infeasible and relaxed for that sample; the loop goes on and bounds stay exact."""
    ctrl = LinearMPC.design(plant, 2.0, horizon=20, target_axis=TARGET, torque_max=0.5,
                            output_max={"wx": 1e-5}, soft=False, qp_solver=qp_solver)
    res = run_closed_loop(plant, ctrl, 100.0, x0=plant.initial_state(nutation_deg=5.0),
                          target_axis=TARGET)
    info = res.controller_info
    assert res.status == 0 and len(res.t) == 51
    assert info["relaxed_hard_bounds"] > 0
    assert any(k.startswith("relaxed") for k in info["statuses"])
    assert info["fallbacks"] == 0
    assert np.abs(res.u).max() <= 0.5
    # the soft version reports its slack and needs no relaxation
    soft = LinearMPC.design(plant, 2.0, horizon=20, target_axis=TARGET, torque_max=0.5,
                            output_max={"wx": 1e-5}, soft=True, qp_solver=qp_solver)
    r2 = run_closed_loop(plant, soft, 40.0, x0=plant.initial_state(nutation_deg=5.0))
    assert r2.controller_info["relaxed_hard_bounds"] == 0 and r2.controller_info["max_slack"] > 0
    with pytest.raises(ParameterError, match="nutation"):   # not linear at the equilibrium
        LinearMPC.design(plant, 2.0, horizon=5, target_axis=TARGET, torque_max=0.5,
                         output_max={"nutation": 0.01})


@pytest.mark.parametrize("opts", [dict(solver="ipopt"), dict(solver="ipopt", compiled=True),
                                  dict(solver="sqpmethod", qpsol="qrqp")],
                         ids=["ipopt", "ipopt-compiled", "sqp-qrqp"])
def test_nmpc_solves_and_reports_times(plant, opts):
    """Nonlinear MPC solves every sample, respects the torque bound, reports solve times."""
    ctrl = NonlinearMPC.design(plant, 2.0, horizon=15, target_axis=TARGET, torque_max=0.5, **opts)
    res = run_closed_loop(plant, ctrl, 80.0, x0=plant.initial_state(), target_axis=TARGET)
    info = res.controller_info
    assert info["statuses"] == {"Solve_Succeeded": info["solves"]} and info["fallbacks"] == 0
    assert np.abs(res.u).max() <= 0.5
    assert 0 < info["solve_time_ms_median"] <= info["solve_time_ms_max"]
    assert res.metrics["pointing_final_error_deg"] < 0.5
    if opts.get("compiled"):
        assert info["compiled"] and Path(ctrl.stage_library).is_file()
        assert info["hessian"] == "exact"          # 7 states: second derivatives compiled too


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_nmpc_call_graph_solves_the_same_problem_as_the_expanded_one(plant, solver, monkeypatch):
    """Large design models get the stage map as an MX graph of calls to the right-hand side
    (``EXPANDED_MAX_STATES``); forced on the 7-state rigid model it is the same NLP, so the
    first plan's torques equal the expanded SX graph's to the solver tolerance."""
    import sailctrl.control.nmpc as nmpc_mod
    kw = dict(horizon=10, target_axis=TARGET, torque_max=0.5, solver=solver,
              hessian="exact" if solver == "ipopt" else "gauss-newton")
    y0 = np.asarray(plant.output(0.0, plant.initial_state(), np.zeros(plant.ninputs))).ravel()
    plans = []
    for limit in (nmpc_mod.EXPANDED_MAX_STATES, 0):
        monkeypatch.setattr(nmpc_mod, "EXPANDED_MAX_STATES", limit)
        ctrl = NonlinearMPC.design(plant, 2.0, **kw)
        ctrl.reset(0.0, y0)
        plans.append(ctrl.step(0.0, y0))
        assert ctrl.fallbacks == 0
    assert np.abs(plans[0]).max() > 0.1
    assert np.allclose(plans[0], plans[1], atol=1e-6)


def test_controller_runs_on_any_plant_with_the_labels(plant):
    """The harness maps labels: a controller needing outputs the plant lacks is refused."""
    class NeedsTips(Controller):
        output_labels = ("tip1_w",)

        def step(self, t, y):
            return np.zeros(3)
    with pytest.raises(ParameterError, match="tip1_w"):
        run_closed_loop(plant, NeedsTips(1.0), 10.0)
    rods = sailctrl.load_model("rods5")
    with pytest.raises(ParameterError, match="tx"):
        run_closed_loop(rods, RateFeedback(1.0, 1.0), 10.0)


def test_sensor_noise_is_seeded(plant):
    x0 = plant.initial_state(nutation_deg=2.0)
    runs = [run_closed_loop(plant, RateFeedback(1.0, 20.0), 20.0, x0=x0,
                            sensors=Sensors(rate_noise=1e-3, seed=s)).u for s in (1, 1, 2)]
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])


def test_controller_file_errors_name_the_key(tmp_path):
    with pytest.raises(ModelFileError, match="bounds.torque_max"):
        load_controller(CONTROLLERS / "nutation_rate.toml", **{"bounds.torque_max": -1.0})
    with pytest.raises(ModelFileError, match="mpc.horizn"):
        load_controller(CONTROLLERS / "attitude_mpc_rigid_craft.toml", **{"mpc.horizn": 3})
    with pytest.raises(ModelFileError, match="bounds.target_axis"):
        load_controller(CONTROLLERS / "attitude_mpc_rigid_craft.toml", **{"bounds.target_axis": [0, 0]})
    with pytest.raises(ModelFileError, match="design.model"):
        load_controller(CONTROLLERS / "attitude_mpc_rigid_craft.toml", **{"design.model": "reduced:x"})
    with pytest.raises(ModelFileError, match="mpc.qp_solver.*'qpoases'"):
        load_controller(CONTROLLERS / "attitude_mpc_rigid_craft.toml", **{"mpc.qp_solver": "qpoases"})
    with pytest.raises(ModelFileError, match=r"run\.dt: .* 5000.0 s is longer than the run "
                       r"\(run\.t_final = 400.0 s\)"):
        load_controller(CONTROLLERS / "nutation_rate.toml", **{"run.dt": 5000.0})
    for f in CONTROLLERS.glob("*.toml"):
        load_controller(f)


def test_design_job_names_the_key_of_an_initial_state_it_cannot_make(tmp_path):
    """An initial nutation the plant refuses (>= 90 deg) is reported with the file and key,
    before any output is written."""
    with pytest.raises(ParameterError, match=r"nutation_rate\.toml: plant\.nutation_deg = "
                       r"120\.0: nutation_deg must be in \[0, 90\)"):
        design_job(CONTROLLERS / "nutation_rate.toml", tmp_path / "d",
                   overrides={"plant.nutation_deg": 120.0})
    assert not (tmp_path / "d").exists()


def test_cli_design_reports_the_angular_momentum_it_points(tmp_path, capsys):
    """`sailctrl design` of a momentum-pointing MPC says that the settling time it prints first
    is the hub's and prints the angular momentum's (rigid spinner: H settles, measured 36 s)."""
    from sailctrl.cli import main
    assert main(["design", str(CONTROLLERS / "attitude_mpc_rigid_craft.toml"), "--out", str(tmp_path / "m"),
                 "--set", "mpc.point=momentum", "--set", "run.t_final=60", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "the MPC points the angular momentum" in text
    s = json.loads((tmp_path / "m" / "summary.json").read_text())
    hs = s["metrics"]["pointing_momentum_settling_time_s"]
    assert hs is not None and f"angular momentum: settling time {hs:g} s" in text


def test_cli_design_writes_the_files(tmp_path, capsys):
    """`sailctrl design controllers/nutation_rate.toml --out DIR` writes npz, summary, plot."""
    from sailctrl.cli import main
    out = tmp_path / "rate"
    assert main(["design", str(CONTROLLERS / "nutation_rate.toml"), "--out", str(out),
                 "--quiet"]) == 0
    assert "wrote" in capsys.readouterr().out
    with np.load(out / "closed_loop.npz") as z:
        assert {"t", "y", "u", "output_labels", "input_labels"} <= set(z.files)
        assert list(z["input_labels"]) == ["tx", "ty", "tz"]
        assert z["y"].shape == (len(z["t"]), len(z["output_labels"]))
    s = json.loads((out / "summary.json").read_text())
    assert s["final_error_deg"] < 0.1 and s["settling_time_s"] is not None
    assert (out / "closed_loop.png").is_file()
    # an MPC design reports its solve times
    s2 = design_job(CONTROLLERS / "attitude_mpc_rigid_craft.toml", tmp_path / "mpc",
                    overrides={"run.t_final": 60.0})
    assert s2["solve_time_ms_median"] > 0 and s2["solve_time_ms_max"] >= s2["solve_time_ms_median"]
    # the pointing errors per sample are saved; their last and first samples are the summary's
    with np.load(tmp_path / "mpc" / "closed_loop.npz") as z:
        assert z["pointing_error_deg"].shape == z["t"].shape
        assert z["pointing_error_deg"][-1] == pytest.approx(s2["final_error_deg"], abs=1e-9)
        hp = z["momentum_pointing_error_deg"]
        assert hp[0] == pytest.approx(s2["metrics"]["pointing_momentum_initial_deg"], abs=1e-9)
    with np.load(out / "closed_loop.npz") as z:       # a nutation run: the metrics' measure
        assert z["nutation_deviation_deg"][-1] == pytest.approx(s["final_error_deg"], abs=1e-9)
    assert main(["design", str(CONTROLLERS / "nutation_rate.toml"), "--out", str(out),
                 "--set", "bounds.torque_max=-1"]) == 2


@pytest.mark.parametrize("qp_solver", ["osqp", "daqp"])
def test_flexible_plant_lqg_and_mpc_tip_bound(flex, qp_solver):
    """On a plant with the sail's labels and unmeasured flexible states: the LQR becomes LQG
    (Kalman filter chosen automatically) and damps 5 deg; the linear MPC's soft tip bound
    (0.05 m) holds during a 10 deg re-pointing that deflects the tips 0.12 m without it."""
    ctrl = LQRNutation.design(flex, 1.0, q_transverse=1e4, q_spin=1e4, r=1.0, torque_max=0.2)
    assert ctrl.kalman is not None
    res = run_closed_loop(flex, ctrl, 300.0, x0=flex.initial_state(5.0),
                          actuators=Actuators(torque_max=0.2))
    assert res.metrics["nutation_final_deg"] < 0.1
    tips = {}
    for tip in (None, 0.05):
        mpc = LinearMPC.design(flex, 2.0, horizon=30, target_axis=TARGET, torque_max=0.5,
                               tip_deflection_max=tip, qp_solver=qp_solver)
        assert mpc.kalman is not None
        r = run_closed_loop(flex, mpc, 150.0, x0=flex.initial_state(0.0),
                            actuators=Actuators(torque_max=0.5), target_axis=TARGET)
        assert r.metrics["pointing_final_error_deg"] < 0.1
        assert np.abs(r.u).max() <= 0.5
        tips[tip] = np.abs(r.y[:, 8:12]).max()
    assert mpc.bounded_outputs == ["tip1_w", "tip2_w", "tip3_w", "tip4_w"]
    assert tips[None] > 0.1 and tips[0.05] < 0.05 * 1.05


def test_prescribed_decay_rate_moves_every_reachable_pole_and_names_the_rest():
    """LQR with a prescribed degree of stability (decay_rate alpha, Anderson & Moore sec. 3.5) on
    a flexible spinner with 0.2 % damped tip modes: every pole the torques can move lies inside
    exp(-alpha dt) (the plain LQR leaves them near the unit circle); the four modes where the tips
    move symmetrically (umbrella/saddle: no reaction on the hub) are out of reach and keep their
    open-loop radius exp(-zeta w_f dt), w_f = 3 Omega (analytic); 5 deg of nutation then falls
    below 0.1 deg sooner (measured 173 s -> 86 s at alpha = 0.02/s)."""
    flex = flexible_spinner(zeta=0.002)
    runs = {}
    for alpha in (0.0, 0.02):
        c = LQRNutation.design(flex, 1.0, q_transverse=1e2, q_spin=1e2, decay_rate=alpha,
                               torque_max=1.0)
        res = run_closed_loop(flex, c, 300.0, x0=flex.initial_state(5.0),
                              actuators=Actuators(torque_max=1.0))
        runs[alpha] = (c, res.metrics["nutation_decay_time_s"])
    c0, c2 = runs[0.0][0], runs[0.02][0]
    Om = 1.5 * 2 * np.pi / 60
    slow = np.exp(-0.002 * 3 * Om * 1.0)
    assert np.abs(c0.poles).max() == pytest.approx(slow, abs=1e-9)
    assert np.abs(c2.reachable_poles).max() <= np.exp(-0.02) + 1e-12
    assert c2.unreachable_poles.size == 4
    assert np.allclose(np.abs(c2.unreachable_poles), slow, atol=1e-9)
    assert c2.info()["unreachable_slow_modes"] == 4
    assert c2.info()["closed_loop_decay_rate_min"] >= 0.02 - 1e-12
    # the gain itself: eig(Ad - Bd K) is the reachable loop's poles and the unreachable ones
    lin = spin_linearization(flex)
    Ad, Bd = lin.discretize(1.0, part="rates")
    E = np.linalg.eigvals(Ad - Bd @ c2.K)
    assert np.allclose(np.sort(np.abs(E)),
                       np.sort(np.abs(np.r_[c2.reachable_poles, c2.unreachable_poles])),
                       atol=1e-9)
    assert c2.info()["kalman_poles_abs_max"] < 1.0
    assert runs[0.0][1] is not None and runs[0.02][1] is not None
    assert runs[0.02][1] < 0.7 * runs[0.0][1]
    for bad in (-0.01, float("inf"), 6.0):          # 6/s at dt = 1 s: a radius of exp(-6)
        with pytest.raises(ParameterError, match="decay_rate"):
            LQRNutation.design(flex, 1.0, decay_rate=bad)


def test_shifted_lqr_on_hidden_uncontrollable_block():
    """_shifted_dlqr on a random 7-state system with an uncontrollable block (a pair at radius
    0.999 and a real 0.99) hidden by a similarity transform: the block's eigenvalues come back
    as the unreachable poles and the rest of eig(A - B K) lies inside 1/a; on the controllable
    part alone it is python-control's dlqr on (a A, a B); a bound that cannot be met (two equal
    oscillators, one driven: the eigenvector test cannot see it) is refused, and
    LQRNutation.design names decay_rate."""
    import control as ct
    import scipy.linalg as sla
    from sailctrl.control.nutation import _shifted_dlqr
    rng = np.random.default_rng(3)
    th = 0.3
    osc = 0.999 * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    Ar = 0.6 * rng.standard_normal((4, 4))
    Au = sla.block_diag(osc, [[0.99]])
    A = np.block([[Ar, 0.3 * rng.standard_normal((4, 3))], [np.zeros((3, 4)), Au]])
    B = np.vstack([rng.standard_normal((4, 2)), np.zeros((3, 2))])
    T = rng.standard_normal((7, 7))
    a = np.exp(0.05)
    K, Er, Eu = _shifted_dlqr(T @ A @ np.linalg.inv(T), T @ B, np.eye(7), np.eye(2), a)
    assert np.allclose(np.sort_complex(Eu), np.sort_complex(np.linalg.eigvals(Au)), atol=1e-9)
    assert Er.size == 4 and np.abs(Er).max() <= 1.0 / a + 1e-12
    E = np.linalg.eigvals(T @ A @ np.linalg.inv(T) - T @ B @ K)
    assert np.allclose(np.sort(np.abs(E)), np.sort(np.abs(np.r_[Er, Eu])), atol=1e-9)
    K1, E1, U1 = _shifted_dlqr(Ar, B[:4], np.eye(4), np.eye(2), a)
    K0, _, _ = ct.dlqr(a * Ar, a * B[:4], np.eye(4), np.eye(2))
    assert U1.size == 0 and np.allclose(K1, K0, atol=1e-12)
    T2 = rng.standard_normal((4, 4))
    A2 = T2 @ sla.block_diag(osc, osc) @ np.linalg.inv(T2)
    B2 = T2 @ np.array([[1.0], [0.0], [0.0], [0.0]])
    with pytest.raises(ValueError, match="cannot be met"):
        _shifted_dlqr(A2, B2, np.eye(4), np.eye(1), a)


def test_flexible_plant_nmpc_with_estimator(flex):
    """NMPC on a design model with unmeasured states: quaternion measured, the rest estimated."""
    ctrl = NonlinearMPC.design(flex, 2.0, horizon=8, target_axis=TARGET, torque_max=0.5,
                               tip_deflection_max=0.05)
    r = run_closed_loop(flex, ctrl, 30.0, x0=flex.initial_state(0.0), target_axis=TARGET)
    info = r.controller_info
    assert info["estimator"] == "kalman" and info["fallbacks"] == 0
    assert r.metrics["pointing_final_error_deg"] < r.metrics["pointing_initial_deg"] - 3.0


def test_design_refuses_a_point_that_is_not_a_relative_equilibrium(plant):
    """Linearizing where the rates are not at rest would be meaningless: refused, named."""
    moved = sailctrl.load_model("rigid_sail")
    moved.x_eq = moved.initial_state(nutation_deg=5.0)   # nutating: the rates move
    with pytest.raises(ParameterError, match="relative equilibrium"):
        LQRNutation.design(moved, 1.0)
    assert spin_linearization(moved, strict=False).notes


@pytest.mark.slow
def test_reduced_sail_lqg_runs_against_the_finite_element_sail(tmp_path):
    """Issue 6 on the coarse FE sail (249 DOF): the LQG designed on the 12-shape hub-frame
    reduced model (design.model = "reduced:12", built from full-order runs) brings a 2 deg
    nutation below 0.5 deg within 30 s in the full plant (measured 15 s) inside the 0.2 N m
    bound.  Measured and left open: its tail keeps a 0.24 deg RMS oscillation (rate feedback
    0.12 deg), so it does NOT beat the baseline below 0.1 deg (README)."""
    from sailctrl.control.design import design_job
    lqr = design_job("nutation_lqr_sail", tmp_path / "lqr")
    assert lqr["status"] == 0
    assert max(lqr["torque_max_used"]) <= 0.2 + 1e-12
    assert abs(lqr["metrics"]["nutation_initial_deg"] - 2.0) <= 1e-6
    z = np.load(tmp_path / "lqr" / "closed_loop.npz")
    lab = list(z["output_labels"])
    dev = np.abs(np.degrees(z["y"][:, lab.index("nutation")]) - lqr["metrics"]["nutation_offset_deg"])
    assert np.min(dev[:31]) < 0.5
    assert np.max(dev[100:]) < 1.0          # stays damped: no growth after the transient


def test_settling_time_needs_the_hold_window():
    """A signal that enters the band only in the last samples has not settled."""
    from sailctrl.control.closed_loop import settling_time
    t = np.arange(0.0, 101.0)
    err = np.where(t < 97, 1.0, 0.0)
    assert settling_time(t, err, 0.5) == 97.0
    assert settling_time(t, err, 0.5, min_hold=10.0) is None
    err = np.where(t < 50, 1.0, 0.0)
    assert settling_time(t, err, 0.5, min_hold=10.0) == 50.0
    err[-1] = np.nan                               # a failed run's last row is outside
    assert settling_time(t, err, 0.5) is None


@pytest.mark.parametrize("make, message", [
    (lambda p: Actuators(torque_max=-0.2), "torque_max must be a positive number, got -0.2"),
    (lambda p: Actuators(torque_max=0.0), "torque_max must be a positive number, got 0.0"),
    (lambda p: Actuators(torque_max=[0.5, 0.5]), "torque_max must be one number or 3"),
    (lambda p: Actuators(bounds={"tx": (1.0, -1.0)}), "bounds['tx'] must be (low, high)"),
    (lambda p: RateFeedback(1.0, float("inf")), "gain must be a positive number, got inf"),
    (lambda p: RateFeedback(0.0, 20.0), "dt must be a positive number, got 0.0"),
    (lambda p: RateFeedback(1.0, 20.0, spin_axis=[0, 0, 0]),
     "spin_axis must be a nonzero direction of 3 finite numbers, got [0, 0, 0]"),
    (lambda p: RateFeedback(1.0, 20.0, spin_axis=[0, 0, 1, 0]), "spin_axis must be a nonzero"),
    (lambda p: Sensors(rate_noise=float("nan")), "rate_noise must be a finite number >= 0"),
    (lambda p: Sensors(delay=float("nan")), "delay must be a whole number of samples"),
    (lambda p: LQRNutation.design(p, 1.0, torque_max=-0.2), "torque_max must be a positive"),
    (lambda p: LQRNutation.design(p, -1.0), "dt must be a positive number, got -1.0"),
    (lambda p: LQRNutation.design(p, 1.0, r=0.0), "r must be a positive number, got 0.0"),
    (lambda p: LQRNutation.design(p, 1.0, q_spin=-1.0), "q_spin must be a finite number >= 0"),
    (lambda p: LinearMPC.design(p, 2.0, horizon=2.7, target_axis=TARGET, torque_max=0.5),
     "horizon must be a positive integer, got 2.7"),
    (lambda p: LinearMPC.design(p, 2.0, horizon=30, target_axis=[np.inf, 0, 1], torque_max=0.5),
     "target_axis must be a nonzero direction"),
    (lambda p: LinearMPC.design(p, 2.0, horizon=30, target_axis=TARGET, torque_max=0.5, r=-1.0),
     "r must be a positive number, got -1.0"),
    (lambda p: LinearMPC.design(p, 2.0, horizon=30, target_axis=TARGET, torque_max=0.5,
                                slack_weight=-1.0), "slack_weight must be a finite number >= 0"),
    (lambda p: LinearMPC.design(p, 0.0, horizon=30, target_axis=TARGET, torque_max=0.5),
     "dt must be a positive number, got 0.0"),
])
def test_controllers_and_actuators_refuse_bad_arguments(plant, make, message):
    """Each bad argument is refused where it is given, naming it (a negative torque limit used
    to clip every command to a constant torque, a non-finite gain to run open loop)."""
    with pytest.raises(ParameterError) as info:
        make(plant)
    assert message in str(info.value), str(info.value)


def test_closed_loop_refuses_bad_options_and_counts_non_finite_commands(plant):
    """Bounds on inputs the plant lacks, a zero target axis, a zero tolerance: refused.  A
    controller whose command is NaN on its first 5 samples: warned once, those samples applied
    as 0 (the run's inputs show it) and counted exactly in the metrics."""
    from sailctrl.errors import ControlWarning
    rf = RateFeedback(1.0, 20.0)
    x0 = plant.initial_state(nutation_deg=5.0)
    with pytest.raises(ParameterError, match=r"bounds name \['nope'\], which are not plant"):
        run_closed_loop(plant, rf, 10.0, x0=x0, actuators=Actuators(bounds={"nope": (0, 1)}))
    with pytest.raises(ParameterError, match="target_axis must be a nonzero direction"):
        run_closed_loop(plant, rf, 10.0, x0=x0, target_axis=[0, 0, 0])
    with pytest.raises(ParameterError, match="nutation_tol_deg must be a positive number"):
        run_closed_loop(plant, rf, 10.0, x0=x0, nutation_tol_deg=0.0)

    class LateStart(RateFeedback):
        def step(self, t, y):
            return np.full(3, np.nan) if t < 4.5 else super().step(t, y)

    with pytest.warns(ControlWarning, match="non-finite command at t = 0 s") as rec:
        res = run_closed_loop(plant, LateStart(1.0, 20.0), 20.0, x0=x0,
                              actuators=Actuators(torque_max=0.2))
    assert len([w for w in rec if issubclass(w.category, ControlWarning)]) == 1
    assert res.metrics["nonfinite_commands"] == 5
    assert np.all(res.u[:5] == 0.0) and np.any(res.u[5] != 0.0)
    ok = run_closed_loop(plant, rf, 20.0, x0=x0, actuators=Actuators(torque_max=0.2))
    assert ok.metrics["nonfinite_commands"] == 0


def test_controller_file_run_length_is_whole_samples(tmp_path):
    with pytest.raises(ModelFileError, match=r"run\.t_final: 400\.0 s must be a whole number of "
                       r"controller samples \(run\.dt = 7\.0 s\)"):
        load_controller(CONTROLLERS / "nutation_rate.toml", **{"run.dt": 7.0})
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(ParameterError, match="exists and is not a directory"):
        design_job(CONTROLLERS / "nutation_rate.toml", f)


def test_linear_mpc_warns_of_a_target_past_90_deg(plant):
    """The linear MPC steers the pointing error's sine: a target 120 deg from the spin axis is
    warned of at the start; the 10 deg target of the other tests is not."""
    from sailctrl.errors import ControlWarning
    far = np.array([np.sin(np.radians(120.0)), 0.0, np.cos(np.radians(120.0))])
    mpc = LinearMPC.design(plant, 2.0, horizon=5, target_axis=far, torque_max=0.5)
    with pytest.warns(ControlWarning, match=r"the target is [\d.]+ deg from the spin axis") as rec:
        run_closed_loop(plant, mpc, 4.0, x0=plant.initial_state(), target_axis=far)
    # the angle stated is the target's from the hub's spin axis (within 0.5 deg of inertial z
    # at the equilibrium: the hub's products of inertia tilt it)
    said = float(str(rec[0].message).split("the target is ")[1].split(" deg")[0])
    assert abs(said - 120.0) < 0.5
    near = LinearMPC.design(plant, 2.0, horizon=5, target_axis=TARGET, torque_max=0.5)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", ControlWarning)
        run_closed_loop(plant, near, 4.0, x0=plant.initial_state(), target_axis=TARGET)


def test_model_file_without_kind_and_scalar_state(tmp_path):
    from sailctrl.errors import ShapeError
    p = tmp_path / "nokind.toml"
    p.write_text('name = "x"\n')
    with pytest.raises(ModelFileError, match=r"nokind\.toml: kind: missing required key"):
        sailctrl.load_model(p)
    fe = sailctrl.load_model("gossamer_case1")
    with pytest.raises(ShapeError, match=f"x must have {fe.nstates} entries"):
        fe.energy(1.0)
