"""A control sequence through a transcription's own discrete map (the scheme's map, not the flow).

`through_map` propagates the controls interval by interval, solving that interval's dynamics rows (defect
plus stage equations) for node k+1 and the interval's lifted vector by Newton's method. Earlier nodes are
known by then, so multistep (BDF) rows need nothing special. The input checks here are shared with the
open-loop replay in `compare.judge.replay`.

The Newton knobs are arguments; the study passes `map_newton_tol` and `map_newton_max_iter` of
configs/study.toml [validation] (where their reasons are), and these defaults equal them.
"""
from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .model import vector_field_np
from .problem import NU, NX, Problem

NEWTON_TOL = 1e-12
NEWTON_MAX_ITER = 50
_TOL_MAX = 1e-6


class ReplayError(RuntimeError):
    """A replay could not be completed (integrator failure, Newton did not converge)."""


# --- input checks -----------------------------------------------------------------------------------
def check_controls(U, K: int) -> np.ndarray:
    U = np.asarray(U, float)
    if U.shape != (K, NU):
        raise ValueError(f"U must have shape ({K}, {NU}) (N-1 intervals x 3 thrust components), got {U.shape}")
    if not np.all(np.isfinite(U)):
        raise ValueError("U must be finite (no NaN or inf entries)")
    return U


def check_dilation(s) -> float:
    try:
        s = float(s)
    except (TypeError, ValueError):
        raise ValueError(f"s must be a finite number in (0, inf), got {s!r}") from None
    if not (math.isfinite(s) and s > 0.0):
        raise ValueError(f"s must be a finite number in (0, inf), got {s!r}")
    return s


def check_tol(name: str, v, hi: float = _TOL_MAX) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in (0, {hi:g}], got {v!r}") from None
    if not (math.isfinite(v) and 0.0 < v <= hi):
        raise ValueError(f"{name} must be in (0, {hi:g}], got {v!r}")
    return v


def check_state(x0, problem: Problem) -> np.ndarray:
    x0 = np.array(problem.x_init if x0 is None else x0, dtype=float)
    if x0.shape != (NX,):
        raise ValueError(f"x0 must have shape ({NX},), got {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ValueError("x0 must be finite (no NaN or inf entries)")
    return x0


# --- through the scheme's own discrete map -------------------------------------------------------------
@dataclass
class MapReplay:
    X_nodes: np.ndarray            # N x 14
    Y: np.ndarray                  # lifted vector, laid out as the transcription lays it out
    newton_iterations: np.ndarray  # per interval
    max_residual: float            # largest final infinity-norm residual over the intervals
    residuals: np.ndarray          # final infinity-norm residual per interval
    converged: bool = True
    failed_interval: int | None = None
    method: str = ""
    wall_s: float = 0.0


# Per-transcription Newton functions, owned here (not hung on the Transcription); gone with it.
_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def interval_functions(tr):
    """Per-interval CasADi Functions z -> (rows of interval k, their Jacobian in the interval's unknowns),
    built once per transcription."""
    cache = _CACHE.get(tr)
    if cache is not None:
        return cache
    g_dyn = tr.g[: tr.n_dyn]
    offs = np.concatenate([[0], np.cumsum(tr.lift_per_interval)]).astype(int)
    funcs, unknowns = [], []
    for k in range(tr.K):
        idx = list(range(tr.ix_X + (k + 1) * NX, tr.ix_X + (k + 2) * NX))
        idx += list(range(tr.ix_Y + offs[k], tr.ix_Y + offs[k + 1]))
        rows = g_dyn[tr.dyn_slices[k]]
        if rows.shape[0] != len(idx):
            raise ReplayError(f"interval {k}: {rows.shape[0]} dynamics rows for {len(idx)} unknowns")
        w = tr.z[idx]
        funcs.append(ca.Function(f"replay_{k}", [tr.z], [rows, ca.jacobian(rows, w)]))
        unknowns.append(np.array(idx))
    cache = {"functions": funcs, "unknowns": unknowns, "lift_offsets": offs}
    _CACHE[tr] = cache
    return cache


def _rk4_guess(problem, x, u, s, h):
    f = lambda y: s * vector_field_np(y, u, problem)  # noqa: E731
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def through_map(transcription, U, s, x0=None, tol: float = NEWTON_TOL, max_newton: int = NEWTON_MAX_ITER,
                strict: bool = True) -> MapReplay:
    """Propagate U through the transcription's own map by Newton's method on each interval's rows.

    The initial guess is an RK4 step for node k+1, stages between x_k and it (`stage_guess`). If Newton
    fails on an interval, a ReplayError is raised; with strict=False a MapReplay with converged=False,
    the failed interval and its residual is returned instead, nodes after it left NaN (flagged).
    """
    tr = transcription
    p = tr.problem
    U = check_controls(U, tr.K)
    s = check_dilation(s)
    tol = check_tol("tol", tol)
    if isinstance(max_newton, bool) or not isinstance(max_newton, (int, np.integer)) or max_newton < 1:
        raise ValueError(f"max_newton must be an integer in [1, inf), got {max_newton!r}")
    x0 = check_state(x0, p)
    t0 = time.perf_counter()
    cache = interval_functions(tr)
    X = np.full((tr.N, NX), np.nan)
    X[0] = x0
    X_guess = np.repeat(x0[None, :], tr.N, axis=0)  # finite placeholders for the unknown nodes
    z = tr.pack(X_guess, U, s)
    iters = np.zeros(tr.K, dtype=int)
    res = np.full(tr.K, np.nan)
    offs = cache["lift_offsets"]
    for k in range(tr.K):
        F, idx = cache["functions"][k], cache["unknowns"][k]
        xk = z[tr.ix_X + k * NX: tr.ix_X + (k + 1) * NX]
        x1 = _rk4_guess(p, xk, U[k], s, p.h)
        if not np.all(np.isfinite(x1)):
            x1 = xk.copy()
        X_guess[k + 1] = x1
        z[idx[:NX]] = x1
        if offs[k + 1] > offs[k]:  # lifted stages between x_k and the guess; unprojected end at the guess
            z[idx[NX:]] = tr.stage_guess(X_guess)[offs[k]: offs[k + 1]]
        r_norm, n, polished = np.inf, 0, False
        while True:
            r, J = F(z)
            r = r.full().ravel()
            r_new = float(np.max(np.abs(r))) if r.size else 0.0
            if polished:  # keep the extra step only if it did not make things worse
                if not (r_new <= r_norm):
                    z[idx] = w_prev
                else:
                    r_norm = r_new
                break
            r_norm = r_new
            if not np.isfinite(r_norm) or n >= max_newton or r_norm == 0.0:
                break
            try:
                dw = np.linalg.solve(J.full(), -r)
            except np.linalg.LinAlgError:
                break
            if r_norm <= tol:
                # converged; one more (quadratically convergent) step takes the residual to round-off,
                # so the map's invariants (||q|| for Gauss schemes) are not blurred by the tolerance
                polished, w_prev = True, z[idx].copy()
            z[idx] = z[idx] + dw
            n += 1
        iters[k], res[k] = n, r_norm
        if not (np.isfinite(r_norm) and r_norm <= tol):
            msg = (f"{tr.method.id}: Newton did not converge on interval {k} after {n} iterations "
                   f"(residual {r_norm:.3e} > tol {tol:.1e})")
            if strict:
                raise ReplayError(msg)
            X[1: k + 1] = z[tr.ix_X + NX: tr.ix_X + (k + 1) * NX].reshape(k, NX)
            return MapReplay(X_nodes=X, Y=z[tr.ix_Y:].copy(), newton_iterations=iters,
                             max_residual=float(np.nanmax(res)), residuals=res, converged=False,
                             failed_interval=k, method=tr.method.id, wall_s=time.perf_counter() - t0)
        X_guess[k + 1] = z[tr.ix_X + (k + 1) * NX: tr.ix_X + (k + 2) * NX]
    X = z[tr.ix_X: tr.ix_U].reshape(tr.N, NX).copy()
    return MapReplay(X_nodes=X, Y=z[tr.ix_Y:].copy(), newton_iterations=iters, max_residual=float(np.max(res)),
                     residuals=res, converged=True, method=tr.method.id, wall_s=time.perf_counter() - t0)
