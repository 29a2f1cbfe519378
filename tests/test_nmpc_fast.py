"""The fast nonlinear MPC (sqpmethod, real-time iteration, compiled NLP functions).

Truths, not speed (speed is measured in benchmarks/nmpc.py):
- the SQP variants iterated to convergence, and the real-time iteration repeated at a fixed
  state, give the first control move of IPOPT's solution of the same NLP;
- the compiled functions give the same closed loop as CasADi's virtual machine (to round-off),
  so the library holds the Gauss-Newton Hessian, not another one;
- the real-time iteration still does the job: the 10 deg re-pointing settles within the
  IPOPT variant's settling time plus two samples;
- a bound that cannot be met is reported (slack), a failed solve falls back, neither crashes;
- the new controller-file keys are validated; the fast file poses the base file's problem.
"""

from pathlib import Path

import numpy as np
import pytest

import sailctrl
from sailctrl.control import NonlinearMPC, run_closed_loop
from sailctrl.control.design import build_controller, load_controller
from sailctrl.errors import ModelFileError, ParameterError

CONTROLLERS = Path(__file__).resolve().parent.parent / "controllers"
BASE = CONTROLLERS / "attitude_mpc_rigid_nmpc.toml"
RTI = CONTROLLERS / "attitude_mpc_rigid_nmpc_rti.toml"
TH = np.radians(10.0)
TARGET = np.array([np.sin(TH), 0.0, np.cos(TH)])
FAST = dict(solver="sqpmethod", qpsol="qrqp", hessian="gauss-newton", sqp_iterations=1)
N = 20


@pytest.fixture(scope="module")
def plant():
    return sailctrl.load_model("rigid_sail")


def _mpc(plant, **kw):
    return NonlinearMPC.design(plant, 2.0, horizon=N, target_axis=TARGET, torque_max=0.5, **kw)


@pytest.fixture(scope="module")
def ipopt_move(plant):
    """IPOPT's first move for the NLP at a state mid-manoeuvre (t = 32 s of the IPOPT closed
    loop: the moves are no longer saturated), solved tightly."""
    ctrl = _mpc(plant, solver="ipopt", tol=1e-10, max_iter=200)
    res = run_closed_loop(plant, ctrl, 32.0, x0=plant.initial_state(), target_axis=TARGET)
    x = res.y[np.searchsorted(res.t, 32.0), [res.output_labels.index(lab)
                                               for lab in plant.state_labels]]
    sol, ok, status, _ = ctrl.solve(x)
    assert ok, status
    u = np.asarray(sol["x"]).reshape(-1)[ctrl._nX:ctrl._nX + 3]
    assert 0.05 < np.abs(u).max() < 0.45    # a real manoeuvre, no input at its bound
    return x, u


@pytest.mark.parametrize("opts", [dict(hessian="gauss-newton"), dict(hessian="exact"),
                                  dict(hessian="gauss-newton", compiled=True)],
                         ids=["gn", "exact", "gn-compiled"])
def test_converged_sqp_matches_ipopt(plant, ipopt_move, opts):
    x, u_ref = ipopt_move
    ctrl = _mpc(plant, solver="sqpmethod", qpsol="qrqp", sqp_iterations=0, tol=1e-8,
                max_iter=300, **opts)
    sol, ok, status, _ = ctrl.solve(x)
    assert ok, status
    u = np.asarray(sol["x"]).reshape(-1)[ctrl._nX:ctrl._nX + 3]
    np.testing.assert_allclose(u, u_ref, atol=1e-6)


def test_real_time_iteration_converges_to_ipopt(plant, ipopt_move):
    """Repeating the one-step RTI at a fixed state (warm start primal + dual) reaches the NLP's
    solution: the scheme's fixed point is IPOPT's answer."""
    x, u_ref = ipopt_move
    ctrl = _mpc(plant, compiled=True, **FAST)
    w, lg, lx = None, None, None
    for _ in range(60):
        sol, ok, status, _ = ctrl.solve(x, w, lg, lx)
        assert ok, status
        w = np.asarray(sol["x"]).reshape(-1)
        lg, lx = np.asarray(sol["lam_g"]).reshape(-1), np.asarray(sol["lam_x"]).reshape(-1)
    np.testing.assert_allclose(w[ctrl._nX:ctrl._nX + 3], u_ref, atol=1e-6)


def test_compiled_equals_uncompiled(plant):
    x0 = plant.initial_state()
    runs = []
    for compiled in (False, True):
        ctrl = _mpc(plant, compiled=compiled, **FAST)
        runs.append(run_closed_loop(plant, ctrl, 40.0, x0=x0, target_axis=TARGET))
    assert runs[1].controller_info["compiled"] and Path(ctrl.library).is_file()
    np.testing.assert_allclose(runs[1].u, runs[0].u, atol=1e-9)
    assert np.abs(runs[0].u).max() > 0.1


def test_rti_closed_loop_does_the_job(plant):
    """The fast controller file settles within the IPOPT file's settling time + 2 samples."""
    res = {}
    for f in (BASE, RTI):
        cfg = load_controller(f)
        ctrl = build_controller(cfg, sailctrl.load_model(cfg["design"]["model"]))
        res[f.stem] = run_closed_loop(plant, ctrl, cfg["run"]["t_final"],
                                      x0=plant.initial_state(), target_axis=TARGET,
                                      pointing_tol_deg=cfg["metrics"]["pointing_tol_deg"])
    ref, fast = res[BASE.stem], res[RTI.stem]
    info = fast.controller_info
    assert info["mode"] == "rti" and info["compiled"] and info["hessian"] == "gauss-newton"
    assert info["fallbacks"] == 0 and set(info["statuses"]) <= {
        "Solve_Succeeded", "Maximum_Iterations_Exceeded"}
    assert np.abs(fast.u).max() <= 0.5 + 1e-12
    t_ref = ref.metrics["pointing_settling_time_s"]
    t_fast = fast.metrics["pointing_settling_time_s"]
    assert t_ref is not None and t_fast is not None and t_fast <= t_ref + 2 * 2.0
    assert fast.metrics["pointing_final_error_deg"] < 0.05


def test_bound_that_cannot_be_met_is_reported(plant):
    """|wz| <= 0.01 rad/s cannot be met by a 0.157 rad/s spinner with 0.5 N m: the soft
    bound's slack reports it on every sample; the loop runs and the torque bound holds."""
    ctrl = _mpc(plant, output_max={"wz": 0.01}, compiled=True, **FAST)
    res = run_closed_loop(plant, ctrl, 20.0, x0=plant.initial_state(), target_axis=TARGET)
    info = res.controller_info
    assert res.status == 0, res.message
    assert info["bounded_outputs"] == ["wz"] and info["max_slack"] > 0.1
    assert info["soft_bound_violations"] == info["solves"] and info["fallbacks"] == 0
    assert np.all(np.isfinite(res.u)) and np.abs(res.u).max() <= 0.5 + 1e-12


def test_failed_solve_falls_back(plant):
    """A non-finite measurement makes the solve fail: counted, a finite command returned."""
    ctrl = _mpc(plant, **FAST)
    y = np.concatenate([plant.initial_state()[:7]])
    u1 = ctrl.step(0.0, y)
    bad = y.copy()
    bad[4] = np.nan
    u2 = ctrl.step(2.0, bad)
    assert np.all(np.isfinite(u2)) and np.abs(u2).max() <= 0.5
    assert ctrl.info()["fallbacks"] == 1 and ctrl.info()["solves"] == 2
    assert np.all(np.isfinite(u1))


def test_shift_of_multipliers(plant):
    """lam_g = [x0 block, continuity 1..N, outputs 1..N]: shifted by one stage, last repeated;
    the initial-state block takes the continuity multiplier into x_1."""
    ctrl = NonlinearMPC.design(plant, 2.0, horizon=3, target_axis=TARGET, torque_max=0.5,
                               output_max={"wx": 0.1}, **FAST)
    nx, n = 7, 3
    lc = np.arange(n * nx, dtype=float).reshape(n, nx) + 100
    lo = np.arange(n * 2, dtype=float).reshape(n, 2) + 500
    lg = np.concatenate([np.full(nx, -1.0), lc.ravel(), lo.ravel()])
    lx = np.arange(ctrl._nX + ctrl._nU + ctrl._nS, dtype=float)
    g2, x2 = ctrl._shift_duals(lg, lx)
    np.testing.assert_array_equal(g2[:nx], lc[0])
    np.testing.assert_array_equal(g2[nx:nx + n * nx].reshape(n, nx), lc[[1, 2, 2]])
    np.testing.assert_array_equal(g2[nx + n * nx:].reshape(n, 2), lo[[1, 2, 2]])
    X, U, S = ctrl._split(lx)
    X2, U2, S2 = ctrl._split(x2)
    np.testing.assert_array_equal(X2, X[[1, 2, 3, 3]])
    np.testing.assert_array_equal(U2, U[[1, 2, 2]])
    np.testing.assert_array_equal(S2, S[[1, 2, 2]])


def test_controller_file_keys(plant):
    fast, base = load_controller(RTI), load_controller(BASE)
    assert fast["mpc"]["sqp_iterations"] == 1 and fast["mpc"]["hessian"] == "gauss-newton"
    assert base["mpc"]["sqp_iterations"] == 0
    solver_keys = ("solver", "qpsol", "compiled", "hessian", "sqp_iterations", "max_iter")
    for k in ("plant", "design", "run", "bounds", "metrics"):
        assert fast[k] == base[k]
    assert ({k: v for k, v in fast["mpc"].items() if k not in solver_keys}
            == {k: v for k, v in base["mpc"].items() if k not in solver_keys})
    with pytest.raises(ModelFileError, match="mpc.sqp_iterations"):
        load_controller(RTI, **{"mpc.solver": "ipopt", "mpc.hessian": "exact"})
    with pytest.raises(ModelFileError, match="mpc.hessian"):
        load_controller(BASE, **{"mpc.hessian": "gauss-newton"})
    with pytest.raises(ModelFileError, match="mpc.sqp_iterations"):
        load_controller(RTI, **{"mpc.sqp_iterations": -1})
    with pytest.raises(ParameterError, match="gauss-newton"):
        _mpc(plant, solver="ipopt", hessian="gauss-newton")
    with pytest.raises(ParameterError, match="sqp_iterations"):
        _mpc(plant, solver="ipopt", sqp_iterations=2)
