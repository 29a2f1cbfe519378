"""Empirical gramians of nonlinear systems (Lall, Marsden & Glavaski 2002).

Controllability: for every input rotation ``T_l``, magnitude ``c_m`` and
input ``e_i``, the response ``x^{ilm}`` to the impulse ``u = u_eq + c_m D_u
T_l e_i delta(t)`` gives::

    W_c = sum_{l,m,i} 1/(r s c_m^2) int_0^T (x^{ilm} - xbar)(x^{ilm} - xbar)^T dt

Observability: for every state rotation ``T_l``, magnitude ``c_m`` and
direction ``e_j`` (of the state, or of a ``subspace`` basis ``Phi``), the
free output ``z^{jlm}`` from ``x0 = x_eq + c_m D_x Phi T_l e_j`` gives::

    Psi_ij = int (z^{ilm} - zbar)^T (z^{jlm} - zbar) dt
    W_o = D_x^{-1} Phi [sum_{l,m} 1/(r s c_m^2) T_l Psi^{lm} T_l^T] Phi^T D_x^{-1}

For a linear system both equal the Lyapunov solutions whatever the
magnitudes and state scales (as ``T`` grows and ``dt`` shrinks).  Input
scales ``D_u`` weight the inputs: the gramian is that of ``B D_u``.

Impulses are exact for input-affine systems, ``xdot = f(x) + g(x) u``:
the state jumps to the time-one flow of ``g(x) c`` (for mechanical systems
a velocity jump, computed exactly).  Other systems get a rectangular pulse
of area ``c`` over the first sample interval ``[0, dt)``.

Runs are independent: they are grouped into batches (fixed by the run
list only) and sent to an ``executor``; results are summed in run order,
so the gramians do not depend on the executor.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import control as ct
import numpy as np

from .errors import (GramianQuadratureWarning, ParameterError, ShapeError,
                     TrajectoryDivergedError, finite_number)
from .executors import SerialExecutor, collect, resolve_executor
from .integrate_batch import CasadiRK, NumpyRK4, PlantIntegrator, _CasadiRunner, spectral_radius
from .perturbations import _impulse_state, impulse_state, rotation_set, split_rotations
from .simulation import sample_grid
from .systems import as_symbolic, check_vector, is_symbolic, operating_point

__all__ = ["Gramians", "empirical_gramians", "rotation_set", "SerialExecutor", "impulse_state"]  # re-exported


@dataclass
class Gramians:
    """Result of :func:`empirical_gramians`.

    Attributes
    ----------
    wc, wo : ndarray (n, n)
        Empirical controllability and observability gramians (``None`` for
        one not computed, see ``which``).
    x_eq, u_eq : ndarray
        The operating point the perturbations were taken about.
    subspace : ndarray (n, k) or None
        Orthonormal basis the observability perturbations were restricted to.
    options : dict
        The options used (horizon, step, magnitudes, rotations, substeps, ...).
    status : int
        0 on success.
    message : str
    snapshots : ndarray (n, S) or None
        Centered controllability-run states every ``snapshot_stride`` samples
        (columns), for POD, when requested.
    """

    wc: np.ndarray
    wo: np.ndarray
    x_eq: np.ndarray
    u_eq: np.ndarray
    subspace: np.ndarray | None = None
    options: dict = field(default_factory=dict)
    status: int = 0
    message: str = "ok"
    snapshots: np.ndarray | None = None


def _positive_list(values, name):
    try:
        arr = np.atleast_1d(np.asarray(values, dtype=float)).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be positive numbers, got {values!r}") from None
    if arr.size == 0:
        raise ParameterError(f"{name} must not be empty")
    bad = arr[~(arr > 0) | ~np.isfinite(arr)]
    if bad.size:
        raise ParameterError(f"{name} must be positive and finite, got {bad[0]!r}")
    return arr


def _trapezoid_weights(nt, dt):
    w = np.full(nt, dt)
    w[0] = w[-1] = dt / 2
    return w


def _run_batch(runner, X0, U, x_eq, bound, labels, output, center, w, kind):
    """Integrate one batch; return (gramian part, centered outputs or None, status)."""
    fused = kind == "wo" and isinstance(runner, _CasadiRunner)
    X, Y = runner(X0, U, outputs=True) if fused else (runner(X0, U), None)
    dev = X - x_eq
    norms = np.max(np.abs(dev), axis=2)
    bad = ~np.isfinite(norms) | (norms > bound)
    if bad.any():
        j = int(np.argmax(bad.any(axis=1)))
        i = int(np.argmax(bad[j]))
        return None, None, (labels[j], i)
    if kind == "wc":
        xbar = X.mean(axis=1, keepdims=True) if center == "mean" else x_eq
        D = X - xbar
        return [np.einsum("tj,t,tk->jk", D[j], w, D[j]) for j in range(len(X0))], None, None
    if Y is None:
        Y = output(X, U)
    ybar = Y.mean(axis=1, keepdims=True) if center == "mean" else output.y_eq
    return None, Y - ybar, None


class _Output:
    """Outputs along trajectories (picklable)."""

    def __init__(self, sys, sym, y_eq, u_eq):
        self.h = sym.h if sym is not None else None
        self.sys = None if sym is not None else sys
        self.y_eq = y_eq
        self.u_eq = u_eq

    def __getstate__(self):
        s = dict(self.__dict__)
        if self.h is not None:
            s["h"] = self.h.serialize()
        return s

    def __setstate__(self, s):
        import casadi as ca
        self.__dict__.update(s)
        if isinstance(self.h, str):
            self.h = ca.Function.deserialize(self.h)

    def __call__(self, X, U):
        k, nt, n = X.shape
        if self.h is not None:
            hm = self.h.map(nt)
            return np.stack([np.asarray(hm(X[j].T, np.tile(self.u_eq.reshape(-1, 1), (1, nt)))).T
                             for j in range(k)])
        return np.stack([np.stack([np.asarray(self.sys.output(0.0, X[j, i], self.u_eq)).reshape(-1)
                                   for i in range(nt)]) for j in range(k)])


QUADRATURE_COARSE = 0.2
"""``dt rho(A)`` above which the gramians' quadrature leaves the sample grid (explicit
schemes): the trapezoid rule on ``exp(-2 lam t)`` sampled at ``dt`` overstates it by
``lam dt coth(lam dt)`` (2x at ``lam dt = 2``)."""
QUADRATURE_TARGET = 0.1
"""``dt_q rho(A)`` of the refined quadrature grid (0.3 % on the fastest real decay)."""
QUADRATURE_MAX_VALUES = 4_000_000
"""Numbers one batch of refined runs may hold (``(nsteps_q + 1) * max(n, p)`` per run)."""


def _quadrature_refinement(sys, integ, x_eq, u_eq, dt, nsteps, batch=1):
    """Samples per ``dt`` for the gramians' quadrature: 1, or for an explicit scheme on a
    system whose fastest rate at the operating point makes ``dt`` coarse (``dt rho(A) >``
    :data:`QUADRATURE_COARSE`) enough for ``dt_q rho(A) <=`` :data:`QUADRATURE_TARGET`,
    capped by :data:`QUADRATURE_MAX_VALUES` over a ``batch`` of runs (with a
    :class:`GramianQuadratureWarning`); 1 when the user fixed the scheme's substeps.
    Session 27: on the sample grid alone, ``x' = -40 x + u`` at ``dt = 0.05`` gave twice
    its Lyapunov gramian."""
    if not isinstance(integ, (CasadiRK, NumpyRK4)) or integ.substeps is not None:
        return 1       # plants' own integrator, implicit (stiff) schemes, the user's substeps
    rho = spectral_radius(sys, x_eq, u_eq)
    if rho is None or dt * rho <= QUADRATURE_COARSE:
        return 1
    want = math.ceil(dt * rho / QUADRATURE_TARGET)
    cap = max(1, QUADRATURE_MAX_VALUES // ((nsteps + 1) * max(sys.nstates, sys.noutputs, 1)
                                           * batch))
    if want > cap:
        warnings.warn(f"dt = {dt:g} s is coarse for the system's fastest rate at x_eq "
                      f"(rho(A) = {rho:.3g} 1/s, dt rho = {dt * rho:.3g}): the gramians' "
                      f"quadrature is sampled at dt / {cap} (dt / {want} wanted, memory); "
                      f"modes faster than {QUADRATURE_TARGET * cap / dt:.3g} 1/s are "
                      f"overstated; pass a smaller dt or a shorter t_final",
                      GramianQuadratureWarning, stacklevel=3)
    return min(want, cap)


def _choose_integrator(sys, sym, integrator):
    if integrator is not None:
        return integrator
    if hasattr(sys, "free_response"):
        return PlantIntegrator()
    if sym is not None:
        return CasadiRK()
    return NumpyRK4()


def empirical_gramians(sys, t_final=400.0, dt=0.05, magnitudes=(0.4,), rotations="pm",
                       centering="steady", x_eq=None, u_eq=None, state_scales=None,
                       input_scales=None, subspace=None, executor=None, *, which="both",
                       integrator=None, progress=True, snapshot_stride=None,
                       divergence_bound=None):
    """Empirical controllability and observability gramians of a nonlinear system.

    Parameters
    ----------
    sys : control.NonlinearIOSystem or control.StateSpace
        Continuous-time system (sailctrl plants, reduced models, or yours).
    t_final, dt : float
        Horizon and sample step (s), ``dt <= t_final``; when ``t_final`` is not a whole
        number of ``dt``, the samples are spread at ``t_final / ceil(t_final / dt)`` with
        a :class:`~sailctrl.errors.SampleStepWarning` (``options["dt"]``), as in
        :func:`sailctrl.simulate`.
        The horizon should cover the slowest decay (the tail is lost).  The gramians are
        the trapezoid rule over the samples; where ``dt`` is coarse for the system's
        fastest rate at ``x_eq`` (``dt rho(A) > 0.2``, explicit schemes at automatic
        substeps) the runs are
        sampled finer, ``dt_q rho(A) <= 0.1`` (``options["quadrature_dt"]``).
    magnitudes : sequence of float
        Perturbation magnitudes ``c_m`` (> 0).
    rotations : {"pm", "p"}, list of orthogonal matrices, or pair
        ``"pm"`` = {I, -I}; ``"p"`` = {I}; a list applies to both inputs and
        perturbed state directions (same size needed); a pair
        ``(input_rotations, state_rotations)`` sets each.
    centering : {"steady", "mean"}
        Deviations from the operating point or from each run's time mean.
    x_eq, u_eq : array_like, optional
        Operating point (default ``sys.x_eq``/``sys.u_eq`` or zero).
    state_scales : array_like (n,), optional
        Per-state perturbation scale (e.g. by node type); the result is
        normalized so that linear systems still give the Lyapunov gramian.
    input_scales : array_like (m,), optional
        Per-input weights: the gramian of the system with inputs ``D_u u``.
    subspace : array_like (n, k), optional
        Orthonormal basis restricting the observability perturbations
        (2 k s r runs instead of 2 n s r).
    executor : concurrent.futures.Executor or "serial", optional
        Where the runs go; default a local process pool.  Any executor
        works (e.g. ``dask.distributed.Client(...).get_executor()``).
    which : {"both", "wc", "wo"}
        Which gramians to compute.
    integrator : strategy, optional
        :class:`~sailctrl.integrate_batch.CasadiRK` (symbolic systems, default 8th order),
        :class:`~sailctrl.integrate_batch.NumpyRK4` (others), or
        :class:`~sailctrl.integrate_batch.PlantIntegrator` (finite-element
        plants, the energy-momentum integrator).
    progress : bool
        Show a progress bar over the runs.
    snapshot_stride : int, optional
        Keep the controllability-run states every ``stride`` samples in
        ``result.snapshots`` (for POD subspaces).
    divergence_bound : float, optional
        A run whose state deviates more than this (default
        ``1e6 * max(1, |x_eq|, max magnitude)``) is reported as diverged.

    Returns
    -------
    Gramians

    Raises
    ------
    TrajectoryDivergedError
        Naming the run (gramian, direction, rotation, magnitude) and time.
    RotationError, ParameterError, ShapeError
        For bad arguments (messages name them).

    Examples
    --------
    >>> import control as ct, numpy as np, sailctrl
    >>> sys = ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    >>> g = sailctrl.empirical_gramians(sys, t_final=20.0, dt=0.01, executor="serial",
    ...                                 progress=False)
    >>> abs(g.wc[0, 0] - 0.5) < 1e-3
    True
    """
    t_final = finite_number("t_final", t_final, minimum=0.0, strict=True)
    dt = finite_number("dt", dt, minimum=0.0, strict=True)
    if dt > t_final:
        raise ParameterError(f"dt must be in (0, t_final], got {dt!r}")
    # as simulate: the samples spread evenly at the largest step not above dt (an error
    # before session 27)
    nsteps, dt = sample_grid(t_final, dt, stacklevel=3)
    if centering not in ("steady", "mean"):
        raise ParameterError(f"centering must be 'steady' or 'mean', got {centering!r}")
    if which not in ("both", "wc", "wo"):
        raise ParameterError(f"which must be 'both', 'wc' or 'wo', got {which!r}")
    mags = _positive_list(magnitudes, "magnitudes")
    if isinstance(sys, (ct.StateSpace, ct.NonlinearIOSystem)):
        sys = as_symbolic(sys)      # (refuses discrete time) StateSpace and traceable numpy
                                    # models get compiled code
    if not isinstance(sys, ct.NonlinearIOSystem):
        raise ParameterError(f"sys must be a python-control system, got {type(sys).__name__}")
    sym = sys if is_symbolic(sys) else None
    n, m = sys.nstates, sys.ninputs
    if m == 0 and which != "wo":
        raise ParameterError(f"sys {sys.name!r} has no inputs: the controllability gramian "
                             f"needs at least one (which={which!r}; which='wo' computes the "
                             f"observability gramian alone)")
    if sys.noutputs == 0 and which != "wc":
        raise ParameterError(f"sys {sys.name!r} has no outputs: the observability gramian "
                             f"needs at least one (which={which!r}; which='wc' computes the "
                             f"controllability gramian alone)")
    x_op, u_op = operating_point(sys)
    x_eq = check_vector(x_op if x_eq is None else x_eq, n, "x_eq")
    u_eq = check_vector(u_op if u_eq is None else u_eq, m, "u_eq")
    Dx = np.ones(n) if state_scales is None else _positive_list(state_scales, "state_scales")
    Du = np.ones(m) if input_scales is None else _positive_list(input_scales, "input_scales")
    if Dx.shape != (n,):
        raise ShapeError(f"state_scales must have shape ({n},), got {Dx.shape}")
    if Du.shape != (m,):
        raise ShapeError(f"input_scales must have shape ({m},), got {Du.shape}")
    if subspace is None:
        Phi = None
        k = n
    else:
        Phi = np.asarray(subspace, dtype=float)
        if Phi.ndim != 2 or Phi.shape[0] != n or not 1 <= Phi.shape[1] <= n:
            raise ShapeError(f"subspace must have shape ({n}, k) with 1 <= k <= {n}, got {Phi.shape}")
        dev = float(np.max(np.abs(Phi.T @ Phi - np.eye(Phi.shape[1]))))
        if dev > 1e-8:
            raise ShapeError(f"subspace columns must be orthonormal (max |Phi^T Phi - I| = {dev:.3g});"
                             " orthonormalize with numpy.linalg.qr")
        k = Phi.shape[1]
    rot_u, rot_x = split_rotations(rotations, m, k)
    r_u, r_x, s = len(rot_u), len(rot_x), len(mags)
    f_eq = np.asarray(sys.dynamics(0.0, x_eq, u_eq), dtype=float)
    if centering == "steady" and np.max(np.abs(f_eq)) > 1e-6 * (1 + np.max(np.abs(x_eq))):
        warnings.warn(f"x_eq, u_eq is not an equilibrium (max |f| = {np.max(np.abs(f_eq)):.3g}); "
                      "'steady' centering measures deviations from a moving point", stacklevel=2)
    bound = divergence_bound or 1e6 * max(1.0, float(np.max(np.abs(x_eq))), float(mags.max()))

    integ = _choose_integrator(sys, sym, integrator)
    # the quadrature's grid: the sample grid, finer when that is coarse for an explicit
    # scheme's system (dt rho(A) > QUADRATURE_COARSE); the runs keep nsteps_q + 1 samples
    n_runs = s * ((r_u * m if which != "wo" else 0) + (r_x * k if which != "wc" else 0))
    sub = _quadrature_refinement(sys, integ, x_eq, u_eq, dt, nsteps,
                                 batch=max(1, math.ceil(n_runs / 16)))
    dt_q, nsteps_q = dt / sub, nsteps * sub
    runner = integ.prepare(sys, dt_q, nsteps_q, x_eq, u_eq)
    w = _trapezoid_weights(nsteps_q + 1, dt_q)

    # ---- run lists ---------------------------------------------------------------
    wc_runs, wo_runs = [], []   # (label, x0, U or None, weight)
    if which in ("both", "wc"):
        for li, T in enumerate(rot_u):
            for mi, c in enumerate(mags):
                for i in range(m):
                    du = c * Du * T[:, i]
                    label = f"controllability run: input {i} ({sys.input_labels[i]}), rotation {li}, magnitude {c:g}"
                    x0 = _impulse_state(sys, sym, x_eq, du)
                    U = None
                    if x0 is None:
                        if isinstance(integ, PlantIntegrator):
                            raise ParameterError("sys is not input-affine; its impulse needs a "
                                                 "pulse input, which PlantIntegrator cannot apply")
                        x0 = x_eq.copy()
                        U = np.tile(u_eq, (nsteps_q, 1))
                        U[0] += du / dt_q
                    wc_runs.append((label, x0, U, 1.0 / (r_u * s * c * c)))
    if which in ("both", "wo"):
        basis = np.eye(n) if Phi is None else Phi
        for li, T in enumerate(rot_x):
            for mi, c in enumerate(mags):
                for j in range(k):
                    x0 = x_eq + c * Dx * (basis @ T[:, j])
                    label = f"observability run: direction {j}, rotation {li}, magnitude {c:g}"
                    wo_runs.append((label, x0, None, (li, mi, j)))

    y_eq = np.asarray(sys.output(0.0, x_eq, u_eq), dtype=float).reshape(-1)
    output = _Output(sys, sym, y_eq, u_eq)
    batches = []
    for kind, runs in (("wc", wc_runs), ("wo", wo_runs)):
        size = max(1, math.ceil(len(runs) / 16))
        for b in range(0, len(runs), size):
            chunk = runs[b:b + size]
            X0 = np.array([r[1] for r in chunk])
            U = None if all(r[2] is None for r in chunk) else np.array(
                [r[2] if r[2] is not None else np.tile(u_eq, (nsteps_q, 1)) for r in chunk])
            batches.append((kind, b, chunk, X0, U))

    executor, own_pool = resolve_executor(executor, len(batches), payload=(runner, output))
    try:
        futures = [executor.submit(_run_batch, runner, X0, U, x_eq, bound,
                                   [r[0] for r in chunk], output, centering, w, kind)
                   for kind, b, chunk, X0, U in batches]
        results = collect(futures, [len(bt[2]) for bt in batches], progress, "gramian runs")
    finally:
        if own_pool:
            executor.shutdown(wait=True, cancel_futures=True)

    wc = np.zeros((n, n)) if which in ("both", "wc") else None
    ys = {}
    for (kind, b, chunk, X0, U), (parts, Yc, fail) in zip(batches, results):
        if fail is not None:
            label, i = fail
            raise TrajectoryDivergedError(
                f"trajectory diverged: {label} left |x - x_eq| <= {bound:.3g} at t = {i * dt_q:g} s "
                f"(of t_final = {t_final:g} s); shorten the horizon, lower the magnitudes or "
                f"check the system's stability", run=label, time=i * dt_q)
        if kind == "wc":
            for part, run in zip(parts, chunk):
                wc += run[3] * part
        else:
            for j, run in enumerate(chunk):
                ys[run[3]] = Yc[j]
    wo = None
    if which in ("both", "wo"):
        wo_k = np.zeros((k, k))
        for li, T in enumerate(rot_x):
            for mi, c in enumerate(mags):
                Z = np.stack([ys[(li, mi, j)] for j in range(k)])      # k x nt x p
                Psi = np.einsum("itp,t,jtp->ij", Z, w, Z)
                wo_k += (T @ Psi @ T.T) / (r_x * s * c * c)
        basis = np.eye(n) if Phi is None else Phi
        wo = (basis @ wo_k @ basis.T) / np.outer(Dx, Dx)
        wo = 0.5 * (wo + wo.T)
    if wc is not None:
        wc = 0.5 * (wc + wc.T)
    snapshots = None
    if snapshot_stride:
        snapshots = _snapshots(runner, wc_runs, x_eq, int(snapshot_stride) * sub)
    options = dict(t_final=t_final, dt=dt, magnitudes=mags.tolist(), rotations=(
        rotations if isinstance(rotations, str) else "custom"), centering=centering,
        subspace_dim=k, runs=len(wc_runs) + len(wo_runs),
        integrator=type(integ).__name__, substeps=getattr(integ, "used_substeps", None),
        quadrature_dt=dt_q)
    return Gramians(wc=wc, wo=wo, x_eq=x_eq, u_eq=u_eq, subspace=Phi, options=options,
                    snapshots=snapshots)


def _snapshots(runner, wc_runs, x_eq, stride):
    cols = []
    for label, x0, U, _ in wc_runs:
        X = runner(x0[None, :], None if U is None else U[None])
        cols.append((X[0, ::stride] - x_eq).T)
    return np.hstack(cols) if cols else None


