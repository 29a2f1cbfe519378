"""Proper orthogonal decomposition (empirical eigenvectors, physics.md Sec. 7).

Snapshots are the *columns* of an ``n x S`` array (``n`` states, ``S``
samples), the convention of Krysl, Lall & Marsden (2001).  Simulation
results store time samples as rows (``result.x`` is ``S x n``): pass
``result.x.T``.
"""

from __future__ import annotations

import numbers

import numpy as np

from ..errors import OrderError, ParameterError, ShapeError

__all__ = ["pod"]


def pod(snapshots, order=None, energy=None, *, center=True):
    """POD basis of a snapshot matrix: its leading left singular vectors.

    Parameters
    ----------
    snapshots : array_like (n, S)
        Snapshots as columns (``n`` = state size, ``S`` = number of samples).
        A 1-D array is one snapshot.
    order : int, optional
        Number of modes, ``1 <= order <= rank``.
    energy : float, optional
        Fraction in ``(0, 1]`` of the total energy ``sum(sv**2)`` to capture:
        the smallest ``r`` with ``sum(sv[:r]**2) >= energy * sum(sv**2)``.
        At most one of ``order`` and ``energy``; with neither, every mode of
        the numerical rank is returned.
    center : bool
        Subtract the snapshot mean (the mean column) first (default True, as
        in physics.md Sec. 7).  Use the mean,
        ``np.mean(snapshots, axis=1)``, as the offset of the reduced model.

    Returns
    -------
    basis : ndarray (n, r)
        Orthonormal columns, descending energy; each column's largest-magnitude
        entry is positive (a deterministic sign).
    sv : ndarray (min(n, S),)
        *All* singular values of the (centered) snapshot matrix, descending
        (not divided by ``sqrt(S)``; ``sv**2 / S`` are the eigenvalues of the
        snapshot covariance).

    Raises
    ------
    ShapeError
        Not a finite 2-D array, or no variation left after centering.
    OrderError
        ``order`` < 1 or above the numerical rank of the snapshots.
    ParameterError
        ``energy`` outside ``(0, 1]``, or both ``order`` and ``energy`` given.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> X = np.outer([1.0, 0.0, 0.0], rng.normal(size=50)) + np.outer([0, 1.0, 0], rng.normal(size=50)) * 1e-3
    >>> basis, sv = pod(X, energy=0.99)
    >>> basis.shape, bool(abs(basis[0, 0]) > 0.999)
    ((3, 1), True)
    """
    X = np.array(snapshots, dtype=float)
    if X.ndim == 1:
        X = X.reshape(-1, 1)
    if X.ndim != 2 or X.size == 0:
        raise ShapeError(f"snapshots must be a 2-D array (states x samples), got shape "
                         f"{np.shape(snapshots)}")
    if not np.all(np.isfinite(X)):
        raise ShapeError("snapshots must be finite (found nan or inf)")
    if order is not None and energy is not None:
        raise ParameterError(f"give at most one of order= and energy=, got order={order!r}, "
                             f"energy={energy!r}")
    n, S = X.shape
    if center:
        X = X - X.mean(axis=1, keepdims=True)
    U, sv, _ = np.linalg.svd(X, full_matrices=False)
    if not sv.size or not sv[0] > 0:
        raise ShapeError(f"snapshots ({n} x {S}) have no variation"
                         f"{' after centering' if center else ''}; nothing to decompose")
    rank = int(np.sum(sv > max(n, S) * np.finfo(float).eps * sv[0]))
    if order is not None:
        if isinstance(order, bool) or not isinstance(order, numbers.Integral):
            raise OrderError(f"order must be an integer, got {order!r}")
        if order < 1 or order > rank:
            raise OrderError(f"order must be between 1 and the numerical rank {rank} of the "
                             f"{n} x {S} snapshots, got {order}")
        r = int(order)
    elif energy is not None:
        if isinstance(energy, bool) or not isinstance(energy, numbers.Real) or not (
                0 < energy <= 1):
            raise ParameterError(f"energy must be a fraction in (0, 1], got {energy!r}")
        frac = np.cumsum(sv**2) / np.sum(sv**2)
        r = int(np.searchsorted(frac, energy * (1 - 1e-12)) + 1)
        r = min(max(r, 1), rank)
    else:
        r = rank
    basis = U[:, :r].copy()
    idx = np.argmax(np.abs(basis), axis=0)
    signs = np.sign(basis[idx, np.arange(r)])
    signs[signs == 0] = 1.0
    return basis * signs, sv
