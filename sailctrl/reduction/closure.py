"""Relaxed-membrane closure of film-frame models: the part of the membrane's nonlinearity
that the full plant keeps, restored to the linearized membrane.

Why (issue 5, session 15, default mesh, 0.01-0.03 N m x 10 s hub-torque pulses): the
film-frame model's membrane is its tangent about the spinning equilibrium, so its nutation
stiffens with amplitude only through the tethers and kinematics -- 85 % of what the full
plant does (nutation frequency 0.08171 rad/s at small amplitude; after a 0.02 N m pulse the
plant's is 0.08370, the model's 0.08340).  The membrane itself stiffens quartically as it
deflects, but the full film relaxes most of that by moving in plane, and the model's few
out-of-plane shapes cannot: kept unrelaxed (nonlinear on the shapes) it stiffens twice too
much (0.0840).  The closure keeps a fraction ``alpha`` of the unrelaxed nonlinearity::

    E_membrane(eta) = f0 . eta + eta K eta / 2 + alpha * (E3(eta) + E4(eta)),

``E3 + E4`` the cubic and quartic part of the linearized groups' strain energy along the
shapes (:class:`MembranePolynomial`, fitted to their element forces; exact to the fit's
1e-5), and ``alpha`` the least-squares fraction of it in the full plant's own projected
membrane force on the training runs' film-frame snapshots, with the linear coupling to
the shapes left out of the model regressed out alongside (:func:`relaxation_factor`).
Measured: alpha = 0.29 (6 balanced shapes; 0.27 from training at twice the impulse; 0.38 for
12 shapes), nutation frequency after the 0.02 N m pulse 0.08368 rad/s (plant 0.08370).
It is a conservative potential of ``eta``: the model keeps energy and angular momentum.
What it does not do: follow the membrane into wrinkling (at 0.1 N m pulses the plant's
membrane relaxes further and the closure over-stiffens), see README.
"""

from __future__ import annotations

import itertools
from math import comb

import numpy as np

from ..errors import ParameterError, ShapeError, finite_number, positive_int

__all__ = ["MembranePolynomial", "RelaxedMembrane", "given_alpha", "group_forces", "ray_margin",
           "relaxation_factor", "relaxed_membrane", "MAX_SHAPES"]

#: Shapes up to which the polynomial is fitted (12 shapes: 1729 coefficients).
MAX_SHAPES = 12


def group_forces(structure, groups, q):
    """Internal force vector ``(ndof,)`` of the named element groups at positions ``q``."""
    out = np.zeros(structure.ndof)
    for g in structure.groups:
        if g.name in groups and g.nel:
            np.add.at(out, g.dofs.ravel(), g.element_forces(q).ravel())
    return out


class MembranePolynomial:
    """Cubic + quartic polynomial ``E(eta)`` in ``x = eta / scale`` (all monomials of
    degree 3 and 4, coefficients ``coef``).

    ``energy`` takes NumPy arrays or CasADi symbols (the same expression in both), so the
    exported model evaluates what was fitted.
    """

    def __init__(self, scale, coef):
        self.scale = np.asarray(scale, dtype=float)
        self.k = len(self.scale)
        self.monomials = _monomials(self.k)
        self.coef = np.asarray(coef, dtype=float)
        if self.coef.shape != (len(self.monomials),):
            raise ShapeError(f"coef must have shape ({len(self.monomials)},), "
                             f"got {self.coef.shape}")
        if not np.all(self.scale > 0):
            raise ParameterError(f"scale must be > 0, got {self.scale}")

    def energy(self, eta):
        # nested over i <= j <= k: x_i x_j x_k (c_ijk + sum_{l >= k} c_ijkl x_l), the products
        # shared (a third of the operations of a sum of monomials, and of its derivative)
        x = [eta[i] for i in range(self.k)]
        # coefficients of eta itself: c / prod(scale) over the monomial's factors
        c = {m: cf / float(np.prod(self.scale[list(m)]))
             for m, cf in zip(self.monomials, self.coef.tolist())}
        total = 0.0 * x[0]
        for i in range(self.k):
            for j in range(i, self.k):
                pij = x[i] * x[j]
                for m in range(j, self.k):
                    inner = c[(i, j, m)]
                    for n in range(m, self.k):
                        if c[(i, j, m, n)] != 0.0:
                            inner = inner + c[(i, j, m, n)] * x[n]
                    total = total + (pij * x[m]) * inner
        return total

    def homogeneous_parts(self, U):
        """The cubic and quartic parts ``(E3(u), E4(u))`` at each row of ``U`` (S x k): from
        ``E(u) = E3 + E4`` and ``E(2u) = 8 E3 + 16 E4`` (exact for this polynomial)."""
        U = np.atleast_2d(np.asarray(U, float))
        e1, e2 = self.energy(U.T), self.energy(2.0 * U.T)
        e4 = (e2 - 8.0 * e1) / 8.0
        return e1 - e4, e4

    def gradient(self, eta):
        """NumPy gradient at ``eta`` (k,), or at each row of ``etas`` (S x k) stacked (S k,)."""
        return _gradient_rows(np.asarray(eta, float), self.scale, self.monomials) @ self.coef

    @classmethod
    def fit(cls, structure, groups, V, r_flat, f0, K, etas, *, n_random=None, seed=0):
        """Fit the groups' energy along ``V`` beyond its quadratic part.

        The generalized force ``V^T f(r + V eta) - f0 - K eta`` is evaluated at the given
        ``etas`` (S x k, e.g. the training snapshots' coordinates) and at ``n_random``
        Gaussian draws of three times their RMS per shape; the polynomial's gradient is fitted
        to it by least squares.  Returns ``(polynomial, relative fit residual)``.
        """
        V = np.asarray(V, float)
        k = V.shape[1]
        if k > MAX_SHAPES:
            raise ParameterError(f"the relaxed membrane's polynomial is fitted for up to "
                                 f"{MAX_SHAPES} shapes ({_n_coef(MAX_SHAPES)} coefficients); "
                                 f"got {k} shapes ({_n_coef(k)} coefficients)")
        etas = np.atleast_2d(np.asarray(etas, float))
        if etas.shape[1] != k:
            raise ShapeError(f"etas must have {k} columns (one per shape), got {etas.shape}")
        scale = np.sqrt(np.mean(etas ** 2, axis=0))
        if not np.any(scale > 0):
            raise ParameterError("etas: all training coordinates are zero")
        scale = np.where(scale > 0, scale, scale.max())
        monos = _monomials(k)
        n_random = max(400, 3 * len(monos) // k) if n_random is None else int(n_random)
        rng = np.random.default_rng(seed)
        P = np.vstack([etas, 3.0 * scale * rng.standard_normal((n_random, k))])
        F = np.array([V.T @ group_forces(structure, groups, r_flat + V @ e) - f0 - K @ e
                      for e in P])
        A = _gradient_rows(P, scale, monos)
        coef = np.linalg.lstsq(A, F.reshape(-1), rcond=None)[0]
        rel = float(np.linalg.norm(A @ coef - F.reshape(-1)) / max(np.linalg.norm(F), 1e-300))
        return cls(scale, coef), rel


class RelaxedMembrane:
    """The closure's potential ``alpha * polynomial.energy(eta)`` (a callable of ``eta``
    for :class:`~sailctrl.reduction.film_frame.FilmFrameModel`'s ``potential``)."""

    def __init__(self, polynomial, alpha, info=None):
        self.polynomial = polynomial
        self.alpha = float(alpha)
        self.info = dict(info or {})

    def __call__(self, eta):
        return self.alpha * self.polynomial.energy(eta)

    def describe(self):
        return {"kind": "relaxed_membrane", "alpha": self.alpha, **self.info}


def relaxation_factor(polynomial, structure, groups, V, W, r_flat, f0, K, D):
    """The fraction of the unrelaxed nonlinearity in the full plant's membrane force.

    For each film-frame snapshot ``d`` (rows of ``D``, hub rows zero) with coordinates
    ``eta = W^T d``, the plant's projected force beyond the model's linear one,
    ``b = V^T f(r + d) - f0 - K eta``, is regressed on ``[L eta, grad E(eta)]``: a free
    linear map ``L`` (k x k; the coupling to the displacement outside the shapes, which the
    model does not have) and the polynomial's gradient.  Returns ``(alpha, info)`` with the
    regression's relative residual and the number of snapshots.
    """
    D = np.atleast_2d(np.asarray(D, float))
    V, W = np.asarray(V, float), np.asarray(W, float)
    k = V.shape[1]
    if D.shape[1] != V.shape[0]:
        raise ShapeError(f"D must have {V.shape[0]} columns (the structure's DOF), "
                         f"got {D.shape}")
    if len(D) < 2 * k:
        raise ParameterError(f"D: {len(D)} snapshots are too few to fit alpha beside a "
                             f"{k} x {k} linear coupling; give at least {2 * k}")
    E = D @ W
    b = np.concatenate([V.T @ group_forces(structure, groups, r_flat + d) - f0 - K @ e
                        for d, e in zip(D, E)])
    g = polynomial.gradient(E)
    n = len(E)
    lin = np.zeros((n * k, k * k))
    for i in range(k):
        lin[i::k, i * k:(i + 1) * k] = E          # row (s, i): sum_j L_ij eta_j
    A = np.column_stack([lin, g])
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    rel = float(np.linalg.norm(A @ x - b) / max(np.linalg.norm(b), 1e-300))
    return float(x[-1]), {"regression_residual": rel, "snapshots": int(n)}


def ray_margin(polynomial, alpha, K, *, n_directions=20000, seed=0):
    """Is ``eta K eta / 2 + alpha (E3 + E4)(eta)`` rising along every ray from ``eta = 0``?

    Along ``eta = s u`` its derivative is ``s (Q + 3 alpha s E3 + 4 alpha s^2 E4)`` with
    ``Q = u K u``: it has no root at ``s > 0`` for either sign of ``u`` - no second
    equilibrium, no descent to infinity - exactly when ``9 alpha E3(u)^2 < 16 E4(u) Q(u)``.
    Checked on ``n_directions`` Gaussian directions scaled like the training coordinates
    (``polynomial.scale``).  Returns ``(margin, fraction)``: the least of
    ``(16 E4 Q - 9 alpha E3^2) / (16 |E4 Q| + 9 alpha E3^2)`` (in [-1, 1]; > 0: rising on
    every sampled ray) and the fraction of directions where it is <= 0.

    A direction with ``Q <= 0`` does not rise (margin -1), nor does a non-finite one; with
    ``alpha = 0`` the potential is ``Q / 2`` (margin +1 where ``Q > 0``).  Sampled, not
    proved: a cone narrower than the sampling can be missed (the measured bad regions held
    0.1 % of the directions, ~20 samples).  ``K`` is the membrane's own stiffness: the
    tethers' and the rotating frame's terms are not in it.

    Measured: default sail 0.71-0.88 (6 / 12 balanced, 6 POD shapes); with solar pressure
    (billowed film, Sun 17 deg off the axis) -1 on 0.1 % of the directions, and those models
    ran off along them (``eta`` 100-8000x its training RMS within 80 s).
    """
    K = np.asarray(K, float)
    k = polynomial.k
    if K.shape != (k, k):
        raise ShapeError(f"K must be {k} x {k} (one row per shape), got {K.shape}")
    a = finite_number("alpha", alpha, minimum=0)
    n_directions = positive_int("n_directions", n_directions)
    rng = np.random.default_rng(seed)
    U = rng.standard_normal((n_directions, k)) * polynomial.scale
    U = np.vstack([np.diag(polynomial.scale), U])              # the shapes themselves too
    U /= np.linalg.norm(U, axis=1)[:, None]
    e3, e4 = polynomial.homogeneous_parts(U)
    Q = np.einsum("si,ij,sj->s", U, K, U)
    with np.errstate(invalid="ignore", over="ignore"):
        num = 16.0 * e4 * Q - 9.0 * a * e3 ** 2
        den = 16.0 * np.abs(e4 * Q) + 9.0 * a * e3 ** 2
        # den = 0 with alpha > 0: no cubic and E4 Q = 0 -> Q / 2 along the ray
        m = np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0) if a > 0 else np.ones_like(Q)
    m = np.where((Q > 0) & np.isfinite(m) & np.isfinite(Q), m, -1.0)
    return float(m.min()), float(np.mean(m <= 0))


#: Largest relative residual of the polynomial fit at which the closure is applied.
MAX_FIT_RESIDUAL = 1e-3


def given_alpha(alpha, name="alpha"):
    """A closure ``alpha`` given by the user, as a float in [0, 1], else ParameterError naming
    ``name``."""
    a = finite_number(name, alpha, minimum=0.0)
    if a > 1.0:
        raise ParameterError(f"{name} must be within [0, 1] (the fraction of the membrane's "
                             f"nonlinearity kept), got {alpha!r}")
    return a


def relaxed_membrane(rom, structure, D, *, max_fit_residual=MAX_FIT_RESIDUAL, alpha=None):
    """:class:`RelaxedMembrane` for a film-frame model with linearized groups, from
    film-frame training snapshots ``D`` (S x ndof).

    ``alpha`` is the fitted :func:`relaxation_factor` clipped to ``[0, 1]`` (relaxation
    can only remove stiffening; ``info['alpha_fitted']`` keeps the fit).  When the membrane's
    energy along the shapes is not a polynomial at the training amplitudes (the polynomial
    leaves more than ``max_fit_residual`` of the force: triangles wrinkled at the equilibrium
    switch regime - measured for smooth test shapes at millimetre amplitudes on the coarse
    sail, 40-80 %; the reductions' own shapes fit to 1e-10 there and 5e-6 on the default
    mesh), a quartic would be fitted to a kink; when alpha comes out at 0 there is
    nothing to add; and when the relaxed potential does not rise along every ray from the
    equilibrium (:func:`ray_margin` <= 0: the cubic part outweighs the quartic somewhere, as
    on a film billowed by solar pressure, 5-7e-4 fit residual there) the model could run off
    (measured: 2 of 3 such models diverged within 80 s of a 0.1 N m pulse).  Then
    ``info['applied']`` is False, with the reason, and the caller should
    keep the model without the closure (:func:`~sailctrl.reduction.hub_pipeline.hub_frame_reduction`
    does, with a :class:`~sailctrl.errors.ClosureWarning`).

    ``alpha`` (in [0, 1]) is used instead of the fit (which is still reported,
    ``info['alpha_source']`` says which): the fit explains little of the projected force
    (relative residual 0.7-0.9 on the default sail) and moves with the training runs'
    integration step (0.29 from 0.5 s steps, 0.46 from 0.25 s; README "Time step").
    """
    alpha = None if alpha is None else given_alpha(alpha)
    from .film_frame import film_reference
    lt = getattr(rom, "linear_terms", None)
    if not lt:
        raise ParameterError("the relaxed membrane needs a film-frame model with linearized "
                             "groups (linear_groups), got one without")
    groups = tuple(rom.linear_groups)
    _, _, r = film_reference(rom.rho_eq, rom.hub, rom.m_node)
    r_flat = r.reshape(-1)
    f0, K = lt["f0"], lt["K"]
    D = np.atleast_2d(np.asarray(D, float))
    poly, fit_res = MembranePolynomial.fit(structure, groups, rom.V, r_flat, f0, K, D @ rom.W)
    alpha_fit, info = relaxation_factor(poly, structure, groups, rom.V, rom.W, r_flat, f0, K, D)
    info["alpha_source"] = "fitted" if alpha is None else "given"
    alpha = min(max(alpha_fit, 0.0), 1.0) if alpha is None else alpha
    polynomial = fit_res <= max_fit_residual
    margin, unbounded = ray_margin(poly, alpha, K) if polynomial and alpha > 0 else (None, None)
    info.update(alpha_fitted=alpha_fit, polynomial_fit_residual=fit_res, groups=list(groups),
                coefficients=int(len(poly.coef)), ray_margin=margin,
                directions_not_rising=unbounded,
                applied=bool(polynomial and alpha > 0 and margin > 0))
    if not polynomial:
        info["reason"] = (f"the membrane's energy along the shapes is not a polynomial at the "
                          f"training amplitudes: the cubic + quartic fit leaves "
                          f"{100 * fit_res:.2g} % of its force (> {100 * max_fit_residual:.2g} "
                          f"%; wrinkled triangles switching regime)")
    elif not alpha > 0:
        info["reason"] = ("alpha = 0 was given" if info["alpha_source"] == "given" else
                          f"the plant keeps none of the membrane's nonlinearity along these "
                          f"shapes (alpha fitted {alpha_fit:.3g}, clipped to 0)")
    elif not margin > 0:
        info["reason"] = (f"the relaxed potential does not rise along every direction from the "
                          f"equilibrium: along {100 * unbounded:.2g} % of the sampled "
                          f"directions its cubic part outweighs the quartic (ray margin "
                          f"{margin:.2g}; e.g. a film billowed by solar pressure), so the "
                          f"model could run off there")
    return RelaxedMembrane(poly, alpha, info)


def _n_coef(k):
    return comb(k + 2, 3) + comb(k + 3, 4)


def _monomials(k):
    return [m for d in (3, 4) for m in itertools.combinations_with_replacement(range(k), d)]


def _exponents(monos, k):
    P = np.zeros((len(monos), k), dtype=int)
    for c, m in enumerate(monos):
        for i in m:
            P[c, i] += 1
    return P


def _gradient_rows(etas, scale, monos):
    """``(S k, n_monomials)``, rows ordered (sample, i): d/deta_i of each monomial of
    ``x = eta / scale`` at each row of ``etas`` (S x k, or one eta)."""
    X = np.atleast_2d(etas) / scale
    S, k = X.shape
    Pw = _exponents(monos, k)
    out = np.empty((S, k, len(monos)))
    for i in range(k):
        ex = Pw.copy()
        ex[:, i] -= 1
        val = np.prod(X[:, None, :] ** np.clip(ex, 0, None)[None], axis=2)
        out[:, i, :] = val * (Pw[:, i] / scale[i])[None, :]
    return out.reshape(S * k, len(monos))
