"""Warm-solve timing of SCvx on one transcription (the CLI reports it)."""
from __future__ import annotations

import numpy as np

from .solver import solve_from as solve


def bench(transcription, repeats: int = 5, guess=None, options=None) -> dict:
    """Warm-solve timing: median/min/max wall seconds over `repeats` solves and Clarabel's share.

    One untimed solve first builds and warms the cached subproblem (its `build_s` is reported), so the
    timed solves are warm. The share is time inside Clarabel (data update + solve) over the wall time.
    """
    if int(repeats) < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    import time

    t0 = time.perf_counter()
    first = solve(transcription, guess, options)  # builds (once per transcription) and warms up
    cold = time.perf_counter() - t0
    walls, shares, sols = [], [], []
    for _ in range(int(repeats)):
        sol = solve(transcription, guess, options)
        walls.append(sol.stats["wall_s"])
        shares.append(sol.stats["time_in_clarabel_s"] / sol.stats["wall_s"])
        sols.append(sol)
    last = sols[-1] if sols else first
    return {"median_s": float(np.median(walls)), "min_s": float(np.min(walls)), "max_s": float(np.max(walls)),
            "clarabel_share": float(np.median(shares)), "outside_share": 1.0 - float(np.median(shares)),
            "cold_build_s": cold, "repeats": int(repeats), "build_s": first.stats["build_s"],
            "status": last.status, "iterations": last.stats["iterations"], "m_final": last.m_final,
            "t_final": last.t_final, "max_dyn_violation": last.stats["max_dyn_violation"]}
