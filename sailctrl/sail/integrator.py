"""The sail's energy-momentum integrator: the engine's step with a rigid-rotation predictor,
a damped-Newton fallback for regime switches and solar pressure at the midpoint.

(Split out of :mod:`sailctrl.sail.plant` in session 21, which re-exports
:class:`SailIntegrator`.)
"""

from __future__ import annotations

import numpy as np

from ..integrate.energy_momentum import EnergyMomentumIntegrator, _NewtonFailure
from .equilibrium import _rotate

__all__ = ["SailIntegrator"]


class SailIntegrator(EnergyMomentumIntegrator):
    """The engine's energy-momentum step with a rigid-rotation predictor (and solar pressure).

    The engine's Newton iteration starts from ``q0 + h v0`` (plus half the last
    acceleration): for a sail turning 6 deg per step that straight-line guess
    stretches the hub's penalty links by ~1e-3, and Newton spends five or six
    iterations turning the craft back.  Here the guess is the rigid motion of
    the whole craft (angular velocity ``I^-1 H`` about the mass centre, applied
    exactly) plus the deformation velocity: the same equations and fixed point,
    about half the iterations.

    Once a step of the same size has been taken from the previous state, the
    deformation is extrapolated instead (linearly, in the frame turning with the
    craft): ``r1 = 2 r0 - Rh r-1`` with ``r`` the positions about the mass centre
    and ``Rh`` the rigid rotation over the step.  The midpoint rule's velocities
    of the stiff, light film nodes alternate from step to step, so ``h vdef``
    carries that noise into the guess; positions do not.  The film works at
    strains of ~1e-6, so a guess off by microns puts hundreds of triangles in
    the wrong taut/wrinkled/slack state and Newton cycles; the extrapolated
    guess cut the Newton iterations per step from 12.4 to 7.3 and the wall time
    2.7x (default mesh, 300 s, 1 deg nutation; same trajectory to the tolerance).

    Solar pressure (when on) is added at the midpoint; its dependence on the
    configuration is left out of the Newton matrix (forces ~1e-4 N against
    element stiffnesses of 1e4 N/m).
    """

    def __init__(self, structure, srp=None, rigid_nodes=None, **kw):
        super().__init__(structure, **kw)
        self.srp = srp
        # hub torques, then one reflectivity control per device set
        self.ninputs = structure.ninputs + (len(srp.sets) if srp is not None else 0)
        self._m = structure.node_mass
        self._M = float(np.sum(self._m))
        self._rigid = None if rigid_nodes is None else np.asarray(rigid_nodes, dtype=int)
        #: extrapolate the deformation from the last step (False: rigid motion + h vdef only)
        self.extrapolate = True
        #: residual evaluations the damped-Newton fallback may spend before the step is cut
        self.damped_budget = 100
        #: ``(h, q_start, q_end)`` of the last accepted step (for the extrapolated guess)
        self._last = None

    @staticmethod
    def _rigid_motion(X, V, m, h):
        """Positions after ``h`` of the rigid motion that best fits nodes ``X, V``.

        Angular velocity ``I^-1 H`` about the mass centre (applied as an exact
        rotation), translation by the mass centre's velocity; returns the
        predicted positions, the velocity left over (deformation), the mass
        centre and the rotation vector ``h w`` of the step.
        """
        M = float(np.sum(m))
        c = m @ X / M
        vc = m @ V / M
        r = X - c
        H = np.sum(np.cross(r, m[:, None] * (V - vc)), axis=0)
        I = np.eye(3) * np.sum(m * np.sum(r * r, 1)) - np.einsum("i,ij,ik->jk", m, r, r)
        w = np.linalg.solve(I, H)
        vdef = V - vc - np.cross(w, r)
        return c + vc * h + _rotate(r, h * w), vdef, c, h * w

    def _predict(self, q0, v0, h):
        X = q0.reshape(-1, 3)
        V = v0.reshape(-1, 3)
        P, vdef, c, wh = self._rigid_motion(X, V, self._m, h)
        last = self._last
        if (self.extrapolate and last is not None and last[0] == h
                and np.array_equal(last[2], q0)):
            # extrapolate the deformation in the turning frame: r1 = 2 r0 - Rh r-1
            Xp = last[1].reshape(-1, 3)
            cp = self._m @ Xp / self._M
            P = P + _rotate(X - c - _rotate(Xp - cp, wh), wh)
        else:
            P = P + h * vdef
        if self._rigid is not None:
            # the hub and its anchors move as one rigid body of their own (the craft's mean
            # rotation differs from the hub's by the nutation wobble): predict them exactly so
            # the stiff links start unstretched.
            i = self._rigid
            P[i] = self._rigid_motion(X[i], V[i], self._m[i], h)[0]
        return P.reshape(-1)

    def step(self, q0, v0, h, u, q_guess=None):
        guess = self._predict(q0, v0, h)
        try:
            out = super().step(q0, v0, h, u, guess)
        except _NewtonFailure:
            self.stats["damped"] = self.stats.get("damped", 0) + 1
            out = self._damped_step(q0, v0, h, u, guess)
        self._last = (h, q0.copy(), out[0].copy())
        return out

    def _damped_step(self, q0, v0, h, u, guess):
        """Newton with a backtracking line search on the residual, for regime-switch cycling.

        When cables go slack/taut or triangles switch between taut, wrinkled
        and slack during the iteration, plain Newton on the piecewise-smooth
        residual can cycle (physics.md section 10).  This fallback takes the
        same Newton direction (the engine's residual and Newton matrix) but
        halves the step until ``max |R| h^2/(2m)`` decreases; it accepts at the
        engine's tolerance, or at ten times it once the iteration stagnates.
        It gives up (and the engine cuts the step as usual) when ten halvings
        find no decrease or after ``damped_budget`` residual evaluations: a
        fallback that fails used to spend ~440 (60 iterations of 10-halving
        searches) before the cut that saved the step anyway - 28 % of a 200 s
        run's residual evaluations on two steps of the default sail.  The budget
        is 100, not less: at 40, steps the fallback would have rescued were cut
        instead, and the coarse V-tether sail's 5 deg rate-feedback run (0.5 s
        steps) no longer settled below 0.1 deg within 1000 s, while 100, 200 or
        no budget all settle at 680 s, as does the run at 0.25 s steps (677 s,
        no fallbacks): the halved steps after a cut are not the better answer.
        """
        s = self.s
        scale = h * h / (2.0 * s.mass)
        atol = self.tol * self.L
        q1 = guess.copy()
        caches = [{} for _ in s.groups]
        R, parts, info = self._residual(q0, v0, q1, h, u, caches)
        res = float(np.max(np.abs(R * scale)))
        best = res
        stall = 0
        evals = 1
        for it in range(1, 61):
            if res <= atol or (stall >= 4 and res <= 10 * atol):
                v1 = 2.0 * (q1 - q0) / h - v0
                for gi in info:
                    self.stats["gonzalez"] += int(np.count_nonzero(gi["gonzalez"]))
                    self.stats["switches"] += int(np.count_nonzero(gi["regime0"] != gi["regime1"]))
                return q1, v1, it, info
            try:
                dq = self._factor_parts(parts).solve(-R)
            except RuntimeError:
                break
            alpha = 1.0
            for _ in range(10):
                qt = q1 + alpha * dq
                Rt, pt, it_info = self._residual(q0, v0, qt, h, u, caches)
                evals += 1
                rt = float(np.max(np.abs(Rt * scale)))
                if np.isfinite(rt) and rt < res:
                    break
                alpha *= 0.5
            else:
                raise _NewtonFailure("the damped Newton fallback's line search found no "
                                     "decrease", res, q1, info)
            if evals > self.damped_budget:
                raise _NewtonFailure(f"no convergence of the damped Newton fallback within "
                                     f"{self.damped_budget} residual evaluations", res, q1, info)
            q1, R, parts, info, res = qt, Rt, pt, it_info, rt
            stall = stall + 1 if res > 0.5 * best else 0
            best = min(best, res)
        raise _NewtonFailure("no convergence of the damped Newton fallback", res, q1, info)

    def _residual(self, q0, v0, q1, h, u, caches):
        nt = self.s.ninputs
        R, parts, info = super()._residual(q0, v0, q1, h, u[:nt], caches)
        if self.srp is not None:
            R = R - self.srp.force(0.5 * (q0 + q1), u[nt:])
        return R, parts, info
