"""The reduced model: a projected CasADi system with its bases.

A :class:`ReducedModel` is a :class:`~sailctrl.systems.SymbolicSystem` (so a
``control.NonlinearIOSystem``) whose state is the reduced coordinate ``z``
of a Petrov-Galerkin projection of a full model::

    x = x_eq + V z,      z' = W^T f(x_eq + V z, u),      y = h(x_eq + V z, u)

with ``W^T V = I``.  The projected right-hand side and output are CasADi
expressions in ``z`` and ``u``, so the reduced model is evaluated,
linearized, saved (CasADi's own serialization, no pickles) and exported to C
from the same expressions.

Build one with :func:`sailctrl.balanced_truncation` or
:func:`sailctrl.galerkin_projection`; read a saved one with
:func:`sailctrl.load_rom`.
"""

from __future__ import annotations

import re

import casadi as ca
import numpy as np

from ..errors import ShapeError
from ..systems import SymbolicSystem, check_vector

__all__ = ["ReducedModel", "casadi_name"]

_RESERVED = {"null", "jac", "hess"}


def casadi_name(name, default="rom"):
    """Return ``name`` turned into a valid CasADi function (and C) identifier.

    Letters, digits and single underscores are kept; anything else becomes
    ``_``; a leading digit gets an ``f_`` prefix.

    Examples
    --------
    >>> casadi_name("sys[2] rom")
    'sys_2_rom'
    """
    s = re.sub(r"[^0-9A-Za-z]+", "_", str(name or "")).strip("_")
    s = re.sub(r"_+", "_", s)
    if not s:
        s = default
    if not s[0].isalpha():
        s = "f_" + s
    if s in _RESERVED:
        s = s + "_f"
    return s


class ReducedModel(SymbolicSystem):
    """A reduced-order model ``z' = W^T f(x_eq + V z, u)``, ``y = h(x_eq + V z, u)``.

    Usually built by :func:`sailctrl.balanced_truncation`,
    :func:`sailctrl.galerkin_projection` or :func:`sailctrl.load_rom`;
    the constructor takes the reduced CasADi expressions directly.

    Parameters
    ----------
    z, u : casadi.SX or casadi.MX
        Column symbols of the reduced state (k) and of the input (m).
    zdot, y : casadi.SX or casadi.MX
        Reduced right-hand side (k) and output (p) in ``z``, ``u``.
    V, W : array_like (n, k)
        Trial and test bases of the projection, ``W.T @ V = I``.
    x_eq : array_like (n,)
        Full-state offset (the equilibrium reduced about): ``x = x_eq + V z``.
    u_eq : array_like (m,), optional
        Input at the equilibrium (default zero).  Inputs are *absolute*:
        ``rom.dynamics(t, z, u)`` takes the same ``u`` as the full model.
    hsv : array_like, optional
        All Hankel singular values (descending, not normalized) for balanced
        models; ``None`` otherwise.
    error_bound : float, optional
        ``2 * sum`` of the discarded Hankel values (linear-theory bound on
        the L2 output error per unit L2 input); ``None`` when not applicable.
    method : str
        ``"balanced_truncation"``, ``"galerkin"``, ``"petrov_galerkin"``...
    inputs, outputs : list of str, optional
        Labels, normally those of the full system.
    full_state_labels : list of str, optional
        Labels of the full state (for reference).
    name : str, optional
    dt_hint : float, optional
    notes : list of str, optional
        Remarks made while reducing (e.g. a cut between nearly equal Hankel values).
    model_file : str, optional
        The model file the full system was read from.
    meta : dict, optional
        Free JSON-compatible metadata (units, options...).

    Attributes
    ----------
    V, W, x_eq, u_eq, hsv, error_bound, full_nstates, method, notes, model_file
        As above; ``full_nstates = V.shape[0]``.
    z_eq : ndarray (k,)
        Zeros: the reduced state of the equilibrium.  Note that ``x_eq`` is
        the *full* offset (length ``full_nstates``), as in api.md.

    Examples
    --------
    >>> import numpy as np, control as ct, sailctrl
    >>> sys = ct.ss(-np.eye(3), np.ones((3, 1)), np.ones((1, 3)), 0)
    >>> rom = sailctrl.galerkin_projection(sys, np.eye(3)[:, :1])
    >>> rom.nstates, rom.full_nstates
    (1, 3)
    >>> float(rom.dynamics(0.0, [1.0], [0.0])[0])
    -1.0
    """

    def __init__(self, z, u, zdot, y, *, V, W, x_eq, u_eq=None, hsv=None,
                 error_bound=None, method="petrov_galerkin", inputs=None, outputs=None,
                 full_state_labels=None, name=None, dt_hint=None, notes=None,
                 model_file=None, meta=None):
        k = z.shape[0]
        V = np.array(V, dtype=float, ndmin=2)
        W = np.array(W, dtype=float, ndmin=2)
        if V.ndim != 2 or V.shape[1] != k:
            raise ShapeError(f"V must have shape (n, {k}), got {V.shape}")
        if W.shape != V.shape:
            raise ShapeError(f"W must have the shape of V {V.shape}, got {W.shape}")
        n = V.shape[0]
        super().__init__(z, u, zdot, y, states=[f"z{i + 1}" for i in range(k)],
                         inputs=inputs, outputs=outputs, name=name, x_eq=None, u_eq=u_eq,
                         dt_hint=dt_hint, meta=meta)
        self.V = V
        self.W = W
        self.x_eq = check_vector(x_eq, n, "x_eq")
        self.z_eq = np.zeros(k)
        self.hsv = None if hsv is None else np.asarray(hsv, dtype=float).reshape(-1)
        self.error_bound = None if error_bound is None else float(error_bound)
        self.method = str(method)
        self.full_state_labels = (list(full_state_labels) if full_state_labels is not None
                                  else [f"x[{i}]" for i in range(n)])
        self.notes = list(notes or [])
        self.model_file = None if model_file is None else str(model_file)

    # -- sizes and maps ---------------------------------------------------------------
    @property
    def full_nstates(self):
        """Number of states of the full model (rows of ``V``)."""
        return self.V.shape[0]

    @property
    def model_overrides(self):
        """The dotted model-file overrides of the plant it was reduced from (``{}`` without;
        kept in ``meta``, so also after :func:`~sailctrl.load_rom`), as the sail's models'
        ``model_overrides``."""
        return dict((self.meta or {}).get("model_overrides") or {})

    @property
    def projector(self):
        """The oblique projector ``P = V W^T`` (n x n) onto ``range(V)`` along ``ker(W^T)``."""
        return self.V @ self.W.T

    def initial_state(self, x=None):
        """Reduced initial state: ``reduce_state(x)``, or ``z = 0`` (the equilibrium) by default.

        :func:`sailctrl.simulate` starts a reduced model here when no ``x0`` is given.

        Examples
        --------
        >>> import numpy as np, control as ct, sailctrl
        >>> rom = sailctrl.galerkin_projection(ct.ss(-np.eye(2), [[1], [0]], [[1, 0]], 0),
        ...                                   np.eye(2)[:, :1])
        >>> rom.initial_state(), rom.initial_state([0.5, 1.0])
        (array([0.]), array([0.5]))
        """
        return self.z_eq.copy() if x is None else self.reduce_state(x)

    def reduce_state(self, x):
        """Reduced state ``z = W^T (x - x_eq)``.

        Parameters
        ----------
        x : array_like (n,) or (S, n)
            A full state, or full states as rows.

        Returns
        -------
        ndarray (k,) or (S, k)

        Examples
        --------
        >>> import numpy as np, control as ct, sailctrl
        >>> rom = sailctrl.galerkin_projection(ct.ss(-np.eye(2), [[1], [0]], [[1, 0]], 0),
        ...                                   np.eye(2)[:, :1])
        >>> rom.reduce_state([3.0, 4.0])
        array([3.])
        """
        x = self._rows(x, self.full_nstates, "x")
        z = (x - self.x_eq) @ self.W
        return z

    def reconstruct(self, z):
        """Full state ``x = x_eq + V z`` of a reduced state (or rows of them).

        Parameters
        ----------
        z : array_like (k,) or (S, k)

        Returns
        -------
        ndarray (n,) or (S, n)
        """
        z = self._rows(z, self.nstates, "z")
        return self.x_eq + z @ self.V.T

    @staticmethod
    def _rows(a, n, name):
        arr = np.asarray(a, dtype=float)
        if arr.ndim == 0 and n == 1:
            arr = arr.reshape(1)
        if arr.ndim not in (1, 2) or arr.shape[-1] != n:
            raise ShapeError(f"{name} must have shape ({n},) or (samples, {n}), "
                             f"got {np.shape(a)}")
        return arr

    # -- symbolic access --------------------------------------------------------------
    def to_casadi(self, name=None):
        """casadi.Function with inputs ``["x", "u"]`` and outputs ``["xdot", "y"]``.

        Here ``x`` is the reduced state ``z`` and ``xdot`` its derivative.

        Parameters
        ----------
        name : str, optional
            Function name (default: the model name made a valid identifier).

        Examples
        --------
        >>> import numpy as np, control as ct, sailctrl
        >>> rom = sailctrl.galerkin_projection(ct.ss(-np.eye(2), [[1], [0]], [[1, 0]], 0),
        ...                                   np.eye(2)[:, :1])
        >>> f = rom.to_casadi()
        >>> f.name_in(), f.name_out()
        (['x', 'u'], ['xdot', 'y'])
        """
        z, u, zdot, y = self.symbols()
        fname = casadi_name(name or self.name, default="rom")
        return ca.Function(fname, [z, u], [zdot, y], ["x", "u"], ["xdot", "y"])

    def linearize_matrices(self, x0=None, u0=None):
        """Return ``(A, B, C, D)`` of the reduced model at ``(z0, u0)``.

        The default point is ``z = 0`` (the full ``x_eq``) and ``u = u_eq``.
        """
        z0 = self.z_eq if x0 is None else check_vector(x0, self.nstates, "x0")
        return super().linearize_matrices(z0, u0)

    def save(self, path):
        """Write the model to the directory ``path`` (see :func:`sailctrl.export.files.save_rom`).

        Returns
        -------
        pathlib.Path
            The directory.

        Examples
        --------
        >>> import numpy as np, control as ct, sailctrl, tempfile
        >>> rom = sailctrl.galerkin_projection(ct.ss(-np.eye(2), [[1], [0]], [[1, 0]], 0),
        ...                                   np.eye(2)[:, :1])
        >>> d = rom.save(tempfile.mkdtemp() + "/rom")
        >>> sailctrl.load_rom(d).nstates
        1
        """
        from ..export.files import save_rom
        return save_rom(self, path)

    def describe(self):
        """A JSON-compatible dictionary of the model's metadata (no arrays)."""
        return {
            "name": self.name,
            "method": self.method,
            "nstates": self.nstates,
            "full_nstates": self.full_nstates,
            "ninputs": self.ninputs,
            "noutputs": self.noutputs,
            "state_labels": list(self.state_labels),
            "input_labels": list(self.input_labels),
            "output_labels": list(self.output_labels),
            "full_state_labels": list(self.full_state_labels),
            "error_bound": self.error_bound,
            "dt_hint": self.dt_hint,
            "notes": list(self.notes),
            "model_file": self.model_file,
            "meta": _jsonable(self.meta),
        }

    def __repr__(self):
        eb = "" if self.error_bound is None else f", error_bound={self.error_bound:.3g}"
        return (f"<ReducedModel {self.name}: {self.method}, {self.nstates} of "
                f"{self.full_nstates} states, {self.ninputs} inputs, {self.noutputs} outputs{eb}>")

    def __str__(self):
        lines = [repr(self),
                 f"  inputs:  {list(self.input_labels)}",
                 f"  outputs: {list(self.output_labels)}",
                 f"  states:  {list(self.state_labels)}  (x = x_eq + V z)"]
        if self.hsv is not None:
            lines.append(f"  hsv:     {np.array2string(self.hsv, precision=4)}")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)

    # -- pickling (process pools): CasADi serialization, never pickled expressions --
    def __getstate__(self):
        return {"fun": self.to_casadi().serialize(), "describe": self.describe(),
                "arrays": {"V": self.V, "W": self.W, "x_eq": self.x_eq, "u_eq": self.u_eq,
                           "hsv": self.hsv}}

    def __setstate__(self, state):
        fun = ca.Function.deserialize(state["fun"])
        _init_from_function(self, fun, state["describe"], state["arrays"])


def _init_from_function(obj, fun, info, arrays):
    """(Re)initialize ``obj`` from a CasADi function, metadata and arrays."""
    sym = ca.MX.sym if fun.is_a("MXFunction") else ca.SX.sym
    z = sym("z", fun.size1_in(0))
    u = sym("u", fun.size1_in(1))
    zdot, y = fun(z, u)
    ReducedModel.__init__(
        obj, z, u, zdot, y, V=arrays["V"], W=arrays["W"], x_eq=arrays["x_eq"],
        u_eq=arrays["u_eq"], hsv=arrays.get("hsv"), error_bound=info.get("error_bound"),
        method=info.get("method", "petrov_galerkin"), inputs=info.get("input_labels"),
        outputs=info.get("output_labels"), full_state_labels=info.get("full_state_labels"),
        name=info.get("name"), dt_hint=info.get("dt_hint"), notes=info.get("notes"),
        model_file=info.get("model_file"), meta=info.get("meta"))
    return obj


def _jsonable(obj):
    """Best-effort conversion of ``obj`` to JSON-compatible types."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)  # JSON has no nan/inf
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return str(obj)
