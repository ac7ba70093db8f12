"""The SCP loop: SCvx (Mao, Szmuk & Acikmese 2016/2018), its second-order variant, and PTR, as named
steps over one iteration state, with one convex model (scvx/models/) deciding what differs.

With f the transcription's objective and g = g_dyn (defects and stage equations):

    J(z)      = f(z) + sum_i lam_i |g_i(z)|                                       penalized cost
    L(z; zr)  = f(zr) + df(zr) dz [+ 1/2 dz^T P dz] + sum_i lam_i |g_i(zr) + dg_i(zr) dz|   its model
    predicted = J(zr) - L(z*; zr),   actual = J(zr) - J(z*),   rho = actual / predicted

lam_i = lambda w_i, w_i the weight of the state component (and of stage equations) row i belongs to.

One iteration (scvx/step.py, the model's methods): the subproblem's values at the reference -> one conic
solve -> on failure shrink and retry; else rate the candidate (rho) -> [the model's correction step] ->
converged? -> accept or reject -> radius -> [curvature scale] -> penalty safeguard -> [Anderson,
scvx/accelerate.py] -> [Newton polish, scvx/polish.py].

Newton polish (`[polish] method = "newton"`): after an accepted step whose predicted reduction is below
polish_trigger (1 + |J|) (waiting 1, 2, 4, ... iterations after a failed try), and once at convergence,
Newton's method on the KKT conditions of the transcription's NLP at the active set the reference
identifies. A certified strict local minimizer ends the solve as "converged" (stats["polished"]); a
failed try may hand on a lower point as the next reference, except at convergence, where the SCP's own
answer stands.

Trust region (rho0 < rho1 < rho2): rho < rho0 reject; rho < rho1 shrink; rho >= rho2 grow. A failed
convex solve is recorded and answered by shrinking (growing, if the solver reports the subproblem
infeasible, which only a reference outside the convex constraints can cause) and retrying.

Endings: "converged" (the model's test, or a certified polish), "trust_region_collapsed",
"max_iterations", "subproblem_failed" (max_failures consecutive failed solves), "nonfinite_linearization"
(nothing is handed to the conic solver). Every ending returns a Solution; only "converged" is a success.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np
from threadpoolctl import threadpool_limits

from ocp.problem import starting_set, straight_line_guess
from ocp.solution import Solution, best_of
from ocp.solver import as_z

from .accelerate import accelerate
from .anderson import AndersonMemory
from .build import setup_values, subproblem_for
from .models import model_for
from .options import as_options
from .polish import polisher_for
from .state import IterationRecord, IterationState, PolishState, inf_norm, lift_thrust, merit
from .step import after_failure, evaluate_candidate, model_values, penalty_safeguard, solve_subproblem
from .subproblem import all_finite


def solve(transcription, guess=None, options=None) -> Solution:
    """SCP from `guess`, or, with guess=None, from every start of the study's multi-start set, keeping
    the best converged answer (stats["starts"] lists them all). Empty multi-start lists: one start."""
    o = as_options(options)
    if guess is not None or not (o.multistart_s and o.multistart_lateral):
        return solve_from(transcription, guess, o)
    runs = []
    for label, g in starting_set(transcription.problem, list(o.multistart_s), list(o.multistart_lateral)):
        sol = solve_from(transcription, g, o)
        sol.guess = label
        runs.append(sol)
    return best_of(runs, "max_dyn_violation")


def solve_from(transcription, guess=None, options=None) -> Solution:
    """Solve the transcription's discrete problem by the configured SCP variant; always a Solution.

    guess: None (the straight-line guess of [guess]), a flat z, a Solution, or (X, U, s[, Y]). The guess is
    put into the variable bounds (boundary values exact) and thrust below T_min is raised to it.
    options: an `Options` (used as it is), None (configs/scvx.toml), or a dict of overrides by flat name
    (validated here). The first call on a transcription builds its subproblem (stats["build_s"]);
    stats["wall_s"] is the solve alone.
    """
    o = as_options(options)
    # The dense algebra here is small (blocks, one Cholesky of the free-variable Hessian): a multithreaded
    # BLAS only adds contention, 100x slower on a loaded 2-core machine (measured), so one thread.
    with threadpool_limits(limits=1, user_api="blas"):
        return _solve_from(transcription, guess, o)


def start_state(t, L, model, guess, o):
    if guess is None:
        z0 = t.pack(*straight_line_guess(t.problem, o.s_guess, lateral_thrust=o.tz_guess))
        desc = f"straight_line(s={o.s_guess}, Tz={o.tz_guess:g})"
    else:
        z0 = as_z(t, guess)
        desc = {np.ndarray: "z", tuple: "tuple", Solution: "solution"}.get(type(guess), "z")
    t_lin = time.perf_counter()
    z, n_low = lift_thrust(t, L.project(z0))
    if n_low:
        desc += f"; thrust raised to T_min on {n_low} interval(s)"
    g = L.lin.residual(z)
    st = IterationState(z=z, g=g, blocks=L.lin.jacobian_blocks(z), lam=L.penalty_rows(o), eta=o.eta0,
                        model=model.new_state(o))
    if o.acceleration == "anderson":
        st.anderson = AndersonMemory(o.aa_memory, L.scale_free)
    if o.polish != "none":
        st.polish = PolishState()
    st.lin_s = time.perf_counter() - t_lin
    model.start(st, o)
    st.J = merit(L, st, z, g)
    return st, desc


def _solve_from(transcription, guess, o) -> Solution:
    t = transcription
    model = model_for(o)
    L, sub, build_s = subproblem_for(t, o)
    if o.polish != "none":  # built once per transcription, and counted as build time, not solve time
        build_s += polisher_for(t, o).build_s
    t_start = time.perf_counter()
    vals0 = setup_values(L, o)  # the conic solver set up anew at a point of the options alone (part of the
    if all_finite(vals0):         # solve's time): a solve depends on its inputs, not on earlier solves
        sub.fresh(vals0, o.conic_settings())
    st, guess_desc = start_state(t, L, model, guess, o)
    history = []
    for it in range(1, o.max_iter + 1):
        st.iteration = it
        t_lin = time.perf_counter()
        rec = IterationRecord(iteration=it, objective=L.objective(st.z), radius=st.eta, defect_inf=inf_norm(st.g),
                              lambda_scale=o.lam_increase ** st.increases)
        history.append(rec)
        vals = model_values(L, st, model, o, rec)
        if not all_finite(vals):
            rec.solver_status, rec.radius_next = "not solved: nonfinite parameters", st.eta
            rec.linearize_ms = 1e3 * (st.lin_s + time.perf_counter() - t_lin)
            st.status = "nonfinite_linearization"
            break
        rec.linearize_ms = 1e3 * (st.lin_s + time.perf_counter() - t_lin)
        st.lin_s = 0.0
        r = solve_subproblem(sub, vals, o, st, rec)
        if r is None or not r.ok:
            if after_failure(st, r, o, rec):
                break
            continue
        st.failures = 0
        c = evaluate_candidate(L, st, r, vals, o, rec)
        if model.correction and c.rho < o.rho2:
            c = model.correct(L, sub, st, vals, c, o, rec)
        if model.converged(st, c, o, rec):
            st.status = "converged"
            if st.polish is not None:  # the SCP's answer stands unless the polish certifies a better one
                _polish(t, L, st, o, rec, move=False)
            break
        accept = model.accept(st, c, o)
        st.outside = st.outside and not accept
        if accept:
            model.take_step(L, sub, st, c)
        model.update_radius(st, c, o, rec)
        model.after_step(st, c, accept, o, rec)
        lam_before = st.increases
        penalty_safeguard(L, st, c, accept, rec, o)
        if st.anderson is not None:
            accelerate(L, sub, model, st, c, accept and st.increases == lam_before, o, rec)
        rec.accepted, rec.radius_next = accept, st.eta
        rec.lambda_scale = o.lam_increase ** st.increases
        if accept and st.polish is not None and _polish_due(st, rec, o) and _polish(t, L, st, o, rec):
            st.status = "converged"
            break
        if st.eta < o.eta_min:
            st.status = "trust_region_collapsed"
            break
    wall = time.perf_counter() - t_start
    return _solution(t, L, st, wall, build_s, history, o, guess_desc, sub)


def _polish_due(st, rec, o) -> bool:
    """A polish is tried after an accepted step whose predicted reduction is small: the SCP is near a
    stationary point of its model, where the active set has (mostly) settled. After a failure the next
    try waits 1, 2, 4, ... iterations (at most polish_max_gap): a crawl keeps its active set for many
    iterations, and a try every iteration would cost as much as the steps."""
    pred = rec.predicted
    if st.iteration < st.polish.next:
        return False
    return pred is not None and np.isfinite(pred) and pred <= o.polish_trigger * (1.0 + abs(st.J))


def _polish(t, L, st, o, rec, move: bool = True) -> bool:
    """Try the Newton polish at the reference; on success the polished point becomes the answer. move:
    a failed polish may hand the SCP a better reference (`_polish_progress`); not once the SCP has
    converged, where that point would be returned as an answer nothing certified."""
    ps = st.polish
    r = polisher_for(t, o).polish(st.z, L.free, L.scale, o)
    ps.tries += 1
    ps.seconds += r.wall_s
    ps.last = r.summary()
    rec.polish = r.status
    if not r.success:
        ps.gap = min(max(1, 2 * ps.gap), o.polish_max_gap)
        ps.next = st.iteration + ps.gap
        if move:
            _polish_progress(L, st, r, o, rec)
    ps.log.append([st.iteration, rec.polish, r.iterations, round(r.wall_s, 4)])
    if not r.success:
        return False
    st.z, st.g = r.z, L.lin.residual(r.z)
    st.J = merit(L, st, st.z, st.g)
    ps.polished = True
    return True


def _polish_progress(L, st, r, o, rec):
    """A failed polish may still have gone downhill on the active rows' manifold (out of a saddle's
    neighbourhood, along a valley): its best point becomes the reference when the SCP's merit is lower
    there, every path row holding (the dynamics hold there to feas_tol, restored)."""
    if r.z_better is None:
        return
    g = L.lin.residual(r.z_better)
    J = merit(L, st, r.z_better, g)
    if not (np.isfinite(J) and J < st.J - o.noise * (1.0 + abs(st.J))):
        return
    st.z, st.g, st.J = r.z_better, g, J
    st.blocks = L.lin.jacobian_blocks(st.z)
    if st.anderson is not None:
        st.anderson.reset()
    rec.polish = r.status + ", moved"


def _spread(times) -> dict:
    """Median, min and max of one solve's per-subproblem times (the conic solver's solve call alone)."""
    t = [x for x in times if np.isfinite(x)]
    if not t:
        return {"n": 0}
    return {"n": len(t), "median": float(np.median(t)), "min": float(min(t)), "max": float(max(t))}


def _solves_by_kind(rows) -> dict:
    out = {}
    for r in rows:
        for kind, n in (r.get("solves") or {}).items():
            out[kind] = out.get(kind, 0) + n
    return out


def _solution(t, L, st, wall, build_s, history, o, guess_desc, sub):
    parts = t.unpack(st.z)
    defect = inf_norm(st.g)
    f = L.objective(st.z) if np.all(np.isfinite(st.z)) else float("nan")
    rows = [dataclasses.asdict(r) for r in history]
    eval_s = min(wall, 1e-3 * sum(r["linearize_ms"] or 0.0 for r in rows))
    stats = {"status": st.status, "iterations": st.iteration, "solves": st.solves, "wall_s": wall, "build_s": build_s,
             "eval_s": eval_s, "other_s": wall - eval_s, "max_violation": t.max_violation(st.z),
             "time_in_clarabel_s": st.in_clarabel, "time_outside_clarabel_s": wall - st.in_clarabel,
             "conic_solver": getattr(sub, "conic_solver", "clarabel"),
             "conic_iterations": sum(r["conic_iterations"] or 0 for r in rows),
             "solves_by_kind": _solves_by_kind(rows), "subproblem_s": _spread(st.conic_times),
             "conic_build": sub.build_info() if hasattr(sub, "build_info") else None,
             "condensed": bool(getattr(L, "condensed", False)),
             "objective": f, "max_dyn_violation": defect, "m_final": float(parts["X"][-1, 0]),
             "t_final": float(parts["s"]), "backend": sub.backend, "algorithm": o.algorithm,
             "penalty_increases": st.increases, "lambda_final": o.lam * o.lam_increase ** st.increases}
    if st.polish is not None:
        ps = st.polish
        stats.update(polished=ps.polished, polish_tries=ps.tries, polish_s=ps.seconds, polish=ps.last,
                     polish_log=ps.log)
    return Solution(method=t.method.id, solver="scvx", objective_name=t.objective_name, status=st.status,
                    success=st.status == "converged", X=parts["X"], U=parts["U"], s=parts["s"], Y=parts["Y"],
                    objective=f, stats=stats, history=rows, options=o.to_dict(), transcription=t.describe(),
                    guess=guess_desc)
