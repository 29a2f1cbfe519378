"""One stage of the re-pointing NLP shared by the nonlinear MPC solvers, and its integrators.

:class:`StageProblem` writes, as CasADi SX functions of one stage, the design model's
right-hand side with the hub torques as its only inputs, the weighted cost residuals and the
bounded outputs; :class:`~sailctrl.control.nmpc.NonlinearMPC` (CasADi's NLP solvers) and
:class:`~sailctrl.control.nmpc_rti.RealTimeIterationMPC` (real-time iteration, condensed
QPs) both build on it, so they pose the same problem.  The stage integrators of the real-time
iteration are here too: :func:`ros2_steps` (the L-stable Rosenbrock method ROS2 with a fixed
``W``) and the stage sensitivities of a frozen Jacobian, :func:`ros2_sensitivities` and
:func:`rk4_polynomial`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ParameterError
from ..systems import operating_point
from .base import HUB_TORQUES
from .mpc_linear import tip_labels

__all__ = ["ROS2_GAMMA", "STAGE_INTEGRATORS", "StageProblem", "momentum_function",
           "rk4_polynomial", "ros2_sensitivities", "ros2_steps"]

STAGE_INTEGRATORS = ("rk4", "ros2")
ROS2_GAMMA = 1.0 + 1.0 / np.sqrt(2.0)
"""``gamma`` of the two-stage Rosenbrock method ROS2 (Verwer, Spee, Blom & Hundsdorfer 1999):
L-stable, second order for any matrix ``W`` (a W-method)."""


def ros2_steps(f, x, u, Wi, h, substeps):
    """``substeps`` ROS2 steps of ``x' = f(x, u)`` with the fixed ``Wi = (I - gamma h J)^-1``:
    ``k1 = Wi f(x)``, ``k2 = Wi (f(x + h k1) - 2 k1)``, ``x + h (3 k1 + k2) / 2``."""
    for _ in range(substeps):
        k1 = ca.mtimes(Wi, f(x, u))
        k2 = ca.mtimes(Wi, f(x + h * k1, u) - 2 * k1)
        x = x + (1.5 * h) * k1 + (0.5 * h) * k2
    return x


def ros2_sensitivities(Jx, Ju, Wi, h, substeps):
    """``(A, B)`` of ROS2 substeps (fixed ``Wi``) applied to ``x' = Jx x + Ju u`` (batches
    ``(N, n, n)``, ``(N, n, m)``): the stage's sensitivities with the model's Jacobian frozen."""
    N, n, m = Ju.shape
    D = np.zeros((N, n, n + m))
    D[:, :, :n] = np.eye(n)
    Jua = np.zeros_like(D)
    Jua[:, :, n:] = Ju
    for _ in range(substeps):
        K1 = Wi @ (Jx @ D + Jua)
        K2 = Wi @ (Jx @ (D + h * K1) + Jua - 2.0 * K1)
        D = D + (1.5 * h) * K1 + (0.5 * h) * K2
    return D[:, :, :n], D[:, :, n:]


def rk4_polynomial(J, h, substeps):
    """``P(h J)^substeps`` for a batch ``J`` (..., n, n): RK4 applied to ``z' = J z``."""
    n = J.shape[-1]
    hJ = h * J
    eye = np.broadcast_to(np.eye(n), J.shape)
    P = eye + hJ / 4.0
    for c in (3.0, 2.0, 1.0):               # Horner: I + hJ (I + hJ/2 (I + hJ/3 (I + hJ/4)))
        P = eye + (hJ @ P) / c
    M = P
    for _ in range(substeps - 1):
        M = P @ M
    return M


def _rot(q):
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)),
        ca.horzcat(2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)),
        ca.horzcat(2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)))


def momentum_function(model):
    """CasADi function ``h(x)``: the design model's angular momentum in hub axes (N m s)."""
    fun = getattr(model, "body_momentum_function", None)
    if fun is not None:
        return fun
    inertia = getattr(model, "inertia", None)
    states = list(getattr(model, "state_labels", []))
    if inertia is not None and states[4:7] == ["wx", "wy", "wz"]:   # a rigid body: J w
        x = ca.SX.sym("x", model.nstates)
        return ca.Function("h_body", [x], [ca.mtimes(ca.DM(np.asarray(inertia, float)), x[4:7])])
    raise ParameterError(f"point = 'momentum' needs the design model's angular momentum: "
                         f"{getattr(model, 'name', type(model).__name__)!r} has neither "
                         "body_momentum_function nor a rigid inertia")


class StageProblem:
    """One stage of the re-pointing NLP, as CasADi SX functions (shared by the NMPC solvers).

    Attributes
    ----------
    f : casadi.Function
        ``f(x, u)``: the design model's right-hand side with the hub torques ``u`` as its only
        inputs (the others at their equilibrium values).
    residual : casadi.Function
        ``residual(x, u, a, wk)``: the weighted cost residuals of a stage ending in ``x`` after
        the torque ``u``, target axis ``a`` and stage multiplier ``wk``; the stage cost is
        ``0.5 |residual|^2`` = ``wk (q_pointing |axis - a|^2 + q_rate |w - w_eq|^2 + r |u|^2
        [+ q_alignment |h/|h| - s|^2])``, ``axis`` the hub spin axis ``R(q) s`` (``point =
        "hub"``) or the angular momentum's direction ``R(q) h/|h|`` (``"momentum"``).
    bounded : casadi.Function
        ``bounded(x, u)``: the bounded outputs; ``y_max`` their bounds, ``bounded_outputs`` their
        labels (``output_max`` and, with ``tip_deflection_max``, every ``tip*_w``).
    """

    def __init__(self, model, *, q_pointing, q_rate, r, output_max=None,
                 tip_deflection_max=None, point="hub", q_alignment=0.0):
        if point not in ("hub", "momentum"):
            raise ParameterError(f"point must be 'hub' or 'momentum', got {point!r}")
        if q_alignment and point != "momentum":
            raise ParameterError(f"q_alignment needs point = 'momentum', got {q_alignment!r}")
        for name, v in (("q_pointing", q_pointing), ("q_rate", q_rate), ("q_alignment", q_alignment)):
            if not v >= 0:
                raise ParameterError(f"{name} must be >= 0, got {v!r}")
        if not r > 0:
            raise ParameterError(f"r must be > 0, got {r!r}")
        self.notes = []
        nx = self.nx = model.nstates
        x_eq, u_eq = operating_point(model)
        self.x_eq = np.asarray(x_eq, float).reshape(-1)
        in_labels = list(model.input_labels)
        tcols = [in_labels.index(lab) for lab in HUB_TORQUES]
        xs, us = ca.SX.sym("x", nx), ca.SX.sym("u", 3)
        ufull = [float(v) for v in np.asarray(u_eq, float).reshape(-1)]
        ufull = ca.vertcat(*[us[tcols.index(i)] if i in tcols else ufull[i]
                             for i in range(len(in_labels))])
        self.f = ca.Function("f3", [xs, us], [model.f(xs, ufull)])
        out_labels = list(model.output_labels)
        y_eq = np.asarray(model.output(0.0, x_eq, u_eq), float).reshape(-1)
        w_eq = y_eq[[out_labels.index(w) for w in ("wx", "wy", "wz")]]
        s = w_eq / np.linalg.norm(w_eq)
        self.spin_axis = s
        yexp = model.h(xs, ufull)
        qv = yexp[[out_labels.index(q) for q in ("q0", "q1", "q2", "q3")]]
        wv = yexp[[out_labels.index(w) for w in ("wx", "wy", "wz")]]
        ast, wk = ca.SX.sym("a", 3), ca.SX.sym("wk")
        if point == "momentum":
            hb = momentum_function(model)(xs)
            hdir = hb / ca.norm_2(hb)
            axis = ca.mtimes(_rot(qv), hdir)
            self.pointing = "angular momentum"
        else:
            axis = ca.mtimes(_rot(qv), ca.DM(s))
            self.pointing = "hub spin axis"
        res = [ca.sqrt(2 * wk * q_pointing) * (axis - ast),
               ca.sqrt(2 * wk * q_rate) * (wv - ca.DM(w_eq)),
               ca.sqrt(2 * wk * r) * us]
        if q_alignment:
            res.append(ca.sqrt(2 * wk * q_alignment) * (hdir - ca.DM(s)))
        self.residual = ca.Function("nmpc_res", [xs, us, ast, wk], [ca.vertcat(*res)])
        bounds = dict(output_max or {})
        if tip_deflection_max is not None:
            tips = tip_labels(out_labels)
            if not tips:
                self.notes.append("tip_deflection_max: the design model has no tip outputs "
                                  "(tip*_w); the bound is not applied")
            for lab in tips:
                bounds[lab] = float(tip_deflection_max)
        for lab, v in bounds.items():
            if lab not in out_labels:
                raise ParameterError(f"output_max.{lab}: not an output of the design model "
                                     f"(outputs: {out_labels})")
            if not v > 0:
                raise ParameterError(f"output_max.{lab}: the bound must be > 0, got {v!r}")
        self.bounded_outputs = list(bounds)
        self.y_max = np.array([bounds[lab] for lab in bounds], float)
        yb = yexp[[out_labels.index(lab) for lab in bounds]] if bounds else ca.SX.zeros(0)
        self.bounded = ca.Function("nmpc_yb", [xs, us], [yb])
