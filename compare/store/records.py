"""What each kind of stored record must hold, checked when it is read, for every command alike: a study,
mesh or J_r study case, a best-known reference, an SCP variants case, a divert case and its limit file, an
adversarial maximizer, a dispersion sample, a mesh warm-solve timing, an analysis projected case and part.

Each check is the record's schema (the keys the commands read, of the types they read them as, and arrays of
its own grid's shapes) and the plausibility of its answer against the problem it claims, in the terms of
`compare.store.schema`. A record off either is a `BadFile`; the caller names it in one line, sets it aside
and recomputes (`compare.store.reuse.stored`), whichever command reads it.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ocp import methods as M

from compare.store.read import BadFile, read_record
from compare.store.schema import (MASS_TOL, answer, claims, dilation, fields, fingerprint, finite_array,
                                  finite_number, is_failed, layout, mass, problem_of, required, same_value,
                                  show, trajectory, vars_of)


# ---- the record kinds -------------------------------------------------------------------------------------

# What the tables, the re-judging and the reuse rule read from a case (a study, mesh, J_r study or projected
# case): a string, NaN or inf where a number is read would flip a mark or end the run in a traceback.
CASE_KEYS = ("method", "objective", "solver", "status", "success")
CASE_SPEC = {"status": "str!", "success": "bool!", "name": "str",
             **{k: "num" for k in ("objective_value", "m_final", "t_final", "wall_s", "transcription_build_s",
                                   "case_wall_s", "objective_gap", "state_distance", "basin_objective_gap",
                                   "basin_state_distance", "answer_vs_basin_gap", "answer_vs_basin_distance",
                                   "signed_objective_gap", "eps_ol", "eps_ref_ol", "ol_qnorm_drift_max",
                                   "solution_qnorm_drift_max", "ref_map_qnorm_drift_max")},
             **{k: "int" for k in ("iterations", "vars")},
             **{k: "bool" for k in ("optim", "ol", "ref_ol", "reference_agreed", "better_than_basin")},
             **{k: "obj" for k in ("problem", "validation_config", "versions", "basin_solution",
                                   "ol_path_violation")}}


def check_case(path: Path, method: str, objective: str, solver: str, problem=None,
               project_quaternion: bool = False) -> dict:
    rec = read_record(path)
    required(rec, CASE_KEYS)
    claims(rec, {"method": method, "objective": objective, "solver": solver})
    if not isinstance(rec["status"], str) or not isinstance(rec["success"], bool):
        raise BadFile(f"'status' must be a string and 'success' true or false, got {show(rec['status'])}, "
                      f"{show(rec['success'])}")
    fields(rec, CASE_SPEC)
    fingerprint(rec)
    if method in M.ALL_IDS and rec.get("name") not in (None, M.get(method).name):
        raise BadFile(f"'name' = {show(rec['name'])} is not {method}'s name {M.get(method).name!r}")
    fields(rec.get("ol_path_violation") or {}, dict.fromkeys(rec.get("ol_path_violation") or {}, "num"),
           "ol_path_violation.")
    sol = rec.get("solution")
    if sol is not None and not isinstance(sol, dict):
        raise BadFile("'solution' is not a JSON object")
    if sol is not None:
        claims(sol, {k: v for k, v in (("method", method), ("objective_name", objective), ("solver", solver))
                     if k in sol}, "'solution' ")
    if is_failed(rec):
        return rec
    prob = problem_of(rec, problem)
    if rec["success"]:
        if sol is None:
            raise BadFile("a successful case without a 'solution' object")
        if prob is None:
            raise BadFile("a successful case without its 'problem'")
        answer(sol, prob, "solution.", rec.get("m_final"), rec.get("t_final"))
        mass(rec.get("objective_value") if objective == "max-fuel" else None, prob, "objective_value")
    if prob is not None:
        layout(rec, sol, method, prob, project_quaternion)
    basin = rec.get("basin_solution")
    if isinstance(basin, dict) and basin.get("X") is not None:
        bX, _ = trajectory(basin.get("X"), basin.get("U"), "basin_solution.", prob and prob["nodes"])
        if prob is not None:
            mass(float(bX[:, 0].min()), prob, "basin_solution.X (mass)")
            mass(float(bX[:, 0].max()), prob, "basin_solution.X (mass)")
    return rec


def check_projected(path: Path, method: str, solver: str, start: str, problem=None) -> dict:
    """A projected max-fuel case of the analysis: a case, on the projected transcription, of its start."""
    rec = check_case(path, method, "max-fuel", solver, problem, project_quaternion=True)
    if not is_failed(rec):
        claims(rec, {"project_quaternion": True, "start": start})
    return rec


REFERENCE_KEYS = ("objective_name", "objective", "X", "U", "s", "agreed", "agreement", "m_final", "t_final",
                  "method", "solver")


def check_reference(path: Path, objective: str, problem=None) -> dict:
    """A best-known minimizer. A reference written before fingerprints records no problem: its bounds are
    checked against `problem` when the caller gives it, its own consistency (masses, t_f) always."""
    rec = read_record(path)
    required(rec, REFERENCE_KEYS)
    if rec["objective_name"] != objective:
        raise BadFile(f"holds objective {show(rec['objective_name'])}, but its name says {objective!r}")
    X, _ = trajectory(rec["X"], rec["U"], "", (rec.get("problem") or {}).get("nodes")
                      if isinstance(rec.get("problem"), dict) else None)
    fields(rec, {"s": "num!", "objective": "num!", "m_final": "num!", "t_final": "num!", "agreed": "bool",
                 "method": "str!", "solver": "str!", "problem": "obj", "solutions": "obj", "found_by": "obj"})
    if not isinstance(rec["agreement"], dict):
        raise BadFile("'agreement' is not a JSON object")
    for key in ("objective_rgap", "state_distance"):
        # a reference judged by two methods (agreed true or false) records how far apart they were
        finite_number(rec["agreement"].get(key), f"agreement.{key}", optional=rec["agreed"] is None)
    fingerprint(rec)
    prob = problem_of(rec, problem)
    same_value(rec["m_final"], float(X[-1, 0]), "m_final", "X[-1, 0]", float(X[0, 0]))
    same_value(rec["t_final"], rec["s"], "t_final", "s", rec["s"])
    if prob is not None:
        answer(rec, prob, "", rec["m_final"], rec["t_final"])
    elif not X[:, 0].min() > 0 or X[:, 0].max() > X[0, 0] * (1 + MASS_TOL) or not rec["s"] > 0:
        raise BadFile("its masses rise above the initial mass, or its mass or t_f is not positive")
    return rec


VARIANTS_SPEC = {"max_iter": "int!", "starts": "int!", "converged": "int!", "median_iterations": "num!",
                 "median_wall_s": "num!", "median_iterations_converged": "num", "best_objective": "num",
                 "best_s": "num", "runs": "list!", "problem": "obj!", "options": "obj", "same_as_ipopt": "bool",
                 "ipopt_objective": "num", "objective_gap_to_ipopt": "num", "node_distance_to_ipopt": "num",
                 "ipopt_case": "str", "kkt_within": "bool", "kkt_reason": "str", "kkt_fingerprint": "str",
                 "kkt_status": "str", "kkt_iterations": "int", "kkt_objective": "num", "kkt_objective_gap": "num",
                 "kkt_node_distance": "num", "best_s_defect": "num", "best_s_recovered": "bool"}
RUN_SPEC = {"status": "str!", "success": "bool!", "iterations": "int!", "wall_s": "num!", "solves": "int",
            "objective": "num", "polished": "bool", "polish_s": "num", "guess": "str"}


def check_variants(path: Path, variant: str, method: str, objective: str) -> dict:
    """An SCP variants case: its starts' runs and its best converged answer."""
    rec = read_record(path)
    required(rec, ("variant", "method", "objective", "max_iter"))
    claims(rec, {"variant": variant, "method": method, "objective": objective})
    fingerprint(rec)
    if is_failed(rec):
        return rec
    fields(rec, VARIANTS_SPEC)
    for i, run in enumerate(rec["runs"]):
        if not isinstance(run, dict):
            raise BadFile(f"'runs[{i}]' is not a JSON object")
        fields(run, RUN_SPEC, f"runs[{i}].")
    ok = sum(1 for r in rec["runs"] if r["success"])
    if len(rec["runs"]) != rec["starts"] or ok != rec["converged"]:
        raise BadFile(f"'converged' / 'starts' = {rec['converged']}/{rec['starts']}, but its runs hold "
                      f"{ok}/{len(rec['runs'])}")
    prob = problem_of(rec)
    vars_of(method, prob)
    if rec.get("best_X") is not None:
        X, _ = trajectory(rec["best_X"], rec.get("best_U"), "best_", prob["nodes"])
        mass(float(X[:, 0].min()), prob, "best_X (mass)")
        mass(float(X[:, 0].max()), prob, "best_X (mass)")
        dilation(rec.get("best_s"), prob, "best_s")
        finite_number(rec.get("best_objective"), "best_objective", optional=False)
    return rec


DIVERT_SPEC = {"site": "str!", "distance": "num!", "status": "str!", "feasible": "bool!", "iterations": "int",
               "repeats": "int", "vars": "int", "s": "num", "problem": "obj", "options": "obj",
               "option_overrides": "obj", "guess": "obj", "iterations_per_repeat": "list", "solver_stats": "obj",
               **{k: "num" for k in ("wall_s", "wall_min_s", "wall_max_s", "eval_s", "eval_min_s", "eval_max_s",
                                     "other_s", "eps_ol", "t_final", "max_violation", "build_s", "cold_s",
                                     "transcription_build_s", "load_average_1min")}}


def check_divert(path: Path, site: dict, method: str, solver: str) -> dict:
    """A divert case: the site (name and distance) its file claims, and a feasible answer that lands there."""
    rec = read_record(path)
    required(rec, ("site", "distance", "method", "solver", "status"))
    claims(rec, {"site": site["site"], "distance": site["distance"], "method": method, "solver": solver})
    fields(rec, DIVERT_SPEC)
    fingerprint(rec)
    if is_failed(rec):
        return rec
    for i, v in enumerate(rec.get("iterations_per_repeat") or []):
        if isinstance(v, bool) or not isinstance(v, int):
            raise BadFile(f"'iterations_per_repeat[{i}]' = {show(v)} is not an integer")
    prob = problem_of(rec)
    if prob is None:
        raise BadFile("a divert case without its 'problem'")
    n = vars_of(method, prob)
    if rec.get("vars") is not None and rec["vars"] != n:
        raise BadFile(f"'vars' = {rec['vars']} is not {method}'s {n} variables on {prob['nodes']} nodes")
    if rec.get("r_site") is not None:  # the site it claims is the one its problem lands on
        r_site, r_final = finite_array(rec["r_site"], "r_site"), finite_array(rec["problem"].get("r_final"),
                                                                              "problem.r_final")
        if r_site.shape != (3,) or r_final.shape != (3,) or not np.allclose(r_site, r_final):
            raise BadFile(f"'r_site' = {show(rec['r_site'])} is not the problem's landing site "
                          f"{show(rec['problem'].get('r_final'))}")
    if rec["feasible"]:
        answer(rec, prob, "", t_final=rec.get("t_final"))
    return rec


LIMIT_KEYS = ("method", "solver", "last_feasible", "first_infeasible", "limit", "half_width", "steps")


def check_limit(path: Path) -> dict:
    """A stored limit.json: the bracket's keys as finite numbers (or a failure), each probe a distance with
    its verdict."""
    rec = read_record(path)
    fingerprint(rec)
    if is_failed(rec):
        return rec
    required(rec, LIMIT_KEYS)
    fields(rec, {"method": "str!", "solver": "str!", "steps": "list!", "config": "obj", "problem": "obj",
                 "options": "obj", "guess": "obj", "status": "str",
                 **{k: "num!" for k in ("last_feasible", "first_infeasible", "limit", "half_width")}})
    if not rec["last_feasible"] < rec["first_infeasible"]:
        raise BadFile("'last_feasible' is not below 'first_infeasible'")
    for i, step in enumerate(rec["steps"]):
        if not isinstance(step, dict):
            raise BadFile(f"'steps[{i}]' is not a JSON object")
        fields(step, {"distance": "num!", "feasible": "bool!", "status": "str", "iterations": "int",
                      "t_final": "num"}, f"steps[{i}].")
    prob = problem_of(rec)
    if prob is not None:
        for i, step in enumerate(rec["steps"]):
            dilation(step.get("t_final"), prob, f"steps[{i}].t_final")
    return rec


MAXIMIZER_SPEC = {"status": "str!", "success": "bool!", "p": "int!", "r": "num", "J_r_nlp": "num", "m_final": "num",
                  "t_final": "num", "eps_ol": "num", "ol": "bool", "ol_qnorm_drift_max": "num",
                  "solution_qnorm_drift_max": "num", "winner": "str", "starts": "obj", "restarts": "list",
                  "exact": "obj", "stages": "obj", "problem": "obj", "adversarial_config": "obj",
                  "validation_config": "obj", "lie_derivatives_s": "num", "transcription_build_s": "num",
                  "nlpsol_build_s": "num", "ol_path_violation": "obj"}
START_SPEC = {"status": "str!", "success": "bool", "J_r_nlp": "num", "wall_s": "num", "iterations": "int",
              "t_final": "num"}


def check_maximizer(path: Path, p: int, method: str, problem=None) -> dict:
    """A J_r maximizer of the adversarial command: its starts, polishing restarts and answer."""
    rec = read_record(path)
    required(rec, ("p", "method", "objective", "status", "success"))
    claims(rec, {"p": p, "method": method, "objective": f"j_r-p{p}"})
    fields(rec, MAXIMIZER_SPEC)
    fingerprint(rec)
    if is_failed(rec):
        return rec
    runs = [(f"starts.{k}", v) for k, v in (rec.get("starts") or {}).items()]
    for name, run in runs + [(f"restarts[{i}]", v) for i, v in enumerate(rec.get("restarts") or [])]:
        if not isinstance(run, dict):
            raise BadFile(f"'{name}' is not a JSON object")
        fields(run, START_SPEC, f"{name}.")
    fields(rec.get("exact") or {}, {"J_r": "num", "J_inf": "num", "a_max": "num", "min_sample_speed": "num"},
           "exact.")
    fields(rec.get("stages") or {}, {"J_r": "num"}, "stages.")
    if rec["success"]:
        required(rec, ("solution", "starts", "winner", "m_final", "t_final"))
        prob = problem_of(rec, problem)
        sol = rec["solution"]
        if not isinstance(sol, dict) or prob is None:
            raise BadFile("a successful maximizer without its 'solution' object or 'problem'")
        claims(sol, {k: v for k, v in (("method", method), ("objective_name", f"j_r-p{p}")) if k in sol},
               "'solution' ")
        answer(sol, prob, "solution.", rec["m_final"], rec["t_final"])
        layout(rec, sol, method, prob)
    return rec


DISPERSION_SPEC = {"index": "int!", "status": "str!", "success": "bool!", "converged": "bool", "ol": "bool",
                   "eps_ol": "num", "m_final": "num", "t_final": "num", "objective_value": "num",
                   "iterations": "int", "offsets": "obj", "x_init": "list", "solution": "obj", "seed": "int",
                   **{k: "num" for k in ("wall_s", "solve_s", "build_s", "case_wall_s", "transcription_build_s",
                                         "max_violation", "ol_qnorm_drift_max", "solution_qnorm_drift_max")}}


def check_dispersion(path: Path, method: str, objective: str, solver: str, index: int, problem) -> dict:
    """A dispersion sample's case. It records its initial state, not its problem: the bounds are the nominal
    problem's (`problem`), the mass bound its own initial mass."""
    rec = read_record(path)
    required(rec, ("index", "method", "objective", "solver", "status", "success", "eps_ol"))
    claims(rec, {"method": method, "objective": objective, "solver": solver, "index": index})
    fields(rec, DISPERSION_SPEC)
    fingerprint(rec)
    if is_failed(rec):
        return rec
    fields(rec.get("offsets") or {}, dict.fromkeys(rec.get("offsets") or {}, "num"), "offsets.")
    prob = dict(problem_of({}, problem))
    if rec.get("x_init") is not None:
        x0 = finite_array(rec["x_init"], "x_init")
        if x0.shape != (14,):
            raise BadFile(f"'x_init' has shape {x0.shape}, not (14,)")
        prob["m_wet"] = max(prob["m_wet"], float(x0[0]))  # a sample may start heavier than the nominal
    mass(rec.get("m_final"), prob, "m_final")
    if rec["success"]:
        sol = rec.get("solution")
        if not isinstance(sol, dict):
            raise BadFile("a successful case without a 'solution' object")
        U = finite_array(sol.get("U"), "solution.U")
        n = prob["nodes"]
        if U.ndim != 2 or U.shape[1] != 3 or U.shape[0] not in (n - 1, n):
            raise BadFile(f"'solution.U' has shape {U.shape}, not ({n - 1} or {n}, 3)")
        finite_number(sol.get("s"), "solution.s", optional=False)
        dilation(sol["s"], prob, "solution.s")
        same_value(rec.get("t_final"), sol["s"], "t_final", "solution.s", prob["s_max"])
    return rec


def check_warm(path: Path, method: str, objective: str, solver: str, nodes: int) -> dict:
    """A mesh warm-solve timing: its repeats' wall times and iterations, on the grid its folder says."""
    rec = read_record(path)
    required(rec, ("method", "objective", "solver", "status", "success"))
    claims(rec, {"method": method, "objective": objective, "solver": solver})
    fields(rec, {"status": "str!", "success": "bool!", "nodes": "int", "repeats": "int", "workers": "int",
                 "median": "num", "min": "num", "max": "num", "build_s": "num", "cold_s": "num",
                 "iterations": "list", "wall_s": "list", "statuses": "list"})
    fingerprint(rec)
    if rec.get("nodes") not in (None, nodes):
        raise BadFile(f"'nodes' = {rec['nodes']}, but its folder is N{nodes}")
    for key, kind in (("iterations", "int"), ("wall_s", "num")):
        fields(dict(enumerate(rec.get(key) or [])), dict.fromkeys(range(len(rec.get(key) or [])), kind), f"{key}#")
    if rec["success"] and not is_failed(rec) and rec.get("median") is None:
        raise BadFile("a successful timing without its 'median'")
    return rec


def check_part(path: Path, name: str, schemes, format_: int) -> dict:
    """A measured part of the analysis: its settings, its layout version, and one entry per scheme it covers."""
    rec = read_record(path)
    fields(rec, {"config": "obj!", "format": "int!"})
    if rec["format"] != format_:
        return rec  # an older layout: measured again by the caller, not bad
    for mid in schemes:
        if not isinstance(rec.get(mid), dict):
            raise BadFile(f"'{mid}' is missing or not a JSON object")
    if name == "qnorm_drift":
        for mid in schemes:
            finite_number(rec[mid].get("max_abs"), f"{mid}.max_abs", optional=False)
    if name == "stiffness":
        fields(rec, {"min-fuel": "obj!", "max-fuel": "obj!", "sources": "obj!"})
        for obj in ("min-fuel", "max-fuel"):
            fields(rec[obj], {"max_ratio": "num!", "max_h_lambda": "num!"}, f"{obj}.")
    return rec


def input_case(path: Path, method: str, objective: str, solver: str) -> dict | None:
    """A study case that another command reads as its input (the analysis, the projection's comparison),
    checked as the study checks it; None when there is none. A bad one is a one-line error (ValueError)
    naming the file and the run that replaces it: the reading command does not solve study cases."""
    if not os.path.lexists(path):
        return None
    try:
        return check_case(path, method, objective, solver)
    except BadFile as exc:
        raise ValueError(f"{path}: not a usable {solver} {method} {objective} case ({exc}); `python -m compare "
                         f"--solver {solver} --methods {method} --objectives {objective}` sets it aside and "
                         f"solves it again") from None
