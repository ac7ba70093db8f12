"""The ten path constraints: the numpy residual (paper form), the smooth CasADi rows and the CVXPY cones
describe the same feasible set, and the CasADi rows never hand a solver a NaN derivative."""
import math

import casadi as ca
import cvxpy as cp
import numpy as np
import pytest

import ocp
from ocp.constraints import PATH_CONSTRAINTS, by_name, max_violation
from ocp.problem import NU, NX

N_POINTS = 400
BOUNDARY = 1e-9
NAMES = [c.name for c in PATH_CONSTRAINTS]


@pytest.fixture(scope="module")
def p():
    return ocp.load_problem()


def _unit(v):
    return v / np.linalg.norm(v)


@pytest.fixture(scope="module")
def points():
    """States, controls and dilations spread across every constraint's boundary."""
    rng = np.random.default_rng(1234)
    out = []
    for _ in range(N_POINTS):
        x = np.empty(NX)
        x[0] = rng.uniform(0.5, 2.5)                      # m_dry = 1
        x[1] = rng.uniform(-1.0, 5.0)                     # r_x (sometimes below ground)
        x[2:4] = rng.uniform(-6.0, 6.0, 2) * rng.uniform(0, 1)  # tan(75 deg) = 3.73
        x[4:7] = _unit(rng.normal(size=3)) * rng.uniform(0.0, 5.0)   # V_max = 3
        q = _unit(rng.normal(size=4))
        x[7:11] = q * rng.uniform(0.9, 1.1)               # |q_12| vs sin 45 deg
        x[11:14] = _unit(rng.normal(size=3)) * rng.uniform(0.0, 1.0)  # omega_max = 0.499
        mag = rng.uniform(0.2, 8.0)                       # T_min = 1.5, T_max = 6.5
        d = np.array([1.0, *rng.normal(scale=0.45, size=2)])   # around the 20 deg gimbal cone
        if rng.uniform() < 0.15:
            d[0] = -d[0]
        u = _unit(d) * mag
        s = rng.uniform(0.0, 25.0)                        # s in [1, 20]
        out.append((x, u, s))
    # a few exactly-on-axis points: r_yz = 0, q_v = 0, T_yz = 0, omega = 0, v = 0
    x = np.zeros(NX)
    x[0], x[1], x[10] = 1.5, 2.0, 1.0
    out.append((x, np.array([3.0, 0.0, 0.0]), 5.0))
    x = x.copy()
    x[1] = -0.5
    out.append((x, np.array([-3.0, 0.0, 0.0]), 0.5))
    return out


@pytest.fixture(scope="module")
def casadi_rows(p):
    """name -> (Function(x, u, s) -> rows, lb, ub)."""
    xs, us, ss = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("s")
    out = {}
    for c in PATH_CONSTRAINTS:
        rows = c.casadi(xs, us, ss, p)
        assert rows, c.name
        expr = ca.vertcat(*[r[0] for r in rows])
        lb = np.array([r[1] for r in rows], float)
        ub = np.array([r[2] for r in rows], float)
        assert np.all(lb <= ub)
        out[c.name] = (ca.Function(c.name, [xs, us, ss], [expr, ca.jacobian(expr, ca.vertcat(xs, us, ss)),
                                                         ca.hessian(ca.sum1(expr), ca.vertcat(xs, us, ss))[0]]),
                       lb, ub)
    return out


@pytest.fixture(scope="module")
def cvx():
    x, u, s = cp.Variable(NX), cp.Variable(NU), cp.Variable()
    ref = cp.Parameter(NU)
    return x, u, s, ref


def _residual(c, x, u, s, p):
    return c.residual(x if c.where == "node" else None, u if c.where == "control" else None, s, p)


def test_ten_constraints_in_the_papers_order():
    assert NAMES == ["dry_mass", "glide_slope", "tilt", "angular_rate", "thrust_max", "gimbal", "speed",
                     "thrust_min", "time_max", "time_min"]
    assert {c.where for c in PATH_CONSTRAINTS} == {"node", "control", "dilation"}
    assert by_name("gimbal").where == "control"
    with pytest.raises(KeyError):
        by_name("nope")


@pytest.mark.parametrize("name", NAMES)
def test_three_renderings_agree(p, points, casadi_rows, cvx, name):
    c = by_name(name)
    Fc, lb, ub = casadi_rows[name]
    xv, uv, sv, refp = cvx
    cons_np_ref = None
    n_feasible = n_violated = n_checked = 0
    for x, u, s in points:
        r = _residual(c, x, u, s, p)
        if abs(r) <= BOUNDARY:
            continue
        n_checked += 1
        feas = r <= 0.0
        n_feasible += feas
        n_violated += not feas
        # (i) CasADi rows
        val = Fc(x, u, s)[0].full().ravel()
        feas_ca = bool(np.all(val >= lb) and np.all(val <= ub))
        assert feas_ca == feas, (name, x, u, s, r, val, lb, ub)
        # (ii) CVXPY: thrust_min linearized at the point itself, once with a numpy ref, once a Parameter
        xv.value, uv.value, sv.value = x, u, s
        refs = [None]
        if name == "thrust_min":
            ref = u / np.linalg.norm(u)
            refp.value = ref
            refs = [ref, refp]
        for ref in refs:
            cons = c.cvxpy(xv, uv, sv, p, ref=ref)
            assert cons and all(isinstance(k, cp.constraints.constraint.Constraint) for k in cons)
            feas_cvx = all(np.max(k.violation()) <= 1e-9 for k in cons)
            assert feas_cvx == feas, (name, x, u, s, r, [k.violation() for k in cons])
            # every cone is a DCP constraint a convex solver accepts
            assert all(k.is_dcp() for k in cons)
    assert n_checked >= 300
    assert n_feasible >= 10 and n_violated >= 10, (name, n_feasible, n_violated)


def test_thrust_min_needs_a_reference(p, cvx):
    xv, uv, sv, _ = cvx
    with pytest.raises(ValueError, match="reference"):
        by_name("thrust_min").cvxpy(xv, uv, sv, p)


def test_thrust_min_linearization_is_a_conservative_inner_approximation(p, cvx):
    # ref . u <= |u| for unit ref: the linearized constraint implies the true one, and agrees at ref = u/|u|
    xv, uv, sv, _ = cvx
    rng = np.random.default_rng(2)
    c = by_name("thrust_min")
    for _ in range(200):
        u = rng.normal(size=3) * 3
        ref = _unit(rng.normal(size=3))
        uv.value = u
        lin_ok = all(np.max(k.violation()) <= 1e-12 for k in c.cvxpy(xv, uv, sv, p, ref=ref))
        if lin_ok:
            assert c.residual(None, u, 1.0, p) <= 1e-12


@pytest.mark.parametrize("name", [c.name for c in PATH_CONSTRAINTS if c.where != "dilation"])
def test_rows_depend_only_on_the_declared_variables(p, casadi_rows, name):
    """`uses` decides where the transcription omits a constraint, so it must be exactly the variables the
    rows depend on (structurally)."""
    c = by_name(name)
    Fc = casadi_rows[name][0]
    xs, us, ss = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("s")
    J = ca.jacobian(Fc(xs, us, ss)[0], ca.vertcat(xs, us, ss))
    cols = set(J.sparsity().get_col())
    offset = 0 if c.where == "node" else NX
    assert cols == {offset + i for i in c.uses}


@pytest.mark.parametrize("point", ["touchdown", "upright_at_rest", "tiny_axial_thrust", "zero"])
def test_casadi_derivatives_are_finite_where_norms_are_not(p, casadi_rows, point):
    x = np.zeros(NX)
    x[0] = 1.5
    x[10] = 1.0       # q = identity: q_v = 0
    u = np.array([1e-8, 0.0, 0.0])
    if point == "touchdown":
        x[4] = -0.1   # r = 0, v = [-0.1, 0, 0]
        u = np.array([2.0, 0.0, 0.0])
    elif point == "upright_at_rest":
        x[1] = 3.0
        u = np.array([2.0, 0.0, 0.0])
    elif point == "zero":
        x[:] = 0.0
        u = np.zeros(3)
    for name, (Fc, _, _) in casadi_rows.items():
        val, J, H = (M.full() for M in Fc(x, u, 1.0))
        assert np.all(np.isfinite(val)) and np.all(np.isfinite(J)) and np.all(np.isfinite(H)), (name, point)
    # the point is a sharp test: a plain norm's derivative is NaN there
    xs = ca.SX.sym("x", NX)
    us = ca.SX.sym("u", NU)
    plain = ca.Function("plain", [xs, us], [ca.jacobian(ca.vertcat(ca.norm_2(xs[2:4]), ca.norm_2(xs[7:9]),
                                                                    ca.norm_2(us[1:3])), ca.vertcat(xs, us))])
    assert not np.all(np.isfinite(plain(x, u).full()))


def test_max_violation_reports_each_constraint(p):
    X, U, s = ocp.straight_line_guess(p, 5.0)
    mv = max_violation(X, U, s, p)
    assert set(mv) == set(NAMES)
    # the straight-line guess: masses >= m_dry, thrust between the bounds and axial, s inside [1, 20]
    assert mv["dry_mass"] <= 0 and mv["thrust_max"] <= 0 and mv["thrust_min"] <= 0 and mv["gimbal"] <= 0
    assert mv["time_max"] == pytest.approx(5.0 - 20.0) and mv["time_min"] == pytest.approx(1.0 - 5.0)
    # initial speed |[-0.5, -2.5, 0]| = 2.55 < 3
    assert mv["speed"] == pytest.approx(math.hypot(0.5, 2.5) - 3.0)
    X2 = X.copy()
    X2[3, 0] = 0.5
    assert max_violation(X2, U, s, p)["dry_mass"] == pytest.approx(0.5)
