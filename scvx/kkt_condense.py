"""The lifted stages eliminated from the polish's KKT matrices by static condensation.

A lifted scheme's interval k carries its stage vectors y_k (n_y of them) and as many stage equations S_k,
and neither appears anywhere else: y_k enters only its interval's rows, and S_k holds only that
interval's variables. In the KKT matrix K = [[H + D, J^T], [J, -reg]] the unknowns (y_k, the multipliers of
S_k) therefore form one block per interval, coupled to the rest R (nodes, controls, s, the other rows'
multipliers) and to no other interval's block:

    B_k = [[H_yy, G^T], [G, -reg I]],   G = dS_k/dy_k (square, invertible where the stage equations
    are solvable).  With reg = 0,  B0^-1 = [[0, G^-1], [G^-T, -G^-T H_yy G^-1]],

and the dual regularization (reg = 1e-12, `kkt_system.DUAL_REG`) is carried to first order,
B^-1 = B0^-1 + reg B0^-1 P B0^-1 (P selects the multipliers): exact to O(reg^2), far below round-off.
Eliminating every block leaves the Schur complement K_RR - sum_k C_k B_k^-1 C_k^T on R alone, an explicit
scheme's size: SuperLU factors that, and each block's B^-1 is formed from G^-1 (one batched inverse of the
intervals' n_y x n_y matrices). It is the same linear system, solved exactly. On the last Newton matrix of
gl3 max-fuel's polish (1,628 rows, 452 after condensation) SuperLU's factor has 21,772 entries instead of
157,508, a factorization takes 1.9 ms instead of 6.5 and a solve 0.08 ms instead of 0.15
(`python docs/notes/2026-12-22-polish-condensed.py`, which also compares the iterates).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla


def scatter_pattern(I, J, n: int):
    """The CSC pattern (indptr, indices) of the n x n matrix with entries at (I, J), duplicates merged, and
    for each (I, J) pair the position of its value in that pattern's data: values then scatter with one
    bincount (the polish's KKT matrices keep one pattern per active set and change values only)."""
    M = sps.csc_matrix((np.ones(len(I)), (I, J)), shape=(n, n))
    M.sum_duplicates()
    M.sort_indices()
    keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(M.indptr)) * n + M.indices
    return M.indptr, M.indices, np.searchsorted(keys, np.asarray(J) * n + np.asarray(I))


class Condensation:
    """What stays fixed for one active set: where each nonzero of K goes (the reduced matrix K_RR, the
    blocks H_yy and G, the couplings C_y and C_s), the reduced matrix's pattern and its fill-reducing order.

    row, col: the (row, column) of every stored entry of K, in the order of the values `factor` takes;
    groups: per interval, (positions of y_k, positions of S_k's multipliers) in K, of equal length."""

    def __init__(self, row, col, n, groups, order, reg: float):
        ng, ny = len(groups), len(groups[0][0])
        self.reg = float(reg)
        gid = np.full(n, -1, np.int64)
        loc = np.zeros(n, np.int64)
        kind = np.zeros(n, np.int64)  # 0: y, 1: a stage row's multiplier
        self.Y = np.array([g[0] for g in groups], np.int64)
        self.S = np.array([g[1] for g in groups], np.int64)
        for k in range(ng):
            gid[self.Y[k]], gid[self.S[k]] = k, k
            loc[self.Y[k]], loc[self.S[k]] = np.arange(ny), np.arange(ny)
            kind[self.S[k]] = 1
        R = np.nonzero(gid < 0)[0]
        rpos = np.full(n, -1, np.int64)
        rpos[R] = np.arange(R.size)
        gr, gc = gid[row], gid[col]
        if np.any((gr >= 0) & (gc >= 0) & (gr != gc)):
            raise ValueError("two intervals' stages are coupled: no block-wise condensation")
        # the couplings of each block with R, and the rows of R each block touches (padded to one size)
        couple = (gr < 0) & (gc >= 0)
        touched = [np.unique(row[couple & (gc == k)]) for k in range(ng)]
        rmax = max(1, max(t.size for t in touched))
        self.Rk = np.full((ng, rmax), -1, np.int64)  # positions in K; -1: padding
        rloc = np.full((ng, n), -1, np.int64)
        for k, t in enumerate(touched):
            self.Rk[k, :t.size] = t
            rloc[k, t] = np.arange(t.size)
        self.ng, self.ny, self.rmax, self.R, self.n = ng, ny, rmax, R, n
        # each entry's place: K_RR, H_yy (y-y), G (S-y; its transpose y-S is the same number), C_y, C_s
        e = np.arange(row.size)
        self.e_rr = e[(gr < 0) & (gc < 0)]
        yy = (gr >= 0) & (gr == gc) & (kind[row] == 0) & (kind[col] == 0)
        self.e_h, self.h_at = e[yy], (gr[yy], loc[row[yy]], loc[col[yy]])
        sy = (gr >= 0) & (gr == gc) & (kind[row] == 1) & (kind[col] == 0)
        self.e_g, self.g_at = e[sy], (gr[sy], loc[row[sy]], loc[col[sy]])
        cy, cs = couple & (kind[col] == 0), couple & (kind[col] == 1)
        self.e_cy, self.cy_at = e[cy], (gc[cy], rloc[gc[cy], row[cy]], loc[col[cy]])
        self.e_cs, self.cs_at = e[cs], (gc[cs], rloc[gc[cs], row[cs]], loc[col[cs]])
        # the reduced pattern: K_RR's entries and each block's R_k x R_k update
        pad = self.Rk < 0
        ui = np.where(pad, 0, rpos[np.maximum(self.Rk, 0)])
        UI = np.broadcast_to(ui[:, :, None], (ng, rmax, rmax))
        UJ = np.broadcast_to(ui[:, None, :], (ng, rmax, rmax))
        self.u_pad = (pad[:, :, None] | pad[:, None, :]).ravel()
        I = np.concatenate([rpos[row[self.e_rr]], UI.ravel()[~self.u_pad]])
        J = np.concatenate([rpos[col[self.e_rr]], UJ.ravel()[~self.u_pad]])
        nR = R.size
        self.q = order(sps.csc_matrix((np.ones(I.size), (I, J)), shape=(nR, nR)))
        iq = np.empty(nR, np.int64)
        iq[self.q] = np.arange(nR)
        self.indptr, self.indices, self.pos = scatter_pattern(iq[I], iq[J], nR)
        self.nnz = self.indices.size

    def factor(self, values):
        """The condensed factor of K with these entry values, or None where a block's G or the reduced
        matrix is singular."""
        ng, ny, rmax = self.ng, self.ny, self.rmax
        H = np.zeros((ng, ny, ny))
        H[self.h_at] = values[self.e_h]
        G = np.zeros((ng, ny, ny))
        G[self.g_at] = values[self.e_g]
        Cy, Cs = np.zeros((ng, rmax, ny)), np.zeros((ng, rmax, ny))
        Cy[self.cy_at] = values[self.e_cy]
        Cs[self.cs_at] = values[self.e_cs]
        try:
            Ginv = np.linalg.inv(G)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(Ginv)):
            return None
        GinvT = Ginv.transpose(0, 2, 1)
        N = GinvT @ H @ Ginv
        # B^-1 = B0^-1 + reg B0^-1 P B0^-1, block by block (y first, then the multipliers)
        Binv = np.empty((ng, 2 * ny, 2 * ny))
        Binv[:, :ny, :ny] = self.reg * Ginv @ GinvT
        Binv[:, :ny, ny:] = Ginv - self.reg * Ginv @ N
        Binv[:, ny:, :ny] = GinvT - self.reg * N @ GinvT
        Binv[:, ny:, ny:] = -N + self.reg * N @ N
        C = np.concatenate([Cy, Cs], axis=2)
        U = C @ Binv @ C.transpose(0, 2, 1)  # C B^-1 C^T
        data = np.bincount(self.pos, weights=np.concatenate([values[self.e_rr], -U.ravel()[~self.u_pad]]),
                           minlength=self.nnz)
        K = sps.csc_matrix((data, self.indices, self.indptr), shape=(self.R.size, self.R.size))
        try:
            lu = spla.splu(K, permc_spec="NATURAL", options={"SymmetricMode": True})
        except RuntimeError:  # SuperLU: "Factor is exactly singular"
            return None
        return CondensedFactor(self, lu, Binv, C)


class CondensedFactor:
    """Solves K x = b through the reduced factor and the blocks (the interface of the full factor)."""

    def __init__(self, c: Condensation, lu, Binv, C):
        self.c, self.lu, self.Binv, self.C = c, lu, Binv, C
        self.E = np.concatenate([c.Y, c.S], axis=1)  # each block's unknowns: y, then the multipliers

    def solve(self, b):
        c = self.c
        bE = b[self.E]
        t = (self.Binv @ bE[:, :, None])[:, :, 0]
        push = (self.C @ t[:, :, None])[:, :, 0]
        pad = c.Rk < 0
        bfull = np.array(b, float)
        np.subtract.at(bfull, c.Rk[~pad], push[~pad])
        xR = np.empty(c.R.size)
        xR[c.q] = self.lu.solve(bfull[c.R][c.q])
        x = np.zeros(c.n)
        x[c.R] = xR
        xk = np.where(pad, 0.0, x[np.maximum(c.Rk, 0)])
        rE = bE - (self.C.transpose(0, 2, 1) @ xk[:, :, None])[:, :, 0]
        x[self.E] = (self.Binv @ rE[:, :, None])[:, :, 0]
        return x
