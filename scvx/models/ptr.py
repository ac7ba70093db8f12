"""Penalized trajectory refinement (Reynolds, Malyuta, Szmuk, Acikmese): the trust region as the proximal
term w_tr ||dz / scale||^2 in the subproblem's objective (only a wide safety box, ptr_radius, stays),
every solved step taken, converged when the scaled step is at most ptr_step_tol and the candidate
satisfies the dynamics to feas_tol.
"""
from __future__ import annotations

import numpy as np

from ..step import move
from .first_order import FirstOrder


class PTR(FirstOrder):
    name = "ptr"

    def start(self, st, o) -> None:
        st.eta = o.ptr_radius

    def quadratic(self, L, st, vals, o, rec):
        nf = L.n_free
        return [None] * len(L.lin.blocks), None, 2.0 * o.ptr_weight / L.scale_free ** 2, np.zeros(nf)

    def converged(self, st, c, o, rec) -> bool:
        feasible_c = bool(np.all(np.isfinite(c.g)) and np.max(np.abs(c.g)) <= o.feas_tol)
        if not (rec.step <= o.ptr_step_tol and feasible_c):
            return False
        move(st, c)
        rec.accepted, rec.radius_next = True, st.eta
        return True

    def accept(self, st, c, o) -> bool:
        return bool(np.isfinite(c.J))

    def update_radius(self, st, c, o, rec) -> None:
        return
