"""Fatrop behind the `ocp.solver.Solver` interface: the transcription in its stage-wise form
(`nlp.fatrop_nlp.FatropNLP`) handed to CasADi's nlpsol('fatrop') with the structure given explicitly
(structure_detection = "manual", N, nx, nu, ng).

Two phases, as Ipopt's recipe (configs/fatrop.toml says why): Ipopt's limited-memory phase from the guess
(`nlp.solver.run_phase` with configs/ipopt.toml's [ipopt] and [phase1], recorded in these options), then
Fatrop's exact-Hessian interior point from its point with a small initial barrier. Fatrop has no
limited-memory mode of its own, and CasADi's Fatrop takes no initial multipliers (lam_x0 and lam_g0 leave
its iterates unchanged) nor Ipopt's warm_start_init_point: the hand-over is the primal point alone.
[phase1] enabled = false gives the one-phase Fatrop from the guess.

A scheme without a stage-wise form (BDF) or a structure CasADi rejects gives a failed Solution whose
status says why (`structure: ...`); a solver failure is a Solution with Fatrop's status.
"""
from __future__ import annotations

import copy
import math
import time
import weakref

import numpy as np

from ocp.config import ConfigError, config_path, load_toml, number
from ocp.methods import get as get_method
from ocp.problem import starting_set
from ocp.solution import Solution, best_of
from ocp.solver import as_z, check_call, multistart_set

from . import options as ipopt_options
from .compiled_nlp import nlpsol
from .fatrop_nlp import FatropNLP, FatropStructureError, refusal
from .solver import run_phase

_FATROP_RANGES = {  # key -> (lo, hi, integer); Fatrop's own settings, passed as they are
    "tol": (0.0, 1e-2, False), "constr_viol_tol": (0.0, 1e-2, False), "acceptable_iter": (0, 10000, True),
    "max_iter": (1, 100000, True), "print_level": (0, 12, True), "mu_init": (0.0, 1e3, False),
    "bound_push": (0.0, 1.0, False),
}
_OPEN_BELOW = ("tol", "constr_viol_tol", "mu_init", "bound_push")
# every table of fatrop.toml: key -> its range, or None for a boolean
_TABLES = {"fatrop": _FATROP_RANGES, "phase1": {"enabled": None},
           "phase2": {"mu_init": _FATROP_RANGES["mu_init"], "bound_push": _FATROP_RANGES["bound_push"]},
           "warm": {"mu_init": _FATROP_RANGES["mu_init"]}, "build": {"compiled_functions": None}}
# the keys a table must set (Fatrop's own mu_init and bound_push may stay at Fatrop's defaults)
_REQUIRED = {"fatrop": ("tol", "constr_viol_tol", "acceptable_iter", "max_iter", "print_level"),
             "phase1": ("enabled",), "phase2": ("mu_init", "bound_push"), "warm": ("mu_init",),
             "build": ("compiled_functions",)}
# CasADi's evaluation timers for nlpsol: function and derivative evaluation.
_EVAL_KEYS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")


def _check(d: dict, path: str) -> None:
    for table in d:
        if table not in _TABLES:
            raise ConfigError(f"config key '{table}' is not a table of {path} (allowed: {', '.join(_TABLES)})")
        if not isinstance(d[table], dict):
            raise ConfigError(f"config key '{table}' must be a table in {path}")
    for table, keys in _TABLES.items():
        body = d.get(table)
        if body is None:
            raise ConfigError(f"missing config key '{table}' in {path}")
        for key in body:
            if key not in keys:
                raise ConfigError(f"config key '{table}.{key}' is not a supported setting "
                                  f"(allowed: {', '.join(f'{table}.{k}' for k in keys)})")
        for key in _REQUIRED[table]:
            if key not in body:
                raise ConfigError(f"missing config key '{table}.{key}' in {path}")
        for key, rng in keys.items():
            if key not in body:
                continue
            if rng is None:
                if not isinstance(body[key], bool):
                    raise ConfigError(f"config key '{table}.{key}' must be true or false, got {body[key]!r}")
                continue
            lo, hi, integer = rng
            number(d, f"{table}.{key}", lo, hi, lo_open=(key in _OPEN_BELOW), integer=integer)


def load_options(path: str = "fatrop.toml", **overrides) -> dict:
    d = load_toml(config_path(path))
    for dotted, value in overrides.items():
        # 'tol' and 'fatrop.tol' name the same setting; anything else is checked below like a file key
        *head, last = dotted.split(".")
        head = head or ["fatrop"]
        if len(head) != 1 or head[0] not in _TABLES:
            raise ConfigError(f"unknown Fatrop option override '{dotted}' (use a key of the tables "
                              f"{', '.join(_TABLES)}, e.g. fatrop.tol)")
        d.setdefault(head[0], {})[last] = value
    _check(d, path)
    if d["phase1"]["enabled"]:
        # the limited-memory phase is Ipopt's own, as configs/ipopt.toml sets it: recorded here, so a stored
        # Fatrop answer says every setting that made it
        try:
            ip = ipopt_options.load_options()
        except ConfigError as exc:  # name the file that holds the bad key, not this one
            file = config_path("ipopt.toml")
            raise ConfigError(exc if str(file) in str(exc) else f"{file}: {exc}") from None
        d["phase1"]["ipopt"] = dict(ip["ipopt"])
        d["phase1"]["settings"] = {k: v for k, v in ip["phase1"].items() if k != "enabled"}
    s_values, lateral = multistart_set()
    d["multistart"] = {"s": s_values, "lateral_thrust": lateral}
    return copy.deepcopy(d)


# Stage-wise NLPs and built solvers per transcription; they go when the transcription goes.
_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _built(tr, settings: dict, compiled: bool = False):
    """(FatropNLP, nlpsol Function, build seconds (0 when cached), compiled functions' build facts) for
    Fatrop's settings, or raises FatropStructureError."""
    cache = _CACHE.setdefault(tr, {})
    key = (tuple(sorted((k, str(v)) for k, v in settings.items())), bool(compiled))
    if key not in cache:
        t0 = time.perf_counter()
        nlp = cache.get("nlp") or FatropNLP(tr)
        cache["nlp"] = nlp
        opts = {**nlp.structure(), "print_time": False, "fatrop": dict(settings)}
        try:
            S, facts = nlpsol(f"{tr.method.id}_fatrop", "fatrop", {"x": nlp.w, "f": nlp.f, "g": nlp.g}, opts,
                              compiled)
        except RuntimeError as exc:  # CasADi's structure check (a BuildError says itself, one line)
            if type(exc) is not RuntimeError:
                raise
            raise FatropStructureError(str(exc).strip().splitlines()[-1]) from exc
        cache[key] = (nlp, S, time.perf_counter() - t0, facts)
        return cache[key]
    nlp, S, _, facts = cache[key]
    return nlp, S, 0.0, facts


def _eval_time(stats: dict) -> float:
    return float(sum(stats.get(f"t_wall_{k}", 0.0) for k in _EVAL_KEYS))


def fatrop_settings(options: dict, after_phase1: bool, warm: bool) -> dict:
    """Fatrop's settings for one call: [fatrop], with [phase2]'s initial barrier and bound push after the
    limited-memory phase and [warm]'s initial barrier from a near-minimizer."""
    settings = dict(options["fatrop"])
    if after_phase1:
        settings.update(options["phase2"])
    elif warm:
        settings["mu_init"] = options["warm"]["mu_init"]
    return settings


def solve_from(tr, z0, options: dict, label: str = "", warm: bool = False) -> Solution:
    """One start: Ipopt's limited-memory phase (unless disabled or `warm`), then Fatrop. Never raises on a
    solver failure."""
    z0 = np.asarray(z0, float)
    if not np.all(np.isfinite(z0)):
        return _failed(tr, "nonfinite_guess", options, label)
    compiled = options["build"]["compiled_functions"]
    t_start = time.perf_counter()
    phases, z = [], z0
    first = options["phase1"]["enabled"] and not warm
    if first:
        rec, z, _lam = run_phase(tr, "phase1", z0, None, options["phase1"]["ipopt"], options["phase1"]["settings"],
                                 options["build"])
        phases.append(rec)
    try:
        nlp, S, build_s, facts = _built(tr, fatrop_settings(options, first, warm), compiled)
    except FatropStructureError as exc:
        return _failed(tr, f"structure: {exc}", options, label)
    t0 = time.perf_counter()
    try:
        r = S(x0=nlp.embed(z), lbx=nlp.lbw, ubx=nlp.ubw, lbg=nlp.lbg, ubg=nlp.ubg)
        st = S.stats()
    except RuntimeError as exc:  # an evaluation or factorization error inside Fatrop
        return _failed(tr, f"error: {str(exc).strip().splitlines()[-1]}", options, label)
    call_s = time.perf_counter() - t0
    wall = time.perf_counter() - t_start
    # Fatrop's return flag 0 is success; CasADi's unified status names the other endings
    flag = st.get("fatrop", {}).get("return_flag", st.get("return_status"))
    status = "Solve_Succeeded" if flag == 0 else f"{st.get('unified_return_status', 'failed')} (flag {flag})"
    phases.append({"phase": "fatrop", "status": status, "iterations": int(st.get("iter_count", 0)),
                   "wall_s": call_s, "eval_s": _eval_time(st), "objective": float(r["f"]), "build_s": build_s,
                   **facts})
    w = r["x"].full().ravel()
    z = nlp.unembed(w) if np.all(np.isfinite(w)) else z
    viol = tr.max_violation(z)
    success = bool(st.get("success", False)) and viol <= 10 * options["fatrop"]["constr_viol_tol"]
    eval_s = sum(p.get("eval_s", 0.0) for p in phases)
    solver_s = sum(p.get("wall_s", 0.0) for p in phases)
    build_total = sum(p.get("build_s", 0.0) for p in phases)
    d = tr.unpack(z)
    return Solution(
        method=tr.method.id, solver="fatrop", objective_name=tr.objective_name, status=status, success=success,
        X=d["X"], U=d["U"], s=d["s"], Y=d["Y"], objective=float(tr.function("f")(z)),
        # wall_s is the solve alone (ocp/solver.py): the stage-wise NLP and Fatrop's nlpsol, built on a
        # transcription's first solve (about 1.2 s for rk4), are build_s. Counted in wall_s they made every
        # closed-loop re-plan on a fresh transcription look late.
        stats={"status": status, "iterations": sum(p.get("iterations", 0) for p in phases),
               "wall_s": wall - build_total, "solver_wall_s": solver_s, "build_s": build_total, "eval_s": eval_s,
               "other_s": max(solver_s - eval_s, 0.0), "max_violation": viol, "phases": phases,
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
    `warm`: the guess is a near-minimizer; Fatrop alone from it, with [warm]'s initial barrier (as Ipopt's
    [warm]: a limited-memory phase, knowing no curvature, can leave the basin it starts in)."""
    check_call(options, warm)
    options = options if options is not None else load_options()
    if guess is not None:
        return solve_from(transcription, as_z(transcription, guess), options, label="warm" if warm else "given",
                          warm=warm)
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

    def refuses(self, method_id: str) -> str | None:
        """BDF-k: no stage-wise form (`nlp.fatrop_nlp.refusal`)."""
        return refusal(get_method(method_id))


FATROP = FatropSolver()
