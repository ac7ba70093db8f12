"""An nlpsol whose function evaluations run as generated C, for Ipopt and Fatrop alike.

CasADi builds an nlpsol's functions (the constraints, their Jacobian, the objective's gradient, the
Lagrangian's Hessian) from the problem's expressions, each to the signature its plugin wants. We take those
very functions from a first, plain nlpsol (`get_function`), compile each through the project's one
mechanism for compiled CasADi functions (`ocp.compiled`: generated C, built with the system compiler,
cached by the expression's hash and the CasADi version), and build the solver again with them in its
function cache (nlpsol's `cache` option), so the plugin calls the compiled ones. The values are the same
expressions evaluated by the same operations in C instead of CasADi's virtual machine.

No compiler or a failed build is an `ocp.build_cache.BuildError` (one line); nothing falls back silently.
"""
from __future__ import annotations

import time
from pathlib import Path

import casadi as ca

from ocp.compiled import build_info, compiled_all

# The functions worth compiling: those called once or more per iteration. nlp_f is m_N (one instruction);
# nlp_grad runs once, after the solve, for the multipliers.
COMPILED = ("nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


def nlpsol(name: str, plugin: str, problem: dict, opts: dict, compiled: bool = False):
    """(nlpsol Function, build facts). compiled: run the plugin's COMPILED functions as generated C; the
    facts then name each function's instructions and, for a fresh build, its generate and compile seconds."""
    S = ca.nlpsol(name, plugin, problem, opts)
    if not compiled:
        return S, {}
    t0 = time.perf_counter()
    funs = [S.get_function(n) for n in COMPILED if n in S.get_function()]
    fresh = {f.name(): build_info(f)["folder"] is None for f in funs}
    built = compiled_all(funs)
    S = ca.nlpsol(name, plugin, problem, {**opts, "cache": {f.name(): b for f, b in zip(funs, built)}})
    facts = {"compiled": {f.name(): {"instructions": int(f.n_instructions()), "built_now": fresh[f.name()],
                                     **_build_facts(f)} for f in funs},
             "compile_s": time.perf_counter() - t0}
    return S, facts


def _build_facts(fun) -> dict:
    """What building fun's library took, as the cache recorded it when it was built (once per expression)."""
    info = build_info(fun)
    facts = {k: info[k] for k in ("generate_s", "compile_s", "source_bytes") if k in info}
    if info.get("folder"):
        facts["build"] = Path(info["folder"]).name  # the cache key's digest: one library, however many users
    return facts
