"""Best-known minimizers (paper Sec. IV): solved with two high-fidelity transcriptions from the same
multi-start set, accepted only when both agree. Stored in `results/reference/<objective>.json`.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ocp.config import ConfigError, config_path, load_toml, number
from ocp.transcription import Transcription

from .validate import relative_gap, state_distance
from .provenance import read_json


def reference_config(path: str = "study.toml") -> dict:
    file = config_path(path)
    d = load_toml(file)
    from ocp import methods as M
    from ocp.config import choice, choice_list

    from . import solvers

    try:
        methods = choice_list(d, "reference.methods", M.ALL_IDS, min_len=2)
        return {"solver": choice(d, "reference.solver", tuple(solvers.names())), "methods": methods,
                "primary": choice(d, "reference.primary", tuple(methods)),
                "agree_objective_rtol": number(d, "reference.agree_objective_rtol", 0.0, 1.0, lo_open=True),
                "agree_state_tol": number(d, "reference.agree_state_tol", 0.0, 1.0, lo_open=True)}
    except ConfigError as exc:
        raise ConfigError(f"{file}: {exc}") from None


def reference_solve(problem, objective: str, method: str, solver_name: str, options: dict):
    """One reference method's multi-start solve (a sweep case: everything comes as arguments)."""
    from . import solvers

    tr = Transcription(problem, method, objective=objective)
    return solvers.get(solver_name).solve(tr, options=options)


def assemble_reference(objective: str, sols: dict, solver_name: str, cfg: dict | None = None) -> dict:
    """The reference record from each reference method's answer: agreement checked, the primary's stored."""
    cfg = cfg or reference_config()
    a, b = (sols[m] for m in cfg["methods"][:2])
    gap = relative_gap(a.objective, b.objective)
    dist = state_distance(a.X, a.U, b.X, b.U)
    agreed = bool(a.success and b.success and gap <= cfg["agree_objective_rtol"] and dist <= cfg["agree_state_tol"])
    prim = sols[cfg["primary"]]
    return {
        "objective_name": objective, "objective": prim.objective, "m_final": prim.m_final,
        "t_final": prim.t_final, "X": prim.X.tolist(), "U": prim.U.tolist(), "s": prim.s,
        "method": prim.method, "solver": solver_name, "agreed": agreed,
        "agreement": {"objective_rgap": float(gap), "state_distance": float(dist),
                      "objective_rtol": cfg["agree_objective_rtol"], "state_tol": cfg["agree_state_tol"]},
        "found_by": {m: {"status": s.status, "objective": s.objective, "m_final": s.m_final,
                         "t_final": s.t_final, "guess": s.guess, "starts": s.stats.get("starts")}
                     for m, s in sols.items()},
        "solutions": {m: s.to_dict() for m, s in sols.items()},
    }


def reference_path(out: Path, objective: str) -> Path:
    return Path(out) / "reference" / f"{objective}.json"


def load_reference(out: Path, objective: str) -> dict | None:
    """The stored reference of `objective` under `out`, checked (finite arrays of the right shapes, the
    objective its name says); None when there is none. A bad file is named (ValueError), not used: the
    commands that only read references leave it in place for `python -m compare reference` to replace."""
    from .provenance import BadFile, check_reference

    p = reference_path(out, objective)
    if not p.is_file():
        return None
    try:
        return check_reference(p, objective)
    except BadFile as exc:
        raise ValueError(f"stored reference {p} is not usable ({exc}); run `python -m compare reference` "
                         f"to compute it again") from None


def save_reference(out: Path, record: dict) -> Path:
    from .provenance import write_json

    return write_json(reference_path(out, record["objective_name"]), record)


def reference_arrays(record: dict) -> dict:
    return {"X": np.array(record["X"]), "U": np.array(record["U"]), "s": float(record["s"]),
            "objective": float(record["objective"])}
