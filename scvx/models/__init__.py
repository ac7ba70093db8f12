"""The convex models of the SCP, one module each; `[algorithm] variant` names one.

A model gives the loop (scvx/solver.py) its quadratic part of the subproblem's objective, its step rule
(accept, radius), its convergence test and what it takes from an accepted step:

* "scvx" (first_order.py): no quadratic part; box trust region; accept when rho >= rho0; radius by rho.
* "second-order" (second_order.py): P = repair(theta H + sigma J^T J), H the Hessian of the Lagrangian of
  the nonconvex rows with the last accepted subproblem's multipliers; a step rated below rho2 gets one
  second-order correction; the first-order KKT residual of the step joins the convergence test.
* "ptr" (ptr.py): no radius (a wide safety box), the proximal term w_tr ||dz / scale||^2 in P, every
  solved step taken; converged when the scaled step is below ptr_step_tol and the dynamics hold.
"""
from __future__ import annotations

from .first_order import FirstOrder
from .ptr import PTR
from .second_order import SecondOrder

MODELS = {m.name: m for m in (FirstOrder(), SecondOrder(), PTR())}


def model_for(o):
    """The model the options' [algorithm] variant names."""
    return MODELS[o.algorithm]
