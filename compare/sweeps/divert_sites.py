"""The divert benchmark's sites, as the sweep (`compare.divert`) and its report (`compare.divert_report`)
both read them: where a site puts the landing. (The stored limit file is checked by the store,
`compare.store.records.check_limit`, as every record kind is.)
"""
from __future__ import annotations

import numpy as np


def site_problem(problem, distance: float):
    """The problem with its landing site moved `distance` across range (inertial +z) from the nominal site."""
    r = np.array(problem.r_final, float)
    r[2] += float(distance)
    return problem.with_target(r)
