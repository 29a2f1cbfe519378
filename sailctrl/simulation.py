"""``simulate``: one entry point to integrate any system.

Finite-element plants (objects with a ``_simulate`` hook) use their
energy-momentum integrator.  CasADi-symbolic systems (reduced models,
rods5, ``control.StateSpace``) are integrated by a fixed-step 8th-order
Runge-Kutta scheme (the DOP853 tableau) compiled with CasADi; any other
``control.NonlinearIOSystem`` by classical RK4 in Python (substeps from its
finite-difference rates); a discrete-time system by its own map.  Inputs are
held over each sample (zero-order hold, as a sampled controller applies them).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field

import control as ct
import numpy as np

from .errors import ParameterError, SampleStepWarning, ShapeError, finite_number
from .integrate_batch import CasadiRK, numeric_substeps, rk4_step
from .systems import as_symbolic, check_vector, is_symbolic, operating_point

__all__ = ["SimulationResult", "simulate"]


@dataclass
class SimulationResult:
    """Time series of a simulation; rows are time samples.

    Attributes
    ----------
    t : ndarray (N,)
    x : ndarray (N, n)
    y : ndarray (N, p)
    u : ndarray (N, m)
        The input applied from each sample to the next (last row repeated).
    state_labels, input_labels, output_labels : list of str
    status : int
        0 success; -1 the state became non-finite (arrays end there).
    message : str
    info : dict
        Integrator details (method, substeps, Newton counts, ...).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    state_labels: list
    input_labels: list
    output_labels: list
    status: int = 0
    message: str = "ok"
    info: dict = field(default_factory=dict)

    @property
    def success(self):
        return self.status == 0

    def output(self, label):
        """The time series of one output by label."""
        if label not in self.output_labels:
            raise ParameterError(f"label {label!r} is not an output; outputs: {self.output_labels}")
        return self.y[:, self.output_labels.index(label)]


def _input_fn(u, m, u_eq):
    if u is None:
        return None, np.asarray(u_eq, dtype=float)
    if callable(u):
        return u, None
    return None, check_vector(u, m, "u")


MAX_SUBSTEP_RETRIES = 5
"""Reruns of an explicit open-loop run at more substeps (``sailctrl.simulate``).  Five since
session 25: the taut sail's 12-shape model with the condensed damping, whose damping matrix
grows with the square of the amplitude, went non-finite at 5 deg after three (1 -> 5 -> 10 ->
20 substeps: each rerun doubles at least, as the states just before a blow-up understate
the stiffness); the fourth, at 40, runs the 2000 s."""


def simulate(sys, t_final, dt=None, x0=None, u=None, *, substeps=None, integrator=None,
             progress=False):
    """Integrate a system from ``x0`` over ``[0, t_final]``.

    Parameters
    ----------
    sys : control.NonlinearIOSystem or control.StateSpace
        Continuous time, or discrete time (``dt`` given or ``True``): a discrete-time
        system is stepped by its map, ``x[k+1] = f(t_k, x[k], u[k])``, at its own ``dt``
        (``dt`` here must be None or the same; with the system's ``dt=True``, ``dt`` here,
        default 1), and takes neither ``substeps`` nor ``integrator``.
    t_final : float
        Final time, s (>= 0; 0 gives the initial sample alone; a whole number of a
        discrete-time system's steps).
    dt : float, optional
        Sample step (default: the system's ``dt_hint`` or 0.01 s).  When ``t_final`` is not
        a whole number of steps (or is shorter than one), the samples are spread evenly
        at ``t_final / ceil(t_final / dt)``, the largest step not above ``dt`` that ends
        at ``t_final``, with a :class:`~sailctrl.errors.SampleStepWarning`
        (``result.info["dt"]`` is the step used).
    x0 : array_like (n,), optional
        Initial state (default: the system's ``x_eq``, or ``initial_state()``
        for plants that have one, else zero).
    u : None, array_like (m,) or (N, m), or callable ``u(t, y) -> (m,)``
        ``None`` holds ``u_eq``; an ``(m,)`` array is a constant input, an
        ``(N, m)`` array (``N = t_final / dt``) the input held over each sample
        interval (open loop: symbolic systems then run in one compiled batch), or
        ``(N + 1, m)``, a row per sample of the result (``result.u``; the last row
        is the input at ``t_final``, which only the last output sample sees);
        a callable is evaluated at every sample from the current output
        (feedback) and held until the next.
    substeps : int, optional
        Steps per sample of the system's own scheme (its ``integrator_hint``, e.g. a
        film-frame model's RK4; DOP853 for a system without one); default from the
        spectral radius at ``x0`` (a numeric system's Jacobian by finite differences, since
        session 27).  (Before session 17 a given ``substeps`` switched every
        symbolic system to DOP853.)
    integrator : strategy, optional
        Time integration of symbolic systems:
        :class:`~sailctrl.integrate_batch.CasadiRK` (fixed-step DOP853, the
        default), :class:`~sailctrl.integrate_batch.ImplicitMidpoint` (stiff
        systems; the default of hub-frame reduced models, their
        ``integrator_hint``), or any object with the same ``prepare`` /
        ``step_function`` methods.  An explicit scheme with automatic substeps
        whose open-loop run goes non-finite is rerun with the substeps the
        states it met call for (``h rho(A) <=`` its target, at least twice as
        many), then with enough for the states the rerun met (five reruns at
        most, :data:`MAX_SUBSTEP_RETRIES`; ``result.info["substep_retries"]``); a run
        whose own dynamics diverge is not rerun.
    progress : bool
        Show a progress bar.

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> import sailctrl
    >>> res = sailctrl.simulate(sailctrl.load_model("rods5"), 1.0, dt=0.1, x0=[0.1] + [0] * 9)
    >>> res.x.shape, res.status
    ((11, 10), 0)
    """
    t_final = finite_number("t_final", t_final, minimum=0.0)
    discrete = isinstance(sys, (ct.StateSpace, ct.NonlinearIOSystem)) and ct.isdtime(
        sys, strict=True)
    if discrete:
        dt = _discrete_step(sys, dt)
        if substeps is not None or integrator is not None:
            raise ParameterError("substeps, integrator: a discrete-time system is stepped by "
                                 "its own map; give neither")
    elif isinstance(sys, (ct.StateSpace, ct.NonlinearIOSystem)):
        sys = as_symbolic(sys)      # StateSpace and traceable numpy models get compiled code
    if not isinstance(sys, (ct.StateSpace, ct.NonlinearIOSystem)):
        raise ParameterError(f"sys must be a python-control system, got {type(sys).__name__}")
    dt = finite_number("dt", dt if dt is not None else
                       (getattr(sys, "dt_hint", None) or 0.01), minimum=0.0, strict=True)
    if t_final == 0.0:
        return _initial_sample(sys, x0, u, dt)
    if discrete and not _whole_steps(t_final, dt):
        raise ParameterError(f"t_final ({t_final:g} s) must be a whole number of the "
                             f"discrete-time system's steps (dt = {dt:g} s)")
    nsteps, dt = sample_grid(t_final, dt, stacklevel=3)
    m = sys.ninputs
    _check_result_size(sys, nsteps, dt)
    x0, u_eq = _start(sys, x0)
    useq = None
    if u is not None and not callable(u) and np.ndim(u) == 2 and (
            (np.shape(u) == (1, m) and nsteps != 1) or (np.shape(u) == (m, 1) and m > 1)):
        u = np.asarray(u, dtype=float).reshape(-1)        # a constant input as a row or column
    u_last = None
    if u is not None and not callable(u) and np.ndim(u) == 2:
        useq = np.asarray(u, dtype=float)
        if useq.shape not in ((nsteps, m), (nsteps + 1, m)):
            raise ShapeError(f"u: an input sequence must have shape ({nsteps}, {m}) (t_final / dt "
                             f"samples x inputs) or ({nsteps + 1}, {m}) (one row per sample of "
                             f"the result), got {useq.shape}")
        if not np.all(np.isfinite(useq)):
            raise ParameterError("u: the input sequence has non-finite entries")
        if len(useq) == nsteps + 1:            # the last row: the input at t_final (outputs)
            useq, u_last = useq[:-1], useq[-1]
        if not (is_symbolic(sys) and not hasattr(sys, "_simulate")):
            seq = useq if u_last is None else np.vstack([useq, u_last])
            u = lambda t, y: seq[min(int(round(t / dt)), len(seq) - 1)]  # noqa: E731
            useq = None
    ufun, uconst = _input_fn(u if useq is None else None, m, u_eq)
    if hasattr(sys, "_simulate"):
        return sys._simulate(t_final, dt, x0, u, progress=progress)
    t = np.arange(nsteps + 1) * dt
    Y = None
    method = "dop853 (fixed step)" if is_symbolic(sys) else "rk4"
    retries, diverges, feedback_need = 0, False, None
    if discrete:
        # x[k+1] = f(t_k, x[k], u[k]): python-control's update function is the next state
        method, substeps = "discrete", 1
        X, U = _loop(sys, x0, ufun, uconst, dt, nsteps, 1, progress,
                     timed_step=lambda t, x, ui: sys.dynamics(t, x, ui))
    elif is_symbolic(sys):
        # a system may name its own scheme (stiff reduced models: implicit midpoint)
        integ = integrator
        hint = getattr(sys, "integrator_hint", None)
        if integ is None and substeps is None:
            integ = hint
        elif integ is None and hasattr(hint, "with_substeps"):
            integ = hint.with_substeps(substeps)    # the system's scheme, at these substeps
        integ = integ if integ is not None else CasadiRK(substeps=substeps)
        method = getattr(integ, "method", method)
        if ufun is None:
            Useq = np.tile(uconst, (nsteps, 1)) if useq is None else useq
            while True:
                runner = integ.prepare(sys, dt, nsteps, x0, uconst)
                X, Y = runner(x0[None, :], Useq[None], outputs=True)
                X, Y = X[0], Y[0]
                # an explicit scheme whose substeps were chosen at the initial state can
                # meet stiffer states along the run (a reduced sail's tethers going taut):
                # when the run went non-finite, more substeps if the states it met call for
                # them (CasadiRK.refined), and once finite again, enough for the states that
                # run met (MAX_SUBSTEP_RETRIES reruns at most)
                stayed_finite = bool(np.all(np.isfinite(X)))
                refine = getattr(integ, "refined", None)
                if (refine is None or retries >= MAX_SUBSTEP_RETRIES
                        or (stayed_finite and retries == 0)):
                    break
                nxt = refine(sys, X, Useq, dt, stayed_finite)
                if nxt is None:
                    diverges = not stayed_finite and getattr(integ, "automatic_substeps", False)
                    break
                integ, retries = nxt, retries + 1
            U = np.vstack([Useq, Useq[-1:] if u_last is None else u_last[None, :]])
        else:
            step = integ.step_function(sys, dt, x0, u_eq)
            X, U = _loop(sys, x0, ufun, uconst, dt, nsteps, 1, progress, step)
            refine = getattr(integ, "refined", None)
            if refine is not None and not np.all(np.isfinite(X)) and getattr(
                    integ, "automatic_substeps", False):
                # (not rerun: a feedback run is the caller's loop) the message says whether
                # the states it met call for more substeps or the dynamics diverge by itself
                nxt = refine(sys, X, U[:-1], dt, False)
                diverges = nxt is None
                feedback_need = None if nxt is None else nxt.substeps
        substeps = integ.used_substeps
    else:
        # RK4 at enough substeps for the rates at x0 (finite-difference Jacobian; one
        # substep per sample before session 27)
        substeps = substeps or numeric_substeps(sys, x0, u_eq if uconst is None else uconst,
                                                dt)
        X, U = _loop(sys, x0, ufun, uconst, dt, nsteps, substeps, progress)
    status, message = 0, "ok"
    finite = np.all(np.isfinite(X), axis=1)
    if not finite.all():
        last = int(np.argmin(finite))
        status, message = -1, f"state became non-finite at t = {t[last]:g} s; arrays end there"
        if diverges:
            message += (f" (the states the run met call for no more than its {substeps} "
                        "substeps per sample, h rho(A) within the scheme's target: the "
                        "system's own dynamics may diverge)")
        elif feedback_need is not None:
            message += (f" (an explicit step at {substeps} substeps per sample; the states the "
                        f"run met call for {feedback_need}: a feedback run is not rerun, so "
                        f"pass integrator=CasadiRK(substeps={feedback_need}); if that diverges "
                        f"too, the system's own dynamics may)")
        elif is_symbolic(sys) and (method == "rk4" or str(method).startswith("dop853")):
            message += (f" (an explicit step at {substeps} substeps per sample may be unstable "
                        "on this run: pass integrator=CasadiRK(..., substeps=N) with a larger N)")
        elif discrete:
            message += " (the discrete-time map's own iteration)"
        elif not is_symbolic(sys):
            message += (f" (RK4 at {substeps} substeps per sample may be unstable on this run: "
                        "pass substeps=N with a larger N)")
        X, U, t = X[:last], U[:last], t[:last]
    if Y is None or Y.shape[0] != X.shape[0] or (useq is not None and _feedthrough(sys)):
        # (a sequence: the batch runner's outputs use the input held before each sample; the
        # outputs here use each sample's own input, as the feedback path does -- the same
        # when the outputs do not depend on the input.  Evaluated here in CasADi's virtual
        # machine: 30 ms of a 2000-sample reduced sail run, a third of it)
        Y = _outputs(sys, X, U, t)
    return SimulationResult(t, X, Y, U, list(sys.state_labels), list(sys.input_labels),
                            list(sys.output_labels), status, message,
                            {"method": method, "substeps": substeps, "dt": dt,
                             "substep_retries": retries})


def _start(sys, x0):
    """``(x0, u_eq)``: the run's initial state (default the system's ``initial_state()``, else
    its operating point) checked, and the input held when none is given."""
    x_op, u_eq = operating_point(sys)
    if x0 is None:
        x0 = sys.initial_state() if hasattr(sys, "initial_state") else x_op
    return check_vector(x0, sys.nstates, "x0"), u_eq


def _initial_sample(sys, x0, u, dt):
    """The run of a zero horizon: the initial state and its output at the input held."""
    x0, u_eq = _start(sys, x0)
    m = sys.ninputs
    if u is not None and not callable(u) and np.ndim(u) == 2:
        if np.shape(u) not in ((0, m), (1, m)):
            raise ShapeError(f"u: an input sequence over a zero horizon must have shape (0, "
                             f"{m}) or (1, {m}), got {np.shape(u)}")
        u = np.asarray(u, dtype=float)[0] if len(u) else None
    ufun, uconst = _input_fn(u, m, u_eq)
    u0 = uconst
    if ufun is not None:
        y_free = np.asarray(sys.output(0.0, x0, np.asarray(u_eq, dtype=float)),
                            dtype=float).reshape(-1)
        u0 = check_vector(ufun(0.0, y_free), m, "u(t, y)")
    y0 = np.asarray(sys.output(0.0, x0, u0), dtype=float).reshape(1, -1)
    return SimulationResult(np.zeros(1), x0[None, :].copy(), y0, np.asarray(u0)[None, :],
                            list(sys.state_labels), list(sys.input_labels),
                            list(sys.output_labels), 0, "ok",
                            {"method": None, "substeps": 0, "dt": dt, "substep_retries": 0})


def _feedthrough(sys):
    """True when a symbolic system's outputs depend on its inputs (structurally)."""
    return sys.ninputs > 0 and sys.h.sparsity_jac(1, 0).nnz() > 0


def _outputs(sys, X, U, T):
    if is_symbolic(sys):
        hm = sys.h.map(X.shape[0])
        return np.asarray(hm(X.T, U.T)).T.reshape(X.shape[0], -1)
    return np.array([np.asarray(sys.output(t, x, u)).reshape(-1) for t, x, u in zip(T, X, U)])


def _whole_steps(t_final, dt):
    """The number of steps ``dt`` in ``t_final`` when it is a whole number (to 1e-9), else 0."""
    nsteps = max(1, int(round(t_final / dt)))
    return nsteps if abs(nsteps * dt - t_final) <= 1e-9 * t_final else 0


def sample_grid(t_final, dt, *, stacklevel=2):
    """``(nsteps, dt)`` of a horizon ``t_final > 0`` sampled at about ``dt``: ``dt`` when
    ``t_final`` is a whole number of it, else the samples spread evenly at the largest step
    not above it, ``t_final / ceil(t_final / dt)``, with a :class:`SampleStepWarning`
    (``simulate`` and ``empirical_gramians`` alike)."""
    nsteps = _whole_steps(t_final, dt)
    if not nsteps:
        nsteps = int(np.ceil(t_final / dt - 1e-9))
        warnings.warn(f"t_final ({t_final:g} s) is not a whole number of dt ({dt:g} s): "
                      f"{nsteps} steps of {t_final / nsteps:g} s",
                      SampleStepWarning, stacklevel=stacklevel)
        dt = t_final / nsteps
    return nsteps, dt


def _check_result_size(sys, nsteps, dt):
    """Refuse a run whose result arrays would not fit in the machine's memory (they are
    allocated whole: states, inputs and outputs at every sample)."""
    need = (nsteps + 1) * (sys.nstates + sys.ninputs + sys.noutputs) * 8.0
    try:
        avail = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):      # not on this platform
        return
    if need > 0.8 * avail:
        raise ParameterError(f"t_final / dt = {nsteps} samples of {sys.nstates} states, "
                             f"{sys.ninputs} inputs and {sys.noutputs} outputs need "
                             f"{need / 2**30:.3g} GiB for the result, more than this "
                             f"machine's memory ({avail / 2**30:.3g} GiB): use a larger dt "
                             f"(now {dt:g} s) or a shorter t_final")


def _discrete_step(sys, dt):
    """The sample step of a discrete-time system's run: its own ``dt`` (``dt`` when the
    system's is unspecified, ``True``; default 1), and no other."""
    if sys.dt is True:
        return 1.0 if dt is None else dt
    if dt is not None:
        dt = finite_number("dt", dt, minimum=0.0, strict=True)
        if abs(dt - float(sys.dt)) > 1e-12 * float(sys.dt):
            raise ParameterError(f"dt: a discrete-time system steps at its own dt = "
                                 f"{sys.dt:g} s; got dt = {dt:g} (pass dt=None or "
                                 f"{sys.dt:g})")
    return float(sys.dt)


def _loop(sys, x0, ufun, uconst, dt, nsteps, substeps, progress, step=None, timed_step=None):
    from tqdm.auto import tqdm
    n, m = sys.nstates, sys.ninputs
    f = (lambda t, x, u: np.asarray(sys.f(x, u)).reshape(-1)) if is_symbolic(sys) else sys.dynamics
    X = np.empty((nsteps + 1, n))
    U = np.empty((nsteps + 1, m))
    X[0] = x0
    x = x0.copy()
    h = dt / substeps
    u_hold0 = operating_point(sys)[1]
    for i in tqdm(range(nsteps), disable=not progress, desc="simulate", leave=False):
        t = i * dt
        if ufun is not None:
            y = np.asarray(sys.output(t, x, U[i - 1] if i else u_hold0)).reshape(-1)
            ui = np.asarray(ufun(t, y), dtype=float).reshape(-1)
            if ui.shape != (m,) or not np.all(np.isfinite(ui)):
                raise ShapeError(f"u(t, y) must return {m} finite values (shape ({m},)), got "
                                 f"{ui!r} at t = {t:g}")
        else:
            ui = uconst
        U[i] = ui
        if timed_step is not None:
            x = np.asarray(timed_step(t, x, ui), dtype=float).reshape(-1)
        elif step is not None:
            x = np.asarray(step(x, ui)).reshape(-1)
        else:
            x = rk4_step(f, t, x, ui, h, substeps)
        X[i + 1] = x
        if not np.all(np.isfinite(x)):
            X[i + 2:] = np.nan
            U[i + 1:] = ui
            return X, U
    U[-1] = U[-2] if nsteps else uconst
    return X, U
