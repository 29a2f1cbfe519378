"""The two QP backends of the linear MPC against hand solutions and against each other.

Truths: the scalar one-stage problem has a closed-form minimizer (interior, torque bound active,
soft output bound active with the linear + quadratic slack cost); the multi-stage problem without
active inequalities is an equality-constrained QP whose KKT system is solved here directly.
"""

import numpy as np
import pytest

from sailctrl.control.qp_backends import QP_SOLVERS, MPCProblem, make_qp
from sailctrl.errors import ParameterError

SOLVERS = sorted(QP_SOLVERS)


def _scalar(q=2.0, r=1.0, tm=10.0, ymax=None, w=5.0, soft=True):
    """One stage, one state: xi_1 = x1 + u_x; cost q xi^2 + qx xi + r |u|^2 (+ w (s + s^2))."""
    Cy = np.array([[1.0]]) if ymax is not None else np.zeros((0, 1))
    lo = np.array([-ymax]) if ymax is not None else np.zeros(0)
    return MPCProblem(np.eye(1), np.array([[1.0, 0.0, 0.0]]), np.array([[q]]), np.ones(1), r,
                      Cy, lo, -lo, np.full(3, tm), w, soft)


@pytest.mark.parametrize("name", SOLVERS)
def test_scalar_problem_matches_the_hand_solution(name):
    q, r, qx, w = 2.0, 1.0, -12.0, 5.0
    # interior: 2 (q + r) u + qx = 0
    sol = make_qp(_scalar(q, r), name).solve(np.zeros(1), np.array([[qx]]))
    assert sol.u[0] == pytest.approx([-qx / (2 * (q + r)), 0.0, 0.0], abs=1e-6)
    assert sol.max_slack == 0.0 and not sol.relaxed
    # torque bound active: u = tm
    sol = make_qp(_scalar(q, r, tm=1.5), name).solve(np.zeros(1), np.array([[qx]]))
    assert sol.u[0, 0] == pytest.approx(1.5, abs=1e-6)
    # soft output bound active: 2 (q + r) u + qx + w + 2 w (u - ymax) = 0
    ymax = 0.5
    u_star = (2 * w * ymax - qx - w) / (2 * (q + r) + 2 * w)
    sol = make_qp(_scalar(q, r, ymax=ymax, w=w), name).solve(np.zeros(1), np.array([[qx]]))
    assert sol.u[0, 0] == pytest.approx(u_star, abs=1e-5)
    assert sol.max_slack == pytest.approx(u_star - ymax, abs=1e-5)
    # the same bound hard: u = ymax exactly
    sol = make_qp(_scalar(q, r, ymax=ymax, w=w, soft=False), name).solve(
        np.zeros(1), np.array([[qx]]))
    assert sol.u[0, 0] == pytest.approx(ymax, abs=1e-5) and not sol.relaxed


@pytest.mark.parametrize("name", SOLVERS)
def test_infeasible_hard_bound_is_relaxed_to_the_soft_solution(name):
    """x1 = 3 with |u| <= 1 cannot reach |xi| <= 0.5: relaxed for the sample, and the answer is
    the soft problem's (closed form: u at its bound -1)."""
    prob = _scalar(tm=1.0, ymax=0.5, soft=False)
    sol = make_qp(prob, name).solve(np.array([3.0]), np.zeros((1, 1)))
    assert sol.relaxed and sol.status.startswith("relaxed")
    assert sol.u[0, 0] == pytest.approx(-1.0, abs=1e-6)
    assert sol.max_slack == pytest.approx(3.0 - 1.0 - 0.5, abs=1e-5)


def _random_problem(seed, N=8, nx=6, ny=2, tm=100.0, ymax=100.0):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(nx, nx))
    Ad = A / (1.05 * np.max(np.abs(np.linalg.eigvals(A))))
    Bd = rng.normal(size=(nx, 3))
    L = rng.normal(size=(nx, nx))
    wts = np.ones(N)
    wts[-1] = 5.0
    Cy = rng.normal(size=(ny, nx))
    return MPCProblem(Ad, Bd, L @ L.T / nx, wts, 0.7, Cy, np.full(ny, -ymax), np.full(ny, ymax),
                      np.full(3, tm), 1e3, True), rng


@pytest.mark.parametrize("name", SOLVERS)
def test_multistage_problem_matches_the_kkt_solution(name):
    """Bounds far away: the minimizer solves the KKT system of the equality-constrained QP."""
    prob, rng = _random_problem(0)
    N, nx = prob.N, prob.nx
    x1, qx = rng.normal(size=nx), rng.normal(size=(N, nx))
    # z = [xi_1..xi_N, u_0..u_{N-1}]; xi_1 - Bd u_0 = x1, xi_{j+1} - Ad xi_j - Bd u_j = 0
    nz = N * nx + 3 * N
    P = np.zeros((nz, nz))
    for j, w in enumerate(prob.wts):
        P[j * nx:(j + 1) * nx, j * nx:(j + 1) * nx] = 2 * w * prob.Q
    P[N * nx:, N * nx:] = 2 * prob.r * np.eye(3 * N)
    c = np.concatenate([qx.ravel(), np.zeros(3 * N)])
    E = np.zeros((N * nx, nz))
    b = np.zeros(N * nx)
    for j in range(N):
        E[j * nx:(j + 1) * nx, j * nx:(j + 1) * nx] = np.eye(nx)
        E[j * nx:(j + 1) * nx, N * nx + 3 * j:N * nx + 3 * j + 3] = -prob.Bd
        if j:
            E[j * nx:(j + 1) * nx, (j - 1) * nx:j * nx] = -prob.Ad
    b[:nx] = x1
    K = np.block([[P, E.T], [E, np.zeros((N * nx, N * nx))]])
    z = np.linalg.solve(K, np.concatenate([-c, b]))[:nz]
    u_kkt = z[N * nx:].reshape(N, 3)
    sol = make_qp(prob, name).solve(x1, qx)
    assert np.abs(u_kkt).max() < 50                      # the bounds are inactive indeed
    assert np.allclose(sol.u, u_kkt, atol=1e-5 * max(1.0, np.abs(u_kkt).max()))


def test_backends_agree_with_active_torque_and_output_bounds():
    """Active torque and soft output bounds: the sparse ADMM (OSQP) and the dense active-set
    (DAQP) solutions of the same problem agree, sample after sample (warm starts on)."""
    prob, rng = _random_problem(1, tm=0.3, ymax=0.4)
    qps = {name: make_qp(prob, name, {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 200000}
                         if name == "osqp"
                         else None) for name in SOLVERS}
    active = 0
    for _ in range(5):
        x1, qx = rng.normal(size=prob.nx), rng.normal(size=(prob.N, prob.nx))
        sols = {name: qp.solve(x1, qx) for name, qp in qps.items()}
        u = [s.u for s in sols.values()]
        assert np.allclose(u[0], u[1], atol=1e-4)
        assert sols["osqp"].max_slack == pytest.approx(sols["daqp"].max_slack, abs=1e-4)
        active += np.sum(np.abs(np.abs(u[0]) - 0.3) < 1e-6)
    assert active > 0


def test_unknown_solver_is_named():
    with pytest.raises(ParameterError, match="qp_solver must be one of .*'qpoases'"):
        make_qp(_scalar(), "qpoases")


def test_hard_bounds_relaxed_sample_after_sample_agree_with_osqp():
    """Hard output bounds, states that make some samples infeasible: each backend relaxes the
    same samples, the plans agree, and a sample reported solved (not relaxed) meets its bound
    (regression: a DAQP model set up hard and made soft to relax returned NaN, then reported
    broken bounds as solved)."""
    import dataclasses
    prob, rng = _random_problem(0, tm=1.0, ymax=0.5)
    prob = dataclasses.replace(prob, soft=False)
    qps = {name: make_qp(prob, name, {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 400000}
                         if name == "osqp" else None) for name in SOLVERS}
    relaxed = 0
    for k in range(8):
        x1 = [0.1, 5.0][k % 2] * rng.normal(size=prob.nx)
        qx = rng.normal(size=(prob.N, prob.nx))
        sols = {name: qp.solve(x1, qx) for name, qp in qps.items()}
        assert sols["osqp"].relaxed == sols["daqp"].relaxed
        assert np.allclose(sols["osqp"].u, sols["daqp"].u, atol=1e-4)
        relaxed += sols["daqp"].relaxed
        if not sols["daqp"].relaxed:
            assert sols["daqp"].max_slack < 1e-6
    assert 0 < relaxed < 8
