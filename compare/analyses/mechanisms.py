"""The paper's Section V mechanisms, measured along a given control sequence (the best-known max-fuel one).

Conventions, the same throughout:
* The field in normalized time tau in [0, 1] is g(x) = s f(x, u_k) with u_k held on interval k; the step is
  h = 1/(N-1). (In physical time that is f with the step s h; the errors are the same numbers.)
* The true trajectory is the adaptive replay of the controls (`compare.replay.open_loop`, DOP853,
  restarted at every node, tolerances from `configs/analysis.toml`), x_k^true at the nodes.
* Local error delta_k = Psi_h(x_k^true) - x_{k+1}^true (numerical minus exact, the B-series sign), each
  step started from the true state. Norms are Euclidean over the full 14-state in the problem's
  nondimensional units, unweighted and unnormalized; the position part is reported beside it.
* Global error of the scheme's own map started at x_0: e_{k+1} = Psi_k(x_k^true + e_k) - x_{k+1}^true
  ~= delta_k + M_k e_k with M_k = dPsi_k/dx at x_k^true, so e_N ~= sum_k T_k delta_k with
  T_k = M_{N-2} ... M_{k+1} (T_{N-2} = I). The terminal-position amplification of a defect at step k is
  the spectral norm of P_r T_k (P_r picks r); the predicted Ref OL miss is |P_r e_N|.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ocp import methods as M
from ocp.methods import RungeKutta
from ocp.model import dynamics_function, quaternion_norm_drift, vector_field_sx
from ocp.problem import IR, NU, NX, Problem
from ocp.properties import rk_order
from ocp.transcription import Transcription

from compare.analyses.bseries import ElementaryDifferentials, principal_error
from compare.analyses.rkstep import fine_flow, rk_step
from compare.judge.replay import open_loop, through_map


GROUPS = {"m": slice(0, 1), "r": IR, "v": slice(4, 7), "q": slice(7, 11), "omega": slice(11, 14)}


class Field:
    """g(x; u, s) = s f(x, u) and its x-Jacobian, compiled once for a problem."""

    def __init__(self, problem: Problem):
        x, u, s = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("s")
        e = s * vector_field_sx(x, u, problem)
        self.g = ca.Function("g", [x, u, s], [e])
        self.dg = ca.Function("dg", [x, u, s], [ca.jacobian(e, x)])
        self.diffs = ElementaryDifferentials(self.g)

    def held(self, u, s):
        """(g, dg) as callables of x alone, for one interval's held control."""
        return (lambda x: np.asarray(self.g(x, u, s)).ravel()), (lambda x: np.asarray(self.dg(x, u, s)))


def one_step_schemes(ids=M.TABLE_ORDER) -> list:
    return [i for i in ids if isinstance(M.get(i), RungeKutta)]


def true_trajectory(problem: Problem, U, s, rtol: float, atol: float) -> np.ndarray:
    return open_loop(problem, U, s, rtol=rtol, atol=atol, dense_points=2).X_nodes


def interval_min_speed(problem: Problem, U, s, rtol: float, atol: float, samples: int = 200) -> list:
    """Smallest |v| inside each interval of the dense replay: the drag term |v| v is only C^1 at v = 0, so
    the higher derivatives that high-order schemes rely on grow where the speed dips."""
    rep = open_loop(problem, U, s, rtol=rtol, atol=atol, dense_points=samples)
    K = len(U)
    k = np.minimum((rep.tau * K - 1e-9).astype(int), K - 1)
    sp = np.linalg.norm(rep.X[:, 4:7], axis=1)
    return [float(sp[(k == i) | (np.isclose(rep.tau, i / K))].min()) for i in range(K)]


# --- 1. quaternion-norm drift -----------------------------------------------------------------------
def qnorm_drift(problem: Problem, U, s, ids, X_true: np.ndarray, transcriptions: dict | None = None) -> dict:
    """||q_k|| - 1 at every node: the controls through each scheme's own map, and the adaptive replay."""
    out = {}
    for mid in ids:
        tr = (transcriptions or {}).get(mid) or Transcription(problem, mid, objective="max-fuel")
        rep = through_map(tr, U, s)
        d = quaternion_norm_drift(rep.X_nodes)
        out[mid] = {"max_abs": float(np.max(np.abs(d))), "per_node": d.tolist(),
                    "newton_max_residual": float(rep.max_residual)}
    d = quaternion_norm_drift(X_true)
    out["adaptive_replay"] = {"max_abs": float(np.max(np.abs(d))), "per_node": d.tolist()}
    return out


# --- 3. per-step local error and its principal B-series term ------------------------------------------
def local_errors(field: Field, method, U, s, h: float, X_true: np.ndarray) -> dict:
    """Per step: delta_k (true one-step error from the true state), its principal B-series estimate,
    and M_k = dPsi_k/dx at x_k^true (for the global-error linearization)."""
    K = len(U)
    deltas, ests, Ms = np.empty((K, NX)), np.empty((K, NX)), np.empty((K, NX, NX))
    for k in range(K):
        g, dg = field.held(U[k], s)
        x1, Ms[k] = rk_step(method, g, X_true[k], h, dg, jacobian=True)
        deltas[k] = x1 - X_true[k + 1]
        ests[k] = principal_error(method, field.g, X_true[k], h, field.diffs, params=(U[k], s))
    return {"delta": deltas, "estimate": ests, "M": Ms, "order": rk_order(method)}


def estimate_convergence(field: Field, method, x, u, s, h: float, halvings: int = 5) -> dict:
    """||estimate - true|| / ||true|| of one step from x as h is halved: it must fall like h (the first
    neglected B-series order) if the elementary differentials are right; its size at the mesh's own h says
    how far that step is from the asymptotic regime."""
    import casadi as ca

    xs = ca.SX.sym("x", NX)
    g = ca.Function("g", [xs], [field.g(xs, u, s)])
    hs, dev = [], []
    for j in range(halvings + 1):
        hj = h / 2 ** j
        d = rk_step(method, g, x, hj) - fine_flow(g, x, hj, substeps=32)
        e = principal_error(method, field.g, x, hj, field.diffs, params=(u, s))
        hs.append(hj)
        dev.append(float(np.linalg.norm(e - d) / np.linalg.norm(d)))
    return {"h": hs, "relative_deviation": dev}


def lte_record(le: dict) -> dict:
    d, e = le["delta"], le["estimate"]
    return {"order": le["order"], "per_step": np.linalg.norm(d, axis=1).tolist(),
            "estimate": np.linalg.norm(e, axis=1).tolist(),
            "per_step_position": np.linalg.norm(d[:, IR], axis=1).tolist(),
            "per_step_by_group": {g: np.linalg.norm(d[:, sl], axis=1).tolist() for g, sl in GROUPS.items()},
            "estimate_position": np.linalg.norm(e[:, IR], axis=1).tolist(),
            # the estimate's error relative to the true one-step error: the share of the higher-order remainder
            "estimate_relative_error": (np.linalg.norm(e - d, axis=1) / np.linalg.norm(d, axis=1)).tolist()}


# --- 5. global-error amplification ------------------------------------------------------------------
def global_error(le: dict) -> dict:
    """Linearized propagation of the local errors to the last node."""
    delta, Ms = le["delta"], le["M"]
    K = len(delta)
    T = np.eye(NX)
    contrib = np.empty((K, 3))
    amp = np.empty(K)
    amp_group = {g: np.empty(K) for g in GROUPS}
    by_group = {g: np.zeros(3) for g in GROUPS}
    e_N = np.zeros(NX)
    for k in reversed(range(K)):  # T_k = M_{K-1} ... M_{k+1}
        c = T @ delta[k]
        e_N += c
        contrib[k] = c[IR]
        amp[k] = float(np.linalg.norm(T[IR], 2))
        for g, sl in GROUPS.items():  # which state group's defect moves the landing point, and by how much
            amp_group[g][k] = float(np.linalg.norm(T[IR, sl], 2))
            by_group[g] += T[IR, sl] @ delta[k, sl]
        T = T @ Ms[k]
    return {"e_N": e_N, "contribution": contrib, "amplification": amp, "amplification_by_group": amp_group,
            "miss_by_group": by_group}


def gte_record(ge: dict, X_map: np.ndarray, X_true: np.ndarray, measured_eps: float | None) -> dict:
    c = ge["contribution"]
    predicted = float(np.linalg.norm(ge["e_N"][IR]))
    incoherent = float(np.sum(np.linalg.norm(c, axis=1)))
    return {
        "predicted_eps": predicted,
        # the nonlinear map from x_0 against the true trajectory (what the linearization approximates)
        "nonlinear_eps": float(np.linalg.norm(X_map[-1, IR] - X_true[-1, IR])),
        # the study's Ref OL: the same map against the best-known minimizer's own last node
        "measured_eps": measured_eps,
        "amplification": ge["amplification"].tolist(),
        "contribution": np.linalg.norm(c, axis=1).tolist(),
        "contribution_vectors": c.tolist(),
        # spectral norm of the terminal-position sensitivity to each state group's defect, per step
        "amplification_by_group": {g: v.tolist() for g, v in ge["amplification_by_group"].items()},
        # |P_r e_N| from each state group's defects alone (they add as vectors to the predicted miss)
        "miss_by_group": {g: float(np.linalg.norm(v)) for g, v in ge["miss_by_group"].items()},
        # sum of |contributions| over |sum|: 1 when all defects push the landing point the same way
        "sum_of_norms": incoherent,
        "coherence": predicted / incoherent if incoherent > 0 else None,
    }


# --- 4. stiffness --------------------------------------------------------------------------------
def spectrum_summary(J, zero_rtol: float) -> dict:
    """Eigenvalues of one Jacobian and the stiffness ratio S = max|lambda| / min|lambda| over the
    eigenvalues with |lambda| > zero_rtol max|lambda| (the neutral, structurally zero modes are left out);
    also the classical ratio over decaying modes only, max|Re lambda| / min|Re lambda| for Re lambda < 0."""
    lam = np.linalg.eigvals(np.asarray(J, float))
    mag = np.abs(lam)
    rho = float(mag.max())
    nz = mag[mag > zero_rtol * rho]
    neg = np.abs(lam.real[lam.real < -zero_rtol * rho])
    return {"eigenvalues": [[float(v.real), float(v.imag)] for v in lam], "spectral_radius": rho,
            "ratio": float(nz.max() / nz.min()) if nz.size else 1.0,
            "ratio_decaying": float(neg.max() / neg.min()) if neg.size else None,
            "smallest_nonzero": float(nz.min()) if nz.size else None,
            "zero_count": int(mag.size - nz.size),
            "max_real": float(lam.real.max())}


class Stiffness:
    """Eigenvalues of df/dx in physical time along a trajectory, the control held at u_k from node k."""

    def __init__(self, problem: Problem, zero_rtol: float):
        x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
        f = dynamics_function(problem)
        self.J = ca.Function("J", [x, u], [ca.jacobian(f(x, u), x)])
        self.zero_rtol = zero_rtol

    def node(self, x, u) -> dict:
        return spectrum_summary(self.J(x, u), self.zero_rtol)

    def trajectory(self, X, U, s) -> dict:
        X, U = np.asarray(X), np.asarray(U)
        nodes = [self.node(X[k], U[min(k, len(U) - 1)]) for k in range(len(X))]
        rho = max(n["spectral_radius"] for n in nodes)
        dec = [n["ratio_decaying"] for n in nodes if n["ratio_decaying"] is not None]
        return {"ratio": [n["ratio"] for n in nodes], "ratio_decaying": [n["ratio_decaying"] for n in nodes],
                "spectral_radius": [n["spectral_radius"] for n in nodes],
                "max_ratio": float(max(n["ratio"] for n in nodes)),
                "max_ratio_decaying": float(max(dec)) if dec else None,
                "max_real": float(max(n["max_real"] for n in nodes)),
                # |lambda| times the physical step s h: where the step sits against the stability regions
                "max_h_lambda": float(rho * s / (len(X) - 1)),
                "eigenvalues": [n["eigenvalues"] for n in nodes]}
