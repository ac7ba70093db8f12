"""The shared contract: one discrete problem, handed as it is to Ipopt and linearized by SCvx.

Decision vector z = [X (N x 14, row-major), U (N-1 x 3), s, Y (lifted vectors, interval by interval)].
Dynamics equations are grouped per interval (defect plus the stage equations of that interval), so SCvx
can linearize one interval at a time; path constraints follow; boundary conditions and simple bounds are
variable bounds (fixed variables), which keeps redundant equality rows out of both solvers.

Stage handling for a Runge-Kutta tableau (A, b, c); `x_end` is the end node x_{k+1}:
* explicit (A strictly lower triangular): stages computed in order, nothing lifted;
* A = c b^T (trapezoidal, midpoint, AVF): Y_i = x_k + c_i (x_end - x_k), nothing lifted;
* otherwise each stage is x_k (zero row of A), x_end (row equal to b) or lifted (a 14-vector variable
  with its stage equation). The paper's lifting of Lobatto IIIA lifts all three stages ("all").
* `lifting="minimal"` also eliminates the last lifted stage through the b-row,
  K_e = ((x_end - x_k)/h - sum_{j!=e} b_j K_j)/b_e, giving the smallest lifting with the same map
  (TR-BDF2 and Lobatto IIIA 253 variables, GL2 449, GL3 645).
With `project_quaternion`, the map is P o Psi with P(q) = q/||q||. Where Psi is implicit in its own end
value, that unprojected end value is lifted as one more 14-vector per interval.
"""
from __future__ import annotations

from enum import Enum

import casadi as ca
import numpy as np

from . import adversary
from . import methods as M
from .config import short
from .constraints import INF, PATH_CONSTRAINTS, Placement
from .model import vector_field_sx
from .problem import IQ, NU, NX, Problem

OBJECTIVES = ("min-fuel", "max-fuel", "feasibility")  # and the adversarial "j_r-p<p>" of ocp.adversary
LIFTINGS = ("paper", "minimal")
# Bump when a change here changes any transcription's equations: stored results carry it in their fingerprint
# (compare.store.provenance) and are recomputed, not reused, after such a change.
TRANSCRIPTION_VERSION = "1"


def _project(x):
    q = x[IQ.start:IQ.stop]
    qn = q / ca.sqrt(ca.sumsqr(q))
    return ca.vertcat(x[:IQ.start], qn, x[IQ.stop:])


class StageKind(str, Enum):
    """How a Runge-Kutta stage is represented (module docstring)."""
    EXPLICIT = "explicit"      # computed in order (A strictly lower triangular)
    AFFINE = "affine"          # Y_i = x_k + c_i (x_end - x_k) (A = c b^T)
    START = "start"            # Y_i = x_k (zero row of A)
    END = "end"                # Y_i = x_end (row of A equal to b)
    LIFTED = "lifted"          # a 14-vector variable with its stage equation
    ELIMINATED = "eliminated"  # the last lifted stage, solved from the b-row (lifting="minimal")


class _StagePlan:
    """How each stage of a tableau is represented (see module docstring)."""

    def __init__(self, m: M.RungeKutta, lifting: str):
        A, b, c = m.A_float, m.b_float, m.c_float
        self.A, self.b, self.c = A, b, c
        s = m.s
        self.kind: list[StageKind] = []
        if m.explicit:
            self.kind = [StageKind.EXPLICIT] * s
        elif np.allclose(A, np.outer(c, b), atol=1e-15, rtol=0):
            self.kind = [StageKind.AFFINE] * s
        else:
            all_lifted = lifting == "paper" and m.paper_lifting == "all"
            for i in range(s):
                if all_lifted:
                    self.kind.append(StageKind.LIFTED)
                elif np.all(A[i] == 0.0):
                    self.kind.append(StageKind.START)
                elif np.allclose(A[i], b, atol=1e-15, rtol=0):
                    self.kind.append(StageKind.END)
                else:
                    self.kind.append(StageKind.LIFTED)
            if lifting == "minimal":
                lifted = [i for i, k in enumerate(self.kind) if k is StageKind.LIFTED]
                if lifted and b[lifted[-1]] != 0.0:
                    self.kind[lifted[-1]] = StageKind.ELIMINATED
        self.n_lifted = self.kind.count(StageKind.LIFTED)

    @property
    def uses_end(self) -> bool:
        return any(k in (StageKind.AFFINE, StageKind.END, StageKind.ELIMINATED) for k in self.kind)


def check_grid(problem: Problem, method) -> None:
    """Refuse a k-step BDF whose N-1 intervals would all be start-up steps (its answer would be the
    start-up scheme's, labelled BDFk)."""
    method = M.get(method) if isinstance(method, str) else method
    k = getattr(method, "k", None)
    if isinstance(k, int) and k > 1 and problem.nodes - 1 <= k - 1:
        raise ValueError(f"grid.nodes = {problem.nodes} leaves {problem.nodes - 1} intervals, all start-up "
                         f"steps of {method.id}: it needs grid.nodes >= {k + 1}")


def lifted_per_interval(method, intervals: int, lifting: str = "paper", project_quaternion: bool = False) -> list:
    """The lifted variables of each interval (stage states, the projected end state): the layout's only
    scheme-dependent part, without building any expression, so a stored answer's variable count can be
    checked against its scheme cheaply (Transcription uses the same count)."""
    method = M.get(method) if isinstance(method, str) else method
    if isinstance(method, M.BDF):
        return [NX if (project_quaternion and k >= method.k - 1) else 0 for k in range(intervals)]
    plan = _StagePlan(method, lifting)
    extra = NX if (project_quaternion and plan.uses_end) else 0
    return [plan.n_lifted * NX + extra] * intervals


def variable_count(method, nodes: int, lifting: str = "paper", project_quaternion: bool = False) -> int:
    """The length of the decision vector z (X, U, s, lifted stages) of a transcription on `nodes` nodes."""
    return nodes * NX + (nodes - 1) * NU + 1 + sum(lifted_per_interval(method, nodes - 1, lifting,
                                                                         project_quaternion))


class Transcription:
    def __init__(self, problem: Problem, method, lifting: str = "paper", project_quaternion: bool = False,
                 objective="min-fuel"):
        if lifting not in LIFTINGS:
            raise ValueError(f"lifting must be one of {LIFTINGS}, got {short(lifting)}")
        # A callable objective(transcription) -> SX scalar (to minimize) is a custom objective: tests of the
        # solvers' models use quadratic ones.
        if not callable(objective) and objective not in OBJECTIVES and not adversary.is_objective(objective):
            raise ValueError(f"objective must be one of {OBJECTIVES}, 'j_r-p<p>' or a callable, got {short(objective)}")
        if not isinstance(project_quaternion, bool):  # "no" would read as true
            raise ValueError(f"project_quaternion must be True or False, got {short(project_quaternion)}")
        from .problem import NODES_RANGE, check_problem

        if not isinstance(method, (str, M.RungeKutta, M.BDF)):
            raise ValueError(f"method must be a scheme name ({', '.join(M.ALL_IDS)}) or an ocp.methods scheme, "
                             f"got {short(method)}")
        if not isinstance(problem, Problem):
            check_problem(problem)  # names what it got
        lo, hi = NODES_RANGE
        if isinstance(problem.nodes, bool) or not isinstance(problem.nodes, int) or not lo <= problem.nodes <= hi:
            raise ValueError(f"grid.nodes = {short(problem.nodes)} must be an integer in [{lo}, {hi}]")
        check_problem(problem)  # a Problem changed in Python (NaN, inf, a string) gets the file's rules
        self.problem = problem
        try:  # an unknown id is a bad argument value: ValueError, naming it and the known ids
            self.method = M.get(method) if isinstance(method, str) else method
        except KeyError as exc:
            raise ValueError(exc.args[0]) from None
        self.lifting = lifting
        self.project_quaternion = project_quaternion
        check_grid(problem, self.method)
        self.objective_name = getattr(objective, "__name__", "custom") if callable(objective) else objective
        p = problem
        N, K = p.nodes, p.intervals
        self.N, self.K = N, K

        # --- per-interval plans and the lifted-variable count ------------------------------------
        self.stage_plan = None  # how each Runge-Kutta stage is represented (None for BDF)
        if isinstance(self.method, M.BDF):
            startup = getattr(p, f"{self.method.id}_startup", "rk4")
            self._startup = M.get(startup)
            self.plans = [("startup" if k < self.method.k - 1 else "bdf") for k in range(K)]
        else:
            self.stage_plan = _StagePlan(self.method, lifting)
        lift_per = lifted_per_interval(self.method, K, lifting, project_quaternion)
        self.lift_per_interval = lift_per

        # --- layout -----------------------------------------------------------------------------
        self.ix_X = 0
        self.ix_U = N * NX
        self.ix_s = self.ix_U + K * NU
        self.ix_Y = self.ix_s + 1
        self.n_z = self.ix_Y + sum(lift_per)
        z = ca.SX.sym("z", self.n_z)
        self.z = z
        X = [z[self.ix_X + k * NX: self.ix_X + (k + 1) * NX] for k in range(N)]
        U = [z[self.ix_U + k * NU: self.ix_U + (k + 1) * NU] for k in range(K)]
        s = z[self.ix_s]
        Yv, off = [], self.ix_Y
        for k in range(K):
            Yv.append(z[off: off + lift_per[k]])
            off += lift_per[k]
        self._X, self._U, self._s, self._Yv = X, U, s, Yv

        # --- dynamics equations, interval by interval --------------------------------------------
        self.stage_states = {}  # interval -> stage states (SX) of an implicit RK scheme, for J_r samples
        blocks = [self._interval_equations(k) for k in range(K)]
        self.dyn_slices, g_dyn, row = [], [], 0
        for blk in blocks:
            self.dyn_slices.append(slice(row, row + blk.shape[0]))
            g_dyn.append(blk)
            row += blk.shape[0]
        self.n_dyn = row
        g_dyn = ca.vertcat(*g_dyn)

        # --- bounds: boundary conditions (fixed), dry mass, r_x >= 0 etc. --------------------------
        lbz = -np.inf * np.ones(self.n_z)
        ubz = np.inf * np.ones(self.n_z)
        fixed0, fixedN = p.fixed_initial(), p.fixed_terminal()
        for i, v in fixed0.items():
            lbz[i] = ubz[i] = v
        for i, v in fixedN.items():
            lbz[(N - 1) * NX + i] = ubz[(N - 1) * NX + i] = v
        self.fixed_state = [set(fixed0), *[set() for _ in range(N - 2)], set(fixedN)]

        # --- path constraints ------------------------------------------------------------------
        g_path, lbg_path, ubg_path = [], [], []
        self.path_sites = []  # (constraint, site index) in order; site = node, interval or 0
        for con in PATH_CONSTRAINTS:
            if con.where is Placement.NODE:
                sites = [k for k in range(N) if not set(con.uses) <= self.fixed_state[k]]
            elif con.where is Placement.CONTROL:
                sites = list(range(K))
            else:
                sites = [0]
            for k in sites:
                self.path_sites.append((con, k))
                xk = X[k] if con.where is Placement.NODE else None
                uk = U[k] if con.where is Placement.CONTROL else None
                if con.bound_index is not None:
                    idx = (k * NX + con.bound_index) if con.where is Placement.NODE else self.ix_s
                    for _expr, lo, hi in con.casadi(xk, uk, s, p):
                        lbz[idx] = max(lbz[idx], lo)
                        ubz[idx] = min(ubz[idx], hi)
                    continue
                for expr, lo, hi in con.casadi(xk, uk, s, p):
                    g_path.append(expr)
                    lbg_path.append(lo)
                    ubg_path.append(hi)
        # A path constraint whose variables are all fixed must hold at the fixed values.
        for con in PATH_CONSTRAINTS:
            if con.where is not Placement.NODE:
                continue
            for k in (0, N - 1):
                if set(con.uses) <= self.fixed_state[k]:
                    x = np.full(NX, np.nan)
                    for i, v in (fixed0 if k == 0 else fixedN).items():
                        x[i] = v
                    if not con.residual(np.nan_to_num(x), None, 1.0, p) <= 1e-12:
                        raise ValueError(f"boundary values violate path constraint '{con.name}' at node {k}")
        self.lbz, self.ubz = lbz, ubz  # before the objective: a custom objective may read the bounds
        # --- objective (an adversarial one may bring its own rows: ocp.adversary) ----------------------
        m_N = X[N - 1][0]
        self.objective_info, self.objective_rows = None, slice(0, 0)
        if callable(objective):
            self.f = objective(self)
        elif adversary.is_objective(objective):
            self.f, self.objective_info, rows = adversary.objective_sx(self, objective)
            # rows of g that are not in path_sites (SCvx must linearize them itself): objective_rows
            start = self.n_dyn + len(g_path)
            for i in range(0 if rows is None else rows[0].shape[0]):
                g_path.append(rows[0][i])
                lbg_path.append(rows[1])
                ubg_path.append(rows[2])
            self.objective_rows = slice(start, self.n_dyn + len(g_path))
        else:
            self.f = {"min-fuel": -m_N, "max-fuel": m_N, "feasibility": ca.SX(0)}[objective]
        self.n_path = len(g_path)
        self.g = ca.vertcat(g_dyn, *g_path)
        self.lbg = np.concatenate([np.zeros(self.n_dyn), np.array(lbg_path)])
        self.ubg = np.concatenate([np.zeros(self.n_dyn), np.array(ubg_path)])

        self._functions = {}

    # ------------------------------------------------------------------------------------------
    def _f(self, x, u):
        return self._s * vector_field_sx(x, u, self.problem)

    def _rk_end(self, m: M.RungeKutta, xk, u, h):
        """Explicit RK: x_k + h sum b_i K_i with stages in order."""
        A, b = m.A_float, m.b_float
        Ks = []
        for i in range(m.s):
            if b[i] == 0.0 and not np.any(A[i + 1:, i] != 0.0):
                Ks.append(None)  # unused stage (DoPri5's FSAL stage 7): never evaluated
                continue
            Yi = xk
            for j in range(i):
                if A[i, j] != 0.0:
                    Yi = Yi + h * A[i, j] * Ks[j]
            Ks.append(self._f(Yi, u))
        out = xk
        for i in range(m.s):
            if b[i] != 0.0:
                out = out + h * b[i] * Ks[i]
        return out

    def _interval_equations(self, k):
        p, h = self.problem, self.problem.h
        xk, x1, u, yv = self._X[k], self._X[k + 1], self._U[k], self._Yv[k]
        P = _project if self.project_quaternion else (lambda v: v)
        if isinstance(self.method, M.BDF):
            if self.plans[k] == "startup":
                return x1 - P(self._rk_end(self._startup, xk, u, h))
            bdf = self.method
            alpha, beta = bdf.alpha_float, bdf.beta_float
            n = k + 1 - bdf.k
            end = yv if self.project_quaternion else x1
            # f at the new node with the control held on the interval that ends there (left limit)
            res = alpha[bdf.k] * end + sum(alpha[j] * self._X[n + j] for j in range(bdf.k)) \
                - h * beta * self._f(end, u)
            return ca.vertcat(res, x1 - _project(yv)) if self.project_quaternion else res

        m, plan = self.method, self.stage_plan
        if plan.kind[0] is StageKind.EXPLICIT:
            return x1 - P(self._rk_end(m, xk, u, h))
        A, b, c = plan.A, plan.b, plan.c
        lifted_end = self.project_quaternion and plan.uses_end
        end = yv[plan.n_lifted * NX:] if lifted_end else x1
        Y, li = [None] * m.s, 0
        for i, kind in enumerate(plan.kind):
            if kind is StageKind.AFFINE:
                Y[i] = xk + c[i] * (end - xk)
            elif kind is StageKind.START:
                Y[i] = xk
            elif kind is StageKind.END:
                Y[i] = end
            elif kind is StageKind.LIFTED:
                Y[i] = yv[li * NX:(li + 1) * NX]
                li += 1
        Kf = [None if Y[i] is None else self._f(Y[i], u) for i in range(m.s)]
        if StageKind.ELIMINATED in plan.kind:
            e = plan.kind.index(StageKind.ELIMINATED)
            Ye = xk + (A[e, e] / b[e]) * (end - xk)
            for j in range(m.s):
                if j != e:
                    coef = A[e, j] - A[e, e] * b[j] / b[e]
                    if coef != 0.0:
                        Ye = Ye + h * coef * Kf[j]
            Y[e], Kf[e] = Ye, self._f(Ye, u)
        self.stage_states[k] = list(Y)
        eqs = []
        for i, kind in enumerate(plan.kind):
            if kind is StageKind.LIFTED:
                rhs = xk
                for j in range(m.s):
                    if A[i, j] != 0.0:
                        rhs = rhs + h * A[i, j] * Kf[j]
                eqs.append(Y[i] - rhs)
        step = xk
        for i in range(m.s):
            if b[i] != 0.0:
                step = step + h * b[i] * Kf[i]
        if lifted_end:
            eqs += [end - step, x1 - _project(end)]
        else:
            eqs.append(x1 - P(step))
        return ca.vertcat(*eqs)

    def stage_equation_rows(self) -> int:
        """How many leading rows of every interval block are stage equations of lifted stages (the
        defect and any unprojected-end rows follow)."""
        return NX * self.stage_plan.n_lifted if self.stage_plan is not None else 0

    # --- packing -------------------------------------------------------------------------------
    def unpack(self, z) -> dict:
        z = np.asarray(z, float).ravel()
        X = z[: self.ix_U].reshape(self.N, NX)
        U = z[self.ix_U: self.ix_s].reshape(self.K, NU)
        return {"X": X, "U": U, "s": float(z[self.ix_s]), "Y": z[self.ix_Y:].copy()}

    def pack(self, X, U, s, Y=None) -> np.ndarray:
        X, U = np.asarray(X, float), np.asarray(U, float)
        if X.shape != (self.N, NX) or U.shape != (self.K, NU):
            raise ValueError(f"expected X {(self.N, NX)} and U {(self.K, NU)}, got {X.shape} and {U.shape}")
        if Y is None:
            Y = self.stage_guess(X)
        z = np.concatenate([X.ravel(), U.ravel(), [float(s)], np.asarray(Y, float).ravel()])
        if z.size != self.n_z:
            raise ValueError(f"packed vector has {z.size} entries, transcription needs {self.n_z}")
        return z

    def stage_guess(self, X) -> np.ndarray:
        """Lifted vectors from the nodes: stage i at (1-c_i) x_k + c_i x_{k+1}; unprojected ends at x_{k+1}."""
        out = []
        for k in range(self.K):
            xk, x1 = X[k], X[k + 1]
            if isinstance(self.method, M.BDF):
                if self.lift_per_interval[k]:
                    out.append(x1)
                continue
            plan = self.stage_plan
            for i, kind in enumerate(plan.kind):
                if kind is StageKind.LIFTED:
                    out.append((1 - plan.c[i]) * xk + plan.c[i] * x1)
            if self.project_quaternion and plan.uses_end:
                out.append(x1)
        return np.concatenate(out) if out else np.zeros(0)

    # --- compiled functions ------------------------------------------------------------------
    def function(self, name: str) -> ca.Function:
        """Cached CasADi Functions of z: 'g', 'f', 'jac_g', 'grad_f', 'g_dyn', 'jac_g_dyn'."""
        if name not in self._functions:
            z = self.z
            # built lazily: only the requested expression (each Jacobian is costly for the large schemes)
            exprs = {
                "g": lambda: self.g, "f": lambda: self.f,
                "jac_g": lambda: ca.jacobian(self.g, z), "grad_f": lambda: ca.gradient(self.f, z),
                "g_dyn": lambda: self.g[: self.n_dyn], "jac_g_dyn": lambda: ca.jacobian(self.g[: self.n_dyn], z),
            }
            if name not in exprs:
                raise KeyError(f"unknown function '{name}'; known: {', '.join(exprs)}")
            self._functions[name] = ca.Function(name, [z], [exprs[name]()])
        return self._functions[name]

    def max_violation(self, z, path_only: bool = False) -> float:
        """Largest violation of the constraint rows and variable bounds at z (the one measure every
        solver family reports as stats["max_violation"]); `path_only`: of the path constraint rows alone
        (no dynamics rows, no bounds)."""
        z = np.asarray(z, float)
        g = self.function("g")(z).full().ravel()
        if path_only:
            p = slice(self.n_dyn, None)
            v = np.concatenate([self.lbg[p] - g[p], g[p] - self.ubg[p]])
        else:
            v = np.concatenate([self.lbg - g, g - self.ubg, self.lbz - z, z - self.ubz])
        if not np.all(np.isfinite(z)):
            return float("nan")
        v = v[np.isfinite(v)]
        return float(max(0.0, v.max())) if v.size else 0.0

    def footprint(self) -> dict:
        """Variables, constraint-Jacobian and Hessian-of-Lagrangian non-zeros (structural, all of z).

        From CasADi's sparsity propagation (the Hessian's as the Jacobian sparsity of the Lagrangian's
        gradient), not from building the symbolic Jacobian and Hessian: the same counts on all 14 schemes,
        both liftings and both fuel objectives, in 2.1 s instead of 28.2 s (one-off check)."""
        lam = ca.SX.sym("lam", self.g.shape[0])
        jac = ca.jacobian_sparsity(self.g, self.z)
        hess = ca.jacobian_sparsity(ca.gradient(self.f + ca.dot(lam, self.g), self.z), self.z)
        hr, hc = (np.asarray(v, dtype=np.int64) for v in hess.get_triplet())
        _, jc = (np.asarray(v, dtype=np.int64) for v in jac.get_triplet())
        lower = hr >= hc
        # Free variables only (what the solver sees once fixed variables are removed)
        free = self.lbz != self.ubz
        return {
            "vars": int(self.n_z),
            "free_vars": int(free.sum()),
            "constraints": int(self.g.shape[0]),
            "jac_nnz": int(jac.nnz()),
            "hess_nnz_lower": int(lower.sum()),
            "hess_nnz_full": int(hess.nnz()),
            "nnz": int(jac.nnz() + lower.sum()),
            "jac_nnz_free": int(free[jc].sum()),
            "hess_nnz_lower_free": int((lower & free[hr] & free[hc]).sum()),
        }

    def describe(self) -> dict:
        return {"method": self.method.id, "lifting": self.lifting, "project_quaternion": self.project_quaternion,
                "objective": self.objective_name, "vars": self.n_z,
                **({"objective_info": self.objective_info} if self.objective_info else {})}
