"""Is an answer at its own KKT point? Ipopt warm-started from it on the same transcription, as the study's
basin solve does, and how far its nodes move.

An SCP method stops on its own tests (a small predicted reduction, a small step), which along this
problem's flat valleys can hold well away from a KKT point while the objective agrees to 1e-5. The
answer's KKT point is the one Ipopt reaches warm from it; `kkt_node_distance` is the study's node
distance between the two, and `kkt_within` holds when it is at most [validation] kkt_node_tol.

Answers stored without their t_f (s) get it back from the nodes: the s, with the lifted stage vectors,
for which the stored nodes satisfy the scheme's discrete dynamics in the least-squares sense
(`recover_s`).
"""
from __future__ import annotations

import numpy as np

from ocp.transcription import TRANSCRIPTION_VERSION

from compare import solvers
from compare.judge.validate import relative_gap, state_distance
from compare.store import provenance

# A recovered s is trusted when the nodes satisfy the discrete dynamics with it to this (max over rows):
# the SCP answers hold them to feas_tol = 1e-8, so a larger defect means the nodes are not that answer.
RECOVERY_DEFECT_TOL = 1e-6
SCAN_POINTS = 64          # the coarse scan of [s_min, s_max] that picks the Gauss-Newton start
GAUSS_NEWTON_STEPS = 30

NUMBERS = ("kkt_status", "kkt_iterations", "kkt_objective", "kkt_objective_gap", "kkt_node_distance")


def defect_inf(tr, X, U, s, Y=None) -> float:
    """max |g_dyn| at (X, U, s, Y); Y from the nodes when not given."""
    return float(np.max(np.abs(tr.function("g_dyn")(tr.pack(X, U, s, Y)).full())))


def recover_s(tr, X, U) -> tuple[float, np.ndarray, float]:
    """(s, Y, max |g_dyn|): the t_f (and lifted stage vectors) for which the nodes X, U satisfy the scheme's
    discrete dynamics best. A scan of [s_min, s_max] with the stages guessed from the nodes picks the start;
    Gauss-Newton on (s, Y), X and U held, then takes the defect down to the answer's own (a zero-residual
    problem when the nodes are a solver's answer)."""
    p = tr.problem
    X, U = np.asarray(X, float), np.asarray(U, float)
    Y0 = tr.stage_guess(X)
    g = tr.function("g_dyn")
    jac = tr.function("jac_g_dyn")
    scan = np.linspace(p.s_min, p.s_max, SCAN_POINTS)
    norms = [np.linalg.norm(g(tr.pack(X, U, s, Y0)).full()) for s in scan]
    z = tr.pack(X, U, scan[int(np.argmin(norms))], Y0)
    cols = np.r_[tr.ix_s, np.arange(tr.ix_Y, tr.n_z)]
    r = g(z).full().ravel()
    for _ in range(GAUSS_NEWTON_STEPS):
        J = jac(z).full()[:, cols]
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        for alpha in (1.0, 0.5, 0.25, 0.125):  # a damped step when the full one does not lower ||g||
            trial = z.copy()
            trial[cols] += alpha * step
            trial[tr.ix_s] = min(max(trial[tr.ix_s], p.s_min), p.s_max)
            r_trial = g(trial).full().ravel()
            if np.linalg.norm(r_trial) < np.linalg.norm(r):
                break
        else:
            break  # no step lowers the defect: at its least-squares minimum
        done = np.linalg.norm(r) - np.linalg.norm(r_trial) <= 1e-3 * np.linalg.norm(r)
        z, r = trial, r_trial
        if done:
            break
    u = tr.unpack(z)
    return u["s"], u["Y"], float(np.max(np.abs(r)))


def fingerprint(problem, method: str, objective: str, X, U, s) -> str:
    """What a stored check depends on: the problem, the scheme, Ipopt's options and the answer checked."""
    return provenance.fingerprint(problem=problem.to_dict(), options=solvers.get("ipopt").load_options(),
                                  scheme={"method": method, "objective": objective}, answer={"X": X, "U": U, "s": s},
                                  code={"transcription": TRANSCRIPTION_VERSION})["sha256"]


def measure(tr, X, U, s, objective_value: float) -> dict:
    """Ipopt warm-started from (X, U, s) on `tr`: its status, iterations and objective, the objective gap
    and the node distance between the answer and Ipopt's KKT point (None where the warm solve failed)."""
    out = dict.fromkeys(NUMBERS)
    try:
        sol = solvers.get("ipopt").solve(tr, guess=(np.asarray(X, float), np.asarray(U, float), float(s)), warm=True)
    except Exception as exc:  # recorded with its reason, never raised into the sweep
        out["kkt_status"] = f"exception: {exc}"
        return out
    out.update(kkt_status=sol.status, kkt_iterations=sol.stats.get("iterations"))
    if not sol.success:
        return out
    out["kkt_objective"] = float(sol.objective)
    out["kkt_objective_gap"] = relative_gap(objective_value, sol.objective)
    out["kkt_node_distance"] = state_distance(X, U, sol.X, sol.U)
    return out


def within(rec: dict, tol: float):
    """The mark from the stored distance (None: nothing measured)."""
    d = rec.get("kkt_node_distance")
    return None if d is None else bool(d <= tol)
