"""Curvature for the convex model: the Hessian of the Lagrangian of the nonconvex rows, block by block,
made positive semidefinite.

With y the multipliers of the linearized dynamics rows and mu those of the linearized T_min rows (both
Clarabel duals of the previous subproblem), the second-order model adds 1/2 dz^T H dz with

    H = sum_k PSD( H_k ),   H_k = d2/dz_k2 [ y_k . g_k(z) ] + mu_k * d2/du_k2 [ alpha_k (T_min - |u_k|) ]
                                  + (the objective's share, see below)

where z_k are the columns of interval block k (x_k, x_{k+1}, u_k, s, its lifted stages). Each interval
couples only its own columns, so H_k is a small dense matrix (32 x 32 for an explicit scheme, 60 x 60
for GL2), and the model's curvature keeps the transcription's block-banded sparsity.

PSD repair by eigenvalue clipping of each block (negative eigenvalues set to zero, the eigenvectors
kept): it is the closest PSD matrix in the Frobenius norm, so a block that is already PSD is left exactly
as it is (checked first, no round-off from a reconstruction) and positive curvature is never damped. We
chose it over a damped (shifted) block update because a shift adds curvature in every direction of a
block — including the ones the exact Hessian says are flat, which are exactly the valleys SCvx crawls
along — while clipping only drops the directions in which a convex model cannot follow the Hessian.
The trust region and the exact-penalty safeguard remain the globalization.

The objective's Hessian (zero for min-fuel, max-fuel and feasibility; not zero for a nonlinear objective
such as J_r) is one more block on its own structural columns, repaired the same way.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ocp.compiled import Buffered, compiled_all


# Eigenvalues above -ROUNDOFF * max|eigenvalue| are round-off of a PSD block (a rank-deficient J^T J has
# them), not negative curvature.
ROUNDOFF = 1e-12


def psd_clip(B: np.ndarray) -> np.ndarray:
    """The nearest symmetric PSD matrix to B (Frobenius norm): negative eigenvalues clipped to 0.

    A block that is PSD up to round-off is returned unchanged (symmetrized only)."""
    B = 0.5 * (B + B.T)
    w, V = np.linalg.eigh(B)
    if w.size == 0 or w[0] >= -ROUNDOFF * max(1.0, float(np.max(np.abs(w)))):
        return B
    w = np.where(w > 0.0, w, 0.0)
    return (V * w) @ V.T


class LagrangianHessian:
    """Per-block exact Hessians of y_k . g_k and of the objective, as CasADi functions of (z, y)."""

    def __init__(self, transcription, blocks, free: np.ndarray, compiled: bool = False):
        t = transcription
        z = t.z
        g = t.g[: t.n_dyn]
        self.blocks = blocks
        y = ca.SX.sym("y", t.n_dyn)
        outs = []
        for b in blocks:
            zc = ca.vertcat(*[z[int(i)] for i in b.cols])
            yk = y[b.rows]
            outs.append(ca.hessian(ca.dot(yk, g[b.rows]), zc)[0])
        self.block_fun = ca.Function("hess_blocks", [z, y], outs)
        # the objective's curvature on its structural free columns (empty for a linear objective)
        hf = ca.hessian(t.f, z)[0]
        sp = hf.sparsity()
        rows, cols = (np.asarray(v, np.int64) for v in sp.get_triplet())
        is_free = np.zeros(t.n_z, bool)
        is_free[free] = True
        ocols = np.unique(np.concatenate([rows, cols])) if rows.size else np.zeros(0, np.int64)
        self.objective_cols = ocols[is_free[ocols]]
        if self.objective_cols.size:
            zc = ca.vertcat(*[z[int(i)] for i in self.objective_cols])
            self.objective_fun = ca.Function("hess_f", [z], [ca.hessian(t.f, zc)[0]])
        else:
            self.objective_fun = None
        if compiled:  # the same functions as generated C (ocp.compiled), built once per expression
            funs = compiled_all([self.block_fun] + ([self.objective_fun] if self.objective_fun is not None else []))
            self.block_fun, self.objective_fun = funs[0], (funs[1] if len(funs) > 1 else None)
        self._block_call = Buffered(self.block_fun)
        self._block_pattern = [_dense_pattern(self.block_fun.sparsity_out(i)) for i in range(self.block_fun.n_out())]
        self._objective_call = self._objective_pattern = None
        if self.objective_fun is not None:
            self._objective_call = Buffered(self.objective_fun)
            self._objective_pattern = _dense_pattern(self.objective_fun.sparsity_out(0))

    def blocks_at(self, z: np.ndarray, y: np.ndarray) -> list[np.ndarray]:
        """Dense exact block Hessians H_k (rows and columns: the block's columns, in order)."""
        return [_dense(nz, pat) for nz, pat in zip(self._block_call(z, y), self._block_pattern)]

    def objective_at(self, z: np.ndarray) -> np.ndarray | None:
        if self._objective_call is None:
            return None
        return _dense(self._objective_call(z)[0], self._objective_pattern)


def _dense_pattern(sp) -> tuple:
    """(shape, rows, columns) of a CasADi sparsity's nonzeros, in its nonzero order."""
    rows, cols = (np.asarray(v, np.int64) for v in sp.get_triplet())
    return (sp.size1(), sp.size2()), rows, cols


def _dense(nz: np.ndarray, pattern) -> np.ndarray:
    """The dense matrix of the nonzeros nz laid out by `_dense_pattern`."""
    shape, rows, cols = pattern
    M = np.zeros(shape)
    M[rows, cols] = nz
    return M


def thrust_min_curvature(u: np.ndarray, mu: float, alpha: float) -> np.ndarray:
    """mu * Hessian of alpha (T_min - |u|) at u: -mu alpha (I - e e^T) / |u| (negative semidefinite).

    The linearized row is alpha (T_min - e . u) <= 0 with e = u / |u|; alpha is the row's scale in the
    compiled cone data."""
    n = float(np.linalg.norm(u))
    if n == 0.0 or mu == 0.0:
        return np.zeros((u.size, u.size))
    e = u / n
    return -mu * alpha * (np.eye(u.size) - np.outer(e, e)) / n
