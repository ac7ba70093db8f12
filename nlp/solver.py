"""The NLP family: a transcription handed as it is to Ipopt (CasADi nlpsol, SX, exact Hessian).

`solve` runs one start (phase 1 limited-memory, phase 2 exact Hessian warm-started) or, with no guess,
the deterministic multi-start set of `configs/ipopt.toml`, and returns the best. A failed start never
raises: it is a Solution with Ipopt's status.
"""
from __future__ import annotations

import copy
import math
import time
import weakref

import numpy as np

from ocp import interrupt
from ocp.problem import starting_set
from ocp.solution import Solution, best_of
from ocp.solver import as_z, check_call

from .compiled_nlp import nlpsol
from .options import load_options

_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
# Function/derivative evaluation timers that CasADi reports for nlpsol.
_EVAL_KEYS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")


def _ipopt_opts(common: dict, phase: dict) -> dict:
    # Trial points far outside the flight envelope can overflow; Ipopt backtracks from them by itself.
    o = {"print_time": False, "ipopt.sb": "yes", "show_eval_warnings": False}
    for k, v in {**common, **phase}.items():
        if k == "enabled":
            continue
        o[f"ipopt.{k}"] = v
    return o


# Built nlpsol objects per transcription; the family owns them, and they go when the transcription goes.
_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _solver(tr, name: str, opts: dict, build=None):
    """(nlpsol, build seconds (0 when cached), compiled functions' build facts ({} when not compiled)).
    build: the [build] table (compiled functions or not)."""
    compiled = bool((build or {}).get("compiled_functions", False))
    cache = _CACHE.setdefault(tr, {})
    key = (name, tuple(sorted((k, str(v)) for k, v in opts.items())), compiled)
    if key not in cache:
        t0 = time.perf_counter()
        S, facts = nlpsol(name, "ipopt", {"x": tr.z, "f": tr.f, "g": tr.g}, opts, compiled)
        cache[key] = (S, time.perf_counter() - t0, facts)
        return cache[key]
    return cache[key][0], 0.0, cache[key][2]


def _eval_time(stats: dict) -> float:
    return float(sum(stats.get(f"t_wall_{k}", 0.0) for k in _EVAL_KEYS))


def guesses(tr, options: dict) -> list:
    """The multi-start set: (label, z0) pairs."""
    ms = options["multistart"]
    return [(label, tr.pack(*g)) for label, g in starting_set(tr.problem, ms["s"], ms["lateral_thrust"])]


def run_phase(tr, name: str, z, lam, common: dict, phase: dict, build=None):
    """One Ipopt phase from z (and multipliers lam = (lam_x, lam_g), or None): (phase record, z, lam).
    The record holds status, iterations and times; z and lam are the phase's answer, or the inputs when
    the phase failed or ended non-finite. build: the `[build]` table (compiled functions or not)."""
    S, build_s, facts = _solver(tr, f"{tr.method.id}_{name}", _ipopt_opts(common, phase), build)
    args = dict(x0=z, lbx=tr.lbz, ubx=tr.ubz, lbg=tr.lbg, ubg=tr.ubg)
    if lam is not None:
        args.update(lam_x0=lam[0], lam_g0=lam[1])
    try:
        t_call = time.perf_counter()
        r = S(**args)
        call_s = time.perf_counter() - t_call
        st = S.stats()
        interrupt.check()  # CasADi swallows a Ctrl-C inside Ipopt (status NonIpopt_Exception_Thrown)
    except RuntimeError as exc:  # evaluation error inside Ipopt (should not happen: no NaN forms)
        interrupt.check()
        return {"phase": name, "status": f"error: {exc}", "build_s": build_s}, z, lam
    rec = {"phase": name, "status": st["return_status"], "iterations": int(st["iter_count"]),
           "wall_s": call_s, "eval_s": _eval_time(st), "objective": float(r["f"]), "build_s": build_s,
           **facts}
    zr = r["x"].full().ravel()
    if np.all(np.isfinite(zr)):
        z, lam = zr, (r["lam_x"].full().ravel(), r["lam_g"].full().ravel())
    return rec, z, lam


def solve_from(tr, z0, options: dict, label: str = "") -> Solution:
    """One start, both phases. Never raises on solver failure."""
    z0 = np.asarray(z0, float)
    if not np.all(np.isfinite(z0)):
        return _failed(tr, "nonfinite_guess", options, label)
    t_start = time.perf_counter()
    phases, z, lam = [], z0, None
    for name in ("phase1", "phase2"):
        ph = options[name]
        if name == "phase1" and not ph.get("enabled", True):
            continue
        rec, z, lam = run_phase(tr, name, z, lam, options["ipopt"], ph, options.get("build"))
        phases.append(rec)
        if rec["status"].startswith("error"):
            break
    build_s = sum(p["build_s"] for p in phases)
    iters = sum(p.get("iterations", 0) for p in phases)
    eval_s = sum(p.get("eval_s", 0.0) for p in phases)
    solver_s = sum(p.get("wall_s", 0.0) for p in phases)
    wall = time.perf_counter() - t_start - build_s  # the solve alone (ocp/solver.py): a first call's build is build_s
    final = phases[-1]["status"] if phases else "not_run"
    viol = max_violation(tr, z)
    success = final in _SUCCESS and viol <= options["acceptance"]["max_violation"]
    d = tr.unpack(z)
    return Solution(
        method=tr.method.id, solver="ipopt", objective_name=tr.objective_name, status=final,
        success=bool(success), X=d["X"], U=d["U"], s=d["s"], Y=d["Y"], objective=float(tr.function("f")(z)),
        stats={"status": final, "iterations": iters, "wall_s": wall, "solver_wall_s": solver_s,
               "eval_s": eval_s, "other_s": max(solver_s - eval_s, 0.0), "build_s": build_s,
               "max_violation": viol, "phases": phases},
        options=options, transcription=tr.describe(), guess=label)


def max_violation(tr, z) -> float:
    """Largest violation of the constraint rows and variable bounds at z."""
    return tr.max_violation(z)


def _failed(tr, status, options, label) -> Solution:
    return Solution(method=tr.method.id, solver="ipopt", objective_name=tr.objective_name, status=status,
                    success=False, X=np.full((tr.N, 14), np.nan), U=np.full((tr.K, 3), np.nan), s=math.nan,
                    Y=np.zeros(0), objective=math.nan, stats={"status": status, "iterations": 0},
                    options=options, transcription=tr.describe(), guess=label)


def warm_options(options: dict) -> dict:
    """Options for a start that is already near a minimizer: exact-Hessian phase only ([warm])."""
    o = {k: (dict(v) if isinstance(v, dict) else v) for k, v in options.items()}
    o["phase1"]["enabled"] = False
    o["phase2"].update(options.get("warm", {}))
    return o


def solve(transcription, guess=None, options=None, warm: bool = False) -> Solution:
    """Solve with Ipopt. guess: None (the configured multi-start set), a Solution, a flat z, or (X, U, s).
    `warm`: the guess is a near-minimizer; skip the L-BFGS phase (see configs/ipopt.toml [warm])."""
    check_call(options, warm)
    if options is None:
        options = load_options()
    else:  # a hand-made or partial dict fails here naming the key, not as a KeyError inside a solve
        from .options import _check
        _check(copy.deepcopy(options))
    if guess is not None:
        opts = warm_options(options) if warm else options
        return solve_from(transcription, as_z(transcription, guess), opts, label="warm" if warm else "given")
    runs = [solve_from(transcription, z0, options, label) for label, z0 in guesses(transcription, options)]
    return best_of(runs, "max_violation")


class IpoptSolver:
    """The NLP family behind the `ocp.solver.Solver` interface."""

    name = "ipopt"
    label = "Ipopt"

    def load_options(self, path: str | None = None, **overrides) -> dict:
        return load_options(path or "ipopt.toml", **overrides)

    def solve(self, transcription, guess=None, options=None, warm: bool = False) -> Solution:
        return solve(transcription, guess=guess, options=options, warm=warm)


IPOPT = IpoptSolver()
