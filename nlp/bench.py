"""Repeated warm Ipopt solves of one transcription (cold build timed apart)."""
from __future__ import annotations

import statistics
import time

from ocp.problem import straight_line_guess

from .options import load_options
from .solver import solve_from


def bench(tr, repeats: int = 5, options=None, s_guess: float = 5.0, lateral_thrust: float = 0.1) -> dict:
    """Time `repeats` solves from the same symmetry-breaking straight-line guess. The first call builds
    the nlpsol objects (cold); every timed call reuses them (warm)."""
    options = options or load_options()
    z0 = tr.pack(*straight_line_guess(tr.problem, s_guess, lateral_thrust=lateral_thrust))
    t0 = time.perf_counter()
    first = solve_from(tr, z0, options, "bench")
    cold = time.perf_counter() - t0
    walls, sols = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sol = solve_from(tr, z0, options, "bench")
        walls.append(time.perf_counter() - t0)
        sols.append(sol)
    evals = [s.stats["eval_s"] / max(s.stats["solver_wall_s"], 1e-12) for s in sols]
    return {"cold_build_s": cold, "cold_first_solve_s": first.stats["wall_s"], "median_s": statistics.median(walls),
            "min_s": min(walls), "max_s": max(walls), "iterations": sols[-1].stats["iterations"],
            "eval_share": statistics.median(evals), "status": sols[-1].status, "m_final": sols[-1].m_final}
