"""Petrov-Galerkin projection of a (nonlinear) CasADi system.

Given trial and test bases ``V``, ``W`` (n x k, ``W^T V = I``) and an offset
``x_eq``, the reduced model is::

    x = x_eq + V z,     z' = W^T f(x_eq + V z, u),     y = h(x_eq + V z, u)

built symbolically from the full system's CasADi expressions (a
``control.StateSpace`` is converted first with
:func:`sailctrl.systems.as_symbolic`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ParameterError, ShapeError
from ..systems import as_symbolic, check_vector, operating_point
from .rom import ReducedModel, casadi_name

__all__ = ["petrov_galerkin_projection", "galerkin_projection"]


def _basis(a, n, name):
    arr = np.array(a, dtype=float)
    if arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim != 2 or arr.shape[0] != n or arr.shape[1] < 1:
        raise ShapeError(f"{name} must have shape ({n}, k) with k >= 1 (basis vectors as "
                         f"columns), got {np.shape(a)}")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} must be finite")
    return arr


def _units(sys):
    units = getattr(sys, "units", None)
    if units is None:
        units = getattr(sys, "meta", {}).get("units") if isinstance(getattr(sys, "meta", None),
                                                                     dict) else None
    return dict(units) if isinstance(units, dict) else None


def petrov_galerkin_projection(sys, V, W, x_eq=None, u_eq=None, *, method="petrov_galerkin",
                               hsv=None, error_bound=None, notes=None, name=None, meta=None,
                               biorthogonality_tol=1e-8):
    """Project ``sys`` onto ``range(V)`` along ``ker(W^T)``.

    Parameters
    ----------
    sys : SymbolicSystem or control.StateSpace
        The full model (CasADi expressions are required).
    V, W : array_like (n, k)
        Trial and test bases, ``W.T @ V = I`` (checked to ``biorthogonality_tol``).
    x_eq : array_like (n,), optional
        Offset of the projection (default ``sys.x_eq`` if present, else zero).
    u_eq : array_like (m,), optional
        Input at the offset (default ``sys.u_eq`` if present, else zero); stored
        only -- the reduced model takes absolute inputs.
    method, hsv, error_bound, notes, name, meta
        Stored on the result (see :class:`ReducedModel`).
    biorthogonality_tol : float
        Largest accepted ``max|W^T V - I|``.

    Returns
    -------
    ReducedModel

    Raises
    ------
    NotSymbolicError
        ``sys`` has no CasADi expressions.
    ShapeError
        Bases or offsets of the wrong shape.
    ParameterError
        ``W^T V`` is not the identity.

    Examples
    --------
    >>> import numpy as np, control as ct
    >>> sys = ct.ss(-np.diag([1.0, 2.0]), [[1.0], [1.0]], [[1.0, 1.0]], 0)
    >>> V = np.array([[1.0], [1.0]]); W = np.array([[0.5], [0.5]])
    >>> rom = petrov_galerkin_projection(sys, V, W)
    >>> A, B, C, D = rom.linearize_matrices()
    >>> float(A[0, 0]), float(B[0, 0]), float(C[0, 0])
    (-1.5, 1.0, 2.0)
    """
    full = as_symbolic(sys, required=True)
    n, m = full.nstates, full.ninputs
    V = _basis(V, n, "V")
    W = _basis(W, n, "W")
    if W.shape != V.shape:
        raise ShapeError(f"W must have the shape of V {V.shape}, got {W.shape}")
    k = V.shape[1]
    if k > n:
        raise ShapeError(f"V must have at most n={n} columns, got {k}")
    err = float(np.max(np.abs(W.T @ V - np.eye(k))))
    if not err <= biorthogonality_tol:
        raise ParameterError(f"W.T @ V must be the identity; max|W^T V - I| = {err:.3g} > "
                             f"biorthogonality_tol={biorthogonality_tol}")
    # default: the system's operating point (a reduced model's z_eq: its x_eq is the full
    # offset of the model it came from)
    x_op, u_op = operating_point(full)
    x_eq = check_vector(x_op if x_eq is None else x_eq, n, "x_eq")
    u_eq = check_vector(u_op if u_eq is None else u_eq, m, "u_eq")

    x_sym, u_sym, _, _ = full.symbols()
    sym = ca.MX.sym if isinstance(x_sym, ca.MX) else ca.SX.sym
    z = sym("z", k)
    u = sym("u", m)
    x = ca.DM(x_eq) + ca.mtimes(ca.DM(V), z)
    xdot = full.f(x, u)
    zdot = ca.mtimes(ca.DM(W.T), xdot)
    y = full.h(x, u)

    base = full.name if full.name and not str(full.name).startswith("sys[") else "sys"
    rom_name = name or casadi_name(f"{base}_rom{k}")
    info = {"full_model": full.name, "reduction": method}
    units = _units(sys)
    if units:
        info["units"] = units
    if getattr(sys, "model_overrides", None):
        info["model_overrides"] = dict(sys.model_overrides)
    info.update(meta or {})
    return ReducedModel(
        z, u, zdot, y, V=V, W=W, x_eq=x_eq, u_eq=u_eq, hsv=hsv, error_bound=error_bound,
        method=method, inputs=list(full.input_labels), outputs=list(full.output_labels),
        full_state_labels=list(full.state_labels), name=rom_name,
        dt_hint=getattr(full, "dt_hint", None), notes=notes,
        model_file=getattr(sys, "model_file", None) or getattr(full, "model_file", None),
        meta=info)


def galerkin_projection(sys, basis, x_eq=None, u_eq=None, *, name=None, meta=None):
    """Galerkin projection (``W = V``) of ``sys`` onto the span of ``basis``.

    A basis with orthonormal columns (as returned by :func:`sailctrl.pod`) is
    used as is (``W = V``); otherwise ``W = V (V^T V)^{-1}`` so that still
    ``W^T V = I`` (the orthogonal projection onto ``range(V)``).

    Parameters
    ----------
    sys : SymbolicSystem or control.StateSpace
    basis : array_like (n, k)
        Basis vectors as columns.
    x_eq : array_like (n,), optional
        Offset ``x = x_eq + V z`` (default ``sys.x_eq`` or zero).  For a POD
        basis of centred snapshots the snapshot mean is a natural choice.
    u_eq : array_like (m,), optional

    Returns
    -------
    ReducedModel
        With ``method="galerkin"``, ``hsv=None``, ``error_bound=None``.

    Examples
    --------
    >>> import numpy as np, control as ct, sailctrl
    >>> sys = ct.ss(-np.diag([1.0, 2.0, 3.0]), np.ones((3, 1)), np.ones((1, 3)), 0)
    >>> rom = galerkin_projection(sys, np.eye(3)[:, :2])
    >>> np.allclose(rom.W.T @ rom.V, np.eye(2))
    True
    """
    full = as_symbolic(sys, required=True)
    V = _basis(basis, full.nstates, "basis")
    gram = V.T @ V
    k = V.shape[1]
    if np.max(np.abs(gram - np.eye(k))) <= 1e-10:
        W = V.copy()
    else:
        cond = np.linalg.cond(gram)
        if not np.isfinite(cond) or cond > 1e12:
            raise ShapeError(f"basis columns must be linearly independent; cond(V^T V) = "
                             f"{cond:.3g}")
        W = np.linalg.solve(gram, V.T).T
    return petrov_galerkin_projection(sys, V, W, x_eq, u_eq, method="galerkin", name=name,
                                      meta=meta, biorthogonality_tol=1e-8)
