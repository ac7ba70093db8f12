"""The SCvx subproblem assembled directly as Clarabel data (the default back-end).

Same program as `scvx.subproblem.CvxpySubproblem` (see its docstring), same parameter values, built
without CVXPY's whole-problem DPP compile (too slow / too big here, see that docstring):

* each path constraint's own CVXPY rendering (`PathConstraint.cvxpy`) is compiled once per constraint
  kind on small local variables (x in R^14, u in R^3, s) with `get_problem_data(CLARABEL)`; its rows
  (cone auxiliaries included) are then placed at every site, fixed entries folded into b. A
  reference-dependent rendering (T_min's direction e) is affine in e: its data are recorded at e = 0 and
  the unit vectors and checked at a random e;
* dynamics rows  J_k z[cols_k] + nu_plus - nu_minus = -c_k  (Clarabel: A x + s = b, s in the zero cone);
* nu >= 0, bounds and trust region as nonnegative rows (or one second-order cone for the 2-norm).

Per iteration only values change: A's Jacobian and thrust-direction entries, b, and q (lambda); the
Clarabel solver is kept and updated in place (presolve and chordal decomposition off), so its memory and
symbolic factorization are reused. `tests/test_scvx.py` holds this back-end against the CVXPY one.
"""
from __future__ import annotations

import time

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sps

from ocp.build_cache import BuildError
from ocp.problem import NU, NX
from ocp.constraints import Placement

from . import backends
from .subproblem import Layout, SubResult, SubproblemError



def _local_rendering(con, p, ref_value=None):
    """Clarabel data (dense A, b, cones) of one constraint on local variables, and each column's meaning."""
    x, u, s = cp.Variable(NX), cp.Variable(NU), cp.Variable()
    ref = None
    if ref_value is not None:
        ref = cp.Parameter(NU, value=np.asarray(ref_value, float))
    cons = con.cvxpy(x if con.where is Placement.NODE else None, u if con.where is Placement.CONTROL else None, s, p, ref=ref)
    data, _, _ = cp.Problem(cp.Minimize(0), cons).get_problem_data(cp.CLARABEL)
    for key in ("lower_bounds", "upper_bounds"):
        if data.get(key) is not None:
            raise SubproblemError(f"constraint '{con.name}' compiled to variable bounds; not supported")
    dims = data["dims"]
    if dims.exp or dims.psd or dims.p3d or dims.pnd:
        raise SubproblemError(f"constraint '{con.name}' needs a cone other than zero/nonneg/SOC")
    A = data["A"].toarray()
    cols = {}
    id_to_col = data["param_prob"].var_id_to_col
    for var, kind in ((x, "x"), (u, "u"), (s, "s")):
        if var.id in id_to_col:
            start = id_to_col[var.id]
            for i in range(var.size):
                cols[start + i] = (kind, i)
    meaning = [cols.get(j, ("aux", j)) for j in range(A.shape[1])]
    cones = [("zero", dims.zero), ("nonneg", dims.nonneg)] + [("soc", d) for d in dims.soc]
    return A, np.asarray(data["b"], float), [c for c in cones if c[1] > 0], meaning


class _Template:
    """A constraint kind's local data, as an affine function of the reference direction when it has one."""

    def __init__(self, con, p, uses_ref: bool):
        self.uses_ref = uses_ref
        if not uses_ref:
            self.A0, self.b0, self.cones, self.meaning = _local_rendering(con, p)
            self.DA = self.Db = None
            return
        A0, b0, cones, meaning = _local_rendering(con, p, np.zeros(NU))
        DA, Db = [], []
        for i in range(NU):
            Ai, bi, cones_i, meaning_i = _local_rendering(con, p, np.eye(NU)[i])
            if Ai.shape != A0.shape or cones_i != cones or meaning_i != meaning:
                raise SubproblemError(f"constraint '{con.name}' changes structure with its reference")
            DA.append(Ai - A0)
            Db.append(bi - b0)
        self.A0, self.b0, self.cones, self.meaning = A0, b0, cones, meaning
        self.DA, self.Db = np.stack(DA, axis=-1), np.stack(Db, axis=-1)  # (m, n, 3), (m, 3)
        e = np.random.default_rng(0).normal(size=NU)
        Ae, be, _, _ = _local_rendering(con, p, e)
        if not (np.allclose(Ae, A0 + self.DA @ e, atol=1e-12) and np.allclose(be, b0 + self.Db @ e, atol=1e-12)):
            raise SubproblemError(f"constraint '{con.name}' is not affine in its reference")

    def pattern(self):
        nz = self.A0 != 0
        if self.uses_ref:
            nz |= np.any(self.DA != 0, axis=-1)
        return nz


class _Rows:
    """Rows of one cone family under construction: COO entries with an id, plus b."""

    def __init__(self):
        self.r, self.c, self.v, self.ids, self.b, self.cones = [], [], [], [], [], []
        self.n = 0

    def add(self, rows, cols, vals, ids, b, cones):
        self.r.append(np.asarray(rows, np.int64) + self.n)
        self.c.append(np.asarray(cols, np.int64))
        self.v.append(np.asarray(vals, float))
        self.ids.append(np.asarray(ids, np.int64))
        self.b.append(np.asarray(b, float))
        self.cones += cones
        first = self.n
        self.n += len(b)
        return first


class ClarabelSubproblem:
    """The subproblem as Clarabel data: `set(values)`, then `solve(settings)`.

    Built by separate row builders — dynamics, trust region and bounds, path constraints — then stacked
    (zero rows, nonnegative rows, second-order cones). With `layout.curvature` the objective also gets
    P = H (upper triangle), whose structure is the union of the interval blocks' dense column sets, the
    objective's columns and the diagonal (the PTR proximal term), fixed at build time so that every
    iteration only updates values.
    """

    backend = "direct"

    def __init__(self, layout: Layout, conic_solver: str = "clarabel", dense_blocks: bool = False):
        t0 = time.perf_counter()
        self.L = layout
        self.conic_solver = conic_solver  # the back-end that solves it (scvx/backends)
        # every entry of every interval block as structure (explicit zeros where the scheme has none), so
        # that every one-step scheme on a grid writes the same pattern and shares one generated solver
        self._structure = [np.arange((b.rows.stop - b.rows.start) * b.cols.size) if dense_blocks
                           else layout.lin.block_structure(k) for k, b in enumerate(layout.lin.blocks)]
        nf, nd = layout.n_free, layout.n_dyn
        self.n_var = nf + 2 * nd  # + cone auxiliaries, appended by the path rows
        self._next_id = 0
        self._rows = {"zero": _Rows(), "nonneg": _Rows(), "soc": _Rows()}
        self._dynamics_rows()
        self._trust_region_rows()
        self._path_rows()
        self._assemble()
        self.q = np.zeros(self.n_var)
        self.q[:nf] = layout.grad_free
        self.P = self._curvature_pattern() if layout.curvature else sps.csc_matrix((self.n_var, self.n_var))
        self._solver = None        # the set-up back-end (scvx.backends.ConicBackend)
        self._settings_key = None
        self.build_s = time.perf_counter() - t0

    def _new_ids(self, n):
        ids = np.arange(self._next_id, self._next_id + n)
        self._next_id += n
        return ids

    # --- row builders ------------------------------------------------------------------------------
    def _dynamics_rows(self):
        """J z[cols] + nu+ - nu- = -c (structural nonzeros of J only; these come first, so b[:nd] = -c
        and Clarabel's first nd duals are the dynamics multipliers), and nu >= 0."""
        L, nf, nd = self.L, self.L.n_free, self.L.n_dyn
        jr, jc = [], []
        for k, blk in enumerate(L.lin.blocks):
            r0 = blk.rows.start
            for flat in self._structure[k]:
                i, j = divmod(int(flat), blk.cols.size)
                jr.append(r0 + i)
                jc.append(blk.cols_free[j])
        jr, jc = np.array(jr), np.array(jc)
        self._jac_ids = self._new_ids(jr.size)
        eye = np.arange(nd)
        ids_nu = self._new_ids(2 * nd)
        self._rows["zero"].add(np.concatenate([jr, eye, eye]), np.concatenate([jc, nf + eye, nf + nd + eye]),
                               np.concatenate([np.zeros(jr.size), np.ones(nd), -np.ones(nd)]),
                               np.concatenate([self._jac_ids, ids_nu]), np.zeros(nd), [("zero", nd)])
        two = np.arange(2 * nd)  # nu >= 0:  -nu + s = 0
        self._rows["nonneg"].add(two, nf + two, -np.ones(2 * nd), self._new_ids(2 * nd), np.zeros(2 * nd),
                                 [("nonneg", 2 * nd)])

    def _trust_region_rows(self):
        """Box: lo <= z <= hi (bounds merged in); 2-norm: the bounds, and one cone on the scaled step."""
        L, nf = self.L, self.L.n_free
        nonneg, fr = self._rows["nonneg"], np.arange(nf)
        if L.tr_norm == "inf":
            self._b_lo = nonneg.add(fr, fr, -np.ones(nf), self._new_ids(nf), np.zeros(nf), [("nonneg", nf)])
            self._b_hi = nonneg.add(fr, fr, np.ones(nf), self._new_ids(nf), np.zeros(nf), [("nonneg", nf)])
            return
        lo_i, hi_i = np.nonzero(np.isfinite(L.lbf))[0], np.nonzero(np.isfinite(L.ubf))[0]
        if lo_i.size:
            nonneg.add(np.arange(lo_i.size), lo_i, -np.ones(lo_i.size), self._new_ids(lo_i.size), -L.lbf[lo_i],
                       [("nonneg", lo_i.size)])
        if hi_i.size:
            nonneg.add(np.arange(hi_i.size), hi_i, np.ones(hi_i.size), self._new_ids(hi_i.size), L.ubf[hi_i],
                       [("nonneg", hi_i.size)])
        # s = [eta; (zbar - z) / scale] in SOC
        self._b_tr = self._rows["soc"].add(fr + 1, fr, 1.0 / L.scale_free, self._new_ids(nf), np.zeros(nf + 1),
                                           [("soc", nf + 1)])

    def _site_columns(self, T, k):
        """Global columns of a template's local columns at site k (-1: fixed) and the fixed values."""
        L, t = self.L, self.L.t
        base = {"x": t.ix_X + k * NX, "u": t.ix_U + k * NU, "s": t.ix_s}
        gcol, fixed_val = [], []
        for kind, i in T.meaning:
            if kind == "aux":  # a cone auxiliary of this site: a new variable
                gcol.append(self.n_var)
                fixed_val.append(None)
                self.n_var += 1
                continue
            zi = base[kind] + i
            pf = L.pos_free[zi]
            gcol.append(int(pf) if pf >= 0 else -1)
            fixed_val.append(None if pf >= 0 else L.zconst[zi])
        return np.array(gcol), fixed_val

    def _path_rows(self):
        """Every path constraint from its own CVXPY rendering, compiled once per kind, placed per site."""
        t, p = self.L.t, self.L.t.problem
        templates = {}
        # per thrust site: (k, entry ids, DA entries (n,3), A0 entries, family, first row, Db (m,3), b0,
        #                   u component of each entry (-1: not a u column))
        self._thrust = []
        for con, k in t.path_sites:
            if con.bound_index is not None:
                continue
            uses_ref = con.name == "thrust_min"
            if con.name not in templates:
                templates[con.name] = _Template(con, p, uses_ref)
            T = templates[con.name]
            gcol, fixed_val = self._site_columns(T, k)
            pat = T.pattern()
            # fixed columns fold into b: s = b - A x  ->  b - A[:, j] v
            b_fold = T.b0.copy()
            for j, v in enumerate(fixed_val):
                if v is not None:
                    b_fold -= T.A0[:, j] * v
                    if uses_ref and np.any(T.DA[:, j] != 0):
                        raise SubproblemError(f"'{con.name}' has a reference-dependent fixed column")
            u_comp = np.array([i if kind == "u" else -1 for kind, i in T.meaning])
            row_start = 0
            for kind, size in T.cones:
                rows_l = np.arange(row_start, row_start + size)
                sub = pat[rows_l][:, gcol >= 0]
                rr, cc_l = np.nonzero(sub)
                cc = np.nonzero(gcol >= 0)[0][cc_l]
                ids = self._new_ids(rr.size)
                first = self._rows[kind].add(rr, gcol[cc], T.A0[rows_l[rr], cc], ids, b_fold[rows_l], [(kind, size)])
                if uses_ref:
                    self._thrust.append((k, ids, T.DA[rows_l[rr], cc], T.A0[rows_l[rr], cc], kind, first,
                                         T.Db[rows_l], b_fold[rows_l], u_comp[cc], rr))
                row_start += size

    def _assemble(self):
        """Stack the families (zero, nonneg, SOC) into one CSC A whose entry ids map to data positions."""
        zero, nonneg, soc = (self._rows[k] for k in ("zero", "nonneg", "soc"))
        self._fam_offset = {"zero": 0, "nonneg": zero.n, "soc": zero.n + nonneg.n}
        fams = (zero, nonneg, soc)
        offs = (0, zero.n, zero.n + nonneg.n)
        R = np.concatenate([np.concatenate(f.r) + o for f, o in zip(fams, offs) if f.r])
        C = np.concatenate([np.concatenate(f.c) for f in fams if f.c])
        V = np.concatenate([np.concatenate(f.v) for f in fams if f.v])
        ID = np.concatenate([np.concatenate(f.ids) for f in fams if f.ids])
        self.n_rows = zero.n + nonneg.n + soc.n
        n_ent = ID.size
        if n_ent != self._next_id or np.unique(ID).size != n_ent:
            raise SubproblemError("internal: entry ids are not a permutation")
        A = sps.csc_matrix((ID.astype(float) + 1.0, (R, C)), shape=(self.n_rows, self.n_var))
        if A.nnz != n_ent:
            raise SubproblemError("internal: two entries share a position in A")
        order = np.rint(A.data).astype(np.int64) - 1  # csc position -> entry id
        self._pos = np.empty(n_ent, np.int64)
        self._pos[order] = np.arange(n_ent)            # entry id -> csc position
        vals = np.empty(n_ent)
        vals[ID] = V
        A.data = vals[order]
        self.A = A
        self.b = np.concatenate([np.concatenate(f.b) for f in fams if f.b])
        self.cone_list = self._merge(sum((f.cones for f in fams), []))

    def _curvature_pattern(self):
        """Upper-triangular P over the free variables: each block's dense column set, the objective's
        columns and the diagonal; `_p_pos[k]` maps block k's upper-triangle entries to P.data."""
        L, nf = self.L, self.L.n_free
        sets = L.curvature_sets
        obj = L.pos_free[L.hessian.objective_cols] if L.hessian.objective_cols.size else np.zeros(0, np.int64)
        keys_all = [np.arange(nf) * (nf + 1)]  # the diagonal, as row * nf + col
        self._p_tri = []
        for cols in [*sets, obj]:
            iu, ju = np.triu_indices(cols.size)
            r, c = np.minimum(cols[iu], cols[ju]), np.maximum(cols[iu], cols[ju])
            self._p_tri.append((iu, ju, r * nf + c))
            keys_all.append(r * nf + c)
        keys = np.unique(np.concatenate(keys_all))
        r, c = np.divmod(keys, nf)
        P = sps.csc_matrix((np.arange(1, keys.size + 1, dtype=float), (r, c)), shape=(self.n_var, self.n_var))
        pos_of_key = np.rint(P.data).astype(np.int64) - 1  # csc position -> index into `keys`
        key_to_pos = np.empty(keys.size, np.int64)
        key_to_pos[pos_of_key] = np.arange(keys.size)
        self._p_pos = [key_to_pos[np.searchsorted(keys, kk)] for _, _, kk in self._p_tri]
        self._p_diag = key_to_pos[np.searchsorted(keys, np.arange(nf) * (nf + 1))]
        P.data[:] = 0.0
        return P

    @staticmethod
    def _merge(cones):
        """Adjacent zero and nonnegative families merged: [(kind, size), ...] in the order zero, nonneg, soc."""
        out = []
        for kind, size in cones:
            if out and kind in ("zero", "nonneg") and out[-1][0] == kind:
                out[-1] = (kind, out[-1][1] + size)
            else:
                out.append((kind, size))
        return out

    @property
    def cones(self):
        """The cones as Clarabel objects (for callers that hand the data to Clarabel themselves)."""
        make = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT, "soc": clarabel.SecondOrderConeT}
        return [make[k](n) for k, n in self.cone_list]

    # ------------------------------------------------------------------------------------------
    def set(self, v: dict) -> None:
        L, nf, nd = self.L, self.L.n_free, self.L.n_dyn
        data = self.A.data
        jac = np.concatenate([J.ravel()[self._structure[k]] for k, J in enumerate(v["J"])])
        data[self._pos[self._jac_ids]] = jac
        b = self.b
        b[:nd] = -np.concatenate(v["c"])
        if L.tr_norm == "inf":
            o = self._fam_offset["nonneg"]
            b[o + self._b_lo: o + self._b_lo + nf] = -v["lo"]
            b[o + self._b_hi: o + self._b_hi + nf] = v["hi"]
        else:
            o = self._fam_offset["soc"] + self._b_tr
            b[o] = v["eta"]
            b[o + 1: o + 1 + nf] = v["zbar"] / L.scale_free
        for k, ids, DA, A0, kind, first, Db, b0, _uc, _rr in self._thrust:
            e = v["thrust_dir"][k]
            data[self._pos[ids]] = A0 + DA @ e
            o = self._fam_offset[kind] + first
            b[o: o + b0.size] = b0 + Db @ e
        self.q[nf:nf + nd] = v["lam"]
        self.q[nf + nd:nf + 2 * nd] = v["lam"]
        if "q_free" in v:
            self.q[:nf] = v["q_free"]
        if L.curvature and "H_blocks" in v:
            pd = np.zeros(self.P.data.size)
            for (iu, ju, _), pos, B in zip(self._p_tri, self._p_pos, [*v["H_blocks"], v["H_objective"]]):
                if B is not None:
                    np.add.at(pd, pos, B[iu, ju])
            pd[self._p_diag] += v["H_diag"]
            self.P.data[:] = pd

    def thrust_rows(self):
        """(site k, global row, u components, coefficients) of each linearized T_min row, for its dual."""
        out = []
        for k, ids, DA, A0, kind, first, Db, b0, uc, rr in self._thrust:
            for r in np.unique(rr):
                sel = rr == r
                out.append((k, self._fam_offset[kind] + first + int(r), uc[sel], self.A.data[self._pos[ids[sel]]]))
        return out

    def fresh(self, setup: dict, settings: dict) -> None:
        """Set the back-end up anew, at the values `setup` (`build.setup_values`: a fixed point of the options),
        before a solve's first subproblem is written over them. Clarabel equilibrates the data it is set
        up with and applies that scaling to every later update, so a solve that reused the solver of an
        earlier one depended on where that one started (rk4 max-fuel, 8 nodes, s = 10, second-order +
        Anderson: 62 iterations on a fresh transcription, 90 after a solve with s_guess = 14; tests/test_scvx.py). Set up at each
        solve's own first subproblem instead, the equilibration fits that subproblem's P, and a model
        whose P changes much (a large sigma term) left later updates badly scaled. Called at the start of every SCP solve,
        whatever the back-end, so that every back-end starts each solve from the same state."""
        self.reset_model()
        self.set(setup)
        self.set_up(settings)

    def reset_model(self) -> None:
        """The linear model, as at build: nothing left over from an earlier solve."""
        self.P.data[:] = 0.0
        self.q[:self.L.n_free] = self.L.grad_free

    def set_up(self, settings: dict) -> None:
        """A new back-end on the current data (Clarabel equilibrates them), remembered with its settings."""
        self._solver = None
        solver = backends.make(self.conic_solver)
        solver.setup(self.P, self.q, self.A, self.b, self.cone_list, settings)
        self._solver = solver
        self._settings_key = tuple(sorted(settings.items()))

    def build_info(self) -> dict | None:
        """What the back-end says of its build (a generated solver's folder and times), None if nothing."""
        info = getattr(self._solver, "build_info", None)
        return info() if callable(info) else None

    def solve(self, settings: dict) -> SubResult:
        t0 = time.perf_counter()
        key = tuple(sorted(settings.items()))
        t_in = t0
        try:
            if self._solver is None or key != self._settings_key:
                self.set_up(settings)
            else:
                t_in = time.perf_counter()
                self._solver.update(self.P.data if self.L.curvature else None, self.q, self.A.data, self.b)
            sol = self._solver.solve()
            inside = time.perf_counter() - t_in
        except BuildError:
            raise  # a generated solver that cannot be built is a configuration error, not a failed step
        except Exception as exc:  # the solvers raise plain exceptions (and Clarabel panics) on bad data
            self._solver = None
            raise cp.error.SolverError(f"{self.conic_solver}: {exc}") from exc
        call = time.perf_counter() - t0
        if not sol.ok:
            res = SubResult(None, float("nan"), sol.status, False, sol.solve_s, inside, call)
            res.iterations = sol.iterations
            return res
        x = sol.x
        nf, nd = self.L.n_free, self.L.n_dyn
        nu = float(np.sum(np.abs(x[nf:nf + nd] - x[nf + nd:nf + 2 * nd])))
        res = SubResult(self.L.full(x[:nf]), nu, sol.status, True, sol.solve_s, inside, call)
        res.duals = sol.z
        res.x = x
        res.iterations = sol.iterations
        return res
