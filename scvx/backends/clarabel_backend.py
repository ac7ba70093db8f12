"""Clarabel (Goulart & Chen): the interior-point solver the subproblem is written for; updated in place.

Presolve and chordal decomposition are always off, so the solver keeps its memory, symbolic factorization
and equilibration across `update`s (Clarabel refuses an in-place update otherwise).
"""
from __future__ import annotations

import time

import clarabel
import numpy as np

from .base import ConicBackend, ConicResult, check_cones

OK_STATUS = ("Solved", "AlmostSolved")
INFEASIBLE = ("PrimalInfeasible", "AlmostPrimalInfeasible")
_CONE = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT, "soc": clarabel.SecondOrderConeT}


def settings_object(settings: dict):
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.presolve_enable = False
    s.chordal_decomposition_enable = False
    for key, val in settings.items():
        setattr(s, key, val)
    return s


class ClarabelBackend(ConicBackend):
    name = "clarabel"

    def __init__(self):
        self._solver = None
        self._curvature = False

    def setup(self, P, q, A, b, cones, settings: dict) -> None:
        check_cones(cones)
        self._curvature = P.nnz > 0
        self._solver = clarabel.DefaultSolver(P, q, A, b, [_CONE[k](n) for k, n in cones], settings_object(settings))

    def update(self, P_data, q, A_data, b) -> None:
        if P_data is not None and self._curvature:
            self._solver.update(P=P_data, q=q, A=A_data, b=b)
        else:
            self._solver.update(q=q, A=A_data, b=b)

    def solve(self) -> ConicResult:
        t0 = time.perf_counter()
        sol = self._solver.solve()
        solve_s = time.perf_counter() - t0
        status = str(sol.status)
        ok = status in OK_STATUS
        return ConicResult(status, ok, status in INFEASIBLE, np.asarray(sol.x) if ok else None,
                           np.asarray(sol.z) if ok else None, int(sol.iterations), solve_s)
