"""System adapters.  Truths: the user's own update/output functions."""

import math

import control as ct
import numpy as np
import pytest

import sailctrl
from sailctrl import NotSymbolicError, ShapeError


def pendulum(upd):
    return ct.nlsys(upd, lambda t, x, u, p: np.array([x[0]]), states=2, inputs=1, outputs=1,
                    name="pendulum")


def test_numpy_written_nlsys_is_traced_and_reduced():
    """A user model written with numpy is traced to CasADi: same dynamics, reducible, exportable."""
    sys_ = pendulum(lambda t, x, u, p: np.array([x[1], -np.sin(x[0]) - 0.3 * x[1] + u[0]]))
    sym = sailctrl.as_symbolic(sys_)
    assert isinstance(sym, sailctrl.SymbolicSystem)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, u = rng.standard_normal(2), rng.standard_normal(1)
        np.testing.assert_allclose(sym.dynamics(0, x, u), sys_.dynamics(0, x, u), rtol=1e-14)
    rom = sailctrl.balanced_truncation(sys_, order=2, t_final=60.0, dt=0.01,
                                       executor="serial", progress=False)
    z, u = np.array([0.1, -0.2]), np.array([0.3])
    xdot, _ = rom.to_casadi()(z, u)
    np.testing.assert_allclose(np.asarray(xdot).ravel(), rom.dynamics(0, z, u), atol=1e-12)


def test_matrix_written_nlsys_and_default_output_are_traced():
    """``A @ x + B @ u`` on CasADi symbols returns a CasADi vector (not a list): traced, and
    its Hankel values are the Lyapunov ones (to the empirical gramians' time step).  A system
    without an output function (python-control's default: the state) is traced with
    ``y = x``."""
    from scipy.linalg import solve_continuous_lyapunov
    A = np.array([[0.0, 1.0], [-4.0, -0.5]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[1.0, 0.5]])
    lin = ct.nlsys(lambda t, x, u, p: A @ x + B @ u, lambda t, x, u, p: C @ x, states=2,
                   inputs=1, outputs=1, name="lin")
    assert sailctrl.is_symbolic(sailctrl.as_symbolic(lin))
    rom = sailctrl.balanced_truncation(lin, order=2, t_final=60.0, dt=0.01, executor="serial",
                                       progress=False)
    Wc = solve_continuous_lyapunov(A, -B @ B.T)
    Wo = solve_continuous_lyapunov(A.T, -C.T @ C)
    hsv = np.sqrt(np.sort(np.linalg.eigvals(Wc @ Wo).real)[::-1])
    np.testing.assert_allclose(rom.hsv, hsv, rtol=1e-3)
    free = ct.nlsys(lambda t, x, u, p: -x + u[0], None, states=3, inputs=1, name="free")
    sym = sailctrl.as_symbolic(free)
    assert sailctrl.is_symbolic(sym)
    x = np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(sym.dynamics(0, x, [2.0]), [1.0, 4.0, 1.5])
    np.testing.assert_allclose(sym.output(0, x, [2.0]), x)


def test_balanced_truncation_names_a_gramian_not_computed():
    sys_ = pendulum(lambda t, x, u, p: np.array([x[1], -np.sin(x[0]) - 0.3 * x[1] + u[0]]))
    g = sailctrl.empirical_gramians(sys_, t_final=5.0, dt=0.01, executor="serial",
                                    progress=False, which="wc")
    with pytest.raises(sailctrl.errors.ParameterError, match="gramians.wo is None.*which"):
        sailctrl.balanced_truncation(sys_, order=1, gramians=g)


def test_untraceable_nlsys_gets_a_clear_error():
    sys_ = pendulum(lambda t, x, u, p: [x[1], -math.sin(x[0]) + u[0]])
    assert sailctrl.as_symbolic(sys_) is sys_          # numeric algorithms still take it
    g = sailctrl.empirical_gramians(sys_, t_final=5.0, dt=0.01, executor="serial", progress=False)
    assert np.all(np.isfinite(g.wc))
    with pytest.raises(NotSymbolicError, match="accept CasADi symbols.*'pendulum'"):
        sailctrl.balanced_truncation(sys_, order=1, gramians=g)


def test_time_varying_nlsys_is_integrated_with_its_time():
    """A system whose dynamics or output depend on ``t`` is not traced (a SymbolicSystem has
    no time), and ``simulate`` integrates it with its time: ``x' = cos t`` gives ``sin t``,
    ``x' = -x + t`` from 0 gives ``t - 1 + exp(-t)``, an output ``x + t`` is read at each
    sample's time.  A time-invariant one is still traced."""
    cos = ct.nlsys(lambda t, x, u, p: np.array([np.cos(t)]), lambda t, x, u, p: x, states=1,
                   inputs=1, outputs=1, name="cos")
    ramp = ct.nlsys(lambda t, x, u, p: -x + t, lambda t, x, u, p: x + t, states=1, inputs=1,
                    outputs=1, name="ramp")
    for sys_ in (cos, ramp):
        assert sailctrl.as_symbolic(sys_) is sys_
        with pytest.raises(NotSymbolicError, match=repr(sys_.name)):
            sailctrl.as_symbolic(sys_, required=True)
    r = sailctrl.simulate(cos, 3.0, dt=0.01)
    np.testing.assert_allclose(r.x[:, 0], np.sin(r.t), atol=1e-8)
    r = sailctrl.simulate(ramp, 3.0, dt=0.01)
    np.testing.assert_allclose(r.x[:, 0], r.t - 1 + np.exp(-r.t), atol=1e-8)
    np.testing.assert_allclose(r.y[:, 0], r.x[:, 0] + r.t, atol=1e-12)
    lag = ct.nlsys(lambda t, x, u, p: -x + u, lambda t, x, u, p: x, states=1, inputs=1,
                   outputs=1, name="lag")
    assert sailctrl.is_symbolic(sailctrl.as_symbolic(lag))


def test_a_system_of_lambdas_runs_its_gramians_in_process_by_default():
    """The default executor is a process pool; a system written with lambdas cannot be
    pickled to it, so its runs go in process - the same gramians as ``executor="serial"``
    (it raised PicklingError)."""
    sys_ = pendulum(lambda t, x, u, p: [x[1], -math.sin(x[0]) - 0.3 * x[1] + u[0]])
    g = sailctrl.empirical_gramians(sys_, t_final=2.0, dt=0.01, progress=False)
    ref = sailctrl.empirical_gramians(sys_, t_final=2.0, dt=0.01, progress=False,
                                      executor="serial")
    np.testing.assert_array_equal(g.wc, ref.wc)
    np.testing.assert_array_equal(g.wo, ref.wo)


def _linear_system(D):
    import casadi as ca
    A = np.array([[0.0, 1.0], [-4.0, -0.1]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[1.0, 0.5]])
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    sys_ = sailctrl.SymbolicSystem(x, u, ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u),
                                   ca.mtimes(ca.DM(C), x) + D * u, name="osc")
    return sys_, A, B, C


@pytest.mark.parametrize("D", [0.0, 0.7])
def test_compiled_runs_equal_the_rk4_recursion_and_outputs_use_each_samples_input(D):
    """A compiled RK4 run (the library's C loop over samples) equals the numpy RK4 recursion
    of the same ODE to round-off, and stays within RK4's error of the exact solution (matrix exponential with the input held).  Outputs:
    ``y_k = C x_k + D u_k`` with each sample's own input (a system with feedthrough), the
    runner's outputs reused without it."""
    from scipy.linalg import expm

    from sailctrl.compile import compiler_available
    from sailctrl.integrate_batch import CasadiRK, _Trajectory, rk4_step
    sys_, A, B, C = _linear_system(D)
    dt, nsteps = 0.05, 549
    if compiler_available():              # the compiled path is the one exercised
        run = CasadiRK("rk4", substeps=2).prepare(sys_, dt, nsteps, np.zeros(2), np.zeros(1))
        assert isinstance(run._function(), _Trajectory)
    rng = np.random.default_rng(2)
    U = rng.standard_normal((nsteps, 1))
    x0 = np.array([0.3, -0.1])
    r = sailctrl.simulate(sys_, nsteps * dt, dt=dt, x0=x0, u=U,
                          integrator=CasadiRK("rk4", substeps=2))
    assert r.status == 0 and r.x.shape == (nsteps + 1, 2)
    x, xs, xe, ex = x0.copy(), [x0], [x0], x0.copy()
    Md = expm(np.block([[A, B], [np.zeros((1, 3))]]) * dt)
    for k in range(nsteps):
        x = rk4_step(lambda t, xx, uu: A @ xx + B @ uu, 0.0, x, U[k], dt / 2, substeps=2)
        ex = Md[:2, :2] @ ex + Md[:2, 2:] @ U[k]
        xs.append(x)
        xe.append(ex)
    np.testing.assert_allclose(r.x, np.array(xs), rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(r.x - np.array(xe))) <= 1e-5
    Uh = np.vstack([U, U[-1:]])
    np.testing.assert_allclose(r.y[:, 0], r.x @ C[0] + D * Uh[:, 0], rtol=1e-12, atol=1e-14)


def test_an_explicit_run_that_blows_up_is_retried_with_more_substeps():
    """A hardening spring x'' = -(1 + 10 x^2) x + u starts at rest (rho(A) = 1 rad/s: two
    RK4 substeps per 1 s sample at h rho <= 0.5) and is driven to |x| ~ 1 (rho ~ 6 rad/s):
    the automatic substeps blow up, simulate reruns with the substeps the states it met call
    for (h rho <= 0.5 on them); the result is the run at those substeps bit for bit, and the
    undamped energy after the drive is kept to RK4's error (truth: E = v^2/2 + x^2/2 +
    10 x^4/4; measured 5e-4 at 8 substeps, 0.28 at 4).  Substeps the user fixed are kept, and
    the failure says what to change; a system that diverges by itself (x' = x) is not rerun
    and is said to."""
    import casadi as ca

    from sailctrl.integrate_batch import CasadiRK
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    sys_ = sailctrl.SymbolicSystem(x, u, ca.vertcat(x[1], -(1 + 10 * x[0] ** 2) * x[0] + u),
                                   x, name="hardening")
    U = np.zeros((60, 1))
    U[:3, 0] = 8.0
    r = sailctrl.simulate(sys_, 60.0, dt=1.0, x0=[0.0, 0.0], u=U,
                          integrator=CasadiRK("rk4", target=0.5))
    assert r.status == 0 and r.info["substep_retries"] >= 1
    assert r.info["substeps"] >= 6
    direct = sailctrl.simulate(sys_, 60.0, dt=1.0, x0=[0.0, 0.0], u=U,
                               integrator=CasadiRK("rk4", substeps=r.info["substeps"]))
    np.testing.assert_array_equal(r.x, direct.x)
    assert np.max(np.abs(r.x[:, 0])) > 0.9
    E = 0.5 * r.x[3:, 1] ** 2 + 0.5 * r.x[3:, 0] ** 2 + 2.5 * r.x[3:, 0] ** 4
    assert np.max(np.abs(E - E[0])) <= 2e-3 * E[0]
    fixed = sailctrl.simulate(sys_, 60.0, dt=1.0, x0=[0.0, 0.0], u=U,
                              integrator=CasadiRK("rk4", substeps=1))
    assert fixed.status == -1 and "substeps=N" in fixed.message
    assert fixed.info["substep_retries"] == 0
    y = ca.SX.sym("y", 1)
    grows = sailctrl.SymbolicSystem(y, u, y + u, y, name="grows")
    r = sailctrl.simulate(grows, 2000.0, dt=1.0, x0=[1.0], integrator=CasadiRK("rk4"))
    assert r.status == -1 and r.info["substep_retries"] == 0
    assert "own dynamics may diverge" in r.message
    assert 700.0 <= r.t[-1] <= 712.0                   # exp(t) overflows at t = 709.8 s


def test_state_jacobians_are_the_analytic_ones_at_every_state():
    """``SymbolicSystem.state_jacobians`` (one mapped call, what the automatic substeps use):
    the hardening spring's ``A = [[0, 1], [-(1 + 30 x^2), 0]]`` at each of several states,
    equal to :meth:`linearize_matrices`' at each; the substeps for all of them are those of
    the stiffest; bad shapes are named."""
    import casadi as ca

    from sailctrl.errors import ShapeError
    from sailctrl.integrate_batch import auto_substeps
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    sys_ = sailctrl.SymbolicSystem(x, u, ca.vertcat(x[1], -(1 + 10 * x[0] ** 2) * x[0] + u),
                                   x, name="hardening")
    X = np.array([[0.0, 0.0], [0.5, 1.0], [-1.0, 2.0], [2.0, -3.0]])
    U = np.array([[0.0], [1.0], [-2.0], [0.5]])
    A = sys_.state_jacobians(X, U)
    assert A.shape == (4, 2, 2)
    for Ak, xk, uk in zip(A, X, U):
        np.testing.assert_allclose(Ak, [[0.0, 1.0], [-(1 + 30 * xk[0] ** 2), 0.0]],
                                   rtol=1e-14, atol=0)
        np.testing.assert_array_equal(Ak, sys_.linearize_matrices(xk, uk)[0])
    # rho = sqrt(1 + 30 x^2): 11 rad/s at x = 2 needs ceil(11 / 0.5) = 22 substeps at dt = 1
    assert auto_substeps(sys_, X, U, 1.0, 0.5) == math.ceil(math.sqrt(121.0) / 0.5) == 22
    assert auto_substeps(sys_, X[0], U[0], 1.0, 0.5) == 2
    with pytest.raises(ShapeError, match=r"X and U must have shapes \(N, 2\) and \(N, 1\)"):
        sys_.state_jacobians(X, U[:2])


def test_a_compiled_runner_unpickled_on_another_cpu_runs_its_serialized_step():
    """Runners carry the path of a library compiled for this CPU (-march=native): unpickled
    where the CPU differs (a dask worker elsewhere), one runs the serialized step in CasADi's
    virtual machine and gives the same trajectory (to the round-off of fused multiply-adds)."""
    import pickle

    from sailctrl.compile import compiler_available
    from sailctrl.integrate_batch import CasadiRK
    if not compiler_available():
        pytest.skip("no C compiler")
    sys_, A, B, C = _linear_system(0.0)
    run = CasadiRK("rk4", substeps=2).prepare(sys_, 0.05, 300, np.zeros(2), np.zeros(1))
    assert run.so_path is not None
    U = np.random.default_rng(4).standard_normal((1, 300, 1))
    X0 = np.array([[0.3, -0.1]])
    X = run(X0, U)
    other = pickle.loads(pickle.dumps(run))
    other.cpu = "another CPU"
    np.testing.assert_allclose(other(X0, U), X, rtol=1e-12, atol=1e-14)
    assert other._function().is_a("MXFunction") or other._function().is_a("SXFunction")
    same = pickle.loads(pickle.dumps(run))
    np.testing.assert_array_equal(same(X0, U), X)


@pytest.mark.parametrize("bad", [0, -1, 2.5, float("nan"), "3", True, None])
def test_step_counts_must_be_positive_integers(bad):
    # one check for every count: the message names the argument, whatever the bad value
    from sailctrl.errors import ParameterError, positive_int
    from sailctrl.integrate_batch import CasadiRK, ImplicitMidpoint, NumpyRK4
    with pytest.raises(ParameterError, match="substeps must be a positive integer"):
        # CasADi RK takes substeps=None as "automatic"; the implicit midpoint has no such mode
        CasadiRK("rk4", substeps=bad) if bad is not None else ImplicitMidpoint(substeps=bad)
    if bad is not None:           # None: automatic (from the rates at x_eq), as CasADi RK
        with pytest.raises(ParameterError, match="substeps must be a positive integer"):
            NumpyRK4(substeps=bad)
    with pytest.raises(ParameterError, match="max_iter must be a positive integer"):
        ImplicitMidpoint(max_iter=bad)
    assert positive_int("n", 3.0) == 3 and isinstance(positive_int("n", 3.0), int)
    assert positive_int("n", np.int64(7)) == 7


def test_a_horizon_not_a_whole_number_of_steps_spreads_the_samples_evenly():
    """``t_final`` not a multiple of ``dt``: the samples are spread at ``t_final / ceil(t_final
    / dt)`` (said by a SampleStepWarning and ``info["dt"]``), the same run as asked at that
    step; shorter than one step: one step to ``t_final``; zero: the initial sample alone.
    Truth: ``x' = -x`` is ``exp(-t)``."""
    SampleStepWarning = sailctrl.SampleStepWarning
    decay = ct.ss([[-1.0]], [[1.0]], [[2.0]], [[0.0]])
    with pytest.warns(SampleStepWarning, match=r"not a whole number of dt \(0.3 s\).*4 steps of 0.25 s"):
        r = sailctrl.simulate(decay, 1.0, dt=0.3, x0=[1.0])
    np.testing.assert_allclose(r.t, [0.0, 0.25, 0.5, 0.75, 1.0])
    assert r.info["dt"] == 0.25
    np.testing.assert_allclose(r.x[:, 0], np.exp(-r.t), rtol=1e-9)
    with pytest.warns(SampleStepWarning):
        r = sailctrl.simulate(decay, 0.015, dt=0.05, x0=[1.0])
    np.testing.assert_allclose(r.t, [0.0, 0.015])
    np.testing.assert_allclose(r.x[-1, 0], np.exp(-0.015), rtol=1e-12)
    r = sailctrl.simulate(decay, 0.0, dt=0.05, x0=[1.0])
    assert r.status == 0 and r.x.shape == (1, 1) and r.y.shape == (1, 1)
    np.testing.assert_allclose(r.y[0], [2.0])
    r = sailctrl.simulate(decay, 0.0, dt=0.05, x0=[1.0], u=lambda t, y: -0.5 * y)
    np.testing.assert_allclose(r.u[0], [-1.0])
    for bad in (-1.0, float("nan"), "1"):
        with pytest.raises(sailctrl.errors.ParameterError, match="t_final"):
            sailctrl.simulate(decay, bad, dt=0.05)
    with pytest.raises(sailctrl.errors.ParameterError, match="dt"):
        sailctrl.simulate(decay, 1.0, dt=0.0)


def test_a_constant_input_may_be_a_row_or_a_column_and_arrays_are_not_shared():
    """``u`` of shape (1, m) or (m, 1) (m > 1) is a constant input, the same run as (m,);
    a system keeps its own copy of the ``x_eq`` it was given."""
    import casadi as ca
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    x_eq = np.array([0.5, -0.5])
    sys_ = sailctrl.SymbolicSystem(x, u, -x + u, x, name="two", x_eq=x_eq)
    x_eq[0] = 9.0
    np.testing.assert_array_equal(sys_.x_eq, [0.5, -0.5])
    ref = sailctrl.simulate(sys_, 1.0, dt=0.1, u=[1.0, 2.0])
    for shape in ((1, 2), (2, 1)):
        r = sailctrl.simulate(sys_, 1.0, dt=0.1, u=np.reshape([1.0, 2.0], shape))
        np.testing.assert_allclose(r.x, ref.x, atol=1e-14)
    np.testing.assert_allclose(ref.x[-1], [1.0, 2.0] + (np.array([0.5, -0.5]) - [1.0, 2.0])
                               * np.exp(-1.0), rtol=1e-9)


def test_an_input_sequence_may_have_a_row_per_sample_of_the_result():
    """``u`` of ``len(t)`` rows (``result.u``, python-control's convention) replays the run:
    the first ``N`` rows are held over the intervals, the last is the input at ``t_final``
    (seen by the last output sample only, through the feedthrough)."""
    import casadi as ca
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    sys_ = sailctrl.SymbolicSystem(x, u, -x + u, x + 2 * u, name="ft")
    U = np.sin(np.arange(11))[:, None]
    a = sailctrl.simulate(sys_, 1.0, dt=0.1, u=U[:-1])
    b = sailctrl.simulate(sys_, 1.0, dt=0.1, u=U)
    np.testing.assert_array_equal(b.x, a.x)
    np.testing.assert_allclose(b.y[:-1], a.y[:-1], atol=1e-15)
    np.testing.assert_allclose(b.y[-1], b.x[-1] + 2 * U[-1], atol=1e-14)
    np.testing.assert_array_equal(b.u, U)
    with pytest.raises(ShapeError, match=r"\(10, 1\).*or \(11, 1\)"):
        sailctrl.simulate(sys_, 1.0, dt=0.1, u=np.zeros((12, 1)))
