"""System adapters.  Truths: the user's own update/output functions."""

import math

import control as ct
import numpy as np
import pytest

import sailctrl
from sailctrl import NotSymbolicError


def pendulum(upd):
    return ct.nlsys(upd, lambda t, x, u, p: np.array([x[0]]), states=2, inputs=1, outputs=1,
                    name="pendulum")


def test_numpy_written_nlsys_is_traced_and_reduced():
    """A user model written with numpy is traced to CasADi: same dynamics, reducible, exportable."""
    sys_ = pendulum(lambda t, x, u, p: np.array([x[1], -np.sin(x[0]) - 0.3 * x[1] + u[0]]))
    sym = sailctrl.as_symbolic(sys_)
    assert isinstance(sym, sailctrl.SymbolicSystem)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, u = rng.standard_normal(2), rng.standard_normal(1)
        np.testing.assert_allclose(sym.dynamics(0, x, u), sys_.dynamics(0, x, u), rtol=1e-14)
    rom = sailctrl.balanced_truncation(sys_, order=2, t_final=60.0, dt=0.01,
                                       executor="serial", progress=False)
    z, u = np.array([0.1, -0.2]), np.array([0.3])
    xdot, _ = rom.to_casadi()(z, u)
    np.testing.assert_allclose(np.asarray(xdot).ravel(), rom.dynamics(0, z, u), atol=1e-12)


def test_untraceable_nlsys_gets_a_clear_error():
    sys_ = pendulum(lambda t, x, u, p: [x[1], -math.sin(x[0]) + u[0]])
    assert sailctrl.as_symbolic(sys_) is sys_          # numeric algorithms still take it
    g = sailctrl.empirical_gramians(sys_, t_final=5.0, dt=0.01, executor="serial", progress=False)
    assert np.all(np.isfinite(g.wc))
    with pytest.raises(NotSymbolicError, match="accept CasADi symbols.*'pendulum'"):
        sailctrl.balanced_truncation(sys_, order=1, gramians=g)
