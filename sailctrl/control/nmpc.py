"""Nonlinear MPC on the design model's CasADi ODE (multiple shooting, RK4 as SX).

The stage map ``x_{k+1} = F(x_k, u_k)`` is ``substeps`` classical RK4 steps
of the design model's own right-hand side, written as one SX function.  The
NLP (multiple shooting: every stage state is a variable, continuity is an
equality) minimizes::

    sum_k  q_pointing |R(q_k) s - a*|^2 + q_rate |w_k - w_eq|^2 + r |u_k|^2
           (+ slack of the soft output bounds)        [stage N weighted x terminal_weight]

subject to ``|u_k| <= torque_max`` per axis (variable bounds) and
``|y_k| <= y_max + sigma_k`` for bounded outputs (tip deflection).  Solvers:
``"ipopt"`` (interior point, exact Hessian) or ``"sqpmethod"`` (SQP with the
``qrqp`` or ``osqp`` QP solver).  ``compiled=True`` generates C for the stage
map and its derivatives (not for the whole expanded NLP, which is slow to
compile for large models), compiles it with gcc (cached by content hash) and
loads it as a CasADi external function.  Second derivatives (the exact
Hessian) are generated only for small models (``hessian="auto"``: at most
``EXACT_HESSIAN_MAX_STATES`` states): their C grows as n^3 (a 15-state
model's took gcc more than 7 minutes and 7 GB); larger models get a
limited-memory BFGS Hessian, which needs many more iterations (measured on
the rigid model: 39 instead of 3 per solve).  Every solve is
timed; failures are counted and fall back on the previous plan, shifted.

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
from ..systems import is_symbolic, operating_point
from .base import HUB_SENSORS, HUB_TORQUES, Controller
from .mpc_linear import tip_labels

__all__ = ["NonlinearMPC", "rk4_stage", "EXACT_HESSIAN_MAX_STATES"]

EXACT_HESSIAN_MAX_STATES = 10


def _rot(q):
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)),
        ca.horzcat(2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)),
        ca.horzcat(2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)))


def rk4_stage(f, nx, nu, dt, substeps=1, name="F"):
    """SX function ``F(x, u)``: ``substeps`` RK4 steps of ``f(x, u)`` over ``dt``."""
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    xk = _rk_expr(f, x, u, dt / substeps, substeps, "rk4")
    return ca.Function(name, [x, u], [xk], ["x", "u"], ["xn"])


def _compile_stage(F, second=True):
    """Compile ``F``, its Jacobian (and its second derivatives) to C; return an external.

    The library is cached by content hash (``$SAILCTRL_CACHE`` or the temp dir).
    """
    t0 = time.perf_counter()
    fns = [F, F.jacobian()]
    if second:   # the C of second derivatives grows as n^3: small models only
        fns.append(fns[1].jacobian())
    so = compile_library(fns, "nmpc_stage", flags=("-O1",), required=True)
    return ca.external(F.name(), str(so)), time.perf_counter() - t0, str(so)


class NonlinearMPC(Controller):
    """Spin-axis re-pointing by nonlinear MPC.  Build one with :meth:`design`."""

    output_labels = HUB_SENSORS
    input_labels = HUB_TORQUES

    @classmethod
    def design(cls, model, dt, **kw):
        """See :class:`NonlinearMPC` (same keywords)."""
        return cls(model, dt, **kw)

    def __init__(self, model, dt, *, horizon, target_axis, torque_max, q_pointing=1e3,
                 q_rate=1e3, r=1.0, terminal_weight=10.0, output_max=None,
                 tip_deflection_max=None, slack_weight=1e4, solver="ipopt", qpsol="qrqp",
                 compiled=False, hessian="auto", substeps=1, max_iter=100, tol=1e-6,
                 rate_noise=1e-4,
                 process_noise=1e-5):
        super().__init__(dt)
        if not is_symbolic(model):
            raise NotSymbolicError("NonlinearMPC needs a CasADi-symbolic design model "
                                   "(a SymbolicSystem or reduced model)")
        states = list(model.state_labels)
        self.kalman = None
        if set(states) <= set(HUB_SENSORS):
            self._sensor_idx = [HUB_SENSORS.index(s) for s in states]
        else:
            # quaternion from the star tracker, the rest (rates, flexible states) from a
            # Kalman filter on the gyro (the linear filter of the rate subsystem)
            if not all(q in states for q in ("q0", "q1", "q2", "q3")):
                raise ParameterError(
                    f"NonlinearMPC needs the design model's attitude states labelled q0..q3 "
                    f"(states: {states[:8]}{'...' if len(states) > 8 else ''})")
            from .estimation import design_kalman
            from .linear import spin_linearization
            lin = spin_linearization(model)
            kf = design_kalman(lin, dt, rate_noise=rate_noise, process_noise=process_noise)
            tc = [lin.input_labels.index(lab) for lab in HUB_TORQUES]
            kf.B, kf.D = kf.B[:, tc], kf.D[:, tc]
            self.kalman, self._lin = kf, lin
            self._att_idx = [states.index(q) for q in ("q0", "q1", "q2", "q3")]
            self._sensor_idx = None
        if solver not in ("ipopt", "sqpmethod"):
            raise ParameterError(f"solver must be 'ipopt' or 'sqpmethod', got {solver!r}")
        N = int(horizon)
        if N < 1:
            raise ParameterError(f"horizon must be >= 1, got {horizon!r}")
        a = np.asarray(target_axis, float).reshape(-1)
        self.target_axis = a / np.linalg.norm(a)
        tm = np.broadcast_to(np.asarray(torque_max, float), (3,)).copy()
        self.torque_max = tm
        self.horizon, self.solver_name, self.compiled = N, solver, bool(compiled)
        self.notes = []
        nx = model.nstates
        x_eq, u_eq = operating_point(model)
        in_labels = list(model.input_labels)
        tcols = [in_labels.index(lab) for lab in HUB_TORQUES]
        xs, us = ca.SX.sym("x", nx), ca.SX.sym("u", 3)
        ufull = [float(v) for v in u_eq]
        ufull = ca.vertcat(*[us[tcols.index(i)] if i in tcols else ufull[i]
                             for i in range(len(in_labels))])
        f3 = ca.Function("f3", [xs, us], [model.f(xs, ufull)])
        F = rk4_stage(f3, nx, 3, float(dt), int(substeps), name="nmpc_stage")
        self.compile_time_s = 0.0
        self.stage_library = None
        if hessian not in ("auto", "exact", "limited-memory"):
            raise ParameterError(f"hessian must be 'auto', 'exact' or 'limited-memory', "
                                 f"got {hessian!r}")
        if hessian == "auto":
            hessian = ("exact" if not self.compiled or nx <= EXACT_HESSIAN_MAX_STATES
                       else "limited-memory")
        self.hessian = hessian
        if self.compiled:
            F, self.compile_time_s, self.stage_library = _compile_stage(
                F, second=hessian == "exact")
        out_labels = list(model.output_labels)
        y_eq = np.asarray(model.output(0.0, x_eq, u_eq), float).reshape(-1)
        w_eq = y_eq[[out_labels.index(w) for w in ("wx", "wy", "wz")]]
        s = w_eq / np.linalg.norm(w_eq)
        self.spin_axis = s
        qi = [out_labels.index(q) for q in ("q0", "q1", "q2", "q3")]
        wi = [out_labels.index(w) for w in ("wx", "wy", "wz")]
        yexp = model.h(xs, ufull)
        bounds = dict(output_max or {})
        if tip_deflection_max is not None:
            tips = tip_labels(out_labels)
            if not tips:
                self.notes.append("tip_deflection_max: the design model has no tip outputs "
                                  "(tip*_w); the bound is not applied")
            for lab in tips:
                bounds[lab] = float(tip_deflection_max)
        for lab in bounds:
            if lab not in out_labels:
                raise ParameterError(f"output_max.{lab}: not an output of the design model "
                                     f"(outputs: {out_labels})")
        bi = [out_labels.index(lab) for lab in bounds]
        ymax = np.array([bounds[lab] for lab in bounds], float)
        ns = len(bi)
        self.bounded_outputs = list(bounds)
        ast = ca.SX.sym("a", 3)
        axis = ca.mtimes(_rot(yexp[qi]), ca.DM(s))
        l_expr = (q_pointing * ca.sumsqr(axis - ast) + q_rate * ca.sumsqr(yexp[wi] - ca.DM(w_eq))
                  + r * ca.sumsqr(us))
        ell = ca.Function("ell", [xs, us, ast], [l_expr])
        yb = ca.Function("yb", [xs, us], [yexp[bi] if ns else ca.SX.zeros(0)])
        # -- the NLP ------------------------------------------------------------------------
        Sym = ca.MX if self.compiled else ca.SX
        X = Sym.sym("X", nx, N + 1)
        U = Sym.sym("U", 3, N)
        Sg = Sym.sym("S", ns, N)
        P = Sym.sym("P", nx + 3)
        x0p, ap = P[:nx], P[nx:]
        Xn = F.map(N)(X[:, :N], U)
        g = [X[:, 0] - x0p, ca.vec(X[:, 1:] - Xn)]
        lbg = [np.zeros(nx), np.zeros(nx * N)]
        ubg = [np.zeros(nx), np.zeros(nx * N)]
        wts = np.ones(N)
        wts[-1] = terminal_weight
        J = 0
        for k in range(N):
            J += wts[k] * ell(X[:, k + 1], U[:, k], ap)
            if ns:
                yk = yb(X[:, k + 1], U[:, k])
                g += [yk - Sg[:, k], yk + Sg[:, k]]
                lbg += [np.full(ns, -np.inf), -ymax]
                ubg += [ymax, np.full(ns, np.inf)]
                J += slack_weight * (ca.sum1(Sg[:, k]) + ca.sumsqr(Sg[:, k]))
        w = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(Sg))
        self._nX, self._nU, self._nS = nx * (N + 1), 3 * N, ns * N
        self._lbw = np.concatenate([np.full(self._nX, -np.inf), -np.tile(tm, N), np.zeros(ns * N)])
        self._ubw = np.concatenate([np.full(self._nX, np.inf), np.tile(tm, N),
                                    np.full(ns * N, np.inf)])
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        nlp = {"x": w, "f": J, "g": ca.vertcat(*g), "p": P}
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
                    "max_iter": int(max_iter),
                    "tol_pr": float(tol), "tol_du": float(tol), "error_on_fail": False}
            if qpsol == "osqp":  # OSQP needs a convex QP: the exact Lagrangian Hessian is not
                opts["convexify_strategy"] = "eigen-clip"
            if self.hessian == "limited-memory":
                opts["hessian_approximation"] = "limited-memory"
        self._solver = ca.nlpsol("nmpc", solver, nlp, opts)
        self._nx, self._N = nx, N
        self._F = F
        self._x_eq = x_eq
        self.reset(0.0, None)

    def reset(self, t0, y0):
        self._w0 = None
        self._lam_g = None
        self._lam_x = None
        self.solve_times_ms = []
        self.iterations = []
        self.statuses = {}
        self.fallbacks = 0
        self._u_prev = np.zeros(3)
        if self.kalman is not None:
            self.kalman.reset()

    def _initial_guess(self, x):
        N = self._N
        Xg = np.tile(x, (N + 1, 1))
        xk = x.copy()
        for k in range(1, N + 1):  # roll out the torque-free motion
            xk = np.asarray(self._F(xk, np.zeros(3))).reshape(-1)
            Xg[k] = xk
        return np.concatenate([Xg.ravel(), np.zeros(self._nU), np.zeros(self._nS)])

    def _shift(self, w):
        N, nx = self._N, self._nx
        X = w[:self._nX].reshape(N + 1, nx)
        U = w[self._nX:self._nX + self._nU].reshape(N, 3)
        S = w[self._nX + self._nU:].reshape(N, -1) if self._nS else np.zeros((N, 0))
        X = np.vstack([X[1:], np.asarray(self._F(X[-1], U[-1])).reshape(1, -1)])
        U = np.vstack([U[1:], U[-1:]])
        S = np.vstack([S[1:], S[-1:]])
        return np.concatenate([X.ravel(), U.ravel(), S.ravel()])

    def step(self, t, y):
        y = self._vec(y)
        if self.kalman is None:
            x = y[self._sensor_idx]
        else:
            dxr = self.kalman.update(y[4:7] - self._lin.w_eq, self._u_prev)
            x = self._x_eq.copy()
            x[self._lin.rest_states] += dxr
            x[self._att_idx] = y[:4]
        w0 = self._initial_guess(x) if self._w0 is None else self._shift(self._w0)
        w0[:self._nx] = x
        args = dict(x0=w0, p=np.concatenate([x, self.target_axis]), lbx=self._lbw,
                    ubx=self._ubw, lbg=self._lbg, ubg=self._ubg)
        if self._lam_g is not None and self.solver_name == "ipopt":
            args.update(lam_g0=self._lam_g, lam_x0=self._lam_x)
        t0 = time.perf_counter()
        try:
            sol = self._solver(**args)
            try:
                st = self._solver.stats()
                ok, status = bool(st.get("success", False)), str(st.get("return_status", "?"))
                self.iterations.append(int(st.get("iter_count", -1)))
            except RuntimeError:  # CasADi 3.8: sqpmethod + osqp cannot report its stats
                g = np.asarray(sol["g"]).reshape(-1)
                viol = max(0.0, float(np.max(self._lbg - g)), float(np.max(g - self._ubg)))
                ok = viol < 1e-6
                status = "feasible (no solver stats)" if ok else "infeasible (no solver stats)"
        except RuntimeError as exc:  # a solver crash is a failed sample, not a failed loop
            sol, ok, status = None, False, f"error: {str(exc).splitlines()[0][:60]}"
        self.solve_times_ms.append(1e3 * (time.perf_counter() - t0))
        self.statuses[status] = self.statuses.get(status, 0) + 1
        wsol = None if sol is None else np.asarray(sol["x"]).reshape(-1)
        if sol is not None and (ok or np.all(np.isfinite(wsol))) and np.all(np.isfinite(wsol)):
            self._w0 = wsol
            self._lam_g = np.asarray(sol["lam_g"]).reshape(-1)
            self._lam_x = np.asarray(sol["lam_x"]).reshape(-1)
            if not ok:
                self.fallbacks += 1
        else:
            self.fallbacks += 1
            self._w0 = None if self._w0 is None else self._shift(self._w0)
        u = np.zeros(3) if self._w0 is None else self._w0[self._nX:self._nX + 3]
        u = np.clip(u, -self.torque_max, self.torque_max)
        if self.kalman is not None:
            self.kalman.predict(u)
        self._u_prev = u
        return u

    def info(self):
        st = np.asarray(self.solve_times_ms or [np.nan])
        return {"controller": "nmpc", "solver": self.solver_name, "compiled": self.compiled,
                "compile_time_s": self.compile_time_s, "hessian": self.hessian,
                "horizon": self.horizon,
                "solve_time_ms_median": float(np.median(st)),
                "solve_time_ms_max": float(np.max(st)), "solves": len(self.solve_times_ms),
                "iterations_median": float(np.median(self.iterations)) if self.iterations else None,
                "statuses": dict(self.statuses), "fallbacks": self.fallbacks,
                "estimator": "kalman" if self.kalman is not None else "none",
                "bounded_outputs": self.bounded_outputs, "notes": self.notes}
