"""A tiny array backend shim: one element kernel, two evaluators.

Element kernels in :mod:`sailctrl.fem` are written once, as functions of
strain components (or nodal coordinate components) combined with ``+``,
``*``, ``/`` and the few functions of a backend ``B``:

* :data:`NUMPY` evaluates them on float arrays, one entry per element, so a
  whole element family is evaluated in a handful of vectorized operations;
* :data:`CASADI` evaluates the same code on CasADi ``SX`` scalars of one
  element, from which a ``casadi.Function`` is built and ``map``-ped over the
  elements of a family inside the symbolic plant.

The two must agree to round-off; ``tests/test_fem_elements.py`` checks it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["NUMPY", "CASADI", "backend_of"]


class _NumpyBackend:
    """Vectorized float evaluation (``np.where`` picks branches)."""

    name = "numpy"

    @staticmethod
    def sqrt(x):
        return np.sqrt(x)

    @staticmethod
    def where(cond, a, b):
        return np.where(cond, a, b)

    @staticmethod
    def fmax(a, b):
        return np.maximum(a, b)

    @staticmethod
    def logical_and(a, b):
        return np.logical_and(a, b)

    @staticmethod
    def logical_or(a, b):
        return np.logical_or(a, b)


class _CasadiBackend:
    """Symbolic evaluation on CasADi SX/MX (``if_else`` picks branches).

    ``casadi.if_else`` (not short-circuiting) multiplies the unselected
    branch by an exact zero *test*, so a NaN in the unselected branch (and
    in its derivative) does not leak, which the wrinkling kernel relies on
    at equal principal strains.
    """

    name = "casadi"

    @staticmethod
    def sqrt(x):
        return ca.sqrt(x)

    @staticmethod
    def where(cond, a, b):
        return ca.if_else(cond, a, b)

    @staticmethod
    def fmax(a, b):
        return ca.fmax(a, b)

    @staticmethod
    def logical_and(a, b):
        return ca.logic_and(a, b)

    @staticmethod
    def logical_or(a, b):
        return ca.logic_or(a, b)


NUMPY = _NumpyBackend()
CASADI = _CasadiBackend()


def backend_of(*values):
    """Return :data:`CASADI` if any value is a CasADi type, else :data:`NUMPY`."""
    for v in values:
        if isinstance(v, (ca.SX, ca.MX, ca.DM)):
            return CASADI
    return NUMPY
