"""Compiled CasADi functions called on NumPy buffers (sailctrl/compile.py).

Truth: CasADi's own evaluation of the same function.
"""

import casadi as ca
import numpy as np
import pytest

from sailctrl.compile import CompiledFunction, compile_library, compile_source, compiler_available
from sailctrl.errors import ParameterError

pytestmark = pytest.mark.skipif(not compiler_available(), reason="needs a C compiler")


def test_compiled_function_equals_casadi_on_a_map():
    x, p = ca.SX.sym("x", 4), ca.SX.sym("p", 2)
    f = ca.Function("f_cf", [x, p], [ca.vertcat(ca.sin(x[0]) * p[0], ca.dot(x, x) + p[1]),
                                     ca.horzcat(x[:2], x[2:])])
    fm = f.map(7)
    cf = CompiledFunction(fm, compile_library([fm], "test_cf"))
    rng = np.random.default_rng(0)
    X, P = rng.normal(size=(7, 4)), rng.normal(size=(7, 2))     # samples in rows
    y0, y1 = cf(X, P)
    r0, r1 = fm(X.T, P.T)
    assert np.allclose(y0, np.asarray(r0).T, rtol=1e-14, atol=0)
    assert np.allclose(y1, np.asarray(r1).T, rtol=1e-14, atol=0)
    with pytest.raises(ParameterError, match="input 0 needs 4 x 7"):
        cf(X[:3], P)
    with pytest.raises(ParameterError, match="2 inputs"):
        cf(X)


def test_compiled_function_refuses_sparse_outputs():
    x = ca.SX.sym("x", 2)
    f = ca.Function("f_sparse", [x], [ca.diag(x)])
    with pytest.raises(ParameterError, match="output 0 is not dense"):
        CompiledFunction(f, compile_library([f], "test_cf_sparse"))


def test_compile_source_caches_by_content(tmp_path, monkeypatch):
    monkeypatch.setenv("SAILCTRL_CACHE", str(tmp_path))
    src = "double twice(double x) { return 2.0 * x; }\n"
    a = compile_source(src, "twice")
    assert a == compile_source(src, "twice")                 # cached
    assert compile_source(src + "\n", "twice") != a          # new content, new library
    import ctypes
    lib = ctypes.CDLL(a)
    lib.twice.restype, lib.twice.argtypes = ctypes.c_double, [ctypes.c_double]
    assert lib.twice(1.25) == 2.5
