"""The SCvx -> Ipopt pipeline: SCvx to a loose tolerance, then Ipopt's exact-Hessian phase warm-started
from its answer. It lives in `compare` because it is the only place that may use both families.

Why: SCvx's first-order model finds a basin quickly and then crawls along this problem's flat valleys;
Ipopt's exact Hessian finishes in a few iterations what SCvx needs hundreds for, and a warm start skips the
limited-memory phase Ipopt needs from a straight-line guess. The answer is Ipopt's (a KKT point at Ipopt's
tolerance); the statistics add both stages and keep each apart in `stats["stages"]`.
"""
from __future__ import annotations

import copy

import numpy as np

from ocp.config import ConfigError, config_path, load_toml, short
from ocp.solution import Solution, best_of
from ocp.problem import starting_set
from ocp.solver import STAT_KEYS, check_call

from compare import solvers

_SUM_KEYS = ("iterations", "wall_s", "build_s", "eval_s", "other_s")


class PipelineSolver:
    name = "pipeline"
    label = "SCvx→Ipopt"

    def load_options(self, path: str | None = None, **overrides) -> dict:
        """{"scvx": SCvx options with the [scvx] overrides of configs/pipeline.toml, "ipopt": Ipopt's}."""
        path = path or "pipeline.toml"
        d = load_toml(config_path(path))
        unknown = set(d) - {"scvx"}
        if unknown:
            raise ConfigError(f"unknown config key '{sorted(unknown)[0]}' in {path} (allowed: scvx)")
        if not isinstance(d.get("scvx", {}), dict):
            raise ConfigError(f"config key 'scvx' in {path} must be a table of scvx.toml overrides")
        scvx_over = dict(d.get("scvx", {}))
        scvx_over.update({k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("scvx.")})
        ipopt_over = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("ipopt.")}
        bad = [k for k in overrides if not k.startswith(("scvx.", "ipopt."))]
        if bad:
            raise ConfigError(f"unknown pipeline option {short(bad[0])} (use 'scvx.<name>' or 'ipopt.<dotted key>')")
        try:
            scvx_options = solvers.get("scvx-fo").load_options(**scvx_over)
        except ConfigError as exc:  # SCvx names its own key (convergence.max_iter for [scvx] max_iter)
            raise ConfigError(f"{config_path(path)}: [scvx] holds overrides of scvx.toml: {exc}") from None
        return {"scvx": scvx_options, "ipopt": solvers.get("ipopt").load_options(**ipopt_over)}

    def solve(self, transcription, guess=None, options=None, warm: bool = False) -> Solution:
        check_call(options, warm)
        o = options if options is not None else self.load_options()
        if guess is not None:
            return self._solve_from(transcription, guess, o, "warm" if warm else "given")
        ms = o["ipopt"]["multistart"]  # the study's one set (configs/study.toml), as both families use it
        runs = [self._solve_from(transcription, g, o, label)
                for label, g in starting_set(transcription.problem, ms["s"], ms["lateral_thrust"])]
        return best_of(runs, "max_violation")

    def _solve_from(self, tr, guess, o, label) -> Solution:
        first = solvers.get("scvx-fo").solve(tr, guess, o["scvx"])
        stage1 = {k: first.stats.get(k) for k in (*STAT_KEYS, "status")}
        if not (np.all(np.isfinite(first.X)) and np.all(np.isfinite(first.U)) and np.isfinite(first.s)):
            first.stats["stages"] = {"scvx": stage1}
            first.solver, first.guess = self.name, label
            return first
        sol = solvers.get("ipopt").solve(tr, guess=first, options=o["ipopt"], warm=True)
        stage2 = {k: sol.stats.get(k) for k in (*STAT_KEYS, "status")}
        stats = dict(sol.stats)
        for k in _SUM_KEYS:
            stats[k] = float((first.stats.get(k) or 0.0) + (sol.stats.get(k) or 0.0))
        stats["iterations"] = int(stats["iterations"])
        stats["stages"] = {"scvx": stage1, "ipopt": stage2}
        return Solution(method=sol.method, solver=self.name, objective_name=sol.objective_name, status=sol.status,
                        success=sol.success, X=sol.X, U=sol.U, s=sol.s, Y=sol.Y, objective=sol.objective,
                        stats=stats, history=first.history, options=_recorded(o),
                        transcription=sol.transcription, guess=label)


def _recorded(o: dict) -> dict:
    """The pipeline's options as a Solution records them (SCvx's frozen options as their dict)."""
    return {k: (v.to_dict() if hasattr(v, "to_dict") else copy.deepcopy(v)) for k, v in o.items()}


PIPELINE = PipelineSolver()
