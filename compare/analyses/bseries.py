"""The principal local error of a Runge-Kutta step from its B-series (paper eq. (lte_bseries_order5)).

For a scheme of order p applied to x' = g(x),

    Psi_h(x) - Phi_h(x) = h^(p+1) sum_{|t| = p+1} (1/sigma(t)) (Phi(t) - 1/gamma(t)) F(t)(x) + O(h^(p+2)),

numerical minus exact (the sign `ocp.properties.bseries_error_coefficients` uses). The elementary
differentials are built recursively on the trees of `ocp.properties` (a tree is the sorted tuple of its
children; the single vertex is ()):

    F(())(x) = g(x),     F((t_1, ..., t_m))(x) = g^(m)(x)[F(t_1)(x), ..., F(t_m)(x)],

where the m-linear derivative g^(m)(x)[v_1, ..., v_m] is obtained by automatic differentiation (CasADi SX):
m nested directional derivatives with independent direction symbols. Only the values of the children's
F at x enter, so each F(t)(x) is one evaluation of one compiled function.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ocp.properties import bseries_error_coefficients, numeric, rk_order, tree_order


class ElementaryDifferentials:
    """F(t)(x) for a CasADi field g: (x, *params) -> g(x; params) (n-vector), one point at a time.

    The parameters (here the held control u_k and the dilation s) are inputs of the compiled derivative
    functions, so they are built once and serve every interval."""

    def __init__(self, g: ca.Function):
        self.g = g
        self.n = g.size1_in(0)
        self._params = [ca.SX.sym(f"p{i}", g.sparsity_in(i)) for i in range(1, g.n_in())]
        self._D = {}  # m -> Function(x, params..., v_1..v_m) -> g^(m)(x)[v_1..v_m]

    def derivative(self, m: int) -> ca.Function:
        if m not in self._D:
            x = ca.SX.sym("x", self.n)
            vs = [ca.SX.sym(f"v{i}", self.n) for i in range(m)]
            e = self.g(x, *self._params)
            for v in vs:  # each pass differentiates once more along an independent direction
                e = ca.jtimes(e, x, v)
            self._D[m] = ca.Function(f"D{m}g", [x, *self._params, *vs], [e])
        return self._D[m]

    def at(self, x, trees, params=()) -> dict:
        """{tree: F(tree)(x)} for the given trees and all their subtrees."""
        x = np.asarray(x, float).ravel()
        params = [np.asarray(p, float) for p in params]
        memo: dict = {}

        def F(t):
            if t not in memo:
                args = [F(ch) for ch in t]
                memo[t] = np.asarray(self.derivative(len(t))(x, *params, *args)).ravel()
            return memo[t]

        for t in trees:
            F(t)
        return memo


def principal_error_coefficients(method, order: int | None = None) -> list:
    """[(tree, (Phi(t) - 1/gamma(t)) / sigma(t) as a float)] for the trees of order p+1 (or `order`)."""
    q = (rk_order(method) + 1) if order is None else order
    return [(t, numeric(e) / sigma) for t, sigma, _gamma, e in bseries_error_coefficients(method, q)]


def principal_error(method, g: ca.Function, x, h: float, diffs: ElementaryDifferentials | None = None,
                    order: int | None = None, params=()) -> np.ndarray:
    """h^q sum_{|t|=q} (1/sigma)(Phi - 1/gamma) F(t)(x), q = p+1: the leading term of Psi_h - Phi_h."""
    coeffs = principal_error_coefficients(method, order)
    diffs = diffs or ElementaryDifferentials(g)
    F = diffs.at(x, [t for t, _ in coeffs], params)
    q = tree_order(coeffs[0][0])
    return h ** q * sum(c * F[t] for t, c in coeffs)
