"""The dynamics equations g_dyn(z) = 0 of a transcription, linearized interval block by interval block.

SCvx linearizes exactly the equations Ipopt is handed: the defect of every interval *and*, for lifted
implicit schemes, the stage equations of that interval, with the lifted stages kept as subproblem
variables. That keeps the convex subproblem the same discrete problem as the NLP, sparse (each interval
couples only x_k, x_{k+1}, u_k, s and its own stages), and free of any inner Newton solve for the stages
(eliminating them would need an implicit-function Jacobian at every iteration).

For interval block k (rows `transcription.dyn_slices[k]`) the columns with structural nonzeros, taken
once from the CasADi Jacobian sparsity, give a small dense block J_k. Columns of fixed variables
(boundary conditions) are folded into the offset, so the subproblem never carries them:

    g_k(z) ~ J_k,free (z_free - zbar_free) + g_k(zbar)   (z_fixed == zbar_fixed always)
           = J_k,free z_free + c_k,  c_k = g_k(zbar) - J_k,free zbar_free.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocp.compiled import Buffered, compiled_all


@dataclass
class Block:
    rows: slice               # rows of g_dyn
    cols: np.ndarray          # free z indices this block depends on (sorted)
    cols_free: np.ndarray     # the same columns as positions in the free-variable vector


class DynamicsLinearization:
    """Evaluates g_dyn and its per-block dense Jacobians at a reference point."""

    def __init__(self, transcription, free: np.ndarray, compiled: bool = False):
        t = transcription
        self.g_fun = t.function("g_dyn")
        self.jac_fun = t.function("jac_g_dyn")
        if compiled:  # the same functions as generated C (ocp.compiled), built once per expression
            self.g_fun, self.jac_fun = compiled_all([self.g_fun, self.jac_fun])
        self._g_call, self._jac_call = Buffered(self.g_fun), Buffered(self.jac_fun)
        g_sp = self.g_fun.sparsity_out(0)
        self._g_rows = None if g_sp.is_dense() else np.asarray(g_sp.row(), np.int64)  # a structural-zero row
        sp = self.jac_fun.sparsity_out(0)
        rows, cols = (np.asarray(v, dtype=np.int64) for v in sp.get_triplet())  # in CasADi nonzero order
        is_free = np.zeros(t.n_z, dtype=bool)
        is_free[free] = True
        pos_free = -np.ones(t.n_z, dtype=np.int64)
        pos_free[free] = np.arange(free.size)
        self.n_dyn = t.n_dyn
        self.blocks: list[Block] = []
        # Each nonzero of the Jacobian lands in one block buffer (dense, row-major) or is a fixed column.
        dest = -np.ones(rows.size, dtype=np.int64)
        offset = 0
        self._block_offsets = []
        for sl in t.dyn_slices:
            in_block = (rows >= sl.start) & (rows < sl.stop)
            bcols = np.unique(cols[in_block & is_free[cols]])
            local = {c: j for j, c in enumerate(bcols)}
            nrow, ncol = sl.stop - sl.start, bcols.size
            for n in np.nonzero(in_block & is_free[cols])[0]:
                dest[n] = offset + (rows[n] - sl.start) * ncol + local[cols[n]]
            self.blocks.append(Block(sl, bcols, pos_free[bcols]))
            self._block_offsets.append((offset, nrow, ncol))
            offset += nrow * ncol
        self._keep = np.nonzero(dest >= 0)[0]
        self._dest = dest[self._keep]
        self._buffer_size = offset
        # structural nonzeros of each block, as row-major positions inside the block
        self._structure = []
        for o, r, c in self._block_offsets:
            d = self._dest[(self._dest >= o) & (self._dest < o + r * c)]
            self._structure.append(np.unique(d - o))

    def block_structure(self, k: int) -> np.ndarray:
        """Row-major positions (inside block k) of its structural nonzeros."""
        return self._structure[k]

    def residual(self, z: np.ndarray) -> np.ndarray:
        g = self._g_call(z)[0]
        if self._g_rows is not None:
            full = np.zeros(self.n_dyn)
            full[self._g_rows] = g
            return full
        return g

    def jacobian_blocks(self, z: np.ndarray) -> list[np.ndarray]:
        """Dense J_k (rows x free columns) for every block; views into one freshly filled buffer."""
        nz = self._jac_call(z)[0]
        buf = np.zeros(self._buffer_size)
        buf[self._dest] = nz[self._keep]
        return [buf[o:o + r * c].reshape(r, c) for o, r, c in self._block_offsets]

    def offsets(self, z: np.ndarray, g: np.ndarray, blocks: list[np.ndarray]) -> list[np.ndarray]:
        return [g[b.rows] - J @ z[b.cols] for b, J in zip(self.blocks, blocks)]
