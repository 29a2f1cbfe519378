"""Compile CasADi functions to a shared library with gcc, cached on disk by content.

One helper for every hot kernel the toolbox compiles (batched trajectories,
MPC stage functions): C from CasADi's ``CodeGenerator``, ``gcc -shared``,
the library kept in ``$SAILCTRL_CACHE`` (default ``<tmp>/sailctrl-cache``)
under a hash of the functions, and loaded with ``casadi.external``.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import casadi as ca

from .errors import ParameterError

__all__ = ["FAST_FLAGS", "CompiledFunction", "CompiledTrajectory", "cache_dir", "compile_library",
           "compile_source", "compiler_available"]

FAST_FLAGS = ("-O3", "-march=native")
"""gcc flags of the hot compiled loops (the RK steps of ``sailctrl.simulate``, the NMPC
stage functions): code for this CPU (vector instructions, fused multiply-add), cached per
machine in ``$SAILCTRL_CACHE``.  Measured: the default sail's 2000 s reduced run 0.114 s
vs 0.151 s at -O2; the 37-state NMPC roll-out 5.3 ms vs 7.9 ms.  Export C with ``sailctrl
export`` for another target."""


def cache_dir():
    """The on-disk cache of compiled libraries (created)."""
    d = Path(os.environ.get("SAILCTRL_CACHE", Path(tempfile.gettempdir()) / "sailctrl-cache"))
    d.mkdir(parents=True, exist_ok=True)
    return d


@functools.lru_cache(maxsize=1)
def _cpu_identity():
    """The CPU model and feature flags (``/proc/cpuinfo``; the platform string elsewhere)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
        keep = [ln for ln in info.splitlines() if ln.startswith(("model name", "flags"))]
        return "\n".join(sorted(set(keep)))
    except OSError:
        import platform
        return platform.processor() + platform.machine()


def compiler_available():
    """True if the C compiler (``$CC``, default gcc) is on the PATH."""
    return shutil.which(os.environ.get("CC", "gcc")) is not None


def compile_library(functions, prefix, flags=("-O2",), required=False, extra_source=""):
    """Path of a shared library holding ``functions`` (compiled once, then cached).

    Parameters
    ----------
    functions : list of casadi.Function
    prefix : str
        File-name prefix of the cached library.
    flags : sequence of str
        Compiler optimisation flags.
    required : bool
        Raise ``ParameterError`` when no compiler is found or compilation
        fails; otherwise return ``None`` (callers fall back to CasADi's
        virtual machine).
    extra_source : str
        C appended to the generated file (it may call the functions; e.g.
        :data:`TRAJECTORY_SOURCE`).
    """
    text = "".join(f.serialize() for f in functions) + extra_source

    def write(tmp):
        cg = ca.CodeGenerator(f"{prefix}.c", {"with_header": False})
        for f in functions:
            cg.add(f)
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            cg.generate()
        finally:
            os.chdir(cwd)
        path = Path(tmp) / f"{prefix}.c"
        if extra_source:
            with open(path, "a") as fh:
                fh.write("\n" + extra_source)
        return path

    return _build(text, write, prefix, flags, required, "the generated C")


def compile_source(source, prefix, flags=("-O2",), required=False):
    """Path of a shared library compiled from the C ``source`` text (cached like
    :func:`compile_library`; ``None`` without a compiler unless ``required``)."""

    def write(tmp):
        path = Path(tmp) / f"{prefix}.c"
        path.write_text(source)
        return path

    return _build(source, write, prefix, flags, required, f"{prefix}.c")


def _build(text, write, prefix, flags, required, what):
    """Compile the C file ``write(tmpdir)`` returns into the cache, keyed by ``text``."""
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        if required:
            raise ParameterError(f"compiling needs a C compiler ({cc!r} not found; set $CC)")
        return None
    text = text + " ".join(flags)
    if any("native" in fl for fl in flags):    # code for this CPU: the CPU is part of the key
        text += _cpu_identity()
    key = hashlib.sha256(text.encode()).hexdigest()[:24]
    so = cache_dir() / f"{prefix}_{key}.so"
    if so.exists():
        return str(so)
    with tempfile.TemporaryDirectory() as tmp:
        src = write(tmp)
        tmp_so = Path(tmp) / f"{prefix}.so"
        res = subprocess.run([cc, *flags, "-fPIC", "-shared", str(src), "-o", str(tmp_so), "-lm"],
                             capture_output=True, text=True)
        if res.returncode != 0:
            if required:
                raise ParameterError(f"{cc} failed on {what}: {res.stderr[-2000:]}")
            return None
        # atomic: concurrent processes may compile the same library
        tmp_final = so.with_suffix(f".{os.getpid()}.tmp")
        shutil.copy(tmp_so, tmp_final)
        os.replace(tmp_final, so)
    return str(so)


def _require_dense(f):
    """ParameterError naming the first sparse input or output of ``f`` (the ctypes callers
    pass dense NumPy memory)."""
    for k in range(f.n_in()):
        if not f.sparsity_in(k).is_dense():
            raise ParameterError(f"{f.name()}: input {k} is not dense")
    for k in range(f.n_out()):
        if not f.sparsity_out(k).is_dense():
            raise ParameterError(f"{f.name()}: output {k} is not dense")


class _WorkBuffers(threading.local):
    """The argument, result and work arrays of a compiled CasADi function, one set per
    thread (a compiled function writes its work arrays: two threads calling it at once on
    shared ones corrupt each other's results)."""

    def __init__(self, f):
        self.sizes = (max(f.sz_arg(), f.n_in(), 1), max(f.sz_res(), f.n_out(), 1),
                      max(f.sz_iw(), 1), max(f.sz_w(), 1))
        self.arrays = None

    def get(self):
        if self.arrays is None:
            import ctypes

            import numpy as np
            na, nr, niw, nw = self.sizes
            self.arrays = ((ctypes.c_void_p * na)(), (ctypes.c_void_p * nr)(),
                           np.zeros(niw, dtype=np.int64), np.zeros(nw))
        return self.arrays


class CompiledFunction:
    """A compiled CasADi function called through ``ctypes`` on NumPy buffers.

    CasADi's Python call converts NumPy inputs element by element (~70 ns per
    value: 70 ms for the 3018 x 256 states of a chunk of sail samples, 5x the
    compiled evaluation); this wrapper passes the arrays' memory instead.
    Inputs and outputs must be dense; an input is given as an array whose
    C-order memory is the column-major matrix (e.g. ``X`` with samples in rows
    for a mapped function's ``n x k`` input); outputs are returned as
    ``(columns, rows)`` C-order arrays (samples in rows for a map).

    Parameters
    ----------
    f : casadi.Function
        The function as compiled into ``so`` (its sizes and sparsity are read from it).
    so : str
        Path of the shared library (:func:`compile_library`).
    """

    def __init__(self, f, so):
        import ctypes
        _require_dense(f)
        self._lib = ctypes.CDLL(so)
        self._fn = getattr(self._lib, f.name())
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        self._buffers = _WorkBuffers(f)
        self.shape_in = [f.size_in(k) for k in range(f.n_in())]
        self.shape_out = [f.size_out(k) for k in range(f.n_out())]
        self.name = f.name()

    def __call__(self, *inputs):
        import numpy as np
        if len(inputs) != len(self.shape_in):
            raise ParameterError(f"{self.name}: {len(self.shape_in)} inputs expected, got "
                                 f"{len(inputs)}")
        arg, res, iw, w = self._buffers.get()
        keep = []
        for k, (x, (r, c)) in enumerate(zip(inputs, self.shape_in)):
            x = np.ascontiguousarray(x, dtype=float)
            if x.size != r * c:
                raise ParameterError(f"{self.name}: input {k} needs {r} x {c} values, got "
                                     f"{x.size}")
            keep.append(x)
            arg[k] = x.ctypes.data
        out = [np.empty((c, r)) for r, c in self.shape_out]
        for k, y in enumerate(out):
            res[k] = y.ctypes.data
        if self._fn(arg, res, iw.ctypes.data, w.ctypes.data, 0):
            raise ParameterError(f"{self.name}: the compiled function returned an error")
        return out


TRAJECTORY_SOURCE = """
/* sailctrl: nsteps samples of step_y(x, u) -> (x_next, y), states and outputs in rows;
   after a sample whose state is not finite the remaining rows are NaN (not computed) */
CASADI_SYMBOL_EXPORT int step_y_trajectory(const casadi_real* x0, const casadi_real* U,
    casadi_real* X, casadi_real* Y, casadi_int nsteps, casadi_int n, casadi_int m,
    casadi_int p, const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w) {
  casadi_int k, i;
  for (k = 0; k < nsteps; ++k) {
    arg[0] = k ? X + (k - 1) * n : x0;
    arg[1] = U + k * m;
    res[0] = X + k * n;
    res[1] = Y + k * p;
    if (step_y(arg, res, iw, w, 0)) return 1;
    for (i = 0; i < n; ++i) {
      casadi_real d = res[0][i] - res[0][i];     /* NaN when not finite */
      if (d != d) {
        for (i = (k + 1) * n; i < nsteps * n; ++i) X[i] = d;
        for (i = (k + 1) * p; i < nsteps * p; ++i) Y[i] = d;
        return 0;
      }
    }
  }
  return 0;
}
"""
"""C driver of a compiled sample ``step_y(x, u) -> (x_next, y)`` (compiled into the same
library with :func:`compile_library`'s ``extra_source``): a trajectory as one C loop,
called by :class:`CompiledTrajectory`.  A run stops at the first sample whose state is not
finite (the rows after it are NaN): a diverging explicit step that ``sailctrl.simulate``
reruns at more substeps costs only the samples up to its blow-up (the default sail's
balanced-6 model after a 0.1 N m pulse, RK4 at 1 substep: non-finite at 22 s, 1.4 ms
instead of the 16 ms of all 2000 samples)."""


class CompiledTrajectory:
    """``(x0, U) -> (X, Y)``: ``nsteps`` samples of a compiled ``step_y`` in one C loop.

    The library must hold ``step_y`` and :data:`TRAJECTORY_SOURCE` (see
    :func:`compile_library`).  ``x0`` (n,), ``U`` (nsteps, m); returns ``X``
    (nsteps, n), the states after each sample, and ``Y`` (nsteps, p), the
    outputs at them.  The arrays' memory is passed as it is (no CasADi
    conversion, ~70 ns per value; no mapaccum to build): the same arithmetic
    as ``step_y``'s mapaccum, bit for bit.

    Parameters
    ----------
    step_y : casadi.Function
        The sample function compiled into ``so`` (sizes read from it).
    so : str
        Path of the shared library.
    """

    def __init__(self, step_y, so):
        import ctypes
        if step_y.n_in() != 2 or step_y.n_out() != 2:
            raise ParameterError(f"{step_y.name()}: a trajectory needs (x, u) -> (x_next, y), "
                                 f"got {step_y.n_in()} inputs and {step_y.n_out()} outputs")
        _require_dense(step_y)
        self.n, self.m = step_y.size1_in(0), step_y.size1_in(1)
        self.p = step_y.size1_out(1)
        self._lib = ctypes.CDLL(so)
        self._fn = self._lib.step_y_trajectory
        self._fn.restype = ctypes.c_int
        ll = ctypes.c_longlong
        self._fn.argtypes = [ctypes.c_void_p] * 4 + [ll] * 4 + [ctypes.c_void_p] * 4
        self._buffers = _WorkBuffers(step_y)

    def __call__(self, x0, U):
        import numpy as np
        x0 = np.ascontiguousarray(x0, dtype=float).reshape(-1)
        U = np.ascontiguousarray(U, dtype=float)
        if x0.size != self.n:
            raise ParameterError(f"x0 needs {self.n} values, got {x0.size}")
        if U.ndim != 2 or U.shape[1] != self.m:
            raise ParameterError(f"U must have shape (nsteps, {self.m}), got {U.shape}")
        N = U.shape[0]
        X, Y = np.empty((N, self.n)), np.empty((N, self.p))
        arg, res, iw, w = self._buffers.get()
        if N and self._fn(x0.ctypes.data, U.ctypes.data, X.ctypes.data, Y.ctypes.data, N,
                          self.n, self.m, self.p, arg, res, iw.ctypes.data, w.ctypes.data):
            raise ParameterError("step_y_trajectory: the compiled step returned an error")
        return X, Y
