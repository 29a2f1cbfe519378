"""Linear MPC for spin-axis re-pointing: a QP solved by OSQP (sparse) or DAQP (condensed).

Prediction model: the LTI model ``[phi, dx_r]`` of
:func:`~sailctrl.control.linear.spin_linearization` discretized with a
zero-order hold.  At every sample the spinning reference frame is anchored at
the *measured* attitude (``phi_0 = 0``), so the linearization error is that of
the manoeuvre still to go, not of the whole trajectory.  In that frame the
inertial target axis ``a*`` appears as ``d_j = exp(-[w_eq x] j dt) R_k^T a*``
and the spin axis as ``s + phi x s``; the cost weighs the transverse pointing
error ``P_t (phi_j x s - d_j)``, the hub-rate deviation and the torque.

Sparse formulation (states and inputs are both decision variables)::

    z = [xi_1 .. xi_N, u_0 .. u_{N-1}, sigma_1 .. sigma_N]
    xi_{k+1} = Ad xi_k + Bd u_k                 (equalities; xi_0 in the bounds)
    -torque_max <= u_k <= torque_max            (hard)
    |y_eq + C_y xi_j| <= y_max + sigma_j        (output bounds, e.g. tip deflection)
    0 <= sigma_j <= sigma_max                   (sigma_max = inf: soft; 0: hard)

Only the bounds and the linear cost change from sample to sample, so the OSQP
workspace is set up once and warm-started with the shifted previous solution.
``qp_solver = "daqp"`` solves the same problem condensed (the states eliminated)
with DAQP's dual active-set method (:mod:`~sailctrl.control.qp_backends`).
A hard output bound that cannot be met (OSQP: primal infeasible) is relaxed
for that sample (``sigma_max = inf``), reported in :meth:`LinearMPC.info`, and
never stops the loop; a failed solve falls back on the previous plan, shifted.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.linalg as sla

from ..errors import (ControlWarning, ParameterError, direction, finite_number, positive_int,
                      positive_per_axis)
from ..plants.rigid import quat_to_matrix
from .base import HUB_SENSORS, HUB_TORQUES, Controller
from .estimation import design_kalman
from .linear import skew, spin_linearization
from .qp_backends import MPCProblem, make_qp

__all__ = ["LinearMPC", "quat_to_matrix_np", "tip_labels"]


def quat_to_matrix_np(q):
    """``R(q)`` (body -> inertial) of a quaternion, normalized first."""
    q = np.asarray(q, float)
    return quat_to_matrix(q / np.linalg.norm(q))


def tip_labels(labels):
    """Tip out-of-plane deflection outputs (``tip1_w`` ...) among ``labels``."""
    return [lab for lab in labels if lab.startswith("tip") and lab.endswith("_w")]


class LinearMPC(Controller):
    """Spin-axis re-pointing by linear MPC (OSQP).  Build one with :meth:`design`.

    Attributes
    ----------
    lin : SpinLinearization
    horizon : int
    bounded_outputs : list of str
        Outputs with a (soft or hard) bound.
    notes : list of str
        Design remarks (bounds not applicable to this model, ...).
    """

    output_labels = HUB_SENSORS
    input_labels = HUB_TORQUES

    @classmethod
    def design(cls, model, dt, *, horizon, target_axis, torque_max, q_pointing=1e3,
               q_rate=1e3, q_states=1e-6, r=1.0, terminal_weight=10.0,
               output_max=None, tip_deflection_max=None, soft=True, slack_weight=1e4,
               estimator="auto", rate_noise=1e-4, process_noise=1e-5, qp_solver="osqp",
               qp_settings=None, point="hub", q_alignment=0.0):
        """Design on ``model`` (any plant with hub attitude/rate outputs and torque inputs).

        Parameters
        ----------
        model : control.NonlinearIOSystem
            Design model (rigid, reduced or full) at its spinning relative equilibrium.
        dt : float
            Sample time, s.
        horizon : int
            Prediction steps ``N``.
        target_axis : array_like (3,)
            Desired spin-axis direction, inertial.
        torque_max : float or sequence of 3
            Hub torque bound per axis, N m (hard).
        q_pointing : float
            Weight on the transverse pointing error, 1/rad^2.
        q_rate : float
            Weight on the hub-rate deviation from the spin, 1/(rad/s)^2.
        q_states : float
            Small weight on every rate/flexible state.
        r : float
            Torque weight, 1/(N m)^2.
        terminal_weight : float
            Multiplier of the state weights at the last stage.
        output_max : dict, optional
            ``label -> bound`` on any linear output of the design model.
        tip_deflection_max : float, optional
            Bound on every ``tip*_w`` output, m (noted and ignored when there are none).
        soft : bool
            Output bounds as soft constraints (slack, the default) or hard ones.
        slack_weight : float
            Linear and quadratic weight of the slack (per unit of the output).
        estimator : {"auto", "kalman", "none"}
            Kalman filter of the rate/flexible states from the gyro; ``"auto"``
            uses one only when the gyro does not determine them.
        qp_solver : {"osqp", "daqp"}
            ``"osqp"``: the sparse QP by OSQP (the default); ``"daqp"``: the condensed
            QP (states eliminated) by DAQP's dual active-set method, the fast choice
            for a reduced model with lightly damped modes (see
            :mod:`~sailctrl.control.qp_backends`).  Both solve the same problem.
        qp_settings : dict, optional
            The chosen solver's own settings over the shipped ones.
        point : {"hub", "momentum"}
            What is pointed at ``target_axis``: the hub's spin axis (``phi x s``) or
            the craft's angular momentum (its hub-axes direction
            ``s_H + phi x s_H + P_t C_H dx_r / |H|``, from the model's
            ``body_angular_momentum``): a flexible sail follows its angular
            momentum, not the hub, which can swing against the film.
        q_alignment : float
            With ``point = "momentum"``: weight (1/rad^2) on the hub's spin axis being off
            the angular momentum, ``P_t C_H dx_r / |H|`` (the linearized nutation vector),
            so that the hub settles on the re-pointed momentum too.
        """
        lin = spin_linearization(model)
        momentum = None
        if point == "momentum":
            from .linear import body_momentum, body_momentum_rows
            momentum = (body_momentum(model, lin.x_eq), body_momentum_rows(model, lin))
        elif point != "hub":
            raise ParameterError(f"point must be 'hub' or 'momentum', got {point!r}")
        return cls(lin, dt, momentum=momentum, horizon=horizon, target_axis=target_axis, torque_max=torque_max,
                   q_pointing=q_pointing, q_rate=q_rate, q_states=q_states, r=r,
                   terminal_weight=terminal_weight, output_max=output_max,
                   tip_deflection_max=tip_deflection_max, soft=soft, slack_weight=slack_weight,
                   estimator=estimator, rate_noise=rate_noise, process_noise=process_noise,
                   qp_solver=qp_solver, qp_settings=qp_settings, q_alignment=q_alignment)

    def __init__(self, lin, dt, *, horizon, target_axis, torque_max, q_pointing=1e3,
                 q_rate=1e3, q_states=1e-6, r=1.0, terminal_weight=10.0, output_max=None,
                 tip_deflection_max=None, soft=True, slack_weight=1e4, estimator="auto",
                 rate_noise=1e-4, process_noise=1e-5, qp_solver="osqp", qp_settings=None,
                 momentum=None, q_alignment=0.0):
        super().__init__(dt)
        N = positive_int("horizon", horizon)
        self.target_axis = direction("target_axis", target_axis)
        self.torque_max = positive_per_axis("torque_max", torque_max)
        finite_number("r", r, minimum=0, strict=True)
        for name, v in (("q_pointing", q_pointing), ("q_rate", q_rate), ("q_states", q_states),
                        ("terminal_weight", terminal_weight), ("slack_weight", slack_weight),
                        ("q_alignment", q_alignment), ("rate_noise", rate_noise),
                        ("process_noise", process_noise)):
            finite_number(name, v, minimum=0)
        if tip_deflection_max is not None:
            finite_number("tip_deflection_max", tip_deflection_max, minimum=0, strict=True)
        self.lin, self.horizon, self.soft = lin, N, bool(soft)
        self.notes = list(lin.notes)
        tcols = [lin.input_labels.index(lab) for lab in HUB_TORQUES]
        Ad, Bd = lin.discretize(dt)
        Bd = Bd[:, tcols]
        self.Ad, self.Bd = Ad, Bd
        nx, m = Ad.shape[0], 3
        if momentum is None:
            s = lin.spin_axis
            Pt = np.eye(3) - np.outer(s, s)
            G = np.hstack([Pt @ -skew(s), np.zeros((3, nx - 3))])  # phi x s = -[s x] phi
            self.pointing = "hub spin axis"
            if q_alignment:
                raise ParameterError("q_alignment needs point = 'momentum' (it weighs the hub "
                                     f"axis against the angular momentum), got {q_alignment!r}")
            Gal = np.zeros((3, nx))
        else:
            # the angular momentum's direction in the (measured) reference frame
            h_eq, C_H = np.asarray(momentum[0], float), np.asarray(momentum[1], float)
            if C_H.shape != (3, nx - 3):
                raise ParameterError(f"momentum rows must have shape (3, {nx - 3}), got "
                                     f"{C_H.shape}")
            hn = float(np.linalg.norm(h_eq))
            s = h_eq / hn
            Pt = np.eye(3) - np.outer(s, s)
            G = np.hstack([Pt @ -skew(s), Pt @ C_H / hn])
            Gal = np.hstack([np.zeros((3, 3)), Pt @ C_H / hn])   # hub axis vs H direction
            self.pointing = "angular momentum"
        self._Pt = Pt
        Cw = np.hstack([np.zeros((3, 3)), lin.C_w])
        Qst = (q_pointing * G.T @ G + q_rate * Cw.T @ Cw + q_alignment * Gal.T @ Gal
               + q_states * np.diag([0.0] * 3 + [1.0] * (nx - 3)))
        self._G, self._qp = G, float(q_pointing)
        # bounded outputs
        bounds = dict(output_max or {})
        if tip_deflection_max is not None:
            tips = tip_labels(lin.output_labels)
            if not tips:
                self.notes.append("tip_deflection_max: the design model has no tip outputs "
                                  "(tip*_w); the bound is not applied")
            for lab in tips:
                bounds[lab] = float(tip_deflection_max)
        self.bounded_outputs = list(bounds)
        rows = lin.output_rows(self.bounded_outputs)
        Cy = lin.C[rows] if rows else np.zeros((0, nx))
        for lab, row in zip(self.bounded_outputs, Cy):
            if not np.any(row):
                raise ParameterError(f"output_max.{lab}: the output does not depend linearly on "
                                     f"the state at the equilibrium; it cannot be bounded here")
        ymax = np.array([bounds[lab] for lab in self.bounded_outputs], float)
        if np.any(ymax <= 0):
            raise ParameterError(f"output bounds must be > 0, got {bounds}")
        yeq = lin.y_eq[rows] if rows else np.zeros(0)
        wts = np.ones(N)
        wts[-1] = terminal_weight
        self._wts = wts
        prob = MPCProblem(Ad, Bd, Qst, wts, float(r), Cy, -ymax - yeq, ymax - yeq,
                          self.torque_max, float(slack_weight), self.soft)
        self.qp = make_qp(prob, qp_solver, qp_settings)
        self._nx, self._m, self._N = nx, m, N
        # rotation of the target into the spinning reference frame, one per stage
        self._E = [sla.expm(-skew(lin.w_eq) * dt * (j + 1)) for j in range(N)]
        determined = lin.C_w.shape == (3, 3) and np.linalg.cond(lin.C_w) < 1e8
        self.kalman = None
        if estimator == "kalman" or (estimator == "auto" and not determined):
            self.kalman = design_kalman(lin, dt, rate_noise=rate_noise,
                                        process_noise=process_noise)
            self.kalman.B, self.kalman.D = self.kalman.B[:, tcols], self.kalman.D[:, tcols]
        elif estimator not in ("auto", "none"):
            raise ParameterError(f"estimator must be 'auto', 'kalman' or 'none', got {estimator!r}")
        self._Cw_inv = None if self.kalman is not None else np.linalg.inv(lin.C_w)
        self.reset(0.0, None)

    # -- the loop -------------------------------------------------------------------------
    def reset(self, t0, y0):
        self._plan = None
        self.qp.reset()
        self.iterations = []
        self._u_prev = np.zeros(3)
        self.solve_times_ms = []
        self.statuses = {}
        self.relaxed = 0
        self.fallbacks = 0
        self.max_slack = 0.0
        if self.kalman is not None:
            self.kalman.reset()
        if y0 is None:                      # __init__'s reset: no reading yet
            return
        q = self._vec(y0)[:4]
        axis = quat_to_matrix_np(q / np.linalg.norm(q)) @ self.lin.spin_axis
        off = float(np.degrees(np.arccos(np.clip(axis @ self.target_axis, -1.0, 1.0))))
        if off > 90.0:
            warnings.warn(f"the target is {off:.1f} deg from the spin axis at the start; this "
                          f"MPC steers the error's sine (phi x s), which falls again past 90 deg "
                          f"and vanishes at 180 deg: it may stall - re-point in steps under "
                          f"90 deg, or use NonlinearMPC", ControlWarning, stacklevel=2)

    def _stage_targets(self, q):
        Rk = quat_to_matrix_np(q)
        d0 = Rk.T @ self.target_axis
        return [self._Pt @ (E @ d0) for E in self._E]

    def step(self, t, y):
        y = self._vec(y)
        q, w = y[:4], y[4:7]
        dw = w - self.lin.w_eq
        if self.kalman is not None:
            dxr = self.kalman.update(dw, self._u_prev)
        else:
            dxr = self._Cw_inv @ dw
        xi0 = np.concatenate([np.zeros(3), dxr])
        nx, m = self._nx, self._m
        # linear cost of the pointing error: -2 w_j qp G^T d_j
        qx = np.empty((self._N, nx))
        for j, d in enumerate(self._stage_targets(q)):
            qx[j] = -2.0 * self._wts[j] * self._qp * (self._G.T @ d)
        t_start = time.perf_counter()
        sol = self.qp.solve(self.Ad @ xi0, qx)
        self.solve_times_ms.append(1e3 * (time.perf_counter() - t_start))
        self.iterations.append(sol.iterations)
        self.statuses[sol.status] = self.statuses.get(sol.status, 0) + 1
        self.relaxed += int(sol.relaxed)
        if sol.u is not None:
            self._plan = sol.u
            self.max_slack = max(self.max_slack, sol.max_slack)
        else:
            self.fallbacks += 1
            self._plan = None if self._plan is None else np.vstack([self._plan[1:],
                                                                   self._plan[-1:]])
        u = np.zeros(m) if self._plan is None else self._plan[0].copy()
        u = np.clip(u, -self.torque_max, self.torque_max)
        if self.kalman is not None:
            self.kalman.predict(u)
        self._u_prev = u
        return u

    def info(self):
        st = np.asarray(self.solve_times_ms or [np.nan])
        return {"controller": "linear_mpc", "solver": self.qp.name, "horizon": self.horizon,
                "qp_iterations_median": float(np.median(self.iterations or [np.nan])),
                "solve_time_ms_median": float(np.median(st)),
                "solve_time_ms_max": float(np.max(st)),
                "solves": len(self.solve_times_ms), "statuses": dict(self.statuses),
                "relaxed_hard_bounds": self.relaxed, "fallbacks": self.fallbacks,
                "bounded_outputs": self.bounded_outputs, "max_slack": self.max_slack,
                "estimator": "kalman" if self.kalman is not None else "none",
                "pointing": self.pointing, "notes": self.notes}
