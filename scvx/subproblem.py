"""The SCvx convex subproblem, written once as a DPP-parametrized CVXPY problem.

Variables: the free entries of z (boundary conditions are substituted as constants, never variables)
and the virtual control nu = nu_plus - nu_minus (standard split, both parts >= 0), one entry per
dynamics equation.

    minimize    grad_f . z  +  lam . (nu_plus + nu_minus)          (lam_i = lambda w_i, see Layout)
    subject to  J_k z[cols_k] + c_k + nu_plus_k - nu_minus_k == 0        every interval block k
                the exact SOC path constraints (`PathConstraint.cvxpy`), T_min as the half-space
                e_k . u_k >= T_min with e_k the unit reference thrust direction of interval k (an inner
                approximation of ||u_k|| >= T_min, so the reference itself always satisfies it)
                lbz <= z <= ubz (dry mass, dilation bounds)
                trust region on the scaled step (z - zbar) / scale:
                    "inf" (default): |z_i - zbar_i| <= eta scale_i, merged with the bounds into
                                     lo <= z <= hi (two rows per variable, no cone);
                    "2":             || (z - zbar) / scale ||_2 <= eta (one big cone).
                scale_i is a typical magnitude of entry i ([scaling] in configs/scvx.toml): m 1, r 5,
                v 3, q 1, omega 0.5 for states and lifted stages, thrust 6.5, s = t_f 10.

Parameters (DPP, checked with `is_dcp(dpp=True)`): J_k, c_k, e_k, lam and the trust region (lo, hi) or
(zbar, eta). `reference_values` computes all of them from the reference point; both back-ends take them:
`CvxpySubproblem` (this module: assign and `problem.solve(solver=CLARABEL)`) and
`scvx.conic.ClarabelSubproblem` (the same program assembled directly as Clarabel data, the default).

Why two back-ends: CVXPY's DPP compile reshapes a parameter tensor whose width is
(variables + 1) x (parameter entries + 1) once per second-order cone; with ~100 cones and ~6000 Jacobian
entries (rk4, N = 15) that takes ~8 s, and for gl3 (~66000 entries, ~2400 variables) it exhausts memory.
The direct back-end compiles each path constraint's CVXPY rendering on its own small variables (so the
cone forms still come from `ocp.constraints`) and scatters the Jacobian blocks into Clarabel's A.
"""
from __future__ import annotations

import weakref

import time
import warnings

import casadi as ca
import cvxpy as cp
import numpy as np
import scipy.sparse as sps

from ocp.problem import IM, IQ, IR, IV, IW, NU, NX
from ocp.constraints import Placement

from .curvature import LagrangianHessian
from .linearize import DynamicsLinearization

# CVXPY DPP tensors wider than this (see module docstring) are refused rather than left to exhaust memory.
MAX_DPP_TENSOR_WIDTH = 2e7


class SubproblemError(RuntimeError):
    """The subproblem cannot be built (not a solver failure)."""


def per_state_group(values) -> np.ndarray:
    """A 14-vector from one value per state group (m, r, v, q, omega)."""
    xs = np.empty(NX)
    for sl, v in zip((IM, IR, IV, IQ, IW), values):
        xs[sl] = v
    return xs


def scale_vector(t, o) -> np.ndarray:
    """Typical magnitude of every entry of z (states and lifted stages by state group)."""
    xs = per_state_group([o.scale_m, o.scale_r, o.scale_v, o.scale_q, o.scale_omega])
    sc = np.empty(t.n_z)
    sc[t.ix_X:t.ix_U] = np.tile(xs, t.N)
    sc[t.ix_U:t.ix_s] = o.scale_thrust
    sc[t.ix_s] = o.scale_s
    n_y = t.n_z - t.ix_Y
    if n_y:
        sc[t.ix_Y:] = np.tile(xs, n_y // NX + 1)[:n_y]
    return sc


class Layout:
    """Which entries of z are free, their scales and bounds, the linear objective, the linearization."""

    def __init__(self, transcription, options):
        t = transcription
        # weakly: the layout is cached on the transcription (scvx/build.py), and a strong reference back would
        # keep every transcription, and its subproblems, alive for the life of the process
        self.t = weakref.proxy(t)
        self.tr_norm = options.tr_norm
        self.scale = scale_vector(t, options)
        is_fixed = t.lbz == t.ubz
        self.fixed = np.nonzero(is_fixed)[0]
        self.free = np.nonzero(~is_fixed)[0]
        self.z_fixed_values = t.lbz[self.fixed]
        self.pos_free = -np.ones(t.n_z, dtype=np.int64)
        self.pos_free[self.free] = np.arange(self.free.size)
        self.zconst = np.where(is_fixed, t.lbz, 0.0)
        self.lbf, self.ubf = t.lbz[self.free], t.ubz[self.free]
        self.scale_free = self.scale[self.free]
        self.lin = DynamicsLinearization(t, self.free, options.compiled)
        self.control_sites = sorted(k for con, k in t.path_sites if con.name == "thrust_min")
        # A linear objective (min-fuel, max-fuel, feasibility) is its gradient at 0; any other is evaluated.
        self.linear_objective = ca.hessian(t.f, t.z)[0].nnz() == 0
        grad = np.asarray(t.function("grad_f")(np.zeros(t.n_z))).ravel()
        self.grad = grad
        self.grad_free = grad[self.free]
        # the second-order model and PTR's proximal term add a quadratic objective to the subproblem
        self.curvature = options.algorithm != "scvx"
        # the column sets of P's dense blocks: one per interval block
        self.curvature_sets = [b.cols_free for b in self.lin.blocks]
        self.hessian = LagrangianHessian(t, self.lin.blocks, self.free, options.compiled) if self.curvature else None
        # where u_k sits among the columns of interval block k (for T_min's curvature)
        self.thrust_columns = {}
        for k in self.control_sites:
            cols = self.lin.blocks[k].cols
            u_idx = np.arange(t.ix_U + k * NU, t.ix_U + (k + 1) * NU)
            loc = np.searchsorted(cols, u_idx)
            if np.any(loc >= cols.size) or not np.array_equal(cols[np.minimum(loc, cols.size - 1)], u_idx):
                raise SubproblemError(f"interval block {k} does not contain its control u_{k}")
            self.thrust_columns[k] = loc
        # every dynamics equation is a 14-vector (defect, stage equation, unprojected end): row i of a block
        # belongs to state component i mod 14
        self.row_component = np.concatenate([np.arange(sl.stop - sl.start) % NX for sl in t.dyn_slices])
        # Stage equations of lifted Runge-Kutta stages come first in each block. Their multipliers are
        # O(h b_i) times the defect multipliers, so they take their own weight.
        n_stage_rows = t.stage_equation_rows()
        self.row_is_stage = np.concatenate([np.arange(sl.stop - sl.start) < n_stage_rows for sl in t.dyn_slices])
        self.n_free, self.n_dyn = self.free.size, t.n_dyn
        # the lifted stages condensed out of the subproblem (scvx/condense.py) where the scheme has them
        # (the CVXPY form writes the lifted columns: it keeps the lifted form)
        self.condensed = options.condense and t.n_z > t.ix_Y and options.backend == "direct"
        # the free positions the trust region bounds (a condensed subproblem's stages follow the nodes)
        self.tr_free = np.nonzero(self.free < t.ix_Y)[0] if self.condensed else np.arange(self.free.size)

    def penalty_rows(self, o) -> np.ndarray:
        """lam_i = lambda w_i for every dynamics equation (not cached: options may differ per solve)."""
        w = per_state_group([o.weight_m, o.weight_r, o.weight_v, o.weight_q, o.weight_omega])
        return o.lam * w[self.row_component] * np.where(self.row_is_stage, o.weight_stage, 1.0)

    def full(self, zf: np.ndarray) -> np.ndarray:
        z = np.empty(self.t.n_z)
        z[self.fixed] = self.z_fixed_values
        z[self.free] = zf
        return z

    def project(self, z: np.ndarray) -> np.ndarray:
        """Into the variable bounds, fixed entries set exactly (NaN elsewhere stays NaN, to be caught)."""
        z = np.clip(np.asarray(z, float), self.t.lbz, self.t.ubz)
        z[self.fixed] = self.z_fixed_values
        return z

    def objective(self, z: np.ndarray) -> float:
        if self.linear_objective:
            return float(self.grad @ z)
        return float(self.t.function("f")(z))

    def gradient(self, z: np.ndarray) -> np.ndarray:
        if self.linear_objective:
            return self.grad
        return np.asarray(self.t.function("grad_f")(z)).ravel()


def reference_values(L: Layout, z, g, eta: float, lam: np.ndarray, blocks=None) -> dict:
    """Every parameter value of the subproblem at the reference z (with g = g_dyn(z))."""
    if blocks is None:
        blocks = L.lin.jacobian_blocks(z)
    t = L.t
    dirs = {}
    for k in L.control_sites:
        u = z[t.ix_U + k * NU: t.ix_U + (k + 1) * NU]
        nrm = float(np.linalg.norm(u))
        dirs[k] = u / nrm if nrm > 0 else np.array([1.0, 0.0, 0.0])  # zero thrust: the body axis
    zf = z[L.free]
    v = {"J": blocks, "c": L.lin.offsets(z, g, blocks), "thrust_dir": dirs, "lam": np.asarray(lam, float),
         "eta": float(eta), "zbar": zf}
    rad = eta * L.scale_free
    v["lo"], v["hi"] = np.maximum(L.lbf, zf - rad), np.minimum(L.ubf, zf + rad)
    return v


def all_finite(values: dict) -> bool:
    """True when every parameter value (every entry of every array) is finite: the linearization and, where
    the model has them, its gradient and quadratic part (a Hessian can be NaN where the Jacobian is not)."""
    arrays = [*values["J"], *values["c"], *values["thrust_dir"].values(), values["lam"], values["lo"], values["hi"],
              values["zbar"], np.array([values["eta"]])]
    arrays += [values[k] for k in ("q_free", "H_diag", "H_objective") if values.get(k) is not None]
    arrays += [B for B in values.get("H_blocks") or () if B is not None]
    return bool(np.isfinite(np.concatenate([np.ravel(a) for a in arrays])).all())


def _affine_view(zf, pos_free, const):
    """Expression for z[idx] given free positions (-1 = fixed) and the fixed values `const`."""
    pos_free = np.asarray(pos_free)
    n = pos_free.size
    free = pos_free >= 0
    if free.all():
        lo = int(pos_free[0])
        if np.array_equal(pos_free, np.arange(lo, lo + n)):
            return zf[lo:lo + n]
        return zf[pos_free]
    if not free.any():
        return cp.Constant(const)
    rows = np.nonzero(free)[0]
    S = sps.csr_matrix((np.ones(rows.size), (rows, pos_free[free])), shape=(n, zf.shape[0]))
    return S @ zf + np.where(free, 0.0, const)


INFEASIBLE = ("infeasible", "infeasible_inaccurate", "PrimalInfeasible", "AlmostPrimalInfeasible")


class SubResult:
    """One convex solve: z (None on failure), ||nu||_1, status, ok, the conic solver's own solve time, the
    wall time spent inside it (data update + solve), the whole solve call (CVXPY included), and its
    interior-point iterations (None where the back-end does not say)."""
    __slots__ = ("z", "nu_l1", "status", "ok", "clarabel_s", "inside_s", "call_s", "duals", "x", "iterations")

    def __init__(self, z, nu_l1, status, ok, clarabel_s, inside_s, call_s):
        self.z, self.nu_l1, self.status, self.ok = z, nu_l1, status, ok
        self.clarabel_s, self.inside_s, self.call_s = clarabel_s, inside_s, call_s
        self.duals = None  # Clarabel's dual vector (direct back-end), for the second-order model
        self.x = None      # Clarabel's primal vector (direct back-end)
        self.iterations = None

    @property
    def infeasible(self) -> bool:
        return self.status in INFEASIBLE


class CvxpySubproblem:
    """The subproblem as a DPP CVXPY problem: `set(values)`, then `solve(settings)`."""

    backend = "cvxpy"

    def __init__(self, layout: Layout):
        t0 = time.perf_counter()
        L = self.L = layout
        if L.curvature or not L.linear_objective:
            raise SubproblemError("the cvxpy back-end takes the first-order SCvx with a linear objective only; "
                                  "use backend = \"direct\"")
        t, p = L.t, L.t.problem
        nf, nd = L.n_free, L.n_dyn
        self.zf = zf = cp.Variable(nf, name="z_free")
        self.nu_p = cp.Variable(nd, nonneg=True, name="nu_plus")
        self.nu_m = cp.Variable(nd, nonneg=True, name="nu_minus")
        self.lam = cp.Parameter(nd, nonneg=True, name="lambda")
        cons = []
        self.J, self.c = [], []
        for k, b in enumerate(L.lin.blocks):
            nrow = b.rows.stop - b.rows.start
            Jk = cp.Parameter((nrow, b.cols.size), name=f"J_{k}")
            ck = cp.Parameter(nrow, name=f"c_{k}")
            self.J.append(Jk)
            self.c.append(ck)
            cons.append(Jk @ _affine_view(zf, b.cols_free, None) + ck
                        + self.nu_p[b.rows] - self.nu_m[b.rows] == 0)
        s_expr = zf[int(L.pos_free[t.ix_s])]
        self.thrust_dir = {}
        for con, k in t.path_sites:
            if con.bound_index is not None:
                continue
            if con.where is Placement.NODE:
                idx = np.arange(t.ix_X + k * NX, t.ix_X + (k + 1) * NX)
                cons += con.cvxpy(_affine_view(zf, L.pos_free[idx], L.zconst[idx]), None, s_expr, p)
            elif con.where is Placement.CONTROL:
                idx = np.arange(t.ix_U + k * NU, t.ix_U + (k + 1) * NU)
                ref = None
                if con.name == "thrust_min":
                    ref = self.thrust_dir[k] = cp.Parameter(NU, name=f"thrust_dir_{k}")
                cons += con.cvxpy(None, _affine_view(zf, L.pos_free[idx], L.zconst[idx]), s_expr, p, ref=ref)
            else:
                cons += con.cvxpy(None, None, s_expr, p)
        if L.tr_norm == "inf":
            self.lo = cp.Parameter(nf, name="lo")
            self.hi = cp.Parameter(nf, name="hi")
            cons += [zf >= self.lo, zf <= self.hi]
        else:
            self.zbar = cp.Parameter(nf, name="z_ref")
            self.eta = cp.Parameter(nonneg=True, name="eta")
            cons.append(cp.norm(cp.multiply(1.0 / L.scale_free, zf - self.zbar)) <= self.eta)
            lo_i, hi_i = np.nonzero(np.isfinite(L.lbf))[0], np.nonzero(np.isfinite(L.ubf))[0]
            if lo_i.size:
                cons.append(zf[lo_i] >= L.lbf[lo_i])
            if hi_i.size:
                cons.append(zf[hi_i] <= L.ubf[hi_i])
        obj = L.grad_free @ zf + self.lam @ (self.nu_p + self.nu_m)
        self.problem = cp.Problem(cp.Minimize(obj), cons)
        if not self.problem.is_dcp(dpp=True):
            raise SubproblemError("SCvx subproblem is not DPP; its parameter-to-data map would be rebuilt per solve")
        n_par = sum(P.size for P in self.problem.parameters())
        n_var = sum(v.size for v in self.problem.variables()) + 4 * len(t.path_sites)  # + cone auxiliaries
        self.tensor_width = float(n_var + 1) * float(n_par + 1)
        if self.tensor_width > MAX_DPP_TENSOR_WIDTH:
            raise SubproblemError(
                f"CVXPY DPP compile of this subproblem would reshape a tensor {self.tensor_width:.2g} wide "
                f"(limit {MAX_DPP_TENSOR_WIDTH:.0e}): use backend = \"direct\"")
        self.build_s = time.perf_counter() - t0

    def set(self, v: dict) -> None:
        for P, val in zip(self.J, v["J"]):
            P.value = val
        for P, val in zip(self.c, v["c"]):
            P.value = val
        for k, P in self.thrust_dir.items():
            P.value = v["thrust_dir"][k]
        self.lam.value = v["lam"]
        if self.L.tr_norm == "inf":
            self.lo.value, self.hi.value = v["lo"], v["hi"]
        else:
            self.zbar.value, self.eta.value = v["zbar"], v["eta"]

    def fresh(self, setup: dict, settings: dict) -> None:
        """Nothing to set up: problem.solve sets Clarabel up anew at every call."""

    def solve(self, settings: dict) -> SubResult:
        opts = {"presolve_enable": False, "verbose": False, **settings}
        t0 = time.perf_counter()
        with warnings.catch_warnings():  # an inaccurate solve is reported through its status instead
            warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
            self.problem.solve(solver=cp.CLARABEL, warm_start=True, **opts)
        call = time.perf_counter() - t0
        st = self.problem.solver_stats
        clar = float(st.solve_time) if st is not None and st.solve_time is not None else float("nan")
        status = self.problem.status
        ok = status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.zf.value is not None
        if not ok:
            return SubResult(None, float("nan"), status, False, clar, clar, call)
        nu = float(np.sum(np.abs(self.nu_p.value - self.nu_m.value)))
        return SubResult(self.L.full(self.zf.value), nu, status, True, clar, clar, call)
