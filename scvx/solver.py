"""The SCP loop: SCvx (Mao, Szmuk & Acikmese 2016/2018), its second-order variant, and PTR, as named
steps over one iteration state.

With f the transcription's objective and g = g_dyn (defects and stage equations):

    J(z)      = f(z) + sum_i lam_i |g_i(z)|                                       penalized cost
    L(z; zr)  = f(zr) + df(zr) dz [+ 1/2 dz^T H dz] + sum_i lam_i |g_i(zr) + dg_i(zr) dz|   its model
    predicted = J(zr) - L(z*; zr),   actual = J(zr) - J(z*),   rho = actual / predicted

lam_i = lambda w_i, w_i the weight of the state component (and of stage equations) row i belongs to.
The variants (`[algorithm] variant` in configs/scvx.toml) share everything but the model and the step rule:

* "scvx": no H; box trust region of radius eta; accept when rho >= rho0; radius by rho.
* "second-order": H = block-wise PSD-clipped Hessian of the Lagrangian of the nonconvex rows, with the
  multipliers of the last accepted subproblem (scvx/curvature.py); a step rated below rho2 gets one
  second-order correction (`_second_order_correction`); otherwise as "scvx". With curvature_scaling
  "adaptive" the Lagrangian part of P is scaled by theta, lowered where accepted interior steps beat
  their prediction by curv_over or more (the model is more curved than the function along them) and
  raised where a step is poor (`_update_curvature_scale`).
* "augmented": the second-order model in Newton mode where it can be made definite (`_augmented_hessian`).
* "ptr": no trust-region radius (a wide safety box only); the proximal term w_tr ||dz / scale||^2 in the
  model; every solved step is taken; converged when the scaled step is below ptr_step_tol and the
  dynamics hold to feas_tol.

One iteration: `_model` (the parameter values at the reference) -> `_solve_subproblem` -> on failure
`_after_failure`; else `_evaluate_candidate` -> `_converged`? -> `_accept_or_reject` -> `_update_radius`
-> (curvature_scaling "adaptive") `_update_curvature_scale` -> `_penalty_safeguard` -> (acceleration "anderson") `_accelerate` -> (polish "newton") `_polish`.

Anderson acceleration (`[algorithm] acceleration`, the variants with a step test): the accepted steps
are a fixed-point map z -> F(z); from the last anderson_memory pairs Anderson's point extrapolates along
the map's slow mode (scvx/anderson.py). It lies off the dynamics and the cones, so it is not taken
itself: the subproblem is solved once more from it (with the correction step where the model has one),
and that answer replaces F(z) as the next reference when the merit there is lower and the path
constraints hold as well. Each try costs one or two convex solves (`stats["solves"]` counts them all).

Newton polish (`[polish] method = "newton"`, every variant; scvx/polish.py): after an accepted step whose
predicted reduction is below polish_trigger (1 + |J|) (waiting 1, 2, 4, ... iterations after a failed
try), and once at convergence, Newton's method on the KKT conditions of the transcription's NLP at the
active set the reference identifies. A certified strict local minimizer ends the solve as "converged"
(stats["polished"]); a failed try may hand on a lower point as the next reference, except at
convergence, where the SCP's own answer stands.

Exact-penalty safeguard (at most lam_max_increases times, lambda *= lam_increase): when the convex
model keeps virtual control (linearized defect > vc_tol) on a step well inside the region (it had room to
meet the dynamics and preferred not to: lambda is below a multiplier), when `worse_streak` accepted steps
in a row keep virtual control and increase the defect, or when the region collapses at a point that
violates the dynamics (the region restarts at eta0).

Trust region (rho0 < rho1 < rho2): rho < rho0 reject; rho < rho1 shrink; rho >= rho2 grow. A failed
convex solve is recorded and answered by shrinking (growing, if Clarabel reports the subproblem
infeasible, which only a reference outside the convex constraints can cause) and retrying.

Convergence (status "converged"), SCvx variants: at the reference zr the model predicts a reduction of at
most eps_abs + eps_rel |J(zr)|, AND the returned point satisfies the discrete dynamics to
||g_dyn||_inf <= feas_tol: the candidate when it does (and J did not rise beyond that tolerance), else zr
itself. A prediction below rounding noise, noise (1 + |J|), counts as rho = 1 unless J rises beyond it.
The curvature variants ("second-order", "augmented") also need the step's first-order KKT residual
||scale * W dz||_inf <= kkt_tol (W the model's curvature without its sigma terms): a repaired model can
predict almost nothing, or less than nothing, for a step that is far from a KKT point (before
this test, rk4 max-fuel "converged" at m_N = 1.108 and 1.0435 where Ipopt, warm from there, went on to
1.0414 and 1.0419). Other endings: "trust_region_collapsed", "max_iterations", "subproblem_failed"
(max_failures consecutive failed solves), "nonfinite_linearization" (nothing is handed to Clarabel). Every ending returns a
Solution; only "converged" is a success.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
from threadpoolctl import threadpool_limits

from ocp.problem import NU, starting_set, straight_line_guess
from ocp.solution import Solution, best_of
from ocp.solver import as_z

from .anderson import AndersonMemory
from .build import setup_values, subproblem_for
from .curvature import psd_clip, thrust_min_curvature
from .options import as_options, conic_settings
from .polish import polisher_for
from .subproblem import all_finite, reference_values


@dataclass
class IterationRecord:
    """One row of a Solution's history (None: not computed in that iteration)."""
    iteration: int
    objective: float
    radius: float
    defect_inf: float
    lambda_scale: float
    accepted: bool = False
    solver_status: str = ""
    objective_candidate: float | None = None
    virtual_control: float | None = None
    nu_l1: float | None = None
    step: float | None = None
    radius_next: float | None = None
    predicted: float | None = None
    actual: float | None = None
    rho: float | None = None
    defect_inf_candidate: float | None = None
    curvature: float | None = None        # 1/2 dz^T H dz of the step (second-order, PTR)
    stationarity: float | None = None     # ||scale * W dz||_inf: the step's first-order KKT residual
    sigma: float | None = None            # second-order: augmentation weight (-1: blocks clipped instead)
    delta: float | None = None            # second-order: shift of the Hessian
    curvature_scale: float | None = None  # second-order: theta, the scale of the Lagrangian blocks in P
    correction: bool | None = None        # augmented: the step is the second-order correction
    accelerated: bool | None = None       # acceleration "anderson": the next reference is Anderson's point
    polish: str | None = None             # polish "newton": the outcome of a polish tried here (scvx/polish.py)
    linearize_ms: float | None = None
    clarabel_ms: float | None = None      # the conic solver's own time of the last solve (whichever back-end)
    solve_call_ms: float | None = None
    solves: dict | None = None            # conic solves this iteration, by why: step, correction, anderson,
                                          # anderson-correction (the trial's own correction)
    conic_iterations: int | None = None   # interior-point iterations over those solves


HISTORY_KEYS = tuple(f.name for f in dataclasses.fields(IterationRecord))


@dataclass
class IterationState:
    """Everything the loop carries from one iteration to the next."""
    z: np.ndarray                 # the reference point
    g: np.ndarray                 # g_dyn(z)
    blocks: list                  # Jacobian blocks at z
    lam: np.ndarray               # per-row penalty weights
    eta: float                    # trust-region radius
    J: float = 0.0                # penalized cost at z under lam
    y: np.ndarray | None = None   # dynamics multipliers (second-order model)
    mu: dict = field(default_factory=dict)  # T_min multipliers and row scales by site (second-order model)
    active: dict = field(default_factory=dict)  # augmented: predicted-active T_min rows, site -> row scale
    cones: dict = field(default_factory=dict)   # augmented: predicted-active cones, ConeSite index -> mu
    cone_sites: list = field(default_factory=list)  # augmented: the subproblem's ConeSites
    kappa: float = 0.0            # augmented: l1 weight on cone violations in the merit
    sigma_model: float = 0.0      # augmented: the last sigma of the model (not in the merit)
    increases: int = 0
    worse_streak: int = 0
    failures: int = 0
    outside: bool = False         # the reference is known to violate the convex constraints
    lin_s: float = 0.0            # linearization time not yet attributed to an iteration
    in_clarabel: float = 0.0
    solves: int = 0               # convex subproblems solved (corrections and Anderson trials included)
    # each solve's time inside the conic solver's solve call; an Anderson trial's state (a shallow copy)
    # appends to the same list
    conic_times: list = field(default_factory=list)
    status: str = "max_iterations"
    iteration: int = 0
    sigma: float = 0.0            # quadratic penalty weight in the merit (second-order model)
    delta_last: float = 0.0       # augmented, augment_model "shift": the last shift
    anderson: AndersonMemory | None = None  # acceleration "anderson": the last accepted (z, F(z)) pairs
    polish_tries: int = 0         # polish "newton": polishes tried, their time, the last one's summary
    polish_s: float = 0.0
    polish_last: dict | None = None
    polish_log: list = field(default_factory=list)  # (iteration, status, Newton iterations, seconds) per try
    polished: bool = False        # the answer is a polished KKT point
    polish_gap: int = 0           # iterations to wait after a failed polish (doubling, at most polish_max_gap)
    polish_next: int = 0          # the first iteration the next polish may be tried at
    theta: float = 1.0            # second-order: the scale of the Lagrangian blocks in P (curvature_scaling)


@dataclass
class Candidate:
    z: np.ndarray
    g: np.ndarray
    J: float
    model: float                  # the model's value at the candidate, virtual control included
    vc_inf: float
    predicted: float
    actual: float
    rho: float
    duals: np.ndarray | None
    lin: np.ndarray | None = None  # the linearized dynamics rows at the candidate (-nu)
    tangent: dict | None = None    # augmented: the tangent rows of the subproblem (ConeSite index -> (grad, rhs))
    jdz: np.ndarray | None = None  # augmented: J dz of the step
    z_ref: np.ndarray | None = None  # the reference the step was taken from
    newton: bool = False           # augmented: the step came from the Newton-mode model


def _inf_norm(v):
    return float(np.max(np.abs(v))) if np.all(np.isfinite(v)) else float("nan")


def _lift_thrust(t, z):
    """Controls below T_min violate that constraint and, at zero, make d||T||/dT (in the mass equation)
    NaN: scale them up to T_min along their direction (the body x-axis when zero). NaN stays NaN."""
    z = z.copy()
    p = t.problem
    U = z[t.ix_U:t.ix_s].reshape(t.K, NU)
    nrm = np.linalg.norm(U, axis=1)
    low = nrm < p.T_min  # False for NaN
    U[low & (nrm > 0)] *= (p.T_min / nrm[low & (nrm > 0)])[:, None]
    U[low & ~(nrm > 0)] = [p.T_min, 0.0, 0.0]
    z[t.ix_U:t.ix_s] = U.ravel()
    return z, int(np.count_nonzero(low))


def _cost(L, lam, z, g, sigma=0.0, st=None):
    """The merit function: f + sum lam_i |g_i| (+ 1/2 sigma ||g||^2 under the second-order models).

    Augmented (st given): + kappa sum max(0, phi) over every cone (a tangent half-space lets a step
    leave a cone by O(dz^2))."""
    J = L.objective(z) + float(lam @ np.abs(g)) + 0.5 * sigma * float(g @ g)
    if st is not None and st.cone_sites:
        zf = z[L.free]
        phis = np.array([c.phi(zf) for c in st.cone_sites])
        J += st.kappa * float(np.sum(np.maximum(phis, 0.0)))
    return J


def _merit(L, st, z, g):
    return _cost(L, st.lam, z, g, st.sigma, st if st.cone_sites else None)


# --- the steps ------------------------------------------------------------------------------------------
def _start(t, L, guess, o):
    if guess is None:
        g0 = o["s_guess"], o["tz_guess"]
        z0 = t.pack(*straight_line_guess(t.problem, g0[0], lateral_thrust=g0[1]))
        desc = f"straight_line(s={g0[0]}, Tz={g0[1]:g})"
    else:
        z0 = as_z(t, guess)
        desc = {np.ndarray: "z", tuple: "tuple", Solution: "solution"}.get(type(guess), "z")
    t_lin = time.perf_counter()
    z, n_low = _lift_thrust(t, L.project(z0))
    if n_low:
        desc += f"; thrust raised to T_min on {n_low} interval(s)"
    g = L.lin.residual(z)
    st = IterationState(z=z, g=g, blocks=L.lin.jacobian_blocks(z), lam=L.penalty_rows(o), eta=o["eta0"])
    if o["acceleration"] == "anderson":
        st.anderson = AndersonMemory(o["aa_memory"], L.scale_free)
    st.lin_s = time.perf_counter() - t_lin
    st.sigma = o["sigma"] if o["algorithm"] == "second-order" else 0.0
    if o["algorithm"] == "augmented":
        st.cone_sites = L.cone_sites
        st.kappa = float(np.max(st.lam))
    st.J = _merit(L, st, z, g)
    if o["algorithm"] == "ptr":
        st.eta = o["ptr_radius"]
    return st, desc


# The variants whose model has curvature from the Lagrangian (and so the KKT test and the correction step).
CURVATURE_SCP = ("second-order", "augmented")
# The shift repair gives up (and clips instead) past this multiple of H's largest diagonal entry.
SHIFT_LIMIT = 1e12


def _dense(L, blocks, Hf) -> np.ndarray:
    """The free-variable matrix assembled from the interval blocks (and the objective's block)."""
    full = np.zeros((L.n_free, L.n_free))
    for b, Bk in zip(L.lin.blocks, blocks):
        full[np.ix_(b.cols_free, b.cols_free)] += Bk
    if Hf is not None:
        oc = L.pos_free[L.hessian.objective_cols]
        full[np.ix_(oc, oc)] += Hf
    return full


def _lagrangian_blocks(st, L) -> list:
    """Per interval block, the Hessian of the Lagrangian of the nonconvex rows at the iterate: the dynamics
    rows with the last subproblem's multipliers (zero before the first), plus each active T_min row's
    curvature."""
    z = st.z
    y = st.y if st.y is not None else np.zeros(L.n_dyn)
    H = L.hessian.blocks_at(z, y)
    for k, (mu, alpha) in st.mu.items():
        loc = L.thrust_columns[k]
        H[k][np.ix_(loc, loc)] += thrust_min_curvature(z[L.lin.blocks[k].cols[loc]], mu, alpha)
    return H


def _convexified_hessian(L, st, vals, o, rec, H=None):
    """P's blocks: B_k = H_k + sigma J_k^T J_k (H_k the exact Lagrangian Hessian of interval k, T_min
    curvature included), made positive semidefinite by `hessian_repair`:

    * "clip": each B_k clipped to its nearest PSD matrix (eigenvalues below 0 set to 0). The sigma term
      gives every direction that violates the block's linearized dynamics positive curvature first, so
      clipping only drops negative curvature inside the block's own null space;
    * "shift": B_k kept exact and a shift delta D (D = 1/scale^2) added, delta raised from delta0 by
      sigma_increase until the assembled free-variable matrix has a Cholesky factor (Ipopt's inertia
      correction, with a definiteness test in place of the inertia).

    On the subproblem's feasible set J dz + g = -nu, so the sigma term is 1/2 sigma ||nu||^2, matched in
    the merit function (`_cost`): it leaves the step unchanged where no virtual control is needed.
    """
    z = st.z
    sigma = o["sigma"]
    if H is None:  # (the augmented model hands in the blocks it already has)
        H = _lagrangian_blocks(st, L)
    Hf = L.hessian.objective_at(z)
    theta = st.theta
    if theta != 1.0:  # curvature_scaling: the Lagrangian part scaled, the sigma part (in the merit) kept
        H = [theta * Hk for Hk in H]
        Hf = theta * Hf if Hf is not None else None
    rec.curvature_scale = theta
    B = [Hk + sigma * (J.T @ J) for Hk, J in zip(H, vals["J"])]
    nf = L.n_free
    delta = 0.0
    if o["hessian_repair"] == "clip":
        B = [psd_clip(Bk) for Bk in B]
        Hf = psd_clip(Hf) if Hf is not None else None
    elif o["hessian_repair"] == "global-clip":
        B = [psd_clip(_dense(L, B, Hf))] + [np.zeros((0, 0))] * (len(B) - 1)
        Hf = None
    else:
        D = 1.0 / L.scale_free ** 2
        full = _dense(L, B, Hf)
        scale = max(1.0, float(np.max(np.abs(np.diag(full)))))
        if not _is_definite(full):
            delta = _smallest_shift(full, D, o["delta0"] * scale, o["sigma_increase"], SHIFT_LIMIT * scale)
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


def _augmented_hessian(L, st, vals, o, rec):
    """P's blocks for the augmented model, or the second-order model's where it has none.

    Newton mode: B_k = H_k + sigma (J_k^T J_k + A_k^T A_k), H_k the exact Hessian of the Lagrangian of
    interval k: the dynamics (multipliers y), the predicted-active T_min rows and the predicted-active
    cones (multipliers above active_tol), A_k the gradients of those active rows. The active cones are
    modelled as in SQP: their tangent half-space (and the cone itself, shifted out by an O(eta^2)
    margin), with mu * Hessian(phi) in P, since the exact cone would add its curvature a second time.

    At a minimizer satisfying the second-order conditions H is positive definite on the null space of
    the dynamics and active rows (measured at Ipopt's rk4 max-fuel and min-fuel answers; the Hessian of
    the nonconvex rows alone is negative definite there, the active cones make it definite), so
    H + sigma (J^T J + A^T A) is definite for sigma large enough (Finsler): sigma starts at the previous one
    over augment_increase (never below `sigma`) and is multiplied by augment_increase until the assembled
    free-variable matrix, shifted by delta0 times H's largest diagonal entry (flat directions), has a
    Cholesky factor. Nothing is clipped. The dynamics term is 1/2 sigma ||J dz + g||^2 = 1/2 sigma
    ||nu||^2, matched in the merit by 1/2 sigma ||g||^2; the active rows' term is 1/2 sigma ||A dz||^2,
    a regularizer left out of the model's value: zero at a fixed point, so the answer is not biased
    towards a wrongly predicted row, and O(dz^2) near the answer, where the active rows' values are.
    Where a step keeps the active rows the model is the exact second-order one: the SQP (Newton) step.

    Past augment_sigma_max (no definite model: a wrong active set, or far from a minimizer) this
    iteration takes the second-order model (`_convexified_hessian`: sigma, blocks clipped)."""
    z, t = st.z, L.t
    H = _lagrangian_blocks(st, L)
    Hf = L.hessian.objective_at(z)
    H_base = [Hk.copy() for Hk in H]
    G = [J.T @ J for J in vals["J"]]
    extra = np.zeros(L.n_free)
    for b, J in zip(L.lin.blocks, vals["J"]):
        extra[b.cols_free] += J.T @ st.g[b.rows]
    rows = []  # (free positions, gradient) of each active inequality row
    for k, alpha in st.active.items():
        loc = L.thrust_columns[k]
        a = -alpha * vals["thrust_dir"][k]
        G[k][np.ix_(loc, loc)] += np.outer(a, a)
        rows.append((L.lin.blocks[k].cols_free[loc], a))
    zf = z[L.free]
    tangent = {}
    for i, mu in st.cones.items():
        c = st.cone_sites[i]
        # the exact cone stays, shifted out by twice the most the tangent plane departs from it inside
        # the trust region (1/2 |A_m|^2 / |r| |dv|^2): it never cuts a step that keeps the tangent row
        # and the model's curvature, and it bounds what a step can lose on the cone (O(eta^2))
        rad2 = float(np.sum((st.eta * L.scale_free[c.cols]) ** 2))
        shift = c.curvature_bound(zf) * rad2
        if not np.isfinite(shift):  # at the cone's apex: no tangent plane, the cone stays exact
            continue
        kb, loc = L.cone_block[i]
        gr, phi = c.grad(zf), c.phi(zf)
        H[kb][np.ix_(loc, loc)] += mu * c.hess(zf)
        G[kb][np.ix_(loc, loc)] += np.outer(gr, gr)
        tangent[i] = (gr, float(gr @ zf[c.cols]) - phi, shift)
        rows.append((c.cols, gr))
    full_H = _dense(L, H, Hf)
    full_G = _dense(L, G, None)
    D = 1.0 / L.scale_free ** 2
    delta = o["delta0"] * max(1.0, float(np.max(np.abs(np.diag(full_H)))))
    if o["aug_model"] != "finsler":
        return _tangent_model(L, st, vals, o, rec, H, G, Hf, tangent, rows, extra)
    sigma = max(o["sigma"], st.sigma_model / o["aug_increase"])
    while not _is_definite(full_H + sigma * full_G + np.diag(delta * D)):
        sigma *= o["aug_increase"]
        if sigma > o["aug_sigma_max"]:
            break
    if sigma > o["aug_sigma_max"]:  # no definite model for this active set: the second-order model
        st.sigma_model, st.sigma = o["aug_sigma_max"], o["sigma"]
        vals["cone_tangent"], vals["active_rows"] = {}, []
        B, Hf, diag, extra_q = _convexified_hessian(L, st, vals, o, rec, H_base)
        rec.delta = -1.0
        return B, Hf, diag, extra_q, o["sigma"]
    vals["cone_tangent"], vals["active_rows"], vals["newton"] = tangent, rows, True
    vals["newton_finsler"] = True
    vals["tmin_equal"] = set(st.active)  # the active rows held as equations: the SQP step on that active set
    st.cones = {i: st.cones[i] for i in tangent}
    st.sigma_model = st.sigma = sigma
    rec.sigma, rec.delta = sigma, delta
    return [Hk + sigma * Gk for Hk, Gk in zip(H, G)], Hf, delta * D, sigma * extra, sigma


def _tangent_model(L, st, vals, o, rec, H, G, Hf, tangent, rows, extra):
    """augment_model "clip" / "shift": the augmented model's blocks (active cones as tangent rows with
    their curvature in P) at the fixed sigma, made definite without the Finsler search: each block
    clipped to PSD, or the assembled matrix shifted by delta D (delta from a third of the last one, times 4
    until it has a Cholesky factor). Measured worse than both "finsler" and the second-order model
    (configs/scvx.toml); kept so the comparison can be rerun."""
    sg = o["sigma"]
    B = [Hk + sg * Gk for Hk, Gk in zip(H, G)]
    diag = np.zeros(L.n_free)
    if o["aug_model"] == "clip":
        B = [psd_clip(Bk) for Bk in B]
        Hf = psd_clip(Hf) if Hf is not None else None
        rec.delta = 0.0
    else:
        D = 1.0 / L.scale_free ** 2
        full = _dense(L, B, Hf)
        scale = max(1.0, float(np.max(np.abs(np.diag(full)))))
        delta = o["delta0"] * scale
        if not _is_definite(full + np.diag(delta * D)):
            delta = _smallest_shift(full, D, max(delta, st.delta_last / 3.0), 4.0, SHIFT_LIMIT * scale)
            if delta is None:  # nothing definite to find: clip instead
                B, delta = [psd_clip(Bk) for Bk in B], 0.0
                Hf = psd_clip(Hf) if Hf is not None else None
        st.delta_last = rec.delta = delta
        diag = delta * D
    vals["cone_tangent"], vals["active_rows"], vals["newton"] = tangent, rows, True
    st.cones = {i: st.cones[i] for i in tangent}
    st.sigma_model = st.sigma = rec.sigma = sg
    return B, Hf, diag, sg * extra, sg


def _curvature_values(L, st, vals, o, rec) -> dict:
    """q, P blocks and diagonal of the model's quadratic part at the reference (variants with one)."""
    zf = st.z[L.free]
    grad = L.gradient(st.z)[L.free]
    blocks, H_obj, diag, extra_q = [None] * len(L.lin.blocks), None, np.zeros(L.n_free), np.zeros(L.n_free)
    if o["algorithm"] == "second-order":
        blocks, H_obj, diag, extra_q = _convexified_hessian(L, st, vals, o, rec)
    elif o["algorithm"] == "augmented":
        blocks, H_obj, diag, extra_q, rec.sigma = _augmented_hessian(L, st, vals, o, rec)
        st.J = _merit(L, st, st.z, st.g)  # the merit follows the model's sigma

    elif o["algorithm"] == "ptr":
        diag = 2.0 * o["ptr_weight"] / L.scale_free ** 2
    # q = grad - P zbar (+ sigma J^T g) on the free variables, P applied block by block
    Pz = diag * zf
    for cols, B in zip(L.curvature_sets, blocks):
        if B is not None:
            Pz[cols] += B @ zf[cols]
    if H_obj is not None:
        oc = L.pos_free[L.hessian.objective_cols]
        Pz[oc] += H_obj @ zf[oc]
    return {"q_free": grad - Pz + extra_q, "H_blocks": blocks, "H_objective": H_obj, "H_diag": diag,
            "sigma": rec.sigma or 0.0}


def _model(L, st, o, rec) -> dict:
    vals = reference_values(L, st.z, st.g, st.eta, st.lam, st.blocks)
    vals["q_free"] = L.gradient(st.z)[L.free]
    if L.curvature and all_finite(vals):  # a NaN Jacobian never reaches eigh (it raises) nor Clarabel
        vals.update(_curvature_values(L, st, vals, o, rec))
    return vals


def _quadratic(vals, dzf, L) -> float:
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
    if vals.get("newton_finsler"):  # Finsler mode: the active rows' regularizer is left out of the value
        for cols, a in vals.get("active_rows", ()):
            q -= 0.5 * vals["sigma"] * float(a @ dzf[cols]) ** 2
    if vals["H_objective"] is not None:
        d = dzf[L.pos_free[L.hessian.objective_cols]]
        q += 0.5 * float(d @ vals["H_objective"] @ d)
    return q


def _model_curvature_times(vals, dzf, L) -> np.ndarray:
    """W dz: the model's curvature (H + delta D, repaired) applied to the step, without the
    sigma (J^T J + A^T A) part. The subproblem's stationarity makes -W dz the NLP's Lagrangian gradient
    at the candidate to first order, with the multipliers the step implies, whatever the repair did
    to W: zero only at a KKT point (a damped model shortens the step, never this residual)."""
    w = vals["H_diag"] * dzf
    for cols, B in zip(L.curvature_sets, vals["H_blocks"]):
        if B is not None:
            w[cols] += B @ dzf[cols]
    for b, J in zip(L.lin.blocks, vals["J"]):
        w[b.cols_free] -= vals["sigma"] * (J.T @ (J @ dzf[b.cols_free]))
    for cols, a in vals.get("active_rows", ()):
        w[cols] -= vals["sigma"] * a * float(a @ dzf[cols])
    if vals["H_objective"] is not None:
        oc = L.pos_free[L.hessian.objective_cols]
        w[oc] += vals["H_objective"] @ dzf[oc]
    return w


# Per-iteration tallies: kept when a record's other fields are restored after a discarded trial.
_TALLIES = ("solves", "conic_iterations")


def _solve_subproblem(sub, vals, o, st, rec, kind="step", count_on=None):
    """One conic solve of the subproblem at `vals`; counted in st and, by `kind`, on `count_on` (the
    iteration's record; default rec)."""
    sub.set(vals)
    st.solves += 1
    tally = count_on if count_on is not None else rec
    tally.solves = {**(tally.solves or {}), kind: (tally.solves or {}).get(kind, 0) + 1}
    try:
        r = sub.solve(conic_settings(o))
    except cp.error.SolverError as exc:
        rec.solver_status = f"SolverError: {exc}"
        return None
    st.conic_times.append(r.clarabel_s)
    if r.iterations is not None:
        tally.conic_iterations = (tally.conic_iterations or 0) + int(r.iterations)
    st.in_clarabel += r.inside_s if np.isfinite(r.inside_s) else 0.0
    rec.clarabel_ms, rec.solve_call_ms, rec.solver_status = 1e3 * r.clarabel_s, 1e3 * r.call_s, r.status
    return r


def _after_failure(st, r, o, rec) -> bool:
    """Shrink after a failed solve (grow when Clarabel found the subproblem infeasible: only a reference
    outside the convex constraints causes that, and a larger region can reach them). True: give up."""
    st.failures += 1
    st.outside = st.outside or (r is not None and r.infeasible)
    if r is not None and r.infeasible and st.eta < o["eta_max"]:
        st.eta = min(st.eta * o["grow"], o["eta_max"])
    else:
        st.eta *= o["shrink"]
    rec.radius_next = st.eta
    if st.failures >= o["max_failures"]:
        st.status = "subproblem_failed"
        return True
    if st.eta < o["eta_min"]:
        st.status = "trust_region_collapsed"
        return True
    return False


def _evaluate_candidate(L, st, r, vals, o, rec) -> Candidate:
    t_lin = time.perf_counter()
    zc = L.project(r.z)
    lin = np.concatenate([J @ zc[b.cols] + c for b, J, c in zip(L.lin.blocks, vals["J"], vals["c"])])
    vc, vc_inf = float(st.lam @ np.abs(lin)) + 0.5 * st.sigma * float(lin @ lin), float(np.max(np.abs(lin)))
    dz = zc - st.z
    quad = _quadratic(vals, dz[L.free], L)
    f_ref = L.objective(st.z)
    f_model = f_ref + float(L.gradient(st.z) @ dz) + quad if not L.linear_objective else L.objective(zc) + quad
    g_c = L.lin.residual(zc)
    J_c = _merit(L, st, zc, g_c)
    st.lin_s += time.perf_counter() - t_lin
    predicted = st.J - (f_model + vc)
    actual = st.J - J_c
    noise = o["noise"] * (1.0 + abs(st.J))
    rho = actual / predicted if predicted > noise else (1.0 if actual >= -noise else -np.inf)
    d = (dz[L.free] / L.scale_free)[L.tr_free]
    rec.objective_candidate, rec.virtual_control, rec.nu_l1 = L.objective(zc), vc, r.nu_l1
    rec.step = float(np.max(np.abs(d))) if o["tr_norm"] == "inf" else float(np.linalg.norm(d))
    rec.predicted, rec.actual, rec.rho, rec.defect_inf_candidate = predicted, actual, rho, _inf_norm(g_c)
    rec.curvature = quad if L.curvature else None
    if L.curvature:
        rec.stationarity = float(np.max(np.abs(L.scale_free * _model_curvature_times(vals, dz[L.free], L))))
    return Candidate(z=zc, g=g_c, J=J_c, model=f_model + vc, vc_inf=vc_inf, predicted=predicted, actual=actual,
                     rho=rho, duals=r.duals, lin=lin, tangent=vals.get("cone_tangent"), jdz=lin - st.g, z_ref=st.z,
                     newton=bool(vals.get("newton")))


def _second_order_correction(L, sub, st, vals, c, o, rec, kind="correction", count_on=None) -> Candidate:
    """A curvature-model step the merit rates below rho2 (Maratos: the l1 merit sees the O(dz^2) defect
    and cone loss a Lagrangian model does not): solve once more at the same reference with the
    linearized rows shifted by what the step left over, g(z + dz) - (J dz + g) for the dynamics and
    phi(z + dz) - (its tangent row) for the active cones, so the corrected step meets them to O(dz^3).
    It is kept, judged against the first step's predicted reduction, when its rho is higher.

    Both curvature variants take it. The second-order model needs it as much as the Newton mode: without
    it rk4 min-fuel from the default guess crawled for 25 iterations at a fixed radius with rho 0.1-0.4,
    the defect each step created eating its gain (36 iterations at sigma = 10 without it, 24 at sigma = 3
    with it; configs/scvx.toml)."""
    zc, zf_c = c.z, c.z[L.free]
    vals2 = dict(vals)
    vals2["c"] = [cc + (c.g[b.rows] - c.lin[b.rows]) for b, cc in zip(L.lin.blocks, vals["c"])]
    tangent = {}
    for i, (gr, rhs, shift) in vals.get("cone_tangent", {}).items():
        cs = st.cone_sites[i]
        tangent[i] = (gr, rhs - (cs.phi(zf_c) - (float(gr @ zf_c[cs.cols]) - rhs)), shift)
    vals2["cone_tangent"] = tangent
    if not all_finite(vals2):
        return c
    keep = dataclasses.replace(rec)
    r2 = _solve_subproblem(sub, vals2, o, st, rec, kind, count_on)
    if r2 is None or not r2.ok:
        _restore(rec, keep)
        return c
    c2 = _evaluate_candidate(L, st, r2, vals2, o, rec)
    rho2 = c2.actual / c.predicted if c.predicted > 0 else -np.inf
    if not rho2 > c.rho:
        _restore(rec, keep)
        return c
    c2.predicted, c2.rho = c.predicted, rho2
    c2.lin = c2.lin - np.concatenate([c.g[b.rows] - c.lin[b.rows] for b in L.lin.blocks])  # J dz + g
    c2.jdz = c2.lin - st.g
    rec.predicted, rec.rho, rec.correction = c.predicted, rho2, True
    return c2


def _restore(rec, keep):
    for f in dataclasses.fields(rec):
        if f.name not in _TALLIES:  # a discarded solve still ran: its count stays
            setattr(rec, f.name, getattr(keep, f.name))


def _converged(st, c, o, rec) -> bool:
    """The convergence test of the module docstring (moves to the candidate when it is the answer)."""
    feasible_c = bool(np.all(np.isfinite(c.g)) and np.max(np.abs(c.g)) <= o["feas_tol"])
    if o["algorithm"] == "ptr":
        if not (rec.step <= o["ptr_step_tol"] and feasible_c):
            return False
        _move(st, c, o)
        rec.accepted, rec.radius_next = True, st.eta
        return True
    tol = o["eps_abs"] + o["eps_rel"] * abs(st.J)
    if c.predicted > tol:
        return False
    # A curvature model can predict little (or, from a reference outside a tangent half-space, less than
    # nothing) for a step far from a KKT point: the step's first-order KKT residual must be small too.
    if o["algorithm"] in CURVATURE_SCP and not (rec.stationarity is not None and rec.stationarity <= o["kkt_tol"]):
        return False
    cand_ok = feasible_c and c.J <= st.J + tol
    if not (cand_ok or np.max(np.abs(st.g)) <= o["feas_tol"]):
        return False
    if cand_ok:
        st.z, st.g, st.J = c.z, c.g, c.J
    rec.accepted, rec.radius_next = bool(cand_ok), st.eta
    return True


def _move(st, c, o, L=None):
    st.z, st.g, st.J = c.z, c.g, c.J
    if L is not None:
        t_lin = time.perf_counter()
        st.blocks = L.lin.jacobian_blocks(st.z)
        st.lin_s += time.perf_counter() - t_lin


def _take_multipliers(L, sub, st, c):
    """The accepted subproblem's duals become the multipliers of the next second-order model."""
    if c.duals is None:
        return
    st.y = c.duals[: L.n_dyn].copy()
    st.mu = {}
    for k, row, ucomp, coef in sub.thrust_rows():
        mu = float(c.duals[row])
        e = st.z[L.t.ix_U + k * NU: L.t.ix_U + (k + 1) * NU]
        n = float(np.linalg.norm(e))
        if mu > 0.0 and n > 0.0:
            a = np.zeros(NU)
            a[ucomp[ucomp >= 0]] = coef[ucomp >= 0]
            alpha = -float(a @ (e / n))  # the row reads -alpha e.u <= -alpha T_min
            st.mu[k] = (mu, alpha)


def _take_augmented_multipliers(L, sub, st, c, o):
    """The NLP multipliers the augmented subproblem's solution implies, and the predicted active set.

    The subproblem's stationarity holds sigma A^T (A dz + c) beside Clarabel's A^T duals, so the
    multipliers of the rows themselves are the duals plus sigma times the linearized row at the solution:
    y = y_dual + sigma (J dz + g) for the dynamics, mu = mu_dual + sigma alpha (T_min - e.u) for an active
    T_min row (max 0). A T_min row is predicted active when its mu exceeds active_tol."""
    if c.duals is None:
        return
    sig = st.sigma
    st.y = c.duals[: L.n_dyn] + (sig * c.lin if c.newton else 0.0)
    st.mu, active = {}, {}
    rev = sub.thrust_reverse_rows()
    for k, row, ucomp, coef in sub.thrust_rows():
        a = np.zeros(NU)
        a[ucomp[ucomp >= 0]] = coef[ucomp >= 0]  # the row a.u <= -alpha T_min, a = -alpha e
        alpha = float(np.linalg.norm(a))
        if alpha == 0.0:
            continue
        u = st.z[L.t.ix_U + k * NU: L.t.ix_U + (k + 1) * NU]
        mu = float(c.duals[row]) - (float(c.duals[rev[k]]) if k in rev else 0.0)
        if k in st.active and c.newton:  # Newton mode: the row's regularizer sigma (a.du)^2
            mu += sig * float(a @ (u - c.z_ref[L.t.ix_U + k * NU: L.t.ix_U + (k + 1) * NU]))
        if mu > 0.0 and np.linalg.norm(u) > 0.0:
            st.mu[k] = (mu, alpha)
        if mu > o["active_tol"]:
            active[k] = alpha
    st.active = active
    zf, cones = st.z[L.free], {}
    for i, cs in enumerate(st.cone_sites):
        if i in (c.tangent or {}):  # the tangent row's dual, plus sigma times the row
            gr, _, _ = c.tangent[i]
            mu = (float(c.duals[cs.row_tan]) - float(c.duals[cs.row_rev])
                  + sig * float(gr @ (zf[cs.cols] - c.z_ref[L.free][cs.cols])))
        else:              # the exact cone's dual: its first entry is phi's multiplier
            mu = float(c.duals[cs.row_soc])
        if mu > o["active_tol"]:
            cones[i] = mu
    st.cones = cones


def _accept_or_reject(L, sub, st, c, o) -> bool:
    # From a reference outside the convex constraints J is blind to that violation: the first solved
    # step (which restores them) is taken whatever its rho. PTR takes every solved step.
    if o["algorithm"] == "ptr":
        accept = bool(np.isfinite(c.J))
    else:
        accept = bool(np.isfinite(c.J) and st.outside) or bool(np.isfinite(c.rho) and c.rho >= o["rho0"])
    st.outside = st.outside and not accept
    if accept:
        _take_step(L, sub, st, c, o)
    return accept


def _take_step(L, sub, st, c, o):
    """The candidate becomes the reference, with the multipliers its subproblem implies."""
    _move(st, c, o, L)
    if o["algorithm"] == "second-order":
        _take_multipliers(L, sub, st, c)
    elif o["algorithm"] == "augmented":
        _take_augmented_multipliers(L, sub, st, c, o)


def _update_radius(st, c, o, rec=None):
    if o["algorithm"] == "ptr":
        return
    if c.rho < o["rho1"]:
        st.eta *= o["shrink"]
    elif c.rho >= o["rho2"]:
        st.eta = min(st.eta * o["grow"], o["eta_max"])
    elif c.newton and c.rho >= o["aug_rho_grow"] and rec is not None and rec.step >= 0.99 * rec.radius:
        # a Newton step the region cut short, and a fair model: let the next one be longer
        st.eta = min(st.eta * o["grow"], o["eta_max"])


def _update_curvature_scale(st, c, accepted, o, rec):
    """curvature_scaling "adaptive": an accepted step inside the region whose merit fell curv_over times
    (or more) what the model predicted was cut short by the model's curvature, not by the region, so the
    next model has less (theta *= curv_down, at least curv_min); a poor step (rho < rho1) gets it back
    (theta /= curv_down, at most 1). A new theta is a new model: Anderson's memory starts again."""
    before = st.theta
    if accepted and c.rho >= o["curv_over"] and rec.step is not None and rec.step < 0.99 * rec.radius:
        st.theta = max(st.theta * o["curv_down"], o["curv_min"])
    elif c.rho < o["rho1"]:
        st.theta = min(st.theta / o["curv_down"], 1.0)
    if st.theta != before and st.anderson is not None:
        st.anderson.reset()


def _accelerate(L, sub, st, c, accepted, o, rec):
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
    trial, c_a = _step_from(L, sub, st, za, o, rec)
    if c_a is None:
        return
    noise = o["noise"] * (1.0 + abs(st.J))
    if not (np.isfinite(c_a.J) and _merit(L, st, c_a.z, c_a.g) < st.J - noise):  # both under st's merit
        return
    if L.t.max_violation(c_a.z, path_only=True) > max(L.t.max_violation(st.z, path_only=True), o["feas_tol"]):
        return
    st.anderson.push(za[L.free], c_a.z[L.free])
    # the trial's model state (the augmented model's sigma, active set, cones) is the one that step used
    for f in dataclasses.fields(st):
        setattr(st, f.name, getattr(trial, f.name))
    _take_step(L, sub, st, c_a, o)
    rec.accelerated = True


def _anderson_point(L, st):
    """Anderson's point in the variable bounds (fixed entries exact), None when there is none or the
    dynamics are not finite there."""
    zf = st.anderson.extrapolate()
    if zf is None:
        return None
    za = L.project(L.full(zf))
    return za if np.all(np.isfinite(L.lin.residual(za))) else None


def _step_from(L, sub, st, za, o, rec):
    """(state at za, the candidate its subproblem gives, corrected where the model has a correction), the
    candidate None when the solve fails. Solves and times are counted in st."""
    ga = L.lin.residual(za)
    trial = dataclasses.replace(st, z=za, g=ga, blocks=L.lin.jacobian_blocks(za))
    trial.J = _merit(L, trial, za, ga)
    rec_t = IterationRecord(iteration=rec.iteration, objective=L.objective(za), radius=st.eta,
                            defect_inf=_inf_norm(ga), lambda_scale=rec.lambda_scale)
    vals = _model(L, trial, o, rec_t)
    if not all_finite(vals):
        return trial, None
    r = _solve_subproblem(sub, vals, o, trial, rec_t, "anderson", rec)
    c_a = None
    if r is not None and r.ok:
        c_a = _evaluate_candidate(L, trial, r, vals, o, rec_t)
        if o["algorithm"] in CURVATURE_SCP and c_a.rho < o["rho2"]:
            c_a = _second_order_correction(L, sub, trial, vals, c_a, o, rec_t, "anderson-correction", rec)
    st.in_clarabel, st.solves, st.lin_s = trial.in_clarabel, trial.solves, trial.lin_s
    return trial, c_a


def _penalty_safeguard(L, st, c, accept, rec, o):
    worse = accept and c.vc_inf > o["vc_tol"] and rec.defect_inf_candidate > rec.defect_inf
    st.worse_streak = st.worse_streak + 1 if worse else 0
    stuck = st.eta < o["eta_min"] and np.max(np.abs(st.g)) > o["feas_tol"]
    chose_nu = c.vc_inf > o["vc_tol"] and rec.step < 0.5 * rec.radius
    if (chose_nu or stuck or st.worse_streak >= o["worse_streak"]) and st.increases < o["lam_max_increases"]:
        st.increases, st.worse_streak = st.increases + 1, 0
        st.lam = st.lam * o["lam_increase"]
        st.J = _merit(L, st, st.z, st.g)  # the same point under the new penalty
        st.eta = max(st.eta, o["eta0"]) if stuck else st.eta


# --- the loop -------------------------------------------------------------------------------------------
def solve(transcription, guess=None, options=None) -> Solution:
    """SCP from `guess`, or, with guess=None, from every start of the study's multi-start set, keeping
    the best converged answer (stats["starts"] lists them all). Empty multi-start lists: one start."""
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
    """Solve the transcription's discrete problem by the configured SCP variant; always a Solution.

    guess: None (the straight-line guess of [guess]), a flat z, a Solution, or (X, U, s[, Y]). The guess is
    put into the variable bounds (boundary values exact) and thrust below T_min is raised to it.
    options: None (configs/scvx.toml) or a dict of overrides by flat name; a full dict from `load_options`
    or a Solution's `options` works too. The first call on a transcription builds its subproblem
    (stats["build_s"]); stats["wall_s"] is the solve alone.
    """
    o = as_options(options)
    # The dense algebra here is small (blocks, one Cholesky of the free-variable Hessian): a multithreaded
    # BLAS only adds contention, 100x slower on a loaded 2-core machine (measured), so one thread.
    with threadpool_limits(limits=1, user_api="blas"):
        return _solve_from(transcription, guess, o)


def _solve_from(transcription, guess, o) -> Solution:
    t = transcription
    L, sub, build_s = subproblem_for(t, o)
    if o["polish"] != "none":  # built once per transcription, and counted as build time, not solve time
        build_s += polisher_for(t, o).build_s
    t_start = time.perf_counter()
    vals0 = setup_values(L, o)  # Clarabel set up anew at a point of the options alone (part of the solve's
    if all_finite(vals0):         # time): a solve depends on its inputs, not on the transcription's earlier solves
        sub.fresh(vals0, conic_settings(o))
    st, guess_desc = _start(t, L, guess, o)
    history = []
    for it in range(1, o["max_iter"] + 1):
        st.iteration = it
        t_lin = time.perf_counter()
        rec = IterationRecord(iteration=it, objective=L.objective(st.z), radius=st.eta, defect_inf=_inf_norm(st.g),
                              lambda_scale=o["lam_increase"] ** st.increases)
        history.append(rec)
        vals = _model(L, st, o, rec)
        if not all_finite(vals):
            rec.solver_status, rec.radius_next = "not solved: nonfinite parameters", st.eta
            rec.linearize_ms = 1e3 * (st.lin_s + time.perf_counter() - t_lin)
            st.status = "nonfinite_linearization"
            break
        rec.linearize_ms = 1e3 * (st.lin_s + time.perf_counter() - t_lin)
        st.lin_s = 0.0
        r = _solve_subproblem(sub, vals, o, st, rec)
        if r is None or not r.ok:
            if _after_failure(st, r, o, rec):
                break
            continue
        st.failures = 0
        c = _evaluate_candidate(L, st, r, vals, o, rec)
        if o["algorithm"] in CURVATURE_SCP and c.rho < o["rho2"]:
            c = _second_order_correction(L, sub, st, vals, c, o, rec)
        if _converged(st, c, o, rec):
            st.status = "converged"
            if o["polish"] != "none":  # the SCP's answer stands unless the polish certifies a better one
                _polish(t, L, st, o, rec, move=False)
            break
        accept = _accept_or_reject(L, sub, st, c, o)
        _update_radius(st, c, o, rec)
        if o["curvature_scaling"] != "none":
            _update_curvature_scale(st, c, accept, o, rec)
        lam_before = st.increases
        _penalty_safeguard(L, st, c, accept, rec, o)
        if st.anderson is not None:
            _accelerate(L, sub, st, c, accept and st.increases == lam_before, o, rec)
        rec.accepted, rec.radius_next = accept, st.eta
        rec.lambda_scale = o["lam_increase"] ** st.increases
        if accept and o["polish"] != "none" and _polish_due(st, rec, o) and _polish(t, L, st, o, rec):
            st.status = "converged"
            break
        if st.eta < o["eta_min"]:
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
    if st.iteration < st.polish_next:
        return False
    return pred is not None and np.isfinite(pred) and pred <= o["polish_trigger"] * (1.0 + abs(st.J))


def _polish(t, L, st, o, rec, move: bool = True) -> bool:
    """Try the Newton polish at the reference; on success the polished point becomes the answer. move:
    a failed polish may hand the SCP a better reference (`_polish_progress`); not once the SCP has
    converged, where that point would be returned as an answer nothing certified."""
    r = polisher_for(t, o).polish(st.z, L.free, L.scale, o)
    st.polish_tries += 1
    st.polish_s += r.wall_s
    st.polish_last = r.summary()
    rec.polish = r.status
    if not r.success:
        st.polish_gap = min(max(1, 2 * st.polish_gap), o["polish_max_gap"])
        st.polish_next = st.iteration + st.polish_gap
        if move:
            _polish_progress(L, st, r, o, rec)
    st.polish_log.append([st.iteration, rec.polish, r.iterations, round(r.wall_s, 4)])
    if not r.success:
        return False
    st.z, st.g = r.z, L.lin.residual(r.z)
    st.J = _merit(L, st, st.z, st.g)
    st.polished = True
    return True


def _polish_progress(L, st, r, o, rec):
    """A failed polish may still have gone downhill on the active rows' manifold (out of a saddle's
    neighbourhood, along a valley): its best point becomes the reference when the SCP's merit is lower
    there, every path row holding (the dynamics hold there to feas_tol, restored)."""
    if r.z_better is None:
        return
    g = L.lin.residual(r.z_better)
    J = _merit(L, st, r.z_better, g)
    if not (np.isfinite(J) and J < st.J - o["noise"] * (1.0 + abs(st.J))):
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
    backend = sub.backend
    parts = t.unpack(st.z)
    defect = _inf_norm(st.g)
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
             "t_final": float(parts["s"]), "backend": backend, "algorithm": o["algorithm"],
             "penalty_increases": st.increases, "lambda_final": o["lam"] * o["lam_increase"] ** st.increases}
    if o["polish"] != "none":
        stats.update(polished=st.polished, polish_tries=st.polish_tries, polish_s=st.polish_s, polish=st.polish_last,
                     polish_log=st.polish_log)
    return Solution(method=t.method.id, solver="scvx", objective_name=t.objective_name, status=st.status,
                    success=st.status == "converged", X=parts["X"], U=parts["U"], s=parts["s"], Y=parts["Y"],
                    objective=f, stats=stats, history=rows, options=dict(o), transcription=t.describe(),
                    guess=guess_desc)


class ScvxSolver:
    """The SCvx family behind the `ocp.solver.Solver` interface; `pinned` holds the options (flat names)
    this entry fixes over configs/scvx.toml, its [algorithm] variant among them (nothing pinned: the
    file's default). `warm` changes nothing: the trust region (or PTR's proximal term) already keeps a
    start from a near-minimizer local."""

    def __init__(self, name: str = "scvx", label: str = "SCvx", pinned: dict | None = None):
        self.name, self.label = name, label
        self.pinned = dict(pinned or {})

    def load_options(self, path: str | None = None, **overrides) -> dict:
        from .options import load_options

        for k, v in self.pinned.items():
            overrides.setdefault(k, v)
        return load_options(path or "scvx.toml", **overrides)

    def solve(self, transcription, guess=None, options=None, warm: bool = False) -> Solution:
        return solve(transcription, guess=guess, options=options if options is not None else self.load_options())


# The first-order SCvx of the paper's setup, the baseline every other entry departs from: each entry pins
# every option its recipe depends on, so a change of the file's defaults changes only the "scvx" entry
# (the default) and never what a named variant computes (or its stored results' fingerprints).
FIRST_ORDER = {"algorithm": "scvx", "acceleration": "none", "curvature_scaling": "none", "polish": "none",
               "max_iter": 1500}
# How the subproblem is written and solved, as every named variant was measured: the lifted form on
# Clarabel with CasADi's virtual machine. Pinned with each recipe, so a faster default subproblem changes
# the "scvx" entry alone; FIRST_ORDER itself stays the algorithm's overrides (tests add them to any options).
SUBPROBLEM_AS_MEASURED = {"conic_solver": "clarabel", "condense": False, "dense_blocks": False, "compiled": False}


def _pinned(**recipe) -> dict:
    return {**FIRST_ORDER, **SUBPROBLEM_AS_MEASURED, **recipe}


SCVX = ScvxSolver()  # configs/scvx.toml as it stands: the default SCP (README, "Default")
SCVX_FIRST_ORDER = ScvxSolver("scvx-fo", "SCvx (first order)", _pinned())
SCVX_SECOND_ORDER = ScvxSolver("scvx-so", "SCvx (2nd order)", _pinned(algorithm="second-order"))
SCVX_AUGMENTED = ScvxSolver("scvx-aug", "SCvx (augmented)", _pinned(algorithm="augmented"))
SCVX_AA = ScvxSolver("scvx-aa", "SCvx (Anderson)", _pinned(acceleration="anderson"))
SCVX_SECOND_ORDER_AA = ScvxSolver("scvx-so-aa", "SCvx (2nd order, Anderson)",
                                  _pinned(algorithm="second-order", acceleration="anderson"))
SCVX_POLISH = ScvxSolver("scvx-polish", "SCvx (Newton polish)", _pinned(polish="newton"))
SCVX_SECOND_ORDER_AA_POLISH = ScvxSolver("scvx-so-aa-polish", "SCvx (2nd order, Anderson, Newton polish)",
                                         _pinned(algorithm="second-order", acceleration="anderson", polish="newton"))
# The second-order model with its curvature scale adapted (configs/scvx.toml, curvature_scaling), Anderson
# and the polish; capped at 300 iterations, the bar for a converged start (1,500 is first-order
# SCvx's: its gl3 max-fuel starts need about 600). The same recipe as the file's default now, kept under
# its own name for the results computed under it.
SCVX_SECOND_ORDER_AA_POLISH_CS = ScvxSolver(
    "scvx-so-aa-polish-cs", "SCvx (2nd order, curvature scale, Anderson, Newton polish)",
    _pinned(algorithm="second-order", acceleration="anderson", polish="newton", curvature_scaling="adaptive",
            max_iter=300))
PTR = ScvxSolver("ptr", "PTR", _pinned(algorithm="ptr"))
