"""Replay a control sequence: through the continuous dynamics (open loop) and through a scheme's own map.

* `open_loop` propagates tau' = s f(x, u_k) with zero-order-hold controls by scipy's DOP853, restarting
  the integrator at every node: the held control jumps there, so f is discontinuous and a single call
  across a node would let the step-size control smear the jump.
* `through_map` propagates the same controls through the transcription's discrete map, interval by
  interval, solving that interval's dynamics rows (defect plus stage equations) for node k+1 and the
  interval's lifted vector by Newton's method. Earlier nodes are known by then, so multistep (BDF) rows
  need nothing special.
* `node_defects` is the per-step check: from each node x_k of a discrete solution, integrate one interval
  of the continuous dynamics and compare with x_{k+1}.
* `quaternion_drift` is ||q|| - 1 per row.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from ocp.model import quaternion_norm_drift, vector_field_np
from ocp.problem import IR, NU, NX, Problem

quaternion_drift = quaternion_norm_drift

_TOL_MAX = 1e-6


class ReplayError(RuntimeError):
    """A replay could not be completed (integrator failure, Newton did not converge)."""


# --- input checks -----------------------------------------------------------------------------------
def _check_controls(U, K: int) -> np.ndarray:
    U = np.asarray(U, float)
    if U.shape != (K, NU):
        raise ValueError(f"U must have shape ({K}, {NU}) (N-1 intervals x 3 thrust components), got {U.shape}")
    if not np.all(np.isfinite(U)):
        raise ValueError("U must be finite (no NaN or inf entries)")
    return U


def _check_dilation(s) -> float:
    try:
        s = float(s)
    except (TypeError, ValueError):
        raise ValueError(f"s must be a finite number in (0, inf), got {s!r}") from None
    if not (math.isfinite(s) and s > 0.0):
        raise ValueError(f"s must be a finite number in (0, inf), got {s!r}")
    return s


def _check_tol(name: str, v, hi: float = _TOL_MAX) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in (0, {hi:g}], got {v!r}") from None
    if not (math.isfinite(v) and 0.0 < v <= hi):
        raise ValueError(f"{name} must be in (0, {hi:g}], got {v!r}")
    return v


def _check_state(x0, problem: Problem) -> np.ndarray:
    x0 = np.array(problem.x_init if x0 is None else x0, dtype=float)
    if x0.shape != (NX,):
        raise ValueError(f"x0 must have shape ({NX},), got {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ValueError("x0 must be finite (no NaN or inf entries)")
    return x0


# --- open loop through the continuous dynamics ---------------------------------------------------------
@dataclass
class Replay:
    t: np.ndarray          # physical time samples, t = s * tau
    X: np.ndarray          # state samples (rows), dense along every interval, nodes included
    X_nodes: np.ndarray    # state at the N nodes
    r_final: np.ndarray    # position at t_f
    rtol: float
    atol: float
    method: str = "DOP853"
    nfev: int = 0
    tau: np.ndarray = field(default=None, repr=False)  # normalized time of the samples
    wall_s: float = 0.0


def _one_interval(problem, x, u, s, tau0, tau1, rtol, atol, t_eval=None):
    sol = solve_ivp(lambda _tau, y: s * vector_field_np(y, u, problem), (tau0, tau1), x, method="DOP853",
                    rtol=rtol, atol=atol, t_eval=t_eval)
    if not sol.success or not np.all(np.isfinite(sol.y)):
        raise ReplayError(f"DOP853 failed on tau in [{tau0:.6g}, {tau1:.6g}]: {sol.message}")
    return sol


def open_loop(problem: Problem, U, s, x0=None, rtol: float = 1e-10, atol: float = 1e-10,
              dense_points: int = 20) -> Replay:
    """Integrate the continuous dynamics under the zero-order-hold controls U, node to node."""
    K = problem.intervals
    U = _check_controls(U, K)
    s = _check_dilation(s)
    rtol, atol = _check_tol("rtol", rtol), _check_tol("atol", atol)
    if isinstance(dense_points, bool) or not isinstance(dense_points, (int, np.integer)) or dense_points < 2:
        raise ValueError(f"dense_points must be an integer in [2, inf), got {dense_points!r}")
    x = _check_state(x0, problem)
    t0 = time.perf_counter()
    taus = np.linspace(0.0, 1.0, K + 1)
    nodes, tau_s, X_s, nfev = [x.copy()], [np.array([0.0])], [x[None, :].copy()], 0
    for k in range(K):
        t_eval = np.linspace(taus[k], taus[k + 1], dense_points)
        sol = _one_interval(problem, x, U[k], s, taus[k], taus[k + 1], rtol, atol, t_eval)
        nfev += int(sol.nfev)
        x = sol.y[:, -1].copy()  # the integrator restarts from here with the next held control
        nodes.append(x)
        tau_s.append(sol.t[1:])
        X_s.append(sol.y[:, 1:].T)
    tau = np.concatenate(tau_s)
    X_nodes = np.array(nodes)
    return Replay(t=s * tau, X=np.vstack(X_s), X_nodes=X_nodes, r_final=X_nodes[-1, IR].copy(), rtol=rtol,
                  atol=atol, method="DOP853", nfev=nfev, tau=tau, wall_s=time.perf_counter() - t0)


def eps_ol(problem: Problem, solution_X, U, s, **kw):
    """Open-loop terminal position error ||r_OL(t_f) - r_N||_2 against the optimizer's last node."""
    X = np.asarray(solution_X, float)
    if X.ndim != 2 or X.shape[1] != NX or X.shape[0] != problem.nodes:
        raise ValueError(f"solution_X must have shape ({problem.nodes}, {NX}), got {X.shape}")
    rep = open_loop(problem, U, s, **kw)
    return float(np.linalg.norm(rep.r_final - X[-1, IR])), rep


# --- one-step errors of a discrete solution ----------------------------------------------------------
@dataclass
class NodeDefects:
    state: np.ndarray      # ||Phi_h(x_k) - x_{k+1}||_2 over the full state, per interval
    position: np.ndarray   # ||r part of the same||_2, per interval
    Phi: np.ndarray        # Phi_h(x_k), the continuous one-interval flow from each node (K x 14)
    rtol: float
    atol: float
    nfev: int = 0


def node_defects(problem: Problem, X, U, s, rtol: float = 1e-10, atol: float = 1e-10) -> NodeDefects:
    """Per-interval error of a discrete solution: integrate each interval from the solution's own x_k."""
    K = problem.intervals
    X = np.asarray(X, float)
    if X.shape != (problem.nodes, NX) or not np.all(np.isfinite(X)):
        raise ValueError(f"X must be a finite array of shape ({problem.nodes}, {NX}), got {X.shape}")
    U = _check_controls(U, K)
    s = _check_dilation(s)
    rtol, atol = _check_tol("rtol", rtol), _check_tol("atol", atol)
    taus = np.linspace(0.0, 1.0, K + 1)
    Phi, nfev = np.empty((K, NX)), 0
    for k in range(K):
        sol = _one_interval(problem, X[k], U[k], s, taus[k], taus[k + 1], rtol, atol)
        Phi[k], nfev = sol.y[:, -1], nfev + int(sol.nfev)
    d = Phi - X[1:]
    return NodeDefects(state=np.linalg.norm(d, axis=1), position=np.linalg.norm(d[:, IR], axis=1), Phi=Phi,
                       rtol=rtol, atol=atol, nfev=nfev)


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


def _interval_functions(tr):
    """Per-interval CasADi Functions z -> (rows of interval k, their Jacobian in the interval's unknowns),
    built once and cached on the transcription."""
    cache = getattr(tr, "_replay_cache", None)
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
    tr._replay_cache = cache
    return cache


def _rk4_guess(problem, x, u, s, h):
    f = lambda y: s * vector_field_np(y, u, problem)  # noqa: E731
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def through_map(transcription, U, s, x0=None, tol: float = 1e-12, max_newton: int = 50,
                strict: bool = True) -> MapReplay:
    """Propagate U through the transcription's own map by Newton's method on each interval's rows.

    The initial guess is an RK4 step for node k+1, stages between x_k and it (`stage_guess`). If Newton
    fails on an interval, a ReplayError is raised; with strict=False a MapReplay with converged=False,
    the failed interval and its residual is returned instead, nodes after it left NaN (flagged).
    """
    tr = transcription
    p = tr.problem
    U = _check_controls(U, tr.K)
    s = _check_dilation(s)
    tol = _check_tol("tol", tol)
    if isinstance(max_newton, bool) or not isinstance(max_newton, (int, np.integer)) or max_newton < 1:
        raise ValueError(f"max_newton must be an integer in [1, inf), got {max_newton!r}")
    x0 = _check_state(x0, p)
    t0 = time.perf_counter()
    cache = _interval_functions(tr)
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
