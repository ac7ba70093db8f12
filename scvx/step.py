"""The steps of one SCP iteration that every convex model shares: the subproblem's values at the
reference, one conic solve, the candidate's rating (predicted and actual reduction, rho), the answer to
a failed solve and the exact-penalty safeguard. What differs by model (its quadratic part, the step
rule, the convergence test) is the model's (scvx/models/).
"""
from __future__ import annotations

import dataclasses
import time

import cvxpy as cp
import numpy as np

from .state import TALLIES, Candidate, inf_norm, merit
from .subproblem import all_finite, reference_values


def model_values(L, st, model, o, rec) -> dict:
    """The subproblem's parameter values at the reference: the linearization and, for a model with a
    quadratic part, q and P (`quadratic_values`)."""
    vals = reference_values(L, st.z, st.g, st.eta, st.lam, st.blocks)
    vals["q_free"] = L.gradient(st.z)[L.free]
    if L.curvature and all_finite(vals):  # a NaN Jacobian never reaches eigh (it raises) nor Clarabel
        vals.update(quadratic_values(L, st, vals["q_free"], *model.quadratic(L, st, vals, o, rec), rec))
    return vals


def quadratic_values(L, st, grad, blocks, H_obj, diag, extra_q, rec) -> dict:
    """q, P blocks and diagonal of the model's quadratic part at the reference: q = grad - P zbar
    (+ sigma J^T g) on the free variables, P applied block by block (grad: `model_values`' q_free)."""
    zf = st.z[L.free]
    Pz = diag * zf
    for cols, B in zip(L.curvature_sets, blocks):
        if B is not None:
            Pz[cols] += B @ zf[cols]
    if H_obj is not None:
        oc = L.pos_free[L.hessian.objective_cols]
        Pz[oc] += H_obj @ zf[oc]
    return {"q_free": grad - Pz + extra_q, "H_blocks": blocks, "H_objective": H_obj, "H_diag": diag,
            "sigma": rec.sigma or 0.0}


def quadratic(vals, dzf, L) -> float:
    """1/2 dz^T (H + delta D) dz of the model at a step, without the 1/2 sigma ||J dz||^2 part (with the
    q term it is 1/2 sigma ||nu||^2, counted with the virtual control); 0 without curvature."""
    if not L.curvature:
        return 0.0
    q = 0.5 * float(np.sum(vals["H_diag"] * dzf * dzf))
    for cols, B in zip(L.curvature_sets, vals["H_blocks"]):
        if B is not None:
            d = dzf[cols]
            q += 0.5 * float(d @ B @ d)
    for b, J in zip(L.lin.blocks, vals["J"]):  # the sigma part is virtual control, counted in vc
        Jd = J @ dzf[b.cols_free]
        q -= 0.5 * vals["sigma"] * float(Jd @ Jd)
    if vals["H_objective"] is not None:
        d = dzf[L.pos_free[L.hessian.objective_cols]]
        q += 0.5 * float(d @ vals["H_objective"] @ d)
    return q


def curvature_times(vals, dzf, L) -> np.ndarray:
    """W dz: the model's curvature (H + delta D, repaired) applied to the step, without the sigma J^T J
    part. The subproblem's stationarity makes -W dz the NLP's Lagrangian gradient at the candidate to
    first order, with the multipliers the step implies, whatever the repair did to W: zero only at a KKT
    point (a damped model shortens the step, never this residual)."""
    w = vals["H_diag"] * dzf
    for cols, B in zip(L.curvature_sets, vals["H_blocks"]):
        if B is not None:
            w[cols] += B @ dzf[cols]
    for b, J in zip(L.lin.blocks, vals["J"]):
        w[b.cols_free] -= vals["sigma"] * (J.T @ (J @ dzf[b.cols_free]))
    if vals["H_objective"] is not None:
        oc = L.pos_free[L.hessian.objective_cols]
        w[oc] += vals["H_objective"] @ dzf[oc]
    return w


def solve_subproblem(sub, vals, o, st, rec, kind="step", count_on=None):
    """One conic solve of the subproblem at `vals`; counted in st and, by `kind`, on `count_on` (the
    iteration's record; default rec). None when the solver raised."""
    sub.set(vals)
    st.solves += 1
    tally = count_on if count_on is not None else rec
    tally.solves = {**(tally.solves or {}), kind: (tally.solves or {}).get(kind, 0) + 1}
    try:
        r = sub.solve(o.conic_settings())
    except cp.error.SolverError as exc:
        rec.solver_status = f"SolverError: {exc}"
        return None
    st.conic_times.append(r.clarabel_s)
    if r.iterations is not None:
        tally.conic_iterations = (tally.conic_iterations or 0) + int(r.iterations)
    st.in_clarabel += r.inside_s if np.isfinite(r.inside_s) else 0.0
    rec.clarabel_ms, rec.solve_call_ms, rec.solver_status = 1e3 * r.clarabel_s, 1e3 * r.call_s, r.status
    return r


def after_failure(st, r, o, rec) -> bool:
    """Shrink after a failed solve (grow when the solver found the subproblem infeasible: only a reference
    outside the convex constraints causes that, and a larger region can reach them). True: give up."""
    st.failures += 1
    st.outside = st.outside or (r is not None and r.infeasible)
    if r is not None and r.infeasible and st.eta < o.eta_max:
        st.eta = min(st.eta * o.grow, o.eta_max)
    else:
        st.eta *= o.shrink
    rec.radius_next = st.eta
    if st.failures >= o.max_failures:
        st.status = "subproblem_failed"
        return True
    if st.eta < o.eta_min:
        st.status = "trust_region_collapsed"
        return True
    return False


def evaluate_candidate(L, st, r, vals, o, rec) -> Candidate:
    """The solved step rated: the model's and the merit's values at the candidate, predicted and actual
    reduction, rho (a prediction below rounding noise counts as rho = 1 unless J rises beyond it)."""
    t_lin = time.perf_counter()
    zc = L.project(r.z)
    lin = np.concatenate([J @ zc[b.cols] + c for b, J, c in zip(L.lin.blocks, vals["J"], vals["c"])])
    vc, vc_inf = float(st.lam @ np.abs(lin)) + 0.5 * st.sigma * float(lin @ lin), float(np.max(np.abs(lin)))
    dz = zc - st.z
    quad = quadratic(vals, dz[L.free], L)
    f_ref = L.objective(st.z)
    f_model = f_ref + float(L.gradient(st.z) @ dz) + quad if not L.linear_objective else L.objective(zc) + quad
    g_c = L.lin.residual(zc)
    J_c = merit(L, st, zc, g_c)
    st.lin_s += time.perf_counter() - t_lin
    predicted = st.J - (f_model + vc)
    actual = st.J - J_c
    noise = o.noise * (1.0 + abs(st.J))
    rho = actual / predicted if predicted > noise else (1.0 if actual >= -noise else -np.inf)
    d = (dz[L.free] / L.scale_free)[L.tr_free]
    rec.objective_candidate, rec.virtual_control, rec.nu_l1 = L.objective(zc), vc, r.nu_l1
    rec.step = float(np.max(np.abs(d))) if o.tr_norm == "inf" else float(np.linalg.norm(d))
    rec.predicted, rec.actual, rec.rho, rec.defect_inf_candidate = predicted, actual, rho, inf_norm(g_c)
    rec.curvature = quad if L.curvature else None
    if L.curvature:
        rec.stationarity = float(np.max(np.abs(L.scale_free * curvature_times(vals, dz[L.free], L))))
    return Candidate(z=zc, g=g_c, J=J_c, model=f_model + vc, vc_inf=vc_inf, predicted=predicted, actual=actual,
                     rho=rho, duals=r.duals, lin=lin, z_ref=st.z)


def restore(rec, keep):
    """Put a record back as it was before a discarded solve; its tallies stay (the solve still ran)."""
    for f in dataclasses.fields(rec):
        if f.name not in TALLIES:
            setattr(rec, f.name, getattr(keep, f.name))


def move(st, c, L=None):
    """The candidate becomes the reference (its Jacobian blocks evaluated when L is given)."""
    st.z, st.g, st.J = c.z, c.g, c.J
    if L is not None:
        t_lin = time.perf_counter()
        st.blocks = L.lin.jacobian_blocks(st.z)
        st.lin_s += time.perf_counter() - t_lin


def penalty_safeguard(L, st, c, accept, rec, o):
    """Exact-penalty safeguard (at most lam_max_increases times, lambda *= lam_increase): when the model
    keeps virtual control on a step well inside the region (lambda is below a multiplier), when
    worse_streak accepted steps in a row keep it and increase the defect, or when the region collapses at
    a point that violates the dynamics (the region restarts at eta0)."""
    worse = accept and c.vc_inf > o.vc_tol and rec.defect_inf_candidate > rec.defect_inf
    st.worse_streak = st.worse_streak + 1 if worse else 0
    stuck = st.eta < o.eta_min and np.max(np.abs(st.g)) > o.feas_tol
    chose_nu = c.vc_inf > o.vc_tol and rec.step < 0.5 * rec.radius
    if (chose_nu or stuck or st.worse_streak >= o.worse_streak) and st.increases < o.lam_max_increases:
        st.increases, st.worse_streak = st.increases + 1, 0
        st.lam = st.lam * o.lam_increase
        st.J = merit(L, st, st.z, st.g)  # the same point under the new penalty
        st.eta = max(st.eta, o.eta0) if stuck else st.eta
