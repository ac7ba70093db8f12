"""The one small interface every conic back-end of the SCP subproblem implements.

The subproblem (scvx/conic.py) is written in Clarabel's form, whatever solves it:

    minimize 1/2 x^T P x + q^T x   subject to   A x + s = b,  s in K,
    K = {0}^p x R_+^l x SOC(q_1) x ... x SOC(q_k)       (the rows in that order: zero, nonneg, cones)

P is upper triangular CSC; every stored entry of P and A is structure (an explicit zero included), and
`update` changes values only, never the pattern. The duals z are Clarabel's: P x + q + A^T z = 0,
z in K* (free on the zero rows), so the SCP reads its multipliers the same way from every back-end.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sps

CONE_KINDS = ("zero", "nonneg", "soc")


@dataclass
class ConicResult:
    """One conic solve: status (the back-end's own word), ok (an answer to use), infeasible (the back-end
    proved the problem infeasible), x and z (Clarabel's convention, None when not ok), interior-point
    iterations, and the seconds inside the back-end's solve call (data update excluded)."""
    status: str
    ok: bool
    infeasible: bool
    x: np.ndarray | None
    z: np.ndarray | None
    iterations: int
    solve_s: float


class ConicBackend:
    """set up once on a pattern, then update values and solve, as often as wanted."""
    name = "?"

    def setup(self, P, q, A, b, cones, settings: dict) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def update(self, P_data, q, A_data, b) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def solve(self) -> ConicResult:  # pragma: no cover - interface
        raise NotImplementedError


def check_cones(cones) -> tuple[int, int, list]:
    """(p, l, soc sizes) of a cone list [(kind, size), ...] in the order zero, nonneg, soc."""
    p = l = 0
    socs, seen = [], 0
    for kind, size in cones:
        if kind not in CONE_KINDS:
            raise ValueError(f"unknown cone kind {kind!r} (allowed: {', '.join(CONE_KINDS)})")
        rank = CONE_KINDS.index(kind)
        if rank < seen:
            raise ValueError("cones must come in the order zero, nonneg, soc")
        seen = rank
        if kind == "zero":
            p += int(size)
        elif kind == "nonneg":
            l += int(size)
        else:
            socs.append(int(size))
    return p, l, socs


class RowSplit:
    """A CSC matrix split into its first p rows (equations) and the rest (cone rows), with the map from
    the whole matrix's data positions to each part's, so that a value update is two gathers."""

    def __init__(self, A: sps.csc_matrix, p: int):
        A = sps.csc_matrix(A, copy=True)
        if not A.has_sorted_indices:  # the caller's data order is the contract: never reorder it here
            raise ValueError("RowSplit needs a CSC matrix with sorted indices")
        m, n = A.shape
        pos = np.arange(A.nnz)
        rows = A.indices
        cols = np.repeat(np.arange(n), np.diff(A.indptr))
        top, bottom = rows < p, rows >= p
        self.top_pos, self.bottom_pos = pos[top], pos[bottom]  # CSC order is kept within each part
        self.top = sps.csc_matrix((A.data[top], rows[top], _indptr(cols[top], n)), shape=(p, n))
        self.bottom = sps.csc_matrix((A.data[bottom], rows[bottom] - p, _indptr(cols[bottom], n)), shape=(m - p, n))

    def values(self, A_data):
        return A_data[self.top_pos], A_data[self.bottom_pos]


def _indptr(cols, n):
    return np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=n))]).astype(np.int64)
