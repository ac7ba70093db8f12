"""Anderson acceleration in the SCP loop (`[algorithm] acceleration = "anderson"`, the variants with a
rho test). The accepted steps are a fixed-point map z -> F(z); from the last anderson_memory pairs
Anderson's point extrapolates along the map's slow mode (scvx/anderson.py). It lies off the dynamics and
the cones, so it is not taken itself: the subproblem is solved once more from it (with the correction
step where the model has one), and that answer replaces F(z) as the next reference when the merit there
is lower and the path constraints hold as well. Each try costs one or two convex solves (counted).
"""
from __future__ import annotations

import copy
import dataclasses

import numpy as np

from .state import IterationRecord, inf_norm, merit
from .step import evaluate_candidate, model_values, solve_subproblem
from .subproblem import all_finite


def accelerate(L, sub, model, st, c, accepted, o, rec):
    """After an accepted step (the reference is now F(z_ref)), try Anderson's point. It jumps along the
    slow mode, off the dynamics and the cones, so it is judged by the step taken from it: when the merit
    at F(z_aa) is below the merit at F(z_ref) and the path constraints hold as well, F(z_aa) becomes the
    reference. A rejected step or a penalty increase changes the map, and the memory starts again."""
    if not accepted:
        st.anderson.reset()
        return
    st.anderson.push(c.z_ref[L.free], c.z[L.free])
    rec.accelerated = False
    za = _anderson_point(L, st)
    if za is None:
        return
    trial, c_a = _step_from(L, sub, model, st, za, o, rec)
    if c_a is None:
        return
    noise = o.noise * (1.0 + abs(st.J))
    if not (np.isfinite(c_a.J) and merit(L, st, c_a.z, c_a.g) < st.J - noise):  # both under st's merit
        return
    if L.t.max_violation(c_a.z, path_only=True) > max(L.t.max_violation(st.z, path_only=True), o.feas_tol):
        return
    st.anderson.push(za[L.free], c_a.z[L.free])
    for f in dataclasses.fields(st):  # the trial's state is the one that step used
        setattr(st, f.name, getattr(trial, f.name))
    model.take_step(L, sub, st, c_a)
    rec.accelerated = True


def _anderson_point(L, st):
    """Anderson's point in the variable bounds (fixed entries exact), None when there is none or the
    dynamics are not finite there."""
    zf = st.anderson.extrapolate()
    if zf is None:
        return None
    za = L.project(L.full(zf))
    return za if np.all(np.isfinite(L.lin.residual(za))) else None


def _step_from(L, sub, model, st, za, o, rec):
    """(state at za, the candidate its subproblem gives, corrected where the model has a correction), the
    candidate None when the solve fails. Solves and times are counted in st."""
    ga = L.lin.residual(za)
    # the model's own state copied: a trial that is not taken leaves the reference's untouched
    trial = dataclasses.replace(st, z=za, g=ga, blocks=L.lin.jacobian_blocks(za), model=copy.copy(st.model))
    trial.J = merit(L, trial, za, ga)
    rec_t = IterationRecord(iteration=rec.iteration, objective=L.objective(za), radius=st.eta,
                            defect_inf=inf_norm(ga), lambda_scale=rec.lambda_scale)
    vals = model_values(L, trial, model, o, rec_t)
    if not all_finite(vals):
        return trial, None
    r = solve_subproblem(sub, vals, o, trial, rec_t, "anderson", rec)
    c_a = None
    if r is not None and r.ok:
        c_a = evaluate_candidate(L, trial, r, vals, o, rec_t)
        if model.correction and c_a.rho < o.rho2:
            c_a = model.correct(L, sub, trial, vals, c_a, o, rec_t, "anderson-correction", rec)
    st.in_clarabel, st.solves, st.lin_s = trial.in_clarabel, trial.solves, trial.lin_s
    return trial, c_a
