"""The compiled node-block LU of the Newton matrix (sailctrl/integrate/blocklu.py).

Truth: a direct solve (SciPy's SuperLU with partial pivoting) of the same
systems, and the residual ``|A x - b|``; the integrator's trajectories with
either factorization agree to the Newton tolerance.
"""

import numpy as np
import pytest
import scipy.sparse as sps
import scipy.sparse.linalg as spla

import sailctrl
from sailctrl.compile import compiler_available
from sailctrl.errors import ParameterError
from sailctrl.integrate import EnergyMomentumIntegrator
from sailctrl.integrate.blocklu import block_lu

pytestmark = pytest.mark.skipif(not compiler_available(), reason="needs a C compiler")


def random_block_matrix(nnodes, bs, rng):
    """A structurally symmetric node-block pattern (a random graph of 'elements'), values
    nonsymmetric, with a dominant block diagonal (like 2 M / h^2 + K)."""
    edges = {(i, i) for i in range(nnodes)}
    for _ in range(3 * nnodes):
        a, b = rng.choice(nnodes, 2, replace=False)
        edges |= {(a, b), (b, a)}
    rows, cols, vals = [], [], []
    for a, b in edges:
        blk = rng.normal(size=(bs, bs))
        if a == b:
            blk = blk @ blk.T + 20.0 * bs * np.eye(bs)
        for i in range(bs):
            for j in range(bs):
                rows.append(a * bs + i)
                cols.append(b * bs + j)
                vals.append(blk[i, j])
    A = sps.csc_matrix((vals, (rows, cols)), shape=(nnodes * bs,) * 2)
    A.sort_indices()
    return A


@pytest.mark.parametrize("bs", [2, 3])
def test_block_lu_solves_like_a_direct_solve(bs):
    rng = np.random.default_rng(bs)
    A = random_block_matrix(60, bs, rng)
    lu = block_lu(A.indptr, A.indices, bs)
    assert lu.factorize(A.data)
    for _ in range(3):
        b = rng.normal(size=A.shape[0])
        x = lu.solve(b)
        ref = spla.spsolve(A, b)
        assert np.max(np.abs(x - ref)) <= 1e-12 * np.max(np.abs(ref))
        assert np.linalg.norm(A @ x - b) <= 1e-12 * np.linalg.norm(b) * np.abs(A).max()
    # new values on the same pattern: refactorized, solves the new system
    A2 = A.copy()
    A2.data = A.data * (1.0 + 0.1 * rng.uniform(size=A.nnz))
    assert lu.factorize(A2.data)
    b = rng.normal(size=A.shape[0])
    assert np.allclose(lu.solve(b), spla.spsolve(A2, b), rtol=0, atol=1e-12 * np.abs(b).max())


def test_block_lu_reports_a_singular_pivot():
    rng = np.random.default_rng(0)
    A = random_block_matrix(20, 3, rng)
    cols = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
    data = np.where((A.indices == 5) | (cols == 5), 0.0, A.data)   # node 1's block: no pivot
    lu = block_lu(A.indptr, A.indices, 3)
    assert not lu.factorize(data)
    assert lu.factorize(A.data)       # and works again on a regular matrix


def test_integrator_block_lu_matches_superlu_on_the_sail():
    """100 s of the coarse sail's 1 deg nutation: the two factorizations give the same
    trajectory to the Newton tolerance, every factorization went to the block LU."""
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 3})
    x0 = plant.initial_state(nutation_deg=1.0)
    runs = {}
    for solver in ("superlu", "block"):
        plant.integrator_options["linear_solver"] = solver
        plant._integrator = None
        runs[solver] = plant.simulate_emm(x0, 100.0, dt=0.5)
        stats = plant.integrator.stats
        if solver == "block":
            assert stats["block_lu"] == stats["factorizations"] > 0
        else:
            assert "block_lu" not in stats
    a, b = runs["superlu"].x, runs["block"].x
    n = plant.ndof
    tol = plant.integrator.tol * plant.integrator.L
    assert np.max(np.abs(a[:, :n] - b[:, :n])) <= 1e3 * tol       # positions: microns
    Ha, Hb = plant.angular_momentum(a), plant.angular_momentum(b)
    assert np.max(np.abs(Ha - Hb)) <= 1e-9 * np.linalg.norm(Ha[0])


def test_linear_solver_is_validated():
    plant = sailctrl.load_model("ikaros", **{"mesh.n": 2})
    with pytest.raises(ParameterError, match="linear_solver"):
        EnergyMomentumIntegrator(plant.structure, linear_solver="umfpack")
