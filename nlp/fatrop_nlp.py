"""The transcription rewritten stage by stage, the form Fatrop (a structure-exploiting OCP interior-point
solver shipped in CasADi) needs.

Fatrop solves  min f  s.t.  x_{k+1} - F_k(x_k, u_k) = 0 (the gap),  G_k(x_k, u_k) in [lb, ub],
with the decision vector ordered [x_0, u_0, x_1, u_1, ..., x_K] and the constraint rows ordered
[gap_0, G_0, gap_1, G_1, ..., G_K]; every row and every Hessian block may couple only one stage's
(x_k, u_k), and the gap must have coefficient exactly 1 on x_{k+1} (CasADi checks both). So:

* stage state   x_k = [X_k (14), s_k]; s is carried as a state with s_{k+1} = s_k, bounded at stage 0;
* stage control u_k = [U_k (3), Y_k (the interval's lifted stage vectors)];
* gap           the interval's defect rows x_{k+1} - Psi(x_k, U_k, Y_k, s_k), reordered to follow x_{k+1},
                and s_{k+1} - s_k;
* stage rows    the interval's stage equations, the path constraints at node k and on control k, and the
                dilation constraints at stage 0; the terminal stage K holds the path rows at the last node.

Where an interval's equations use the end node x_{k+1} inside the stages (trapezoidal, the AVF schemes,
implicit midpoint, TR-BDF2's last stage), the defect is not of the form x_{k+1} - F(x_k, u_k). We then
lift the end node: a 14-vector e_k joins the controls, replaces x_{k+1} in that interval's equations,
and the gap becomes x_{k+1} - e_k. The map and the feasible set in (X, U, s) are the same; the NLP has
14 more variables and rows per interval. A multistep scheme (BDF-k) couples k + 1 nodes in one row,
which no stage-wise form of this size can hold: `FatropStructureError` says so.

`embed(z)` and `unembed(w)` translate points, and `row_source` names the Transcription row behind each
Fatrop row, so a test can hold the two NLPs to the same values at the same point.
"""
from __future__ import annotations

import weakref

import casadi as ca
import numpy as np

from ocp import methods as M
from ocp.problem import NU, NX
from ocp.constraints import Placement


class FatropStructureError(ValueError):
    """The transcription has no stage-wise form Fatrop can take."""


def _gap_rows(blk, x_next):
    """If blk = [...; x_{k+1} - F(...)] with unit coefficients on x_{k+1} and no other use of x_{k+1}:
    the row of blk for each component of x_{k+1} (in order). Otherwise None."""
    J = ca.jacobian(blk, x_next)
    if not J.is_constant():
        return None
    D = ca.DM(ca.evalf(J)).full()
    rows = []
    for j in range(D.shape[1]):
        hit = np.nonzero(D[:, j])[0]
        if hit.size != 1 or D[hit[0], j] != 1.0 or np.count_nonzero(D[hit[0], :]) != 1:
            return None
        rows.append(int(hit[0]))
    return rows


def refusal(method) -> str | None:
    """Why a scheme has no stage-wise form of this size (a multistep one), or None."""
    if isinstance(method, M.BDF):
        return (f"{method.id} is a {method.k}-step method: each BDF row couples {method.k + 1} nodes, "
                f"but a Fatrop stage couples only x_k, u_k and x_(k+1)")
    return None


class FatropNLP:
    """The stage-wise NLP of a Transcription (see the module docstring)."""

    def __init__(self, tr):
        reason = refusal(tr.method)
        if reason:
            raise FatropStructureError(reason)
        self.tr = weakref.proxy(tr)  # weakly: the stage-wise NLP is cached on the transcription (nlp/fatrop.py)
        p, K = tr.problem, tr.K
        self.K = K
        nxs = NX + 1
        # which intervals need their end node lifted
        self.end_lifted = []
        blocks = [tr.g[sl] for sl in tr.dyn_slices]
        gap_index = []
        for k in range(K):
            rows = _gap_rows(blocks[k], tr._X[k + 1])
            self.end_lifted.append(rows is None)
            gap_index.append(rows)
        nu = [NU + tr.lift_per_interval[k] + (NX if self.end_lifted[k] else 0) for k in range(K)] + [0]
        self.nx_stage, self.nu_stage = [nxs] * (K + 1), nu

        # --- the stage-ordered decision vector w and its pieces --------------------------------
        n_w = sum(self.nx_stage) + sum(nu)
        w = ca.SX.sym("w", n_w)
        self.w, self.n_w = w, n_w
        off, self.ix_x, self.ix_u = 0, [], []
        for k in range(K + 1):
            self.ix_x.append(off)
            off += nxs
            self.ix_u.append(off)
            off += nu[k]
        Xw = [w[self.ix_x[k]: self.ix_x[k] + NX] for k in range(K + 1)]
        sw = [w[self.ix_x[k] + NX] for k in range(K + 1)]
        Uw = [w[self.ix_u[k]: self.ix_u[k] + NU] for k in range(K)]
        ny = tr.lift_per_interval
        Yw = [w[self.ix_u[k] + NU: self.ix_u[k] + NU + ny[k]] for k in range(K)]
        Ew = [w[self.ix_u[k] + NU + ny[k]: self.ix_u[k] + nu[k]] if self.end_lifted[k] else None for k in range(K)]
        self._Xw, self._sw, self._Uw, self._Yw, self._Ew = Xw, sw, Uw, Yw, Ew

        def zmap(k):
            """z of the Transcription in terms of w, as stage k sees it (its own s; e_k for x_(k+1))."""
            parts = []
            for j in range(K + 1):
                parts.append(Ew[k] if (k < K and j == k + 1 and self.end_lifted[k]) else Xw[j])
            parts += Uw
            parts.append(sw[k])
            parts += [y for y in Yw if y.shape[0]]
            return ca.vertcat(*parts)

        # --- path rows of the Transcription, each with its stage ------------------------------
        xs, us, ss = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("s")
        path_stage = []
        for con, site in tr.path_sites:
            if con.bound_index is not None:
                continue
            n = len(con.casadi(xs if con.where is Placement.NODE else None, us if con.where is Placement.CONTROL else None, ss, p))
            path_stage += [site if con.where in (Placement.NODE, Placement.CONTROL) else 0] * n
        if len(path_stage) != tr.n_path:
            raise AssertionError("path rows miscounted")

        # --- rows, stage by stage --------------------------------------------------------------
        g, lbg, ubg, source, ng = [], [], [], [], []
        for k in range(K + 1):
            zk = zmap(k)
            if k < K:
                blk_rows = list(range(tr.dyn_slices[k].start, tr.dyn_slices[k].stop))
                if self.end_lifted[k]:
                    gap = [Xw[k + 1] - Ew[k]]
                    gap_src = [None] * NX
                    stage_rows = blk_rows
                else:
                    order = [blk_rows[i] for i in gap_index[k]]
                    gap = [ca.substitute(tr.g[order], tr.z, zk)]
                    gap_src = order
                    stage_rows = [r for r in blk_rows if r not in set(order)]
                g += gap + [sw[k + 1] - sw[k]]
                lbg += [0.0] * nxs
                ubg += [0.0] * nxs
                source += gap_src + [None]
            else:
                stage_rows = []
            stage_rows = stage_rows + [tr.n_dyn + i for i, st in enumerate(path_stage) if st == k]
            if stage_rows:
                g.append(ca.substitute(tr.g[stage_rows], tr.z, zk))
                lbg += list(tr.lbg[stage_rows])
                ubg += list(tr.ubg[stage_rows])
                source += stage_rows
            ng.append(len(stage_rows))
        self.g = ca.vertcat(*g)
        self.lbg, self.ubg = np.array(lbg, float), np.array(ubg, float)
        self.row_source = source
        self.ng_stage = ng
        self.f = ca.substitute(tr.f, tr.z, zmap(K))  # m_N only (or zero): the terminal stage's own variables

        self._perm = self._z_index()
        w_idx, z_idx = zip(*sorted(self._perm.items()))
        self._w_idx, self._z_idx = np.array(w_idx), np.array(z_idx)

    # --- bounds: read from the transcription at every call (they are nlpsol arguments), so that one build
    # serves every initial state a sweep sets into tr.lbz / tr.ubz (compare/sweeps/dispersion.py) --------
    @property
    def lbw(self) -> np.ndarray:
        return self._w_bounds(self.tr.lbz, -np.inf)

    @property
    def ubw(self) -> np.ndarray:
        return self._w_bounds(self.tr.ubz, np.inf)

    def _w_bounds(self, zb, free) -> np.ndarray:
        w = np.full(self.n_w, free)
        w[self._w_idx] = np.asarray(zb, float)[self._z_idx]
        return w

    def _z_index(self) -> dict:
        """w index -> z index for every w entry that is a z entry (stage 0's s is z's s)."""
        tr, out = self.tr, {}
        for k in range(self.K + 1):
            for i in range(NX):
                out[self.ix_x[k] + i] = tr.ix_X + k * NX + i
        out[self.ix_x[0] + NX] = tr.ix_s
        off = tr.ix_Y
        for k in range(self.K):
            for i in range(NU):
                out[self.ix_u[k] + i] = tr.ix_U + k * NU + i
            for i in range(tr.lift_per_interval[k]):
                out[self.ix_u[k] + NU + i] = off + i
            off += tr.lift_per_interval[k]
        return out

    def structure(self) -> dict:
        """CasADi's manual structure options for nlpsol('fatrop')."""
        return {"structure_detection": "manual", "N": self.K, "nx": list(self.nx_stage),
                "nu": list(self.nu_stage), "ng": list(self.ng_stage)}

    def embed(self, z) -> np.ndarray:
        """A Transcription point as a Fatrop point: s copied to every stage, e_k = x_(k+1)."""
        tr, z = self.tr, np.asarray(z, float).ravel()
        w = np.zeros(self.n_w)
        w[self._w_idx] = z[self._z_idx]
        for k in range(self.K + 1):
            w[self.ix_x[k] + NX] = z[tr.ix_s]
        for k in range(self.K):
            if self.end_lifted[k]:
                a = self.ix_u[k] + NU + tr.lift_per_interval[k]
                w[a: a + NX] = z[tr.ix_X + (k + 1) * NX: tr.ix_X + (k + 2) * NX]
        return w

    def unembed(self, w) -> np.ndarray:
        """A Fatrop point as a Transcription point (s from stage 0)."""
        w = np.asarray(w, float).ravel()
        z = np.zeros(self.tr.n_z)
        z[self._z_idx] = w[self._w_idx]
        return z

    def describe(self) -> dict:
        return {"end_lifted_intervals": int(sum(self.end_lifted)), "vars": int(self.n_w),
                "rows": int(self.g.shape[0]), **self.structure()}
