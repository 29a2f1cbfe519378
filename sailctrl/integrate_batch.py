"""Batched fixed-step integration of many trajectories (the gramian engine).

Strategies, each an object with ``prepare(sys, dt, nsteps)`` returning a
picklable *runner* whose ``__call__(X0, U)`` integrates a batch:

* :class:`CasadiRK` (default for CasADi-symbolic systems): a fixed-step
  explicit Runge-Kutta scheme (the 8th-order Dormand-Prince tableau of
  DOP853 by default, classical RK4 on request) with ``substeps`` per
  sample; one sample generated as C and compiled once with gcc when a
  compiler is present, with a C loop over the samples (workers load the
  shared library), the horizon as a CasADi ``mapaccum`` in its virtual
  machine otherwise.
* :class:`~sailctrl.integrate_implicit.ImplicitMidpoint`: the A-stable implicit midpoint rule
  with Newton on the compiled Jacobian, for stiff reduced models (module
  :mod:`sailctrl.integrate_implicit`, importable from here).
* :class:`NumpyRK4`: the same scheme calling ``sys.dynamics`` (any
  ``control.NonlinearIOSystem``).
* :class:`PlantIntegrator`: the plant's own ``free_response`` (the
  energy-momentum integrator of finite-element plants); free runs only.

``X0`` is ``(k, n)``; ``U`` is ``None`` (hold ``u_eq``) or ``(k, nsteps, m)``
inputs held over each sample interval.  Runners return states
``(k, nsteps + 1, n)``.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

from .compile import (FAST_FLAGS, TRAJECTORY_SOURCE, CompiledTrajectory, _cpu_identity,
                      compile_library)
from .errors import ParameterError, positive_int
from .integrate_implicit import ImplicitMidpoint

__all__ = ["CasadiRK", "CasadiRK4", "ImplicitMidpoint", "NumpyRK4", "PlantIntegrator",
           "auto_substeps", "numeric_substeps", "rk4_step", "spectral_radius"]


def rk4_step(f, t, x, u, h, substeps=1):
    """``substeps`` classical RK4 steps of ``xdot = f(t, x, u)`` over ``h * substeps`` (numpy)."""
    for _ in range(substeps):
        k1 = f(t, x, u)
        k2 = f(t + h / 2, x + h / 2 * k1, u)
        k3 = f(t + h / 2, x + h / 2 * k2, u)
        k4 = f(t + h, x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t = t + h
    return x


FD_JACOBIAN_MAX_STATES = 400
"""Largest numeric (untraceable) system whose Jacobian :func:`spectral_radius` forms by
finite differences (``n + 1`` calls of ``sys.dynamics`` per state); larger ones report
``None`` and keep one substep per sample."""


def _fd_jacobian(sys, x, u, step=1e-7):
    """``df/dx`` of ``sys.dynamics`` at ``(x, u)`` by one-sided differences."""
    x = np.asarray(x, dtype=float)
    f0 = np.asarray(sys.dynamics(0.0, x, u), dtype=float).reshape(-1)
    A = np.empty((f0.size, x.size))
    for j in range(x.size):
        h = step * max(1.0, abs(x[j]))
        xp = x.copy()
        xp[j] += h
        A[:, j] = (np.asarray(sys.dynamics(0.0, xp, u), dtype=float).reshape(-1) - f0) / h
    return A


def spectral_radius(sys, x_eq, u_eq):
    """``max |eig(df/dx)|`` over the rows of ``x_eq``, ``u_eq`` (1/s): from the system's
    ``state_jacobians`` or ``linearize_matrices`` when it has them, else by finite
    differences of ``sys.dynamics`` (up to :data:`FD_JACOBIAN_MAX_STATES` states; a
    non-finite difference, two difference steps 100x apart that disagree by more than 10 %
    - a kink at the point - or a larger system give ``None``)."""
    X, U = np.atleast_2d(np.asarray(x_eq, float)), np.atleast_2d(np.asarray(u_eq, float))
    if hasattr(sys, "state_jacobians"):
        As = sys.state_jacobians(X, U)                     # one mapped call for all states
    elif hasattr(sys, "linearize_matrices"):
        As = [sys.linearize_matrices(x, u)[0] for x, u in zip(X, U)]
    elif X.shape[1] <= FD_JACOBIAN_MAX_STATES and hasattr(sys, "dynamics"):
        # two difference steps, 100x apart: a kink at the point (Coulomb friction at rest,
        # a dead zone, a table) makes them disagree, and its rate is then not known
        rhos = []
        for h in (1e-7, 1e-5):
            As = [_fd_jacobian(sys, x, u, h) for x, u in zip(X, U)]
            if not all(np.all(np.isfinite(A)) for A in As):
                return None
            rhos.append(_max_modulus(As))
        if abs(rhos[0] - rhos[1]) > 0.1 * max(rhos[1], 1e-300):
            return None
        return rhos[0]
    else:
        return None
    return _max_modulus(As)


def _max_modulus(As):
    return max((float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0 for A in As),
               default=0.0)


NUMERIC_MAX_SUBSTEPS = 1000
"""Most automatic RK4 substeps per sample for a numeric (untraceable) system; more than that
warns and runs at this many (pass ``substeps=`` to choose)."""


def numeric_substeps(sys, x_eq, u_eq, dt, target=0.25):
    """Automatic RK4 substeps of a numeric system (:func:`auto_substeps` on its
    finite-difference rates), at most :data:`NUMERIC_MAX_SUBSTEPS` (with a warning)."""
    want = auto_substeps(sys, x_eq, u_eq, dt, target)
    if want > NUMERIC_MAX_SUBSTEPS:
        warnings.warn(f"the system's rates at its operating point call for {want} RK4 "
                      f"substeps per sample of {dt:g} s; running {NUMERIC_MAX_SUBSTEPS} "
                      f"(pass substeps=N to choose, or a smaller dt)", RuntimeWarning,
                      stacklevel=3)
        return NUMERIC_MAX_SUBSTEPS
    return want


def auto_substeps(sys, x_eq, u_eq, dt, target=0.25):
    """RK4 substeps so that ``h * rho(A) <= target`` at the operating point (at every row
    of ``x_eq``, ``u_eq`` when they are 2-d: the most any of them needs); 1 when the
    spectral radius is not known (:func:`spectral_radius`)."""
    rho = spectral_radius(sys, x_eq, u_eq)
    if rho is None:
        return 1
    return max(1, math.ceil(dt * rho / target))


def _tableau(method):
    if method == "rk4":
        A = np.array([[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]], dtype=float)
        return A, np.array([1, 2, 2, 1], dtype=float) / 6.0
    if method == "dop853":
        from scipy.integrate._ivp import dop853_coefficients as d
        s = d.N_STAGES
        return np.asarray(d.A[:s, :s], dtype=float), np.asarray(d.B, dtype=float)
    raise ParameterError(f"method must be 'dop853' or 'rk4', got {method!r}")


_ORDER = {"rk4": 4, "dop853": 8}
# |h rho(A)| per substep chosen automatically: accuracy targets, well inside stability
_TARGET = {"rk4": 0.25, "dop853": 0.3}
# instructions of an inlined step above which the right-hand side is called, not inlined
_INLINE_LIMIT = 20000


def _rk_expr(f, x, u, h, substeps, method="rk4"):
    A, b = _tableau(method)
    for _ in range(substeps):
        ks = []
        for i in range(len(b)):
            xi = x
            for j in range(i):
                if A[i, j] != 0.0:
                    xi = xi + (h * A[i, j]) * ks[j]
            ks.append(f(xi, u))
        incr = 0
        for i in range(len(b)):
            if b[i] != 0.0:
                incr = incr + b[i] * ks[i]
        x = x + h * incr
    return x


class _Trajectory:
    """``(x0, U) -> (X, Y)`` of a compiled sample, ``U`` ``(m, nsteps)``, ``X`` ``(n, nsteps)``
    and ``Y`` ``(p, nsteps)`` (the mapaccum's layout): the library's C loop over the samples
    (:class:`~sailctrl.compile.CompiledTrajectory`, NumPy memory passed as it is)."""

    def __init__(self, step, so_path):
        self._run = CompiledTrajectory(step, so_path)

    def __call__(self, x0, U):
        X, Y = self._run(x0, np.asarray(U, dtype=float).T)
        return X.T, Y.T


class _CasadiRunner:
    """Picklable: a serialized trajectory function or the path of its compiled library.

    The library is built for the CPU it was compiled on (``compile.FAST_FLAGS``): a runner
    unpickled where that file is missing or the CPU differs (a dask worker on another
    machine) runs the serialized step in CasADi's virtual machine instead."""

    def __init__(self, fun, so_path, n, m, nsteps, u_eq, h, step=None):
        # fun: the nsteps-long trajectory (virtual machine) or None (compiled: so_path holds
        # one sample, mapped here); serialized only when the runner is pickled
        self.serialized = None
        self.fname = "traj"
        self.h_serialized = None
        self._h = h
        self.so_path = so_path
        self.cpu = _cpu_identity() if so_path else None
        self.step_serialized = None
        self._step = step if so_path else None
        self.n, self.m, self.nsteps = n, m, nsteps
        self.u_eq = np.asarray(u_eq, dtype=float)
        self._fun = None if so_path else fun

    def __getstate__(self):
        s = dict(self.__dict__)
        if not self.so_path and s["serialized"] is None:
            s["serialized"] = self._fun.serialize()
        if self.so_path and s["step_serialized"] is None and self._step is not None:
            s["step_serialized"] = self._step.serialize()
        if s["h_serialized"] is None and self._h is not None:
            s["h_serialized"] = self._h.serialize()
        s["_fun"] = None
        s["_h"] = None
        s["_step"] = None
        return s

    def _function(self):
        if self._fun is None:
            step = None
            if self.so_path:
                step = self._step or ca.Function.deserialize(self.step_serialized)
            if self.so_path and Path(self.so_path).is_file() and self.cpu == _cpu_identity():
                self._fun = _Trajectory(step, self.so_path)
            elif self.so_path:
                self._fun = step.mapaccum(self.fname, self.nsteps)
            else:
                self._fun = ca.Function.deserialize(self.serialized)
        return self._fun

    def __call__(self, X0, U=None, outputs=False):
        """States ``(k, N+1, n)``, and outputs ``(k, N+1, p)`` if ``outputs``."""
        X0 = np.atleast_2d(np.asarray(X0, dtype=float))
        k = X0.shape[0]
        fun = self._function()
        out = np.empty((k, self.nsteps + 1, self.n))
        ys = []
        for j in range(k):
            if U is None:
                Uj = np.tile(self.u_eq.reshape(-1, 1), (1, self.nsteps))
            else:
                Uj = np.asarray(U[j], dtype=float).T
            X, Y = fun(X0[j], Uj)
            out[j, 0] = X0[j]
            out[j, 1:] = np.asarray(X).T
            if outputs:
                if self._h is None:
                    self._h = ca.Function.deserialize(self.h_serialized)
                y0 = np.asarray(self._h(X0[j], Uj[:, 0])).T
                ys.append(np.vstack([y0, np.asarray(Y).T]))
        return (out, np.stack(ys)) if outputs else out


class CasadiRK:
    """Fixed-step explicit Runge-Kutta on the CasADi expressions of a symbolic system.

    Parameters
    ----------
    method : {"dop853", "rk4"}
        ``"dop853"``: the 12-stage, 8th-order Dormand-Prince weights (the
        tableau of scipy's DOP853, used here at a fixed step); ``"rk4"``:
        classical 4th order.
    substeps : int or None
        Steps per sample interval ``dt``; ``None`` picks the smallest number
        with ``h * rho(A) <= 0.3`` (dop853) or ``0.25`` (rk4) at the
        operating point.
    compile : bool
        Generate C and compile it with gcc (``$CC``) once per system (cached
        on disk in ``$SAILCTRL_CACHE``); CasADi's virtual machine without a
        compiler.
    target : float, optional
        The bound on ``h * rho(A)`` of automatic substeps (default 0.3 for
        dop853, 0.25 for rk4: accuracy of fast modes; RK4 is stable up to
        2.8 on the imaginary axis).
    """

    def __init__(self, method="dop853", substeps=None, compile=True, target=None):
        if substeps is not None:
            substeps = positive_int("substeps", substeps)
        _tableau(method)
        if target is not None and not (np.isfinite(target) and target > 0):
            raise ParameterError(f"target must be > 0, got {target!r}")
        self.method = method
        self.substeps = substeps
        self.compile = compile
        self.target = _TARGET[method] if target is None else float(target)

    def step_function(self, sys, dt, x_eq, u_eq):
        """casadi.Function ``(x, u) -> x(t + dt)``: one sample of the scheme."""
        substeps = self.substeps or auto_substeps(sys, x_eq, u_eq, dt, self.target)
        self.used_substeps = substeps
        return self._step(sys, dt, substeps)

    def _step(self, sys, dt, substeps):
        n, m = sys.nstates, sys.ninputs
        # small right-hand sides are inlined (SX: fastest code); large ones stay one
        # function called by every stage (MX), so the generated C stays small to compile
        stages = len(_tableau(self.method)[1]) * substeps
        inline = sys.f.is_a("SXFunction") and sys.f.n_instructions() * stages <= _INLINE_LIMIT
        sym = ca.SX.sym if inline else ca.MX.sym
        x = sym("x", n)
        u = sym("u", m)
        return ca.Function("step", [x, u], [_rk_expr(sys.f, x, u, dt / substeps, substeps,
                                                     self.method)])

    @property
    def automatic_substeps(self):
        """True when the substeps are chosen by the scheme (not fixed by the user)."""
        return getattr(self, "_automatic", self.substeps is None)

    def refined(self, sys, states, inputs, dt, finite):
        """A scheme with more substeps for a run that went wrong, or None.

        For ``sailctrl.simulate``: automatic substeps are chosen at the initial state, and a
        run can meet stiffer states (a reduced sail's tethers going taut: rho(A) 2.9 -> 8.3
        rad/s along a 5 deg nutation).  ``states`` / ``inputs``: the run's samples and the
        inputs held from them; ``finite``: whether it stayed finite.  The substeps that keep
        ``h rho(A) <= target`` on 20 of its finite states (at most 8x the last run's; when
        the run went non-finite, at least twice its substeps, and none of the last two
        samples before the blow-up, which the instability itself made).  None when the last
        run's substeps already meet the target on those states (a system that diverges by
        itself is not rerun), or when the user fixed the substeps."""
        if not self.automatic_substeps or not hasattr(self, "used_substeps"):
            return None
        states = np.asarray(states, dtype=float)
        inputs = np.asarray(inputs, dtype=float)
        ok = np.all(np.isfinite(states), axis=1)
        n_ok = len(states) if ok.all() else int(np.argmin(ok))
        if not finite:
            n_ok = max(n_ok - 2, 1)
        picks = np.unique(np.linspace(0, n_ok - 1, 20).astype(int))
        used = self.used_substeps
        need = min(8 * used, auto_substeps(sys, states[picks],
                                           inputs[np.minimum(picks, len(inputs) - 1)], dt,
                                           self.target))
        if need <= used:
            return None
        out = CasadiRK(self.method, need if finite else max(need, 2 * used), self.compile,
                       self.target)
        out._automatic = True
        return out

    def with_substeps(self, substeps):
        """The same scheme at ``substeps`` fixed substeps per sample (a self-check of a run:
        :func:`~sailctrl.reduction.held_out.held_out_comparison`)."""
        return CasadiRK(self.method, positive_int("substeps", substeps), self.compile,
                        self.target)

    def prepare(self, sys, dt, nsteps, x_eq, u_eq):
        n, m = sys.nstates, sys.ninputs
        substeps = self.substeps or auto_substeps(sys, x_eq, u_eq, dt, self.target)
        # one sample: the next state and its output (output at the held input), built once
        # per (scheme, dt, substeps) and kept on the system with the path of its compiled
        # library (one sample and a C loop over samples, so runs of any length reuse it; a
        # second run skips building the graph and hashing it for the disk cache)
        key = (self.method, float(dt), substeps)
        known = sys.__dict__.setdefault("_compiled_steps", {})
        step_y, lib = known.get(key, (None, None))
        if step_y is None:
            step = self._step(sys, dt, substeps)
            x = ca.SX.sym("x", n) if step.is_a("SXFunction") else ca.MX.sym("x", n)
            u = ca.SX.sym("u", m) if step.is_a("SXFunction") else ca.MX.sym("u", m)
            xn = step(x, u)
            step_y = ca.Function("step_y", [x, u], [xn, sys.h(xn, u)])
        self.used_substeps = substeps
        if self.compile and (lib is None or not Path(lib).is_file()):
            lib = self._compile(step_y)
        known[key] = (step_y, lib)
        so_path = lib if self.compile else None
        traj = None if so_path else step_y.mapaccum("traj", nsteps)
        return _CasadiRunner(traj, so_path, n, m, nsteps, u_eq, sys.h, step_y)

    @staticmethod
    def _compile(step_y):
        # the hot loop of every simulation: code for this CPU (compile.FAST_FLAGS)
        return compile_library([step_y], "step", flags=FAST_FLAGS, extra_source=TRAJECTORY_SOURCE)


class CasadiRK4(CasadiRK):
    """:class:`CasadiRK` with the classical RK4 tableau."""

    def __init__(self, substeps=None, compile=True):
        super().__init__("rk4", substeps, compile)


class _NumpyRunner:
    def __init__(self, sys, dt, nsteps, substeps, u_eq):
        self.sys, self.dt, self.nsteps, self.substeps = sys, dt, nsteps, substeps
        self.u_eq = np.asarray(u_eq, dtype=float)

    def __call__(self, X0, U=None):
        X0 = np.atleast_2d(np.asarray(X0, dtype=float))
        k, n = X0.shape
        h = self.dt / self.substeps
        f = self.sys.dynamics
        out = np.empty((k, self.nsteps + 1, n))
        for j in range(k):
            x = X0[j].copy()
            out[j, 0] = x
            for i in range(self.nsteps):
                u = self.u_eq if U is None else np.asarray(U[j][i], dtype=float)
                x = rk4_step(f, i * self.dt, x, u, h, self.substeps)
                out[j, i + 1] = x
                if not np.all(np.isfinite(x)):
                    out[j, i + 1:] = np.nan
                    break
        return out


class NumpyRK4:
    """RK4 calling ``sys.dynamics`` in Python (any python-control system).

    ``substeps`` per sample; by default (``None``) enough for ``h rho(A) <= target`` at the
    operating point, the Jacobian by finite differences (:func:`spectral_radius`; before
    session 27 one substep, whatever the system's rates)."""

    def __init__(self, substeps=None, target=0.25):
        if substeps is not None:
            substeps = positive_int("substeps", substeps)
        self.substeps = substeps
        self.target = target

    def prepare(self, sys, dt, nsteps, x_eq, u_eq):
        self.used_substeps = self.substeps or numeric_substeps(sys, x_eq, u_eq, dt,
                                                               self.target)
        return _NumpyRunner(sys, dt, nsteps, self.used_substeps, u_eq)


class _PlantRunner:
    def __init__(self, sys, dt, nsteps, u_eq):
        self.sys, self.dt, self.nsteps = sys, dt, nsteps
        self.u_eq = np.asarray(u_eq, dtype=float)

    def __call__(self, X0, U=None):
        if U is not None:
            raise ParameterError("PlantIntegrator integrates free responses only (U must be None)")
        return np.asarray(self.sys.free_response(np.atleast_2d(X0), self.dt * self.nsteps,
                                                 self.dt, u=self.u_eq))


class PlantIntegrator:
    """The plant's own ``free_response(X0, t_final, dt, u)`` (finite-element plants)."""

    used_substeps = 1

    def prepare(self, sys, dt, nsteps, x_eq, u_eq):
        return _PlantRunner(sys, dt, nsteps, u_eq)
