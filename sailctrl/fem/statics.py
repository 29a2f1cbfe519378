"""Static equilibrium of a finite-element structure at rest (no input).

A structure file's reference configuration is its equilibrium unless elements are
prestressed (a ``rest_length`` shorter or longer than the nodes' distance); then
:func:`static_equilibrium` finds the positions where the internal and penalty forces
vanish, by Newton's method on the strain energy (a minimum: a backtracking line search on
it, and a small Levenberg shift for the rigid-body and slack-cable directions, so a free
structure keeps its place and orientation to first order).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ConvergenceError

__all__ = ["static_equilibrium", "force_scale"]


def force_scale(structure):
    """The force (N) an equilibrium residual is judged against: the reference tangent's
    largest diagonal entry times the structure's size."""
    K = structure.tangent(structure.q_ref)
    L = max(float(np.max(np.ptp(structure.X, axis=0))), 1e-12)
    return max(float(np.max(np.abs(K.diagonal()), initial=0.0)) * L, 1e-300)


POLISH_STEPS = 3
"""Full Newton steps taken after the tolerance is met while each halves the residual at
least (session 27: the tolerance, scaled by the penalty springs' stiffness, let a
prestressed lattice keep 6.7e-4 N against its 5 N cables, and its reduced model drifted)."""


def _newton_step(s, q, f):
    """``(dq, kmax)``: the Newton step at ``q`` (a small Levenberg shift for rigid-body and
    slack directions, larger where the matrix is singular), or ``(None, kmax)``."""
    n = s.ndof
    K = s.tangent(q)
    kmax = max(float(np.max(np.abs(K.diagonal()))), 1e-300)
    shift = 1e-10 * kmax
    for _ in range(8):                    # a larger shift where the matrix is singular
        try:
            dq = -spla.spsolve((K + shift * sp.identity(n, format="csc")).tocsc(), f)
            if np.all(np.isfinite(dq)):
                return dq, kmax
        except RuntimeError:
            pass
        shift *= 100.0
    return None, kmax


def _polished(s, q, f, res):
    """``q`` after up to :data:`POLISH_STEPS` full Newton steps, each kept only when it at
    least halves ``max |f|`` (quadratic convergence to round-off)."""
    for _ in range(POLISH_STEPS):
        if res == 0.0:
            break
        dq, _ = _newton_step(s, q, f)
        if dq is None:
            break
        q1 = q + dq
        f1 = s.internal_force(q1)
        r1 = float(np.max(np.abs(f1), initial=0.0))
        if not r1 <= 0.5 * res:
            break
        q, f, res = q1, f1, r1
    return q


def static_equilibrium(structure, q0=None, *, rtol=1e-10, max_iter=100, scale=None):
    """Positions ``q`` (flat, ``ndof``) where ``f_int(q) = 0``, from ``q0`` (default the
    reference positions).

    Converged when ``max |f_int| <= rtol * scale`` (``scale``: default
    :func:`force_scale`), then polished by full Newton steps while they halve the residual
    (:data:`POLISH_STEPS`).  Raises :class:`~sailctrl.errors.ConvergenceError` (saying how far
    it got) otherwise.
    """
    s = structure
    q = np.array(s.q_ref if q0 is None else q0, dtype=float).reshape(-1)
    tol = rtol * (force_scale(s) if scale is None else scale)
    energy = s.strain_energy(q)
    for it in range(max_iter):
        f = s.internal_force(q)
        res = float(np.max(np.abs(f), initial=0.0))
        if res <= tol:
            return _polished(s, q, f, res)
        dq, kmax = _newton_step(s, q, f)
        if dq is None:
            break
        t, slope = 1.0, float(f @ dq)
        if slope >= 0:                        # not a descent direction: steepest descent
            dq, slope = -f / kmax, -float(f @ f)
        while t > 1e-10:
            e1 = s.strain_energy(q + t * dq)
            if e1 <= energy + 1e-4 * t * slope:
                break
            t *= 0.5
        q = q + t * dq
        energy = s.strain_energy(q)
    raise ConvergenceError(f"static equilibrium: Newton stopped after {it + 1} iterations "
                           f"with max |f| = {res:.3g} N (tolerance {tol:.3g} N)")
