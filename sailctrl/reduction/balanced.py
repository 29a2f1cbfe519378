"""Balanced truncation (square-root method) with empirical or exact gramians.

With ``Wc = Lc Lc^T``, ``Wo = Lo Lo^T`` and the SVD ``Lo^T Lc = U S Y^T``,
the Hankel singular values are ``S`` and the balancing bases of order ``k``::

    V = Lc Y_k S_k^{-1/2},      W = Lo U_k S_k^{-1/2},      W^T V = I.

The reduced model is the Petrov-Galerkin projection
``z' = W^T f(x_eq + V z, u)``, ``y = h(x_eq + V z, u)`` (physics.md Sec. 6).

The gramians may be only positive *semi*-definite (empirical gramians of a
system with unreachable directions, an observability gramian restricted to
a subspace): each is factored by a symmetric eigendecomposition whose
eigenvalues below ``clip_rtol * max`` (and negative round-off) are dropped.

Following pyMOR, :class:`BalancedTruncationReductor` is a small object whose
steps are hooks (gramians, factors, Hankel values, bases, error bound), each
computed once and cached; :func:`balanced_truncation` is the one-call form.
"""

from __future__ import annotations

import numbers
import warnings

import numpy as np

from ..errors import OrderError, ParameterError, ShapeError, UnstableSystemWarning
from ..systems import as_symbolic, check_vector, operating_point
from .projection import petrov_galerkin_projection
from .rom import _jsonable

__all__ = ["balanced_truncation", "BalancedTruncationReductor", "psd_factor",
           "HankelPairWarning"]


class HankelPairWarning(UserWarning):
    """The truncation order separates two nearly equal Hankel singular values."""


def psd_factor(M, clip_rtol=None, name="M"):
    """Factor a symmetric positive semidefinite matrix: ``M ~= L @ L.T``.

    Parameters
    ----------
    M : array_like (n, n)
        Symmetrized as ``(M + M.T) / 2`` first.
    clip_rtol : float, optional
        Eigenvalues ``<= clip_rtol * max(eig)`` (and all negative ones) are
        dropped.  Default ``n * eps``.
    name : str
        Argument name used in error messages.

    Returns
    -------
    L : ndarray (n, r)
        ``r`` = number of kept eigenvalues (the numerical rank).
    min_rel_eig : float
        Smallest eigenvalue divided by the largest (negative values show how
        indefinite ``M`` was).

    Examples
    --------
    >>> import numpy as np
    >>> L, _ = psd_factor(np.diag([4.0, 1.0, 0.0]))
    >>> L.shape, np.allclose(L @ L.T, np.diag([4.0, 1.0, 0.0]))
    ((3, 2), True)
    """
    M = np.asarray(M, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ShapeError(f"{name} must be a square matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ShapeError(f"{name} must be finite")
    n = M.shape[0]
    lam, Q = np.linalg.eigh(0.5 * (M + M.T))
    lmax = lam[-1] if n else 0.0
    if not lmax > 0:
        raise ParameterError(f"{name} has no positive eigenvalue (max eigenvalue {lmax:.3g})")
    rtol = n * np.finfo(float).eps if clip_rtol is None else float(clip_rtol)
    keep = lam > rtol * lmax
    L = Q[:, keep][:, ::-1] * np.sqrt(lam[keep][::-1])
    return L, float(lam[0] / lmax)


BIORTHOGONALITY_TOL = 1e-6
"""``max |W^T V - I|`` a balancing basis may have (the projection refuses more)."""


def _check_order(order, n):
    if isinstance(order, bool) or not isinstance(order, numbers.Integral):
        raise OrderError(f"order must be an integer, got {order!r}")
    order = int(order)
    if order < 1 or order > n:
        raise OrderError(f"order must be between 1 and the number of states {n}, got {order}")
    return order


class BalancedTruncationReductor:
    """Square-root balanced truncation of ``sys`` (pyMOR-style reductor).

    Parameters
    ----------
    sys : SymbolicSystem or control.StateSpace
        The full model.
    gramians : Gramians or (wc, wo), optional
        Precomputed gramians (n x n).  A :class:`sailctrl.gramians.Gramians`
        also supplies the operating point ``x_eq``, ``u_eq``.  When omitted,
        :meth:`compute_gramians` calls
        ``sailctrl.gramians.empirical_gramians(sys, **gramian_options)``.
    x_eq, u_eq : array_like, optional
        Operating point (default: that of the gramians, else ``sys.x_eq``,
        ``sys.u_eq``, else zero).
    clip_rtol : float, optional
        Relative eigenvalue threshold of the gramian factorizations
        (see :func:`psd_factor`).
    pair_rtol : float
        Hankel values ``s_k``, ``s_{k+1}`` with ``(s_k - s_{k+1}) <= pair_rtol * s_k``
        count as a nearly equal pair; cutting between them warns.
    **gramian_options
        Passed to ``empirical_gramians``; not allowed with ``gramians``.

    Examples
    --------
    >>> import numpy as np, control as ct
    >>> sys = ct.ss(np.diag([-1.0, -2.0, -5.0]), np.ones((3, 1)), np.ones((1, 3)), 0)
    >>> red = BalancedTruncationReductor(sys, gramians=(ct.lyap(sys.A, sys.B @ sys.B.T),
    ...                                                 ct.lyap(sys.A.T, sys.C.T @ sys.C)))
    >>> rom = red.reduce(order=1)
    >>> bool(np.isclose(rom.error_bound, 2 * red.hankel_values()[1:].sum()))
    True
    """

    def __init__(self, sys, gramians=None, *, x_eq=None, u_eq=None, clip_rtol=None,
                 pair_rtol=0.05, **gramian_options):
        self.sys = sys
        self.full = as_symbolic(sys, required=True)
        self.n = self.full.nstates
        if gramians is not None and gramian_options:
            raise ParameterError(f"gramian options {sorted(gramian_options)} are ignored when "
                                 f"gramians= is given; pass one or the other")
        self.gramian_options = dict(gramian_options)
        self.clip_rtol = clip_rtol
        self.pair_rtol = float(pair_rtol)
        self._x_eq, self._u_eq = x_eq, u_eq
        self._gramians = None
        if gramians is not None:
            self._gramians = self._accept(gramians)
        self._factors = None
        self._svd = None
        self._rank = None
        self.notes = []

    # -- hooks ------------------------------------------------------------------------
    def _accept(self, g):
        if hasattr(g, "wc") and hasattr(g, "wo"):
            wc, wo = g.wc, g.wo
        elif isinstance(g, (tuple, list)) and len(g) == 2:
            wc, wo = g
        else:
            raise ParameterError(f"gramians must be a Gramians result or a pair (wc, wo), "
                                 f"got {type(g).__name__}")
        n = self.n
        for name, M in (("gramians.wc", wc), ("gramians.wo", wo)):
            if M is None:
                raise ParameterError(f"{name} is None: balanced truncation needs both "
                                     f"gramians (computed with which='wc' or 'wo'? use "
                                     f"which='both')")
            if np.shape(M) != (n, n):
                raise ShapeError(f"{name} must have shape ({n}, {n}), got {np.shape(M)}")
        return g if hasattr(g, "wc") else _Pair(np.asarray(wc, float), np.asarray(wo, float))

    def compute_gramians(self):
        """The gramians (computed by ``empirical_gramians`` on first use)."""
        if self._gramians is None:
            from ..gramians import empirical_gramians  # lazy: gramians is a separate stage
            opts = dict(self.gramian_options)
            if self._x_eq is not None:
                opts.setdefault("x_eq", self._x_eq)
            if self._u_eq is not None:
                opts.setdefault("u_eq", self._u_eq)
            self._gramians = self._accept(empirical_gramians(self.sys, **opts))
        return self._gramians

    @property
    def x_eq(self):
        """Full-state operating point of the reduction."""
        if self._x_eq is not None:
            return check_vector(self._x_eq, self.n, "x_eq")
        g = self.compute_gramians()
        if getattr(g, "x_eq", None) is not None:
            return check_vector(g.x_eq, self.n, "gramians.x_eq")
        # the system's own operating point (a reduced model's z_eq: its x_eq is the full
        # offset of the model it came from)
        return operating_point(self.full)[0]

    @property
    def u_eq(self):
        """Input at the operating point."""
        m = self.full.ninputs
        if self._u_eq is not None:
            return check_vector(self._u_eq, m, "u_eq")
        g = self.compute_gramians()
        if getattr(g, "u_eq", None) is not None:
            return check_vector(g.u_eq, m, "gramians.u_eq")
        return check_vector(operating_point(self.full)[1], m, "u_eq")

    def factors(self):
        """``(Lc, Lo)`` with ``Wc ~= Lc Lc^T``, ``Wo ~= Lo Lo^T`` (see :func:`psd_factor`)."""
        if self._factors is None:
            g = self.compute_gramians()
            Lc, mc = psd_factor(g.wc, self.clip_rtol, "gramians.wc")
            Lo, mo = psd_factor(g.wo, self.clip_rtol, "gramians.wo")
            for name, mrel in (("wc", mc), ("wo", mo)):
                if mrel < -1e-6:
                    self.notes.append(f"gramian {name} is indefinite (min/max eigenvalue "
                                      f"{mrel:.2e}); negative part dropped")
            self._factors = (Lc, Lo)
        return self._factors

    def _decomposition(self):
        if self._svd is None:
            Lc, Lo = self.factors()
            U, s, Yt = np.linalg.svd(Lo.T @ Lc, full_matrices=False)
            self._svd = (U, s, Yt.T)
        return self._svd

    def hankel_values(self):
        """All ``n`` Hankel singular values, descending, not normalized.

        Values beyond the numerical rank of the gramian factors are zero.
        """
        _, s, _ = self._decomposition()
        hsv = np.zeros(self.n)
        hsv[: s.size] = s
        return hsv

    def rank(self):
        """The largest usable order: Hankel values above ``max(n, 10) eps max`` whose
        balancing bases are biorthogonal to :data:`BIORTHOGONALITY_TOL` (the projection's
        check; the smallest Hankel values of noisy gramians lose that first - session 27,
        a non-minimal system's noise-level third value passed the first test and failed
        the projection)."""
        if self._rank is None:
            _, s, _ = self._decomposition()
            r = int(np.sum(s > max(self.n, 10) * np.finfo(float).eps * s[0]))
            if r:
                V, W = self._balancing(r)
                E = np.abs(W.T @ V - np.eye(r))
                while r > 0 and E[:r, :r].max() > BIORTHOGONALITY_TOL:
                    r -= 1
            self._rank = r
        return self._rank

    def error_bound(self, order):
        """``2 * sum(hsv[order:])``: the linear-theory bound on ``||y - y_r||_2 / ||u||_2``."""
        order = _check_order(order, self.n)
        return float(2.0 * np.sum(self.hankel_values()[order:]))

    def order_for_tol(self, tol):
        """Smallest order ``k >= 1`` with ``2 * sum(hsv[k:]) <= tol`` (at most :meth:`rank`)."""
        if isinstance(tol, bool) or not isinstance(tol, numbers.Real) or not (
                np.isfinite(tol) and tol > 0):
            raise ParameterError(f"tol must be a positive finite number, got {tol!r}")
        hsv = self.hankel_values()
        tails = 2.0 * np.concatenate([np.cumsum(hsv[::-1])[::-1], [0.0]])  # tails[k]
        r = max(self.rank(), 1)      # (rank 0: bases() says why)
        for k in range(1, r + 1):
            if tails[k] <= tol:
                return k
        self.notes.append(f"tol={tol:.3g} is below the bound reachable at the numerical rank "
                          f"{r} ({tails[r]:.3g}); order {r} used")
        return r

    def bases(self, order):
        """Balancing bases ``(V, W)`` of order ``order`` (n x order, ``W^T V = I``)."""
        order = _check_order(order, self.n)
        r = self.rank()
        if r == 0:
            raise OrderError("the gramians give no usable balancing (not even the first "
                             "Hankel value's bases are biorthogonal to "
                             f"{BIORTHOGONALITY_TOL:g}): check the gramians")
        if order > r:
            raise OrderError(f"order={order} exceeds the numerical rank {r} of the gramians "
                             f"(Hankel values beyond it are zero or below the gramians' accuracy); choose order <= {r}")
        return self._balancing(order)

    def _balancing(self, order):
        U, s, Y = self._decomposition()
        Lc, Lo = self.factors()
        scale = 1.0 / np.sqrt(s[:order])
        return (Lc @ Y[:, :order]) * scale, (Lo @ U[:, :order]) * scale

    def _unstable_rate(self):
        """``max Re eig(A)`` of the linearization at ``x_eq`` when it is positive beyond
        round-off and beyond what the gramians' horizon sees, else None: rigid-body and
        gyroscopic modes sit on the axis, computed at ``~sqrt(eps) rho(A)`` off it (a free
        structure's rigid rotation: 8e-5 1/s at rho 2.5e4), so the rate must pass
        ``1e-6 rho(A)`` and ``0.1 / t_final`` (growth of 10 % over the horizon).  Not formed
        for systems of more than 500 states."""
        if self.n > 500:
            return None
        A = np.asarray(self.full.linearize_matrices(self.x_eq, self.u_eq)[0], dtype=float)
        ev = np.linalg.eigvals(A) if A.size else np.zeros(0)
        if not ev.size:
            return None
        a = float(np.max(ev.real))
        horizon = getattr(self.compute_gramians(), "options", {}).get("t_final")
        floor = max(1e-6 * float(np.max(np.abs(ev))), 0.1 / horizon if horizon else 0.0)
        return a if a > floor else None

    def _pair_check(self, order):
        hsv = self.hankel_values()
        if order < self.n and hsv[order] > 0:
            a, b = hsv[order - 1], hsv[order]
            if a - b <= self.pair_rtol * a:
                msg = (f"order={order} cuts between nearly equal Hankel values "
                       f"{a:.6g} and {b:.6g} (relative gap {(a - b) / a:.2e}); "
                       f"consider order={order + 1} or {order - 1}")
                warnings.warn(msg, HankelPairWarning, stacklevel=3)
                self.notes.append(msg)

    def reduce(self, order=None, tol=None):
        """Build the reduced model of the given ``order`` or error-bound ``tol``.

        Returns
        -------
        ReducedModel
        """
        if (order is None) == (tol is None):
            raise ParameterError(f"give exactly one of order= and tol=, got order={order!r}, "
                                 f"tol={tol!r}")
        if order is None:
            order = self.order_for_tol(tol)
            selection = {"tol": float(tol)}
        else:
            order = _check_order(order, self.n)
            selection = {"order": order}
        V, W = self.bases(order)
        self._pair_check(order)
        g = self.compute_gramians()
        meta = {"selection": selection, "gramian_options": _jsonable(getattr(g, "options", {})),
                "gramian_subspace": getattr(g, "subspace", None) is not None}
        bound = self.error_bound(order)
        growth = self._unstable_rate()
        if growth is not None:
            # the bound is the theory of stable linear systems: an unstable one's error grows
            msg = (f"the linearization at x_eq is unstable (max Re eig(A) = {growth:.3g} "
                   f"1/s): the Hankel values are of the gramians' finite horizon and "
                   f"2 sum(hsv[order:]) bounds nothing; error_bound is None")
            warnings.warn(msg, UnstableSystemWarning, stacklevel=3)
            if msg not in self.notes:
                self.notes.append(msg)
            bound = None
        return petrov_galerkin_projection(
            self.sys, V, W, self.x_eq, self.u_eq, method="balanced_truncation",
            hsv=self.hankel_values(), error_bound=bound,
            notes=list(self.notes), meta=meta, biorthogonality_tol=BIORTHOGONALITY_TOL)


class _Pair:
    """Gramians given as a bare ``(wc, wo)`` pair."""

    def __init__(self, wc, wo):
        self.wc, self.wo = wc, wo
        self.options = {}


def balanced_truncation(sys, order=None, tol=None, gramians=None, **gramian_options):
    """Balanced truncation of a (nonlinear) system.

    Parameters
    ----------
    sys : SymbolicSystem or control.StateSpace
        The full model (its CasADi expressions are projected).
    order : int, optional
        Reduced order, ``1 <= order <= sys.nstates``.
    tol : float, optional
        Error-bound tolerance: the smallest order ``k`` with
        ``2 * sum(hsv[k:]) <= tol`` is chosen, i.e. ``rom.error_bound <= tol``.
        For a linear system with exact gramians this bounds the L2 gain of
        the error, ``||y - y_r||_2 <= tol * ||u||_2``; for empirical gramians
        of a nonlinear system it is an indicator only.  Exactly one of
        ``order`` and ``tol`` must be given.
    gramians : Gramians or (wc, wo), optional
        Precomputed gramians; otherwise
        ``sailctrl.gramians.empirical_gramians(sys, **gramian_options)``.
    **gramian_options
        ``t_final``, ``dt``, ``magnitudes``, ... of ``empirical_gramians``.

    Returns
    -------
    ReducedModel
        With ``hsv`` (all ``n`` Hankel values, descending, not normalized),
        ``error_bound = 2 * sum(hsv[order:])``, ``V``, ``W``, ``x_eq``, ``u_eq``
        and ``notes`` (e.g. a cut between nearly equal Hankel values, which
        also emits a :class:`HankelPairWarning`).

    Raises
    ------
    OrderError
        ``order`` not in ``1..nstates`` or above the gramians' numerical rank.
    ParameterError
        Both or neither of ``order``/``tol``; ``tol <= 0``; gramian options
        together with ``gramians``.

    Examples
    --------
    >>> import numpy as np, control as ct, sailctrl
    >>> sys = ct.ss(np.diag([-1.0, -2.0, -50.0]), np.ones((3, 1)), np.ones((1, 3)), 0)
    >>> g = (ct.lyap(sys.A, sys.B @ sys.B.T), ct.lyap(sys.A.T, sys.C.T @ sys.C))
    >>> rom = sailctrl.balanced_truncation(sys, tol=0.05, gramians=g)
    >>> rom.nstates, bool(rom.error_bound <= 0.05)
    (2, True)
    """
    red = BalancedTruncationReductor(sys, gramians, **gramian_options)
    return red.reduce(order=order, tol=tol)
