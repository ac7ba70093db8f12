"""First-order SCvx (Mao, Szmuk & Acikmese 2016/2018): the linear model in a box trust region, rated by
rho = actual / predicted reduction of the merit. The baseline, and the step rule the second-order model
shares: reject when rho < rho0, shrink when rho < rho1, grow when rho >= rho2.

Converged ("converged") when at the reference the model predicts a reduction of at most
eps_abs + eps_rel |J(zr)| and the returned point satisfies the discrete dynamics to feas_tol: the
candidate when it does (and J did not rise beyond that tolerance), else the reference itself.
"""
from __future__ import annotations

import numpy as np

from ..step import move


class FirstOrder:
    name = "scvx"
    correction = False  # no second-order correction step (scvx/models/second_order.py)

    def new_state(self, o):
        """The model's own iteration state (None: it has none)."""
        return None

    def start(self, st, o) -> None:
        """Set what the model owns in a new iteration state."""

    def quadratic(self, L, st, vals, o, rec):
        """(P's interval blocks, the objective's block, P's diagonal, the extra q term) at the reference;
        the first-order model has no quadratic part (its layout has no curvature, this is not called)."""
        raise NotImplementedError("the first-order model has no quadratic part")

    def stationary(self, rec, o) -> bool:
        """The convergence test's extra condition on the step (none here)."""
        return True

    def converged(self, st, c, o, rec) -> bool:
        """The convergence test above (moves to the candidate when it is the answer)."""
        feasible_c = bool(np.all(np.isfinite(c.g)) and np.max(np.abs(c.g)) <= o.feas_tol)
        tol = o.eps_abs + o.eps_rel * abs(st.J)
        if c.predicted > tol:
            return False
        if not self.stationary(rec, o):
            return False
        cand_ok = feasible_c and c.J <= st.J + tol
        if not (cand_ok or np.max(np.abs(st.g)) <= o.feas_tol):
            return False
        if cand_ok:
            st.z, st.g, st.J = c.z, c.g, c.J
        rec.accepted, rec.radius_next = bool(cand_ok), st.eta
        return True

    def accept(self, st, c, o) -> bool:
        """From a reference outside the convex constraints J is blind to that violation: the first solved
        step (which restores them) is taken whatever its rho."""
        return bool(np.isfinite(c.J) and st.outside) or bool(np.isfinite(c.rho) and c.rho >= o.rho0)

    def take_step(self, L, sub, st, c) -> None:
        """The candidate becomes the reference, with what the model takes from its subproblem."""
        move(st, c, L)

    def update_radius(self, st, c, o, rec) -> None:
        if c.rho < o.rho1:
            st.eta *= o.shrink
        elif c.rho >= o.rho2:
            st.eta = min(st.eta * o.grow, o.eta_max)

    def after_step(self, st, c, accepted, o, rec) -> None:
        """Model updates once the step is decided (the second-order model's curvature scale)."""
