"""The lifted stages condensed out of the convex subproblem: an implicit scheme's subproblem at an
explicit scheme's size.

A lifted scheme's interval block k has the stage equations S (the leading rows) and the kept equation D
(the last 14 rows: the defect, or x_{k+1} - P(end) where the end value is lifted), over the columns
w (x_k, u_k, s, x_{k+1}: the nodes, controls and dilation) and y (the interval's own lifted vectors, which
appear in no other row, path constraint, bound or objective curvature). Linearized at the reference,

    S:  G_w w + G_y y + c_S = 0          (no virtual control: the stage rows hold exactly in the model)
    D:  D_w w + D_y y + c_D = nu         (the virtual control of the defect, as for an explicit scheme)

so y = R w + r with R = -G_y^{-1} G_w, r = -G_y^{-1} c_S (a dense solve of the interval's n_y x n_y G_y;
exact for the linear model), and the subproblem carries only w:

    (D_w + D_y R) w + (c_D + D_y r) = nu,    1/2 z'Pz + q'z  with  z = E w + e  (E: I on w, R on y).

P's blocks become Z_k' B_k Z_k (+ R_k' diag_y R_k: PTR's and the shift's diagonal on y), Z_k = [I; R_k] over
the block's columns: positive semidefinite when B_k is, so the second-order model's repair carries over.
What changes against the lifted form: the stage equations have no virtual control (they are solved, not
penalized, in the model) and the stages no trust region (the region bounds w, and y follows it through
R); the step length the SCP reads (`Layout.tr_free`) is the region's, over w. The penalty weights of the
stage rows (weight_stage) then act in the merit only, where a candidate's stage equations are
evaluated as before.

After a solve the stages are the linear prediction y = R w + r: the next reference's stage equations hold
to O(|dz|^2), and the merit sees that residual as it sees the defects'. The duals come back in the lifted
form: the defect rows' are the conic solver's, the stage rows' the multipliers the lifted subproblem's
stationarity in y gives at that solution, y_S = -G_y^{-T} ((P z + q)_y + D_y' y_D), so the second-order
model's Lagrangian Hessian reads every row's multiplier as before.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ocp.problem import NX

from .conic import ClarabelSubproblem
from .linearize import Block
from .subproblem import SubproblemError, SubResult


@dataclass
class _Interval:
    """One interval block's split: local rows and columns of S / D and y / w, and their global places."""
    s_rows: np.ndarray
    d_rows: np.ndarray
    w_loc: np.ndarray
    y_loc: np.ndarray
    w_free: np.ndarray        # the w columns as positions in the full free vector
    y_free: np.ndarray        # the y columns as positions in the full free vector
    d_global: np.ndarray      # the D rows as rows of g_dyn


class _ReducedLinearization:
    """The reduced blocks and their structure, as `ClarabelSubproblem` reads a DynamicsLinearization."""

    def __init__(self, blocks, structures):
        self.blocks, self._structures = blocks, structures

    def block_structure(self, k: int) -> np.ndarray:
        return self._structures[k]


class ReducedLayout:
    """The full Layout without the lifted stages and their equations: what the conic subproblem sees."""

    def __init__(self, L):
        t = L.t
        if L.hessian is not None and np.any(L.hessian.objective_cols >= t.ix_Y):
            raise SubproblemError("condense_stages needs an objective without curvature in the lifted stages "
                                  f"(objective '{t.objective_name}' has some)")
        self.t, self.tr_norm, self.curvature = t, L.tr_norm, L.curvature
        keep = L.free < t.ix_Y
        self.keep_pos = np.nonzero(keep)[0]
        self.free = L.free[keep]
        self.fixed, self.z_fixed_values, self.zconst = L.fixed, L.z_fixed_values, L.zconst
        self.pos_free = -np.ones(t.n_z, dtype=np.int64)
        self.pos_free[self.free] = np.arange(self.free.size)
        self.lbf, self.ubf, self.scale_free = L.lbf[keep], L.ubf[keep], L.scale_free[keep]
        if np.any(np.isfinite(L.lbf[~keep])) or np.any(np.isfinite(L.ubf[~keep])):
            raise SubproblemError("condense_stages needs unbounded lifted stages (a stage has a variable bound)")
        self.grad_free = L.grad_free[keep]
        self.n_free = self.free.size
        self.hessian = L.hessian
        self.intervals, blocks, structures = [], [], []
        owner = {}
        for k, b in enumerate(L.lin.blocks):
            is_y = b.cols >= t.ix_Y
            n_rows = b.rows.stop - b.rows.start
            if int(is_y.sum()) != n_rows - NX:
                raise SubproblemError(f"interval {k}: {int(is_y.sum())} lifted columns for {n_rows - NX} stage rows; "
                                      f"condense_stages needs a square stage system")
            for c in b.cols[is_y]:
                if owner.setdefault(int(c), k) != k:
                    raise SubproblemError(f"lifted column {int(c)} appears in intervals {owner[int(c)]} and {k}")
            iv = _Interval(np.arange(n_rows - NX), np.arange(n_rows - NX, n_rows), np.nonzero(~is_y)[0],
                           np.nonzero(is_y)[0], b.cols_free[~is_y], b.cols_free[is_y],
                           b.rows.start + np.arange(n_rows - NX, n_rows))
            self.intervals.append(iv)
            cols_w = b.cols[~is_y]
            blocks.append(Block(slice(NX * k, NX * (k + 1)), cols_w, self.pos_free[cols_w]))
            S = np.zeros((n_rows, b.cols.size), dtype=bool)
            S.flat[L.lin.block_structure(k)] = True
            # (D_w + D_y G_y^-1 G_w): D_w's entries, and every (row of D_y with an entry) x (column of G_w
            # with an entry), G_y^-1 being dense
            red = S[iv.d_rows][:, iv.w_loc] | (S[iv.d_rows][:, iv.y_loc].any(axis=1)[:, None]
                                                 & S[iv.s_rows][:, iv.w_loc].any(axis=0)[None, :])
            structures.append(np.flatnonzero(red))
        self.lin = _ReducedLinearization(blocks, structures)
        self.n_dyn = NX * len(blocks)
        self.d_global = np.concatenate([iv.d_global for iv in self.intervals])
        self.curvature_sets = [b.cols_free for b in blocks]

    def full(self, wf: np.ndarray) -> np.ndarray:
        """z with the reduced variables in place and the stages zero (the caller fills them)."""
        z = np.zeros(self.t.n_z)
        z[self.fixed] = self.z_fixed_values
        z[self.free] = wf
        return z


class CondensedSubproblem:
    """The subproblem of a lifted scheme solved in its condensed form; the SCP sees the lifted one.

    `set` takes the lifted values (every row, every free column) and hands the condensed ones to an
    inner `ClarabelSubproblem` on the `ReducedLayout`; `solve` returns the lifted point and duals."""

    backend = "direct"

    def __init__(self, layout, conic_solver: str = "clarabel", dense_blocks: bool = False):
        self.L = layout
        self.R = ReducedLayout(layout)
        self.inner = ClarabelSubproblem(self.R, conic_solver, dense_blocks)
        self.conic_solver = conic_solver
        self.build_s = self.inner.build_s
        self._lifted = None  # per interval (R_k, r_k, LU of G_y, D_y) of the last set()

    @property
    def P(self):
        return self.inner.P

    @property
    def cone_list(self):
        return self.inner.cone_list

    def set(self, v: dict) -> None:
        L, R = self.L, self.R
        red = {"eta": v["eta"], "thrust_dir": v["thrust_dir"], "lam": np.asarray(v["lam"])[R.d_global]}
        for key in ("lo", "hi", "zbar"):
            red[key] = np.asarray(v[key])[R.keep_pos]
        q_full = np.asarray(v.get("q_free", L.grad_free), float)
        q_red = q_full[R.keep_pos].copy()
        curv = L.curvature and "H_blocks" in v
        diag = np.asarray(v["H_diag"], float) if curv else None
        blocks_in = v.get("H_blocks") if curv else None
        J_red, c_red, B_red, lifted = [], [], [], []
        red_of_full = -np.ones(L.n_free, dtype=np.int64)
        red_of_full[R.keep_pos] = np.arange(R.n_free)
        for k, iv in enumerate(R.intervals):
            J, c = v["J"][k], v["c"][k]
            Gy, Gw = J[np.ix_(iv.s_rows, iv.y_loc)], J[np.ix_(iv.s_rows, iv.w_loc)]
            Dy, Dw = J[np.ix_(iv.d_rows, iv.y_loc)], J[np.ix_(iv.d_rows, iv.w_loc)]
            lu = sla.lu_factor(Gy, check_finite=False)
            Rk = -sla.lu_solve(lu, Gw, check_finite=False)
            rk = -sla.lu_solve(lu, c[iv.s_rows], check_finite=False)
            J_red.append(Dw + Dy @ Rk)
            c_red.append(c[iv.d_rows] + Dy @ rk)
            lifted.append((Rk, rk, lu, Dy))
            w_red = red_of_full[iv.w_free]
            q_red_k = Rk.T @ q_full[iv.y_free]  # E'q on this block's columns
            if curv:
                Z = np.zeros((iv.w_loc.size + iv.y_loc.size, iv.w_loc.size))
                Z[iv.w_loc] = np.eye(iv.w_loc.size)
                Z[iv.y_loc] = Rk
                ez = np.zeros(Z.shape[0])
                ez[iv.y_loc] = rk
                dy = diag[iv.y_free]
                Bk = blocks_in[k] if blocks_in is not None else None
                Bred = Rk.T @ (dy[:, None] * Rk)
                q_red_k = q_red_k + Rk.T @ (dy * rk)
                if Bk is not None:
                    Bred = Bred + Z.T @ Bk @ Z
                    q_red_k = q_red_k + Z.T @ (Bk @ ez)
                B_red.append(0.5 * (Bred + Bred.T))
            np.add.at(q_red, w_red, q_red_k)
        red["J"], red["c"], red["q_free"] = J_red, c_red, q_red
        if curv:
            red.update(H_blocks=B_red, H_objective=v.get("H_objective"), H_diag=diag[R.keep_pos])
        self._lifted = lifted
        self._q_full, self._diag, self._blocks_in = q_full, diag, blocks_in
        self.inner.set(red)

    def _expand(self, res: SubResult) -> SubResult:
        """The lifted point and duals of a condensed solve."""
        L, R = self.L, self.R
        x = res.x
        zf = np.empty(L.n_free)
        zf[R.keep_pos] = x[:R.n_free]
        y_d = res.duals[:R.n_dyn]
        duals = np.zeros(L.n_dyn + res.duals.size - R.n_dyn)
        duals[L.n_dyn:] = res.duals[R.n_dyn:]
        for k, (iv, (Rk, rk, lu, Dy)) in enumerate(zip(R.intervals, self._lifted)):
            zf[iv.y_free] = Rk @ zf[iv.w_free] + rk
        for k, (iv, (Rk, rk, lu, Dy)) in enumerate(zip(R.intervals, self._lifted)):
            yd = y_d[NX * k: NX * (k + 1)]
            grad_y = self._q_full[iv.y_free].copy()  # (P z + q) on the interval's stage columns
            if self._diag is not None:
                grad_y += self._diag[iv.y_free] * zf[iv.y_free]
                Bk = self._blocks_in[k] if self._blocks_in is not None else None
                if Bk is not None:
                    cols = L.lin.blocks[k].cols_free
                    grad_y += (Bk @ zf[cols])[iv.y_loc]
            rows = L.lin.blocks[k].rows
            duals[rows.start + iv.d_rows] = yd
            duals[rows.start + iv.s_rows] = -sla.lu_solve(lu, grad_y + Dy.T @ yd, trans=1, check_finite=False)
        out = SubResult(L.full(zf), res.nu_l1, res.status, True, res.clarabel_s, res.inside_s, res.call_s)
        out.duals, out.iterations = duals, res.iterations
        out.x = None  # the conic solver's own vector is the condensed one: not the lifted layout's
        return out

    def solve(self, settings: dict) -> SubResult:
        res = self.inner.solve(settings)
        return self._expand(res) if res.ok else res

    def fresh(self, setup: dict, settings: dict) -> None:
        """As `ClarabelSubproblem.fresh`, with the lifted set-up values condensed first."""
        self.inner.reset_model()
        self.set(setup)
        self.inner.set_up(settings)

    def build_info(self):
        return self.inner.build_info()

    def thrust_rows(self):
        """As the inner subproblem's, with the rows placed in the lifted dual vector."""
        shift = self.L.n_dyn - self.R.n_dyn
        return [(k, row + shift, uc, coef) for k, row, uc, coef in self.inner.thrust_rows()]
