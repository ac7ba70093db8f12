"""QOCO (Chari & Acikmese 2025), the library: a primal-dual interior-point method for SOCPs with a
quadratic objective, with its own sparse LDL; set up once, its data updated in place between solves.

QOCO's form is  min 1/2 x'Px + c'x  s.t.  A x = b,  G x <=_C h  (C = R_+^l x SOCs): the subproblem's
zero rows are A, b and its other rows G, h. Its duals are Clarabel's split the same way: z_clarabel =
[y; z] (checked in tests/test_backends.py). QOCO has no infeasibility certificate: an infeasible
subproblem ends at its iteration cap or in a numerical error, and is reported as a failure.
"""
from __future__ import annotations

import time

import numpy as np
import qoco
import qoco.qoco_ext

from .base import ConicBackend, ConicResult, RowSplit, check_cones

# "solved inaccurately" (QOCO's step stalled where its reduced tolerances hold) is an answer, as Clarabel's
# AlmostSolved is in the Clarabel back-end and as the generated solver's is (qoco_custom.py).
OK_STATUS = ("QOCO_SOLVED", "QOCO_SOLVED_INACCURATE")


def settings_fields() -> dict:
    """QOCO's settings and their defaults (for the options' checks)."""
    s = qoco.qoco_ext.QOCOSettings()
    qoco.qoco_ext.set_default_settings(s)
    return {k: getattr(s, k) for k in dir(s) if not k.startswith("_")}


class QocoBackend(ConicBackend):
    name = "qoco"

    def __init__(self):
        self._solver = None
        self._split = None
        self._has_P = False

    def setup(self, P, q, A, b, cones, settings: dict) -> None:
        p, l, socs = check_cones(cones)
        self._split = RowSplit(A, p)
        Aeq, G = self._split.top, self._split.bottom
        self._p, self._m = p, G.shape[0]
        self._has_P = P.nnz > 0
        self._solver = qoco.QOCO()
        self._solver.setup(A.shape[1], self._m, p, P if self._has_P else None, np.asarray(q, float),
                           Aeq if p else None, np.asarray(b[:p], float) if p else None, G if self._m else None,
                           np.asarray(b[p:], float), l, len(socs), np.array(socs, np.int32),
                           verbose=0, **settings)

    def update(self, P_data, q, A_data, b) -> None:
        a_eq, g = self._split.values(A_data)
        self._solver.update_vector_data(c=q, b=b[:self._p] if self._p else None, h=b[self._p:])
        self._solver.update_matrix_data(P=P_data if (self._has_P and P_data is not None) else None,
                                        A=a_eq if self._p else None, G=g if self._m else None)

    def solve(self) -> ConicResult:
        t0 = time.perf_counter()
        r = self._solver.solve()
        solve_s = time.perf_counter() - t0
        ok = r.status in OK_STATUS
        z = np.concatenate([np.asarray(r.y), np.asarray(r.z)]) if ok else None
        return ConicResult(r.status, ok, False, np.asarray(r.x).copy() if ok else None, z, int(r.iters), solve_s)
