"""The second-order model: the linear model plus 1/2 dz^T P dz, P built from the Hessian of the Lagrangian
of the nonconvex rows (the dynamics and the active T_min rows) with the last accepted subproblem's
multipliers (scvx/curvature.py), made positive semidefinite.

P's blocks: B_k = theta H_k + sigma J_k^T J_k (H_k the exact Lagrangian Hessian of interval k, T_min
curvature included), repaired by `hessian_repair`:

* "clip": each B_k clipped to its nearest PSD matrix (eigenvalues below 0 set to 0). The sigma term
  gives every direction that violates the block's linearized dynamics positive curvature first, so
  clipping only drops negative curvature inside the block's own null space;
* "shift": B_k kept exact and a shift delta D (D = 1/scale^2) added, delta raised from delta0 by
  shift_increase until the assembled free-variable matrix has a Cholesky factor (Ipopt's inertia
  correction, with a definiteness test in place of the inertia).

On the subproblem's feasible set J dz + g = -nu, so the sigma term is 1/2 sigma ||nu||^2, matched in the
merit (1/2 sigma ||g||^2): it leaves the step unchanged where no virtual control is needed.

The step rule is first-order SCvx's, with two additions. A step rated below rho2 gets one second-order
correction (`correct`). The convergence test also needs the step's first-order KKT residual
||scale * W dz||_inf <= kkt_tol (W the model's curvature without its sigma terms): a repaired model can
predict almost nothing for a step that is far from a KKT point (before this test, rk4 max-fuel
"converged" at m_N = 1.108 and 1.0435 where Ipopt, warm from there, went on to 1.0414 and 1.0419).

With curvature_scaling "adaptive" the Lagrangian part of P is scaled by theta, lowered where accepted
interior steps beat their prediction by curv_over or more (the model is more curved than the function
along them) and raised where a step is poor (`after_step`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ocp.problem import NU

from ..curvature import psd_clip, thrust_min_curvature
from ..step import evaluate_candidate, move, restore, solve_subproblem
from ..subproblem import all_finite
from .first_order import FirstOrder

# The shift repair gives up (and clips instead) past this multiple of H's largest diagonal entry.
SHIFT_LIMIT = 1e12


@dataclass
class SecondOrderState:
    y: np.ndarray | None = None   # dynamics multipliers of the last accepted subproblem
    mu: dict = field(default_factory=dict)  # T_min multipliers and row scales by site
    theta: float = 1.0            # the scale of the Lagrangian blocks in P (curvature_scaling)


class SecondOrder(FirstOrder):
    name = "second-order"
    correction = True

    def new_state(self, o):
        return SecondOrderState()

    def start(self, st, o) -> None:
        st.sigma = o.sigma

    def quadratic(self, L, st, vals, o, rec):
        return convexified_hessian(L, st, vals, o, rec)

    def stationary(self, rec, o) -> bool:
        # A curvature model can predict little for a step far from a KKT point: the step's first-order
        # KKT residual must be small too.
        return rec.stationarity is not None and rec.stationarity <= o.kkt_tol

    def take_step(self, L, sub, st, c) -> None:
        move(st, c, L)
        take_multipliers(L, sub, st, c)

    def after_step(self, st, c, accepted, o, rec) -> None:
        if o.curvature_scaling != "none":
            update_curvature_scale(st, c, accepted, o, rec)

    def correct(self, L, sub, st, vals, c, o, rec, kind="correction", count_on=None):
        return second_order_correction(L, sub, st, vals, c, o, rec, kind, count_on)


def _dense(L, blocks, Hf) -> np.ndarray:
    """The free-variable matrix assembled from the interval blocks (and the objective's block)."""
    full = np.zeros((L.n_free, L.n_free))
    for b, Bk in zip(L.lin.blocks, blocks):
        full[np.ix_(b.cols_free, b.cols_free)] += Bk
    if Hf is not None:
        oc = L.pos_free[L.hessian.objective_cols]
        full[np.ix_(oc, oc)] += Hf
    return full


def lagrangian_blocks(st, L) -> list:
    """Per interval block, the Hessian of the Lagrangian of the nonconvex rows at the iterate: the dynamics
    rows with the last subproblem's multipliers (zero before the first), plus each active T_min row's
    curvature."""
    z, m = st.z, st.model
    y = m.y if m.y is not None else np.zeros(L.n_dyn)
    H = L.hessian.blocks_at(z, y)
    for k, (mu, alpha) in m.mu.items():
        loc = L.thrust_columns[k]
        H[k][np.ix_(loc, loc)] += thrust_min_curvature(z[L.lin.blocks[k].cols[loc]], mu, alpha)
    return H


def convexified_hessian(L, st, vals, o, rec):
    """(P's blocks, the objective's block, P's diagonal, sigma J^T g) of the module docstring."""
    z = st.z
    sigma = o.sigma
    H = lagrangian_blocks(st, L)
    Hf = L.hessian.objective_at(z)
    theta = st.model.theta
    if theta != 1.0:  # curvature_scaling: the Lagrangian part scaled, the sigma part (in the merit) kept
        H = [theta * Hk for Hk in H]
        Hf = theta * Hf if Hf is not None else None
    rec.curvature_scale = theta
    B = [Hk + sigma * (J.T @ J) for Hk, J in zip(H, vals["J"])]
    nf = L.n_free
    delta = 0.0
    if o.hessian_repair == "clip":
        B = [psd_clip(Bk) for Bk in B]
        Hf = psd_clip(Hf) if Hf is not None else None
    else:
        D = 1.0 / L.scale_free ** 2
        full = _dense(L, B, Hf)
        scale = max(1.0, float(np.max(np.abs(np.diag(full)))))
        if not _is_definite(full):
            delta = _smallest_shift(full, D, o.delta0 * scale, o.sigma_increase, SHIFT_LIMIT * scale)
            if delta is None:  # nothing definite is left to find: clip
                B, delta = [psd_clip(Bk) for Bk in B], 0.0
                Hf = psd_clip(Hf) if Hf is not None else None
    rec.sigma, rec.delta = sigma, delta
    extra_q = np.zeros(nf)
    for b, J in zip(L.lin.blocks, vals["J"]):
        extra_q[b.cols_free] += sigma * (J.T @ st.g[b.rows])
    return B, Hf, (delta / L.scale_free ** 2 if delta else np.zeros(nf)), extra_q


def _is_definite(M) -> bool:
    try:
        np.linalg.cholesky(M)
        return True
    except np.linalg.LinAlgError:
        return False


def _smallest_shift(full, D, first, increase, limit):
    """The first of first, first * increase, ... below `limit` for which full + delta diag(D) has a
    Cholesky factor; None when none does (or a value is NaN)."""
    delta = first
    while delta < limit:
        if _is_definite(full + np.diag(delta * D)):
            return delta
        delta *= increase
    return None


def second_order_correction(L, sub, st, vals, c, o, rec, kind="correction", count_on=None):
    """A step the merit rates below rho2 (Maratos: the l1 merit sees the O(dz^2) defect a Lagrangian model
    does not): solve once more at the same reference with the linearized rows shifted by what the step
    left over, g(z + dz) - (J dz + g), so the corrected step meets them to O(dz^3). It is kept, judged
    against the first step's predicted reduction, when its rho is higher. Without it rk4 min-fuel from the
    default guess crawled for 25 iterations at a fixed radius with rho 0.1-0.4, the defect each step
    created eating its gain."""
    vals2 = dict(vals)
    vals2["c"] = [cc + (c.g[b.rows] - c.lin[b.rows]) for b, cc in zip(L.lin.blocks, vals["c"])]
    if not all_finite(vals2):
        return c
    keep = dataclasses.replace(rec)
    r2 = solve_subproblem(sub, vals2, o, st, rec, kind, count_on)
    if r2 is None or not r2.ok:
        restore(rec, keep)
        return c
    c2 = evaluate_candidate(L, st, r2, vals2, o, rec)
    rho2 = c2.actual / c.predicted if c.predicted > 0 else -np.inf
    if not rho2 > c.rho:
        restore(rec, keep)
        return c
    c2.predicted, c2.rho = c.predicted, rho2
    c2.lin = c2.lin - np.concatenate([c.g[b.rows] - c.lin[b.rows] for b in L.lin.blocks])  # J dz + g
    rec.predicted, rec.rho, rec.correction = c.predicted, rho2, True
    return c2


def take_multipliers(L, sub, st, c):
    """The accepted subproblem's duals become the multipliers of the next model."""
    if c.duals is None:
        return
    m = st.model
    m.y = c.duals[: L.n_dyn].copy()
    m.mu = {}
    for k, row, ucomp, coef in sub.thrust_rows():
        mu = float(c.duals[row])
        e = st.z[L.t.ix_U + k * NU: L.t.ix_U + (k + 1) * NU]
        n = float(np.linalg.norm(e))
        if mu > 0.0 and n > 0.0:
            a = np.zeros(NU)
            a[ucomp[ucomp >= 0]] = coef[ucomp >= 0]
            alpha = -float(a @ (e / n))  # the row reads -alpha e.u <= -alpha T_min
            m.mu[k] = (mu, alpha)


def update_curvature_scale(st, c, accepted, o, rec):
    """curvature_scaling "adaptive": an accepted step inside the region whose merit fell curv_over times
    (or more) what the model predicted was cut short by the model's curvature, not by the region, so the
    next model has less (theta *= curv_down, at least curv_min); a poor step (rho < rho1) gets it back
    (theta /= curv_down, at most 1). A new theta is a new model: Anderson's memory starts again."""
    m = st.model
    before = m.theta
    if accepted and c.rho >= o.curv_over and rec.step is not None and rec.step < 0.99 * rec.radius:
        m.theta = max(m.theta * o.curv_down, o.curv_min)
    elif c.rho < o.rho1:
        m.theta = min(m.theta / o.curv_down, 1.0)
    if m.theta != before and st.anderson is not None:
        st.anderson.reset()
