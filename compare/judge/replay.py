"""Replay a control sequence: through the continuous dynamics (open loop) and through a scheme's own map.

* `open_loop` propagates tau' = s f(x, u_k) with zero-order-hold controls by scipy's DOP853, restarting
  the integrator at every node: the held control jumps there, so f is discontinuous and a single call
  across a node would let the step-size control smear the jump.
* `through_map` (in `ocp.map_replay`, re-exported here) propagates the same controls through the
  transcription's own discrete map by Newton's method, interval by interval.
* `node_defects` is the per-step check: from each node x_k of a discrete solution, integrate one interval
  of the continuous dynamics and compare with x_{k+1}.
* `quaternion_drift` is ||q|| - 1 per row.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from ocp.map_replay import (MapReplay, ReplayError, check_controls, check_dilation, check_state,  # noqa: F401
                            check_tol, through_map)
from ocp.model import quaternion_norm_drift, vector_field_np
from ocp.problem import IR, NX, Problem

quaternion_drift = quaternion_norm_drift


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


def integrate(field, x, t0: float, t1: float, rtol: float, atol: float, t_eval=None, variable: str = "tau"):
    """The one adaptive integrator of every replay: DOP853 of y' = field(t, y) on [t0, t1] from x, over
    one stretch where the held control does not jump. A failed or non-finite integration is a ReplayError
    naming the stretch (`variable` says in which time it is given)."""
    sol = solve_ivp(field, (t0, t1), x, method="DOP853", rtol=rtol, atol=atol, t_eval=t_eval)
    if not sol.success or not np.all(np.isfinite(sol.y)):
        raise ReplayError(f"DOP853 failed on {variable} in [{t0:.6g}, {t1:.6g}]: {sol.message}")
    return sol


def _one_interval(problem, x, u, s, tau0, tau1, rtol, atol, t_eval=None):
    return integrate(lambda _tau, y: s * vector_field_np(y, u, problem), x, tau0, tau1, rtol, atol, t_eval)


def open_loop(problem: Problem, U, s, x0=None, rtol: float = 1e-10, atol: float = 1e-10,
              dense_points: int = 20) -> Replay:
    """Integrate the continuous dynamics under the zero-order-hold controls U, node to node."""
    K = problem.intervals
    U = check_controls(U, K)
    s = check_dilation(s)
    rtol, atol = check_tol("rtol", rtol), check_tol("atol", atol)
    if isinstance(dense_points, bool) or not isinstance(dense_points, (int, np.integer)) or dense_points < 2:
        raise ValueError(f"dense_points must be an integer in [2, inf), got {dense_points!r}")
    x = check_state(x0, problem)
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
    U = check_controls(U, K)
    s = check_dilation(s)
    rtol, atol = check_tol("rtol", rtol), check_tol("atol", atol)
    taus = np.linspace(0.0, 1.0, K + 1)
    Phi, nfev = np.empty((K, NX)), 0
    for k in range(K):
        sol = _one_interval(problem, X[k], U[k], s, taus[k], taus[k + 1], rtol, atol)
        Phi[k], nfev = sol.y[:, -1], nfev + int(sol.nfev)
    d = Phi - X[1:]
    return NodeDefects(state=np.linalg.norm(d, axis=1), position=np.linalg.norm(d[:, IR], axis=1), Phi=Phi,
                       rtol=rtol, atol=atol, nfev=nfev)


