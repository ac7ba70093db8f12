"""The divert benchmark's sites, as the sweep (`compare.divert`) and its report (`compare.divert_report`)
both read them: where a site puts the landing, and the stored feasibility limit on a site's distance.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from compare.store import provenance

LIMIT_KEYS = ("method", "solver", "last_feasible", "first_infeasible", "limit", "half_width", "steps")


def site_problem(problem, distance: float):
    """The problem with its landing site moved `distance` across range (inertial +z) from the nominal site."""
    r = np.array(problem.r_final, float)
    r[2] += float(distance)
    return problem.with_target(r)


def check_limit(path: Path) -> dict:
    """A stored limit.json, checked: an object with the bracket's keys as finite numbers (or a failure)."""
    rec = provenance.read_record(path)
    if provenance.is_failed(rec):
        return rec
    missing = [k for k in LIMIT_KEYS if k not in rec]
    if missing:
        raise provenance.BadFile(f"missing keys {', '.join(missing)}")
    for k in ("last_feasible", "first_infeasible", "limit", "half_width"):
        v = rec[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise provenance.BadFile(f"'{k}' = {v!r} is not a finite number")
    if not rec["last_feasible"] < rec["first_infeasible"]:
        raise provenance.BadFile("'last_feasible' is not below 'first_infeasible'")
    return rec
