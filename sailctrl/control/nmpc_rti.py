"""Nonlinear MPC by the real-time iteration, each Gauss-Newton SQP step a condensed QP for DAQP.

:class:`RealTimeIterationMPC` solves the multiple-shooting NLP of
:class:`~sailctrl.control.nmpc.NonlinearMPC` (stage map: ``substeps`` RK4 steps of the design
model's CasADi right-hand side, or ROS2 steps, ``integrator = "ros2"``: the L-stable Rosenbrock
method with ``W`` from the model's Jacobian at the plan's states; cost: weighted residuals;
soft output bounds), but instead of
handing the NLP to a generic solver it does each sample what an SQP real-time iteration does
(Diehl, Bock & Schloeder 2005; the scheme of acados' SQP-RTI), with every large piece either
generated C or a small dense matrix product:

1. **shift**: the previous plan ``(x_k, u_k)`` moved one stage ahead (last stage: one more
   stage of the model); ``x_0`` is the state estimate.
2. **linearize** (the CasADi functions, generated as C and compiled when ``compiled``):
   every stage's roll-out ``F(x_k, u_k)`` -- its *defect* ``d_k = F(x_k, u_k) - x_{k+1}`` is
   exact -- and sensitivities ``A_k, B_k``; every stage's cost residuals and bounded outputs
   with their Jacobians.  ``sensitivities = "midpoint"`` (default) takes the model's Jacobian
   at the stage's midpoint state and the RK4 polynomial of it over the substeps (ROS2: its
   linear map with ``W`` fixed; one Jacobian per stage: exact for a linear model, second order
   otherwise); ``"exact"`` differentiates the substeps themselves (CasADi AD).
3. **condense**: ``dx_{k+1} = A_k dx_k + B_k du_k + d_k``, ``dx_0 = 0``, so every ``dx_k`` is
   an affine function of the torque steps ``du`` (``G_k du + g_k``); the Gauss-Newton QP in
   ``du`` (``3 N`` variables) has Hessian ``M^T M`` (``M`` the linearized residuals), the
   torque bounds as simple bounds and the output bounds as DAQP soft constraints (slack weight
   ``slack_weight`` linear + quadratic, as :class:`~sailctrl.control.qp_backends.CondensedDAQP`).
4. **solve** with DAQP (dual active set; the workspace and the previous active set kept) and
   **update** ``u <- u + du``, ``x_k <- x_k + G_k du + g_k`` (the plan then meets the
   linearized continuity; the defects left are second order and closed by the next samples).

``iterations`` SQP steps are taken per sample (1 is the real-time iteration), and
``initial_iterations`` at the first sample (from the torque-free roll-out).  With exact
sensitivities the fixed point of the iteration is a KKT point of the NLP (Gauss-Newton changes
only the Hessian): ``tests/test_nmpc_rti.py`` checks it against IPOPT's solution of
:class:`~sailctrl.control.nmpc.NonlinearMPC`.  With midpoint sensitivities the fixed point
meets the dynamics exactly (the defects are exact) and is optimal to the sensitivities' error.

Every step is timed whole (linearization, condensing, QP, estimator: ``solve_time_ms_*``; the
first sample, with ``initial_iterations`` steps, also apart) and in parts
(``function_time_ms_median``, ``qp_time_ms_median``).  A QP that DAQP cannot solve or a
non-finite roll-out is a fallback (the shifted plan is kept; after a non-finite roll-out the
plan restarts from the torque-free roll-out and the sample commands zero torque: measured on
the robust sail run, commanding the last solved plan's shifted torque instead gave H 528 vs
620 s but tips 0.708 vs 0.644 m and 76.7 vs 65.4 N m s), counted in ``info()["fallbacks"]``,
never a crash; output bounds are soft, so a bound that cannot be met shows as slack
(``info()["max_slack"]``).

``point = "momentum"`` (as :class:`~sailctrl.control.mpc_linear.LinearMPC`): the pointing cost
is on the direction of the craft's angular momentum, ``R(q) h(x) / |h(x)|`` with ``h`` the
design model's hub-axes angular momentum (``body_angular_momentum``), and ``q_alignment``
weighs the hub spin axis against it (``h / |h| - s``).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..compile import FAST_FLAGS, compile_library
from ..errors import NotSymbolicError, ParameterError
from ..integrate_batch import _rk_expr
from ..systems import is_symbolic
from .base import HUB_SENSORS, HUB_TORQUES, Controller
from .estimation import DesignStateObserver
from .nmpc import EXPANDED_MAX_STATES
from .nmpc_stage import (ROS2_GAMMA, STAGE_INTEGRATORS, StageProblem, rk4_polynomial,
                         ros2_sensitivities, ros2_steps)

__all__ = ["RealTimeIterationMPC", "SENSITIVITIES", "SHOOTING", "COMPILE_FLAGS"]

SENSITIVITIES = ("midpoint", "exact")
SHOOTING = ("multiple", "single")
COMPILE_FLAGS = FAST_FLAGS
"""gcc flags of the stage functions (:data:`sailctrl.compile.FAST_FLAGS`): on the 37-state
sail model the 20-stage roll-out with sensitivities took 5.3 ms with these, 7.9 ms with -O2,
7.7 ms with -O1 (compile 63 / 77 / 55 s).  -march=native makes the library specific to this
CPU, which is what a controller built on this machine wants."""


class RealTimeIterationMPC(Controller):
    """Spin-axis re-pointing by nonlinear MPC, real-time iteration (see the module docstring).

    Parameters
    ----------
    model : symbolic design model (rigid model or reduced sail model)
    dt : float
        Sample time, s (one stage).
    horizon, target_axis, torque_max, q_pointing, q_rate, r, terminal_weight :
        The problem, as :class:`~sailctrl.control.nmpc.NonlinearMPC`.
    output_max, tip_deflection_max, slack_weight :
        Soft output bounds (label -> bound) and their slack weight.
    point : {"hub", "momentum"}
    q_alignment : float
        ``point = "momentum"`` only: weight on the hub spin axis off the angular momentum.
    substeps : int
        Integrator steps per stage.
    integrator : {"rk4", "ros2"}
        Stage integrator: classical RK4 (explicit: stable while ``h rho(A) <= 2.83``) or the
        L-stable two-stage Rosenbrock method ROS2 with ``W = I - gamma h J``, ``J`` the
        model's Jacobian at the plan's state at the stage's start (fixed over the stage; the
        stage map is then an explicit function of ``(x, u)`` and ``W``, which ROS2 keeps
        second order for any ``W``).  ROS2 damps modes far faster than the stage instead of
        blowing up on them: a reduced sail that stiffens along a manoeuvre (tethers going
        taut) takes RK4 past its limit.  With single shooting ``W`` comes from the last plan's
        states; a roll-out that goes non-finite with them (the estimate far from the last
        prediction) is redone with ``W`` from its own states, stage by stage
        (``info()["w_refreshes"]``).
    sensitivities : {"midpoint", "exact"}
    shooting : {"multiple", "single"}
        Multiple: the stages linearized from the plan's states (defects closed by the QP's
        linearized continuity); single: the plan's states are the roll-out of its torques from
        the state estimate (zero defects; robust where the linearized state update leaves the
        model's domain: the nonsmooth tethers of the sail).
    iterations, initial_iterations : int
        SQP steps per sample and at the first sample.
    compiled : bool
        Generate the stage functions as C and compile them (gcc, cached by content).
    rate_noise, process_noise : float
        Kalman filter noises (models with unmeasured states).
    """

    output_labels = HUB_SENSORS
    input_labels = HUB_TORQUES

    @classmethod
    def design(cls, model, dt, **kw):
        """See :class:`RealTimeIterationMPC` (same keywords)."""
        return cls(model, dt, **kw)

    def __init__(self, model, dt, *, horizon, target_axis, torque_max, q_pointing=1e3,
                 q_rate=1e3, r=1.0, terminal_weight=10.0, output_max=None,
                 tip_deflection_max=None, slack_weight=1e4, point="hub", q_alignment=0.0,
                 substeps=1, sensitivities="midpoint", shooting="multiple", iterations=1,
                 initial_iterations=5, integrator="rk4",
                 compiled=False, rate_noise=1e-4, process_noise=1e-5):
        super().__init__(dt)
        if not is_symbolic(model):
            raise NotSymbolicError("RealTimeIterationMPC needs a CasADi-symbolic design model "
                                   "(a SymbolicSystem or reduced model)")
        for name, v, lo in (("horizon", horizon, 1), ("substeps", substeps, 1),
                            ("iterations", iterations, 1),
                            ("initial_iterations", initial_iterations, 1)):
            if int(v) != v or v < lo:
                raise ParameterError(f"{name} must be an integer >= {lo}, got {v!r}")
        if sensitivities not in SENSITIVITIES:
            raise ParameterError(f"sensitivities must be one of {SENSITIVITIES}, got "
                                 f"{sensitivities!r}")
        if shooting not in SHOOTING:
            raise ParameterError(f"shooting must be one of {SHOOTING}, got {shooting!r}")
        if integrator not in STAGE_INTEGRATORS:
            raise ParameterError(f"integrator must be one of {STAGE_INTEGRATORS}, got "
                                 f"{integrator!r}")
        if not r > 0:
            raise ParameterError(f"r must be > 0 (the QP's Hessian needs the torque weight), "
                                 f"got {r!r}")
        for name, v in (("terminal_weight", terminal_weight), ("slack_weight", slack_weight)):
            if not v > 0:
                raise ParameterError(f"{name} must be > 0, got {v!r}")
        tmax = np.broadcast_to(np.asarray(torque_max, float), (3,))
        if not np.all(tmax > 0):
            raise ParameterError(f"torque_max must be > 0 (per axis), got {torque_max!r}")
        N, ns_rk = int(horizon), int(substeps)
        a = np.asarray(target_axis, float).reshape(-1)
        if a.shape != (3,) or not np.linalg.norm(a) > 0:
            raise ParameterError(f"target_axis must be a non-zero 3-vector, got {target_axis!r}")
        self.target_axis = a / np.linalg.norm(a)
        self.torque_max = tmax.copy()
        self.horizon, self.substeps, self.sensitivities = N, ns_rk, sensitivities
        self.shooting, self.integrator = shooting, integrator
        self.iterations, self.initial_iterations = int(iterations), int(initial_iterations)
        self.compiled, self.point = bool(compiled), point
        st = StageProblem(model, q_pointing=q_pointing, q_rate=q_rate, r=r,
                          output_max=output_max, tip_deflection_max=tip_deflection_max,
                          point=point, q_alignment=q_alignment)
        self.notes, self.spin_axis, self.pointing = st.notes, st.spin_axis, st.pointing
        self.bounded_outputs = st.bounded_outputs
        nx = st.nx
        self.observer = DesignStateObserver(model, dt, HUB_SENSORS, HUB_TORQUES, st.x_eq,
                                            rate_noise=rate_noise, process_noise=process_noise)
        # -- one stage: roll-out and sensitivities ------------------------------------------
        f3 = st.f
        xs, us = ca.SX.sym("x", nx), ca.SX.sym("u", 3)
        Sym = ca.MX if nx > EXPANDED_MAX_STATES else ca.SX
        x, u = Sym.sym("x", nx), Sym.sym("u", 3)
        h = float(dt) / ns_rk
        if integrator == "ros2" or sensitivities == "midpoint":     # the model's Jacobian
            fx = f3(xs, us)
            fj = ca.Function("rti_fjac", [xs, us], [ca.jacobian(fx, xs), ca.jacobian(fx, us)])
        if integrator == "ros2":
            Wi = Sym.sym("Wi", nx, nx)
            wargs = [Wi]
            step = (lambda x0, n_sub, hh: ros2_steps(f3, x0, u, Wi, hh, n_sub))  # noqa: E731
        else:
            wargs = []
            step = (lambda x0, n_sub, hh: _rk_expr(f3, x0, u, hh, n_sub, "rk4"))  # noqa: E731
        if sensitivities == "exact":
            xn = step(x, ns_rk, h)
            stage = ca.Function("rti_stage", [x, u] + wargs,
                                [xn, ca.jacobian(xn, x), ca.jacobian(xn, u)])
        else:
            if ns_rk % 2 == 0:              # the midpoint is a substep boundary
                xm = step(x, ns_rk // 2, h)
                xn = step(xm, ns_rk // 2, h)
            else:                            # (ns - 1)/2 substeps, then half of the middle one
                xa = step(x, ns_rk // 2, h)
                xm = step(xa, 1, 0.5 * h)
                xn = step(xa, ns_rk - ns_rk // 2, h)
            Jx, Ju = fj(xm, u)
            stage = ca.Function("rti_stage", [x, u] + wargs, [xn, Jx, Ju])
        # -- cost residuals and bounded outputs of one stage (x_{k+1}, u_k), with Jacobians --
        ast, wk = ca.SX.sym("a", 3), ca.SX.sym("wk")
        res, yb = st.residual(xs, us, ast, wk), st.bounded(xs, us)
        self._ymax = np.tile(st.y_max, N)
        rows = ca.Function("rti_rows", [xs, us, ast, wk],
                           [res, ca.jacobian(res, xs), ca.jacobian(res, us),
                            yb, ca.jacobian(yb, xs), ca.jacobian(yb, us)])
        self._nr, self._ny = int(res.shape[0]), int(yb.shape[0])
        # -- the mapped functions, compiled or on CasADi's virtual machine ------------------
        # multiple shooting: the stages in parallel from the plan's states; single: chained
        stageN = stage.map(N) if shooting == "multiple" else stage.mapaccum("rti_traj", N)
        fns = [stageN, rows.map(N), ca.Function("rti_roll", [x, u] + wargs, [xn])]
        if integrator == "ros2":             # the Jacobians W is made of, one and N stages
            fns += [fj, fj.map(N)]
        self.compile_time_s, self.library = 0.0, None
        if self.compiled:
            t0 = time.perf_counter()
            so = compile_library(fns, "nmpc_rti", flags=COMPILE_FLAGS, required=True)
            fns = [ca.external(f.name(), so) for f in fns]
            self.compile_time_s, self.library = time.perf_counter() - t0, so
        self._stageN, self._rowsN, self._roll = fns[:3]
        self._fjac, self._fjacN = (fns[3], fns[4]) if integrator == "ros2" else (None, None)
        wts = np.ones(N)
        wts[-1] = terminal_weight
        self._wts = wts
        self._nx, self._N = nx, N
        self._h = h
        self.slack_weight = float(slack_weight)
        self.reset(0.0, None)

    # -- state and plan ------------------------------------------------------------------------
    def reset(self, t0, y0):
        self._X = None
        self._U = None
        self.solve_times_ms, self.function_times_ms, self.qp_times_ms = [], [], []
        self.qp_iterations = []
        self.statuses = {}
        self.fallbacks = 0
        self.w_refreshes = 0          # ROS2, single shooting: W remade along the roll-out
        self.max_slack = 0.0
        self.soft_bound_violations = 0
        self.observer.reset()
        self._qp = None               # a fresh DAQP workspace: forget the active set

    def state_from(self, y):
        """The design-model state the controller plans from, given a sensor reading ``y``."""
        return self.observer.state(self._vec(y))

    def _w_inverse(self, X, U):
        """``(I - gamma h J(x_k, u_k))^-1`` for states ``X`` (k, n) and torques ``U`` (k, 3)
        (ROS2 stages), ``(k, n, n)``; NaN where ``W`` is singular or ``J`` not finite."""
        nx, k = self._nx, X.shape[0]
        if k == self._N:
            Jx = np.asarray(self._fjacN(X.T, U.T)[0]).reshape(nx, k, nx).transpose(1, 0, 2)
        else:
            Jx = np.stack([np.asarray(self._fjac(xk, uk)[0]) for xk, uk in zip(X, U)])
        W = np.eye(nx) - (ROS2_GAMMA * self._h) * Jx
        try:
            return np.linalg.inv(W)
        except np.linalg.LinAlgError:
            return np.full_like(W, np.nan)

    def _stage_args(self, X, U):
        """The stages' integrator parameters (ROS2: ``W^-1`` side by side), as a list."""
        if self.integrator != "ros2":
            return []
        Wi = self._w_inverse(X, U)
        return [Wi.transpose(1, 0, 2).reshape(self._nx, -1)]

    def _roll_one(self, x, u):
        args = self._stage_args(x[None], u[None])
        return np.asarray(self._roll(x, u, *args)).reshape(-1)

    def _rollout(self, x, U):
        X = np.empty((self._N + 1, self._nx))
        X[0] = x
        for k in range(self._N):
            X[k + 1] = self._roll_one(X[k], U[k])
        return X

    def _shift(self):
        if self.shooting == "single":     # the states are rolled out anew from x_0
            xl = self._X[-1]
        else:
            xl = self._roll_one(self._X[-1], self._U[-1])
        self._X = np.vstack([self._X[1:], xl[None]])
        self._U = np.vstack([self._U[1:], self._U[-1:]])

    # -- one SQP step ----------------------------------------------------------------------------
    def _linearize(self):
        N, nx = self._N, self._nx
        X, U = self._X, self._U
        # ROS2: W from the plan's states (single shooting: the last plan's, shifted)
        args = self._stage_args(X[:-1], U)
        if self.shooting == "multiple":
            Xn, A, B = self._stageN(X[:-1].T, U.T, *args)
            Xn = np.asarray(Xn).T
        else:                                       # the plan's states: the roll-out of U
            Xn, A, B = self._stageN(X[0], U.T, *args)
            Xn = np.asarray(Xn).T
            if args and not np.all(np.isfinite(Xn)):
                # the roll-out left the states the plan's W was made at (a new estimate far
                # from the last prediction): W from the roll-out's own states, stage by stage
                # (ROS2 with the exact Jacobian), then the stages again with those
                self.w_refreshes += 1
                args = self._stage_args(self._rollout(X[0], U)[:-1], U)
                Xn, A, B = self._stageN(X[0], U.T, *args)
                Xn = np.asarray(Xn).T
            X[1:] = Xn
        A = np.asarray(A).reshape(nx, N, nx).transpose(1, 0, 2)
        B = np.asarray(B).reshape(nx, N, 3).transpose(1, 0, 2)
        if self.sensitivities == "midpoint" and self.integrator == "ros2":
            Wi = args[0].reshape(nx, N, nx).transpose(1, 0, 2)
            A, B = ros2_sensitivities(A, B, Wi, self._h, self.substeps)
        elif self.sensitivities == "midpoint":      # model Jacobians -> stage sensitivities
            Jaug = np.zeros((N, nx + 3, nx + 3))
            Jaug[:, :nx, :nx], Jaug[:, :nx, nx:] = A, B
            M = rk4_polynomial(Jaug, self._h, self.substeps)
            A, B = M[:, :nx, :nx], M[:, :nx, nx:]
        a = np.asarray(self.target_axis, float).reshape(3)
        a_rep = np.tile((a / np.linalg.norm(a))[:, None], (1, N))
        r, Rx, Ru, y, Cy, Dy = self._rowsN(X[1:].T, U.T, a_rep, self._wts[None, :])
        nr, ny = self._nr, self._ny
        r = np.asarray(r).T
        Rx = np.asarray(Rx).reshape(nr, N, nx).transpose(1, 0, 2)
        Ru = np.asarray(Ru).reshape(nr, N, 3).transpose(1, 0, 2)
        y = np.asarray(y).T.reshape(N, ny)
        Cy = np.asarray(Cy).reshape(ny, N, nx).transpose(1, 0, 2)
        Dy = np.asarray(Dy).reshape(ny, N, 3).transpose(1, 0, 2)
        return Xn - X[1:], A, B, r, Rx, Ru, y, Cy, Dy

    def _condense(self, d, A, B):
        """``dx_{k+1} = G[k] du + g[k]`` for ``dx_{k+1} = A_k dx_k + B_k du_k + d_k``, ``dx_0 = 0``."""
        N, nx = self._N, self._nx
        G = np.zeros((N, nx, 3 * N))
        g = np.zeros((N, nx))
        G[0, :, :3], g[0] = B[0], d[0]
        for k in range(1, N):
            G[k, :, :3 * k] = A[k] @ G[k - 1, :, :3 * k]
            G[k, :, 3 * k:3 * k + 3] = B[k]
            g[k] = A[k] @ g[k - 1] + d[k]
        return G, g

    def _qp_solve(self, H, f, Ay, bu, bl):
        import daqp
        from ctypes import c_int
        n = H.shape[0]
        if self._qp is None:
            sense = np.zeros(len(bu), dtype=c_int)
            sense[n:] = 8                                   # output rows soft
            self._qp = daqp.Model()
            ret = self._qp.setup(H, f, Ay, bu, bl, sense)
            ret = ret[0] if isinstance(ret, tuple) else ret       # (exitflag, setup time)
            if self._ny and (ret is None or ret >= 0):
                rho = np.full(len(bu), 1.0 / (2.0 * self.slack_weight))
                w = np.full(len(bu), self.slack_weight)
                self._qp.soft_weights(rho_l=rho, rho_u=rho, w_l=w, w_u=w)
        else:
            ret = self._qp.update(H=H, f=f, A=Ay if self._ny else None, bupper=bu, blower=bl)
        if ret is not None and ret < 0:          # a workspace DAQP refused: start anew next time
            self._qp = None
            return np.full(n, np.nan), int(ret), 0
        z, _, flag, info = self._qp.solve()
        return z, int(flag), int(info["iterations"])

    def sqp_step(self):
        """One Gauss-Newton SQP step on the current plan; returns ``(ok, status, ms_f, ms_qp)``."""
        N, ny = self._N, self._ny
        t0 = time.perf_counter()
        d, A, B, r, Rx, Ru, y, Cy, Dy = self._linearize()
        t1 = time.perf_counter()
        if not (np.all(np.isfinite(d)) and np.all(np.isfinite(A)) and np.all(np.isfinite(r))):
            return False, "non-finite roll-out", 1e3 * (t1 - t0), 0.0
        G, g = self._condense(d, A, B)
        Mr = Rx @ G                                         # (N, nr, 3N)
        for k in range(N):
            Mr[k, :, 3 * k:3 * k + 3] += Ru[k]
        c = r + np.einsum("kij,kj->ki", Rx, g)
        Mr = Mr.reshape(-1, 3 * N)
        H = Mr.T @ Mr
        f = Mr.T @ c.reshape(-1)
        Uf = self._U.reshape(-1)
        tm = np.tile(self.torque_max, N)
        bu, bl = tm - Uf, -tm - Uf
        if ny:
            Ay = (Cy @ G)
            for k in range(N):
                Ay[k, :, 3 * k:3 * k + 3] += Dy[k]
            Ay = Ay.reshape(-1, 3 * N)
            y0 = (y + np.einsum("kij,kj->ki", Cy, g)).reshape(-1)
            bu = np.concatenate([bu, self._ymax - y0])
            bl = np.concatenate([bl, -self._ymax - y0])
        else:
            Ay = np.zeros((0, 3 * N))
        z, flag, its = self._qp_solve(H, f, Ay, bu, bl)
        t2 = time.perf_counter()
        self.qp_iterations.append(its)
        if flag < 0 or not np.all(np.isfinite(z)):
            return False, f"daqp exitflag {flag}", 1e3 * (t1 - t0), 1e3 * (t2 - t1)
        self._U = self._U + z.reshape(N, 3)
        self._X[1:] = self._X[1:] + (G @ z) + g
        self._slack = (float(max(0.0, np.max(np.abs(Ay @ z + y0) - self._ymax))) if ny
                       else 0.0)
        return True, "solved" if flag == 1 else "solved, soft bound active", \
            1e3 * (t1 - t0), 1e3 * (t2 - t1)

    def step(self, t, y):
        t0 = time.perf_counter()
        x = self.state_from(y)
        first = self._X is None
        if first:
            self._U = np.zeros((self._N, 3))
            self._X = self._rollout(x, self._U)
        else:
            self._shift()
            self._X[0] = x
        ms_f = ms_qp = 0.0
        self._slack = 0.0
        for _ in range(self.initial_iterations if first else self.iterations):
            ok, status, a, b = self.sqp_step()
            ms_f, ms_qp = ms_f + a, ms_qp + b
            if not ok:
                if status == "non-finite roll-out":       # restart from the torque-free plan
                    self._U = np.zeros((self._N, 3))
                    self._X = self._rollout(x, self._U)
                break
        # per sample: the last step's status, slack of the plan it leaves
        self.statuses[status] = self.statuses.get(status, 0) + 1
        if not ok:
            self.fallbacks += 1
        else:
            self.max_slack = max(self.max_slack, self._slack)
            self.soft_bound_violations += int(self._slack > 1e-6)
        u = np.clip(self._U[0], -self.torque_max, self.torque_max)
        self.observer.predict(u)
        self.solve_times_ms.append(1e3 * (time.perf_counter() - t0))
        self.function_times_ms.append(ms_f)
        self.qp_times_ms.append(ms_qp)
        return u

    def info(self):
        st = np.asarray(self.solve_times_ms or [np.nan])
        med = (lambda v: float(np.median(v)) if v else None)
        return {"controller": "nmpc", "solver": "rti-daqp", "compiled": self.compiled,
                "compile_time_s": self.compile_time_s, "hessian": "gauss-newton",
                "sensitivities": self.sensitivities, "iterations": self.iterations,
                "mode": "rti", "horizon": self.horizon, "substeps": self.substeps,
                "integrator": self.integrator,
                "pointing": self.pointing,
                "solve_time_ms_median": float(np.median(st)),
                "solve_time_ms_max": float(np.max(st)), "solves": len(self.solve_times_ms),
                "solve_time_ms_first_sample": float(st[0]),
                "solve_time_ms_max_after_first": float(np.max(st[1:])) if len(st) > 1 else None,
                "function_time_ms_median": med(self.function_times_ms),
                "qp_time_ms_median": med(self.qp_times_ms),
                "qp_iterations_median": med(self.qp_iterations),
                "statuses": dict(self.statuses), "fallbacks": self.fallbacks,
                "w_refreshes": self.w_refreshes,
                "estimator": "kalman" if self.observer.kalman is not None else "none",
                "bounded_outputs": self.bounded_outputs, "max_slack": self.max_slack,
                "soft_bound_violations": self.soft_bound_violations, "notes": self.notes}
