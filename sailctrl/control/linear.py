"""Linearization of a spinning plant about its spinning relative equilibrium.

A spinning craft has no equilibrium in the usual sense: its attitude turns
at the spin rate forever.  Its *relative* equilibrium is one, in the frame
that spins with it, and the remaining states (body rates, flexible
coordinates in the hub frame) do not depend on the attitude when no external
torque acts (no solar pressure, no gravity gradient).  So the attitude
quaternion is replaced by a small attitude error ``phi`` (rad, 3 components,
in the frame spinning with the nominal body) with the linear kinematics::

    phi' = dw - w_eq x phi,      dw = C_w dx_r       (hub-rate deviation)

and the rest ``dx_r`` keeps the plant's own Jacobian.  The result is an LTI
model ``[phi, dx_r]`` valid along the whole spinning motion.  ``phi``'s
component along the spin axis (the spin angle) is marginally stable and
is never weighted by the controllers; the rate subsystem ``dx_r`` alone is
what the nutation controllers are designed on.

Attitude states are found as the plant's ``attitude_states`` attribute
(indices) or the state labels ``q0..q3``; a design model without attitude
states (a rate-only reduced model) is used as its rate subsystem directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from ..errors import ParameterError
from ..systems import is_symbolic, operating_point

__all__ = ["SpinLinearization", "spin_linearization", "skew", "rotvec_from_quat",
           "body_momentum", "body_momentum_rows"]

RATES = ("wx", "wy", "wz")
NONSMOOTH = ("nutation",)
"""Outputs not differentiable at the spinning equilibrium (the nutation angle is the opening of
a cone, a norm of the transverse angular momentum): their rows of ``C`` are zero."""


def skew(v):
    """``[v x]``: the cross-product matrix of a 3-vector."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotvec_from_quat(q):
    """Rotation vector (rad) of a unit quaternion (scalar first), shortest rotation."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    s = np.linalg.norm(q[1:])
    if s < 1e-12:
        return 2.0 * q[1:]
    return 2.0 * np.arctan2(s, q[0]) * q[1:] / s


def _jacobians(sys, x0, u0):
    if is_symbolic(sys):
        from ..systems import SymbolicSystem
        return SymbolicSystem.linearize_matrices(sys, x0, u0)
    n, m = len(x0), len(u0)
    f = lambda x, u: np.asarray(sys.dynamics(0.0, x, u), float).reshape(-1)  # noqa: E731
    h = lambda x, u: np.asarray(sys.output(0.0, x, u), float).reshape(-1)  # noqa: E731
    f0, h0 = f(x0, u0), h(x0, u0)
    A = np.zeros((n, n)); B = np.zeros((n, m))
    C = np.zeros((len(h0), n)); D = np.zeros((len(h0), m))
    for i in range(n):
        e = np.zeros(n); e[i] = 1e-6 * max(1.0, abs(x0[i]))
        A[:, i] = (f(x0 + e, u0) - f0) / e[i]; C[:, i] = (h(x0 + e, u0) - h0) / e[i]
    for j in range(m):
        e = np.zeros(m); e[j] = 1e-6
        B[:, j] = (f(x0, u0 + e) - f0) / e[j]; D[:, j] = (h(x0, u0 + e) - h0) / e[j]
    return A, B, C, D


@dataclass
class SpinLinearization:
    """LTI model ``[phi (3), dx_r]`` of a spinning plant (see the module docstring).

    Attributes
    ----------
    A, B : ndarray
        Continuous-time matrices of the augmented state ``[phi, dx_r]``.
    C, D : ndarray
        Outputs that do not depend on the attitude (rates, nutation, tips, ...)
        as deviations from ``y_eq``: ``y = y_eq + C [phi, dx_r] + D du``.
    output_labels, input_labels : list of str
        Labels of the rows of ``C`` and the columns of ``B``.
    y_eq, u_eq, w_eq : ndarray
        Outputs, inputs and hub rates at the relative equilibrium.
    spin_rate : float
        ``|w_eq|``, rad/s; ``spin_axis = w_eq / spin_rate`` (body frame).
    rest_states : ndarray of int
        Indices of the design model's non-attitude states (``dx_r``).
    x_eq : ndarray
        The design model's equilibrium state.
    notes : list of str
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    output_labels: list
    input_labels: list
    y_eq: np.ndarray
    u_eq: np.ndarray
    w_eq: np.ndarray
    spin_rate: float
    spin_axis: np.ndarray
    rest_states: np.ndarray
    x_eq: np.ndarray
    C_w: np.ndarray
    notes: list = field(default_factory=list)

    @property
    def nrest(self):
        return len(self.rest_states)

    @property
    def nstates(self):
        return 3 + self.nrest

    def rate_part(self):
        """``(A_r, B_r, C_r, D)``: the rate/flexible subsystem without the attitude error."""
        return self.A[3:, 3:], self.B[3:], self.C[:, 3:], self.D

    def output_rows(self, labels):
        """Row indices of ``labels`` in ``C`` (raises naming a missing label)."""
        missing = [lab for lab in labels if lab not in self.output_labels]
        if missing:
            raise ParameterError(f"outputs {missing} are not outputs of the design model; "
                                 f"it has {self.output_labels}")
        return [self.output_labels.index(lab) for lab in labels]

    def discretize(self, dt, part="full"):
        """Zero-order-hold ``(Ad, Bd)`` at sample time ``dt`` (``part="rates"``: rate subsystem)."""
        A, B = (self.A, self.B) if part == "full" else self.rate_part()[:2]
        n, m = B.shape
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = A, B
        E = sla.expm(M * float(dt))
        return E[:n, :n], E[:n, n:]

    def rest_deviation(self, x):
        """``dx_r`` of a design-model state ``x``."""
        x = np.asarray(x, dtype=float)
        return x[self.rest_states] - self.x_eq[self.rest_states]


def spin_linearization(sys, x_eq=None, u_eq=None, *, tol=1e-6, strict=True):
    """Linearize ``sys`` about its spinning relative equilibrium.

    Parameters
    ----------
    sys : control.NonlinearIOSystem
        A design model with outputs ``wx, wy, wz`` (hub body rates) and inputs
        including ``tx, ty, tz``; a :class:`~sailctrl.systems.SymbolicSystem` is
        differentiated exactly, anything else by finite differences.
    x_eq, u_eq : array_like, optional
        The relative equilibrium (default: the system's operating point).
    tol : float
        Relative size above which a dependence of the rest states on the
        attitude (or a non-zero rest-state derivative at ``x_eq``) is noted.
    strict : bool
        Raise :class:`~sailctrl.errors.ParameterError` when the rest states are
        not at rest at ``x_eq`` (``|f_rest(x_eq)|`` above 1e-6 of the state scale):
        the linearization would be about a point the plant leaves at once.

    Returns
    -------
    SpinLinearization

    Examples
    --------
    >>> import sailctrl
    >>> lin = spin_linearization(sailctrl.load_model("rigid_sail"))
    >>> lin.A.shape, round(lin.spin_rate, 4)
    ((6, 6), 0.1571)
    """
    own = getattr(sys, "spin_linearization", None)
    if callable(own) and x_eq is None and u_eq is None:
        return own()                  # a model that is its own linearization (linearized FE)
    xo, uo = operating_point(sys)
    x_eq = xo if x_eq is None else np.asarray(x_eq, dtype=float)
    u_eq = uo if u_eq is None else np.asarray(u_eq, dtype=float)
    labels_out = list(sys.output_labels)
    missing = [r for r in RATES if r not in labels_out]
    if missing:
        raise ParameterError(f"the design model must have hub-rate outputs {list(RATES)}; "
                             f"missing {missing} (outputs: {labels_out})")
    att = getattr(sys, "attitude_states", None)
    states = list(sys.state_labels)
    if att is None:
        att = [states.index(q) for q in ("q0", "q1", "q2", "q3")] \
            if all(q in states for q in ("q0", "q1", "q2", "q3")) else []
    att = list(att)
    rest = np.array([i for i in range(sys.nstates) if i not in att], dtype=int)
    notes = []
    fx = np.asarray(sys.dynamics(0.0, x_eq, u_eq), float).reshape(-1)
    if len(rest) and strict:
        w_scale = np.abs(fx[att]).max() if att else 1.0
        bad = np.abs(fx[rest]).max()
        if bad > 1e-6 * max(1.0, w_scale, np.abs(x_eq[rest]).max()):
            raise ParameterError(
                f"the design model is not at a relative equilibrium in its own coordinates "
                f"(|f(x_eq)| = {bad:.3g} outside the attitude states): an inertial-coordinate "
                f"finite-element plant? Design on a hub-frame model (design.model = "
                f"'reduced:<order>', 'rom:<dir>' or a rigid model)")
    A, B, C, D = _jacobians(sys, x_eq, u_eq)
    scale = max(1.0, np.abs(A).max())
    if att and np.abs(A[np.ix_(rest, att)]).max() > tol * scale:
        notes.append("the rate/flexible states depend on the attitude (external torques?): "
                     "that dependence is dropped")
    if len(rest) and np.abs(fx[rest]).max() > tol * scale:
        notes.append(f"x_eq is not a relative equilibrium: |f_rest(x_eq)| = "
                     f"{np.abs(fx[rest]).max():.3g}")
    y_eq = np.asarray(sys.output(0.0, x_eq, u_eq), float).reshape(-1)
    w_idx = [labels_out.index(r) for r in RATES]
    w_eq = y_eq[w_idx]
    omega = float(np.linalg.norm(w_eq))
    if omega == 0:
        raise ParameterError("the design model does not spin at its equilibrium (w_eq = 0)")
    C_w = C[np.ix_(w_idx, rest)]
    nr = len(rest)
    Aa = np.zeros((3 + nr, 3 + nr))
    Aa[:3, :3] = -skew(w_eq)
    Aa[:3, 3:] = C_w
    Aa[3:, 3:] = A[np.ix_(rest, rest)]
    Ba = np.vstack([np.zeros((3, B.shape[1])), B[rest]])
    # outputs independent of the attitude (not the quaternion outputs)
    keep = [i for i, lab in enumerate(labels_out) if lab not in ("q0", "q1", "q2", "q3")]
    Ca = np.hstack([np.zeros((len(keep), 3)), C[np.ix_(keep, rest)]])
    Ca[~np.isfinite(Ca)] = 0.0
    for i, lab in enumerate(keep):
        if labels_out[lab] in NONSMOOTH:
            Ca[i] = 0.0
    return SpinLinearization(Aa, Ba, Ca, D[keep], [labels_out[i] for i in keep],
                             list(sys.input_labels), y_eq[keep], u_eq, w_eq, omega,
                             w_eq / omega, rest, x_eq, C_w, notes)


def body_momentum(sys, x):
    """Angular momentum in hub axes of a design-model state (``sys.body_angular_momentum``)."""
    fun = getattr(sys, "body_angular_momentum", None)
    if fun is None:
        raise ParameterError(f"the design model {getattr(sys, 'name', sys)!r} has no "
                             "body_angular_momentum(x): q_nutation needs it (rigid and "
                             "reduced sail models have it)")
    return np.asarray(fun(np.asarray(x, dtype=float)), dtype=float).reshape(3)


def body_momentum_rows(sys, lin, rel=1e-6):
    """``C_H`` (3 x nrest): the hub-axes angular momentum's derivative along ``dx_r``.

    Central differences about ``lin.x_eq`` over the rest states (the hub-axes momentum
    does not depend on the attitude).
    """
    x0 = np.asarray(lin.x_eq, dtype=float)
    C = np.zeros((3, lin.nrest))
    for k, i in enumerate(lin.rest_states):
        e = rel * max(1.0, abs(x0[i]))
        xp, xm = x0.copy(), x0.copy()
        xp[i] += e
        xm[i] -= e
        C[:, k] = (body_momentum(sys, xp) - body_momentum(sys, xm)) / (2.0 * e)
    return C
