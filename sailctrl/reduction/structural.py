"""Reduction of finite-element plants: a reduced, energy-consistent energy-momentum step.

For a finite-element plant (:class:`~sailctrl.fem.plant.FEPlant`, state
``x = [q; v]``, constant lumped mass ``M``) and a configuration basis
``Phi`` (``nq x k``, e.g. POD modes of nodal displacements), the reduced
coordinates are ``q = q_eq + Phi r``, ``v = Phi s``.  The continuous reduced
model is the Lagrangian (second-order) Galerkin projection of
:func:`~sailctrl.reduction.mechanical_projection`::

    (Phi^T M Phi) r'' = Phi^T (F_ext(q, u) - F_int(q, v))

which :func:`sailctrl.simulate` integrates by Runge-Kutta like any
reduced model (the seed's choice).  :class:`ReducedEMM` carries the same
continuous model and, in addition, integrates it by the *reduced*
energy-momentum step (beyond the seed, whose RK-integrated case-1 model
diverged)::

    r1 - r0 = h (s0 + s1) / 2
    Mr (s1 - s0) = h Phi^T (F_ext(q_mid, u) - F_alg(q0, q1))

``Mr = Phi^T M Phi``, ``q_i = q_eq + Phi r_i`` and ``F_alg`` the full
model's element-wise discrete-gradient internal force (physics.md Sec. 5),
evaluated by the plant's own
:class:`~sailctrl.integrate.EnergyMomentumIntegrator` (its residual and
Jacobian assembly are reused, no kernel is rewritten).  Eliminating ``s1``,
the step is Newton's method on ``Phi^T R(q0, Phi s0, q_eq + Phi r1) = 0``
with ``R`` the full step's residual and the reduced Jacobian
``Phi^T J Phi``.

Because ``F_alg . (q1 - q0) = W(q1) - W(q0)`` for *any* pair of
configurations, the reduced step conserves the full model's total energy
``E(x_eq + [Phi r; Phi s])`` exactly when undamped and unforced (up to the
Newton tolerance: the step's energy error is the residual's work
``Rr . (r1 - r0)``, which Newton bounds).  Linear and angular momentum are
conserved only if the basis contains the rigid translations/rotations and
their test functions (in general they are not: the projected force is not
frame invariant).  With damping, energy never grows.

The cost per step is that of the full element evaluation (no
hyper-reduction here; ECSW would be the next step), so the speed-up over
the full energy-momentum integration comes only from the smaller Newton
system and, with a basis that drops the stiff modes, from fewer Newton
iterations or longer steps.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import ConvergenceError, ParameterError, ShapeError
from ..integrate.energy_momentum import sample_substeps
from ..systems import check_vector
from .mechanical import mechanical_projection
from .rom import ReducedModel

__all__ = ["ReducedEMM", "reduced_energy_momentum", "configuration_pod",
           "balanced_configuration_basis"]


class _Failure(Exception):
    def __init__(self, reason, residual):
        super().__init__(reason)
        self.reason, self.residual = reason, residual


def _fe_plant(plant):
    for attr in ("structure", "integrator", "x_eq"):
        if not hasattr(plant, attr):
            raise ParameterError(f"plant must be a finite-element plant (sailctrl.fem.FEPlant "
                                 f"with .{attr}), got {type(plant).__name__}")
    return plant


class ReducedEMM(ReducedModel):
    """Galerkin reduced FE model ``q = q_eq + Phi r`` with a reduced energy-momentum integrator.

    A :class:`~sailctrl.reduction.ReducedModel` (so a
    ``control.NonlinearIOSystem`` with state ``z = [r; s]``, ``s = r'``):
    ``dynamics``/``output``/``to_casadi`` are those of
    :func:`~sailctrl.reduction.mechanical_projection` with the plant's
    lumped masses.  :func:`sailctrl.simulate` on it uses the reduced
    energy-momentum step (hook ``_simulate``); :attr:`rk_model` is the same
    continuous model without the hook, for Runge-Kutta.  ``save()`` writes
    the continuous model only (``load_rom`` then gives a plain
    :class:`ReducedModel`, integrated by Runge-Kutta); pickling keeps the
    plant and the basis, hence the reduced energy-momentum step.

    Parameters
    ----------
    plant : FEPlant
    basis : array_like (nq, k)
        Configuration basis ``Phi`` (independent columns; need not be orthonormal).
    x_eq : array_like (2 nq,), optional
        Offset (default ``plant.x_eq``); its velocity part must be zero.
    tol : float, optional
        Newton tolerance as a displacement relative to the structure size:
        ``max |Phi Mr^-1 Rr| h^2 / 2 <= tol * L`` (default: the plant's
        integrator ``tol``).
    energy_tol : float, optional
        Newton also iterates until the step's energy error
        ``|Rr . (r1 - r0)|`` is below ``energy_tol`` times the energy at the
        step's start (default: the plant integrator's), or the updates reach
        round-off.
    max_iter, max_cuts : int
        Newton iterations per attempt; successive step halvings on failure.
    max_step : float, optional
        Largest step (default: the plant integrator's ``max_step``); a
        sample interval is cut into equal sub-steps no longer than this.
    divergence : float
        A node farther than ``divergence`` x the structure size from its
        reference ends the run (status -1).
    name : str, optional

    Attributes
    ----------
    plant, Phi, Mr (reduced mass), q_eq, nq, k, rk_model

    Examples
    --------
    >>> import numpy as np, sailctrl
    >>> from sailctrl.reduction import reduced_energy_momentum
    >>> plant = sailctrl.load_model("gossamer_case2")
    >>> remm = reduced_energy_momentum(plant, np.eye(plant.ndof))   # Phi = I: the full EMM
    >>> remm.nstates == plant.nstates
    True
    """

    def __init__(self, plant, basis, x_eq=None, *, tol=None, energy_tol=None, max_iter=25,
                 max_cuts=8, max_step=None, divergence=1e3, name=None):
        plant = _fe_plant(plant)
        s = plant.structure
        nq = s.ndof
        Phi = np.array(basis, dtype=float)
        if Phi.ndim == 1:
            Phi = Phi.reshape(-1, 1)
        if Phi.ndim != 2 or Phi.shape[0] != nq or not 1 <= Phi.shape[1] <= nq:
            raise ShapeError(f"basis must have shape ({nq}, k) with 1 <= k <= {nq} (configuration "
                             f"modes as columns), got {np.shape(basis)}")
        if not np.all(np.isfinite(Phi)):
            raise ShapeError("basis must be finite")
        x_eq = plant.x_eq if x_eq is None else check_vector(x_eq, 2 * nq, "x_eq")
        if np.max(np.abs(x_eq[nq:])) > 0:
            raise ParameterError("x_eq must be at rest (zero velocity part) for a configuration "
                                 "basis")
        base = plant.name or "fe"
        rom = mechanical_projection(plant, Phi, mass=s.mass, x_eq=x_eq,
                                    name=name or f"{base}_remm{Phi.shape[1]}")
        z, u, zdot, y = rom.symbols()
        integ = plant.integrator
        super().__init__(
            z, u, zdot, y, V=rom.V, W=rom.W, x_eq=rom.x_eq, u_eq=plant.u_eq, method="reduced_emm",
            inputs=list(plant.input_labels), outputs=list(plant.output_labels),
            full_state_labels=list(plant.state_labels), name=rom.name, dt_hint=plant.dt_hint,
            notes=[], model_file=getattr(plant, "model_file", None),
            meta={**rom.meta, "reduction": "reduced_emm", "full_model": plant.name})
        self.rk_model = rom
        self.plant = plant
        self.Phi = Phi
        self.nq, self.k = nq, Phi.shape[1]
        self.q_eq = x_eq[:nq].copy()
        self.Mr = Phi.T @ (s.mass[:, None] * Phi)
        self._Mr_inv = np.linalg.inv(self.Mr)
        self.tol = integ.tol if tol is None else float(tol)
        self.energy_tol = integ.energy_tol if energy_tol is None else float(energy_tol)
        self.max_iter, self.max_cuts = int(max_iter), int(max_cuts)
        self.max_step = integ.max_step if max_step is None else float(max_step)
        self.divergence = float(divergence)
        self._opts = dict(tol=tol, energy_tol=energy_tol, max_iter=max_iter, max_cuts=max_cuts,
                          max_step=max_step, divergence=divergence, name=name)
        self.stats = {"newton": 0, "cuts": 0, "gonzalez": 0, "switches": 0}
        self._C, self._y0 = s.output_matrix()

    # -- conversions ------------------------------------------------------------------
    def full_state(self, z):
        """Full state ``[q_eq + Phi r; Phi s]`` of reduced states (rows allowed)."""
        return self.reconstruct(z)

    def energy(self, z):
        """Total energy (J) of the full model at the reconstructed state(s)."""
        return self.plant.energy(self.reconstruct(z))

    # -- the reduced step -------------------------------------------------------------
    def step(self, r0, s0, h, u, r_guess=None):
        """One reduced energy-momentum step; returns ``(r1, s1, iterations)``."""
        integ, st = self.plant.integrator, self.plant.structure
        Phi = self.Phi
        q0 = self.q_eq + Phi @ r0
        v0 = Phi @ s0
        r1 = r0 + h * s0 if r_guess is None else r_guess.copy()
        caches = [{} for _ in st.groups]
        atol = self.tol * integ.L
        escale = None
        stagnated = False
        uu = np.zeros(st.ninputs) if u is None else u
        for it in range(self.max_iter + 1):
            q1 = self.q_eq + Phi @ r1
            R, parts, info = integ._residual(q0, v0, q1, h, uu, caches)
            Rr = Phi.T @ R
            res = float(np.max(np.abs(Phi @ (self._Mr_inv @ Rr)))) * 0.5 * h * h
            if not np.isfinite(res):
                raise _Failure("non-finite residual", res)
            if res <= atol or (stagnated and res <= 1e3 * atol):
                if stagnated:
                    break
                if escale is None:
                    escale = (0.5 * float(s0 @ self.Mr @ s0) + st.springs.energy(q0)
                              + sum(float(np.sum(c["W0"])) for c in caches)) or 1e-300
                if abs(float(Rr @ (r1 - r0))) <= self.energy_tol * escale:
                    break
            if it == self.max_iter:
                if res <= atol:
                    break
                raise _Failure(f"no convergence in {self.max_iter} Newton iterations", res)
            J = integ.asm.assemble(parts)
            Jr = Phi.T @ (J @ Phi)
            try:
                dr = np.linalg.solve(Jr, -Rr)
            except np.linalg.LinAlgError as exc:
                raise _Failure(f"singular reduced Newton matrix ({exc})", res) from None
            r1 = r1 + dr
            stagnated = float(np.max(np.abs(Phi @ dr))) <= 8 * np.finfo(float).eps * (
                float(np.max(np.abs(q1))) + integ.L)
        s1 = 2.0 * (r1 - r0) / h - s0
        for gi in info:
            self.stats["gonzalez"] += int(np.count_nonzero(gi["gonzalez"]))
            self.stats["switches"] += int(np.count_nonzero(gi["regime0"] != gi["regime1"]))
        return r1, s1, it

    def _advance(self, r, s, t, h, u, depth, acc):
        guess = r + h * s + (0.5 * h * h) * acc if acc is not None else None
        try:
            r1, s1, it = self.step(r, s, h, u, guess)
            self.stats["newton"] += it
            return r1, s1, (s1 - s) / h
        except _Failure as fail:
            if depth >= self.max_cuts:
                raise ConvergenceError(
                    f"reduced energy-momentum step failed at t = {t:.9g} s (step {h:.3g} s after "
                    f"{depth} cuts): {fail.reason}; residual {fail.residual:.3g} m") from None
            self.stats["cuts"] += 1
            r, s, acc = self._advance(r, s, t, 0.5 * h, u, depth + 1, None)
            return self._advance(r, s, t + 0.5 * h, 0.5 * h, u, depth + 1, acc)

    def integrate(self, z0, t_final, dt, u=None, *, raise_errors=False):
        """Reduced energy-momentum run from ``z0 = [r0; s0]``.

        Parameters
        ----------
        z0 : (2k,) array
        t_final, dt : float
            Horizon and sample step; samples are sub-stepped to ``max_step``.
        u : None, array (m,) or callable ``u(t, y)``
            ``None`` holds ``u_eq``; a callable is evaluated at every sample
            from the current output and held (zero-order hold).
        raise_errors : bool
            Raise ConvergenceError on a Newton failure (default: stop and
            report status -1).

        Returns
        -------
        SimulationResult
            ``.x`` the reduced states ``z`` (rows), ``.y`` the outputs;
            ``.info`` has the wall time, Newton counts, step cuts, the
            Gonzalez corrections and regime switches.
        """
        from ..simulation import SimulationResult
        k, m = self.k, self.ninputs
        z0 = check_vector(z0, 2 * k, "z0")
        if not (t_final > 0 and dt > 0):
            raise ParameterError(f"t_final and dt must be > 0, got {t_final!r}, {dt!r}")
        nsteps = int(round(t_final / dt))
        if nsteps < 1:
            raise ParameterError(f"t_final={t_final!r} is shorter than one step dt={dt!r}")
        ufun = u if callable(u) else None
        uc = self.u_eq if u is None or callable(u) else check_vector(u, m, "u")
        t = dt * np.arange(nsteps + 1)
        Z = np.full((nsteps + 1, 2 * k), np.nan)
        U = np.zeros((nsteps + 1, m))
        Z[0] = z0
        r, s = z0[:k].copy(), z0[k:].copy()
        nsub = sample_substeps(dt, self.max_step)
        hs = dt / nsub
        acc = None
        stats0 = dict(self.stats)
        iters = np.zeros(nsteps, dtype=int)
        status, message = 0, f"{nsteps} samples of {dt:g} s"
        L = self.plant.integrator.L
        wall = time.perf_counter()
        last = nsteps + 1
        for i in range(nsteps):
            if ufun is not None:
                x = self.reconstruct(Z[i])
                uk = check_vector(ufun(t[i], self._C @ x + self._y0), m, "u(t, y)")
            else:
                uk = uc
            U[i] = uk
            n0 = self.stats["newton"]
            try:
                for j in range(nsub):
                    r, s, acc = self._advance(r, s, t[i] + j * hs, hs, uk, 0, acc)
            except ConvergenceError as exc:
                if raise_errors:
                    raise
                status, message, last = -1, str(exc), i + 1
                break
            q = self.q_eq + self.Phi @ r
            dev = float(np.max(np.abs(q - self.plant.structure.q_ref)))
            if not (np.all(np.isfinite(r)) and np.all(np.isfinite(s))) or dev > self.divergence * L:
                status, last = -1, i + 1
                message = (f"reduced trajectory diverged at t = {t[i + 1]:.6g} s (a node moved "
                           f"{dev:.3g} m from its reference)")
                break
            iters[i] = self.stats["newton"] - n0
            Z[i + 1, :k], Z[i + 1, k:] = r, s
        wall = time.perf_counter() - wall
        U[-1] = U[-2] if nsteps else uc
        Z, U, t = Z[:last], U[:last], t[:last]
        Y = self.reconstruct(Z) @ self._C.T + self._y0 if len(self._y0) else np.zeros((last, 0))
        info = {"method": "reduced energy-momentum", "dt": dt, "substeps": nsub,
                "newton_iterations": iters[:max(last - 1, 0)],
                "step_cuts": self.stats["cuts"] - stats0["cuts"],
                "gonzalez": self.stats["gonzalez"] - stats0["gonzalez"],
                "regime_switches": self.stats["switches"] - stats0["switches"],
                "wall_time": wall}
        return SimulationResult(t, Z, Y, U, list(self.state_labels), list(self.input_labels),
                                list(self.output_labels), status,
                                "ok" if status == 0 else message, info)

    def _simulate(self, t_final, dt, x0, u=None, progress=False):
        """Hook of :func:`sailctrl.simulate` (``x0`` is the reduced state)."""
        return self.integrate(x0, t_final, dt, u=u)

    # -- pickling: the plant (by its spec) and the basis --------------------------------
    def __getstate__(self):
        return {"plant": self.plant, "Phi": self.Phi, "x_eq": self.x_eq, "opts": self._opts}

    def __setstate__(self, state):
        ReducedEMM.__init__(self, state["plant"], state["Phi"], state["x_eq"], **state["opts"])

    def __repr__(self):
        return (f"<ReducedEMM {self.name}: {self.k} of {self.nq} configuration coordinates "
                f"({self.nstates} of {self.full_nstates} states), reduced energy-momentum step>")


def reduced_energy_momentum(plant, basis, x_eq=None, **options):
    """The reduced energy-momentum model of a finite-element plant on ``basis``.

    ``sailctrl.simulate(result, ...)`` integrates it by the reduced
    energy-momentum step; ``sailctrl.simulate(result.rk_model, ...)`` by
    Runge-Kutta.  See :class:`ReducedEMM` for the options.
    """
    return ReducedEMM(plant, basis, x_eq, **options)


def configuration_pod(plant, X, order=None, energy=None, *, x_eq=None, center=False):
    """POD (empirical eigenvectors) of the configuration part of FE trajectories.

    Parameters
    ----------
    plant : FEPlant
    X : array_like (S, 2 nq) or (runs, S, 2 nq)
        Full states as rows (``SimulationResult.x``, ``free_response`` output).
    order, energy : optional
        As in :func:`sailctrl.pod`.
    x_eq : array_like, optional
        Offset (default ``plant.x_eq``); snapshots are ``q - q_eq``.
    center : bool
        Also subtract the snapshot mean (the seed's centering).  The default
        ``False`` keeps the mean deviation in the basis so that the offset
        ``q_eq`` (and initial states away from it) stay representable.

    Returns
    -------
    basis : (nq, r) orthonormal
    sv : all singular values of the snapshot matrix
    """
    from .pod import pod
    nq = plant.structure.ndof
    X = np.asarray(X, dtype=float).reshape(-1, 2 * nq)
    xe = plant.x_eq if x_eq is None else check_vector(x_eq, 2 * nq, "x_eq")
    D = (X[:, :nq] - xe[:nq]).T
    return pod(D, order=order, energy=energy, center=center)


def balanced_configuration_basis(rom, order, nq=None):
    """Configuration basis for the reduced EMM from a balanced first-order ROM.

    The balancing trial basis ``V`` (``2 nq x K``) mixes positions and
    velocities; a lightly damped mode takes a pair of balanced vectors whose
    position and velocity blocks span nearly the same mode shape.  This
    returns the ``order`` leading left singular vectors of
    ``[V_q, V_v] diag(sqrt(hsv), sqrt(hsv))`` (the position and velocity
    blocks of the kept balanced vectors, weighted by their Hankel values):
    an orthonormal ``nq x order`` configuration basis, typically
    ``order = K / 2``.
    """
    V = np.asarray(rom.V, dtype=float)
    nq = V.shape[0] // 2 if nq is None else int(nq)
    K = V.shape[1]
    if not 1 <= order <= min(nq, 2 * K):
        raise ParameterError(f"order must be between 1 and {min(nq, 2 * K)}, got {order}")
    w = np.ones(K) if rom.hsv is None else np.sqrt(np.asarray(rom.hsv)[:K])
    A = np.hstack([V[:nq] * w, V[nq:] * w])
    # velocity blocks are in m/s, positions in m: balance the two blocks' norms
    nqn, nvn = np.linalg.norm(V[:nq] * w), np.linalg.norm(V[nq:] * w)
    if nqn > 0 and nvn > 0:
        A = np.hstack([V[:nq] * w / nqn, V[nq:] * w / nvn])
    U, sv, _ = np.linalg.svd(A, full_matrices=False)
    return U[:, :order]
