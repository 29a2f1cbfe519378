"""Nutation dampers: transverse-rate feedback (the baseline) and LQR/LQG.

Both read the hub gyro (``wx, wy, wz``) and command hub torque.  The LQR is
designed with python-control's ``dlqr`` on the rate/flexible subsystem of
the design model linearized about its spinning relative equilibrium
(:func:`~sailctrl.control.linear.spin_linearization`): the attitude states
are marginally stable (the spin angle grows without bound) and nutation
damping does not need them, so they are left out of the design.  When the
gyro does not determine that subsystem's state (flexible states of a
reduced sail model) a Kalman filter (:mod:`.estimation`) estimates it: LQG.
"""

from __future__ import annotations

import control as ct
import numpy as np

from ..errors import ParameterError, direction, finite_number
from .base import HUB_TORQUES, Controller
from .estimation import design_kalman
from .linear import body_momentum, body_momentum_rows, spin_linearization

__all__ = ["RateFeedback", "LQRNutation"]


class RateFeedback(Controller):
    """Transverse-rate feedback ``u = -k (w - (w . s) s)``.

    Parameters
    ----------
    dt : float
        Sample time, s.
    gain : float
        ``k``, N m s/rad.
    spin_axis : array_like (3,), optional
        Body-frame spin axis ``s`` (default body z).

    Examples
    --------
    >>> c = RateFeedback(dt=1.0, gain=10.0)
    >>> c.step(0.0, [0.01, 0.0, 0.1])
    array([-0.1, -0. , -0. ])
    """

    output_labels = ("wx", "wy", "wz")
    input_labels = HUB_TORQUES

    def __init__(self, dt, gain, spin_axis=None):
        super().__init__(dt)
        self.gain = finite_number("gain", gain, minimum=0, strict=True)
        self.spin_axis = (np.array([0.0, 0.0, 1.0]) if spin_axis is None else
                          direction("spin_axis", spin_axis))

    def step(self, t, y):
        w = self._vec(y)
        s = self.spin_axis
        return -self.gain * (w - (w @ s) * s)

    def info(self):
        return {"controller": "rate_feedback", "gain": self.gain}


class LQRNutation(Controller):
    """Discrete LQR (LQG with a Kalman filter) on the rate/flexible subsystem.

    Build one with :meth:`design`.

    Attributes
    ----------
    K : ndarray
        State-feedback gain on ``dx_r`` (torque inputs only).
    lin : SpinLinearization
    kalman : KalmanFilter or None
    poles : ndarray
        Closed-loop discrete poles of the design model, ``eig(Ad - Bd K)``.
    reachable_poles, unreachable_poles : ndarray
        With ``decay_rate > 0``: the poles split into those of the loop the torques act on
        and the open-loop modes out of their reach that are slower than the prescribed
        decay (factored out).  With ``decay_rate = 0`` all poles are in ``reachable_poles``
        and nothing is searched for.
    decay_rate : float
        The prescribed degree of stability, 1/s.
    """

    output_labels = ("wx", "wy", "wz")
    input_labels = HUB_TORQUES

    def __init__(self, dt, lin, K, kalman=None, u_eq=None, torque_max=None):
        super().__init__(dt)
        self.torque_max = None if torque_max is None else float(torque_max)
        self.lin, self.K, self.kalman = lin, np.asarray(K, float), kalman
        self.u_eq = np.zeros(3) if u_eq is None else np.asarray(u_eq, float)
        self._Cw_inv = None
        if kalman is None:
            if lin.C_w.shape != (3, 3) or np.linalg.cond(lin.C_w) > 1e8:
                raise ParameterError("the gyro does not determine the rate subsystem's state: "
                                     "use estimator = 'kalman'")
            self._Cw_inv = np.linalg.inv(lin.C_w)
        self._u_prev = np.zeros(3)
        self.poles = self.reachable_poles = None
        self.decay_rate = 0.0
        self.unreachable_poles = np.zeros(0, complex)

    @classmethod
    def design(cls, model, dt, *, q_transverse=1.0, q_spin=1.0, q_states=1e-6, r=1.0,
               q_nutation=0.0, decay_rate=0.0, estimator="auto", rate_noise=1e-4,
               process_noise=1e-5, torque_max=None):
        """Design on ``model`` (any plant with hub-rate outputs and torque inputs).

        Parameters
        ----------
        model : control.NonlinearIOSystem
            The design model (rigid, reduced or full sail) at its spinning equilibrium.
        dt : float
            Sample time, s.
        q_transverse, q_spin : float
            Weights on the transverse and spin-axis hub-rate deviations, 1/(rad/s)^2.
        q_states : float
            A small weight on every state of the subsystem (keeps Q positive definite).
        r : float
            Weight on each torque, 1/(N m)^2.
        q_nutation : float
            Weight on the nutation angle, 1/rad^2: ``theta = |P dH| / |H|`` with ``dH``
            the deviation of the angular momentum in hub axes and ``P`` the projection
            off the spin axis (:func:`~sailctrl.control.linear.body_momentum_rows`).
            Weighting the hub rates alone lets the LQR stop the hub while the film
            still carries transverse momentum: on a flexible craft the nutation then
            stays.  Needs a design model with ``body_angular_momentum(x)``.
        decay_rate : float
            Prescribed degree of stability ``alpha``, 1/s (Anderson & Moore, *Optimal
            Control*, sec. 3.5): the LQR is solved for ``exp(alpha dt) (Ad, Bd)``, so every
            pole of the state-feedback loop on the design model the torques can move lies
            inside the circle of radius ``exp(-alpha dt)``: every such mode, the lightly
            damped film modes included, decays at least as ``exp(-alpha t)``.  Rate weights
            alone leave the film modes that the hub rates barely see at their open-loop
            damping.  Modes out of the torques' reach (PBH) that are slower than that keep
            their own decay; they are factored out of the Riccati equation (whose shifted
            version would have no solution) and reported (``unreachable_poles``; the LQR on
            the rest then drops their cross weights, the optimum of the shifted cost being
            infinite).  A bound the design cannot meet (e.g. a repeated mode only partly
            reachable) raises :class:`~sailctrl.errors.ParameterError`.  The Kalman filter
            (LQG) is designed as without it; ``info()`` reports its slowest pole.  0
            (default): plain LQR.
        estimator : {"auto", "kalman", "none"}
            ``"auto"``: a Kalman filter only when the gyro does not determine the state.
        rate_noise, process_noise : float
            Kalman-filter noise levels (see :func:`~sailctrl.control.estimation.design_kalman`).
        torque_max : float, optional
            The actuators' saturation, N m: commands are clipped to it here, so
            the Kalman filter predicts with the torque actually applied.
        """
        if estimator not in ("auto", "kalman", "none"):
            raise ParameterError(f"estimator must be 'auto', 'kalman' or 'none', got {estimator!r}")
        dt = finite_number("dt", dt, minimum=0, strict=True)
        r = finite_number("r", r, minimum=0, strict=True)
        for name, v in (("q_transverse", q_transverse), ("q_spin", q_spin),
                        ("q_states", q_states), ("q_nutation", q_nutation),
                        ("decay_rate", decay_rate), ("rate_noise", rate_noise),
                        ("process_noise", process_noise)):
            finite_number(name, v, minimum=0)
        if torque_max is not None:
            torque_max = finite_number("torque_max", torque_max, minimum=0, strict=True)
        if decay_rate * dt > 5.0:
            raise ParameterError(f"decay_rate * dt must be <= 5 (a pole radius of exp(-5) per "
                                 f"sample), got {decay_rate!r} * {dt!r}")
        lin = spin_linearization(model)
        tcols = [lin.input_labels.index(lab) for lab in HUB_TORQUES]
        Ad, Bd = lin.discretize(dt, part="rates")
        Bd = Bd[:, tcols]
        s = lin.spin_axis
        Qw = q_transverse * (np.eye(3) - np.outer(s, s)) + q_spin * np.outer(s, s)
        Q = lin.C_w.T @ Qw @ lin.C_w + q_states * np.eye(lin.nrest)
        if q_nutation > 0:
            C_H = body_momentum_rows(model, lin)
            H = np.linalg.norm(body_momentum(model, lin.x_eq))
            CP = (np.eye(3) - np.outer(s, s)) @ C_H / H
            Q = Q + q_nutation * CP.T @ CP
        Q = 0.5 * (Q + Q.T)
        a = float(np.exp(decay_rate * dt))
        try:
            K, E, unreachable = _shifted_dlqr(Ad, Bd, Q, r * np.eye(3), a)
        except (np.linalg.LinAlgError, ValueError, ct.ControlArgument) as exc:
            raise ParameterError(f"decay_rate = {decay_rate!r}: {exc}") from None
        E_all = np.linalg.eigvals(Ad - Bd @ K)
        determined = lin.C_w.shape == (3, 3) and np.linalg.cond(lin.C_w) < 1e8
        kf = None
        if estimator == "kalman" or (estimator == "auto" and not determined):
            kf = design_kalman(lin, dt, rate_noise=rate_noise, process_noise=process_noise)
            kf.B = kf.B[:, tcols]
            kf.D = kf.D[:, tcols]
        c = cls(dt, lin, K, kf, u_eq=lin.u_eq[tcols], torque_max=torque_max)
        c.poles = E_all
        c.reachable_poles, c.unreachable_poles = E, unreachable
        c.decay_rate = float(decay_rate)
        return c

    def reset(self, t0, y0):
        self._u_prev = self.u_eq.copy()
        if self.kalman is not None:
            self.kalman.reset()

    def step(self, t, y):
        dw = self._vec(y) - self.lin.w_eq
        if self.kalman is not None:
            dx = self.kalman.update(dw, self._u_prev - self.u_eq)
        else:
            dx = self._Cw_inv @ dw
        u = self.u_eq - self.K @ dx
        if self.torque_max is not None:
            u = np.clip(u, -self.torque_max, self.torque_max)
        if self.kalman is not None:
            self.kalman.predict(u - self.u_eq)
        self._u_prev = u
        return u

    def info(self):
        """Gain norm, slowest closed-loop poles (all; those the torques act on, as a decay
        rate in 1/s), the prescribed ``decay_rate``, the count of slower modes out of reach
        (``unreachable_slow_modes``, searched only with ``decay_rate > 0``) and the Kalman
        filter's slowest error pole."""
        poles = self.reachable_poles if self.reachable_poles is not None else self.poles
        kf = None
        if self.kalman is not None:
            ev = np.linalg.eigvals(self.kalman.A - self.kalman.L @ self.kalman.C)
            kf = float(np.abs(ev).max())
        return {"controller": "lqr" if self.kalman is None else "lqg",
                "gain_norm": float(np.linalg.norm(self.K, 2)),
                "closed_loop_poles_abs_max": float(np.abs(self.poles).max())
                if self.poles is not None else None,
                "decay_rate": self.decay_rate,
                "closed_loop_decay_rate_min": float(-np.log(np.abs(poles).max()) / self.dt)
                if poles is not None and np.size(poles) else None,
                "unreachable_slow_modes": int(self.unreachable_poles.size),
                "kalman_poles_abs_max": kf}


#: PBH test: a mode whose left eigenvector sees the inputs less than this (relative) is
#: taken as out of the torques' reach.
UNREACHABLE_TOL = 1e-8


def _shifted_dlqr(Ad, Bd, Q, R, a):
    """Discrete LQR for ``(a Ad, a Bd)``: closed-loop poles within radius ``1/a``.

    Modes the inputs cannot move (PBH: ``|w^T Bd| < UNREACHABLE_TOL |w| |Bd|`` for the
    left eigenvector ``w``) and that the shift would push out of the unit circle make the
    shifted Riccati equation unsolvable.  Those are factored out: with ``U`` an orthonormal
    basis of their left eigenvectors (a left-invariant subspace: ``U^T x`` evolves on its own)
    and ``C`` its orthogonal complement, the LQR is solved on ``(C^T Ad C, C^T Bd)`` and
    ``K = K_c C^T``; the closed loop's poles are then those of the reduced loop and the
    unreachable modes' own.  Returns ``(K, reachable_poles, unreachable_poles)``; raises
    ValueError when the reachable loop misses the radius (a repeated mode reached only in part
    escapes the eigenvector test, and the Riccati solver then returns a non-stabilizing gain).
    """
    none = np.zeros(0, complex)
    if a == 1.0:
        K, _, E = ct.dlqr(Ad, Bd, Q, R)
        return K, np.asarray(E), none
    ev, W = np.linalg.eig(Ad.T)
    seen = np.linalg.norm(W.conj().T @ Bd, axis=1) / np.linalg.norm(Bd)
    bad = (seen < UNREACHABLE_TOL * np.linalg.norm(W, axis=0)) & (a * np.abs(ev) >= 1.0 - 1e-12)
    if not bad.any():
        K, _, _ = ct.dlqr(a * Ad, a * Bd, Q, R)
        return _checked(K, np.linalg.eigvals(Ad - Bd @ K), none, a)
    Wu = W[:, bad]
    U, sv, _ = np.linalg.svd(np.hstack([Wu.real, Wu.imag]), full_matrices=True)
    k = int(np.sum(sv > 1e-10 * sv[0]))
    C = U[:, k:]
    Qc = C.T @ Q @ C
    Ac, Bc = C.T @ Ad @ C, C.T @ Bd
    Kc, _, _ = ct.dlqr(a * Ac, a * Bc, 0.5 * (Qc + Qc.T), R)
    return _checked(Kc @ C.T, np.linalg.eigvals(Ac - Bc @ Kc), ev[bad], a)


def _checked(K, E, unreachable, a):
    """``(K, E, unreachable)`` if the loop the torques act on meets the radius ``1/a``."""
    reach = float(np.abs(E).max()) if E.size else 0.0
    if reach > (1.0 + 1e-9) / a or not np.all(np.isfinite(K)):
        raise ValueError(f"the prescribed decay cannot be met: a closed-loop pole of radius "
                         f"{reach:.6g} > {1.0 / a:.6g} (a mode the inputs reach only in part, "
                         f"e.g. a repeated one?)")
    return K, E, unreachable
