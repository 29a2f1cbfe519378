"""The implicit midpoint rule as a batch strategy of :mod:`sailctrl.integrate_batch`, for stiff
reduced models (the hub-frame models keep film and tether modes of ~100 rad/s beside the
0.1 rad/s nutation).

(Split out of :mod:`sailctrl.integrate_batch` in session 21, which re-exports
:class:`ImplicitMidpoint`.)
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .compile import compile_library
from .errors import ParameterError, positive_int

__all__ = ["ImplicitMidpoint"]


class ImplicitMidpoint:
    """Implicit midpoint rule ``x1 = x0 + h f((x0 + x1)/2, u)`` with a Newton loop in numpy.

    For stiff symbolic systems -- a hub-frame reduced model keeps membrane
    and tether modes of ~100 rad/s next to a nutation of 0.1 rad/s, where an
    explicit scheme needs hundreds of substeps per second.  A-stable,
    symmetric, second order; it keeps quadratic invariants (a rigid body's
    angular momentum) exactly.  ``substeps`` fixed steps per sample
    (default 2).  Each step: an explicit Euler guess, then simplified Newton
    on ``G(x1) = x1 - x0 - h f(x_mid)`` with the factorized ``I - h/2 df/dx``
    kept over iterations and steps and made anew only when the iteration
    slows (contraction > ``refresh``), until ``max |G| <= tol`` (or,
    within ``1e3 tol``, until a fresh Jacobian no longer lowers it: the
    round-off of stiff film coordinates, ~5e-11 on the sail's models).
    ``f`` and ``[f, df/dx]`` are CasADi functions of the system's
    expressions, compiled to C when their size allows (``compile_limit``
    instructions, gcc time grows fast beyond) and run in CasADi's virtual
    machine otherwise.  A step that does not converge in ``max_iter``
    iterations is halved (recursively, up to ``max_cuts`` times); when even
    that fails the trajectory ends there (NaN rows, the simulation reports it).
    """

    method = "implicit midpoint"

    def __init__(self, substeps=2, tol=1e-10, max_iter=30, refresh=0.3, compile=True,
                 compile_limit=20000, max_cuts=6):
        substeps = positive_int("substeps", substeps)
        if not tol > 0:
            raise ParameterError(f"tol must be > 0, got {tol!r}")
        max_iter = positive_int("max_iter", max_iter)
        self.substeps = substeps
        self.tol = float(tol)
        self.max_iter = max_iter
        self.refresh = float(refresh)
        self.max_cuts = int(max_cuts)
        self.compile = compile
        self.compile_limit = int(compile_limit)
        self.used_substeps = self.substeps

    def with_substeps(self, substeps):
        """The same scheme (tolerance, Newton settings) at ``substeps`` steps per sample."""
        return ImplicitMidpoint(substeps, self.tol, self.max_iter, self.refresh, self.compile,
                                self.compile_limit, self.max_cuts)

    def _functions(self, sys):
        n, m = sys.nstates, sys.ninputs
        sym = ca.SX.sym if sys.f.is_a("SXFunction") else ca.MX.sym
        x, u = sym("x", n), sym("u", m)
        fx = sys.f(x, u)
        f = ca.Function("mid_f", [x, u], [fx])
        fj = ca.Function("mid_fj", [x, u], [fx, ca.densify(ca.jacobian(fx, x))])
        size = sum(g.n_instructions() for g in (f, fj) if g.is_a("SXFunction"))
        so = None
        if self.compile and f.is_a("SXFunction") and size <= self.compile_limit:
            so = compile_library([f, fj], "midpoint")
        return f, fj, so

    def step_function(self, sys, dt, x_eq=None, u_eq=None):
        """Callable ``(x, u) -> x(t + dt)``: one sample of the scheme (feedback loops)."""
        f, fj, so = self._functions(sys)
        runner = _MidpointRunner(f, fj, so, sys, dt, 1, self, u_eq)
        return runner.sample

    def prepare(self, sys, dt, nsteps, x_eq, u_eq):
        f, fj, so = self._functions(sys)
        return _MidpointRunner(f, fj, so, sys, dt, nsteps, self, u_eq)


class _MidpointRunner:
    """Picklable runner of :class:`ImplicitMidpoint` (functions serialized or a library path)."""

    def __init__(self, f, fj, so, sys, dt, nsteps, opts, u_eq):
        self.so = so
        self.ser = self.h_ser = None          # serialized only when pickled (for workers)
        self.n, self.m, self.nsteps = sys.nstates, sys.ninputs, nsteps
        self._eye = np.eye(self.n)
        self.h = dt / opts.substeps
        self.substeps, self.tol, self.max_iter = opts.substeps, opts.tol, opts.max_iter
        self.refresh = opts.refresh
        self.max_cuts = opts.max_cuts
        self.cuts = 0                          # step halvings so far (Newton failures)
        self._lu = None                        # (h, LU of I - h/2 J) kept over steps
        self.u_eq = np.zeros(self.m) if u_eq is None else np.asarray(u_eq, dtype=float)
        self._f = None if so else (f, fj)
        self._hf = sys.h

    def __getstate__(self):
        s = dict(self.__dict__)
        if not self.so and s["ser"] is None:
            s["ser"] = tuple(g.serialize() for g in self._funs())
        if s["h_ser"] is None:
            s["h_ser"] = self._hf.serialize()
        s["_f"] = s["_hf"] = None
        s["_lu"] = None
        return s

    def _funs(self):
        if self._f is None:
            if self.so:
                self._f = (ca.external("mid_f", self.so), ca.external("mid_fj", self.so))
            else:
                self._f = tuple(ca.Function.deserialize(t) for t in self.ser)
        return self._f

    def _step(self, x, u, h, f, fj):
        """One midpoint step of length ``h``; None when Newton does not converge."""
        import scipy.linalg as sla
        z = x + h * np.asarray(f(x, u)).reshape(-1)
        # the last step's factorization, while the iteration contracts with it
        lu = self._lu[1] if self._lu is not None and self._lu[0] == h else None
        prev = np.inf
        for _ in range(self.max_iter):
            xm = 0.5 * (x + z)
            fresh = lu is None
            if fresh:
                fm, J = fj(xm, u)
            else:
                fm = f(xm, u)
            G = z - x - h * np.asarray(fm).reshape(-1)
            err = float(np.max(np.abs(G)))
            if not np.isfinite(err):
                return None
            if err <= self.tol or (fresh and err >= prev and err <= 1e3 * self.tol):
                return z                                # converged, or at round-off
            if not fresh and err > self.refresh * prev:
                _, J = fj(xm, u)                      # slow contraction: a new Jacobian
                fresh = True
            if fresh:
                lu = sla.lu_factor(self._eye - 0.5 * h * np.asarray(J))
                self._lu = (h, lu)
            prev = err
            z = z - sla.lu_solve(lu, G)
        return None

    def _advance(self, x, u, h, f, fj, depth):
        z = self._step(x, u, h, f, fj)
        if z is not None:
            return z
        if depth >= self.max_cuts:
            return None
        self.cuts += 1
        z = self._advance(x, u, 0.5 * h, f, fj, depth + 1)
        return None if z is None else self._advance(z, u, 0.5 * h, f, fj, depth + 1)

    def sample(self, x, u):
        """Advance one sample interval (``substeps`` steps, each halved recursively up to
        ``max_cuts`` times when Newton fails); NaN when even that fails."""
        f, fj = self._funs()
        x = np.asarray(x, dtype=float).reshape(-1)
        u = np.asarray(u, dtype=float).reshape(-1)
        for _ in range(self.substeps):
            x = self._advance(x, u, self.h, f, fj, 0)
            if x is None:
                return np.full(self.n, np.nan)
        return x

    def __call__(self, X0, U=None, outputs=False):
        X0 = np.atleast_2d(np.asarray(X0, dtype=float))
        k = X0.shape[0]
        out = np.full((k, self.nsteps + 1, self.n), np.nan)
        for j in range(k):
            x = X0[j].copy()
            out[j, 0] = x
            for i in range(self.nsteps):
                u = self.u_eq if U is None else np.asarray(U[j][i], dtype=float)
                x = self.sample(x, u)
                out[j, i + 1] = x
                if not np.all(np.isfinite(x)):
                    break
        if not outputs:
            return out
        if self._hf is None:
            self._hf = ca.Function.deserialize(self.h_ser)
        hm = self._hf.map(self.nsteps + 1)
        ys = []
        for j in range(k):
            # y_0 at u_0, y_{i+1} at the input held over the interval before it
            Uj = (np.tile(self.u_eq, (self.nsteps + 1, 1)) if U is None else
                  np.vstack([np.asarray(U[j], dtype=float)[:1], np.asarray(U[j], dtype=float)]))
            ys.append(np.asarray(hm(out[j].T, Uj.T)).T)
        return out, np.stack(ys)
