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
scheme's size: SuperLU factors that, and the blocks are solved through G^-1 (one batched inverse of the
intervals' n_y x n_y matrices). It is the same linear system, solved exactly. On gl3's polish (1,624 KKT
rows, 448 after condensation) SuperLU's factor has 24,215 entries instead of 146,564.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla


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
        I, J = iq[I], iq[J]
        red = sps.csc_matrix((np.ones(I.size), (I, J)), shape=(nR, nR))
        red.sum_duplicates()
        red.sort_indices()
        self.indptr, self.indices, self.nnz = red.indptr, red.indices, red.nnz
        keys = np.repeat(np.arange(nR, dtype=np.int64), np.diff(red.indptr)) * nR + red.indices
        self.pos = np.searchsorted(keys, J * nR + I)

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
        M = Cs @ Ginv.transpose(0, 2, 1)  # C_s G^-T
        U = Cy @ M.transpose(0, 2, 1)
        U = U + U.transpose(0, 2, 1) - M @ H @ M.transpose(0, 2, 1)  # C B0^-1 C^T
        W = (Cy - M @ H) @ Ginv  # (P B0^-1 C^T)^T: the multipliers' part of B0^-1 C^T
        U += self.reg * W @ W.transpose(0, 2, 1)
        data = np.bincount(self.pos, weights=np.concatenate([values[self.e_rr], -U.ravel()[~self.u_pad]]),
                           minlength=self.nnz)
        K = sps.csc_matrix((data, self.indices, self.indptr), shape=(self.R.size, self.R.size))
        try:
            lu = spla.splu(K, permc_spec="NATURAL", options={"SymmetricMode": True})
        except RuntimeError:  # SuperLU: "Factor is exactly singular"
            return None
        return CondensedFactor(self, lu, H, Ginv, Cy, Cs)


class CondensedFactor:
    """Solves K x = b through the reduced factor and the blocks (the interface of the full factor)."""

    def __init__(self, c: Condensation, lu, H, Ginv, Cy, Cs):
        self.c, self.lu, self.H, self.Ginv, self.Cy, self.Cs = c, lu, H, Ginv, Cy, Cs
        self.GinvT = Ginv.transpose(0, 2, 1)

    def _blocks0(self, by, bs):
        """B0^-1 [by; bs], block by block."""
        ty = np.einsum("kij,kj->ki", self.Ginv, bs)
        ts = np.einsum("kij,kj->ki", self.GinvT, by - np.einsum("kij,kj->ki", self.H, ty))
        return ty, ts

    def _blocks(self, by, bs):
        """B^-1 [by; bs] = B0^-1 b + reg B0^-1 P B0^-1 b."""
        ty, ts = self._blocks0(by, bs)
        cy, cs = self._blocks0(np.zeros_like(ts), ts)
        return ty + self.c.reg * cy, ts + self.c.reg * cs

    def solve(self, b):
        c = self.c
        by, bs = b[c.Y], b[c.S]
        ty, ts = self._blocks(by, bs)
        push = np.einsum("kij,kj->ki", self.Cy, ty) + np.einsum("kij,kj->ki", self.Cs, ts)
        pad = c.Rk < 0
        bfull = b.astype(float).copy()
        np.subtract.at(bfull, c.Rk[~pad], push[~pad])
        bR = bfull[c.R]
        xR = np.empty(c.R.size)
        xR[c.q] = self.lu.solve(bR[c.q])
        x = np.zeros(c.n)
        x[c.R] = xR
        xk = np.where(pad, 0.0, x[np.maximum(c.Rk, 0)])
        ry = by - np.einsum("kji,kj->ki", self.Cy, xk)
        rs = bs - np.einsum("kji,kj->ki", self.Cs, xk)
        xy, xs = self._blocks(ry, rs)
        x[c.Y], x[c.S] = xy, xs
        return x
