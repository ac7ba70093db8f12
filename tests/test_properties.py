"""Checks of ocp.properties against integrators.md (§2, §4.2, §7, appendix), the paper's Table I, and
against the schemes' actual behaviour (one-step maps on linear problems, observed convergence rates)."""
import math

import numpy as np
import pytest
import sympy
from scipy.special import ellipj, ellipk

from ocp import methods as M
from ocp import properties as P

RK_IDS = [i for i in M.ALL_IDS if isinstance(M.get(i), M.RungeKutta)]
BDF_IDS = [i for i in M.ALL_IDS if isinstance(M.get(i), M.BDF)]
z = P.z
S2 = sympy.sqrt(2)

ORDER = dict(bdf4=4, bdf6=6, trapezoidal=2, rk38=4, rk4=4, dopri5=5, rk6=6, avf2=2, avf3=2, gl1=2, trbdf2=2,
             gl2=4, lobatto3a=4, gl3=6, dop853=8)
EVALS = dict(bdf4=1, bdf6=1, trapezoidal=1, rk38=4, rk4=4, dopri5=6, rk6=7, avf2=2, avf3=3, gl1=1, trbdf2=2,
             gl2=2, lobatto3a=2, gl3=3, dop853=12)
SYMPLECTIC = {"gl1", "gl2", "gl3"}
A_STABLE = {"trapezoidal", "avf2", "avf3", "gl1", "trbdf2", "gl2", "lobatto3a", "gl3"}
EXPLICIT = {"rk38", "rk4", "dopri5", "rk6", "dop853"}

# Paper Table I as printed: (Order, Stages, Symplectic, A-stable); "x*" = structure-preserving, "xd" = A(alpha).
TABLE_I = dict(bdf4=(4, 1, "no", "A(alpha)"), bdf6=(6, 1, "no", "A(alpha)"), trapezoidal=(2, 1, "no", "yes"),
               rk38=(4, 4, "no", "no"), rk4=(4, 4, "no", "no"), dopri5=(5, 6, "no", "no"), rk6=(6, 7, "no", "no"),
               avf2=(2, 2, "structure-preserving", "yes"), avf3=(2, 3, "structure-preserving", "yes"),
               gl1=(2, 1, "yes", "yes"), trbdf2=(2, 2, "no", "yes"), gl2=(4, 2, "yes", "yes"),
               lobatto3a=(4, 3, "no", "yes"), gl3=(6, 3, "yes", "yes"))


def m(mid):
    return M.get(mid)


def _exactly_equal(a, b) -> bool:
    return sympy.simplify(sympy.sympify(a) - sympy.sympify(b)) == 0


# ---------------------------------------------------------------------------------------------------- trees

def test_tree_counts_and_invariants():
    assert [len([t for t in P.rooted_trees(9) if P.tree_order(t) == n]) for n in range(1, 10)] == \
        [1, 1, 2, 4, 9, 20, 48, 115, 286]
    trees = P.rooted_trees(8)
    assert len(trees) == len(set(trees)) == 200
    assert len({P.tree_label(t) for t in trees}) == 200  # labels identify trees
    for n in range(1, 9):
        # sum over |t| = n of alpha(t) = n!/(sigma gamma) is (n-1)! (the number of ordered labellings)
        assert sum(sympy.Rational(math.factorial(n), P.symmetry(t) * P.density(t))
                   for t in trees if P.tree_order(t) == n) == math.factorial(n - 1)


ORDER5 = {  # label: (sigma, gamma, RK4 e/sigma, GL2 e/sigma, RK38 e/sigma, LobIIIA e/sigma), integrators.md §7
    "[τ,τ,τ,τ]": (24, 5, "1/2880", "-1/4320", "1/6480", "1/2880"),
    "[τ,τ,[τ]]": (2, 10, "1/480", "-1/720", "-1/720", "1/480"),
    "[τ,[τ,τ]]": (2, 15, "-1/480", "1/720", "1/720", "1/720"),
    "[τ,[[τ]]]": (1, 30, "1/120", "1/720", "1/120", "1/720"),
    "[[τ],[τ]]": (2, 20, "1/160", "-1/1440", "1/360", "1/960"),
    "[[τ,τ,τ]]": (6, 20, "-1/720", "1/1080", "-1/1620", "-1/720"),
    "[[τ,[τ]]]": (1, 40, "-1/240", "1/360", "1/360", "-1/240"),
    "[[[τ,τ]]]": (2, 60, "1/480", "-1/720", "-1/720", "-1/720"),
    "[[[[τ]]]]": (1, 120, "-1/120", "-1/720", "-1/120", "-1/720"),
}


def test_order5_trees_sigma_gamma():
    trees = {P.tree_label(t): t for t in P.rooted_trees(5) if P.tree_order(t) == 5}
    assert set(trees) == set(ORDER5)
    for label, (sigma, gamma, *_) in ORDER5.items():
        assert (P.symmetry(trees[label]), P.density(trees[label])) == (sigma, gamma), label


@pytest.mark.parametrize("col,mid", [(2, "rk4"), (3, "gl2"), (4, "rk38"), (5, "lobatto3a")])
def test_order5_bseries_weights(col, mid):
    rows = P.bseries_error_coefficients(m(mid), 5)
    assert len(rows) == 9
    for t, sigma, gamma, e in rows:
        expected = ORDER5[P.tree_label(t)]
        assert (sigma, gamma) == expected[:2]
        assert _exactly_equal(e / sigma, expected[col]), (mid, P.tree_label(t), e / sigma)


def test_raw_error_coefficients_rk4_gl2():
    order = list(ORDER5)
    raw = {"rk4": "1/120, 1/240, -1/240, 1/120, 1/80, -1/120, -1/240, 1/240, -1/120",
           "gl2": "-1/180, -1/360, 1/360, 1/720, -1/720, 1/180, 1/360, -1/360, -1/720"}
    for mid, s in raw.items():
        got = {P.tree_label(t): e for t, _, _, e in P.bseries_error_coefficients(m(mid), 5)}
        for label, val in zip(order, s.split(",")):
            assert _exactly_equal(got[label], val.strip()), (mid, label)


# ---------------------------------------------------------------------------------------------------- order

@pytest.mark.parametrize("mid", M.ALL_IDS)
def test_order_and_next_order_fails(mid):
    meth = m(mid)
    p = ORDER[mid]
    if mid in BDF_IDS:
        assert P.lmm_order(meth) == p
        C = P.lmm_error_coefficients(meth, p + 1)
        assert all(c == 0 for c in C[:p + 1]) and C[p + 1] != 0
    else:
        assert P.rk_order(meth) == p
        assert all(P.order_conditions_hold(meth, q) for q in range(1, p + 1))
        assert not P.order_conditions_hold(meth, p + 1)


@pytest.mark.parametrize("mid", [i for i in RK_IDS if i != "dop853"])
def test_float_weights_agree_with_exact(mid):
    # The numpy path of elementary_weight (used for dop853) must agree with the exact one.
    meth = m(mid)
    A, b, c = meth.A_float, meth.b_float, meth.c_float
    for t, sigma, gamma, e in (r for q in range(1, ORDER[mid] + 2) for r in P.bseries_error_coefficients(meth, q)):
        assert abs(P.elementary_weight(t, A, b, c) - 1 / gamma - float(e)) < 1e-13


def test_dop853_order_conditions_float():
    meth = m("dop853")
    worst = max(abs(e) for q in range(1, 9) for *_, e in P.bseries_error_coefficients(meth, q))
    assert worst < 1e-14
    nine = [abs(e) for *_, e in P.bseries_error_coefficients(meth, 9)]
    assert len(nine) == 286 and all(r > P.ORDER_TOL for r in nine)  # every order-9 tree fails


@pytest.mark.parametrize("mid", RK_IDS)
def test_row_sums(mid):
    # the order conditions use c for A 1 (integrators.md §1: c = A 1 for all tableaux)
    meth = m(mid)
    assert np.allclose(meth.A_float.sum(axis=1), meth.c_float, atol=1e-15)


# ---------------------------------------------------------------------------------------------------- structure

@pytest.mark.parametrize("mid", RK_IDS)
def test_symplecticity(mid):
    meth = m(mid)
    assert P.is_symplectic(meth) == (mid in SYMPLECTIC)
    assert P.preserves_quadratic_invariants(meth) == (mid in SYMPLECTIC)
    res = P.symplecticity_residual(meth)
    if mid in SYMPLECTIC:
        assert res == 0.0
    else:
        assert res > 1e-2


def test_avf_symplecticity_matrix():
    # integrators.md §6: for AVF, M_ij = b_i b_j (c_i + c_j - 1)
    for mid in ("avf2", "avf3"):
        Mx = P._symplecticity_matrix(m(mid))
        _, b, c = P._tableau(m(mid))
        for i in range(len(b)):
            for j in range(len(b)):
                assert _exactly_equal(Mx[i, j], b[i] * b[j] * (c[i] + c[j] - 1))


@pytest.mark.parametrize("mid", M.ALL_IDS)
def test_method_type_and_evaluations(mid):
    meth = m(mid)
    assert P.method_type(meth) == ("multistep" if mid in BDF_IDS else "explicit" if mid in EXPLICIT else "implicit")
    assert P.function_evaluations(meth) == EVALS[mid]


def test_stiffly_accurate():
    sa = {i for i in RK_IDS if P.stiffly_accurate(m(i))}
    assert sa == {"trapezoidal", "dopri5", "trbdf2", "lobatto3a"}  # DoPri5 through its FSAL row


# ---------------------------------------------------------------------------------------------------- stability

EXPECTED_R = {
    "rk4": sum(z ** j / sympy.factorial(j) for j in range(5)),
    "rk38": sum(z ** j / sympy.factorial(j) for j in range(5)),
    "dopri5": sum(z ** j / sympy.factorial(j) for j in range(6)) + z ** 6 / 600,
    "rk6": sum(z ** j / sympy.factorial(j) for j in range(7)) - z ** 7 / 2160,
    **{i: (2 + z) / (2 - z) for i in ("trapezoidal", "gl1", "avf2", "avf3")},
    "gl2": (12 + 6 * z + z ** 2) / (12 - 6 * z + z ** 2),
    "lobatto3a": (12 + 6 * z + z ** 2) / (12 - 6 * z + z ** 2),
    "gl3": (120 + 60 * z + 12 * z ** 2 + z ** 3) / (120 - 60 * z + 12 * z ** 2 - z ** 3),
    "trbdf2": (1 + (S2 - 1) * z) / (1 + (S2 - 2) * z + (sympy.Rational(3, 2) - S2) * z ** 2),
}
R_INF = dict(trapezoidal=-1, gl1=-1, avf2=-1, avf3=-1, trbdf2=0, gl2=1, lobatto3a=1, gl3=-1)


@pytest.mark.parametrize("mid", list(EXPECTED_R))
def test_stability_function_exact(mid):
    R = P.stability_function(m(mid))
    assert sympy.simplify(R - EXPECTED_R[mid]) == 0
    assert str(R) == P.properties(m(mid))["stability_function"]
    if mid in R_INF:
        assert P.stability_at_infinity(m(mid)) == R_INF[mid]


def test_dop853_stability_polynomial():
    # exp(z) up to z^8 (order 8), then the method's own z^9..z^12 coefficients
    coeffs = P.stability_polynomials(m("dop853"))[0].all_coeffs()[::-1]
    assert len(coeffs) == 13
    for j in range(9):
        assert abs(float(coeffs[j]) - 1 / math.factorial(j)) < 1e-14
    assert abs(float(coeffs[9]) - 1 / math.factorial(9)) > 1e-8


@pytest.mark.parametrize("mid", RK_IDS)
def test_stability_function_matches_one_step_map(mid):
    # y' = [[a, -w], [w, a]] y is y' = lambda y with lambda = a + i w: one step must multiply by R(h lambda)
    meth = m(mid)
    lam, h = complex(-0.7, 1.3), 0.4
    Lmat = np.array([[lam.real, -lam.imag], [lam.imag, lam.real]])
    y1 = step_rk(meth, lambda x: Lmat @ x, lambda x: Lmat, np.array([1.0, 0.0]), h)
    R = complex(P.stability_function(meth).subs(z, h * lam).evalf(30))
    assert abs(complex(y1[0], y1[1]) - R) < 1e-13


@pytest.mark.parametrize("mid", RK_IDS)
def test_a_and_l_stability(mid):
    meth = m(mid)
    assert P.is_a_stable(meth) == (mid in A_STABLE)
    assert P.is_l_stable(meth) == (mid == "trbdf2")
    if mid in A_STABLE:
        # independent look: |R| <= 1 on sampled points of the closed left half-plane
        Rf = sympy.lambdify(z, P.stability_function(meth), "numpy")
        r, phi = np.meshgrid(np.logspace(-3, 4, 200), np.linspace(np.pi / 2, 3 * np.pi / 2, 181))
        assert np.max(np.abs(Rf(r * np.exp(1j * phi)))) <= 1 + 1e-12
    else:
        assert P.e_polynomial(meth).LC() < 0  # |R(iy)| > 1 for large y: the E test itself says "no"


def test_e_polynomials():
    # integrators.md appendix: E = 0 for the Pade/AVF schemes, (17 - 12 sqrt 2)/4 y^4 for TR-BDF2
    for mid in A_STABLE - {"trbdf2"}:
        assert P.e_polynomial(m(mid)).is_zero, mid
    E = P.e_polynomial(m("trbdf2")).as_expr()
    assert sympy.simplify(E - (17 - 12 * S2) / 4 * P.y ** 4) == 0


REAL_INTERVAL = dict(rk4=-2.7853, rk38=-2.7853, dopri5=-3.3066, rk6=-2.8562, dop853=-6.3937)


@pytest.mark.parametrize("mid", list(REAL_INTERVAL))
def test_real_stability_interval(mid):
    meth = m(mid)
    x = P.real_stability_interval(meth)
    # integrators.md gives the 4-decimal grid point just outside the interval (Luther: x = -2.85611,
    # printed -2.8562), so compare the outward rounding, not the nearest one.
    assert math.floor(x * 1e4) / 1e4 == pytest.approx(REAL_INTERVAL[mid], abs=1e-9)
    Rf = np.poly1d(P._float_coeffs(P.stability_polynomials(meth)[0]))
    assert np.all(np.abs(Rf(np.linspace(x, 0, 20001))) <= 1 + 1e-9)
    assert abs(Rf(x - 1e-3)) > 1 and abs(abs(Rf(x)) - 1) < 1e-10
    for mid2 in A_STABLE:
        assert P.real_stability_interval(m(mid2)) is None


# ---------------------------------------------------------------------------------------------------- BDF

BDF_FACTS = dict(bdf4=dict(C="-1/5", alpha=73.3516704746, tan="699/512*sqrt(6)", moduli=[0.381478, 0.560862, 0.560862]),
                 bdf6=dict(C="-1/7", alpha=17.8397777922, tan="45503/1974375*sqrt(195)",
                           moduli=[0.406123, 0.474035, 0.474035, 0.86338, 0.86338]))


@pytest.mark.parametrize("mid", BDF_IDS)
def test_bdf(mid):
    meth, facts = m(mid), BDF_FACTS[mid]
    assert P.lmm_error_constant(meth) == sympy.Rational(facts["C"])
    assert P.zero_stable(meth)
    moduli = sorted(np.abs(P.rho_roots(meth)))
    assert moduli[-1] == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(moduli[:-1], facts["moduli"], atol=2e-6)
    alpha = P.a_alpha_angle(meth)
    assert alpha == pytest.approx(facts["alpha"], abs=1e-6)
    assert alpha == pytest.approx(math.degrees(math.atan(float(sympy.sympify(facts["tan"])))), abs=1e-7)
    assert not P.is_a_stable(meth)


@pytest.mark.parametrize("mid", BDF_IDS)
def test_bdf_sector(mid):
    # The angle really is the A(alpha) angle: rays inside the sector are stable, rays just outside are not.
    meth = m(mid)
    a, beta, k = meth.alpha_float, meth.beta_float, meth.k
    alpha = math.radians(P.a_alpha_angle(meth))

    def max_root(zz):
        poly = a.astype(complex).copy()
        poly[k] -= zz * beta
        return np.max(np.abs(np.roots(poly[::-1])))

    radii = np.logspace(-2, 3, 3000)
    inside = [max_root(-r * np.exp(1j * (alpha - 1e-3))) for r in radii]
    outside = [max_root(-r * np.exp(1j * (alpha + 1e-3))) for r in radii]
    assert max(inside) < 1 and max(outside) > 1


def test_zero_stability_detects_unstable_rho():
    # the root test must be able to say no: rho = (zeta - 1)(zeta + 1.5) is not zero-stable
    bad = M.BDF("bad", "bad", 2, ("-3/2", "1/2", "1"), "1")
    assert not P.zero_stable(bad)


# ---------------------------------------------------------------------------------------------------- Table I

@pytest.mark.parametrize("mid", M.TABLE_ORDER)
def test_paper_table_i(mid):
    order, stages, sympl, astab = TABLE_I[mid]
    row = P.properties(m(mid))
    assert row["order"] == order
    if sympl == "structure-preserving":
        assert row["symplectic"] is False  # AVF preserves energy, not the symplectic form (integrators.md §6)
    else:
        assert row["symplectic"] == (sympl == "yes")
    if astab == "A(alpha)":
        assert row["a_stable"] is False and 0 < row["a_alpha_deg"] < 90
    else:
        assert row["a_stable"] == (astab == "yes")
    # Stages: the only disagreement is Lobatto IIIA, whose FSAL first stage the paper counts (3 vs our 2)
    assert row["stages"] == (stages - 1 if mid == "lobatto3a" else stages)


KEYS = {"id", "name", "type", "order", "stages", "symplectic", "a_stable", "a_alpha_deg", "l_stable",
        "stiffly_accurate", "quadratic_invariants", "symplecticity_residual", "stability_function",
        "real_stability_interval"}


@pytest.mark.parametrize("mid", M.ALL_IDS)
def test_properties_row(mid):
    row = P.properties(m(mid))
    assert set(row) == KEYS and row["id"] == mid
    assert row["order"] == ORDER[mid] and row["stages"] == EVALS[mid]
    assert (row["real_stability_interval"] is not None) == (mid in EXPLICIT)
    assert (row["a_alpha_deg"] == 90.0) == (mid in A_STABLE)
    assert isinstance(row["symplectic"], bool) and isinstance(row["a_stable"], bool)
    if mid in BDF_IDS:
        assert row["stability_function"] is None and row["symplecticity_residual"] is None
    else:
        assert isinstance(row["stability_function"], str) and isinstance(row["symplecticity_residual"], float)
    row["order"] = -1
    assert P.properties(m(mid))["order"] == ORDER[mid]  # the cache hands out copies


# ---------------------------------------------------------------------------------------------------- convergence
# Pendulum y'' = -sin y from rest at TH0: exact solution y = 2 asin(k sn(K - t | k^2)), y' = -2 k cn(K - t | k^2)
# with k = sin(TH0/2), so errors are measured against the closed form (no reference-solver error floor).

TH0, T_END = 1.0, 2.0
_M = math.sin(TH0 / 2) ** 2


def pendulum_exact(t):
    sn, cn, _, _ = ellipj(ellipk(_M) - t, _M)
    return np.array([2 * np.arcsin(math.sqrt(_M) * sn), -2 * math.sqrt(_M) * cn])


def pendulum(x):
    return np.array([x[1], -np.sin(x[0])])


def pendulum_jac(x):
    return np.array([[0.0, 1.0], [-np.cos(x[0]), 0.0]])


def step_rk(meth, f, jac, x, h):
    """One step of a tableau; implicit stages by Newton on all stage values Y (to machine precision)."""
    A, b = meth.A_float, meth.b_float
    s, n = len(b), len(x)
    if P.method_type(meth) == "explicit":
        K = np.zeros((s, n))
        for i in range(s):
            K[i] = f(x + h * A[i, :i] @ K[:i])
        return x + h * b @ K
    Y = np.tile(x, (s, 1))
    for _ in range(50):
        F = np.array([f(Yi) for Yi in Y])
        G = (Y - x - h * A @ F).ravel()
        J = np.eye(s * n) - h * np.block([[A[i, j] * jac(Y[j]) for j in range(s)] for i in range(s)])
        d = np.linalg.solve(J, G).reshape(s, n)
        Y = Y - d
        if np.max(np.abs(d)) < 1e-15:
            break
    return x + h * b @ np.array([f(Yi) for Yi in Y])


def integrate_bdf(meth, f, jac, exact, T, N):
    """Fixed-step BDF on [0, T] with exact starting values x_0..x_{k-1}; Newton on each new node."""
    h, a, beta, k = T / N, meth.alpha_float, meth.beta_float, meth.k
    xs = [exact(j * h) for j in range(k)]
    for _ in range(k, N + 1):
        rhs = -sum(a[j] * xs[-k + j] for j in range(k))
        x = xs[-1].copy()
        for _ in range(50):
            d = np.linalg.solve(np.eye(len(x)) - h * beta * jac(x), x - h * beta * f(x) - rhs)
            x = x - d
            if np.max(np.abs(d)) < 1e-15:
                break
        xs.append(x)
    return xs[N]


def final_error(meth, N):
    if isinstance(meth, M.BDF):
        xN = integrate_bdf(meth, pendulum, pendulum_jac, pendulum_exact, T_END, N)
    else:
        xN, h = pendulum_exact(0.0), T_END / N
        for _ in range(N):
            xN = step_rk(meth, pendulum, pendulum_jac, xN, h)
    return float(np.max(np.abs(xN - pendulum_exact(T_END))))


# step counts in the asymptotic range (and, for the high orders, well above round-off)
STEPS = dict(bdf4=(32, 64), bdf6=(32, 64), rk6=(8, 16), gl3=(8, 16), dop853=(8, 16))


@pytest.mark.parametrize("mid", M.ALL_IDS)
def test_observed_convergence_rate(mid):
    meth = m(mid)
    p = P.properties(meth)["order"]
    n1, n2 = STEPS.get(mid, (16, 32))
    e1, e2 = final_error(meth, n1), final_error(meth, n2)
    assert e2 > 1e-14  # still above round-off, so the rate means something
    rate = math.log(e1 / e2) / math.log(n2 / n1)
    assert p - 0.3 <= rate <= p + 0.6, (mid, rate)


# --- tableaux check themselves when created (ocp.methods.RungeKutta.__post_init__) ---------------------
def test_malformed_tableaux_are_refused_at_creation():
    from ocp.methods import BDF, RungeKutta, TableauError

    with pytest.raises(TableauError, match="row sum of A = c at stage 2"):
        RungeKutta("x", "x", (("0", "0"), ("1/3", "0")), ("1/2", "1/2"), ("0", "1/2"))
    with pytest.raises(TableauError, match=r"sum\(b\) = 1"):
        RungeKutta("x", "x", (("0", "0"), ("1/2", "0")), ("1/2", "1/3"), ("0", "1/2"))
    with pytest.raises(TableauError, match="must be 2 x 2"):
        RungeKutta("x", "x", (("0",), ("1/2", "0")), ("1/2", "1/2"), ("0", "1/2"))
    with pytest.raises(TableauError, match="cannot parse"):
        RungeKutta("x", "x", (("0", "0"), ("__import__('os')", "0")), ("1/2", "1/2"), ("0", "1/2"))
    with pytest.raises(TableauError, match="consistency"):
        BDF("x", "x", 2, ("1/3", "-1", "1"), "2/3")


def test_tableau_arrays_are_computed_once_and_read_only():
    m = M.get("gl2")
    assert m.A_float is m.A_float and not m.A_float.flags.writeable
    assert m.exact and not m.explicit and M.get("rk4").explicit and not M.get("dop853").exact
    assert m.A_exact[0, 1] == sympy.Rational(1, 4) - sympy.sqrt(3) / 6
