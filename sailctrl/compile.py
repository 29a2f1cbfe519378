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
from pathlib import Path

import casadi as ca

from .errors import ParameterError

__all__ = ["FAST_FLAGS", "CompiledFunction", "cache_dir", "compile_library", "compile_source",
           "compiler_available"]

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


def compile_library(functions, prefix, flags=("-O2",), required=False):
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
    """
    text = "".join(f.serialize() for f in functions)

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
        return Path(tmp) / f"{prefix}.c"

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

        import numpy as np
        for k in range(f.n_in()):
            if not f.sparsity_in(k).is_dense():
                raise ParameterError(f"{f.name()}: input {k} is not dense")
        for k in range(f.n_out()):
            if not f.sparsity_out(k).is_dense():
                raise ParameterError(f"{f.name()}: output {k} is not dense")
        self._lib = ctypes.CDLL(so)
        self._fn = getattr(self._lib, f.name())
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        self._iw = np.zeros(max(f.sz_iw(), 1), dtype=np.int64)
        self._w = np.zeros(max(f.sz_w(), 1))
        self._arg = (ctypes.c_void_p * max(f.sz_arg(), 1))()
        self._res = (ctypes.c_void_p * max(f.sz_res(), 1))()
        self.shape_in = [f.size_in(k) for k in range(f.n_in())]
        self.shape_out = [f.size_out(k) for k in range(f.n_out())]
        self.name = f.name()

    def __call__(self, *inputs):
        import numpy as np
        if len(inputs) != len(self.shape_in):
            raise ParameterError(f"{self.name}: {len(self.shape_in)} inputs expected, got "
                                 f"{len(inputs)}")
        keep = []
        for k, (x, (r, c)) in enumerate(zip(inputs, self.shape_in)):
            x = np.ascontiguousarray(x, dtype=float)
            if x.size != r * c:
                raise ParameterError(f"{self.name}: input {k} needs {r} x {c} values, got "
                                     f"{x.size}")
            keep.append(x)
            self._arg[k] = x.ctypes.data
        out = [np.empty((c, r)) for r, c in self.shape_out]
        for k, y in enumerate(out):
            self._res[k] = y.ctypes.data
        if self._fn(self._arg, self._res, self._iw.ctypes.data, self._w.ctypes.data, 0):
            raise ParameterError(f"{self.name}: the compiled function returned an error")
        return out
