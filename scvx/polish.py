"""Newton polish: the SCP's endgame, Newton's method on the KKT conditions of the transcription's own NLP
at the active set an SCP iterate identifies.

Why. Where the reduced Hessian of the Lagrangian is nearly singular (max-fuel: smallest eigenvalue
4.2e-5 on the null space of the active rows at Ipopt's rk4 answer, see README), a convex model that
keeps the cones exact cannot hold the curvature that makes the answer a minimizer, and the SCP crawls
along the valley at a linear rate. The active set, however, is found early: the crawl is along the
manifold of the active rows. On that manifold the KKT conditions are a square nonlinear system, and
Newton's method on it converges quadratically, as an SQP method's does once its active set settles
(the EQP phase of active-set SQP; OSQP's "solution polishing" is the same idea for a QP).

The system. With A the predicted-active rows of g (every dynamics row, and the path rows within
act_tol of a bound, relative to max(1, |bound|)), B the free variables within act_tol of a bound
(fixed there), F the other free variables and b_A the bounds of the active rows:

    grad_F f(z) + J_AF(z)^T y = 0,    g_A(z) - b_A = 0

Newton's method on the manifold g_A = b_A (`NewtonPolish._newton`): each step solves the KKT system
with the exact Hessian of f + y^T g_A (CasADi), regularized where the inertia-free curvature test
(Chiang & Zavala 2016) says it is not positive definite on the rows' null space; a direction of negative
curvature, where the unregularized step has one, is tried first (the way out of a saddle). Each trial
point is put back on the manifold by minimum-norm Gauss-Newton corrections, so the line search's merit
is the objective itself. The polish succeeds only at a point that is a strict local minimizer of the
NLP to tolerance, checked, not assumed:

* stationarity ||scale * grad_F L||_inf <= stat_tol, the active rows to 1e-2 feas_tol;
* every row and bound outside A holds to feas_tol (a violated one joins A);
* every active inequality's multiplier has the sign of a minimizer, to mult_tol in the units of its
  row's scaled gradient (a wrong one leaves A); after a change Newton starts again from the SCP's
  iterate, at most max_changes times;
* the second-order condition: H + rho A^T A has a Cholesky factor for some rho <= 1e8 (scaled, unit
  rows), which proves the Hessian positive definite on the null space of the active rows' Jacobian
  (Finsler), so the point is not a saddle or a maximizer.

Anything else (no convergence within max_iter Newton iterations, SHORT_STEPS short steps in a row, a
failed restoration, a singular system) is a failed polish: the SCP goes on, from the polish's lowest
point when that holds every path row and the SCP's merit is lower there (`z_better`), else from its own
iterate. Nothing here calls Ipopt: the NLP's functions are the transcription's, the one definition every
family shares.
"""
from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ocp.compiled import Buffered, compiled_all
from ocp.problem import NX

from .kkt_system import KKTPattern, nonzeros, sparsity_pattern

# the Finsler weights tried for the second-order test (scaled variables, unit-norm rows)
FINSLER_RHO = (1e2, 1e4, 1e6, 1e8)
# backtracking: the step fractions tried before a direction is given up
BACKTRACK = tuple(0.5 ** i for i in range(6))
# Newton's basin: in it the steps are full (or nearly), so SHORT_STEPS steps in a row of at most
# SHORT_STEP end the polish early; the SCP is still far from the answer, and the try should cost little
SHORT_STEPS, SHORT_STEP = 3, 0.25
# restoration: Gauss-Newton corrections onto the active rows, to this fraction of feas_tol (cheap: the
# defects of a trial point are second order in its step)
RESTORE_ITER, RESTORE_TOL = 12, 1e-2
# the inertia-free curvature test of the Newton step (`NewtonPolish._curved_step`): its threshold (scaled
# units) and the regularization's range and factors (Ipopt's: first 1e-4, then x8 up, /3 down)
CURVATURE_MIN = 1e-10
DELTA_MIN, DELTA_MAX, DELTA_GROW, DELTA_DROP = 1e-4, 1e6, 8.0, 3.0
# the longest step along a direction of negative curvature (scaled inf-norm)
NEG_STEP = 0.5
# the fewest lifted unknowns per interval for which the KKT matrices are factored with the stages condensed
# out: rk4-size matrices after it, for a batched inverse of the blocks and their couplings before. Every
# lifted scheme condenses (TR-BDF2 lifts NX per interval, GL2 2 NX, Lobatto IIIA and GL3 3 NX). Measured by
# docs/notes/2026-12-22-polish-condensed.py (same iterates either way), the polish on min-fuel from the
# default guess took 0.64 -> 0.34 s on gl3, 1.00 -> 0.53 s on Lobatto IIIA, 0.26 -> 0.17 s on gl2 and
# 0.51 -> 0.45 s on TR-BDF2 (2.04 -> 1.59 s on max-fuel). TR-BDF2 had been left out at 2 NX while condensing
# it was slower (0.53 -> 0.61 s, before the blocks' inverse was formed once per factorization).
CONDENSE_MIN_STAGES = NX


@dataclass
class PolishResult:
    success: bool
    status: str                   # "kkt_point" or why it failed
    z: np.ndarray | None          # the polished point (None on failure)
    iterations: int = 0           # Newton iterations over all active sets
    active_rows: int = 0          # active path rows (dynamics rows not counted)
    active_bounds: int = 0
    changes: int = 0              # active-set changes
    stationarity: float = float("nan")   # ||scale * grad_F L||_inf at the end
    feasibility: float = float("nan")    # ||g_A - b_A||_inf at the end
    finsler_rho: float | None = None     # the weight that proved the second-order condition
    wall_s: float = 0.0
    y: np.ndarray | None = field(default=None, repr=False)  # multipliers of all rows of g (0 off A)
    trace: list = field(default_factory=list, repr=False)   # per Newton iteration: stationarity, feasibility,
                                                            # step fraction, regularization delta
    events: list = field(default_factory=list)              # the active-set changes, in words
    z_better: np.ndarray | None = field(default=None, repr=False)  # failed polish: the lowest-objective
                                                            # Newton point that holds every path row

    def summary(self) -> dict:
        return {k: getattr(self, k) for k in ("success", "status", "iterations", "active_rows", "active_bounds",
                                              "changes", "stationarity", "feasibility", "finsler_rho", "wall_s",
                                              "events")}


class NewtonPolish:
    """The NLP's KKT functions of one transcription, built once (`polisher_for` caches them)."""

    def __init__(self, transcription, compiled: bool = False, condense: bool = True):
        t = transcription
        self.t = weakref.proxy(t)  # weakly: this polisher is cached on the transcription (`polisher_for`)
        z = t.z
        y = ca.SX.sym("y", t.g.shape[0])
        jac, hess = ca.jacobian(t.g, z), ca.hessian(t.f + ca.dot(y, t.g), z)[0]
        self.jrow, self.jcol = sparsity_pattern(jac)
        self.hrow, self.hcol = sparsity_pattern(hess)
        funs = [ca.Function("polish_parts", [z], [t.g, nonzeros(jac), ca.gradient(t.f, z), t.f]),
                ca.Function("polish_hess", [z, y], [nonzeros(hess)]),
                ca.Function("polish_g", [z], [t.g]), ca.Function("polish_f", [z], [t.f])]
        if compiled:  # the same functions as generated C (ocp.compiled), built once per expression
            funs = compiled_all(funs)
        self.compiled = compiled
        self._parts, self._hess, self._g, self._f = (Buffered(fn) for fn in funs)
        self.n_dyn, self.n_g, self.n_z = t.n_dyn, t.g.shape[0], t.z.shape[0]
        self._pattern = None  # (key, KKTPattern) of the last active set
        # a lifted scheme's stages, interval by interval: the KKT matrices are factored with them condensed
        # out (scvx/kkt_condense.py), the same system at an explicit scheme's size
        self.stages = _stage_blocks(t) if condense else None

    def parts(self, z):
        """(g, the Jacobian's nonzeros, grad f, f) at z."""
        g, jn, gf, f = self._parts(z)
        return g, jn, gf, float(f[0])

    def hess_nz(self, z, y):
        """The nonzeros of the Hessian of f + y^T g at z (y: one multiplier per row of g)."""
        return self._hess(z, y)[0]

    def g(self, z):
        return self._g(z)[0]

    def f(self, z) -> float:
        return float(self._f(z)[0][0])

    def jt_dot(self, jn, y):
        """J^T y over all of z, from the Jacobian's nonzeros (y: one entry per row of g)."""
        return np.bincount(self.jcol, weights=jn * y[self.jrow], minlength=self.n_z)

    def row_norms(self, jn, F, scale):
        """||J_i,F * scale_F||_2 of every row i of g, from the Jacobian's nonzeros."""
        inF = np.zeros(self.n_z, bool)
        inF[F] = True
        sel = inF[self.jcol]
        w = (jn[sel] * scale[self.jcol[sel]]) ** 2
        return np.sqrt(np.bincount(self.jrow[sel], weights=w, minlength=self.n_g))

    def pattern(self, rows, F, scale) -> KKTPattern:
        """The active set's KKTPattern; the last one is kept, for the second-order test after Newton on the
        same set and for the next try when the SCP's iterate identifies the same set again."""
        key = (rows.tobytes(), F.tobytes(), scale[F].tobytes())
        if self._pattern is None or self._pattern[0] != key:
            self._pattern = (key, KKTPattern(self.jrow, self.jcol, self.hrow, self.hcol, rows, F, self.n_g,
                                             self.n_z, 1.0 / scale[F] ** 2, self.stages))
        return self._pattern[1]

    # --- the active set ------------------------------------------------------------------------------
    def identify(self, z, g, free, act_tol):
        """(active rows, their bounds, active free variables, their bounds) at z, by distance to a bound."""
        t = self.t
        rows, b = list(range(self.n_dyn)), [0.0] * self.n_dyn
        for i in range(self.n_dyn, self.n_g):
            lo, hi = t.lbg[i], t.ubg[i]
            if np.isfinite(hi) and g[i] >= hi - act_tol * max(1.0, abs(hi)):
                rows.append(i), b.append(hi)
            elif np.isfinite(lo) and g[i] <= lo + act_tol * max(1.0, abs(lo)):
                rows.append(i), b.append(lo)
        zb = z[free]
        lo, hi = t.lbz[free], t.ubz[free]
        with np.errstate(invalid="ignore"):  # infinite bounds
            at_lo = np.isfinite(lo) & (zb <= lo + act_tol * np.maximum(1.0, np.abs(lo)))
            at_hi = np.isfinite(hi) & (zb >= hi - act_tol * np.maximum(1.0, np.abs(hi)))
        bnd = free[at_lo | at_hi]
        bval = np.where(at_lo, lo, hi)[at_lo | at_hi]
        return np.array(rows, np.int64), np.array(b), bnd, bval

    # --- Newton on one active set ---------------------------------------------------------------------
    def _restore(self, z, S, rows, b, F, o, chord=None):
        """z moved onto g_A = b_A by minimum-norm (scaled) Gauss-Newton corrections, or None. With chord
        (the rows factor of a nearby point) the corrections reuse its factor: the trial points of a line
        search lie within a step of it, and their defects are second order in that step."""
        prev = np.inf
        for _ in range(RESTORE_ITER):
            c = self.g(z)[rows] - b
            if not np.all(np.isfinite(c)):
                return None
            err = float(np.max(np.abs(c))) if c.size else 0.0
            if err <= RESTORE_TOL * o.feas_tol:
                return z
            if err >= prev:
                return None
            prev = err
            lu = chord
            if lu is None:
                lu = S.rows(self.parts(z)[1])
                if lu is None:
                    return None
            z = z.copy()
            z[F] += lu.solve(np.concatenate([np.zeros(F.size), -c]))[:F.size]
        return None

    def _newton(self, z, rows, b, F, scale, o, trace):
        """Newton's method on the manifold g_A = b_A: (z, y, iterations, converged, reason).

        Each step solves the KKT system of the equality-constrained problem at z (exact Hessian of the
        Lagrangian at the current multipliers), and the trial point z + a d is put back on the manifold
        by `_restore`, so the merit is the objective itself. Where the Hessian is not positive definite on
        the active rows' null space the step is regularized (`_curved_step`), so it is always a descent
        direction and a saddle repels the iterates instead of attracting them. The rows factor of each
        iterate serves its multipliers and, as the chord, its line search.
        Appends [stationarity, feasibility, step fraction, delta] of each iterate to trace (delta -1: the
        step went along negative curvature)."""
        S = self.pattern(rows, F, scale)
        z = self._restore(z, S, rows, b, F, o)
        if z is None:
            return None, None, 0, False, "restoration_failed"
        m, nF = rows.size, F.size
        g, jn, gf, f = self.parts(z)
        chord = S.rows(jn)
        if chord is None:
            return None, None, 0, False, "dependent_rows"
        y = self._least_squares_multipliers(chord, gf, F, m)
        delta = 0.0
        ya = np.zeros(self.n_g)
        for its in range(1, o.polish_max_iter + 1):
            ya[:] = 0.0
            ya[rows] = y
            grad = gf + self.jt_dot(jn, ya)
            stat = float(np.max(np.abs(scale[F] * grad[F]))) if nF else 0.0
            feas = float(np.max(np.abs(g[rows] - b))) if m else 0.0
            trace.append([stat, feas, None])
            if stat <= o.polish_stat_tol:
                return z, y, its - 1, True, ""
            hn = self.hess_nz(z, ya)
            rhs = -np.concatenate([gf[F], g[rows] - b])
            step = self._curved_step(S, hn, jn, rhs, scale[F], delta)
            if step is None:
                return z, y, its, False, "singular_kkt"
            d, y_new, delta, neg = step
            trace[-1].append(delta)
            noise = o.noise * (1.0 + abs(f))
            if neg is not None:
                zt, ft = self._negative_curvature_step(z, f, neg, S, hn, gf, rows, b, F, scale, o, chord, noise)
                if zt is not None:  # away from a saddle: new multipliers at the new point
                    trace[-1][2], trace[-1][3] = 1.0, -1.0
                    z, f = zt, ft
                    g, jn, gf, _ = self.parts(z)
                    chord = S.rows(jn)
                    if chord is None:
                        return z, None, its, False, "dependent_rows"
                    y = self._least_squares_multipliers(chord, gf, F, m)
                    continue
            slope = float(gf[F] @ d)
            if slope > noise:  # only round-off can do this to a step that passed the curvature test
                return z, y, its, False, "not_descent"
            found = self._line_search(z, d, S, rows, b, F, o, chord,
                                      lambda a: f + 1e-4 * a * min(slope, 0.0) + noise)
            if found is None:
                return z, y, its, False, "no_descent"
            a, zt, ft = found
            trace[-1][2] = a
            if its >= SHORT_STEPS and all(row[2] is not None and row[2] <= SHORT_STEP for row in trace[-SHORT_STEPS:]):
                return z, y, its, False, "short_steps"
            z, f = zt, ft
            g, jn, gf, _ = self.parts(z)
            chord = S.rows(jn)
            if chord is None:
                return z, None, its, False, "dependent_rows"
            y = y_new if a == 1.0 else self._least_squares_multipliers(chord, gf, F, m)
        return z, y, o.polish_max_iter, False, "max_iterations"

    @staticmethod
    def _curved_step(S, hn, jn, rhs, D, delta_prev):
        """(d, y, delta, neg): the KKT step with H + delta diag(1/D^2), delta the smallest of 0 and
        delta_prev / DELTA_DROP * DELTA_GROW^j that passes the inertia-free curvature test
        d^T (H + delta/D^2) d >= CURVATURE_MIN ||d / D||^2 (Chiang & Zavala 2016): where the Hessian is not
        positive definite on the active rows' null space the step is that of a convexified model, a
        descent direction for the objective on the manifold, and delta shrinks again as it becomes
        definite, so near a strict minimizer the step is Newton's. neg: the unregularized step where it has
        negative curvature (else None). None: no delta up to DELTA_MAX works. S: the active set's
        `KKTPattern`, hn and jn the Hessian's and Jacobian's nonzeros."""
        nF = S.nF
        neg = None
        deltas = [0.0] if delta_prev / DELTA_DROP < DELTA_MIN else []
        d0 = max(DELTA_MIN, delta_prev / DELTA_DROP)
        while d0 <= DELTA_MAX:
            deltas.append(d0)
            d0 *= DELTA_GROW
        for delta in deltas:
            lu = S.newton(hn, jn, delta)
            if lu is None:
                continue
            sol = lu.solve(rhs)
            if not np.all(np.isfinite(sol)):
                continue
            d = sol[:nF]
            dd = CURVATURE_MIN * float(np.sum((d / D) ** 2))
            curv = S.quad(hn, d)
            if delta == 0.0 and curv < -dd:
                neg = d
            if curv + delta * float(np.sum(S.W * d * d)) >= dd:
                return d, sol[nF:], delta, neg
        return None

    def _negative_curvature_step(self, z, f, d, S, hn, gf, rows, b, F, scale, o, chord, noise):
        """(z, f) after a step along d, a direction of negative curvature on the manifold (the unregularized
        Newton step where it failed the curvature test), signed downhill and at most NEG_STEP long (scaled):
        accepted where the objective falls by a fraction of what its quadratic model along d predicts;
        (None, None) otherwise. Near a saddle the gradient is small and the regularized step with it, so
        this is the step that leaves."""
        slope = float(gf[F] @ d)
        if slope > 0.0:
            d, slope = -d, -slope
        size = float(np.max(np.abs(d / scale[F])))
        if size > NEG_STEP:
            d, slope = d * (NEG_STEP / size), slope * (NEG_STEP / size)
        curv = S.quad(hn, d)
        found = self._line_search(z, d, S, rows, b, F, o, chord,
                                  lambda a: f + 1e-4 * (a * slope + 0.5 * a * a * curv) - noise)
        return (None, None) if found is None else found[1:]

    def _line_search(self, z, d, S, rows, b, F, o, chord, bound):
        """(a, z_a, f(z_a)) for the first fraction a of BACKTRACK whose trial point z + a d, restored onto
        the active rows, has an objective at most bound(a); None when none has. Where the chord does not
        converge the step is too long for the rows' linearization, and a shorter one is tried."""
        for a in BACKTRACK:
            zt = z.copy()
            zt[F] += a * d
            zt = self._restore(zt, S, rows, b, F, o, chord)
            if zt is None:
                continue
            ft = self.f(zt)
            if np.isfinite(ft) and ft <= bound(a):
                return a, zt, ft
        return None

    @staticmethod
    def _least_squares_multipliers(lu, gf, F, m):
        """y minimizing ||scale * (grad f + J_A^T y)||_2 over the free columns F, lu the rows factor: the
        multiplier part of [[D^-2, J^T], [J, 0]] [w; y] = [-grad f; 0]."""
        return lu.solve(np.concatenate([-gf[F], np.zeros(m)]))[F.size:]

    def _second_order(self, z, ya, rows, F, scale, jn):
        """The smallest Finsler weight that proves H positive definite on null(J_AF), or None (ya: the
        multipliers of every row of g, jn: the constraint Jacobian's nonzeros at z)."""
        D = scale[F]
        S = self.pattern(rows, F, scale)
        H = S.hess_dense(self.hess_nz(z, ya)) * np.outer(D, D)
        A = S.jac_dense(jn) * D
        nrm = np.linalg.norm(A, axis=1)
        A = A[nrm > 0] / nrm[nrm > 0, None]
        G = A.T @ A
        for rho in FINSLER_RHO:
            try:
                sla.cholesky(H + rho * G, lower=True, check_finite=False)
                return rho
            except sla.LinAlgError:
                continue
        return None

    # --- the polish ---------------------------------------------------------------------------------
    def polish(self, z, free, scale, o) -> PolishResult:
        """Polish z (a full vector, boundary values exact) with the SCvx options o (its polish_* keys,
        feas_tol and noise); free: the free entries of z, scale: their typical magnitudes."""
        t0 = time.perf_counter()
        t = self.t
        z0 = np.asarray(z, float).copy()
        g, _, gf, _ = self.parts(z0)
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(gf))):
            return PolishResult(False, "nonfinite", None, wall_s=time.perf_counter() - t0)
        rows, b, bnd, bval = self.identify(z0, g, free, o.polish_act_tol)
        its_total, changes, trace, events = 0, 0, [], []
        f_better, z_better = self.f(z0), None
        while True:  # each active set starts from the SCP's iterate, which holds every convex row
            z = z0.copy()
            z[bnd] = bval
            F = np.setdiff1d(free, bnd)
            zn, y, its, ok, why = self._newton(z, rows, b, F, scale, o, trace)
            its_total += its
            if zn is not None and np.all(np.isfinite(zn)) and t.max_violation(zn, path_only=True) <= o.feas_tol:
                fz = self.f(zn)
                if fz < f_better:
                    f_better, z_better = fz, zn
            res = PolishResult(False, why, None, its_total, rows.size - self.n_dyn, bnd.size, changes, trace=trace, events=events)
            if not ok:
                break
            z = zn
            g, jn, gf, _ = self.parts(z)
            ya = np.zeros(self.n_g)
            ya[rows] = y
            grad = gf + self.jt_dot(jn, ya)
            res.stationarity = float(np.max(np.abs(scale[F] * grad[F]))) if F.size else 0.0
            res.feasibility = float(np.max(np.abs(g[rows] - b))) if rows.size else 0.0
            # the multipliers' signs, each in the units of its row's scaled gradient
            w = self.row_norms(jn, F, scale)
            wrong = []
            for j in range(self.n_dyn, rows.size):
                i = rows[j]
                sgn = 1.0 if b[j] == t.ubg[i] else -1.0  # g <= ub: y >= 0; g >= lb: y <= 0
                if sgn * y[j] * w[i] < -o.polish_mult_tol:
                    wrong.append(j)
            nb = -grad[bnd] * scale[bnd] * np.where(bval == t.lbz[bnd], -1.0, 1.0)  # >= 0 at a minimizer
            wrong_b = np.nonzero(nb < -o.polish_mult_tol)[0]
            # rows and bounds outside the active set must hold
            in_set = set(rows.tolist())
            viol_rows = [i for i in range(self.n_dyn, self.n_g) if i not in in_set
                         and (g[i] > t.ubg[i] + o.feas_tol or g[i] < t.lbg[i] - o.feas_tol)]
            viol_b = F[(z[F] < t.lbz[F] - o.feas_tol) | (z[F] > t.ubz[F] + o.feas_tol)]
            if not (wrong or wrong_b.size or viol_rows or viol_b.size):
                rho = self._second_order(z, ya, rows, F, scale, jn)
                if rho is None:
                    res.status = "not_a_minimizer"
                    break
                res.success, res.status, res.z, res.finsler_rho, res.y = True, "kkt_point", z, rho, ya
                break
            changes += 1
            res.changes = changes
            events.append(f"{len(wrong)} rows and {wrong_b.size} bounds left (multiplier sign), "
                          f"{len(viol_rows)} rows and {viol_b.size} bounds joined (violated)")
            if changes > o.polish_max_changes:
                res.status = "active_set_changes"
                break
            keep = np.setdiff1d(np.arange(rows.size), wrong)
            rows, b = rows[keep], b[keep]
            for i in viol_rows:
                hi = g[i] > t.ubg[i]
                rows, b = np.append(rows, i), np.append(b, t.ubg[i] if hi else t.lbg[i])
            kb = np.setdiff1d(np.arange(bnd.size), wrong_b)
            bnd, bval = bnd[kb], bval[kb]
            for i in viol_b:
                bnd, bval = np.append(bnd, i), np.append(bval, t.lbz[i] if z[i] < t.lbz[i] else t.ubz[i])
        if not res.success:
            res.z_better = z_better
        res.wall_s = time.perf_counter() - t0
        return res


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _stage_blocks(t) -> list | None:
    """Per interval of a lifted scheme, (its stage vectors' z indices, its stage equations' rows): the
    leading rows of the interval's block, one per stage unknown (the last NX rows are its defect). None
    when the scheme lifts fewer than CONDENSE_MIN_STAGES unknowns per interval."""
    lift = list(t.lift_per_interval)
    if min(lift, default=0) < CONDENSE_MIN_STAGES:
        return None
    out, off = [], t.ix_Y
    for k, sl in enumerate(t.dyn_slices):
        n = lift[k]
        if n == 0 or sl.stop - sl.start != n + NX:
            return None
        out.append((np.arange(off, off + n), np.arange(sl.start, sl.start + n)))
        off += n
    return out


def polisher_for(transcription, options: dict | None = None) -> NewtonPolish:
    """The transcription's NewtonPolish, built on first use (its Hessian is generated once; `build_s` says
    how long that took, so every solve on the transcription reports the same build time). With
    options.compiled its functions run as generated C (`ocp.compiled`), a polisher of its own."""
    variant = bool(options is not None and options.compiled)
    per = _CACHE.setdefault(transcription, {})
    if variant not in per:
        t0 = time.perf_counter()
        pol = NewtonPolish(transcription, compiled=variant)
        pol.build_s = time.perf_counter() - t0
        per[variant] = pol
    return per[variant]
