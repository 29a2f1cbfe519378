"""Nonlinear MPC by the real-time iteration with condensed QPs (RealTimeIterationMPC).

Truths:
- the RK4 polynomial of a Jacobian is RK4 itself on a linear system (the midpoint
  sensitivities are exact there); ROS2's step on a linear system is its stability function
  R(z) = (1 + (1 - 2 g) z + (g^2 - 2 g + 1/2) z^2) / (1 - g z)^2 (L-stable: R(-inf) = 0,
  |R(iy)| <= 1), it is second order with a W from the wrong Jacobian, and its frozen-Jacobian
  sensitivities are the AD derivatives of its stage on a linear system;
- the condensed linearization predicts the roll-out of a small torque change to second order;
- with exact sensitivities the iteration repeated at a fixed state reaches IPOPT's solution of
  NonlinearMPC's NLP (the same problem: the Gauss-Newton fixed point is its KKT point), for
  multiple and single shooting; midpoint sensitivities land within 3 % of the torque bound;
- compiled stage functions give the uncompiled closed loop to round-off;
- the 10 deg re-pointing settles like the IPOPT controller file;
- a bound that cannot be met is reported as slack, a non-finite roll-out falls back; neither
  crashes; bad parameters and controller-file keys are refused by name.
"""

from pathlib import Path

import numpy as np
import pytest

import sailctrl
from sailctrl.control import NonlinearMPC, RealTimeIterationMPC, run_closed_loop
from sailctrl.control.design import build_controller, load_controller
from sailctrl.control.nmpc_stage import ROS2_GAMMA, rk4_polynomial, ros2_sensitivities, ros2_steps
from sailctrl.errors import ModelFileError, ParameterError
from sailctrl.systems import operating_point
from test_control import flexible_spinner

CONTROLLERS = Path(__file__).resolve().parent.parent / "controllers"
BASE = CONTROLLERS / "attitude_mpc_rigid_nmpc.toml"
TH = np.radians(10.0)
TARGET = np.array([np.sin(TH), 0.0, np.cos(TH)])
N = 20


@pytest.fixture(scope="module")
def plant():
    return sailctrl.load_model("rigid_sail")


def _rti(plant, **kw):
    return RealTimeIterationMPC.design(plant, 2.0, horizon=N, target_axis=TARGET,
                                       torque_max=0.5, **kw)


@pytest.fixture(scope="module")
def ipopt_plan(plant):
    """IPOPT's plan for NonlinearMPC's NLP at a state mid-manoeuvre (t = 32 s), solved tightly."""
    ctrl = NonlinearMPC.design(plant, 2.0, horizon=N, target_axis=TARGET, torque_max=0.5,
                               solver="ipopt", tol=1e-10, max_iter=200)
    res = run_closed_loop(plant, ctrl, 32.0, x0=plant.initial_state(), target_axis=TARGET)
    x = res.y[np.searchsorted(res.t, 32.0), [res.output_labels.index(lab)
                                               for lab in plant.state_labels]]
    sol, ok, status, _ = ctrl.solve(x)
    assert ok, status
    X, U, _ = ctrl._split(np.asarray(sol["x"]).reshape(-1))
    assert 0.05 < np.abs(U[0]).max() < 0.45          # a real manoeuvre, no torque at its bound
    return x, X, U


def test_rk4_polynomial_is_rk4_on_a_linear_system():
    rng = np.random.default_rng(1)
    J = rng.standard_normal((2, 5, 5))
    h, ns = 0.1, 3
    z0 = rng.standard_normal(5)
    for b in range(2):
        z = z0.copy()
        for _ in range(ns):                  # classical RK4 on z' = J z
            k1 = J[b] @ z
            k2 = J[b] @ (z + h / 2 * k1)
            k3 = J[b] @ (z + h / 2 * k2)
            k4 = J[b] @ (z + h * k3)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        np.testing.assert_allclose(rk4_polynomial(J, h, ns)[b] @ z0, z, rtol=1e-13, atol=1e-13)


def test_ros2_is_its_l_stable_stability_function_and_second_order_with_any_w():
    import casadi as ca
    g = ROS2_GAMMA
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    Wi_s = ca.SX.sym("Wi", 2, 2)
    for lam in (-0.3, -50.0, 2.0j, 40.0j, -1e6):
        J = np.array([[lam.real, -lam.imag], [lam.imag, lam.real]])   # eigenvalues lam, conj
        f = ca.Function("f", [x, u], [ca.mtimes(ca.DM(J), x)])
        h = 0.5
        Wi = np.linalg.inv(np.eye(2) - g * h * J)
        step = ca.Function("s", [x, u, Wi_s], [ros2_steps(f, x, u, Wi_s, h, 1)])
        z = h * lam
        R = (1 + (1 - 2 * g) * z + (g * g - 2 * g + 0.5) * z * z) / (1 - g * z) ** 2
        M = np.column_stack([np.asarray(step(e, 0.0, Wi)).ravel() for e in np.eye(2)])
        assert abs(np.linalg.eigvals(M)[0] - R) < 1e-12 * max(1.0, abs(R)) or \
            abs(np.linalg.eigvals(M)[1] - R) < 1e-12 * max(1.0, abs(R))
        assert abs(R) <= 1.0 + 1e-14 and (lam != -1e6 or abs(R) < 1e-5)
    # second order on a pendulum, W made of the Jacobian at the wrong state (a W-method)
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], -ca.sin(x[0]) - 0.2 * x[1] + u[0])])
    J0 = np.array([[0.0, 1.0], [-np.cos(1.3), -0.2]])
    x0, T = np.array([0.9, 0.0]), 4.0
    ref = x0.copy()
    for _ in range(4000):                           # RK4 reference, h = 1e-3
        from sailctrl.integrate_batch import rk4_step
        ref = rk4_step(lambda t, xx, uu: np.array([xx[1], -np.sin(xx[0]) - 0.2 * xx[1] + 0.1]),
                       0.0, ref, None, T / 4000)
    errs = []
    for n in (40, 80, 160):
        h = T / n
        Wi = np.linalg.inv(np.eye(2) - g * h * J0)
        step = ca.Function("s", [x, u, Wi_s], [ros2_steps(f, x, u, Wi_s, h, n)])
        errs.append(np.abs(np.asarray(step(x0, 0.1, Wi)).ravel() - ref).max())
    assert 3.4 < errs[0] / errs[1] < 4.6 and 3.4 < errs[1] / errs[2] < 4.6


def test_ros2_sensitivities_are_the_stage_derivatives_on_a_linear_system():
    import casadi as ca
    rng = np.random.default_rng(5)
    n, m, h, ns = 4, 2, 0.3, 3
    Jx, Ju = rng.standard_normal((2, n, n)), rng.standard_normal((2, n, m))
    Wi = np.linalg.inv(np.eye(n) - ROS2_GAMMA * h * (Jx + 0.3 * rng.standard_normal((2, n, n))))
    x, u, W_s = ca.SX.sym("x", n), ca.SX.sym("u", m), ca.SX.sym("W", n, n)
    A, B = ros2_sensitivities(Jx, Ju, Wi, h, ns)
    for b in range(2):
        f = ca.Function("f", [x, u], [ca.mtimes(ca.DM(Jx[b]), x) + ca.mtimes(ca.DM(Ju[b]), u)])
        xn = ros2_steps(f, x, u, W_s, h, ns)
        jac = ca.Function("j", [x, u, W_s], [ca.jacobian(xn, x), ca.jacobian(xn, u)])
        Ae, Be = (np.asarray(M) for M in jac(np.zeros(n), np.zeros(m), Wi[b]))
        np.testing.assert_allclose(A[b], Ae, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(B[b], Be, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("sens,integ", [("exact", "rk4"), ("midpoint", "rk4"),
                                        ("exact", "ros2"), ("midpoint", "ros2")])
def test_condensed_linearization_predicts_the_rollout(plant, sens, integ):
    """x_k(U + e dU) - x_k(U) = e G_k dU + O(e^2) (exact), + O(e h^2) (midpoint); ROS2: the
    roll-out with the plan's W (the stage map the QP linearizes)."""
    ctrl = _rti(plant, substeps=2, sensitivities=sens, shooting="single", integrator=integ)
    x0 = plant.initial_state()
    rng = np.random.default_rng(0)
    U = 0.2 * rng.uniform(-1, 1, (N, 3))
    ctrl._U, ctrl._X = U.copy(), ctrl._rollout(x0, U)
    args = ctrl._stage_args(ctrl._X[:-1], U)
    d, A, B, *_ = ctrl._linearize()
    assert np.abs(d).max() <= 1e-14
    G, g = ctrl._condense(d, A, B)
    dU = rng.uniform(-1, 1, 3 * N)
    errs = []
    for e in (1e-3, 1e-4):
        Ue = U + e * dU.reshape(N, 3)
        Xe = np.asarray(ctrl._stageN(x0, Ue.T, *args)[0]).T
        errs.append(np.abs(Xe - ctrl._X[1:] - e * (G @ dU)).max() / e)
    if sens == "exact":
        assert errs[1] < 0.2 * errs[0] and errs[1] < 1e-5
    else:
        resp = np.abs(G @ dU).max()
        assert errs[1] < 0.05 * resp


@pytest.mark.parametrize("shooting", ["multiple", "single"])
def test_exact_iteration_converges_to_ipopt(plant, ipopt_plan, shooting):
    x, X_ref, U_ref = ipopt_plan
    ctrl = _rti(plant, sensitivities="exact", shooting=shooting, initial_iterations=60)
    ctrl.step(0.0, x)
    np.testing.assert_allclose(ctrl._U, U_ref, atol=1e-6)
    np.testing.assert_allclose(ctrl._X, X_ref, atol=1e-6)
    assert ctrl.statuses == {"solved": 1} and ctrl.fallbacks == 0   # one sample


@pytest.mark.parametrize("shooting", ["multiple", "single"])
def test_exact_iteration_converges_to_ipopt_with_an_active_soft_bound(plant, ipopt_plan,
                                                                      shooting):
    """|wx| <= 1e-3 rad/s at slack weight 10 is broken by the optimal plan (IPOPT's slack
    1.6e-4): the RTI fixed point has IPOPT's torques and slack, so DAQP's soft constraints
    (rho = 1 / (2 w)) price the slack as the NLP's w (s + s^2)."""
    x = ipopt_plan[0]
    kw = dict(output_max={"wx": 1e-3}, slack_weight=10.0)
    nm = NonlinearMPC.design(plant, 2.0, horizon=N, target_axis=TARGET, torque_max=0.5,
                             solver="ipopt", tol=1e-10, max_iter=500, **kw)
    sol, ok, status, _ = nm.solve(x)
    assert ok, status
    _, U_ref, S_ref = nm._split(np.asarray(sol["x"]).reshape(-1))
    assert S_ref.max() > 1e-4                             # the bound is broken by the optimum
    ctrl = _rti(plant, sensitivities="exact", shooting=shooting, initial_iterations=100, **kw)
    ctrl.step(0.0, x)
    np.testing.assert_allclose(ctrl._U, U_ref, atol=1e-7)
    assert ctrl.max_slack == pytest.approx(S_ref.max(), rel=1e-3)
    assert ctrl.statuses == {"solved, soft bound active": 1} and ctrl.soft_bound_violations == 1


def test_midpoint_sensitivities_converge_with_the_substeps():
    """On a stiff flexible spinner (mode at 30 x the spin rate) the midpoint sensitivities err
    by freezing the Jacobian over the stage, not by the substeps: the same error for odd and
    even counts (the midpoint is the state at dt/2, also inside a substep; taking one RK4 step
    of dt/2 instead made the odd counts 10x worse)."""
    model = flexible_spinner(f_ratio=30.0)
    x0 = np.asarray(operating_point(model)[0], float)
    rng = np.random.default_rng(3)
    x0 = x0 + 1e-3 * rng.standard_normal(x0.size)
    U = 0.1 * rng.uniform(-1, 1, (3, 3))
    errs = []
    for ns in (5, 6, 7, 8):
        out = []
        for sens in ("midpoint", "exact"):
            c = RealTimeIterationMPC.design(model, 2.0, horizon=3, target_axis=TARGET,
                                            torque_max=0.5, substeps=ns, sensitivities=sens,
                                            shooting="single")
            c._U = U.copy()
            c._X = c._rollout(x0, U)
            out.append(c._linearize()[1:3])
        (Am, Bm), (Ae, Be) = out
        errs.append(max(np.abs(Am - Ae).max() / np.abs(Ae).max(),
                        np.abs(Bm - Be).max() / np.abs(Be).max()))
    assert max(errs) < 0.02 and max(errs) < 1.2 * min(errs), errs


def test_midpoint_iteration_is_near_ipopt(plant, ipopt_plan):
    x, _, U_ref = ipopt_plan
    ctrl = _rti(plant, initial_iterations=60)
    ctrl.step(0.0, x)
    err = np.abs(ctrl._U - U_ref).max()
    assert 1e-6 < err < 0.03 * 0.5        # inexact, but within 3 % of the torque bound


def test_compiled_equals_uncompiled(plant):
    x0 = plant.initial_state()
    runs = []
    for compiled in (False, True):
        ctrl = _rti(plant, compiled=compiled)
        runs.append(run_closed_loop(plant, ctrl, 40.0, x0=x0, target_axis=TARGET))
    assert runs[1].controller_info["compiled"] and Path(ctrl.library).is_file()
    np.testing.assert_allclose(runs[1].u, runs[0].u, atol=1e-9)
    assert np.abs(runs[0].u).max() > 0.1


def test_rti_file_settles_like_ipopt(plant):
    """The IPOPT file's problem with solver = 'rti': settles within its settling time + 2
    samples, reaches 0.05 deg, keeps the torque bound, no fallbacks."""
    res = {}
    for solver in ("ipopt", "rti"):
        cfg = load_controller(BASE, **{"mpc.solver": solver})
        ctrl = build_controller(cfg, sailctrl.load_model(cfg["design"]["model"]))
        res[solver] = run_closed_loop(plant, ctrl, cfg["run"]["t_final"],
                                      x0=plant.initial_state(), target_axis=TARGET,
                                      pointing_tol_deg=cfg["metrics"]["pointing_tol_deg"])
    info = res["rti"].controller_info
    assert info["solver"] == "rti-daqp" and info["fallbacks"] == 0
    assert np.abs(res["rti"].u).max() <= 0.5 + 1e-12
    t_ref = res["ipopt"].metrics["pointing_settling_time_s"]
    t_rti = res["rti"].metrics["pointing_settling_time_s"]
    assert t_ref is not None and t_rti is not None and t_rti <= t_ref + 2 * 2.0
    assert res["rti"].metrics["pointing_final_error_deg"] < 0.05


@pytest.mark.parametrize("integ,substeps", [("rk4", 1), ("ros2", 4)])
def test_momentum_pointing_repoints_the_angular_momentum(plant, integ, substeps):
    """point = 'momentum' on the rigid spinner: H (and, with q_alignment, the hub axis) ends
    within 0.1 deg of the target; the torque bound holds.  RK4 at one substep per 2 s stage
    ends 0.0005 deg off; ROS2, second order, ends off by its prediction error: 0.16 / 0.054 /
    0.016 deg at 1 / 2 / 4 substeps (measured), so 4 here."""
    ctrl = _rti(plant, point="momentum", q_alignment=1e3, integrator=integ, substeps=substeps)
    res = run_closed_loop(plant, ctrl, 200.0, x0=plant.initial_state(), target_axis=TARGET)
    m = res.metrics
    assert res.controller_info["pointing"] == "angular momentum"
    assert m["pointing_momentum_final_error_deg"] < 0.1 and m["pointing_final_error_deg"] < 0.1
    assert m["pointing_momentum_settling_time_s"] is not None
    assert np.abs(res.u).max() <= 0.5 + 1e-12 and res.controller_info["fallbacks"] == 0


def test_bound_that_cannot_be_met_is_reported(plant):
    """|wz| <= 0.01 rad/s cannot be met by a 0.157 rad/s spinner: every sample's plan carries
    slack (counted once per sample, however many SQP steps), the loop runs, the torque holds."""
    ctrl = _rti(plant, output_max={"wz": 0.01}, iterations=3)
    res = run_closed_loop(plant, ctrl, 20.0, x0=plant.initial_state(), target_axis=TARGET)
    info = res.controller_info
    assert res.status == 0, res.message
    assert info["bounded_outputs"] == ["wz"] and info["max_slack"] > 0.1
    assert info["fallbacks"] == 0 and info["soft_bound_violations"] == info["solves"] == 10
    assert sum(info["statuses"].values()) == info["solves"]
    assert np.all(np.isfinite(res.u)) and np.abs(res.u).max() <= 0.5 + 1e-12


def test_non_finite_rollout_falls_back(plant):
    ctrl = _rti(plant)
    y = plant.initial_state()[:7]
    assert np.all(np.isfinite(ctrl.step(0.0, y)))
    bad = y.copy()
    bad[4] = np.nan
    u = ctrl.step(2.0, bad)
    assert np.all(np.isfinite(u)) and np.abs(u).max() <= 0.5
    assert ctrl.info()["fallbacks"] == 1 and "non-finite roll-out" in ctrl.info()["statuses"]


def test_ros2_rollout_that_diverges_with_the_plans_w_is_redone_with_its_own(plant):
    """Single shooting with ROS2 stages makes W from the last plan's states; when the roll-out
    with those goes non-finite (here: a plan state poisoned so that its W is NaN), W is remade
    along the roll-out itself and the step solves (counted in w_refreshes), and that roll-out
    is the sequential one (_rollout) to round-off."""
    ctrl = _rti(plant, integrator="ros2", substeps=2, shooting="single")
    x0 = plant.initial_state()
    ctrl._U = 0.1 * np.ones((N, 3))
    ctrl._X = ctrl._rollout(x0, ctrl._U)
    ref = ctrl._rollout(x0, ctrl._U)
    ctrl._X[5, 4] = np.nan                          # the last plan's state 5: W is NaN there
    ok, status, *_ = ctrl.sqp_step()
    assert ok, status
    assert ctrl.w_refreshes == 1 and ctrl.info()["w_refreshes"] == 1
    ctrl2 = _rti(plant, integrator="ros2", substeps=2, shooting="single")
    ctrl2._U, ctrl2._X = 0.1 * np.ones((N, 3)), ref.copy()
    d, *_ = ctrl2._linearize()
    assert np.abs(d).max() <= 1e-14 and ctrl2.w_refreshes == 0


def test_parameters_and_file_keys_are_checked(plant):
    for kw, msg in ((dict(sensitivities="fd"), "sensitivities"),
                    (dict(shooting="double"), "shooting"), (dict(r=0.0), "r must be > 0"),
                    (dict(q_alignment=1.0), "q_alignment"), (dict(horizon=0), "horizon"),
                    (dict(point="sun"), "point"), (dict(target_axis=[0, 0, 0]), "target_axis"),
                    (dict(torque_max=-0.5), "torque_max"), (dict(slack_weight=0.0), "slack_weight"),
                    (dict(terminal_weight=-1.0), "terminal_weight"),
                    (dict(q_pointing=-1.0), "q_pointing"),
                    (dict(output_max={"wx": -1e-3}), "output_max.wx"),
                    (dict(integrator="euler"), "integrator")):
        args = dict(horizon=N, target_axis=TARGET, torque_max=0.5)
        args.update(kw)
        with pytest.raises(ParameterError, match=msg):
            RealTimeIterationMPC.design(plant, 2.0, **args)
    with pytest.raises(ModelFileError, match="mpc.shooting"):
        load_controller(BASE, **{"mpc.solver": "rti", "mpc.shooting": "triple"})
    with pytest.raises(ModelFileError, match="mpc.solver"):
        load_controller(BASE, **{"mpc.solver": "acados"})
    with pytest.raises(ModelFileError, match="mpc.soft"):
        load_controller(BASE, **{"mpc.solver": "rti", "mpc.soft": False})
    with pytest.raises(ModelFileError, match="mpc.hessian"):
        load_controller(BASE, **{"mpc.solver": "rti", "mpc.hessian": "exact"})
    with pytest.raises(ModelFileError, match="mpc.sensitivities"):
        load_controller(BASE, **{"mpc.sensitivities": "exact"})       # the file's ipopt
    with pytest.raises(ModelFileError, match="mpc.integrator"):
        load_controller(BASE, **{"mpc.integrator": "ros2"})           # the file's ipopt
    cfg = load_controller(BASE, **{"mpc.solver": "rti", "mpc.sqp_iterations": 2,
                                   "mpc.sensitivities": "exact", "mpc.shooting": "single"})
    ctrl = build_controller(cfg, plant)
    assert (ctrl.iterations, ctrl.sensitivities, ctrl.shooting) == (2, "exact", "single")
