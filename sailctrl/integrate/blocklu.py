"""Node-block sparse LU of the energy-momentum Newton matrix (compiled C, fixed pattern).

The Newton matrix of a finite-element structure is made of ``dim x dim``
node blocks (lumped mass, element tangents, penalty springs) on a pattern
that never changes, structurally symmetric, with a strong block diagonal
(the mass term ``2 M / h^2``).  :class:`BlockLU` orders the *nodes* once
(minimum degree on ``A + A^T``), computes the filled block pattern once
(elimination tree), and then factorizes every new matrix numerically in C
by a left-looking block LU without pivoting, ``A = L U`` with unit block
lower ``L`` (the same no-pivoting policy as the SuperLU path it replaces,
whose ``diag_pivot_thresh`` is 0).  Dense 3 x 3 block updates vectorize;
on the 1509-DOF sail the factorization takes a fraction of SuperLU's time
(``benchmarks/sail.py`` reports the ratio measured in the same run).

A diagonal block whose determinant is not safely non-zero makes
:meth:`BlockLU.factorize` return ``False`` and the caller falls back on
SuperLU with partial pivoting.  Without a C compiler :func:`block_lu`
returns ``None`` (SuperLU is used).
"""

from __future__ import annotations

import ctypes

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from ..compile import FAST_FLAGS, _cpu_identity, compile_source

__all__ = ["BlockLU", "block_lu"]

_SOURCE = r"""
#include <math.h>
#include <string.h>
#define BB (BS * BS)

static int inv_block(const double *a, double *r) {
#if BS == 3
    double c00 = a[4] * a[8] - a[5] * a[7], c01 = a[5] * a[6] - a[3] * a[8],
           c02 = a[3] * a[7] - a[4] * a[6];
    double det = a[0] * c00 + a[1] * c01 + a[2] * c02;
    double sc = fabs(a[0]) + fabs(a[4]) + fabs(a[8]);
    if (!(fabs(det) > 1e-12 * sc * sc * sc)) return 1;
    double d = 1.0 / det;
    r[0] = c00 * d; r[1] = (a[2] * a[7] - a[1] * a[8]) * d; r[2] = (a[1] * a[5] - a[2] * a[4]) * d;
    r[3] = c01 * d; r[4] = (a[0] * a[8] - a[2] * a[6]) * d; r[5] = (a[2] * a[3] - a[0] * a[5]) * d;
    r[6] = c02 * d; r[7] = (a[1] * a[6] - a[0] * a[7]) * d; r[8] = (a[0] * a[4] - a[1] * a[3]) * d;
#else
    double det = a[0] * a[3] - a[1] * a[2];
    double sc = fabs(a[0]) + fabs(a[3]);
    if (!(fabs(det) > 1e-12 * sc * sc)) return 1;
    double d = 1.0 / det;
    r[0] = a[3] * d; r[1] = -a[1] * d; r[2] = -a[2] * d; r[3] = a[0] * d;
#endif
    return 0;
}

/* x -= a * b (row-major BS x BS blocks) */
static inline void gemm_sub(double *restrict x, const double *restrict a, const double *restrict b) {
    for (int i = 0; i < BS; i++)
        for (int k = 0; k < BS; k++) {
            double aik = a[i * BS + k];
            for (int j = 0; j < BS; j++) x[i * BS + j] -= aik * b[k * BS + j];
        }
}

static inline void gemm_set(double *restrict x, const double *restrict a, const double *restrict b) {
    for (int i = 0; i < BS; i++)
        for (int j = 0; j < BS; j++) {
            double s = 0.0;
            for (int k = 0; k < BS; k++) s += a[i * BS + k] * b[k * BS + j];
            x[i * BS + j] = s;
        }
}

/* Factorize: A blocks (acolptr, arow, aval) into the filled pattern (colptr, row, diag).
   val holds U_KJ (rows < J), inv(U_JJ) (at diag[J]) and L_IJ (rows > J).
   Returns -1 on success, else the block column of a singular pivot. */
int blocklu_factor(int n, const int *acolptr, const int *arow, const double *aval,
                   const int *colptr, const int *row, const int *diag, double *val, double *work) {
    double u[BB];
    for (int J = 0; J < n; J++) {
        for (int p = colptr[J]; p < colptr[J + 1]; p++) memset(work + (size_t)row[p] * BB, 0, sizeof u);
        for (int p = acolptr[J]; p < acolptr[J + 1]; p++)
            memcpy(work + (size_t)arow[p] * BB, aval + (size_t)p * BB, sizeof u);
        for (int p = colptr[J]; p < diag[J]; p++) {
            int K = row[p];
            memcpy(u, work + (size_t)K * BB, sizeof u);
            memcpy(val + (size_t)p * BB, u, sizeof u);
            for (int q = diag[K] + 1; q < colptr[K + 1]; q++)
                gemm_sub(work + (size_t)row[q] * BB, val + (size_t)q * BB, u);
        }
        double *dinv = val + (size_t)diag[J] * BB;
        if (inv_block(work + (size_t)J * BB, dinv)) return J;
        for (int p = diag[J] + 1; p < colptr[J + 1]; p++)
            gemm_set(val + (size_t)p * BB, work + (size_t)row[p] * BB, dinv);
    }
    return -1;
}

/* a[slot[i]] += v[i], i < m: element values summed into the blocks (the assembly) */
void blocklu_accumulate(int m, const long *slot, const double *v, double *a) {
    for (int i = 0; i < m; i++) a[slot[i]] += v[i];
}

/* Solve L U x = b in place (b: n blocks of BS, already in the factor's node order). */
void blocklu_solve(int n, const int *colptr, const int *row, const int *diag, const double *val,
                   double *b) {
    for (int K = 0; K < n; K++) {
        const double *y = b + (size_t)K * BS;
        for (int q = diag[K] + 1; q < colptr[K + 1]; q++) {
            const double *l = val + (size_t)q * BB;
            double *z = b + (size_t)row[q] * BS;
            for (int i = 0; i < BS; i++)
                for (int k = 0; k < BS; k++) z[i] -= l[i * BS + k] * y[k];
        }
    }
    double x[BS];
    for (int J = n - 1; J >= 0; J--) {
        const double *dinv = val + (size_t)diag[J] * BB;
        double *y = b + (size_t)J * BS;
        for (int i = 0; i < BS; i++) {
            double s = 0.0;
            for (int k = 0; k < BS; k++) s += dinv[i * BS + k] * y[k];
            x[i] = s;
        }
        for (int i = 0; i < BS; i++) y[i] = x[i];
        for (int p = colptr[J]; p < diag[J]; p++) {
            const double *uu = val + (size_t)p * BB;
            double *z = b + (size_t)row[p] * BS;
            for (int i = 0; i < BS; i++)
                for (int k = 0; k < BS; k++) z[i] -= uu[i * BS + k] * x[k];
        }
    }
}
"""

_LIBS = {}


def _library(bs):
    """The compiled factor/solve pair for block size ``bs`` (None without a compiler)."""
    key = (bs, _cpu_identity())
    if key not in _LIBS:
        so = compile_source(f"#define BS {bs}\n" + _SOURCE, f"blocklu{bs}", flags=FAST_FLAGS)
        lib = None
        if so is not None:
            lib = ctypes.CDLL(so)
            ip, dp = ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_double)
            lib.blocklu_factor.argtypes = [ctypes.c_int, ip, ip, dp, ip, ip, ip, dp, dp]
            lib.blocklu_factor.restype = ctypes.c_int
            lib.blocklu_solve.argtypes = [ctypes.c_int, ip, ip, ip, dp, dp]
            lib.blocklu_solve.restype = None
            vp = ctypes.c_void_p                 # addresses (ints): no per-call casts
            lib.blocklu_accumulate.argtypes = [ctypes.c_int, vp, vp, vp]
            lib.blocklu_accumulate.restype = None
        _LIBS[key] = lib
    return _LIBS[key]


def _ptr(a, kind):
    return a.ctypes.data_as(ctypes.POINTER(kind))


def _filled_pattern(P):
    """Columns (sorted row lists, diagonal included) of the LU fill of the symmetric
    pattern ``P`` (CSC, natural order): ``L`` by the elimination tree, ``U = L^T``."""
    n = P.shape[0]
    lower = [set() for _ in range(n)]
    children = [[] for _ in range(n)]
    for j in range(n):
        s = {int(i) for i in P.indices[P.indptr[j]:P.indptr[j + 1]] if i > j}
        for k in children[j]:
            s |= lower[k]
        s.discard(j)
        lower[j] = s
        if s:
            children[min(s)].append(j)
    upper = [[] for _ in range(n)]
    for j in range(n):
        for i in lower[j]:
            upper[i].append(j)          # U(j, i) for the column i
    cols = [sorted(upper[j]) + [j] + sorted(lower[j]) for j in range(n)]
    return cols


class BlockLU:
    """Numeric node-block LU on a fixed sparsity pattern (see module docstring).

    Parameters
    ----------
    indptr, indices : arrays
        CSC pattern (``n x n`` scalars, ``n = nnodes * bs``) of every matrix
        to be factorized; structurally symmetric.
    bs : int
        Block size (the spatial dimension, 2 or 3).
    lib : ctypes library
        From :func:`block_lu`.
    """

    def __init__(self, indptr, indices, bs, lib):
        indptr, indices = np.asarray(indptr), np.asarray(indices)
        n = indptr.size - 1
        if n % bs:
            raise ValueError(f"matrix size {n} is not a multiple of the block size {bs}")
        self.n, self.bs, self.lib = n, bs, lib
        N = n // bs
        self.N = N
        cols = np.repeat(np.arange(n), np.diff(indptr))
        rb, cb = indices // bs, cols // bs
        node = sps.csc_matrix((np.ones(rb.size), (rb, cb)), shape=(N, N))
        node = node + node.T + sps.identity(N)
        node.data[:] = 1.0
        node = node + sps.diags(np.asarray(node.sum(axis=0)).ravel() + 1.0)   # dominant dummy
        perm = spla.splu(node.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                         options={"SymmetricMode": True}).perm_c
        p = np.argsort(perm)                    # new node k is old node p[k]
        inv = np.empty(N, dtype=np.int64)
        inv[p] = np.arange(N)
        self.node_perm = p
        self.dof_perm = (p[:, None] * bs + np.arange(bs)[None, :]).ravel()
        Pn = node[p][:, p].tocsc()
        Pn.sort_indices()
        fcols = _filled_pattern(Pn)
        self.colptr = np.concatenate([[0], np.cumsum([len(c) for c in fcols])]).astype(np.intc)
        self.row = np.concatenate([np.asarray(c) for c in fcols]).astype(np.intc)
        self.diag = np.array([self.colptr[j] + c.index(j) for j, c in enumerate(fcols)],
                             dtype=np.intc)
        # the input matrix's blocks (in new node order) and where each scalar goes
        nr, nc = inv[rb], inv[cb]
        bkey = nc.astype(np.int64) * N + nr
        ukeys, binv = np.unique(bkey, return_inverse=True)
        acol = ukeys // N
        self.acolptr = np.searchsorted(acol, np.arange(N + 1)).astype(np.intc)
        self.arow = (ukeys % N).astype(np.intc)
        self.nablk = ukeys.size
        self.amap = binv * (bs * bs) + (indices % bs) * bs + (cols % bs)
        self.val = np.zeros(self.row.size * bs * bs)
        self.work = np.zeros(N * bs * bs)
        self._a = np.zeros(self.nablk * bs * bs)
        self.fill = int(self.row.size) * bs * bs
        ip, dp = ctypes.c_int, ctypes.c_double
        self._args = (_ptr(self.acolptr, ip), _ptr(self.arow, ip), _ptr(self._a, dp),
                      _ptr(self.colptr, ip), _ptr(self.row, ip), _ptr(self.diag, ip),
                      _ptr(self.val, dp), _ptr(self.work, dp))
        self._slots = None

    def _factor(self):
        return self.lib.blocklu_factor(self.N, *self._args) < 0

    def factorize(self, data):
        """Factorize the matrix with CSC values ``data``; False at a singular block pivot."""
        self._a[:] = 0.0
        self._a[self.amap] = data
        return self._factor()

    def set_assembly(self, inv, sizes):
        """Assemble from value arrays directly (:meth:`factorize_parts`): ``inv`` maps the
        concatenated values to the CSC positions, ``sizes`` the values per part."""
        slot = np.ascontiguousarray(self.amap[inv], dtype=np.int_)
        off = np.concatenate([[0], np.cumsum(sizes)])
        self._slot = slot
        self._slots = [(slot[off[k]:].ctypes.data, int(sizes[k])) for k in range(len(sizes))]

    def factorize_parts(self, parts):
        """Factorize ``sum of parts`` (value arrays, or callables returning them, in the
        order of :meth:`set_assembly`); False at a singular block pivot."""
        a = self._a
        a[:] = 0.0
        acc = self.lib.blocklu_accumulate
        ap = a.ctypes.data
        for (slot, m), p in zip(self._slots, parts):
            v = np.ascontiguousarray(p() if callable(p) else p, dtype=float).reshape(-1)
            if v.size != m:
                raise ValueError(f"assembly part has {v.size} values, expected {m}")
            acc(m, slot, v.ctypes.data, ap)
        return self._factor()

    def solve(self, b):
        """``x`` with ``A x = b`` for the last factorized matrix."""
        b = np.asarray(b, dtype=float)
        y = np.ascontiguousarray(b[self.dof_perm])
        a = self._args
        self.lib.blocklu_solve(self.N, a[3], a[4], a[5], a[6], _ptr(y, ctypes.c_double))
        x = np.empty_like(y)
        x[self.dof_perm] = y
        return x


def block_lu(indptr, indices, bs):
    """A :class:`BlockLU` for the pattern, or ``None`` without a C compiler."""
    lib = _library(int(bs))
    return None if lib is None else BlockLU(indptr, indices, int(bs), lib)
