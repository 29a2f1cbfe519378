"""The quadratic programs of :class:`~sailctrl.control.mpc_linear.LinearMPC`, one class per solver.

Both solve the same problem every sample (``xi`` the prediction states, ``u`` the torques,
``sigma`` the slacks of the bounded outputs)::

    min  sum_j w_j xi_j' Q xi_j + qx_j' xi_j + r |u_j|^2 + s_w (sigma_j + |sigma_j|^2)
    s.t. xi_{j+1} = Ad xi_j + Bd u_j,  xi_1 = x1 + Bd u_0 (x1 = Ad xi_0)
         -torque_max <= u_j <= torque_max
         |y_eq + C_y xi_j| <= y_max + sigma_j,  0 <= sigma_j  (sigma_j = 0: hard bounds)

Only ``x1`` and the linear state cost ``qx`` change from sample to sample.

* :class:`SparseOSQP` (``qp_solver = "osqp"``, the default): states, torques and slacks all
  decision variables, the dynamics as equality rows; OSQP (ADMM) with the workspace set up once
  and warm-started from the previous solution shifted by one stage.  Its cost per iteration is
  that of a sparse factorization of size ``N (n_x + 3 + n_y)``, and on the lightly damped
  reduced sail ADMM needs thousands of iterations (README, "MPC on the sail").
* :class:`CondensedDAQP` (``qp_solver = "daqp"``): the states eliminated (``xi = Phi x1 +
  Gamma u``), a dense QP in the ``3 N`` torques with the output bounds as DAQP soft constraints
  (its slack weights set to the same linear and quadratic ``s_w``), solved by DAQP's dual
  active-set method, whose workspace keeps the factorization of the Hessian and the active set
  of the previous sample.  Exact to the solver's tolerance, like OSQP at convergence.

``solve(x1, qx)`` returns a :class:`QPSolution`; neither backend raises on an infeasible or
failed problem (a hard output bound that cannot be met is relaxed for that sample and
reported, see :class:`QPSolution`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from ..errors import ParameterError

__all__ = ["MPCProblem", "QPSolution", "SparseOSQP", "CondensedDAQP", "QP_SOLVERS", "make_qp"]


@dataclass
class MPCProblem:
    """The data of the MPC's QP that do not change from sample to sample.

    Attributes
    ----------
    Ad, Bd : ndarray
        Discrete prediction model (torque columns only).
    Q : ndarray
        State weight of one stage; stage ``j`` weighs ``wts[j] Q``.
    wts : ndarray (N,)
        Stage multipliers (the last one the terminal weight).
    r : float
        Torque weight.
    Cy : ndarray (n_y, n_x)
        Bounded outputs' rows; ``y_lo, y_hi`` their bounds minus ``y_eq``.
    torque_max : ndarray (3,)
    slack_weight : float
    soft : bool
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Q: np.ndarray
    wts: np.ndarray
    r: float
    Cy: np.ndarray
    y_lo: np.ndarray
    y_hi: np.ndarray
    torque_max: np.ndarray
    slack_weight: float
    soft: bool

    @property
    def N(self):
        return len(self.wts)

    @property
    def nx(self):
        return self.Ad.shape[0]

    @property
    def ny(self):
        return self.Cy.shape[0]


@dataclass
class QPSolution:
    """One sample's QP result.

    Attributes
    ----------
    u : ndarray (N, 3) or None
        The torque plan (None when the solve failed).
    status : str
        The solver's status (``"relaxed: ..."`` when a hard output bound was dropped).
    relaxed : bool
        A hard output bound could not be met and was made soft for this sample.
    max_slack : float
        Largest violation of an output bound in the plan (0 when none).
    iterations : int
    """

    u: np.ndarray | None
    status: str
    relaxed: bool
    max_slack: float
    iterations: int


class SparseOSQP:
    """The sparse formulation solved by OSQP (see the module docstring)."""

    name = "osqp"

    def __init__(self, prob, settings=None):
        N, nx, m, ns = prob.N, prob.nx, 3, prob.ny
        self.prob = prob
        Px = sp.block_diag([w * prob.Q for w in prob.wts])
        Pu = sp.kron(sp.eye(N), prob.r * np.eye(m))
        Ps = sp.kron(sp.eye(N), prob.slack_weight * np.eye(ns)) if ns else sp.csc_matrix((0, 0))
        P = 2.0 * sp.block_diag([Px, Pu, Ps]).tocsc()
        nxv, nuv, nsv = N * nx, N * m, N * ns
        self._nxv, self._nuv, self._nsv = nxv, nuv, nsv
        Ax = sp.eye(nxv) - sp.kron(sp.eye(N, k=-1), prob.Ad)
        Au = -sp.kron(sp.eye(N), prob.Bd)
        blocks = [sp.hstack([Ax, Au, sp.csc_matrix((nxv, nsv))]),
                  sp.hstack([sp.csc_matrix((nuv, nxv)), sp.eye(nuv), sp.csc_matrix((nuv, nsv))])]
        tm = prob.torque_max
        lo = [np.zeros(nxv), -np.tile(tm, N)]
        hi = [np.zeros(nxv), np.tile(tm, N)]
        if ns:
            Cyk = sp.kron(sp.eye(N), prob.Cy)
            S = sp.eye(nsv)
            blocks += [sp.hstack([Cyk, sp.csc_matrix((nsv, nuv)), -S]),
                       sp.hstack([Cyk, sp.csc_matrix((nsv, nuv)), S]),
                       sp.hstack([sp.csc_matrix((nsv, nxv + nuv)), S])]
            lo += [np.full(nsv, -np.inf), np.tile(prob.y_lo, N), np.zeros(nsv)]
            hi += [np.tile(prob.y_hi, N), np.full(nsv, np.inf),
                   np.full(nsv, np.inf if prob.soft else 0.0)]
        self._A = sp.vstack(blocks).tocsc()
        self._l, self._u = np.concatenate(lo), np.concatenate(hi)
        self._q = np.zeros(nxv + nuv + nsv)
        if ns:
            self._q[nxv + nuv:] = prob.slack_weight
        self._slack_rows = slice(len(self._l) - nsv, len(self._l)) if ns else None
        opts = dict(verbose=False, eps_abs=1e-6, eps_rel=1e-6, max_iter=10000, polishing=True,
                    warm_starting=True)
        opts.update(settings or {})
        self._solver = osqp.OSQP()
        self._solver.setup(P=sp.triu(P).tocsc(), q=self._q, A=self._A, l=self._l, u=self._u,
                           **opts)
        self.reset()

    def reset(self):
        self._z = None

    def solve(self, x1, qx):
        prob = self.prob
        nx, nxv, nuv = prob.nx, self._nxv, self._nuv
        q = self._q.copy()
        q[:nxv] = np.asarray(qx, float).ravel()
        lo, hi = self._l.copy(), self._u.copy()
        lo[:nx] = hi[:nx] = x1
        self._solver.update(q=q, l=lo, u=hi)
        if self._z is not None:
            self._solver.warm_start(x=self._shifted(self._z))
        res = self._solver.solve(raise_error=False)
        status, relaxed = res.info.status, False
        if status not in ("solved", "solved inaccurate") and prob.ny and not prob.soft:
            relaxed = True
            hi2 = hi.copy()
            hi2[self._slack_rows] = np.inf
            self._solver.update(u=hi2)
            res = self._solver.solve(raise_error=False)
            self._solver.update(u=hi)
            status = "relaxed: " + res.info.status
        ok = res.info.status in ("solved", "solved inaccurate") and np.all(np.isfinite(res.x))
        if not ok:   # the next warm start: the last good solution, shifted once more
            self._z = None if self._z is None else self._shifted(self._z)
            return QPSolution(None, status, relaxed, 0.0, int(res.info.iter))
        self._z = res.x.copy()
        slack = float(np.max(res.x[nxv + nuv:])) if prob.ny else 0.0
        return QPSolution(res.x[nxv:nxv + nuv].reshape(-1, 3).copy(), status, relaxed,
                          max(slack, 0.0), int(res.info.iter))

    def _shifted(self, z):
        prob = self.prob
        N, nx, ns = prob.N, prob.nx, prob.ny
        parts = [z[:self._nxv].reshape(N, nx), z[self._nxv:self._nxv + self._nuv].reshape(N, 3)]
        if ns:
            parts.append(z[self._nxv + self._nuv:].reshape(N, ns))
        return np.concatenate([np.vstack([p[1:], p[-1:]]).ravel() for p in parts])


class CondensedDAQP:
    """The condensed formulation solved by DAQP (see the module docstring)."""

    name = "daqp"

    def __init__(self, prob, settings=None):
        try:
            import daqp
        except ImportError as exc:  # pragma: no cover - daqp is a dependency
            raise ParameterError("qp_solver = 'daqp' needs the daqp package "
                                 "(pip install daqp)") from exc
        from ctypes import c_int
        N, nx, ns = prob.N, prob.nx, prob.ny
        self.prob = prob
        Ad, Bd = prob.Ad, prob.Bd
        # xi_j = Ad^(j-1) x1 + sum_{i<j} Ad^(j-1-i) Bd u_i   (j = 1..N)
        powers = [np.eye(nx)]
        for _ in range(N - 1):
            powers.append(Ad @ powers[-1])
        Phi = np.vstack(powers)                                   # (N nx, nx)
        AB = [P @ Bd for P in powers]
        Gam = np.zeros((N * nx, 3 * N))
        for j in range(N):
            for i in range(j + 1):
                Gam[j * nx:(j + 1) * nx, 3 * i:3 * i + 3] = AB[j - i]
        QG = np.vstack([w * prob.Q @ Gam[j * nx:(j + 1) * nx] for j, w in enumerate(prob.wts)])
        H = 2.0 * (Gam.T @ QG + prob.r * np.eye(3 * N))
        self._F = 2.0 * QG.T @ Phi                                 # f = F x1 + Gam^T qx
        self._GamT = Gam.T.copy()
        if ns:
            Cyk = np.kron(np.eye(N), prob.Cy)
            self._M, self._CP = Cyk @ Gam, Cyk @ Phi               # y - y_eq = M u + CP x1
            self._ylo, self._yhi = np.tile(prob.y_lo, N), np.tile(prob.y_hi, N)
        else:
            self._M = np.zeros((0, 3 * N))
        tm = np.tile(prob.torque_max, N)
        self._tm = tm
        hard = np.zeros(3 * N + N * ns, dtype=c_int)
        soft = hard.copy()
        soft[3 * N:] = 8                                            # output rows soft
        self._soft_sense = soft
        self._sense = soft if prob.soft else hard
        self._model = daqp.Model()
        bu, bl = self._bounds(np.zeros(nx))
        # set up with the output rows soft (DAQP 0.11 allocates its soft-constraint memory at
        # setup only: a model set up hard and made soft later to relax an infeasible sample
        # returned NaN and then crashed), then make them hard when they are
        self._model.setup(H, np.zeros(3 * N), self._M, bu, bl, soft)
        self._soft_weights()
        if not prob.soft:
            self._model.update(sense=self._sense)
        if settings:
            self._model.settings = dict(settings)

    def _soft_weights(self):
        prob = self.prob
        if not prob.ny:       # set for hard bounds too: they are used when one is relaxed
            return
        nrows = len(self._sense)
        # DAQP soft penalty: w |s| + s^2 / (2 rho) -> w = s_w, rho = 1 / (2 s_w)
        rho = np.full(nrows, 1.0 / (2.0 * prob.slack_weight))
        w = np.full(nrows, prob.slack_weight)
        self._model.soft_weights(rho_l=rho, rho_u=rho, w_l=w, w_u=w)

    def _bounds(self, x1):
        if not self.prob.ny:
            return self._tm.copy(), -self._tm
        c = self._CP @ x1
        return (np.concatenate([self._tm, self._yhi - c]),
                np.concatenate([-self._tm, self._ylo - c]))

    def reset(self):
        self._model.update(sense=self._sense)   # forget the previous active set

    def solve(self, x1, qx):
        prob = self.prob
        x1 = np.asarray(x1, float)
        f = self._F @ x1 + self._GamT @ np.asarray(qx, float).ravel()
        bu, bl = self._bounds(x1)
        self._model.update(f=f, bupper=bu, blower=bl)
        x, _, flag, info = self._model.solve()
        relaxed = False
        status = "solved" if flag == 1 else ("solved, soft bound active" if flag == 2
                                             else f"daqp exitflag {flag}")
        if flag < 0 and prob.ny and not prob.soft:
            relaxed = True
            self._model.update(sense=self._soft_sense)
            x, _, flag, info = self._model.solve()
            self._model.update(sense=self._sense)
            status = "relaxed: " + ("solved" if flag > 0 else f"daqp exitflag {flag}")
        if flag < 0 or not np.all(np.isfinite(x)):
            return QPSolution(None, status, relaxed, 0.0, int(info["iterations"]))
        slack = 0.0
        if prob.ny:
            y = self._M @ x + self._CP @ x1
            slack = float(max(0.0, np.max(y - self._yhi), np.max(self._ylo - y)))
        return QPSolution(x.reshape(-1, 3).copy(), status, relaxed, slack,
                          int(info["iterations"]))


QP_SOLVERS = {"osqp": SparseOSQP, "daqp": CondensedDAQP}


def make_qp(prob, qp_solver="osqp", settings=None):
    """The backend named ``qp_solver`` for ``prob`` (``settings``: the solver's own)."""
    try:
        cls = QP_SOLVERS[qp_solver]
    except KeyError:
        raise ParameterError(f"qp_solver must be one of {sorted(QP_SOLVERS)}, got "
                             f"{qp_solver!r}") from None
    return cls(prob, settings)
