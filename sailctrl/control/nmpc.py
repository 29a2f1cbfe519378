"""Nonlinear MPC on the design model's CasADi ODE (multiple shooting, RK4 as SX).

The stage map ``x_{k+1} = F(x_k, u_k)`` is ``substeps`` classical RK4 steps
of the design model's own right-hand side, written as one SX function.  The
NLP (multiple shooting: every stage state is a variable, continuity is an
equality) minimizes::

    sum_k  q_pointing |R(q_k) s - a*|^2 + q_rate |w_k - w_eq|^2 + r |u_k|^2
           (+ slack of the soft output bounds)        [stage N weighted x terminal_weight]

subject to ``|u_k| <= torque_max`` per axis (variable bounds) and
``|y_k| <= y_max + sigma_k`` for bounded outputs (tip deflection).  The cost
is written as ``0.5 |R(w)|^2 + c^T w`` (weighted residuals plus the linear
slack term), so a Gauss-Newton Hessian ``J_R^T J_R`` is available.

Solvers
-------
``solver="ipopt"``: interior point, exact Hessian, iterated to convergence
(``max_iter``, ``tol``).  ``solver="sqpmethod"``: CasADi's SQP with the
``qrqp`` (active set, sparse QR) or ``osqp`` QP solver.  Options that matter
for speed:

* ``hessian``: ``"exact"``, ``"gauss-newton"`` (``J_R^T J_R``: positive
  semi-definite, needs first derivatives only -- sqpmethod only) or
  ``"limited-memory"`` (BFGS; many more iterations).
* ``sqp_iterations``: 0 iterates to convergence (``max_iter``, ``tol``);
  ``k >= 1`` is the real-time iteration (RTI) scheme: exactly ``k`` full SQP
  steps per sample (no line search; fewer only if converged), started from the
  previous solution shifted by one stage.  Hitting ``k`` is the normal outcome,
  not a failure.  The constraints (continuity) are then met to first order
  only; over the samples the iterates track the solution (the previous plan is
  nearly optimal for the new state).
* Warm start: every sample starts from the previous primal solution and its
  multipliers (``lam_g``, ``lam_x``), both shifted by one stage (the last
  stage repeated; the initial-state multiplier takes the first continuity
  multiplier), for both solvers.
* ``compiled=True`` generates C for the NLP's functions -- objective and
  constraints, their gradient/Jacobian, the (exact or Gauss-Newton) Hessian
  of the Lagrangian -- compiles them with gcc (cached by content hash,
  :func:`sailctrl.compile.compile_library`) and builds the solver from the
  library.  The NLP is then an MX graph over the SX stage functions, so the C
  holds each stage function once, called in loops over the horizon (compact
  C: gcc -O2 took 2.5 s (Gauss-Newton) and 5.5 s (exact Hessian) for the
  rigid model at a 20-step horizon, 59 s for a 15-state flexible model with
  Gauss-Newton; the fully expanded SX graph gives 10x more C).  Uncompiled solvers use the expanded
  SX graph (the fastest form for CasADi's virtual machine).  Exact second
  derivatives are generated only for small models (``hessian="auto"``: at
  most ``EXACT_HESSIAN_MAX_STATES`` states): their C grows as n^3 (a 15-state
  model's took gcc more than 7 minutes and 7 GB); larger compiled models get
  limited-memory BFGS with ``"auto"`` (measured on the rigid model: 39
  instead of 3 iterations per solve) -- ``"gauss-newton"`` is the cheaper
  choice there with sqpmethod.

The fast setting (controllers/attitude_mpc_rigid_nmpc_rti.toml, measured in
benchmarks/nmpc.py) is ``solver="sqpmethod", qpsol="qrqp",
hessian="gauss-newton", sqp_iterations=1, compiled=True``: on the rigid model
(7 states, horizon 20) 0.54 ms median per solve against 7.2 ms for IPOPT,
same settling time and final error.  It is validated on the rigid model only:
on a 15-state flexible stand-in with an active soft tip bound (0.05 m) the
real-time iteration (1 or 3 SQP steps) did not finish the manoeuvre (10-13
deg final error; the plans carried tip slack IPOPT's did not), while
sqpmethod iterated to convergence did (same settling time as IPOPT).

Every solve is timed (the solver call only); failures are counted and fall
back on the previous plan, shifted.  Output bounds are soft: a bound that
cannot be met shows as slack (``info()["max_slack"]``,
``"soft_bound_violations"``: samples whose plan needed slack), never as a
failed solve.

When the design model's states are all measured (the rigid model) they are
read from the sensors; otherwise (a hub-frame reduced sail model: quaternion,
rates, flexible coordinates) the quaternion comes from the star tracker and
the rest from the linear Kalman filter of the rate subsystem
(:func:`~sailctrl.control.estimation.design_kalman`).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..compile import compile_library
from ..errors import NotSymbolicError, ParameterError
from ..integrate_batch import _rk_expr
from ..systems import is_symbolic
from .base import HUB_SENSORS, HUB_TORQUES, Controller
from .estimation import DesignStateObserver
from .nmpc_stage import StageProblem

__all__ = ["NonlinearMPC", "rk4_stage",
           "EXACT_HESSIAN_MAX_STATES", "EXPANDED_MAX_STATES", "HESSIANS"]

EXACT_HESSIAN_MAX_STATES = 10
EXPANDED_MAX_STATES = 16
"""Above this many states the stage map is an MX graph of calls to the design model's SX
right-hand side (its derivatives by CasADi's AD through the calls) instead of one expanded SX
expression: the expanded RK4 stages of the 37-state reduced sail and their Jacobian do not fit
in 16 GB (``std::bad_alloc``); as calls, each derivative of the right-hand side exists once."""


def rk4_stage(f, nx, nu, dt, substeps=1, name="F", sym=ca.SX):
    """Function ``F(x, u)``: ``substeps`` RK4 steps of ``f(x, u)`` over ``dt``.

    ``sym=ca.SX`` (default) expands ``f`` into one expression; ``ca.MX`` keeps the calls."""
    x = sym.sym("x", nx)
    u = sym.sym("u", nu)
    xk = _rk_expr(f, x, u, dt / substeps, substeps, "rk4")
    return ca.Function(name, [x, u], [xk], ["x", "u"], ["xn"])


HESSIANS = ("auto", "exact", "gauss-newton", "limited-memory")


def _compile_solver(solver, plugin, opts):
    """C of ``solver``'s NLP functions compiled with gcc (cached); the solver built on it.

    The library holds the NLP (``nlp``) and every derivative function the
    solver uses (``nlp_jac_fg``, ``nlp_hess_l``, ... under CasADi's names),
    which ``casadi.nlpsol`` loads from a library by name.
    """
    t0 = time.perf_counter()
    fns = [solver.oracle()] + [solver.get_function(n) for n in solver.get_function()]
    so = compile_library(fns, "nmpc_nlp", flags=("-O2",), required=True)
    return ca.nlpsol("nmpc", plugin, str(so), opts), time.perf_counter() - t0, str(so)


class NonlinearMPC(Controller):
    """Spin-axis re-pointing by nonlinear MPC.  Build one with :meth:`design`.

    Parameters (keywords)
    ---------------------
    horizon, target_axis, torque_max, q_pointing, q_rate, r, terminal_weight :
        The problem (see the module docstring).
    output_max, tip_deflection_max, slack_weight :
        Soft output bounds (label -> bound) and their slack weight.
    point : ``"hub"`` or ``"momentum"``, q_alignment :
        Point the hub spin axis or the craft's angular momentum (then ``q_alignment`` weighs
        the hub axis off it), as :class:`StageProblem`.
    solver : ``"ipopt"`` or ``"sqpmethod"``
    qpsol : ``"qrqp"`` or ``"osqp"`` (sqpmethod's QP solver)
    hessian : ``"auto"``, ``"exact"``, ``"gauss-newton"`` (sqpmethod) or ``"limited-memory"``
    sqp_iterations : int
        0: iterate to convergence; k >= 1: real-time iteration, k SQP steps per
        sample (sqpmethod only).
    compiled : bool
        Generate C for the NLP functions and compile it (gcc, cached).
    substeps, max_iter, tol, rate_noise, process_noise :
        RK4 steps per sample, iteration limit and tolerance (converged mode),
        Kalman filter noises (models with unmeasured states).
    """

    output_labels = HUB_SENSORS
    input_labels = HUB_TORQUES

    @classmethod
    def design(cls, model, dt, **kw):
        """See :class:`NonlinearMPC` (same keywords)."""
        return cls(model, dt, **kw)

    def __init__(self, model, dt, *, horizon, target_axis, torque_max, q_pointing=1e3,
                 q_rate=1e3, r=1.0, terminal_weight=10.0, output_max=None,
                 tip_deflection_max=None, slack_weight=1e4, solver="ipopt", qpsol="qrqp",
                 compiled=False, hessian="auto", sqp_iterations=0, substeps=1, max_iter=100,
                 tol=1e-6, rate_noise=1e-4, process_noise=1e-5, point="hub", q_alignment=0.0):
        super().__init__(dt)
        if not is_symbolic(model):
            raise NotSymbolicError("NonlinearMPC needs a CasADi-symbolic design model "
                                   "(a SymbolicSystem or reduced model)")
        if solver not in ("ipopt", "sqpmethod"):
            raise ParameterError(f"solver must be 'ipopt' or 'sqpmethod', got {solver!r}")
        if qpsol not in ("qrqp", "osqp"):
            raise ParameterError(f"qpsol must be 'qrqp' or 'osqp', got {qpsol!r}")
        if hessian not in HESSIANS:
            raise ParameterError(f"hessian must be one of {HESSIANS}, got {hessian!r}")
        if hessian == "gauss-newton" and solver != "sqpmethod":
            raise ParameterError("hessian='gauss-newton' needs solver='sqpmethod'")
        if int(sqp_iterations) != sqp_iterations or sqp_iterations < 0:
            raise ParameterError(f"sqp_iterations must be an integer >= 0, got {sqp_iterations!r}")
        sqp_iterations = int(sqp_iterations)
        if sqp_iterations and solver != "sqpmethod":
            raise ParameterError("sqp_iterations > 0 (real-time iteration) needs "
                                 "solver='sqpmethod'")
        N = int(horizon)
        if N < 1:
            raise ParameterError(f"horizon must be >= 1, got {horizon!r}")
        a = np.asarray(target_axis, float).reshape(-1)
        self.target_axis = a / np.linalg.norm(a)
        tm = np.broadcast_to(np.asarray(torque_max, float), (3,)).copy()
        self.torque_max = tm
        self.horizon, self.solver_name, self.compiled = N, solver, bool(compiled)
        self.qpsol = qpsol if solver == "sqpmethod" else None
        self.sqp_iterations = sqp_iterations
        st = StageProblem(model, q_pointing=q_pointing, q_rate=q_rate, r=r,
                          output_max=output_max, tip_deflection_max=tip_deflection_max,
                          point=point, q_alignment=q_alignment)
        self.notes, self.spin_axis, self.pointing = st.notes, st.spin_axis, st.pointing
        self.bounded_outputs = st.bounded_outputs
        nx, x_eq = st.nx, st.x_eq
        self.observer = DesignStateObserver(model, dt, HUB_SENSORS, HUB_TORQUES, x_eq,
                                            rate_noise=rate_noise, process_noise=process_noise)
        self.kalman = self.observer.kalman
        large = nx > EXPANDED_MAX_STATES
        F = rk4_stage(st.f, nx, 3, float(dt), int(substeps), name="nmpc_stage",
                      sym=ca.MX if large else ca.SX)
        self.compile_time_s = 0.0
        self.library = None
        if hessian == "auto":
            hessian = ("exact" if not self.compiled or nx <= EXACT_HESSIAN_MAX_STATES
                       else "limited-memory")
        self.hessian = hessian
        resf, yb, ymax = st.residual, st.bounded, st.y_max
        ns = len(ymax)
        # -- the NLP ------------------------------------------------------------------------
        Sym = ca.MX if (self.compiled or large) else ca.SX
        X = Sym.sym("X", nx, N + 1)
        U = Sym.sym("U", 3, N)
        Sg = Sym.sym("S", ns, N)
        P = Sym.sym("P", nx + 3)
        x0p, ap = P[:nx], P[nx:]
        Xn = F.map(N)(X[:, :N], U)
        g = [X[:, 0] - x0p, ca.vec(X[:, 1:] - Xn)]
        lbg = [np.zeros(nx), np.zeros(nx * N)]
        ubg = [np.zeros(nx), np.zeros(nx * N)]
        wts = np.ones((1, N))
        wts[0, -1] = terminal_weight
        R = ca.vec(resf.map(N)(X[:, 1:], U, ca.repmat(ap, 1, N), ca.DM(wts)))
        lin = 0
        if ns:
            Yb = yb.map(N)(X[:, 1:], U)
            for k in range(N):
                g += [Yb[:, k] - Sg[:, k], Yb[:, k] + Sg[:, k]]
                lbg += [np.full(ns, -np.inf), -ymax]
                ubg += [ymax, np.full(ns, np.inf)]
            # slack_weight (sum S + sum S^2) = linear part + 0.5 |sqrt(2 slack_weight) S|^2
            R = ca.vertcat(R, np.sqrt(2.0 * slack_weight) * ca.vec(Sg))
            lin = slack_weight * ca.sum1(ca.vec(Sg))
        J = 0.5 * ca.sumsqr(R) + lin
        w = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(Sg))
        self._nX, self._nU, self._nS, self._ns = nx * (N + 1), 3 * N, ns * N, ns
        self._lbw = np.concatenate([np.full(self._nX, -np.inf), -np.tile(tm, N), np.zeros(ns * N)])
        self._ubw = np.concatenate([np.full(self._nX, np.inf), np.tile(tm, N),
                                    np.full(ns * N, np.inf)])
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        G = ca.vertcat(*g)
        nlp = {"x": w, "f": J, "g": G, "p": P}
        if solver == "ipopt":
            opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                    "ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol),
                    "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3}
            if self.hessian == "limited-memory":
                opts["ipopt.hessian_approximation"] = "limited-memory"
        else:
            if qpsol == "qrqp":
                qopts = {"print_iter": False, "print_header": False, "error_on_fail": False}
            else:
                qopts = {"osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7},
                         "error_on_fail": False}
            opts = {"qpsol": qpsol, "qpsol_options": qopts, "print_header": False,
                    "print_iteration": False, "print_time": False, "print_status": False,
                    "max_iter": sqp_iterations or int(max_iter),
                    "tol_pr": float(tol), "tol_du": float(tol), "error_on_fail": False}
            if sqp_iterations:          # real-time iteration: full steps, no line search
                opts["max_iter_ls"] = 0
            if qpsol == "osqp" and self.hessian == "exact":
                # OSQP needs a convex QP: the exact Lagrangian Hessian may not be
                opts["convexify_strategy"] = "eigen-clip"
            if self.hessian == "limited-memory":
                opts["hessian_approximation"] = "limited-memory"
        build_opts = dict(opts)
        if self.hessian == "gauss-newton":
            Jr = ca.jacobian(R, w)
            lam_f, lam_g = Sym.sym("lam_f"), Sym.sym("lam_g", G.shape[0])
            H = lam_f * ca.mtimes(Jr.T, Jr)
            build_opts["hess_lag"] = ca.Function(
                "nlp_hess_l", [w, P, lam_f, lam_g], [H],
                ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        self._solver = ca.nlpsol("nmpc", solver, nlp, build_opts)
        if self.compiled:
            # the library holds nlp_hess_l (Gauss-Newton or exact): loaded by name
            self._solver, self.compile_time_s, self.library = _compile_solver(
                self._solver, solver, opts)
        self.stage_library = self.library      # the compiled library (older name)
        self._nx, self._N = nx, N
        self._F = F
        self.reset(0.0, None)

    def reset(self, t0, y0):
        self._w0 = None
        self._lam_g = None
        self._lam_x = None
        self.solve_times_ms = []
        self.iterations = []
        self.statuses = {}
        self.fallbacks = 0
        self.max_slack = 0.0
        self.soft_bound_violations = 0
        self.observer.reset()

    def _initial_guess(self, x):
        N = self._N
        Xg = np.tile(x, (N + 1, 1))
        xk = x.copy()
        for k in range(1, N + 1):  # roll out the torque-free motion
            xk = np.asarray(self._F(xk, np.zeros(3))).reshape(-1)
            Xg[k] = xk
        return np.concatenate([Xg.ravel(), np.zeros(self._nU), np.zeros(self._nS)])

    def _split(self, w):
        N, nx = self._N, self._nx
        X = w[:self._nX].reshape(N + 1, nx)
        U = w[self._nX:self._nX + self._nU].reshape(N, 3)
        S = w[self._nX + self._nU:].reshape(N, -1) if self._nS else np.zeros((N, 0))
        return X, U, S

    def _shift(self, w):
        """The primal plan shifted by one stage (the new last stage: F of the old last)."""
        X, U, S = self._split(w)
        X = np.vstack([X[1:], np.asarray(self._F(X[-1], U[-1])).reshape(1, -1)])
        U = np.vstack([U[1:], U[-1:]])
        S = np.vstack([S[1:], S[-1:]])
        return np.concatenate([X.ravel(), U.ravel(), S.ravel()])

    def _shift_duals(self, lam_g, lam_x):
        """Multipliers shifted by one stage, last repeated.

        ``lam_g`` = [initial state (nx), continuity into x_1..x_N (N x nx), output bounds
        (N x 2 ns)]: the initial-state multiplier takes the old continuity multiplier into
        ``x_1`` (the new ``x_0``); ``lam_x`` is laid out as the primal plan.
        """
        N, nx = self._N, self._nx
        lc = lam_g[nx:nx + nx * N].reshape(N, nx)
        lo = lam_g[nx + nx * N:].reshape(N, -1)
        lg = np.concatenate([lc[0], np.vstack([lc[1:], lc[-1:]]).ravel(),
                             np.vstack([lo[1:], lo[-1:]]).ravel()])
        X, U, S = self._split(lam_x)
        lx = np.concatenate([np.vstack([X[1:], X[-1:]]).ravel(),
                             np.vstack([U[1:], U[-1:]]).ravel(),
                             np.vstack([S[1:], S[-1:]]).ravel()])
        return lg, lx

    def state_from(self, y):
        """The design-model state the controller plans from, given a sensor reading ``y``."""
        return self.observer.state(self._vec(y))

    def solve(self, x, w0=None, lam_g0=None, lam_x0=None):
        """One solve of the NLP from state ``x``: ``(solution dict, ok, status, ms)``.

        ``w0`` (default: the torque-free roll-out from ``x``) and the multipliers are the
        initial guess; the initial-state block of ``w0`` is set to ``x``.
        """
        w0 = self._initial_guess(x) if w0 is None else np.array(w0, float)
        w0[:self._nx] = x
        args = dict(x0=w0, p=np.concatenate([x, self.target_axis]), lbx=self._lbw,
                    ubx=self._ubw, lbg=self._lbg, ubg=self._ubg)
        if lam_g0 is not None:
            args.update(lam_g0=lam_g0, lam_x0=lam_x0)
        t0 = time.perf_counter()
        try:
            sol = self._solver(**args)
            try:
                st = self._solver.stats()
                status = str(st.get("return_status", "?"))
                ok = bool(st.get("success", False)) or (
                    self.sqp_iterations > 0 and status == "Maximum_Iterations_Exceeded")
                self.iterations.append(int(st.get("iter_count", -1)))
            except RuntimeError:  # CasADi 3.8: sqpmethod + osqp cannot report its stats
                g = np.asarray(sol["g"]).reshape(-1)
                viol = max(0.0, float(np.max(self._lbg - g)), float(np.max(g - self._ubg)))
                ok = viol < 1e-6 or self.sqp_iterations > 0
                status = "feasible (no solver stats)" if ok else "infeasible (no solver stats)"
        except RuntimeError as exc:  # a solver crash is a failed sample, not a failed loop
            sol, ok, status = None, False, f"error: {str(exc).splitlines()[0][:60]}"
        ms = 1e3 * (time.perf_counter() - t0)
        return sol, ok, status, ms

    def step(self, t, y):
        x = self.state_from(y)
        if self._w0 is None:
            w0, lg, lx = None, None, None
        else:
            w0 = self._shift(self._w0)
            lg, lx = self._shift_duals(self._lam_g, self._lam_x)
        sol, ok, status, ms = self.solve(x, w0, lg, lx)
        self.solve_times_ms.append(ms)
        self.statuses[status] = self.statuses.get(status, 0) + 1
        wsol = None if sol is None else np.asarray(sol["x"]).reshape(-1)
        if sol is not None and np.all(np.isfinite(wsol)):
            self._w0 = wsol
            self._lam_g = np.asarray(sol["lam_g"]).reshape(-1)
            self._lam_x = np.asarray(sol["lam_x"]).reshape(-1)
            if not ok:
                self.fallbacks += 1
            if self._nS:
                smax = float(np.max(wsol[self._nX + self._nU:]))
                self.max_slack = max(self.max_slack, smax)
                self.soft_bound_violations += int(smax > 1e-6)
        else:
            self.fallbacks += 1
            if self._w0 is not None:
                self._w0 = self._shift(self._w0)
                self._lam_g, self._lam_x = self._shift_duals(self._lam_g, self._lam_x)
        u = np.zeros(3) if self._w0 is None else self._w0[self._nX:self._nX + 3]
        u = np.clip(u, -self.torque_max, self.torque_max)
        self.observer.predict(u)
        return u

    def info(self):
        st = np.asarray(self.solve_times_ms or [np.nan])
        return {"controller": "nmpc", "solver": self.solver_name, "qpsol": self.qpsol,
                "compiled": self.compiled, "compile_time_s": self.compile_time_s,
                "hessian": self.hessian, "sqp_iterations": self.sqp_iterations,
                "mode": "rti" if self.sqp_iterations else "converged",
                "horizon": self.horizon, "pointing": self.pointing,
                "solve_time_ms_median": float(np.median(st)),
                "solve_time_ms_max": float(np.max(st)), "solves": len(self.solve_times_ms),
                "iterations_median": float(np.median(self.iterations)) if self.iterations else None,
                "statuses": dict(self.statuses), "fallbacks": self.fallbacks,
                "estimator": "kalman" if self.kalman is not None else "none",
                "bounded_outputs": self.bounded_outputs, "max_slack": self.max_slack,
                "soft_bound_violations": self.soft_bound_violations, "notes": self.notes}
