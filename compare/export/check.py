"""The exported program checked against the Python path it mirrors, and judged like every other answer.

`run_program` runs the built program and reads its JSON; `python_answer` solves the same transcription
with the same variant (the ptr recipe on qoco-custom, `scvx.solver.solve_from`) from the same guess (the
recipe's straight-line guess); `compare_answers` holds them to the issue's tolerances (same status, m_N to
1e-8 relative, every node, control and t_f to 1e-6); `open_loop` replays the program's controls through
the continuous dynamics with the study's open-loop check (`compare.judge.validate.open_loop_check`).
"""
from __future__ import annotations

import json
import subprocess

import numpy as np

from compare.judge.validate import load_validation, open_loop_check
from ocp.solution import Solution
from scvx.solver import solve_from

from .plan import ExportError, export_options

M_REL_TOL = 1e-8      # m_N, relative
NODES_TOL = 1e-6      # nodes, controls and t_f, absolute (the problem is nondimensional)
RUN_TIMEOUT_S = 600


def run_program(program, repeats: int = 10, tf: float | None = None, x0=None) -> dict:
    """The program's JSON answer (ExportError, one line, when it fails or prints something else)."""
    cmd = [str(program), "--repeats", str(int(repeats))]
    if tf is not None:
        cmd += ["--tf", repr(float(tf))]
    if x0 is not None:
        cmd += ["--x0", ",".join(repr(float(v)) for v in x0)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise ExportError(f"running {program} failed: {exc}") from None
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or [f"exit {proc.returncode}"])[-1]
        raise ExportError(f"{program} failed (exit {proc.returncode}): {last[:300]}")
    try:
        return json.loads(proc.stdout)
    except json.JSONDecodeError as exc:
        raise ExportError(f"{program} printed no JSON answer ({exc})") from None


def python_answer(transcription, options=None) -> Solution:
    """The mirrored variant solved in Python from the recipe's straight-line guess."""
    return solve_from(transcription, None, options if options is not None else export_options())


def as_solution(transcription, answer: dict) -> Solution:
    """The program's answer as a Solution, for the study's checks."""
    X, U = np.array(answer["nodes"], float), np.array(answer["controls"], float)
    return Solution(method=transcription.method.id, solver="export-ptr", objective_name=transcription.objective_name,
                    status=answer["status"], success=answer["status"] == "converged", X=X, U=U,
                    s=float(answer["t_final"]), Y=np.zeros(0), objective=float(answer["objective_value"]),
                    stats={"iterations": answer["iterations"]})


def compare_answers(answer: dict, sol: Solution) -> dict:
    """The C answer against Python's: status, m_N (relative), nodes, controls and t_f (absolute)."""
    X, U = np.array(answer["nodes"], float), np.array(answer["controls"], float)
    m_rel = abs(answer["m_final"] - sol.m_final) / max(abs(sol.m_final), 1e-300)
    if X.shape != sol.X.shape or U.shape != sol.U.shape:
        raise ExportError(f"the program's answer has {X.shape} nodes and {U.shape} controls, Python's "
                          f"{sol.X.shape} and {sol.U.shape}")
    nodes = float(np.max(np.abs(X - sol.X)))
    controls = float(np.max(np.abs(U - sol.U)))
    tf = abs(float(answer["t_final"]) - sol.t_final)
    out = {"status_c": answer["status"], "status_python": sol.status,
           "iterations_c": answer["iterations"], "iterations_python": sol.stats["iterations"],
           "m_final_c": answer["m_final"], "m_final_python": sol.m_final, "m_final_rel_diff": m_rel,
           "nodes_max_diff": nodes, "controls_max_diff": controls, "t_final_diff": tf,
           "tolerances": {"m_final_rel": M_REL_TOL, "nodes": NODES_TOL}}
    out["same"] = bool(answer["status"] == sol.status and m_rel <= M_REL_TOL
                       and max(nodes, controls, tf) <= NODES_TOL)
    return out


def open_loop(transcription, answer: dict) -> dict:
    """eps_OL of the program's controls, by the study's open-loop check and tolerances."""
    return open_loop_check(transcription.problem, as_solution(transcription, answer), load_validation())
