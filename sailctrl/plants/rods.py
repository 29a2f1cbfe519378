"""A planar chain of uniform rigid rods joined by torsional springs and dampers.

The seed's nonlinear mechanical benchmark (Yamazaki & Miyazaki 2010, Sec.
4.1.3; Lall, Marsden & Glavaski 2002): ``count`` rods of mass ``m`` and
length ``l``, the lowest pinned to ground, every joint (the ground pin
included) a torsional spring ``k`` and damper ``c``; no gravity.  The input
is a torque at the ground pin, the output the horizontal displacement of
the free end from the vertical axis.

States are the absolute rod angles from the vertical and their rates,
``x = [theta_1..theta_N, dtheta_1..dtheta_N]`` (rad, rad/s), with
``coordinates = "absolute"`` (the default: the coordinates of Lall et al.,
whose empirical Hankel values match the seed's table), or the relative
joint angles ``phi_i = theta_i - theta_{i-1}`` with ``coordinates =
"relative"``.  The springs act on the joint angles either way.  The
upright equilibrium is ``x = 0``.  Empirical gramians of a nonlinear
system depend on the coordinates (for a linear system they would not).

The equations of motion are derived from the Lagrangian by CasADi
(mass matrix = Hessian of the kinetic energy in the rates), so the model
is symbolic: it is evaluated numerically, reduced and exported to C from
the same expressions.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..modelfile import Field
from ..systems import SymbolicSystem

SCHEMA = {
    "kind": Field(str, choices=("rods",), doc="model family"),
    "name": Field(str, default="rods", doc="model name"),
    "description": Field(str, default="", doc="free text"),
    "rods": {
        "count": Field(int, default=5, minimum=1, doc="number of rods"),
        "mass": Field(float, default=1.0, positive=True, doc="mass of each rod, kg"),
        "length": Field(float, default=1.0, positive=True, doc="length of each rod, m"),
        "spring": Field(float, default=3.0, positive=True, doc="joint spring, N m/rad"),
        "damping": Field(float, default=0.5, nonnegative=True, doc="joint damper, N m s/rad"),
        "coordinates": Field(str, default="absolute", choices=("absolute", "relative"),
                             doc="state angles: from the vertical or joint-relative"),
    },
    "reduction": {
        "t_final": Field(float, default=400.0, positive=True, doc="gramian horizon, s"),
        "dt": Field(float, default=0.05, positive=True, doc="gramian sample step, s"),
        "magnitudes": Field(list, default=[0.4], positive=True, doc="perturbation magnitudes"),
        "rotations": Field(str, default="pm", choices=("pm", "p"), doc="rotation set"),
        "order": Field(int, default=2, minimum=1, doc="default reduced order"),
        "compare_orders": Field(list, default=[2, 4, 6], minimum=1,
                                doc="orders compared in the impulse-response plot"),
    },
    "reference": {
        "hankel": Field(list, default=[], positive=True,
                        doc="published normalized Hankel values, for comparison plots"),
        "source": Field(str, default="", doc="where the reference values come from"),
    },
    "impulse": {
        "time": Field(float, default=200.0, nonnegative=True, doc="impulse time in plots, s"),
        "magnitude": Field(float, default=0.4, positive=True, doc="impulse, N m s"),
        "t_start": Field(float, default=100.0, nonnegative=True, doc="plot window start, s"),
        "t_end": Field(float, default=500.0, positive=True, doc="plot window end, s"),
    },
}


def ldl_solve(M, b):
    """Solve ``M x = b`` for a symmetric positive definite SX matrix (LDL^T, no pivoting)."""
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d = d - L[j][k] ** 2 * D[k]
        D[j] = d
        for i in range(j + 1, n):
            acc = M[i, j]
            for k in range(j):
                acc = acc - L[i][k] * L[j][k] * D[k]
            L[i][j] = acc / d
    y = []
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc = acc - L[i][k] * y[k]
        y.append(acc)
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i] / D[i]
        for k in range(i + 1, n):
            acc = acc - L[k][i] * x[k]
        x[i] = acc
    return ca.vertcat(*x)


def _closed_form_absolute(count, mass, length, spring, damping):
    """Equations of motion in absolute angles, written out (the same Lagrangian).

    ``M_ij = m l^2 mu_ij cos(th_i - th_j)`` with ``mu_ii = N - i - 1 + 1/3`` and
    ``mu_ij = N - max(i, j) - 1 + 1/2`` (0-based), and
    ``sum_j M_ij th_j'' + m l^2 sum_j mu_ij sin(th_i - th_j) th_j'^2 = Q_i``.
    """
    n = count
    th = ca.SX.sym("theta", n)
    dth = ca.SX.sym("dtheta", n)
    tau = ca.SX.sym("tau", 1)
    ml2 = mass * length**2
    mu = np.array([[(n - max(i, j) - 1) + (1.0 / 3.0 if i == j else 0.5) for j in range(n)]
                   for i in range(n)])
    # one sine and cosine per rod; differences by the addition theorems
    s, c = ca.sin(th), ca.cos(th)
    M = ca.SX(n, n)
    cor = []
    for i in range(n):
        ci = 0
        for j in range(n):
            if i == j:
                M[i, i] = ml2 * mu[i, i]
                continue
            M[i, j] = ml2 * mu[i, j] * (c[i] * c[j] + s[i] * s[j])
            ci = ci + ml2 * mu[i, j] * (s[i] * c[j] - c[i] * s[j]) * dth[j] ** 2
        cor.append(ci)
    joint = ca.vertcat(th[0], th[1:] - th[:-1])
    djoint = ca.vertcat(dth[0], dth[1:] - dth[:-1])
    # generalized forces of the joint springs/dampers: -(k phi_i - k phi_{i+1})
    sj = spring * joint + damping * djoint
    Q = -(sj - ca.vertcat(sj[1:], 0)) + ca.vertcat(tau, ca.SX.zeros(n - 1))
    ddth = ldl_solve(M, Q - ca.vertcat(*cor))
    T = 0.5 * ca.dot(dth, ca.mtimes(M, dth))
    V = 0.5 * spring * ca.sumsqr(joint)
    return (ca.vertcat(th, dth), tau, ca.vertcat(dth, ddth), length * ca.sum1(s), T + V)


def rod_chain_expressions(count, mass, length, spring, damping, coordinates="absolute",
                          closed_form=True):
    """Return ``(x, u, xdot, y, energy)`` CasADi SX expressions of the chain.

    ``phi``/``dphi`` below are the generalized coordinates: absolute angles
    (``coordinates="absolute"``) or joint angles (``"relative"``).  In
    absolute angles the equations are written out (``closed_form``, fewer
    operations, tested equal to the Lagrangian derivation); otherwise CasADi
    derives them from the Lagrangian.
    """
    if coordinates == "absolute" and closed_form:
        return _closed_form_absolute(count, mass, length, spring, damping)
    n = count
    phi = ca.SX.sym("theta" if coordinates == "absolute" else "phi", n)
    dphi = ca.SX.sym("dtheta" if coordinates == "absolute" else "dphi", n)
    tau = ca.SX.sym("tau", 1)
    L = np.eye(n) if coordinates == "absolute" else np.tril(np.ones((n, n)))
    theta = ca.mtimes(ca.DM(L), phi)
    dtheta = ca.mtimes(ca.DM(L), dphi)
    # joint angles and rates (ground pin first)
    D = np.linalg.inv(np.tril(np.ones((n, n))))
    joint = ca.mtimes(ca.DM(D), theta)
    djoint = ca.mtimes(ca.DM(D), dtheta)
    # kinetic energy of uniform rods: centre velocity + rotation about the centre
    T = 0
    base_vx, base_vy = 0, 0
    for i in range(n):
        cx = base_vx + 0.5 * length * ca.cos(theta[i]) * dtheta[i]
        cy = base_vy - 0.5 * length * ca.sin(theta[i]) * dtheta[i]
        T += 0.5 * mass * (cx**2 + cy**2) + 0.5 * (mass * length**2 / 12.0) * dtheta[i] ** 2
        base_vx += length * ca.cos(theta[i]) * dtheta[i]
        base_vy -= length * ca.sin(theta[i]) * dtheta[i]
    V = 0.5 * spring * ca.sumsqr(joint)
    M = ca.hessian(T, dphi)[0]
    # Lagrange: M ddphi + (d/dphi (dT/ddphi)) dphi - dT/dphi = Q
    p = ca.gradient(T, dphi)
    coriolis = ca.mtimes(ca.jacobian(p, phi), dphi) - ca.gradient(T, phi)
    # Rayleigh dissipation 0.5 c |djoint|^2; the input torque acts at the ground pin,
    # whose angle is theta_1 = phi_1 in both coordinate sets
    R = 0.5 * damping * ca.sumsqr(djoint)
    Q = -ca.gradient(V, phi) - ca.gradient(R, dphi) + ca.vertcat(tau, ca.SX.zeros(n - 1))
    ddphi = ldl_solve(M, Q - coriolis)
    x = ca.vertcat(phi, dphi)
    xdot = ca.vertcat(dphi, ddphi)
    y = length * ca.sum1(ca.sin(theta))
    return x, tau, xdot, y, T + V


class RodChain(SymbolicSystem):
    """The rod chain as a python-control system (see module docstring).

    Extra methods: :meth:`energy` (kinetic + spring energy, J).
    """

    def __init__(self, count=5, mass=1.0, length=1.0, spring=3.0, damping=0.5,
                 coordinates="absolute", name="rods5", config=None):
        x, u, xdot, y, energy = rod_chain_expressions(count, mass, length, spring, damping,
                                                      coordinates)
        a = "theta" if coordinates == "absolute" else "phi"
        states = [f"{a}{i + 1}" for i in range(count)] + [f"d{a}{i + 1}" for i in range(count)]
        super().__init__(x, u, xdot, y, states=states, inputs=["tau"], outputs=["tip_x"],
                         name=name, dt_hint=0.05, meta={"config": config or {}})
        self._energy = ca.Function("energy", [x], [energy])
        self.params_rods = dict(count=count, mass=mass, length=length, spring=spring,
                                damping=damping, coordinates=coordinates)

    def energy(self, x):
        """Kinetic plus spring energy (J) of state ``x`` (or rows of states)."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            return float(self._energy(x))
        return np.asarray(self._energy.map(x.shape[0])(x.T)).reshape(-1)

    def __getstate__(self):
        return {"params": self.params_rods, "name": self.name, "config": self.meta.get("config")}

    def __setstate__(self, state):
        RodChain.__init__(self, **state["params"], name=state["name"], config=state["config"])


def build(config, source=""):
    """Build a :class:`RodChain` from a validated model-file dictionary."""
    r = config["rods"]
    return RodChain(r["count"], r["mass"], r["length"], r["spring"], r["damping"],
                    r["coordinates"], name=config["name"], config=config)
