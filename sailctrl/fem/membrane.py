"""Constant-strain membrane triangles: plane-stress St Venant-Kirchhoff + tension field.

The Green-Lagrange strain of a (2-D or 3-D) triangle is computed from its
deformation gradient ``F = sum_a x_a (grad N_a)^T`` (dim x 2) with the
shape-function gradients ``G`` taken in an orthonormal frame of the
reference triangle's plane: ``E = (F^T F - I)/2``, in Voigt form
``[E11, E22, 2 E12]``.  The taut energy is ``V/2 E.C.E`` with the
plane-stress matrix ``C = E/(1-nu^2) [[1, nu, 0], [nu, 1, 0], [0, 0, (1-nu)/2]]``
and ``V = A0 t``.

Tension field (``wrinkling = true``, physics.md section 4, mixed criterion):

* taut if ``sigma2 > 0`` (for isotropic SVK: ``eps2 + nu eps1 > 0``);
* wrinkled if ``sigma2 <= 0`` and ``eps1 > 0``: uniaxial tension along the
  major principal direction, ``W = V E eps1^2 / 2``;
* slack if ``eps1 <= 0``: no stress.

``eps1 >= eps2`` are the principal Green strains.  The energy is C1 across
the taut/wrinkled boundary (there ``eps2 = -nu eps1`` and both give
``E eps1^2 / 2``) and never carries compression.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..compile import FAST_FLAGS, CompiledFunction, compile_library
from .backend import CASADI, NUMPY
from .base import ElementGroup, discrete_gradient

__all__ = ["MembraneCST", "MembraneGroup", "membrane_strain", "membrane_energy",
           "membrane_stress", "membrane_tangent", "membrane_regime", "membrane_force",
           "membrane_regime_code", "membrane_emm_kernel", "TAUT", "WRINKLED", "SLACK"]

TAUT, WRINKLED, SLACK = 0, 1, 2


# -- the kernel, written once (B = NUMPY or CASADI) -------------------------------------
def membrane_strain(x, G):
    """Voigt Green strain ``(E11, E22, 2E12)`` and the columns ``f1, f2`` of ``F``.

    ``x[a][d]``: coordinate ``d`` of node ``a``; ``G[a][i]``: reference
    gradient of shape function ``a`` along in-plane axis ``i``.
    """
    dim = len(x[0])
    f1 = [x[0][d] * G[0][0] + x[1][d] * G[1][0] + x[2][d] * G[2][0] for d in range(dim)]
    f2 = [x[0][d] * G[0][1] + x[1][d] * G[1][1] + x[2][d] * G[2][1] for d in range(dim)]
    c11 = c22 = c12 = 0
    for d in range(dim):
        c11 = c11 + f1[d] * f1[d]
        c22 = c22 + f2[d] * f2[d]
        c12 = c12 + f1[d] * f2[d]
    return (0.5 * (c11 - 1.0), 0.5 * (c22 - 1.0), c12), (f1, f2)


def _principal(B, a, b, g):
    m = 0.5 * (a + b)
    u = 0.5 * (a - b)
    w = 0.5 * g
    r = B.sqrt(u * u + w * w)
    return m + r, m - r, u, w, r


def membrane_regime(B, a, b, g, nu, wrinkling):
    """Conditions ``(taut, slack)`` (wrinkled is neither); always taut without wrinkling."""
    return _state(B, a, b, g, nu, wrinkling)[4:]


def membrane_regime_code(B, a, b, g, nu, wrinkling):
    """The regime as its code: :data:`TAUT`, :data:`WRINKLED` or :data:`SLACK`."""
    taut, slack = membrane_regime(B, a, b, g, nu, wrinkling)
    return B.where(taut, TAUT, B.where(slack, SLACK, WRINKLED))


def _state(B, a, b, g, nu, wrinkling):
    """Principal values and regime ``(e1, u, w, r, taut, slack)`` (shared by the kernels)."""
    e1, e2, u, w, r = _principal(B, a, b, g)
    on = wrinkling > 0.5
    taut = B.logical_or(B.logical_and(on, e2 + nu * e1 > 0), wrinkling <= 0.5)
    slack = B.logical_and(on, e1 <= 0)
    return e1, u, w, r, taut, slack


def membrane_energy(B, a, b, g, V, Em, nu, wrinkling):
    """Element strain energy (J)."""
    c = V * Em / (1.0 - nu * nu)
    w_taut = 0.5 * c * (a * a + b * b + 2.0 * nu * a * b + 0.5 * (1.0 - nu) * g * g)
    e1, _, _, _, taut, slack = _state(B, a, b, g, nu, wrinkling)
    w_wr = 0.5 * V * Em * e1 * e1
    return B.where(taut, w_taut, B.where(slack, 0.0, w_wr))


def membrane_stress(B, a, b, g, V, Em, nu, wrinkling, state=None):
    """``S = dW/dE`` (Voigt, work-conjugate to ``(E11, E22, 2E12)``), times ``V``.

    ``state``: :func:`_state` of the same strain, if already computed."""
    c = V * Em / (1.0 - nu * nu)
    st = (c * (a + nu * b), c * (nu * a + b), c * 0.5 * (1.0 - nu) * g)
    e1, u, w, r, taut, slack = state or _state(B, a, b, g, nu, wrinkling)
    s1 = V * Em * e1
    pw = (0.5 + 0.5 * u / r, 0.5 - 0.5 * u / r, 0.5 * w / r)  # d eps1 / dE
    return tuple(B.where(taut, st[k], B.where(slack, 0.0, s1 * pw[k])) for k in range(3))


def membrane_tangent(B, a, b, g, V, Em, nu, wrinkling, state=None):
    """``D = d2W/dE2`` as a nested 3 x 3 tuple (``state`` as in :func:`membrane_stress`)."""
    c = V * Em / (1.0 - nu * nu)
    zero = 0.0 * a
    Dt = ((c + zero, c * nu + zero, zero), (c * nu + zero, c + zero, zero),
          (zero, zero, c * 0.5 * (1.0 - nu) + zero))
    e1, u, w, r, taut, slack = state or _state(B, a, b, g, nu, wrinkling)
    p = (0.5 + 0.5 * u / r, 0.5 - 0.5 * u / r, 0.5 * w / r)
    r3 = r * r * r
    huu, huw, hww = w * w / r3, -u * w / r3, u * u / r3
    # d2 r / dE2 with u = (a - b)/2, w = g/2
    H = ((0.25 * huu, -0.25 * huu, 0.25 * huw),
         (-0.25 * huu, 0.25 * huu, -0.25 * huw),
         (0.25 * huw, -0.25 * huw, 0.25 * hww))
    VE = V * Em
    Dw = tuple(tuple(VE * (p[i] * p[j] + e1 * H[i][j]) for j in range(3)) for i in range(3))
    return tuple(tuple(B.where(taut, Dt[i][j], B.where(slack, 0.0, Dw[i][j])) for j in range(3))
                 for i in range(3))


def membrane_damping(B, a, b, g, V, Em, nu, wrinkling, beta):
    """Kelvin-Voigt strain-rate coefficients ``c`` (Voigt diagonal): ``S_d = c * E_dot``.

    ``c = beta * diag(D_taut)``, the taut plane-stress moduli times the
    retardation time ``beta`` (s), on taut and wrinkled elements; zero on
    slack ones (a slack film carries no stress).  ``S_d . E_dot >= 0``: the
    damping only dissipates.  (The energy-momentum step evaluates it at the
    step's start strain, so that it stays continuous in the unknown end state.)
    """
    c = beta * V * Em / (1.0 - nu * nu)
    _, slack = membrane_regime(B, a, b, g, nu, wrinkling)
    return tuple(B.where(slack, 0.0, c * w) for w in (1.0, 1.0, 0.5 * (1.0 - nu)))


def membrane_strain_rate(f1, f2, v, G):
    """Voigt ``E_dot = (f1.g1, f2.g2, f1.g2 + f2.g1)``: ``f1, f2`` the columns of ``F``
    (:func:`membrane_strain`), ``g_i`` the velocity gradients."""
    dim = len(f1)
    g1 = [v[0][d] * G[0][0] + v[1][d] * G[1][0] + v[2][d] * G[2][0] for d in range(dim)]
    g2 = [v[0][d] * G[0][1] + v[1][d] * G[1][1] + v[2][d] * G[2][1] for d in range(dim)]
    dot = lambda p, q: sum(p[d] * q[d] for d in range(dim))  # noqa: E731
    return dot(f1, g1), dot(f2, g2), dot(f1, g2) + dot(f2, g1)


def membrane_force(B, x, G, V, Em, nu, wrinkling, v=None, beta=0.0):
    """Nodal forces ``f[a][d]`` of the triangle(s) at positions ``x[a][d]``.

    With velocities ``v[a][d]`` and a retardation time ``beta``, the
    Kelvin-Voigt damping stress (:func:`membrane_damping`) is included.
    """
    (a, b, g), (f1, f2) = membrane_strain(x, G)
    S = membrane_stress(B, a, b, g, V, Em, nu, wrinkling)
    if v is not None:
        c = membrane_damping(B, a, b, g, V, Em, nu, wrinkling, beta)
        Ed = membrane_strain_rate(f1, f2, v, G)
        S = tuple(S[k] + c[k] * Ed[k] for k in range(3))
    dim = len(x[0])
    return [[S[0] * G[n][0] * f1[d] + S[1] * G[n][1] * f2[d]
             + S[2] * (G[n][0] * f2[d] + G[n][1] * f1[d]) for d in range(dim)] for n in range(3)]


def reference_gradients(X):
    """Shape-function gradients ``G`` (nel x 3 x 2) and areas of reference triangles.

    ``X`` is (nel, 3, dim); the in-plane frame is ``e1`` along edge 0-1 and
    ``e2`` perpendicular to it in the triangle's plane.
    """
    X = np.asarray(X, dtype=float)
    d1 = X[:, 1] - X[:, 0]
    d2 = X[:, 2] - X[:, 0]
    if X.shape[2] == 2:
        x1, y1, x2, y2 = d1[:, 0], d1[:, 1], d2[:, 0], d2[:, 1]
    else:
        e1 = d1 / np.linalg.norm(d1, axis=1)[:, None]
        n = np.cross(d1, d2)
        n = n / np.linalg.norm(n, axis=1)[:, None]
        e2 = np.cross(n, e1)
        x1, y1 = np.einsum("ei,ei->e", d1, e1), np.einsum("ei,ei->e", d1, e2)
        x2, y2 = np.einsum("ei,ei->e", d2, e1), np.einsum("ei,ei->e", d2, e2)
    det = x1 * y2 - x2 * y1
    area = 0.5 * np.abs(det)
    # [G1; G2] = inv([[x1, y1], [x2, y2]]); G0 = -G1 - G2
    G1 = np.stack([y2, -x2], axis=1) / det[:, None]
    G2 = np.stack([-y1, x1], axis=1) / det[:, None]
    G = np.stack([-G1 - G2, G1, G2], axis=1)
    return G, area


class MembraneGroup(ElementGroup):
    """All membrane triangles of a structure (vectorized).

    Parameters
    ----------
    conn : (nel, 3) int array
    dim : int
    X : (nnodes, dim) array
        Reference nodal positions (stress-free).
    E, nu, thickness : array_like
        Young's modulus (Pa), Poisson's ratio, thickness (m).
    density : array_like
        kg/m3; the element mass ``rho t A`` is lumped a third to each node.
    wrinkling : array_like of bool
        Tension-field model on (default) or plain SVK.
    """

    name = "membrane"
    nnode = 3
    nstrain = 3
    quadratic_regimes = (TAUT, SLACK)
    regime_names = {TAUT: "taut", WRINKLED: "wrinkled", SLACK: "slack"}

    def __init__(self, conn, dim, X, E, nu, thickness, density=0.0, wrinkling=True,
                 damping=0.0, labels=None, name="membrane"):
        self.name = name
        super().__init__(conn, dim, labels)
        n = self.nel
        X = np.asarray(X, dtype=float)
        self.G, self.area = reference_gradients(X[self.conn])
        if np.any(~np.isfinite(self.G)) or np.any(self.area <= 0):
            bad = int(np.nonzero(~np.isfinite(self.G).all(axis=(1, 2)) | (self.area <= 0))[0][0])
            raise ValueError(f"{self.labels[bad]}: degenerate triangle (zero area), "
                             f"nodes {self.conn[bad].tolist()}")
        bc = lambda v: np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()  # noqa: E731
        self.Em, self.nu, self.t, self.rho = bc(E), bc(nu), bc(thickness), bc(density)
        self.wrinkling = bc(wrinkling)
        #: Kelvin-Voigt retardation time (s) of each element (:func:`membrane_damping`)
        self.beta = bc(damping)
        if np.any(self.beta < 0) or not np.all(np.isfinite(self.beta)):
            raise ValueError(f"{self.name}: damping must be finite and >= 0, got "
                             f"{self.beta[~(self.beta >= 0)][:1].tolist()}")
        self.V = self.area * self.t
        self._hess = None

    def _x(self, Xe):
        return [[Xe[:, a, d] for d in range(self.dim)] for a in range(3)]

    def _g(self):
        return [[self.G[:, a, i] for i in range(2)] for a in range(3)]

    def _args(self, E, idx=None):
        p = (self.V, self.Em, self.nu, self.wrinkling)
        if idx is not None:
            p = tuple(a[idx] for a in p)
        return (E[:, 0], E[:, 1], E[:, 2]) + p

    def strain(self, Xe):
        (a, b, g), _ = membrane_strain(self._x(Xe), self._g())
        return np.stack([a, b, g], axis=1)

    def strain_grad(self, Xe):
        F = np.matmul(np.swapaxes(Xe, 1, 2), self.G)      # (nel, dim, 2): columns f1, f2
        if getattr(self, "_GT", None) is None:
            self._GT = np.ascontiguousarray(np.swapaxes(self.G, 1, 2))
        # P[e, i, j, a, d] = G[e, a, i] f_j[e, d]
        P = self._GT[:, :, None, :, None] * np.swapaxes(F, 1, 2)[:, None, :, None, :]
        B = np.empty((self.nel, 3, 3, self.dim))
        B[:, 0] = P[:, 0, 0]
        B[:, 1] = P[:, 1, 1]
        np.add(P[:, 0, 1], P[:, 1, 0], out=B[:, 2])
        return B.reshape(self.nel, 3, 3 * self.dim)

    def _node_hess(self):
        """``h[e, k, a, b]``: ``d2E_k/dx_a.dx_b`` per node pair (``d2E_k/dq2 = h_k (x) I``)."""
        if getattr(self, "_hnode", None) is None:
            G = self.G
            self._hnode = np.stack([G[:, :, None, 0] * G[:, None, :, 0],
                                    G[:, :, None, 1] * G[:, None, :, 1],
                                    G[:, :, None, 0] * G[:, None, :, 1]
                                    + G[:, :, None, 1] * G[:, None, :, 0]], axis=1)
        return self._hnode

    def strain_hess(self):
        if self._hess is None:
            self._hess = np.einsum("ekab,ij->ekaibj", self._node_hess(), np.eye(self.dim)).reshape(
                self.nel, 3, 3 * self.dim, 3 * self.dim)
        return self._hess

    def geometric_stiffness(self, S):
        """``sum_k S_k d2E_k/dq2``: ``g_ab I`` node blocks, ``g_ab = sum_k S_k h_k[a, b]``."""
        g = np.einsum("ek,ekab->eab", S, self._node_hess())
        d = self.dim
        K = np.zeros((self.nel, 3, d, 3, d))
        for i in range(d):
            K[:, :, i, :, i] = g
        return K.reshape(self.nel, 3 * d, 3 * d)

    def energy(self, E, idx=None):
        with np.errstate(divide="ignore", invalid="ignore"):
            return membrane_energy(NUMPY, *self._args(E, idx))

    def stress(self, E, idx=None):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.stack(membrane_stress(NUMPY, *self._args(E, idx)), axis=1)

    def tangent(self, E, idx=None):
        with np.errstate(divide="ignore", invalid="ignore"):
            D = membrane_tangent(NUMPY, *self._args(E, idx))
        return np.stack([np.stack(row, axis=1) for row in D], axis=1)

    def stress_tangent(self, E, idx=None):
        args = self._args(E, idx)
        with np.errstate(divide="ignore", invalid="ignore"):
            st = _state(NUMPY, *args[:3], args[5], args[6])
            S = membrane_stress(NUMPY, *args, state=st)
            D = membrane_tangent(NUMPY, *args, state=st)
        return np.stack(S, axis=1), np.stack([np.stack(row, axis=1) for row in D], axis=1)

    def damping(self, E):
        if not np.any(self.beta):
            return None
        with np.errstate(divide="ignore", invalid="ignore"):
            c = membrane_damping(NUMPY, *self._args(E), self.beta)
        return np.stack([np.broadcast_to(ck, (self.nel,)) for ck in c], axis=1)

    def regime(self, E, idx=None):
        a = self._args(E, idx)
        with np.errstate(divide="ignore", invalid="ignore"):
            return membrane_regime_code(NUMPY, a[0], a[1], a[2], a[5], a[6])

    def principal_stresses(self, q):
        """Principal second Piola-Kirchhoff stresses (Pa) ``(nel, 2)``, major first."""
        E = self.strain(self.gather(q))
        S = self.stress(E) / self.V[:, None]
        m = 0.5 * (S[:, 0] + S[:, 1])
        r = np.sqrt((0.5 * (S[:, 0] - S[:, 1])) ** 2 + S[:, 2] ** 2)
        return np.stack([m + r, m - r], axis=1)

    def extra_mass(self, nnodes):
        m = self.rho * self.V / 3.0
        return np.bincount(self.conn.ravel(), np.repeat(m, 3), minlength=nnodes)

    # -- compiled energy-momentum terms ------------------------------------------------------
    #: evaluate :meth:`emm_terms` by the compiled :func:`membrane_emm_kernel` (when a C
    #: compiler is found; 0.27 ms vs 1.0 ms for the 844 triangles of the default sail)
    compiled = True

    def _kernel(self):
        """The compiled kernel mapped over the elements (None without a compiler)."""
        if getattr(self, "_emm", None) is None:
            f = membrane_emm_kernel(self.dim, bool(np.any(self.beta))).map(self.nel)
            so = compile_library([f], "membrane_emm", flags=KERNEL_FLAGS)
            self._emm = False if so is None else (
                CompiledFunction(f, so), np.ascontiguousarray(self.parameters().T), {})
        return self._emm

    def emm_terms(self, q0, q1, h, with_damping=True, cache=None):
        kern = self._kernel() if (self.compiled and with_damping and self.nel) else False
        if not kern:
            return super().emm_terms(q0, q1, h, with_damping=with_damping, cache=cache)
        if cache is None:
            cache = {}
        if "W0" not in cache:          # the integrator's energy scale reads it
            cache["W0"] = self.energy(self.strain(self.gather(q0)))
        fn, P, hs = kern
        if h not in hs:
            hs.clear()
            hs[h] = np.full(self.nel, float(h))
        q0, q1 = np.asarray(q0), np.asarray(q1)
        fe, Ke, r0, r1, gon = fn(q0[self.dofs], q1[self.dofs], P, hs[h])
        n = self.ndofe
        return fe, (lambda: Ke.reshape(self.nel, n, n)), {
            "regime0": r0.reshape(-1).astype(int), "regime1": r1.reshape(-1).astype(int),
            "gonzalez": gon.reshape(-1) > 0.5}

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("_emm", None)                # a loaded library: rebuilt where unpickled
        return state

    # -- symbolic --------------------------------------------------------------------
    def parameters(self):
        return np.vstack([self.G.reshape(self.nel, 6).T, self.V, self.Em, self.nu,
                          self.wrinkling, self.beta])

    def casadi_function(self):
        dim = self.dim
        xe = ca.SX.sym("xe", 3 * dim)
        ve = ca.SX.sym("ve", 3 * dim)
        p = ca.SX.sym("p", 11)
        x = [[xe[a * dim + d] for d in range(dim)] for a in range(3)]
        v = [[ve[a * dim + d] for d in range(dim)] for a in range(3)]
        G = [[p[2 * a + i] for i in range(2)] for a in range(3)]
        f = membrane_force(CASADI, x, G, p[6], p[7], p[8], p[9],
                           v=v if np.any(self.beta) else None, beta=p[10])
        fe = ca.vertcat(*[f[a][d] for a in range(3) for d in range(dim)])
        return ca.Function(f"{self.name}_force", [xe, ve, p], [fe], ["xe", "ve", "p"], ["fe"])


def membrane_emm_kernel(dim, damped):
    """``casadi.Function (xe0, xe1, p, h) -> (fe, Ke, regime0, regime1, gonzalez)`` of one
    triangle: the energy-momentum step's algorithmic force and its Jacobian in ``xe1``.

    The same mathematics as the numeric :meth:`ElementGroup.emm_terms
    <sailctrl.fem.base.ElementGroup.emm_terms>` (mean-strain stress,
    :func:`~sailctrl.fem.base.discrete_gradient`, start-state damping), built from the
    kernels above with the CasADi backend; ``B = dE/dx`` and ``d2E/dx2`` by automatic
    differentiation of :func:`membrane_strain`.  ``p`` as
    :meth:`MembraneGroup.parameters`; ``Ke`` row-major.
    """
    B = CASADI
    n = 3 * dim
    xe0, xe1, xs = ca.SX.sym("xe0", n), ca.SX.sym("xe1", n), ca.SX.sym("x", n)
    p, h = ca.SX.sym("p", 11), ca.SX.sym("h")
    G = [[p[2 * a + i] for i in range(2)] for a in range(3)]
    V, Em, nu, wr, beta = p[6], p[7], p[8], p[9], p[10]

    def strain(x):
        (a, b, g), _ = membrane_strain([[x[a * dim + d] for d in range(dim)] for a in range(3)], G)
        return [a, b, g]

    Es = ca.vertcat(*strain(xs))
    Bfun = ca.Function("B", [xs, p], [ca.jacobian(Es, xs)])
    H = [ca.hessian(Es[k], xs)[0] for k in range(3)]          # constant in x
    E0, E1 = strain(xe0), strain(xe1)
    Emid = [0.5 * (E0[k] + E1[k]) for k in range(3)]
    W0 = membrane_energy(B, *E0, V, Em, nu, wr)
    W1 = membrane_energy(B, *E1, V, Em, nu, wr)
    Sm = membrane_stress(B, *Emid, V, Em, nu, wr)
    Dm = membrane_tangent(B, *Emid, V, Em, nu, wr)
    S1 = membrane_stress(B, *E1, V, Em, nu, wr)
    r0, r1 = membrane_regime_code(B, *E0, nu, wr), membrane_regime_code(B, *E1, nu, wr)
    quadratic = 0                          # r0 on a piece where W is quadratic (or zero)
    for code in MembraneGroup.quadratic_regimes:
        quadratic = ca.logic_or(quadratic, r0 == code)
    needed = ca.logic_or(r0 != r1, ca.logic_not(quadratic))   # as ElementGroup's mask
    S, dS, used = discrete_gradient(B, E0, E1, W0, W1, Sm, Dm, S1, needed)
    if damped:
        c0 = membrane_damping(B, *E0, V, Em, nu, wr, beta)
        S = [S[k] + c0[k] * (E1[k] - E0[k]) / h for k in range(3)]
        dS = [[dS[k][m] + (c0[k] / h if k == m else 0.0) for m in range(3)] for k in range(3)]
    Bm, B1 = Bfun(0.5 * (xe0 + xe1), p), Bfun(xe1, p)
    Sv, dSm = ca.vertcat(*S), ca.vertcat(*[ca.horzcat(*row) for row in dS])
    fe = ca.mtimes(Bm.T, Sv)
    Ke = 0.5 * (S[0] * H[0] + S[1] * H[1] + S[2] * H[2]) + ca.mtimes([Bm.T, dSm, B1])
    return ca.Function("membrane_emm", [xe0, xe1, p, h],
                       [fe, ca.densify(ca.reshape(Ke.T, n * n, 1)), r0, r1, used],
                       ["xe0", "xe1", "p", "h"], ["fe", "Ke", "regime0", "regime1", "gonzalez"])


#: gcc flags of the compiled membrane kernel: :data:`sailctrl.compile.FAST_FLAGS` without
#: fused multiply-adds, so that it equals the numeric path to round-off (1e-14; with
#: contraction the Gonzalez correction's cancellation left 2e-10) - 0.27 vs 0.20 ms
KERNEL_FLAGS = FAST_FLAGS + ("-ffp-contract=off",)


def MembraneCST(conn, dim, X, E, nu, thickness, **kw):
    """A :class:`MembraneGroup` (constant-strain triangles)."""
    return MembraneGroup(conn, dim, X, E, nu, thickness, **kw)
