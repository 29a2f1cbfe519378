"""Energy-momentum time integration of finite-element structures (physics.md section 5).

Implicit midpoint on positions and velocities,

    q1 - q0 = h (v0 + v1) / 2,     M (v1 - v0) = h (F_ext(q_mid, u) - F_alg),

with the algorithmic internal force formed element by element in strain
space, ``F_alg = sum_e B_e(q_mid)^T S_alg,e``: the mean-strain stress
(Simo-Tarnow) on quadratic pieces of the energy, the Gonzalez discrete
gradient elsewhere (slack/taut cables, wrinkling membranes), plus
strain-rate damping ``c (E1 - E0)/h`` and the midpoint force of the linear
penalty springs.  The damping's on/off state (slack cables and film carry none)
is taken at the start of the step: a switch on the midpoint strain would make
the step's equations jump in ``q1`` by the whole damping stress, and Newton
cycles at such a jump without ever converging (it stopped 5 deg nutation runs
of the sail at h = 4 ms).  Undamped and unforced, the step conserves the total
energy up to the Newton tolerance and the linear and angular momentum to
round-off (the strains are frame invariant).

The nonlinear equations are solved by Newton's method in ``q1`` with the
exact sparse Jacobian factorized by SuperLU; a step whose Newton iteration
fails is cut in halves (recursively, up to ``max_cuts`` times) and a
:class:`~sailctrl.errors.ConvergenceError` names the time, the residual
and the elements that switched state when even that fails.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from ..errors import (ConvergenceError, ParameterError, ShapeError, TrajectoryDivergedError,
                      positive_int)
from ..fem.structure import Assembler

__all__ = ["EnergyMomentumIntegrator", "EMMResult", "REVISION", "sample_substeps"]

#: Revision of the step's equations; part of the cache keys of full-order runs, so a change
#: that alters trajectories (not only speed) invalidates runs cached by an older one.
#: 2: the damping's on/off state is the step's start state (was: the midpoint strain's).
#: 3: the sail's damped-Newton fallback is bounded (a step it rescued after more than 100
#: residual evaluations is cut instead); the block LU's round-off differs from SuperLU's.
REVISION = 3


@dataclass
class EMMResult:
    """Result of :meth:`EnergyMomentumIntegrator.integrate`.

    Attributes
    ----------
    t : (nsteps+1,) array
    x : (nsteps+1, n) array
        States ``[q; v]`` at the sample times (rows); rows after a failure are NaN.
    status : str
        ``"success"`` or ``"failed"``.
    message : str
    newton_iterations : (nsteps,) int array
        Newton iterations spent on each sample interval (all sub-steps).
    step_cuts : int
        Number of step halvings after a Newton failure.
    gonzalez : int
        Element-steps that needed the Gonzalez correction (non-smooth energy).
    regime_switches : int
        Element-steps whose state changed (cable taut/slack, membrane taut/wrinkled/slack).
    """

    t: np.ndarray
    x: np.ndarray
    status: str = "success"
    message: str = ""
    newton_iterations: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    step_cuts: int = 0
    gonzalez: int = 0
    regime_switches: int = 0

    @property
    def success(self):
        return self.status == "success"


class _PermutedLU:
    """LU of ``J[p][:, p]`` solving systems in ``J`` (``x[p] = LU^-1 b[p]``)."""

    def __init__(self, lu, p):
        self.lu, self.p = lu, p

    def solve(self, b):
        x = np.empty_like(b)
        x[self.p] = self.lu.solve(b[self.p])
        return x


class _NewtonFailure(Exception):
    def __init__(self, reason, residual, q1, info):
        super().__init__(reason)
        self.reason, self.residual, self.q1, self.info = reason, residual, q1, info


def sample_substeps(dt, max_step):
    """Equal steps of at most ``max_step`` that cover a sample interval ``dt``:
    ``ceil(dt / max_step)`` (1 without ``max_step``)."""
    return 1 if max_step is None else max(1, int(np.ceil(dt / max_step - 1e-9)))


class EnergyMomentumIntegrator:
    """Energy-momentum integrator of a :class:`~sailctrl.fem.structure.Structure`.

    Parameters
    ----------
    structure : Structure
    tol : float
        Newton tolerance on the residual expressed as a displacement,
        ``max |R_i| h^2 / (2 m_i)``, relative to the structure's size (m/m).
    energy_tol : float
        Newton also iterates until the work of the residual over the step,
        ``|R . (q1 - q0)|`` (the step's energy error), is below
        ``energy_tol`` times the energy at the start of the step, or until
        the updates reach the round-off of the coordinates.
    max_iter : int
        Newton iterations per attempt.
    max_cuts : int
        Maximum number of successive step halvings on a Newton failure.
    divergence : float
        A trajectory on which a node gets farther from the structure's mass
        centre than ``divergence`` times the structure's size (or its
        reference distance, if larger) raises TrajectoryDivergedError.
        Measured about the mass centre, so that free motion - a drift, a
        rigid rotation, a single node pushed by its input - is not taken for
        divergence.
    max_step : float, optional
        Largest integration step (s); a sample interval ``dt`` longer than
        this is covered by ``ceil(dt / max_step)`` equal sub-steps.
    linear_solver : {"auto", "block", "superlu"}
        Factorization of the Newton matrix: ``"block"``, the compiled
        node-block LU of :mod:`sailctrl.integrate.blocklu` (needs a C
        compiler; 5x faster than SuperLU on the 1509-DOF sail); ``"superlu"``,
        SciPy's SuperLU; ``"auto"`` (default), the block LU when a compiler is
        found.  Both factorize without pivoting and fall back on SuperLU with
        partial pivoting at a singular pivot.

    Examples
    --------
    >>> integ = EnergyMomentumIntegrator(plant.structure)        # doctest: +SKIP
    >>> res = integ.integrate(plant.x_eq, t_final=1.0, dt=1e-3)  # doctest: +SKIP
    """

    def __init__(self, structure, *, tol=1e-13, max_iter=25, max_cuts=8, divergence=1e3,
                 max_step=None, energy_tol=1e-13, linear_solver="auto"):
        if not tol > 0:
            raise ParameterError(f"tol must be > 0, got {tol!r}")
        max_iter = positive_int("max_iter", max_iter)
        self.s = structure
        self.tol = float(tol)
        self.energy_tol = float(energy_tol)
        self.max_iter = max_iter
        self.max_cuts = int(max_cuts)
        self.divergence = float(divergence)
        self.max_step = None if max_step is None else float(max_step)
        self._order = None                   # fill-reducing order of the Newton matrix
        if linear_solver not in ("auto", "block", "superlu"):
            raise ParameterError("linear_solver must be 'auto', 'block' or 'superlu', got "
                                 f"{linear_solver!r}")
        self.linear_solver = linear_solver
        self._block = None                   # BlockLU of the assembler's pattern (False: none)
        #: ``time.perf_counter()`` value after which :meth:`integrate` stops (None: no budget)
        self.deadline = None
        X = structure.X
        self.L = max(float(np.max(np.ptp(X, axis=0))), 1e-6)
        extra = [structure.springs.K.tocoo()]
        if structure.fext_q_pattern is not None:
            extra.append(structure.fext_q_pattern)
        self.asm = Assembler(structure, extra)
        self._Kpen_half = 0.5 * extra[0].data
        self.stats = {"newton": 0, "cuts": 0, "gonzalez": 0, "switches": 0}
        #: length of the input vector ``u`` (subclasses may add inputs of their own)
        self.ninputs = structure.ninputs

    def _spread(self, q):
        """Largest distance of a node from the structure's mass centre at positions ``q``."""
        s = self.s
        P = np.asarray(q, float).reshape(s.nnodes, s.dim)
        c = s.node_mass @ P / s.node_mass.sum()
        return float(np.sqrt(np.max(np.sum((P - c) ** 2, axis=1))))

    # -- one step ---------------------------------------------------------------------------
    def _residual(self, q0, v0, q1, h, u, caches):
        s = self.s
        qm = 0.5 * (q0 + q1)
        c = 2.0 / (h * h)
        R = c * s.mass * (q1 - q0 - h * v0) + s.springs.force(qm)
        parts = [c * s.mass]
        info = []
        for g, cache in zip(s.groups, caches):
            fe, Ke, gi = g.emm_terms(q0, q1, h, cache=cache)
            R += np.bincount(g.dofs.ravel(), fe.ravel(), minlength=s.ndof)
            parts.append(Ke)
            info.append(gi)
        parts.append(self._Kpen_half)
        # f_ext is linear in u (nothing when u = 0) unless a load acts without input (solar
        # pressure on a structure file's membrane)
        active = (s.ninputs and np.any(u)) or getattr(s, "has_external_load", False)
        if active:
            R -= s.external_force(qm, u)
        if s.fext_q_pattern is not None:
            jv = s.external_jacobian_values(qm, u) if active else None
            parts.append(np.zeros(s.fext_q_pattern.nnz) if jv is None else -0.5 * jv)
        return R, parts, info

    def _factorize(self, J):
        """Sparse LU of the Newton matrix (an object with ``solve(b)``, valid until the next call).

        The compiled block LU (``linear_solver``) when it is available and the
        pivots are regular; otherwise SuperLU, as follows.
        The matrix is structurally symmetric with a strong diagonal (lumped
        mass and each node's own stiffness): SuperLU in symmetric mode on the
        minimum-degree order of ``A + A^T`` without threshold pivoting is 2-3x
        faster than with it (7 vs 14-21 ms on the 1509-DOF sail) and converges
        identically; partial pivoting is the fallback on a zero pivot.

        The fill-reducing order depends on the sparsity pattern only, which
        is the same at every iteration: it is computed once (by SuperLU's
        first factorization) and later matrices are permuted by it and
        factorized in their natural order, which halves the cost (the
        ordering was half of it).
        """
        self.stats["factorizations"] = self.stats.get("factorizations", 0) + 1
        J = J.tocsc()
        blk = self._block_lu()
        if blk and self._assembled(J) and blk.factorize(J.data):
            self.stats["block_lu"] = self.stats.get("block_lu", 0) + 1
            return blk
        return self._superlu(J)

    def _superlu(self, J):
        """SuperLU of the CSC matrix ``J`` (see :meth:`_factorize`)."""
        opts = {"diag_pivot_thresh": 0.0, "options": {"SymmetricMode": True}}
        o = self._order
        same = (o is not None and o["shape"] == J.shape and np.array_equal(o["indptr"], J.indptr)
                and np.array_equal(o["indices"], J.indices))
        try:
            if not same:
                lu = spla.splu(J, permc_spec="MMD_AT_PLUS_A", **opts)
                p = np.argsort(lu.perm_c)
                tag = J.copy()
                tag.data = np.arange(1, J.nnz + 1, dtype=float)
                Tp = tag[p][:, p].tocsc()
                Tp.sort_indices()
                self._order = {"shape": J.shape, "indptr": J.indptr.copy(),
                               "indices": J.indices.copy(), "p": p,
                               "map": Tp.data.astype(np.int64) - 1,
                               "indptr_p": Tp.indptr, "indices_p": Tp.indices}
                return lu
            Jp = sps.csc_matrix((J.data[o["map"]], o["indices_p"], o["indptr_p"]), shape=J.shape)
            return _PermutedLU(spla.splu(Jp, permc_spec="NATURAL", **opts), o["p"])
        except RuntimeError:
            return spla.splu(J)

    def _block_lu(self):
        """The :class:`~sailctrl.integrate.blocklu.BlockLU` of the Newton matrix's pattern
        (created once), or False (``linear_solver='superlu'``, or no compiler)."""
        if self._block is None:
            self._block = False
            if self.linear_solver != "superlu":
                from .blocklu import block_lu
                self._block = block_lu(self.asm.indptr, self.asm.indices, self.s.dim) or False
                if self._block is False and self.linear_solver == "block":
                    raise ParameterError("linear_solver='block' needs a C compiler (none found; "
                                         "set $CC or use 'auto')")
        return self._block

    def _factor_parts(self, parts):
        """The factorized Newton matrix ``sum of parts`` (:meth:`_residual`'s ``parts``):
        assembled straight into the block LU's storage when that is used, else as a sparse
        matrix for :meth:`_factorize`."""
        blk = self._block_lu()
        if not blk:
            return self._factorize(self.asm.assemble(parts))
        if blk._slots is None:
            blk.set_assembly(self.asm.inv, self.asm.sizes)
        self.stats["factorizations"] = self.stats.get("factorizations", 0) + 1
        if blk.factorize_parts(parts):
            self.stats["block_lu"] = self.stats.get("block_lu", 0) + 1
            return blk
        return self._superlu(self.asm.assemble(parts).tocsc())   # a singular block pivot

    def _assembled(self, J):
        """True if ``J`` has the assembler's pattern (the block LU's)."""
        a = self.asm
        return J.shape == (a.n, a.n) and (
            (J.indptr is a.indptr and J.indices is a.indices)
            or (np.array_equal(J.indptr, a.indptr) and np.array_equal(J.indices, a.indices)))

    def step(self, q0, v0, h, u, q_guess=None):
        """One energy-momentum step; returns ``(q1, v1, iterations, info)``.

        Raises ``_NewtonFailure`` (internal) when Newton does not converge.
        """
        s = self.s
        q1 = q0 + h * v0 if q_guess is None else q_guess.copy()
        scale = h * h / (2.0 * s.mass)
        atol = self.tol * self.L
        res = np.inf
        info = None
        caches = [{} for _ in s.groups]
        escale = None
        stagnated = False
        for it in range(self.max_iter + 1):
            R, parts, info = self._residual(q0, v0, q1, h, u, caches)
            res = float(np.max(np.abs(R * scale))) if R.size else 0.0
            if not np.isfinite(res):
                raise _NewtonFailure("non-finite residual", res, q1, info)
            if res <= atol or (stagnated and res <= 1e3 * atol):
                if stagnated:
                    break
                # the energy error of the step is the residual's work: bound it too
                if escale is None:
                    escale = (s.kinetic_energy(v0) + s.springs.energy(q0)
                              + sum(float(np.sum(c["W0"])) for c in caches)) or 1e-300
                if abs(float(R @ (q1 - q0))) <= self.energy_tol * escale:
                    break
            if it == self.max_iter:
                if res <= atol:
                    break
                raise _NewtonFailure(f"no convergence in {self.max_iter} Newton iterations",
                                     res, q1, info)
            try:
                dq = self._factor_parts(parts).solve(-R)
            except RuntimeError as exc:  # singular factor
                raise _NewtonFailure(f"singular Newton matrix ({exc})", res, q1, info) from None
            q1 = q1 + dq
            # an update at the round-off of the coordinates: nothing more to gain
            stagnated = float(np.max(np.abs(dq))) <= 8 * np.finfo(float).eps * (
                float(np.max(np.abs(q1))) + self.L)
        v1 = 2.0 * (q1 - q0) / h - v0
        for g, gi in zip(s.groups, info):
            self.stats["gonzalez"] += int(np.count_nonzero(gi["gonzalez"]))
            self.stats["switches"] += int(np.count_nonzero(gi["regime0"] != gi["regime1"]))
        return q1, v1, it, info

    def _switched(self, info):
        out = []
        for g, gi in zip(self.s.groups, info or []):
            for e in np.nonzero(gi["regime0"] != gi["regime1"])[0][:8]:
                out.append(f"{g.labels[e]} ({g.regime_names[int(gi['regime0'][e])]} -> "
                           f"{g.regime_names[int(gi['regime1'][e])]})")
        return out

    def _advance(self, q, v, t, h, u, depth, acc):
        guess = q + h * v + (0.5 * h * h) * acc if acc is not None else None
        try:
            q1, v1, it, _ = self.step(q, v, h, u, guess)
            self.stats["newton"] += it
            return q1, v1, (v1 - v) / h
        except _NewtonFailure as fail:
            if depth >= self.max_cuts:
                switched = self._switched(fail.info)
                R = fail.residual
                raise ConvergenceError(
                    f"energy-momentum step failed at t = {t:.9g} s (step {h:.3g} s after "
                    f"{depth} cuts): {fail.reason}; residual {R:.3g} m (tolerance "
                    f"{self.tol * self.L:.3g} m); elements switching state: "
                    f"{', '.join(switched) if switched else 'none'}") from None
            self.stats["cuts"] += 1
            q, v, acc = self._advance(q, v, t, 0.5 * h, u, depth + 1, None)
            return self._advance(q, v, t + 0.5 * h, 0.5 * h, u, depth + 1, acc)

    # -- trajectories -----------------------------------------------------------------------
    def substeps(self, dt):
        """Equal steps that cover a sample interval ``dt`` (:func:`sample_substeps`)."""
        return sample_substeps(dt, self.max_step)

    def integrate(self, x0, t_final, dt, u=None, t0=0.0, raise_errors=True, run=""):
        """Integrate from ``x0`` over ``[t0, t0 + t_final]`` with samples every ``dt``.

        Parameters
        ----------
        x0 : (2 ndof,) array
        t_final, dt : float
            Horizon and step (s); ``round(t_final/dt)`` steps are taken.
        u : array_like or callable, optional
            Constant input (default zeros) or ``u(t, x)``, evaluated at every
            sample time from the current state and held until the next
            sample (zero-order hold, the feedback form).
        raise_errors : bool
            Raise ConvergenceError / TrajectoryDivergedError (default), or
            return a result with ``status = "failed"`` and NaN rows.
        run : str
            Label of the run for error messages.

        Returns
        -------
        EMMResult
        """
        s = self.s
        n = 2 * s.ndof
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (n,):
            raise ShapeError(f"x0 must have shape ({n},), got {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ShapeError("x0 must be finite")
        if not (t_final > 0 and dt > 0):
            raise ParameterError(f"t_final and dt must be > 0, got t_final={t_final!r}, dt={dt!r}")
        nsteps = int(round(t_final / dt))
        if nsteps < 1:
            raise ParameterError(f"t_final={t_final!r} is shorter than one step dt={dt!r}")
        ufun = u if callable(u) else None
        nu = self.ninputs
        uc = np.zeros(nu) if u is None or callable(u) else np.asarray(u, float).reshape(-1)
        if ufun is None and uc.shape != (nu,):
            raise ShapeError(f"u must have shape ({nu},), got {uc.shape}")
        t = t0 + dt * np.arange(nsteps + 1)
        X = np.full((nsteps + 1, n), np.nan)
        X[0] = x0
        iters = np.zeros(nsteps, dtype=int)
        q, v = x0[:s.ndof].copy(), x0[s.ndof:].copy()
        acc = None
        stats0 = dict(self.stats)
        status, message = "success", f"{nsteps} samples of {dt:g} s"
        bound = self.divergence * max(self.L, self._spread(s.q_ref))
        nsub = self.substeps(dt)
        hs = dt / nsub
        for k in range(nsteps):
            if ufun is not None:
                uk = np.asarray(ufun(t[k], X[k]), dtype=float).reshape(-1)
                if uk.shape != (nu,) or not np.all(np.isfinite(uk)):
                    raise ShapeError(f"u(t, x) must return {nu} finite values, got "
                                     f"{uk!r} at t = {t[k]:g} s")
            else:
                uk = uc
            n0 = self.stats["newton"]
            try:
                if self.deadline is not None and time.perf_counter() > self.deadline:
                    raise ConvergenceError(f"{run + ': ' if run else ''}wall-clock budget "
                                           f"exceeded at t = {t[k]:.6g} s")
                for j in range(nsub):
                    q, v, acc = self._advance(q, v, t[k] + j * hs, hs, uk, 0, acc)
                if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
                    raise TrajectoryDivergedError(
                        f"{run + ': ' if run else ''}state became non-finite at t = {t[k + 1]:.6g} s",
                        run=run, time=float(t[k + 1]))
                dev = self._spread(q)
                if dev > bound:
                    raise TrajectoryDivergedError(
                        f"{run + ': ' if run else ''}trajectory diverged at t = {t[k + 1]:.6g} s: "
                        f"a node is {dev:.3g} m from the structure's mass centre, more than "
                        f"{bound:.3g} m ({self.divergence:g} x the structure size)", run=run,
                        time=float(t[k + 1]))
            except (ConvergenceError, TrajectoryDivergedError) as exc:
                if raise_errors:
                    if isinstance(exc, ConvergenceError) and run:
                        raise ConvergenceError(f"{run}: {exc}") from None
                    raise
                status, message = "failed", str(exc)
                break
            iters[k] = self.stats["newton"] - n0
            X[k + 1, :s.ndof], X[k + 1, s.ndof:] = q, v
        return EMMResult(t=t, x=X, status=status, message=message, newton_iterations=iters,
                         step_cuts=self.stats["cuts"] - stats0["cuts"],
                         gonzalez=self.stats["gonzalez"] - stats0["gonzalez"],
                         regime_switches=self.stats["switches"] - stats0["switches"])
