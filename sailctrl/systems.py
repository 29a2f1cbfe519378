"""System adapters: CasADi-symbolic systems in python-control's interface.

A :class:`SymbolicSystem` is a ``control.NonlinearIOSystem`` whose
right-hand side and output are CasADi expressions.  The same expressions
are evaluated numerically (through compiled CasADi functions), mapped over
many trajectories at once for empirical gramians, projected for reduced
models and exported as C code: one definition, every use.

``control.StateSpace`` systems are converted with :func:`as_symbolic`;
arbitrary ``control.NonlinearIOSystem`` objects are accepted by the
numerical algorithms through their ``dynamics``/``output`` methods.
"""

from __future__ import annotations

import warnings

import casadi as ca
import control as ct
import numpy as np

from .errors import NotSymbolicError, ParameterError, ShapeError

__all__ = ["SymbolicSystem", "as_symbolic", "is_symbolic", "check_vector", "operating_point"]


def operating_point(sys):
    """``(x, u)``: the operating point of ``sys`` in its own state coordinates.

    Reduced models carry the *full* offset as ``x_eq`` (api.md) and their own
    equilibrium as ``z_eq``; plants carry ``x_eq``; anything else is at zero.
    """
    n, m = sys.nstates, sys.ninputs
    x = getattr(sys, "z_eq", None)
    if x is None:
        x = getattr(sys, "x_eq", None)
    x = np.zeros(n) if x is None else np.asarray(x, dtype=float)
    u = getattr(sys, "u_eq", None)
    u = np.zeros(m) if u is None else np.asarray(u, dtype=float)
    return x, u


def _vector_argument(value, n, name):
    """python-control's operating-point arguments: a scalar broadcast to ``n``, a list of
    scalars and arrays joined, then :func:`check_vector`."""
    if isinstance(value, (list, tuple)) and any(np.ndim(v) > 0 for v in value):
        try:
            value = np.concatenate([np.atleast_1d(np.asarray(v, dtype=float)).reshape(-1)
                                    for v in value])
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"{name} must be numbers, got {value!r} ({exc})") from None
    elif np.ndim(value) == 0 and not isinstance(value, str):
        try:
            value = np.full(n, float(value))
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be numbers, got {value!r}") from None
    return check_vector(value, n, name)


def check_vector(value, n, name):
    """Return ``value`` as a float vector of length ``n`` (a new array: what the caller holds
    is not shared) or raise ShapeError (ParameterError when it is not numbers)."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be an array of numbers, got {value!r} ({exc})") \
            from None
    if arr.ndim == 0 and n == 1:
        arr = arr.reshape(1)
    arr = arr.reshape(-1) if arr.ndim == 2 and 1 in arr.shape else arr
    if arr.shape != (n,):
        raise ShapeError(f"{name} must have shape ({n},), got {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} must be finite, got {arr}")
    return arr


class SymbolicSystem(ct.NonlinearIOSystem):
    """A continuous-time nonlinear system defined by CasADi expressions.

    Parameters
    ----------
    x, u : casadi.SX or casadi.MX
        Column symbols of the state (n) and input (m) (MX for large
        finite-element systems built from mapped element kernels).
    xdot, y : casadi.SX or casadi.MX
        Expressions of the state derivative (n) and output (p) in ``x``, ``u``.
    states, inputs, outputs : list of str, optional
        Labels (python-control's keywords).
    name : str, optional
    x_eq, u_eq : array_like, optional
        Equilibrium about which the system is reduced (default zero).
    dt_hint : float, optional
        A step size suited to the system's fastest dynamics, used as the
        default of :func:`sailctrl.simulate`.

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x", 1); u = ca.SX.sym("u", 1)
    >>> sys = SymbolicSystem(x, u, -x + u, x)
    >>> float(sys.dynamics(0.0, [1.0], [0.0])[0])
    -1.0
    """

    def __init__(self, x, u, xdot, y, *, states=None, inputs=None, outputs=None,
                 name=None, x_eq=None, u_eq=None, dt_hint=None, meta=None):
        n, m, p = x.shape[0], u.shape[0], y.shape[0]
        if xdot.shape[0] != n:
            raise ShapeError(f"xdot must have {n} rows (the state size), got {xdot.shape[0]}")
        self._x_sym, self._u_sym = x, u
        self._xdot_expr, self._y_expr = xdot, y
        self._f = ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])
        self._h = ca.Function("h", [x, u], [y], ["x", "u"], ["y"])
        super().__init__(
            self._updfcn, self._outfcn,
            states=states if states is not None else n,
            inputs=inputs if inputs is not None else m,
            outputs=outputs if outputs is not None else p,
            name=name,
        )
        self.x_eq = np.zeros(n) if x_eq is None else check_vector(x_eq, n, "x_eq")
        self.u_eq = np.zeros(m) if u_eq is None else check_vector(u_eq, m, "u_eq")
        self.dt_hint = dt_hint
        self.meta = dict(meta or {})

    # -- python-control callbacks -------------------------------------------------
    def _updfcn(self, t, x, u, params=None):
        self._check_sizes(x, u)
        return np.asarray(self._f(x, u)).reshape(-1)

    def _outfcn(self, t, x, u, params=None):
        self._check_sizes(x, u)
        return np.asarray(self._h(x, u)).reshape(-1)

    def _check_sizes(self, x, u):
        # a wrong size would otherwise surface as CasADi's own RuntimeError
        if np.size(x) != self._f.size1_in(0):
            raise ShapeError(f"x must have {self._f.size1_in(0)} entries (the state of "
                             f"{self.name!r}), got shape {np.shape(x)}")
        if np.size(u) != self._f.size1_in(1):
            raise ShapeError(f"u must have {self._f.size1_in(1)} entries (the inputs of "
                             f"{self.name!r}), got shape {np.shape(u)}")

    # -- symbolic access ------------------------------------------------------------
    @property
    def f(self):
        """casadi.Function ``(x, u) -> xdot``."""
        return self._f

    @property
    def h(self):
        """casadi.Function ``(x, u) -> y``."""
        return self._h

    def symbols(self):
        """Return ``(x, u, xdot, y)``: the SX symbols and expressions."""
        return self._x_sym, self._u_sym, self._xdot_expr, self._y_expr

    def is_input_affine(self):
        """True if ``xdot = f0(x) + g(x) u`` (checked symbolically)."""
        if getattr(self, "_input_affine", None) is None:
            x, u, xdot, _ = self.symbols()
            g = ca.Function("g_affine", [x, u], [ca.jacobian(xdot, u)])
            if g.is_a("MXFunction"):
                # function-call nodes hide the structure: expand to scalar expressions
                g = g.expand()
            xs, us = g.sx_in()
            self._input_affine = not ca.depends_on(g(xs, us), us)
        return self._input_affine

    def input_matrix(self):
        """casadi.Function ``x -> g(x) = d xdot / d u`` (for input-affine systems)."""
        x, u, xdot, _ = self.symbols()
        g = ca.Function("g_xu", [x, u], [ca.jacobian(xdot, u)])
        return ca.Function("g", [x], [g(x, ca.DM.zeros(u.shape))], ["x"], ["g"])

    def to_casadi(self):
        """casadi.Function with inputs ``["x", "u"]`` and outputs ``["xdot", "y"]``."""
        x, u, xdot, y = self.symbols()
        return ca.Function(self.name or "sys", [x, u], [xdot, y], ["x", "u"], ["xdot", "y"])

    def linearize_matrices(self, x0=None, u0=None):
        """Return ``(A, B, C, D)`` at ``(x0, u0)`` (default the equilibrium)."""
        x0 = self.x_eq if x0 is None else check_vector(x0, self.nstates, "x0")
        u0 = self.u_eq if u0 is None else check_vector(u0, self.ninputs, "u0")
        jac = self.__dict__.get("_linearization")
        if jac is None:                         # built once per system (large models: 0.3 s)
            x, u, xdot, y = self.symbols()
            jac = ca.Function("linearization", [x, u],
                              [ca.jacobian(xdot, x), ca.jacobian(xdot, u),
                               ca.jacobian(y, x), ca.jacobian(y, u)])
            self.__dict__["_linearization"] = jac
        n, m, p = self.nstates, self.ninputs, self.noutputs
        # (reshaped: CasADi hands an empty 1 x 0 block to numpy as 0 x 0)
        return tuple(np.asarray(M, dtype=float).reshape(shape) for M, shape in
                     zip(jac(x0, u0), ((n, n), (n, m), (p, n), (p, m))))

    def linearize(self, x0=None, u0=None, t=0, params=None, eps=None, copy_names=False,
                  **kwargs):
        """python-control's ``linearize`` (also what ``control.linearize(sys, ...)`` calls)
        with the exact CasADi Jacobians of :meth:`linearize_matrices` instead of forward
        differences (``eps`` is not used): the differences, at python-control's ``eps =
        1e-6``, spoil a finite-element plant's stiff penalty links (the lowest flexible
        frequency of ``gossamer_case2`` came out 3 % low; session 27).

        ``x0`` defaults to the system's operating point (a plant's ``x_eq``, a reduced
        model's ``z_eq``; ``u0`` then its ``u_eq``); a given ``x0`` with no ``u0`` takes
        ``u0 = 0`` as python-control does; scalars broadcast and lists of arrays are joined
        (python-control's conventions; a short vector is an error here, not padded).  ``t``
        is not used: these systems are time-invariant.  ``copy_names`` and ``**kwargs``
        (``name``, ``states``, ...) as python-control."""
        if params:
            raise ParameterError(f"params: {type(self).__name__} has no parameters, got "
                                 f"{params!r}")
        if isinstance(x0, ct.OperatingPoint):
            u0 = x0.inputs if u0 is None else u0
            x0 = x0.states
        if x0 is None:
            x_op, u_op = operating_point(self)     # a reduced model's own z_eq, not x_eq
            x0, u0 = x_op, u_op if u0 is None else u0
        elif u0 is None:
            u0 = 0.0
        x0, u0 = _vector_argument(x0, self.nstates, "x0"), _vector_argument(u0, self.ninputs, "u0")
        if self.ninputs == 0 and self.noutputs:
            raise ParameterError(f"{type(self).__name__} {self.name!r} has no inputs: "
                                 f"python-control {ct.__version__} cannot hold a StateSpace "
                                 f"with outputs and no inputs (its D would be "
                                 f"{self.noutputs} x 0); use sys.linearize_matrices() for "
                                 f"(A, B, C, D)")
        A, B, C, D = self.linearize_matrices(x0, u0)
        linsys = ct.StateSpace(A, B, C, D, self.dt, remove_useless_states=False)
        if copy_names:
            linsys._copy_names(self, prefix_suffix_name="linearized")
        return ct.StateSpace(linsys, **kwargs)

    def state_jacobians(self, X, U):
        """``A = d xdot / dx`` at each row of ``X`` (N x n) with the inputs ``U`` (N x m):
        an array N x n x n, from one mapped call (the Jacobian of the state equation only,
        built once per system; the default sail's 25-state reduced model: 0.5 ms per state
        in CasADi's virtual machine, where :meth:`linearize_matrices` takes 1 ms)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        U = np.atleast_2d(np.asarray(U, dtype=float))
        if X.shape[1] != self.nstates or U.shape != (len(X), self.ninputs):
            raise ShapeError(f"X and U must have shapes (N, {self.nstates}) and "
                             f"(N, {self.ninputs}), got {X.shape} and {U.shape}")
        jac = self.__dict__.get("_state_jacobian")
        if jac is None:
            x, u, xdot, _ = self.symbols()
            jac = ca.Function("state_jacobian", [x, u], [ca.jacobian(xdot, x)])
            self.__dict__["_state_jacobian"] = jac
        if not len(X):
            return np.zeros((0, self.nstates, self.nstates))
        A = np.asarray(jac.map(len(X))(X.T, U.T), dtype=float)    # n x (N n)
        return A.reshape(self.nstates, len(X), self.nstates).transpose(1, 0, 2)

    # -- pickling (process pools) ---------------------------------------------------
    def __getstate__(self):
        return {
            "fun": self.to_casadi().serialize(),
            "labels": (list(self.state_labels), list(self.input_labels), list(self.output_labels)),
            "name": self.name, "x_eq": self.x_eq, "u_eq": self.u_eq,
            "dt_hint": self.dt_hint, "meta": self.meta,
        }

    def __setstate__(self, state):
        fun = ca.Function.deserialize(state["fun"])
        sym = ca.MX.sym if fun.is_a("MXFunction") else ca.SX.sym
        x = sym("x", fun.size1_in(0))
        u = sym("u", fun.size1_in(1))
        xdot, y = fun(x, u)
        s, i, o = state["labels"]
        SymbolicSystem.__init__(self, x, u, xdot, y, states=s, inputs=i, outputs=o,
                                name=state["name"], x_eq=state["x_eq"], u_eq=state["u_eq"],
                                dt_hint=state["dt_hint"], meta=state["meta"])


def is_symbolic(sys):
    """True if ``sys`` carries CasADi expressions (a :class:`SymbolicSystem`)."""
    return isinstance(sys, SymbolicSystem)


def as_symbolic(sys, *, required=False):
    """Return a :class:`SymbolicSystem` equivalent of ``sys`` when possible.

    ``SymbolicSystem`` is returned as is; a continuous-time
    ``control.StateSpace`` becomes ``xdot = A x + B u, y = C x + D u``; a
    ``control.NonlinearIOSystem`` whose update and output functions can be
    called on CasADi symbols (numpy arithmetic and functions such as
    ``np.sin`` usually can) is traced, and kept only if the traced
    expressions reproduce ``dynamics``/``output`` at random points.
    Anything else is returned unchanged, or raises
    :class:`~sailctrl.errors.NotSymbolicError` if ``required``.
    """
    if isinstance(sys, SymbolicSystem):
        return sys
    if isinstance(sys, (ct.StateSpace, ct.NonlinearIOSystem)) and not ct.isctime(
            sys, strict=False):
        raise ParameterError(f"sys must be a continuous-time system, got dt={sys.dt}")
    if isinstance(sys, ct.StateSpace):
        A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
        x = ca.SX.sym("x", A.shape[0])
        u = ca.SX.sym("u", B.shape[1])
        return SymbolicSystem(x, u, ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u),
                              ca.mtimes(ca.DM(C), x) + ca.mtimes(ca.DM(D), u),
                              states=list(sys.state_labels), inputs=list(sys.input_labels),
                              outputs=list(sys.output_labels), name=sys.name)
    if isinstance(sys, ct.NonlinearIOSystem):
        traced = _trace(sys)
        if traced is not None:
            return traced
    if required:
        raise NotSymbolicError(
            f"sys must be a sailctrl SymbolicSystem, a control.StateSpace, or a "
            f"control.NonlinearIOSystem whose update/output functions accept CasADi symbols "
            f"(numpy operations do; math.sin, float() or branching on values do not) for this "
            f"operation; got {type(sys).__name__} {sys.name!r}")
    return sys


def _as_sx(value, n):
    if isinstance(value, (ca.SX, ca.DM)):
        # a CasADi vector (``A @ x + B @ u`` on SX symbols): numpy cannot take it apart
        if value.numel() != n or (value.numel() and min(value.shape) > 1):
            return None
        return ca.SX(ca.reshape(value, n, 1)) if n else ca.SX.zeros(0)
    arr = np.asarray(value, dtype=object).reshape(-1)
    if arr.size != n:
        return None
    return ca.vertcat(*[v if isinstance(v, ca.SX) else ca.SX(float(v)) for v in arr]) if n else \
        ca.SX.zeros(0)


def _trace(sys, npoints=3, rtol=1e-10):
    """CasADi expressions of a python-control system's update/output functions, if they trace.

    The functions are called on SX symbols (CasADi's numpy mode 1, restored after); the result
    is accepted only if it matches ``sys.dynamics``/``sys.output`` at random points to ``rtol``.
    Returns a :class:`SymbolicSystem` or ``None``.
    """
    n, m = sys.nstates, sys.ninputs
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", m)
    t = ca.SX.sym("t")                  # a time-varying system is not a SymbolicSystem
    params = getattr(sys, "params", {}) or {}
    mode = ca.GlobalOptions.getNumpyMode()
    xdot = y = None
    # CasADi's numpy-aware mode first; user code that builds np.array([...]) of
    # symbols needs the legacy mode (whose FutureWarning is about this tracing, not the
    # user's code: not shown)
    for trial in (1, 0):
        try:
            ca.GlobalOptions.setNumpyMode(trial)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", FutureWarning)
                xdot = _as_sx(sys.updfcn(t, x, u, params), n)
                # no output function: python-control's default output, the state itself
                y = _as_sx(sys.outfcn(t, x, u, params), sys.noutputs) if sys.outfcn else \
                    (x if sys.noutputs == n else None)
            break
        except Exception:  # noqa: BLE001 - any failure means "not traceable this way"
            xdot = y = None
        finally:
            ca.GlobalOptions.setNumpyMode(mode)
    if xdot is None or y is None or ca.depends_on(xdot, t) or ca.depends_on(y, t):
        return None
    out = SymbolicSystem(x, u, xdot, y, states=list(sys.state_labels),
                         inputs=list(sys.input_labels), outputs=list(sys.output_labels),
                         name=sys.name, x_eq=getattr(sys, "x_eq", None),
                         u_eq=getattr(sys, "u_eq", None))
    rng = np.random.default_rng(0)
    for _ in range(npoints):
        # at random times as well: a function of t that did not trace as one (numpy
        # values computed from t before the call, say) shows here
        ts, xs, us = 10.0 * rng.standard_normal(), rng.standard_normal(n), rng.standard_normal(m)
        for a, b in ((out.dynamics(ts, xs, us), sys.dynamics(ts, xs, us)),
                     (out.output(ts, xs, us), sys.output(ts, xs, us))):
            b = np.asarray(b, dtype=float).reshape(-1)
            if not np.allclose(a, b, rtol=rtol, atol=rtol * (1 + np.max(np.abs(b), initial=0))):
                return None
    return out
