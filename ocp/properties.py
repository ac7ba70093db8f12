"""Properties of the schemes in `ocp.methods`, computed from their coefficients (nothing is typed in).

Runge-Kutta: classical order from the rooted-tree conditions Phi(t) = 1/gamma(t), the symplecticity
residual b_i a_ij + b_j a_ji - b_i b_j, the stability function R(z), A-/L-stability, the real stability
interval of explicit schemes, and the number of f-evaluations per interval.
BDF: order and error constant from C_q, zero-stability from the roots of rho, and the A(alpha) angle from
the boundary locus.

Exact tableaux (strings built from rationals and sqrt) are evaluated exactly with sympy, so "symplectic"
and "order p" are exact statements there. A tableau that carries float reprs (dop853) is evaluated in
float64 with tolerance 1e-12 (order) / 1e-14 (symplecticity).
Every public function is cached on the (frozen, hashable) method object.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import sympy

from .methods import BDF, RungeKutta

ORDER_TOL = 1e-12      # float tableaux: |Phi - 1/gamma| below this counts as satisfied
SYMPLECTIC_TOL = 1e-14
z, y = sympy.symbols("z y")


# ---------------------------------------------------------------------------------------------------------
# Rooted trees. A tree is the sorted tuple of its children's trees; the single vertex tau is ().
# Sorting the children makes equal (isomorphic) trees equal tuples, so sets and caches work directly.

def _canon(children) -> tuple:
    return tuple(sorted(children))


def _grow(t: tuple):
    """All trees obtained from t by attaching one new leaf to one of its vertices."""
    yield _canon(t + ((),))
    for i, child in enumerate(t):
        for grown in _grow(child):
            yield _canon(t[:i] + (grown,) + t[i + 1:])


@lru_cache(maxsize=None)
def _trees_of_order(n: int) -> tuple:
    if n == 1:
        return ((),)
    grown = {g for t in _trees_of_order(n - 1) for g in _grow(t)}
    return tuple(sorted(grown, key=lambda t: tree_label(t)))


def rooted_trees(max_order: int) -> list:
    """All rooted trees of order 1..max_order (counts 1, 1, 2, 4, 9, 20, 48, 115, 286, ...)."""
    return [t for n in range(1, max_order + 1) for t in _trees_of_order(n)]


@lru_cache(maxsize=None)
def tree_order(t: tuple) -> int:
    return 1 + sum(tree_order(ch) for ch in t)


@lru_cache(maxsize=None)
def symmetry(t: tuple) -> int:
    """sigma(t): the order of the automorphism group; m identical subtrees contribute m! sigma^m."""
    out = 1
    for ch in set(t):
        m = t.count(ch)
        out *= math.factorial(m) * symmetry(ch) ** m
    return out


@lru_cache(maxsize=None)
def density(t: tuple) -> int:
    """gamma(t) = |t| * prod gamma(children); the exact flow has Phi(t) = 1/gamma(t)."""
    return tree_order(t) * math.prod(density(ch) for ch in t)


@lru_cache(maxsize=None)
def tree_label(t: tuple) -> str:
    """Bracket notation of integrators.md §7: tau, [t1,...,tm], smaller subtrees first."""
    if not t:
        return "τ"
    kids = sorted(t, key=lambda ch: (tree_order(ch), tree_label(ch)))
    return "[" + ",".join(tree_label(ch) for ch in kids) + "]"


def _is_sympy(M) -> bool:
    return isinstance(M, sympy.MatrixBase)


def _stage_weights(t, A, c, memo):
    """Phi_i(t) as a column: 1 for tau, prod_k (A Phi(t_k))_i otherwise (A 1 = c for a leaf child)."""
    if t in memo:
        return memo[t]
    exact = _is_sympy(A)
    g = sympy.ones(A.shape[0], 1) if exact else np.ones(A.shape[0])
    for ch in t:
        if not ch:
            v = c
        else:
            w = _stage_weights(ch, A, c, memo)
            v = A * w if exact else A @ w
        g = g.multiply_elementwise(v).applyfunc(sympy.expand) if exact else g * v
    memo[t] = g
    return g


def elementary_weight(t, A, b, c, memo=None):
    """Phi(t) = sum_i b_i Phi_i(t); sympy Matrices (b, c columns) give exact values, numpy arrays floats."""
    if _is_sympy(A):
        c = sympy.Matrix(list(c))  # accept rows or columns
        g = _stage_weights(t, A, c, {} if memo is None else memo)
        return sympy.expand(sum(bi * gi for bi, gi in zip(b, g)))
    return float(np.asarray(b) @ _stage_weights(t, A, np.asarray(c), {} if memo is None else memo))


# ---------------------------------------------------------------------------------------------------------
# Tableaux as exact sympy matrices (or float64 when the strings are float reprs).

def _is_exact(method) -> bool:
    if isinstance(method, RungeKutta):
        return method.exact
    return not any(sympy.sympify(s).atoms(sympy.Float) for s in [*method.alpha, method.beta])


def _tableau(method: RungeKutta):
    if method.exact:
        return method.A_exact, method.b_exact, method.c_exact
    return method.A_float, method.b_float, method.c_float


def _is_zero(expr, tol=ORDER_TOL) -> bool:
    """Exact zero test for sympy numbers (expand, then a high-precision look before simplify); tol for floats."""
    if not isinstance(expr, sympy.Basic):
        return abs(expr) < tol
    e = sympy.expand(expr)
    if e == 0:
        return True
    if abs(complex(e.evalf(50))) > 1e-40:
        return False
    return sympy.simplify(e) == 0


def numeric(expr) -> float:
    """A coefficient (a sympy expression or a plain number) as a float: the real part, to 30 digits."""
    return float(expr) if not isinstance(expr, sympy.Basic) else float(sympy.re(expr.evalf(30)))


@lru_cache(maxsize=None)
def _order_residuals(method: RungeKutta, order: int) -> tuple:
    """(tree, Phi(t) - 1/gamma(t)) for all trees of one order, exact where the tableau is."""
    A, b, c = _tableau(method)
    memo = _memo(method)
    exact = _is_exact(method)
    return tuple((t, elementary_weight(t, A, b, c, memo) - (sympy.Rational(1, density(t)) if exact else 1 / density(t)))
                 for t in _trees_of_order(order))


@lru_cache(maxsize=None)
def _memo(method) -> dict:
    return {}  # Phi_i(t) shared across orders: Phi_i of a tree reuses those of its subtrees


def bseries_error_coefficients(method: RungeKutta, order: int) -> list:
    """[(tree, sigma, gamma, Phi - 1/gamma)] for every tree of `order`. For a method of order order-1, the
    local error numerical - exact is h^order sum_t (Phi - 1/gamma)/sigma F(t)(y0) + O(h^(order+1))."""
    return [(t, symmetry(t), density(t), e) for t, e in _order_residuals(method, order)]


def order_conditions_hold(method: RungeKutta, order: int) -> bool:
    return all(_is_zero(e) for _, e in _order_residuals(method, order))


@lru_cache(maxsize=None)
def rk_order(method: RungeKutta, max_order: int = 9) -> int:
    """Largest p <= max_order such that Phi(t) = 1/gamma(t) for all trees of order <= p."""
    p = 0
    while p < max_order and order_conditions_hold(method, p + 1):
        p += 1
    return p


# ---------------------------------------------------------------------------------------------------------
# Symplecticity (Cooper / Sanz-Serna): M = diag(b) A + A^T diag(b) - b b^T = 0. For RK methods this is also
# exactly the condition for preserving every quadratic invariant, which is what the paper needs for |q|^2.

@lru_cache(maxsize=None)
def _symplecticity_matrix(method: RungeKutta):
    A, b, _ = _tableau(method)
    if _is_sympy(A):
        D = sympy.diag(*b)
        return (D * A + A.T * D - b * b.T).applyfunc(sympy.expand)
    return np.diag(b) @ A + A.T @ np.diag(b) - np.outer(b, b)


def symplecticity_residual(method: RungeKutta) -> float:
    M = _symplecticity_matrix(method)
    return max(abs(numeric(m)) for m in M) if _is_sympy(M) else float(np.max(np.abs(M)))


@lru_cache(maxsize=None)
def is_symplectic(method: RungeKutta) -> bool:
    M = _symplecticity_matrix(method)
    return all(_is_zero(m) for m in M) if _is_sympy(M) else symplecticity_residual(method) < SYMPLECTIC_TOL


def preserves_quadratic_invariants(method: RungeKutta) -> bool:
    return is_symplectic(method)  # Cooper 1987: same condition for RK methods


# ---------------------------------------------------------------------------------------------------------
# Linear stability: R(z) = P(z)/Q(z), P = det(I - zA + z 1 b^T), Q = det(I - zA).

def method_type(method) -> str:
    if isinstance(method, BDF):
        return "multistep"
    A = method.A_float
    return "explicit" if np.all(np.triu(A) == 0.0) else "implicit"


@lru_cache(maxsize=None)
def stability_polynomials(method: RungeKutta) -> tuple:
    """(P, Q) as sympy Polys in z, common factors cancelled, P(0) = Q(0) = 1."""
    A, b, _ = _tableau(method)
    s = len(method.b)
    if method_type(method) == "explicit":
        # A is nilpotent, so R(z) = 1 + sum_j z^j b^T A^(j-1) 1 exactly; avoids a symbolic 12x12 det.
        coeffs, v = [1], (sympy.ones(s, 1) if _is_sympy(A) else np.ones(s))
        for _ in range(s):
            coeffs.append(sympy.expand((b.T * v)[0]) if _is_sympy(A) else sympy.Float(float(b @ v), 17))
            v = (A * v).applyfunc(sympy.expand) if _is_sympy(A) else A @ v
        P = sympy.Poly(sum(cf * z ** j for j, cf in enumerate(coeffs)), z)
        return P, sympy.Poly(1, z)
    I, e = sympy.eye(s), sympy.ones(s, 1)
    As, bs = sympy.Matrix(A), sympy.Matrix(b)
    P = sympy.expand((I - z * As + z * e * bs.T).det(method="berkowitz"))
    Q = sympy.expand((I - z * As).det(method="berkowitz"))
    num, den = sympy.fraction(sympy.cancel(P / Q, extension=True))
    num, den = sympy.Poly(num, z), sympy.Poly(den, z)
    q0 = den.eval(0)
    return sympy.Poly(sympy.expand(num.as_expr() / q0), z), sympy.Poly(sympy.expand(den.as_expr() / q0), z)


@lru_cache(maxsize=None)
def stability_function(method: RungeKutta):
    P, Q = stability_polynomials(method)
    return sympy.simplify(P.as_expr() / Q.as_expr())


def _float_coeffs(p: sympy.Poly) -> np.ndarray:
    return np.array([numeric(cf) for cf in p.all_coeffs()])  # highest degree first, numpy order


def stability_at_infinity(method: RungeKutta):
    P, Q = stability_polynomials(method)
    if P.degree() < Q.degree():
        return sympy.Integer(0)
    if P.degree() > Q.degree():
        return sympy.oo
    return sympy.nsimplify(sympy.simplify(P.LC() / Q.LC()))


@lru_cache(maxsize=None)
def e_polynomial(method: RungeKutta) -> sympy.Poly:
    """E(y) = |Q(iy)|^2 - |P(iy)|^2 (real, even in y); |R(iy)| <= 1 on the imaginary axis iff E >= 0."""
    P, Q = (p.as_expr() for p in stability_polynomials(method))
    E = sympy.expand(Q.subs(z, sympy.I * y) * Q.subs(z, -sympy.I * y) - P.subs(z, sympy.I * y) * P.subs(z, -sympy.I * y))
    return sympy.Poly(E, y)


def _nonnegative_on_reals(E: sympy.Poly) -> bool:
    if E.is_zero:
        return True
    c = _float_coeffs(E)
    scale = np.max(np.abs(c))

    def zero(cf):  # exact coefficients are tested exactly, float ones relative to the largest
        return abs(numeric(cf)) < 1e-12 * scale if cf.atoms(sympy.Float) else _is_zero(cf)

    if all(zero(cf) or numeric(cf) > 0 for cf in E.all_coeffs()):
        return True  # only even powers appear, so nonnegative coefficients are sufficient
    if numeric(E.LC()) < 0:
        return False
    # Otherwise: the minimum of a polynomial with positive leading coefficient sits at a real critical point.
    crit = [r.real for r in np.roots(np.polyder(c)) if abs(r.imag) < 1e-9 * max(1.0, abs(r))] + [0.0]
    return min(np.polyval(c, x) for x in crit) >= -1e-12 * scale


@lru_cache(maxsize=None)
def is_a_stable(method) -> bool:
    """R analytic in Re z <= 0 (all poles in the open right half-plane) and |R(iy)| <= 1 (E(y) >= 0).
    By the maximum principle this is |R| <= 1 on the whole left half-plane."""
    if isinstance(method, BDF):
        return a_alpha_angle(method) >= 90.0
    if method_type(method) == "explicit":
        return False  # R is a non-constant polynomial, unbounded on C^-
    _, Q = stability_polynomials(method)
    poles_ok = Q.degree() == 0 or all(r.real > 1e-12 for r in np.roots(_float_coeffs(Q)))
    return poles_ok and _nonnegative_on_reals(e_polynomial(method))


def is_l_stable(method) -> bool:
    """A-stable and R(inf) = 0. For BDF, sigma = beta zeta^k has only zero roots, so the roots of
    rho - z sigma tend to 0 as z -> inf (stiff decay) and L-stability reduces to A-stability."""
    if isinstance(method, BDF):
        return is_a_stable(method)
    return is_a_stable(method) and stability_at_infinity(method) == 0


@lru_cache(maxsize=None)
def real_stability_interval(method: RungeKutta):
    """Left end x* < 0 of the largest interval [x*, 0] on which |R(x)| <= 1 (explicit methods only)."""
    if method_type(method) != "explicit":
        return None
    P, _ = stability_polynomials(method)
    c = _float_coeffs(P)
    R = np.poly1d(c)
    cands = []
    for shift in (1.0, -1.0):  # |R| = 1 where R = 1 or R = -1
        for r in np.roots(np.polysub(c, [shift])):
            if abs(r.imag) < 1e-7 and r.real < -1e-9:
                x = r.real
                for _ in range(3):  # polish the float root with Newton
                    d = R.deriv()(x)
                    x = x - (R(x) - shift) / d if d != 0 else x
                cands.append(x)
    # Walk left from 0: the end is the first |R| = 1 crossing beyond which |R| exceeds 1 (skip tangencies).
    for x in sorted(cands, reverse=True):
        if abs(R(x - 1e-6 * max(1.0, abs(x)))) > 1.0:
            return float(x)
    return -math.inf


def stiffly_accurate(method: RungeKutta) -> bool:
    A, b, _ = _tableau(method)
    return all(_is_zero(A[A.shape[0] - 1, j] - b[j]) for j in range(len(method.b)))


def function_evaluations(method) -> int:
    """New f-evaluations per interval (what the paper's 'Stages' column counts).

    Trailing stages with b_i = 0 that no later used stage needs are dropped (DoPri5: its 7th, FSAL stage
    only serves the error estimate, 7 -> 6). If the first stage is Y_1 = x_k (first row of A zero) and the
    remaining method is stiffly accurate with c_s = 1, the last stage is x_{k+1}, so f(Y_1) was already
    evaluated by the previous interval and is not new (trapezoid 2 -> 1, TR-BDF2 3 -> 2, Lobatto IIIA 3 -> 2).
    NB: the paper's Table I counts Lobatto IIIA as 3 (it lifts all three stages); trapezoid it counts as 1.
    BDF: one new f per step.
    """
    if isinstance(method, BDF):
        return 1
    A, b, c = _tableau(method)
    s = len(method.b)
    used = [False] * s
    for i in reversed(range(s)):
        used[i] = not _is_zero(b[i]) or any(used[j] and not _is_zero(A[j, i]) for j in range(i + 1, s))
    n = s
    while n > 0 and not used[n - 1]:
        n -= 1
    first_is_node = all(_is_zero(A[0, j]) for j in range(s))
    last_is_node = all(_is_zero(A[n - 1, j] - b[j]) for j in range(s)) and _is_zero(c[n - 1] - 1)
    return n - 1 if n > 1 and first_is_node and last_is_node else n


# ---------------------------------------------------------------------------------------------------------
# BDF / linear multistep: sum_j alpha_j x_{n+j} = h beta f_{n+k}, rho(zeta) = sum alpha_j zeta^j,
# sigma(zeta) = beta zeta^k.

def _lmm(method: BDF):
    return [sympy.sympify(a) for a in method.alpha], sympy.sympify(method.beta)


def lmm_error_coefficients(method: BDF, q_max: int) -> list:
    """C_q = sum_j alpha_j j^q - q beta k^(q-1), q = 0..q_max (C_0 = sum alpha_j)."""
    alpha, beta = _lmm(method)
    k = method.k
    return [sympy.nsimplify(sum(a * sympy.Integer(j) ** q for j, a in enumerate(alpha))
                            - (q * beta * sympy.Integer(k) ** (q - 1) if q > 0 else 0)) for q in range(q_max + 1)]


@lru_cache(maxsize=None)
def lmm_order(method: BDF) -> int:
    # Dahlquist's barrier bounds a zero-stable k-step order by k+2, so C_0..C_(k+3) decide it.
    C = lmm_error_coefficients(method, method.k + 3)
    p = -1
    while p + 1 < len(C) and _is_zero(C[p + 1]):
        p += 1
    return p


def lmm_error_constant(method: BDF):
    p = lmm_order(method)
    C = lmm_error_coefficients(method, p + 1)[p + 1]
    return sympy.nsimplify(C / (sympy.factorial(p + 1) * _lmm(method)[1]))  # sigma(1) = beta


def rho_roots(method: BDF) -> np.ndarray:
    return np.roots(method.alpha_float[::-1])


@lru_cache(maxsize=None)
def zero_stable(method: BDF) -> bool:
    """Root condition: rho(1) = 0 with 1 a simple root (checked exactly) and all spurious roots |zeta| < 1."""
    alpha, _ = _lmm(method)
    zeta = sympy.Symbol("zeta")
    rho = sympy.Poly(sum(a * zeta ** j for j, a in enumerate(alpha)), zeta)
    if not _is_zero(rho.eval(1)) or _is_zero(rho.diff(zeta).eval(1)):
        return False
    spurious, rem = sympy.div(rho, sympy.Poly(zeta - 1, zeta))
    assert rem.is_zero
    return bool(spurious.degree() == 0 or np.all(np.abs(np.roots(_float_coeffs(spurious))) < 1 - 1e-9))


@lru_cache(maxsize=None)
def a_alpha_angle(method: BDF) -> float:
    """A(alpha) angle in degrees: the widest sector |arg(-z)| < alpha avoiding the boundary locus
    z(theta) = rho(e^{i theta})/sigma(e^{i theta}) (the unstable region of BDF is bounded by it).
    alpha = min over theta of the angle between z(theta) and the negative real axis, capped at 90."""
    from scipy.optimize import minimize_scalar

    a, beta, k = method.alpha_float, method.beta_float, method.k

    def angle(th):
        w = np.exp(1j * np.asarray(th, dtype=float))
        zt = np.polyval(a[::-1], w) / (beta * w ** k)
        return np.arctan2(np.abs(zt.imag), -zt.real)  # in [0, pi]; > pi/2 for Re z > 0

    th = np.linspace(1e-6, np.pi, 200001)  # conjugate symmetry: theta in (0, pi] is enough
    vals = angle(th)
    i = int(np.argmin(vals))
    lo, hi = th[max(i - 1, 0)], th[min(i + 1, len(th) - 1)]
    best = minimize_scalar(angle, bounds=(lo, hi), method="bounded", options={"xatol": 1e-14})
    return float(min(90.0, math.degrees(min(vals[i], best.fun))))


# ---------------------------------------------------------------------------------------------------------

def properties(method) -> dict:
    """One row of the property table. Not-applicable entries are None (BDF has no tableau)."""
    return dict(_properties(method))  # a copy: callers may edit it without poisoning the cache


@lru_cache(maxsize=None)
def _properties(method) -> dict:
    if isinstance(method, BDF):
        return dict(id=method.id, name=method.name, type="multistep", order=lmm_order(method), stages=1,
                    symplectic=False, a_stable=is_a_stable(method), a_alpha_deg=a_alpha_angle(method),
                    l_stable=is_l_stable(method), stiffly_accurate=None, quadratic_invariants=False,
                    symplecticity_residual=None, stability_function=None, real_stability_interval=None)
    a_stable = is_a_stable(method)
    return dict(id=method.id, name=method.name, type=method_type(method), order=rk_order(method),
                stages=function_evaluations(method), symplectic=is_symplectic(method), a_stable=a_stable,
                a_alpha_deg=90.0 if a_stable else None, l_stable=is_l_stable(method),
                stiffly_accurate=stiffly_accurate(method), quadratic_invariants=preserves_quadratic_invariants(method),
                symplecticity_residual=symplecticity_residual(method), stability_function=str(stability_function(method)),
                real_stability_interval=real_stability_interval(method))
