"""Perturbations for empirical gramians: rotation sets and exact impulses."""

from __future__ import annotations

import numpy as np

from .errors import ParameterError, RotationError
from .integrate_batch import rk4_step
from .systems import as_symbolic, check_vector, is_symbolic, operating_point

__all__ = ["rotation_set", "split_rotations", "impulse_state"]


def _check_orthogonal(T, size, name):
    T = np.asarray(T, dtype=float)
    if T.shape != (size, size):
        raise RotationError(f"{name} must be a {size}x{size} orthogonal matrix, got shape {T.shape}")
    dev = float(np.max(np.abs(T.T @ T - np.eye(size)))) if size else 0.0
    if not np.isfinite(dev) or dev > 1e-8:
        raise RotationError(f"{name} is not orthogonal: max |T^T T - I| = {dev:.3g}")
    return T


def rotation_set(spec, size, name="rotations"):
    """Expand ``"pm"`` ({I, -I}), ``"p"`` ({I}) or a list of orthogonal matrices."""
    if isinstance(spec, str):
        if spec == "pm":
            return [np.eye(size), -np.eye(size)]
        if spec == "p":
            return [np.eye(size)]
        raise RotationError(f"{name} must be 'pm', 'p' or a list of orthogonal matrices, got {spec!r}")
    try:
        arr = np.asarray(spec, dtype=float)
    except (TypeError, ValueError):
        raise RotationError(f"{name} must be a list of orthogonal matrices, got {spec!r}") from None
    mats = [arr] if arr.ndim == 2 else list(arr) if arr.ndim == 3 else None
    if mats is None:
        raise RotationError(f"{name} must be a matrix or a list of square matrices, "
                            f"got an array of shape {arr.shape}")
    if not mats:
        raise RotationError(f"{name} is an empty list")
    return [_check_orthogonal(T, size, f"{name}[{i}]") for i, T in enumerate(mats)]


def split_rotations(rotations, m, k):
    if isinstance(rotations, tuple) and len(rotations) == 2:
        return (rotation_set(rotations[0], m, "rotations[0] (inputs)"),
                rotation_set(rotations[1], k, "rotations[1] (states)"))
    if isinstance(rotations, str):
        return rotation_set(rotations, m), rotation_set(rotations, k)
    mats = rotation_set(rotations, np.asarray(rotations[0] if len(np.shape(rotations)) == 3
                                              else rotations).shape[0])
    size = mats[0].shape[0]
    if size != m or size != k:
        raise RotationError(
            f"rotations: the matrices are {mats[0].shape} but the system has "
            f"{m} inputs and {k} perturbed state directions; pass a pair "
            f"(input_rotations, state_rotations)")
    return rotation_set(mats, m), rotation_set(mats, k)


def _impulse_state(sys, sym, x_eq, du):
    """State just after the impulse ``du`` at ``x_eq``, or None if not input-affine."""
    if hasattr(sys, "impulse_state"):
        return np.asarray(sys.impulse_state(x_eq, du), dtype=float)
    if sym is None or not sym.is_input_affine():
        return None
    g = sym.input_matrix()
    # time-one flow of xdot = g(x) du (exact for g constant along the flow: RK4 then
    # integrates a polynomial; refined with 64 steps for the general case)
    x = np.array(x_eq, dtype=float)
    du_col = np.asarray(du, dtype=float)
    G = lambda t, z, _: np.asarray(g(z)).reshape(len(x_eq), -1) @ du_col  # noqa: E731
    x = rk4_step(G, 0.0, x, None, 1.0 / 64, 64)
    return x


def impulse_state(sys, du, x=None):
    """State just after an impulsive input ``du`` (N m s, ...) applied at ``x``.

    Exact for input-affine systems (the time-one flow of ``g(x) du``; a
    velocity jump for mechanical systems).  Raises ``ParameterError`` for
    systems that are not input-affine (simulate a short pulse instead).
    """
    sym = as_symbolic(sys)
    sym = sym if is_symbolic(sym) else None
    n = sys.nstates
    x = check_vector(operating_point(sys)[0] if x is None else x, n, "x")
    du = check_vector(du, sys.ninputs, "du")
    out = _impulse_state(sys, sym, x, du)
    if out is None:
        raise ParameterError("sys is not input-affine (or not symbolic): an impulse has no exact "
                             "state jump; simulate a short pulse instead")
    return out


