"""State estimation from hub measurements: a steady-state discrete Kalman filter.

The filter is designed with python-control's ``dlqe`` on a linear
discrete-time model (normally the rate/flexible subsystem of
:func:`~sailctrl.control.linear.spin_linearization`, discretized at the
controller's sample time) and runs in predictor-corrector form::

    correct:  x_hat = x_pred + M (y - C x_pred - D u_prev)    M = P C' (C P C' + R)^-1
    predict:  x_pred' = A x_hat + B u

so the estimate uses the current measurement (no one-sample lag).
"""

from __future__ import annotations

import control as ct
import numpy as np

from ..errors import ParameterError

__all__ = ["KalmanFilter", "design_kalman", "DesignStateObserver"]


class KalmanFilter:
    """Steady-state discrete Kalman filter for ``x' = A x + B u + G w``, ``y = C x + D u + v``.

    Parameters
    ----------
    A, B, C, D : array_like
        Discrete-time model (deviation coordinates).
    Qn : array_like
        Process-noise covariance (of ``w``; ``G`` defaults to the identity).
    Rn : array_like
        Measurement-noise covariance.
    G : array_like, optional

    Attributes
    ----------
    L : ndarray
        python-control's predictor gain (``ct.dlqe``).
    M : ndarray
        Filter (measurement-update) gain.
    P : ndarray
        Steady-state prediction error covariance.
    x : ndarray
        The current estimate (after :meth:`update`).

    Examples
    --------
    >>> import numpy as np
    >>> kf = KalmanFilter([[1.0]], [[1.0]], [[1.0]], [[0.0]], [[1e-4]], [[1e-2]])
    >>> kf.reset([0.0]); x = kf.update([1.0], [0.0]); bool(0 < x[0] < 1)
    True
    """

    def __init__(self, A, B, C, D, Qn, Rn, G=None):
        self.A, self.B, self.C, self.D = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C, D))
        n = self.A.shape[0]
        G = np.eye(n) if G is None else np.atleast_2d(np.asarray(G, float))
        Qn, Rn = np.atleast_2d(np.asarray(Qn, float)), np.atleast_2d(np.asarray(Rn, float))
        try:
            L, P, _ = ct.dlqe(self.A, G, self.C, Qn, Rn)
        except Exception as exc:  # noqa: BLE001 - report as a parameter problem
            raise ParameterError(f"Kalman filter design failed (is the model detectable from "
                                 f"the measurements?): {exc}") from None
        self.L, self.P = np.asarray(L), np.asarray(P)
        S = self.C @ self.P @ self.C.T + Rn
        self.M = self.P @ self.C.T @ np.linalg.inv(S)
        self.x_pred = np.zeros(n)
        self.x = np.zeros(n)

    @property
    def nstates(self):
        return self.A.shape[0]

    def reset(self, x0=None):
        """Start from the estimate ``x0`` (default zero deviation)."""
        self.x_pred = np.zeros(self.nstates) if x0 is None else np.asarray(x0, float).copy()
        self.x = self.x_pred.copy()

    def update(self, y, u_prev):
        """Correct with the measurement ``y`` (taken while ``u_prev`` was held); return ``x_hat``."""
        y = np.asarray(y, float).reshape(-1)
        u_prev = np.asarray(u_prev, float).reshape(-1)
        innov = y - self.C @ self.x_pred - self.D @ u_prev
        self.x = self.x_pred + self.M @ innov
        return self.x.copy()

    def predict(self, u):
        """Propagate the estimate over one sample with the command ``u``."""
        self.x_pred = self.A @ self.x + self.B @ np.asarray(u, float).reshape(-1)
        return self.x_pred.copy()


def design_kalman(lin, dt, *, measured=("wx", "wy", "wz"), rate_noise=1e-4,
                  process_noise=1e-5, part="rates"):
    """A :class:`KalmanFilter` on a :class:`~sailctrl.control.linear.SpinLinearization`.

    Parameters
    ----------
    lin : SpinLinearization
    dt : float
        Sample time, s.
    measured : sequence of str
        Outputs measured (hub gyro rates by default).
    rate_noise : float
        Measurement noise standard deviation, in the measured outputs' unit.
    process_noise : float
        Process-noise standard deviation per state per sample (unmodelled
        torques, model error), in the state's unit.
    part : {"rates", "full"}
        The rate/flexible subsystem (default) or the attitude-augmented model.

    Returns
    -------
    KalmanFilter
    """
    if rate_noise <= 0 or process_noise <= 0:
        raise ParameterError("rate_noise and process_noise must be > 0")
    Ad, Bd = lin.discretize(dt, part=part)
    rows = lin.output_rows(measured)
    C = lin.C[rows] if part == "full" else lin.C[rows][:, 3:]
    D = lin.D[rows]
    n = Ad.shape[0]
    return KalmanFilter(Ad, Bd, C, D, process_noise**2 * np.eye(n),
                        rate_noise**2 * np.eye(len(rows)))


class DesignStateObserver:
    """The full design-model state from hub sensors, for controllers that plan on the model.

    When every state of the design model is a hub sensor channel (the rigid model) the state is
    read from the sensors.  Otherwise (a hub-frame reduced sail model: quaternion, rates,
    flexible coordinates) the quaternion comes from the star tracker and the rest from a
    :class:`KalmanFilter` on the gyro rates (the linear filter of the rate subsystem of
    :func:`~sailctrl.control.linear.spin_linearization`, torque inputs only).

    Parameters
    ----------
    model : design model (states labelled; quaternion ``q0..q3`` when not all are sensors)
    dt : float
        Sample time, s.
    sensors : sequence of str
        The sensor channels, in the order of the readings.
    torques : sequence of str
        The model's torque inputs the controller commands.
    x_eq : array_like
        The model's equilibrium state (the filter's deviations are about it).
    rate_noise, process_noise : float
        See :func:`design_kalman`.
    """

    def __init__(self, model, dt, sensors, torques, x_eq, *, rate_noise=1e-4,
                 process_noise=1e-5):
        states = list(model.state_labels)
        self.sensors = list(sensors)
        self.x_eq = np.asarray(x_eq, float).reshape(-1)
        self.kalman = None
        if set(states) <= set(self.sensors):
            self._sensor_idx = [self.sensors.index(s) for s in states]
            return
        if not all(q in states for q in ("q0", "q1", "q2", "q3")):
            raise ParameterError(
                f"the design model's attitude states must be labelled q0..q3 when not every "
                f"state is measured (states: {states[:8]}{'...' if len(states) > 8 else ''})")
        from .linear import spin_linearization
        lin = spin_linearization(model)
        kf = design_kalman(lin, dt, rate_noise=rate_noise, process_noise=process_noise)
        tc = [lin.input_labels.index(lab) for lab in torques]
        kf.B, kf.D = kf.B[:, tc], kf.D[:, tc]
        self.kalman, self._lin = kf, lin
        self._att_idx = [states.index(q) for q in ("q0", "q1", "q2", "q3")]
        self._q_idx = [self.sensors.index(q) for q in ("q0", "q1", "q2", "q3")]
        self._w_idx = [self.sensors.index(w) for w in ("wx", "wy", "wz")]
        self._u_prev = np.zeros(len(tc))

    def reset(self):
        if self.kalman is not None:
            self.kalman.reset()
            self._u_prev[:] = 0.0

    def state(self, y):
        """The design-model state for the sensor reading ``y``."""
        y = np.asarray(y, float).reshape(-1)
        if self.kalman is None:
            return y[self._sensor_idx]
        dxr = self.kalman.update(y[self._w_idx] - self._lin.w_eq, self._u_prev)
        x = self.x_eq.copy()
        x[self._lin.rest_states] += dxr
        x[self._att_idx] = y[self._q_idx]
        return x

    def predict(self, u):
        """Propagate over one sample with the command ``u`` (the torques)."""
        if self.kalman is not None:
            self.kalman.predict(u)
            self._u_prev = np.asarray(u, float).reshape(-1).copy()
