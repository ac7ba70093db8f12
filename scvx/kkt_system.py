"""The polish's linear algebra: the fixed sparsity of one active set's KKT matrices, their fill-reducing
order and SuperLU factors (scvx/polish.py builds one `KKTPattern` per active set and only scatters
values into it at each Newton step).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sps
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

from .kkt_condense import Condensation, scatter_pattern

# dual regularization of the KKT matrix: keeps it nonsingular where active rows are dependent
DUAL_REG = 1e-12
# a KKT column with more entries than both of these is dense (`kkt_order`)
DENSE_MIN, DENSE_FACTOR = 50, 10.0


def sparsity_pattern(M):
    """(row, column) of each structural nonzero of the CasADi matrix M, in its nonzero order."""
    colind, row = M.sparsity().get_ccs()
    return np.asarray(row, np.int64), np.repeat(np.arange(M.shape[1], dtype=np.int64), np.diff(colind))


def nonzeros(M):
    """M's structural nonzeros as a dense column (a CasADi output read straight into numpy)."""
    return ca.vertcat(*M.nonzeros()) if M.nnz() else ca.SX(0, 1)


def kkt_order(K) -> np.ndarray:
    """A fill-reducing symmetric order for this problem's KKT matrices: reverse Cuthill-McKee on all but
    the dense columns, which go last. The dilation s enters every dynamics row, so its column is dense;
    left to SuperLU's COLAMD, or inside RCM, it spreads the fill over the whole band (gl3, 1,620 rows:
    401k factor entries and 48 ms; ordered so, 165k and 12 ms, measured on one max-fuel iterate)."""
    count = np.diff(K.indptr)
    dense = count > max(DENSE_MIN, DENSE_FACTOR * np.median(count))
    keep = np.nonzero(~dense)[0]
    inner = csgraph.reverse_cuthill_mckee(K[keep][:, keep].tocsr(), symmetric_mode=True)
    return np.concatenate([keep[inner], np.nonzero(dense)[0]])


class _Factor:
    """SuperLU's factor of a KKT matrix stored in `kkt_order` (kept, diagonal pivots preferred)."""

    def __init__(self, lu, p):
        self.lu, self.p = lu, p

    def solve(self, rhs):
        x = np.empty_like(rhs)
        x[self.p] = self.lu.solve(rhs[self.p])
        return x


class KKTPattern:
    """The fixed sparsity of one active set's KKT matrices, [[H_FF + delta W, J_AF^T], [J_AF, -reg]] for
    the Newton step and [[W, J_AF^T], [J_AF, -reg]] (W = diag(1 / scale_F^2)) for the minimum-norm
    corrections and least-squares multipliers. Built once per active set: the order, the matrix
    pattern and where each Hessian and Jacobian nonzero goes in it, so each factorization only scatters
    values (the scipy matrices were rebuilt and sliced at every step before, most of a step's cost).

    jrow, jcol / hrow, hcol: the patterns of the full Jacobian and Hessian (`sparsity_pattern`); rows, F: the
    active rows and free columns. Values are passed as the full nonzero vectors. stages: per interval of a
    lifted scheme, (its stage vectors' z indices, its stage equations' rows of g); when every block is whole
    the matrices are factored condensed (`scvx.kkt_condense`), the same system at an explicit scheme's size."""

    def __init__(self, jrow, jcol, hrow, hcol, rows, F, n_g, n_z, W, stages=None):
        m, nF = rows.size, F.size
        rpos = np.full(n_g, -1, np.int64)
        rpos[rows] = np.arange(m)
        cpos = np.full(n_z, -1, np.int64)
        cpos[F] = np.arange(nF)
        self.js = np.nonzero((rpos[jrow] >= 0) & (cpos[jcol] >= 0))[0]
        self.jr, self.jc = rpos[jrow[self.js]], cpos[jcol[self.js]]
        self.hs = np.nonzero((cpos[hrow] >= 0) & (cpos[hcol] >= 0))[0]
        self.hr, self.hc = cpos[hrow[self.hs]], cpos[hcol[self.hs]]
        self.m, self.nF, self.W = m, nF, W
        n = nF + m
        diag_F, diag_A = np.arange(nF), nF + np.arange(m)
        # entries in this order: H_FF, the diagonal of the (1,1) block, J_AF, J_AF^T, -reg
        I = np.concatenate([self.hr, diag_F, nF + self.jr, self.jc, diag_A])
        J = np.concatenate([self.hc, diag_F, self.jc, nF + self.jr, diag_A])
        self.reg = np.full(m, -DUAL_REG)
        self.zero_h = np.zeros(self.hs.size)
        self.condensed = self._condensation(I, J, n, cpos, rpos, stages)
        if self.condensed is not None:
            return
        pattern = sps.csc_matrix((np.ones(I.size), (I, J)), shape=(n, n))
        self.p = kkt_order(pattern)
        ip = np.empty(n, np.int64)
        ip[self.p] = np.arange(n)
        self.indptr, self.indices, self.pos = scatter_pattern(ip[I], ip[J], n)
        self.n, self.nnz = n, self.indices.size

    def _condensation(self, I, J, n, cpos, rpos, stages):
        """A `Condensation` of the lifted stages when every interval's stage vectors are free and its stage
        equations active (so each block is whole), else None (the full matrix is factored)."""
        if not stages:
            return None
        groups = []
        for ycols, srows in stages:
            yk, sk = cpos[ycols], rpos[srows]
            if yk.size != sk.size or np.any(yk < 0) or np.any(sk < 0):
                return None
            groups.append((yk, self.nF + sk))
        if len({g[0].size for g in groups}) != 1:
            return None
        indptr, indices, self.pos = scatter_pattern(I, J, n)
        self.nnz, self.n = indices.size, n
        col = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
        try:
            return Condensation(indices.astype(np.int64), col, n, groups, kkt_order, DUAL_REG)
        except ValueError:  # two blocks coupled: not this structure
            return None

    @classmethod
    def of(cls, H, J, D):
        """(pattern, H values, J values) of scipy matrices H (n x n) and J (m x n), every row and column
        active, W = diag(1 / D^2)."""
        Hc, Jc = sps.coo_matrix(H), sps.coo_matrix(J)
        m, n = Jc.shape
        pat = cls(Jc.row.astype(np.int64), Jc.col.astype(np.int64), Hc.row.astype(np.int64),
                  Hc.col.astype(np.int64), np.arange(m), np.arange(n), m, n, 1.0 / np.asarray(D, float) ** 2)
        return pat, Hc.data.astype(float), Jc.data.astype(float)

    def _factor(self, h, diag, j):
        data = np.bincount(self.pos, weights=np.concatenate([h, diag, j, j, self.reg]), minlength=self.nnz)
        if self.condensed is not None:
            return self.condensed.factor(data)
        K = sps.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))
        try:
            return _Factor(spla.splu(K, permc_spec="NATURAL", options={"SymmetricMode": True}), self.p)
        except RuntimeError:  # SuperLU: "Factor is exactly singular"
            return None

    def newton(self, hn, jn, delta):
        """The factor of the Newton KKT matrix with H + delta W (None: singular)."""
        return self._factor(hn[self.hs], delta * self.W, jn[self.js])

    def rows(self, jn):
        """The factor of [[W, J^T], [J, -reg]] (None: the active rows are dependent)."""
        return self._factor(self.zero_h, self.W, jn[self.js])

    def quad(self, hn, d):
        """d^T H_FF d."""
        return float(np.dot(hn[self.hs], d[self.hr] * d[self.hc]))

    def hess_dense(self, hn):
        """H_FF as a dense matrix (the second-order test's Cholesky factor is dense)."""
        H = np.zeros((self.nF, self.nF))
        np.add.at(H, (self.hr, self.hc), hn[self.hs])
        return H

    def jac_dense(self, jn):
        """J_AF as a dense matrix."""
        A = np.zeros((self.m, self.nF))
        np.add.at(A, (self.jr, self.jc), jn[self.js])
        return A
