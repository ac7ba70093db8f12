"""Fatrop behind the `ocp.solver.Solver` interface: the transcription in its stage-wise form
(`nlp.fatrop_nlp.FatropNLP`) handed to CasADi's nlpsol('fatrop') with the structure given explicitly
(structure_detection = "manual", N, nx, nu, ng). One exact-Hessian phase: Fatrop has no limited-memory
mode to start with.

A scheme without a stage-wise form (BDF) or a structure CasADi rejects gives a failed Solution whose
status says why (`structure: ...`); a solver failure is a Solution with Fatrop's status.
"""
from __future__ import annotations

import copy
import math
import time
import weakref

import casadi as ca
import numpy as np

from ocp.config import ConfigError, config_path, load_toml, number
from ocp.problem import starting_set
from ocp.solution import Solution, best_of
from ocp.solver import as_z, check_call, multistart_set

from .fatrop_nlp import FatropNLP, FatropStructureError

_OPTION_RANGES = {  # key -> (lo, hi, integer)
    "tol": (0.0, 1e-2, False), "constr_viol_tol": (0.0, 1e-2, False), "acceptable_iter": (0, 10000, True),
    "max_iter": (1, 100000, True), "print_level": (0, 12, True),
}
# CasADi's evaluation timers for nlpsol: function and derivative evaluation.
_EVAL_KEYS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")


def load_options(path: str = "fatrop.toml", **overrides) -> dict:
    d = load_toml(config_path(path))
    unknown = set(d) - {"fatrop"}
    if unknown:
        raise ConfigError(f"config key '{sorted(unknown)[0]}' is not a table of {path} (allowed: fatrop)")
    for dotted, value in overrides.items():
        # 'tol' and 'fatrop.tol' name the same setting; anything else is checked below like a file key
        *head, last = dotted.split(".")
        head = head or ["fatrop"]
        if head != ["fatrop"]:
            raise ConfigError(f"unknown Fatrop option override '{dotted}' (use a [fatrop] key: "
                              f"{', '.join(_OPTION_RANGES)})")
        d.setdefault("fatrop", {})[last] = value
    fat = d.get("fatrop")
    if not isinstance(fat, dict):
        raise ConfigError(f"missing config key 'fatrop' in {path}")
    for key in fat:
        if key not in _OPTION_RANGES:
            raise ConfigError(f"config key 'fatrop.{key}' is not a supported setting "
                              f"(allowed: {', '.join(_OPTION_RANGES)})")
    for key, (lo, hi, integer) in _OPTION_RANGES.items():
        number(d, f"fatrop.{key}", lo, hi, lo_open=(key in ("tol", "constr_viol_tol")), integer=integer)
    s_values, lateral = multistart_set()
    d["multistart"] = {"s": s_values, "lateral_thrust": lateral}
    return copy.deepcopy(d)


# Stage-wise NLPs and built solvers per transcription; they go when the transcription goes.
_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _built(tr, options: dict):
    """(FatropNLP, nlpsol Function, build seconds) or raises FatropStructureError."""
    cache = _CACHE.setdefault(tr, {})
    key = tuple(sorted((k, str(v)) for k, v in options["fatrop"].items()))
    if key not in cache:
        t0 = time.perf_counter()
        nlp = cache.get("nlp") or FatropNLP(tr)
        cache["nlp"] = nlp
        opts = {**nlp.structure(), "print_time": False, "fatrop": dict(options["fatrop"])}
        try:
            S = ca.nlpsol(f"{tr.method.id}_fatrop", "fatrop", {"x": nlp.w, "f": nlp.f, "g": nlp.g}, opts)
        except RuntimeError as exc:  # CasADi's structure check
            raise FatropStructureError(str(exc).strip().splitlines()[-1]) from exc
        cache[key] = (nlp, S, time.perf_counter() - t0)
        return cache[key]
    nlp, S, _ = cache[key]
    return nlp, S, 0.0


def _eval_time(stats: dict) -> float:
    return float(sum(stats.get(f"t_wall_{k}", 0.0) for k in _EVAL_KEYS))


def solve_from(tr, z0, options: dict, label: str = "") -> Solution:
    z0 = np.asarray(z0, float)
    if not np.all(np.isfinite(z0)):
        return _failed(tr, "nonfinite_guess", options, label)
    try:
        nlp, S, build_s = _built(tr, options)
    except FatropStructureError as exc:
        return _failed(tr, f"structure: {exc}", options, label)
    t0 = time.perf_counter()
    try:
        r = S(x0=nlp.embed(z0), lbx=nlp.lbw, ubx=nlp.ubw, lbg=nlp.lbg, ubg=nlp.ubg)
        st = S.stats()
    except RuntimeError as exc:  # an evaluation or factorization error inside Fatrop
        return _failed(tr, f"error: {str(exc).strip().splitlines()[-1]}", options, label)
    wall = time.perf_counter() - t0
    # Fatrop's return flag 0 is success; CasADi's unified status names the other endings
    flag = st.get("fatrop", {}).get("return_flag", st.get("return_status"))
    status = "Solve_Succeeded" if flag == 0 else f"{st.get('unified_return_status', 'failed')} (flag {flag})"
    w = r["x"].full().ravel()
    z = nlp.unembed(w) if np.all(np.isfinite(w)) else z0
    viol = tr.max_violation(z)
    success = bool(st.get("success", False)) and viol <= 10 * options["fatrop"]["constr_viol_tol"]
    eval_s = _eval_time(st)
    d = tr.unpack(z)
    return Solution(
        method=tr.method.id, solver="fatrop", objective_name=tr.objective_name, status=status, success=success,
        X=d["X"], U=d["U"], s=d["s"], Y=d["Y"], objective=float(tr.function("f")(z)),
        stats={"status": status, "iterations": int(st.get("iter_count", 0)), "wall_s": wall, "build_s": build_s,
               "eval_s": eval_s, "other_s": max(wall - eval_s, 0.0), "max_violation": viol,
               "fatrop": {k: (float(v) if isinstance(v, (int, float)) else v) for k, v in st.get("fatrop", {}).items()},
               "structure": nlp.describe()},
        options=options, transcription=tr.describe(), guess=label)


def _failed(tr, status, options, label) -> Solution:
    return Solution(method=tr.method.id, solver="fatrop", objective_name=tr.objective_name, status=status,
                    success=False, X=np.full((tr.N, 14), np.nan), U=np.full((tr.K, 3), np.nan), s=math.nan,
                    Y=np.zeros(0), objective=math.nan,
                    stats={"status": status, "iterations": 0, "wall_s": 0.0, "build_s": 0.0, "eval_s": 0.0,
                           "other_s": 0.0, "max_violation": math.nan},
                    options=options, transcription=tr.describe(), guess=label)


def solve(transcription, guess=None, options=None, warm: bool = False) -> Solution:
    """One start from `guess` (any form `ocp.solver.as_z` takes), or the shared multi-start set when None.
    `warm` changes nothing: Fatrop has a single exact-Hessian phase either way."""
    check_call(options, warm)
    options = options if options is not None else load_options()
    if guess is not None:
        return solve_from(transcription, as_z(transcription, guess), options, label="warm" if warm else "given")
    ms = options["multistart"]
    runs = [solve_from(transcription, transcription.pack(*g), options, label)
            for label, g in starting_set(transcription.problem, ms["s"], ms["lateral_thrust"])]
    return best_of(runs, "max_violation")


class FatropSolver:
    """Fatrop behind the `ocp.solver.Solver` interface."""

    name = "fatrop"
    label = "Fatrop"

    def load_options(self, path: str | None = None, **overrides) -> dict:
        return load_options(path or "fatrop.toml", **overrides)

    def solve(self, transcription, guess=None, options=None, warm: bool = False) -> Solution:
        return solve(transcription, guess=guess, options=options, warm=warm)


FATROP = FatropSolver()
