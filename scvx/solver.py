"""The SCvx loop (Mao, Szmuk & Acikmese 2016/2018): linearize, solve the convex subproblem, accept or
reject by the ratio of actual to predicted reduction of the penalized cost, adapt the trust region.

With f the transcription's objective (linear in z) and g = g_dyn (defects and stage equations):

    J(z)      = f(z) + sum_i lam_i |g_i(z)|                              penalized cost
    L(z; zr)  = f(z) + sum_i lam_i |g_i(zr) + dg_i(zr) (z - zr)|         its convex model at zr
    predicted = J(zr) - L(z*; zr),   actual = J(zr) - J(z*),   rho = actual / predicted

lam_i = lambda w_i, w_i the weight of the state component (and of stage equations) row i belongs to;
all w_i = 1 is the plain lambda ||nu||_1 of Mao et al. The free final time is the dilation s in z.

Exact-penalty safeguard (at most lam_max_increases times, lambda *= lam_increase): when the convex
model keeps virtual control (linearized defect > 1e-6) on a step well inside the region (it had room to
meet the dynamics and preferred not to: lambda is below a multiplier), when 5 accepted steps in a row
keep virtual control and increase the defect (the penalized problem is running away from the dynamics),
or when the region collapses at a point that violates the dynamics (an infeasible stationary point of
J; the region restarts at eta0).

Trust region (rho0 < rho1 < rho2): rho < rho0 reject; rho < rho1 shrink (eta *= shrink); rho >= rho2
grow (eta = min(grow eta, eta_max)). A failed convex solve (SolverError, or a status other than
Solved / AlmostSolved) is recorded and answered by shrinking (growing, if Clarabel reports the
subproblem infeasible, which only a reference outside the convex constraints can cause) and retrying.

Convergence criterion (status "converged"): at the current reference zr the model predicts a reduction
of at most eps_abs + eps_rel |J(zr)|, AND the returned point satisfies the discrete dynamics to
||g_dyn||_inf <= feas_tol: the candidate when it does (and J did not rise beyond that tolerance), else
zr itself. While the prediction is small but the dynamics are not yet met, the iteration goes on. A
prediction below rounding noise, 1e-12 (1 + |J|), counts as rho = 1 unless J rises beyond that noise.
Other endings: "trust_region_collapsed" (eta < eta_min), "max_iterations", "subproblem_failed"
(max_failures consecutive failed solves) and "nonfinite_linearization" (a subproblem parameter is not
finite: nothing is handed to Clarabel). Every ending returns a Solution; only "converged" is a success.
"""
from __future__ import annotations

import time

import cvxpy as cp
import numpy as np

from ocp.problem import starting_set, straight_line_guess
from ocp.solution import Solution, best_of

from .build import subproblem_for
from .options import as_options
from .subproblem import all_finite, reference_values

# Below this (times 1 + |J|) a predicted reduction is rounding noise and rho is not computed from it.
NOISE = 1e-12
# Virtual control above this (inf-norm of the linearized defect) counts as used by the convex model.
VC_TOL = 1e-6
# Accepted steps in a row that keep virtual control and increase the defect: lambda is too small.
WORSE_STREAK = 5


def initial_point(transcription, guess, options: dict):
    t = transcription
    if guess is None:
        X, U, s = straight_line_guess(t.problem, options["s_guess"], lateral_thrust=options["tz_guess"])
        return t.pack(X, U, s), f"straight_line(s={options['s_guess']}, Tz={options['tz_guess']:g})"
    if isinstance(guess, tuple):
        if len(guess) not in (3, 4):
            raise ValueError("a guess tuple is (X, U, s) or (X, U, s, Y)")
        return t.pack(*guess), "tuple"
    z = np.asarray(guess, dtype=float).ravel()
    if z.size != t.n_z:
        raise ValueError(f"guess vector has {z.size} entries, the transcription has {t.n_z}")
    return z.copy(), "z"


def _lift_thrust(t, z):
    """Controls below T_min violate that constraint and, at zero, make d||T||/dT (in the mass equation)
    NaN: scale them up to T_min along their direction (the body x-axis when zero). NaN stays NaN."""
    z = z.copy()
    p = t.problem
    U = z[t.ix_U:t.ix_s].reshape(t.K, 3)
    nrm = np.linalg.norm(U, axis=1)
    low = nrm < p.T_min  # False for NaN
    U[low & (nrm > 0)] *= (p.T_min / nrm[low & (nrm > 0)])[:, None]
    U[low & ~(nrm > 0)] = [p.T_min, 0.0, 0.0]
    z[t.ix_U:t.ix_s] = U.ravel()
    return z, int(np.count_nonzero(low))


def _step_norm(L, dz, tr_norm):
    d = dz[L.free] / L.scale_free
    return float(np.max(np.abs(d))) if tr_norm == "inf" else float(np.linalg.norm(d))


def _linearized_penalty(L, lam, z_new, blocks, offsets):
    """(sum_i lam_i |linearized g_i|, max_i |linearized g_i|) at z_new."""
    lin = np.concatenate([J @ z_new[b.cols] + c for b, J, c in zip(L.lin.blocks, blocks, offsets)])
    return float(lam @ np.abs(lin)), float(np.max(np.abs(lin)))


def _inf_norm(v):
    return float(np.max(np.abs(v))) if np.all(np.isfinite(v)) else float("nan")


HISTORY_KEYS = ("iteration", "objective", "objective_candidate", "virtual_control", "nu_l1", "step", "radius",
                "radius_next", "predicted", "actual", "rho", "accepted", "defect_inf", "defect_inf_candidate",
                "linearize_ms", "clarabel_ms", "solve_call_ms", "solver_status", "lambda_scale")


def _radius_after_failure(r, eta, o):
    """Shrink after a failed solve; grow instead when Clarabel found the subproblem infeasible, which only
    a reference outside the convex constraints (a user guess) causes: a larger region can reach them."""
    if r is not None and r.infeasible and eta < o["eta_max"]:
        return min(eta * o["grow"], o["eta_max"])
    return eta * o["shrink"]


def _new_radius(eta, rho, o):
    if rho < o["rho1"]:
        return eta * o["shrink"]
    if rho >= o["rho2"]:
        return min(eta * o["grow"], o["eta_max"])
    return eta


def solve(transcription, guess=None, options=None) -> Solution:
    """SCvx from `guess`, or, with guess=None and a non-empty [multistart], from every start of that
    deterministic set, keeping the best converged answer (stats["starts"] lists them all)."""
    o = as_options(options)
    if guess is not None or not (o["multistart_s"] and o["multistart_lateral"]):
        return solve_from(transcription, guess, o)
    runs = []
    for label, g in starting_set(transcription.problem, o["multistart_s"], o["multistart_lateral"]):
        sol = solve_from(transcription, g, o)
        sol.guess = label
        runs.append(sol)
    return best_of(runs, "max_dyn_violation")


def solve_from(transcription, guess=None, options=None) -> Solution:
    """Solve the transcription's discrete problem by SCvx; always returns a Solution (module docstring).

    guess: None (the straight-line guess with t_f = options s_guess), a flat z vector, or (X, U, s[, Y]).
    The guess is put into the variable bounds (boundary values exact) and thrust below T_min is raised to it.
    options: None (configs/scvx.toml) or a dict of overrides by flat name; a full dict from
    `load_options` or a Solution's `options` works too. The first call on a transcription builds its
    subproblem (stats["build_s"]); stats["wall_s"] is the solve alone.
    """
    o = as_options(options)
    t = transcription
    L, sub, build_s = subproblem_for(t, o)
    t_start = time.perf_counter()
    z0, guess_desc = initial_point(t, guess, o)
    lam, eta, settings = L.penalty_rows(o), o["eta0"], o["clarabel"]

    def cost(zz, gg):
        return L.objective(zz) + float(lam @ np.abs(gg))

    t_lin = time.perf_counter()
    z, n_low = _lift_thrust(t, L.project(z0))
    if n_low:
        guess_desc += f"; thrust raised to T_min on {n_low} interval(s)"
    g = L.lin.residual(z)
    blocks = L.lin.jacobian_blocks(z)
    lin_s = time.perf_counter() - t_lin
    J_ref = cost(z, g)
    history, status, failures, it, in_clarabel = [], "max_iterations", 0, 0, 0.0
    increases, worse_streak = 0, 0
    outside = False  # the reference is known to violate the convex constraints (an infeasible subproblem)
    for it in range(1, o["max_iter"] + 1):
        t_lin = time.perf_counter()
        vals = reference_values(L, z, g, eta, lam, blocks)
        finite = all_finite(vals)
        rec = dict.fromkeys(HISTORY_KEYS)  # None: not computed in this iteration
        rec.update(iteration=it, objective=L.objective(z), radius=eta, accepted=False, defect_inf=_inf_norm(g),
                   solver_status="", lambda_scale=o["lam_increase"] ** increases)
        if not finite:
            rec.update(solver_status="not solved: nonfinite parameters", radius_next=eta,
                       linearize_ms=1e3 * (lin_s + time.perf_counter() - t_lin))
            history.append(rec)
            status = "nonfinite_linearization"
            break
        sub.set(vals)
        rec["linearize_ms"] = 1e3 * (lin_s + time.perf_counter() - t_lin)
        lin_s = 0.0
        try:
            r = sub.solve(settings)
        except cp.error.SolverError as exc:
            r = None
            rec["solver_status"] = f"SolverError: {exc}"
        if r is not None:
            in_clarabel += r.inside_s if np.isfinite(r.inside_s) else 0.0
            rec.update(clarabel_ms=1e3 * r.clarabel_s, solve_call_ms=1e3 * r.call_s, solver_status=r.status)
        if r is None or not r.ok:
            failures += 1
            outside = outside or (r is not None and r.infeasible)
            eta = _radius_after_failure(r, eta, o)
            rec["radius_next"] = eta
            history.append(rec)
            if failures >= o["max_failures"]:
                status = "subproblem_failed"
                break
            if eta < o["eta_min"]:
                status = "trust_region_collapsed"
                break
            continue
        failures = 0

        t_lin = time.perf_counter()
        zc = L.project(r.z)
        vc, vc_inf = _linearized_penalty(L, lam, zc, blocks, vals["c"])
        f_c = L.objective(zc)
        predicted = J_ref - (f_c + vc)
        g_c = L.lin.residual(zc)
        J_c = cost(zc, g_c)
        actual = J_ref - J_c
        lin_s += time.perf_counter() - t_lin
        tol = o["eps_abs"] + o["eps_rel"] * abs(J_ref)
        noise = NOISE * (1.0 + abs(J_ref))
        rho = actual / predicted if predicted > noise else (1.0 if actual >= -noise else -np.inf)
        rec.update(objective_candidate=f_c, virtual_control=vc, nu_l1=r.nu_l1,
                   step=_step_norm(L, zc - z, o["tr_norm"]), predicted=predicted, actual=actual, rho=rho,
                   defect_inf_candidate=_inf_norm(g_c))

        if predicted <= tol:
            cand_ok = np.all(np.isfinite(g_c)) and np.max(np.abs(g_c)) <= o["feas_tol"] and J_c <= J_ref + tol
            if cand_ok or np.max(np.abs(g)) <= o["feas_tol"]:
                if cand_ok:
                    z, g, J_ref = zc, g_c, J_c
                rec.update(accepted=bool(cand_ok), radius_next=eta)
                history.append(rec)
                status = "converged"
                break
        # From a reference outside the convex constraints J is blind to that violation: the first solved
        # step (which restores them) is taken whatever its rho.
        accept = bool(np.isfinite(J_c) and outside) or bool(np.isfinite(rho) and rho >= o["rho0"])
        outside = outside and not accept
        if accept:
            t_lin = time.perf_counter()
            z, g, J_ref = zc, g_c, J_c
            blocks = L.lin.jacobian_blocks(z)
            lin_s += time.perf_counter() - t_lin
        eta = _new_radius(eta, rho, o)
        # exact-penalty safeguard (module docstring)
        worse = accept and vc_inf > VC_TOL and rec["defect_inf_candidate"] > rec["defect_inf"]
        worse_streak = worse_streak + 1 if worse else 0
        stuck = eta < o["eta_min"] and np.max(np.abs(g)) > o["feas_tol"]
        chose_nu = vc_inf > VC_TOL and rec["step"] < 0.5 * rec["radius"]
        if (chose_nu or stuck or worse_streak >= WORSE_STREAK) and increases < o["lam_max_increases"]:
            increases, worse_streak = increases + 1, 0
            lam = lam * o["lam_increase"]
            J_ref = cost(z, g)  # the same point under the new penalty
            eta = max(eta, o["eta0"]) if stuck else eta
        rec.update(accepted=accept, radius_next=eta, lambda_scale=o["lam_increase"] ** increases)
        history.append(rec)
        if eta < o["eta_min"]:
            status = "trust_region_collapsed"
            break
    wall = time.perf_counter() - t_start
    return _solution(t, L, z, g, status, it, wall, build_s, in_clarabel, history, o, guess_desc, sub.backend,
                     increases)


def _solution(t, L, z, g, status, iterations, wall, build_s, clarabel_s, history, o, guess_desc, backend,
              increases):
    parts = t.unpack(z)
    defect = float(np.max(np.abs(g))) if np.all(np.isfinite(g)) else float("nan")
    f = L.objective(z) if np.all(np.isfinite(z)) else float("nan")
    eval_s = min(wall, 1e-3 * sum(r["linearize_ms"] or 0.0 for r in history))
    stats = {"status": status, "iterations": iterations, "wall_s": wall, "build_s": build_s,
             "eval_s": eval_s, "other_s": wall - eval_s, "max_violation": t.max_violation(z),
             "time_in_clarabel_s": clarabel_s, "time_outside_clarabel_s": wall - clarabel_s,
             "objective": f, "max_dyn_violation": defect, "m_final": float(parts["X"][-1, 0]),
             "t_final": float(parts["s"]), "backend": backend,
             "penalty_increases": increases, "lambda_final": o["lam"] * o["lam_increase"] ** increases}
    return Solution(method=t.method.id, solver="scvx", objective_name=t.objective_name, status=status,
                    success=status == "converged", X=parts["X"], U=parts["U"], s=parts["s"], Y=parts["Y"],
                    objective=f, stats=stats, history=history, options=dict(o), transcription=t.describe(),
                    guess=guess_desc)


class ScvxSolver:
    """The SCvx family behind the `ocp.solver.Solver` interface. `warm` changes nothing: the trust region
    already keeps a start from a near-minimizer local."""

    name = "scvx"
    label = "SCvx"

    def load_options(self, path: str | None = None, **overrides) -> dict:
        from .options import load_options

        return load_options(path or "scvx.toml", **overrides)

    def solve(self, transcription, guess=None, options=None, warm: bool = False) -> Solution:
        return solve(transcription, guess=guess, options=options)


SCVX = ScvxSolver()
