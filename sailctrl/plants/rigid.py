"""A rigid spinning spacecraft: the sail's hub and membrane frozen into one body.

States ``x = [q0, q1, q2, q3, wx, wy, wz]``: the unit Hamilton quaternion
(scalar first) of the rotation taking body coordinates to inertial ones
(``v_inertial = R(q) v_body``, the convention of the ``ikaros`` plant) and
the body rates (rad/s).  Inputs ``tx, ty, tz``: torque in body axes (N m).
Outputs ``q0..q3, wx, wy, wz, nutation`` with the labels of the sail plant
(the sail's tip and strain outputs have no rigid meaning and are absent).

Dynamics::

    q' = 1/2 q (x) [0, w] + k (1 - |q|^2) q      (kinematics; k keeps |q| = 1)
    J w' = -w x (J w) + tau                      (Euler, full inertia tensor J)

The norm term vanishes on the unit sphere, so exact solutions are those of
the plain kinematics; it only stops the integrator's round-off from
drifting off the sphere.

The *spin axis* ``spin_axis`` (body frame) is the major principal axis of
``J`` (products of inertia tilt it from body z by a fraction of a degree),
and ``nutation`` is the angle between it and the angular momentum ``J w``:
the angle whose kinetic-energy relation and decay physics.md section 9
describes.  ``x_eq`` is the spinning relative equilibrium (identity
attitude at t = 0, ``w = Omega * spin_axis``), ``u_eq = 0``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ParameterError, ShapeError
from ..modelfile import Field
from ..systems import SymbolicSystem

__all__ = ["SCHEMA", "RigidSpacecraft", "build", "quat_to_matrix", "quat_multiply"]

SCHEMA = {
    "kind": Field(str, choices=("rigid_spacecraft",), doc="model family"),
    "name": Field(str, default="rigid_spacecraft", doc="model name"),
    "description": Field(str, default="", doc="free text"),
    "inertia": {
        "Ixx": Field(float, positive=True, doc="moment of inertia about body x, kg m2"),
        "Iyy": Field(float, positive=True, doc="moment of inertia about body y, kg m2"),
        "Izz": Field(float, positive=True, doc="moment of inertia about body z (spin), kg m2"),
        "Ixy": Field(float, default=0.0, doc="product of inertia J_xy (the tensor entry, not its negative), kg m2"),
        "Ixz": Field(float, default=0.0, doc="product of inertia J_xz, kg m2"),
        "Iyz": Field(float, default=0.0, doc="product of inertia J_yz, kg m2"),
    },
    "spin": {
        "rate_rpm": Field(float, positive=True, default=1.5, doc="spin rate about the spin axis, rpm"),
    },
    "initial": {
        "nutation_deg": Field(float, default=0.0, nonnegative=True,
                              doc="nutation of initial_state() by default, deg"),
    },
    "integration": {
        "quaternion_stabilization": Field(float, default=0.1, nonnegative=True,
                                          doc="gain k of the quaternion-norm term, 1/s"),
        "dt_hint": Field(float, default=0.5, positive=True, doc="default simulation step, s"),
    },
}


def quat_multiply(p, q):
    """Hamilton product ``p (x) q`` (scalar first) of CasADi or numpy 4-vectors."""
    p0, pv = p[0], p[1:4]
    q0, qv = q[0], q[1:4]
    if isinstance(p, np.ndarray) and isinstance(q, np.ndarray):
        return np.concatenate([[p0 * q0 - pv @ qv], p0 * qv + q0 * pv + np.cross(pv, qv)])
    return ca.vertcat(p0 * q0 - ca.dot(pv, qv), p0 * qv + q0 * pv + ca.cross(pv, qv))


def quat_to_matrix(q):
    """Rotation matrix ``R(q)`` (body -> inertial) of a unit quaternion, numpy or CasADi."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    rows = [[1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
            [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)],
            [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)]]
    if isinstance(q, np.ndarray):
        return np.array(rows, dtype=float)
    return ca.vertcat(*[ca.horzcat(*r) for r in rows])


def inertia_matrix(Ixx, Iyy, Izz, Ixy=0.0, Ixz=0.0, Iyz=0.0):
    """The inertia tensor ``J`` (symmetric, positive definite; raises otherwise)."""
    J = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]], dtype=float)
    ev = np.linalg.eigvalsh(J)
    if ev.min() <= 0:
        raise ParameterError(f"inertia: the tensor is not positive definite (eigenvalues {ev})")
    srt = np.sort(ev)
    if srt[0] + srt[1] < srt[2] * (1 - 1e-12):
        raise ParameterError(f"inertia: principal moments {srt} violate the triangle inequality")
    return J


class RigidSpacecraft(SymbolicSystem):
    """A rigid spacecraft spinning about its major axis (see the module docstring).

    Parameters
    ----------
    inertia : array_like (3, 3)
        Inertia tensor in body axes, kg m2 (products of inertia allowed).
    spin_rate : float
        Spin rate Omega about the major principal axis, rad/s.
    stabilization : float
        Gain of the quaternion-norm term, 1/s.

    Attributes
    ----------
    inertia, spin_rate, spin_axis (body-frame unit vector), x_eq, u_eq

    Examples
    --------
    >>> import numpy as np
    >>> sc = RigidSpacecraft(np.diag([400.0, 400.0, 750.0]), 0.1)
    >>> x0 = sc.initial_state(nutation_deg=5.0)
    >>> round(float(np.degrees(sc.output(0, x0, np.zeros(3))[7])), 6)
    5.0
    """

    def __init__(self, inertia, spin_rate, *, stabilization=0.1, name="rigid_sail",
                 dt_hint=0.5, config=None):
        J = np.asarray(inertia, dtype=float)
        ev, evec = np.linalg.eigh(J)
        s = evec[:, int(np.argmax(ev))]
        s = s if s[2] >= 0 else -s
        self.inertia = J
        self.spin_rate = float(spin_rate)
        self.spin_axis = s
        self.principal_moments = ev
        self._k = float(stabilization)
        x = ca.SX.sym("x", 7)
        u = ca.SX.sym("u", 3)
        q, w = x[0:4], x[4:7]
        Jd = ca.DM(J)
        H = ca.mtimes(Jd, w)
        qdot = 0.5 * quat_multiply(q, ca.vertcat(0, w)) + self._k * (1 - ca.sumsqr(q)) * q
        wdot = ca.solve(Jd, -ca.cross(w, H) + u)
        sd = ca.DM(s)
        # sqrt(. + 1e-30): finite derivative at zero nutation (the cone's tip), error 1e-15 rad
        sin_part = ca.sqrt(ca.sumsqr(ca.cross(sd, H)) + 1e-30)
        nut = ca.atan2(sin_part, ca.dot(sd, H))
        y = ca.vertcat(q, w, nut)
        x_eq = np.concatenate([[1.0, 0.0, 0.0, 0.0], self.spin_rate * s])
        super().__init__(x, u, ca.vertcat(qdot, wdot), y,
                         states=["q0", "q1", "q2", "q3", "wx", "wy", "wz"],
                         inputs=["tx", "ty", "tz"],
                         outputs=["q0", "q1", "q2", "q3", "wx", "wy", "wz", "nutation"],
                         name=name, x_eq=x_eq, u_eq=np.zeros(3), dt_hint=dt_hint,
                         meta={"config": config or {}})

    # -- physics --------------------------------------------------------------------
    def _rows(self, x):
        x = np.asarray(x, dtype=float)
        return x[None, :] if x.ndim == 1 else x, x.ndim == 1

    def energy(self, x):
        """Rotational kinetic energy ``w.J w / 2`` (J) of a state or rows of states."""
        X, single = self._rows(x)
        W = X[:, 4:7]
        T = 0.5 * np.einsum("ij,jk,ik->i", W, self.inertia, W)
        return float(T[0]) if single else T

    def angular_momentum(self, x):
        """Angular momentum in inertial axes ``R(q) J w`` (N m s), per state row."""
        X, single = self._rows(x)
        out = np.array([quat_to_matrix(r[:4] / np.linalg.norm(r[:4])) @ (self.inertia @ r[4:7])
                        for r in X])
        return out[0] if single else out

    def body_angular_momentum(self, x):
        """Angular momentum in body axes ``J w`` (N m s) of one state."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.nstates,):
            raise ShapeError(f"x must be one state of shape ({self.nstates},), got {x.shape}")
        return self.inertia @ x[4:7]

    def spin_axis_inertial(self, x):
        """The spin axis ``R(q) s`` in inertial axes, per state row."""
        X, single = self._rows(x)
        out = np.array([quat_to_matrix(r[:4] / np.linalg.norm(r[:4])) @ self.spin_axis for r in X])
        return out[0] if single else out

    def nutation_frequency(self):
        """Body-frame nutation frequency ``(I_s/I_t - 1) Omega`` (rad/s), I_t the mean transverse moment."""
        ev = np.sort(self.principal_moments)
        It = np.sqrt(ev[0] * ev[1])
        return (ev[2] / It - 1.0) * self.spin_rate

    def initial_state(self, nutation_deg=None):
        """The spinning equilibrium with a nutation of ``nutation_deg`` (deg).

        Attitude identity; the angular momentum is tilted from the spin axis
        ``s`` by the nutation angle towards the minor principal axis, with its
        body rates chosen so that ``w . s = Omega``.
        """
        if nutation_deg is None:
            nutation_deg = self.meta.get("config", {}).get("initial", {}).get("nutation_deg", 0.0)
        th = np.radians(float(nutation_deg))
        if not (0 <= th < np.pi / 2):
            raise ParameterError(f"nutation_deg must be in [0, 90), got {nutation_deg!r}")
        ev, evec = np.linalg.eigh(self.inertia)
        e1 = evec[:, int(np.argmin(ev))]
        e1 = e1 - (e1 @ self.spin_axis) * self.spin_axis
        e1 /= np.linalg.norm(e1)
        h_dir = np.cos(th) * self.spin_axis + np.sin(th) * e1
        w_dir = np.linalg.solve(self.inertia, h_dir)
        w = self.spin_rate * w_dir / (w_dir @ self.spin_axis)
        return np.concatenate([[1.0, 0.0, 0.0, 0.0], w])

    def __getstate__(self):
        return {"J": self.inertia, "spin": self.spin_rate, "k": self._k, "name": self.name,
                "dt_hint": self.dt_hint, "config": self.meta.get("config")}

    def __setstate__(self, st):
        RigidSpacecraft.__init__(self, st["J"], st["spin"], stabilization=st["k"],
                                 name=st["name"], dt_hint=st["dt_hint"], config=st["config"])


def build(config, source=""):
    """Build a :class:`RigidSpacecraft` from a validated model-file dictionary."""
    i = config["inertia"]
    try:
        J = inertia_matrix(i["Ixx"], i["Iyy"], i["Izz"], i["Ixy"], i["Ixz"], i["Iyz"])
    except ParameterError as exc:
        from ..errors import ModelFileError
        raise ModelFileError(f"{source}: {exc}") from None
    return RigidSpacecraft(J, config["spin"]["rate_rpm"] * 2 * np.pi / 60.0,
                           stabilization=config["integration"]["quaternion_stabilization"],
                           name=config["name"], dt_hint=config["integration"]["dt_hint"],
                           config=config)
