"""Compiled CasADi functions called on NumPy buffers (sailctrl/compile.py).

Truth: CasADi's own evaluation of the same function.
"""

import casadi as ca
import numpy as np
import pytest

from sailctrl.compile import (TRAJECTORY_SOURCE, CompiledFunction, CompiledTrajectory,
                              compile_library, compile_source, compiler_available)
from sailctrl.errors import ParameterError

pytestmark = pytest.mark.skipif(not compiler_available(), reason="needs a C compiler")


def test_compiled_function_equals_casadi_on_a_map():
    x, p = ca.SX.sym("x", 4), ca.SX.sym("p", 2)
    f = ca.Function("f_cf", [x, p], [ca.vertcat(ca.sin(x[0]) * p[0], ca.dot(x, x) + p[1]),
                                     ca.horzcat(x[:2], x[2:])])
    fm = f.map(7)
    cf = CompiledFunction(fm, compile_library([fm], "test_cf"))
    rng = np.random.default_rng(0)
    X, P = rng.normal(size=(7, 4)), rng.normal(size=(7, 2))     # samples in rows
    y0, y1 = cf(X, P)
    r0, r1 = fm(X.T, P.T)
    assert np.allclose(y0, np.asarray(r0).T, rtol=1e-14, atol=0)
    assert np.allclose(y1, np.asarray(r1).T, rtol=1e-14, atol=0)
    with pytest.raises(ParameterError, match="input 0 needs 4 x 7"):
        cf(X[:3], P)
    with pytest.raises(ParameterError, match="2 inputs"):
        cf(X)


def test_compiled_function_refuses_sparse_outputs():
    x = ca.SX.sym("x", 2)
    f = ca.Function("f_sparse", [x], [ca.diag(x)])
    with pytest.raises(ParameterError, match="output 0 is not dense"):
        CompiledFunction(f, compile_library([f], "test_cf_sparse"))


def test_compile_source_caches_by_content(tmp_path, monkeypatch):
    monkeypatch.setenv("SAILCTRL_CACHE", str(tmp_path))
    src = "double twice(double x) { return 2.0 * x; }\n"
    a = compile_source(src, "twice")
    assert a == compile_source(src, "twice")                 # cached
    assert compile_source(src + "\n", "twice") != a          # new content, new library
    import ctypes
    lib = ctypes.CDLL(a)
    lib.twice.restype, lib.twice.argtypes = ctypes.c_double, [ctypes.c_double]
    assert lib.twice(1.25) == 2.5


def _pendulum_step():
    """One RK4 sample of a damped, driven pendulum with a nonlinear output (SX)."""
    from sailctrl.integrate_batch import _rk_expr
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], -ca.sin(x[0]) - 0.1 * x[1] + u[0])])
    xn = _rk_expr(f, x, u, 0.05, 2, "rk4")
    return ca.Function("step_y", [x, u], [xn, ca.vertcat(ca.cos(xn[0]), xn[1] * u[0])])


def test_compiled_trajectory_equals_the_mapaccum_bit_for_bit():
    """The library's C loop over samples is the same arithmetic as CasADi's mapaccum of the
    compiled sample (truth: the mapaccum), for any length; bad shapes are named."""
    step = _pendulum_step()
    so = compile_library([step], "test_traj", extra_source=TRAJECTORY_SOURCE)
    run = CompiledTrajectory(step, so)
    rng = np.random.default_rng(3)
    x0 = np.array([0.4, -0.2])
    for N in (1, 7, 300):
        U = rng.normal(size=(N, 1))
        X, Y = run(x0, U)
        Xr, Yr = ca.external("step_y", so).mapaccum("acc", N)(x0, U.T)
        assert np.array_equal(X, np.asarray(Xr).T) and np.array_equal(Y, np.asarray(Yr).T)
    with pytest.raises(ParameterError, match="x0 needs 2 values"):
        run(np.zeros(3), U)
    with pytest.raises(ParameterError, match=r"U must have shape \(nsteps, 1\)"):
        run(x0, np.zeros((5, 2)))


def test_compiled_trajectory_stops_at_the_first_state_that_is_not_finite():
    """A diverging run (``x -> 10 x^2`` from 2: overflows at the 8th sample) is the mapaccum's
    bit for bit up to and with its first non-finite state, NaN after it (not computed);
    the output rows likewise."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    xn = ca.vertcat(10 * x[0] * x[0], x[1] + u[0])
    step = ca.Function("step_y", [x, u], [xn, ca.vertcat(xn[0] + xn[1])])
    so = compile_library([step], "test_traj_blowup", extra_source=TRAJECTORY_SOURCE)
    run = CompiledTrajectory(step, so)
    U = np.ones((20, 1))
    X, Y = run(np.array([2.0, 0.0]), U)
    Xr, Yr = (np.asarray(a).T for a in ca.external("step_y", so).mapaccum("acc", 20)(
        np.array([2.0, 0.0]), U.T))
    first = int(np.argmin(np.all(np.isfinite(Xr), axis=1)))
    assert first == 7 and np.isinf(Xr[first, 0])
    assert np.array_equal(X[:first + 1], Xr[:first + 1])
    assert np.array_equal(Y[:first + 1], Yr[:first + 1])
    assert np.all(np.isnan(X[first + 1:])) and np.all(np.isnan(Y[first + 1:]))
    assert np.array_equal(X[:, 1][:first + 1], np.arange(1.0, first + 2))


def test_compiled_calls_from_threads_do_not_share_work_arrays():
    """Compiled functions write their work arrays: four threads calling one trajectory and
    one mapped function at once give each call's serial result exactly (they shared one set
    of arrays at first, and a thread pool's gramians differed from the serial ones)."""
    import concurrent.futures as cf_

    step = _pendulum_step()
    run = CompiledTrajectory(step, compile_library([step], "test_traj", extra_source=TRAJECTORY_SOURCE))
    fm = step.map(50)
    fmap = CompiledFunction(fm, compile_library([fm], "test_traj_map"))
    rng = np.random.default_rng(4)
    cases = [(rng.normal(size=2), rng.normal(size=(400, 1))) for _ in range(16)]
    serial = [run(x0, U) for x0, U in cases]
    smap = [fmap(np.tile(x0, (50, 1)), U[:50]) for x0, U in cases]

    def both(case):
        x0, U = case
        return run(x0, U), fmap(np.tile(x0, (50, 1)), U[:50])
    with cf_.ThreadPoolExecutor(4) as pool:
        for _ in range(5):
            for (tr, mp), s, sm in zip(pool.map(both, cases), serial, smap):
                assert all(np.array_equal(a, b) for a, b in zip(tr, s))
                assert all(np.array_equal(a, b) for a, b in zip(mp, sm))
