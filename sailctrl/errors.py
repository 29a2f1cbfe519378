"""Error classes of sailctrl.

Every error is a :class:`SailctrlError` and also the builtin exception a
Python user would expect (``ValueError``, ``FileNotFoundError``, ...), so
``except ValueError`` keeps working.  Messages name the argument (or the
model-file key) and the bad value.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "SailctrlError",
    "ShapeError",
    "ParameterError",
    "RotationError",
    "OrderError",
    "ModelFileError",
    "TrajectoryDivergedError",
    "ConvergenceError",
    "RomFileError",
    "NotSymbolicError",
    "ClosureWarning",
    "EquilibriumWarning",
    "ControlWarning",
    "SampleStepWarning",
    "GramianQuadratureWarning",
    "UnstableSystemWarning",
    "positive_int",
    "finite_number",
    "direction",
    "positive_per_axis",
]


class SailctrlError(Exception):
    """Base class of every error raised by sailctrl."""


class ShapeError(SailctrlError, ValueError):
    """An array argument has the wrong shape."""


class ParameterError(SailctrlError, ValueError):
    """A scalar or option argument has a bad value (negative, unknown, ...)."""


class RotationError(ParameterError):
    """A perturbation rotation is not an orthogonal matrix of the right size."""


class OrderError(ParameterError):
    """A requested reduced order is impossible (too large, < 1, ...)."""


class ModelFileError(SailctrlError, ValueError):
    """A model or controller file is invalid: unknown key, bad value, bad type.

    The message names the file and the dotted key.
    """


class TrajectoryDivergedError(SailctrlError, ArithmeticError):
    """A trajectory left the region of finite values during a simulation.

    Attributes
    ----------
    run : str
        Description of the run (which gramian, which direction, rotation,
        magnitude).
    time : float
        Time at which divergence was detected.
    """

    def __init__(self, message, run="", time=float("nan")):
        super().__init__(message)
        self.run = run
        self.time = time


class ConvergenceError(SailctrlError, RuntimeError):
    """An iterative solver (Newton, relaxation) did not converge."""


class RomFileError(SailctrlError, ValueError):
    """A saved reduced model is missing, truncated, altered or unreadable."""


class NotSymbolicError(SailctrlError, TypeError):
    """An operation needs a CasADi-symbolic system but got a numeric one."""


class ClosureWarning(UserWarning):
    """A requested model closure was not applied (its fit is not trustworthy); the model is
    built without it and says why."""


class ControlWarning(UserWarning):
    """A closed-loop run met something it handled without stopping (e.g. a controller
    command that was not finite, applied as zero): the run's metrics count it."""


class SampleStepWarning(UserWarning):
    """A run's horizon is not a whole number of the asked sample steps: the samples are
    spread evenly over it at the largest step not above the asked one (said in the
    result's ``info["dt"]``)."""


class GramianQuadratureWarning(UserWarning):
    """The empirical gramians' sample step is coarse for the system's fastest rate and the
    finer quadrature grid it calls for would not fit in memory: modes faster than the
    message says are overstated."""


class UnstableSystemWarning(UserWarning):
    """A reduction's system is unstable at its operating point: the stable-system error
    bound of balanced truncation does not hold (the reduced model's ``error_bound`` is
    None)."""


class EquilibriumWarning(UserWarning):
    """A structure's reference configuration is not an equilibrium and no static
    equilibrium was found: its ``x_eq`` is the reference configuration."""


def positive_int(name, value):
    """``value`` as an ``int`` when it is a whole number >= 1, else :class:`ParameterError`
    naming ``name`` (a string, NaN, 2.5, 0 or True all get the same message)."""
    try:
        ok = not isinstance(value, (bool, str)) and value == int(value) and int(value) >= 1
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ParameterError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def finite_number(name, value, *, minimum=None, strict=False):
    """``value`` as a ``float`` when it is a finite real number (not a bool or a string),
    at least ``minimum`` (above it with ``strict``), else :class:`ParameterError` naming
    ``name``: "must be a finite number", "a positive number" (``minimum=0, strict=True``) or
    "a finite number >= minimum"."""
    try:
        v = float(value)
        ok = not isinstance(value, (bool, str)) and math.isfinite(v) and (
            minimum is None or (v > minimum if strict else v >= minimum))
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        what = ("a finite number" if minimum is None else
                "a positive number" if minimum == 0 and strict else
                f"a finite number {'>' if strict else '>='} {minimum:g}")
        raise ParameterError(f"{name} must be {what}, got {value!r}")
    return v


def direction(name, value, n=3):
    """``value`` as a unit ``n``-vector (float array) when it is ``n`` finite real numbers,
    not all zero, else :class:`ParameterError` naming ``name``."""
    try:
        ok = not isinstance(value, (str, bytes)) and len(value) == n and not any(
            isinstance(v, (bool, str)) for v in value)
        a = [float(v) for v in value] if ok else []
        ok = ok and all(math.isfinite(v) for v in a) and any(v != 0.0 for v in a)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ParameterError(f"{name} must be a nonzero direction of {n} finite numbers, "
                             f"got {value!r}")
    norm = math.sqrt(sum(v * v for v in a))
    return np.array(a) / norm


def positive_per_axis(name, value, n=3):
    """``value`` (one number or ``n``) as a float array of shape ``(n,)`` when every entry is
    a finite number > 0, else :class:`ParameterError` naming ``name``."""
    seq = value if isinstance(value, (list, tuple)) or (
        hasattr(value, "shape") and getattr(value, "ndim", 0) > 0) else [value] * n
    if len(seq) != n:
        raise ParameterError(f"{name} must be one number or {n}, got {value!r}")
    return np.array([finite_number(name, v, minimum=0, strict=True) for v in seq])
