"""The shared checks, the same for both optimizer families: optimality against the best-known minimizer,
open-loop replay (OL), the reference controls through the scheme's own map (Ref OL), quaternion drift.

Each check returns its mark together with the numbers behind it.
"""
from __future__ import annotations

import math

import numpy as np

from ocp.config import ConfigError, config_path, load_checked, load_toml, number
from ocp.constraints import max_violation
from ocp.problem import IQ, IR, IV, IW, Problem
from ocp.solution import Solution

from ocp.map_replay import NEWTON_MAX_ITER, NEWTON_TOL

from compare.judge.replay import eps_ol, quaternion_drift, through_map

# z -> -z reflection. The problem is symmetric under it; minimizers come in mirror pairs.
# A solve's or a start's status that means it converged: SCvx's, and the NLP families' (Ipopt's statuses,
# which the pipeline and Fatrop records use too)
CONVERGED_STATUSES = ("converged", "Solve_Succeeded", "Solved_To_Acceptable_Level")

_MIRROR_X = np.ones(14)
_MIRROR_X[[IR.start + 2, IV.start + 2, IQ.start, IQ.start + 1, IW.start, IW.start + 1]] = -1.0  # r_z, v_z, q1, q2, w_x, w_y
_MIRROR_U = np.array([1.0, 1.0, -1.0])   # T_z


# Every key of study.toml: a typo anywhere is refused (with the nearest name) instead of silently ignored.
STUDY_KEYS = ("validation.ol_tol", "validation.ref_ol_tol", "validation.optim_basin_objective_rtol",
              "validation.optim_basin_state_tol", "validation.optim_same_objective_rtol",
              "validation.optim_same_state_tol", "validation.map_newton_tol", "validation.map_newton_max_iter",
              "validation.replay_rtol", "validation.replay_atol", "validation.kkt_node_tol",
              "reference.solver", "reference.methods", "reference.primary", "reference.agree_objective_rtol",
              "reference.agree_state_tol", "multistart.s", "multistart.lateral_thrust",
              "study.solvers", "study.both", "study.methods", "study.objectives", "executor.workers",
              "executor.scheduler")
STUDY_OBJECTIVES = ("min-fuel", "max-fuel")


def load_study(path: str = "study.toml") -> dict:
    """The [study] table of study.toml, every list checked (a bare string "rk4" is refused, not iterated),
    after the whole file's keys are checked. Raises ConfigError naming the file and the dotted key."""
    from ocp import methods as M
    from ocp.config import ConfigError, check_keys, choice_list

    from compare import solvers

    file = config_path(path)
    d = load_toml(file)
    try:
        check_keys(d, STUDY_KEYS, "study.toml")
        return {"solvers": choice_list(d, "study.solvers", solvers.names()),
                "both": choice_list(d, "study.both", solvers.names(), min_len=2),
                "methods": choice_list(d, "study.methods", M.ALL_IDS),
                "objectives": choice_list(d, "study.objectives", STUDY_OBJECTIVES)}
    except ConfigError as exc:
        raise ConfigError(f"{file}: {exc}") from None


def load_validation(path: str = "study.toml") -> dict:
    return load_checked(path, _validation)


def _validation(d: dict) -> dict:
    out = {}
    for key in ("ol_tol", "ref_ol_tol", "optim_basin_objective_rtol", "optim_basin_state_tol",
                "optim_same_objective_rtol", "optim_same_state_tol", "kkt_node_tol"):
        out[key] = number(d, f"validation.{key}", 0.0, 1.0, lo_open=True)
    for key in ("replay_rtol", "replay_atol"):
        out[key] = number(d, f"validation.{key}", 0.0, 1e-6, lo_open=True)
    out["map_newton_tol"] = number(d, "validation.map_newton_tol", 0.0, 1e-6, lo_open=True)
    out["map_newton_max_iter"] = number(d, "validation.map_newton_max_iter", 1, 1000, integer=True)
    return out


def relative_gap(a: float, reference: float) -> float:
    """|a - reference| / |reference| (guarded at 1e-12): the one relative objective gap of every check."""
    return float(abs(a - reference) / max(abs(reference), 1e-12))


def canonical(X: np.ndarray, U: np.ndarray):
    """Pick the member of a mirror pair with sum(r_z) >= 0, so mirrored answers compare equal."""
    if np.sum(X[:, 3]) < 0.0:
        return X * _MIRROR_X, U * _MIRROR_U, True
    return X, U, False


def state_distance(X1, U1, X2, U2) -> float:
    """max over nodes of |x1 - x2|_inf, after putting both in canonical mirror orientation."""
    A, _, _ = canonical(np.asarray(X1), np.asarray(U1))
    B, _, _ = canonical(np.asarray(X2), np.asarray(U2))
    return float(np.max(np.abs(A - B)))


# The marks, from the measured numbers: used when a case is judged and when a stored case is re-judged.
def _optim_mark(m: dict, cfg: dict) -> bool:
    keys = ("basin_objective_gap", "basin_state_distance", "answer_vs_basin_gap", "answer_vs_basin_distance")
    if any(m.get(k) is None for k in keys):  # the answer or its basin solve failed
        return False
    near = (m["basin_objective_gap"] <= cfg["optim_basin_objective_rtol"]
            and m["basin_state_distance"] <= cfg["optim_basin_state_tol"])
    return bool(near and same_point(m["answer_vs_basin_gap"], m["answer_vs_basin_distance"], cfg))


def same_point(objective_gap: float, distance: float, cfg: dict) -> bool:
    """Two answers are the same minimizer (also used to compare the two families)."""
    return bool(objective_gap <= cfg["optim_same_objective_rtol"] and distance <= cfg["optim_same_state_tol"])


def _ol_mark(eps, success, cfg: dict) -> bool:
    # an answer the optimizer did not converge to is not judged fit to fly, whatever its replay error
    return bool(eps is not None and success and eps <= cfg["ol_tol"])


def _ref_ol_mark(eps, cfg: dict) -> bool:
    return bool(eps is not None and eps <= cfg["ref_ol_tol"])


def _gap_and_distance(a: Solution, X, U, J) -> tuple[float, float]:
    gap = relative_gap(a.objective, J)
    return float(gap), state_distance(a.X, a.U, X, U)


def optimality(sol: Solution, basin: Solution | None, ref: dict, cfg: dict) -> dict:
    """Optim: did the optimizer's answer reach the best-known minimizer, as this scheme sees it?

    Every transcription shifts the minimizer a little (its discretization error), and along the flat
    out-of-plane directions of this problem a little in the dynamics is a lot in the states. So the
    answer is compared with `basin`, the scheme's own minimizer found by warm-starting it from the
    best-known one: Optim holds when that minimizer lies near the best-known one (objective and nodes,
    loose tolerances) and the multi-start answer is that very minimizer (tight tolerances).
    """
    out = {"optim": False, "objective_gap": None, "state_distance": None, "basin_objective_gap": None,
           "basin_state_distance": None, "answer_vs_basin_gap": None, "answer_vs_basin_distance": None,
           "basin_status": None if basin is None else basin.status}
    Xr, Ur, Jr = np.array(ref["X"]), np.array(ref["U"]), ref["objective"]
    if sol.success and np.all(np.isfinite(sol.X)):
        out["objective_gap"], out["state_distance"] = _gap_and_distance(sol, Xr, Ur, Jr)
        out["signed_objective_gap"] = float(sol.objective - Jr)
    if basin is None or not basin.success or not sol.success:
        return out
    out["basin_objective_gap"], out["basin_state_distance"] = _gap_and_distance(basin, Xr, Ur, Jr)
    out["answer_vs_basin_gap"], out["answer_vs_basin_distance"] = _gap_and_distance(sol, basin.X, basin.U,
                                                                                    basin.objective)
    out["better_than_basin"] = bool(sol.objective < basin.objective and not same_point(
        out["answer_vs_basin_gap"], out["answer_vs_basin_distance"], cfg))
    out["optim"] = _optim_mark(out, cfg)
    return out


def rejudge(rec: dict, cfg: dict) -> dict:
    """Marks of a stored case under the current tolerances, from its stored numbers (no new solve)."""
    rec = dict(rec)
    if rec.get("optim") is not None:  # None: no best-known minimizer to judge against
        rec["optim"] = _optim_mark(rec, cfg)
    if "ol" in rec:
        rec["ol"] = _ol_mark(rec.get("eps_ol"), rec.get("success"), cfg)
    if "ref_ol" in rec:
        rec["ref_ol"] = _ref_ol_mark(rec.get("eps_ref_ol"), cfg)
    rec["validation_config"] = cfg
    return rec


def open_loop_check(problem: Problem, sol: Solution, cfg: dict) -> dict:
    """OL: the optimizer's controls through the continuous dynamics; eps_OL at t_f."""
    if not np.all(np.isfinite(sol.U)) or not math.isfinite(sol.s) or sol.s <= 0:
        return {"ol": False, "eps_ol": None}
    eps, rep = eps_ol(problem, sol.X, sol.U, sol.s, rtol=cfg["replay_rtol"], atol=cfg["replay_atol"])
    drift = quaternion_drift(rep.X)
    return {"ol": _ol_mark(eps, sol.success, cfg), "eps_ol": float(eps),
            "ol_qnorm_drift_max": float(np.max(np.abs(drift))),
            "solution_qnorm_drift_max": float(np.max(np.abs(quaternion_drift(sol.X)))),
            "ol_path_violation": {k: v for k, v in max_violation(rep.X, sol.U, sol.s, problem).items()}}


def ref_open_loop(transcription, ref: dict, cfg: dict) -> dict:
    """Ref OL: the best-known controls through this scheme's own discrete map."""
    U, s = np.array(ref["U"]), float(ref["s"])
    try:
        rep = through_map(transcription, U, s, tol=cfg.get("map_newton_tol", NEWTON_TOL),
                          max_newton=cfg.get("map_newton_max_iter", NEWTON_MAX_ITER))
    except Exception as exc:  # a map that cannot even be propagated fails the test, with the reason
        return {"ref_ol": False, "eps_ref_ol": None, "ref_ol_error": str(exc)}
    r_ref = np.array(ref["X"])[-1, IR]
    eps = float(np.linalg.norm(rep.X_nodes[-1, IR] - r_ref))
    return {"ref_ol": _ref_ol_mark(eps, cfg), "eps_ref_ol": eps,
            "ref_map_qnorm_drift_max": float(np.max(np.abs(quaternion_drift(rep.X_nodes))))}
