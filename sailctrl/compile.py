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

__all__ = ["FAST_FLAGS", "cache_dir", "compile_library", "compile_source", "compiler_available"]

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
