"""ocp.model against problem.md: the two renderings of f, an independent matrix-form reference, the DCM and
quaternion conventions, derivatives, the roll-rate invariant, and config validation (ocp.load_problem)."""
import math
import re
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import ocp
from ocp.config import CONFIG_DIR
from ocp.model import dcm_rows, dynamics_function, quaternion_norm_drift, vector_field_np
from ocp.problem import IQ, IW, NU, NX

N_RANDOM = 200


@pytest.fixture(scope="module")
def p():
    return ocp.load_problem()


@pytest.fixture(scope="module")
def F(p):
    return dynamics_function(p)


def random_point(rng, unit_q=False, omega_x=None):
    """State and control in the ranges of the brief: unit-ish q, m in [1, 2], |v| <= 3, |w| <= 0.5,
    |T| <= 6.5."""
    x = np.empty(NX)
    x[0] = rng.uniform(1.0, 2.0)
    x[1:4] = rng.uniform(-6.0, 6.0, 3)
    x[4:7] = _in_ball(rng, 3.0)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    x[7:11] = q if unit_q else q * rng.uniform(0.9, 1.1)
    x[11:14] = _in_ball(rng, 0.5)
    if omega_x is not None:
        x[11] = omega_x
    u = _in_ball(rng, 6.5)
    return x, u


def _in_ball(rng, radius):
    d = rng.normal(size=3)
    return d / np.linalg.norm(d) * radius * rng.uniform(0.0, 1.0) ** (1 / 3)


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(20240601)
    return [random_point(rng) for _ in range(N_RANDOM)]


# --- an independent matrix-form reference, written from problem.md ------------------------------------
def C_BI(q):
    q1, q2, q3, q4 = q
    return np.array([
        [q4**2 + q1**2 - q2**2 - q3**2, 2 * (q1 * q2 + q3 * q4), 2 * (q1 * q3 - q2 * q4)],
        [2 * (q1 * q2 - q3 * q4), q4**2 - q1**2 + q2**2 - q3**2, 2 * (q2 * q3 + q1 * q4)],
        [2 * (q1 * q3 + q2 * q4), 2 * (q2 * q3 - q1 * q4), q4**2 - q1**2 - q2**2 + q3**2],
    ])


def Omega(w):
    w1, w2, w3 = w
    return np.array([
        [0.0, w3, -w2, w1],
        [-w3, 0.0, w1, w2],
        [w2, -w1, 0.0, w3],
        [-w1, -w2, -w3, 0.0],
    ])


def hamilton(q, p):
    """q (x) p, scalar last: [q4 p_v + p4 q_v + q_v x p_v ; q4 p4 - q_v . p_v]."""
    qv, q4, pv, p4 = np.asarray(q[:3]), q[3], np.asarray(p[:3]), p[3]
    return np.concatenate([q4 * pv + p4 * qv + np.cross(qv, pv), [q4 * p4 - qv @ pv]])


def reference_field(x, u, p):
    m, v, q, w, T = x[0], x[4:7], x[7:11], x[11:14], u
    C = C_BI(q)
    J = np.diag(p.J_B)
    S_A, rho, C_A = p.S_A, p.rho, np.diag(p.C_A)
    A_B = -0.5 * rho * S_A * np.linalg.norm(v) * C_A @ C @ v
    mdot = -p.alpha_mdt * np.linalg.norm(T) - p.beta_mdt
    vdot = C.T @ (T + A_B) / m + np.array(p.g_I)
    qdot = 0.5 * Omega(w) @ q
    wdot = np.linalg.solve(J, np.cross(p.r_TB, T) + np.cross(p.r_cpB, A_B) - np.cross(w, J @ w))
    return np.concatenate([[mdot], v, vdot, qdot, wdot])


def _close(a, b, tol=1e-12):
    """|a - b| <= tol (1 + |b|) elementwise."""
    a, b = np.asarray(a), np.asarray(b)
    return np.all(np.abs(a - b) <= tol * (1.0 + np.abs(b)))


# --- (a) CasADi SX and numpy renderings agree ----------------------------------------------------------
def test_casadi_and_numpy_renderings_agree(p, F, points):
    worst = 0.0
    for x, u in points:
        f_np = vector_field_np(x, u, p)
        f_ca = F(x, u).full().ravel()
        assert f_np.shape == f_ca.shape == (NX,)
        assert _close(f_ca, f_np), (x, u, f_ca - f_np)
        worst = max(worst, np.max(np.abs(f_ca - f_np)))
    assert worst < 1e-12


def test_dynamics_function_signature(F):
    assert F.n_in() == 2 and F.n_out() == 1
    assert F.size_in(0) == (NX, 1) and F.size_in(1) == (NU, 1) and F.size_out(0) == (NX, 1)


# --- (b) numpy rendering against the independent matrix-form reference --------------------------------
def test_numpy_rendering_matches_matrix_reference(p, points):
    for x, u in points:
        assert _close(vector_field_np(x, u, p), reference_field(x, u, p)), (x, u)


def test_matrix_reference_detects_a_wrong_sign(p, points):
    # The comparison is sharp: flipping the drag sign in the reference breaks agreement.
    x, u = points[0]
    ref = reference_field(x, u, p)
    p_bad = replace(p, rho=-p.rho)
    assert not _close(vector_field_np(x, u, p_bad), ref)


def test_hand_computed_hover(p):
    # Upright, at rest, thrust m along body x: mass rate, zero acceleration, zero angular acceleration.
    x = np.zeros(NX)
    x[0] = 1.7
    x[10] = 1.0
    u = np.array([1.7, 0.0, 0.0])
    f = vector_field_np(x, u, p)
    assert f[0] == pytest.approx(-1.7 / 30 - 0.01, abs=1e-15)
    assert np.allclose(f[1:], 0.0, atol=1e-15)
    # Lateral thrust pitches the vehicle: r_TB x T = [-0.25,0,0] x [0,0,1] = [0, 0.25, 0]
    u = np.array([1.7, 0.0, 1.0])
    f = vector_field_np(x, u, p)
    assert f[11:14] == pytest.approx([0.0, 0.25 / 0.168, 0.0], abs=1e-14)
    assert f[4:7] == pytest.approx([0.0, 0.0, 1.0 / 1.7], abs=1e-14)


# --- (c) DCM and quaternion conventions --------------------------------------------------------------
def test_dcm_check_of_problem_md():
    a = math.radians(15.0)
    q = np.array([0.0, 0.0, math.sin(a), math.cos(a)])
    x_body_in_I = C_BI(q).T @ np.array([1.0, 0.0, 0.0])
    assert np.allclose(x_body_in_I, [0.866, 0.5, 0.0], atol=1e-3)
    assert np.allclose(x_body_in_I, [math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0],
                       atol=1e-12, rtol=0)
    # the model's own dcm_rows is the same matrix
    assert np.allclose(np.array(dcm_rows(q)), C_BI(q), atol=1e-15, rtol=0)


def test_dcm_rows_match_reference_and_are_orthonormal():
    rng = np.random.default_rng(7)
    for _ in range(100):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        C = np.array(dcm_rows(q), dtype=float)
        assert np.allclose(C, C_BI(q), atol=1e-15, rtol=0)
        assert np.allclose(C @ C.T, np.eye(3), atol=1e-14, rtol=0)
        assert np.allclose(C.T @ C, np.eye(3), atol=1e-14, rtol=0)
        assert np.linalg.det(C) == pytest.approx(1.0, abs=1e-14)  # a rotation, not a reflection
        # q and -q describe the same attitude
        assert np.allclose(np.array(dcm_rows(-q), dtype=float), C, atol=1e-15, rtol=0)


def test_dcm_composition_rule():
    """With the stated Hamilton product, C_BI = R(q)^T where R(q) v = q (x) v (x) q* is the active rotation,
    and R(q (x) p) = R(q) R(p); so C_BI(q (x) p) = C_BI(p) C_BI(q) (and not C_BI(q) C_BI(p))."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        q, pq = rng.normal(size=4), rng.normal(size=4)
        q, pq = q / np.linalg.norm(q), pq / np.linalg.norm(pq)
        qp = hamilton(q, pq)
        assert np.linalg.norm(qp) == pytest.approx(1.0, abs=1e-14)
        assert np.allclose(C_BI(qp), C_BI(pq) @ C_BI(q), atol=1e-14, rtol=0)
        assert not np.allclose(C_BI(qp), C_BI(q) @ C_BI(pq), atol=1e-6)  # generic q, p do not commute
        # C_BI^T v = q (x) [v; 0] (x) q*: C_BI^T is the active rotation by q
        v = rng.normal(size=3)
        qc = np.array([-q[0], -q[1], -q[2], q[3]])
        rotated = hamilton(hamilton(q, np.append(v, 0.0)), qc)
        assert np.allclose(rotated[:3], C_BI(q).T @ v, atol=1e-14, rtol=0)
        assert abs(rotated[3]) < 1e-14


def test_kinematics_are_the_hamilton_product_and_consistent_with_the_dcm(p):
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w = rng.normal(size=3) * 0.3
        # Omega(w) q = q (x) [w; 0]
        assert np.allclose(0.5 * Omega(w) @ q, 0.5 * hamilton(q, np.append(w, 0.0)), atol=1e-15, rtol=0)
        x = np.zeros(NX)
        x[0], x[7:11], x[11:14] = 1.5, q, w
        qdot = vector_field_np(x, np.array([2.0, 0.0, 0.0]), p)[IQ]
        assert np.allclose(qdot, 0.5 * Omega(w) @ q, atol=1e-15, rtol=0)
        # omega is the BODY rate: d/dt C_BI^T = C_BI^T [w x]  (central difference in time)
        dt = 1e-6
        dCt = (C_BI(q + dt * qdot).T - C_BI(q - dt * qdot).T) / (2 * dt)
        wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        assert np.allclose(dCt, C_BI(q).T @ wx, atol=1e-8, rtol=0)


# --- (d) the continuous field preserves |q| ------------------------------------------------------------
def test_quaternion_norm_is_a_first_integral(p, points):
    for x, u in points:
        q = x[IQ]
        qdot = vector_field_np(x, u, p)[IQ]
        scale = np.linalg.norm(q) * np.linalg.norm(qdot)
        assert abs(2.0 * q @ qdot) <= 1e-14 * max(scale, 1e-300)
    assert np.allclose(quaternion_norm_drift(np.array([[0] * 7 + [0, 0, 0.6, 0.8] + [0] * 3])), 0.0, atol=1e-15)


# --- (e) CasADi Jacobians against central differences of the numpy rendering -------------------------
def test_casadi_jacobians_match_finite_differences(p):
    xs, us = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    F = dynamics_function(p)
    f = F(xs, us)
    JF = ca.Function("J", [xs, us], [ca.jacobian(f, xs), ca.jacobian(f, us)])
    rng = np.random.default_rng(5)
    for _ in range(25):
        x, u = random_point(rng)
        Jx, Ju = (M.full() for M in JF(x, u))
        assert np.all(np.isfinite(Jx)) and np.all(np.isfinite(Ju))
        for J, base, which in ((Jx, x, "x"), (Ju, u, "u")):
            fd = np.empty_like(J)
            for j in range(base.size):
                hstep = 1e-6 * max(1.0, abs(base[j]))
                bp, bm = base.copy(), base.copy()
                bp[j] += hstep
                bm[j] -= hstep
                fp = vector_field_np(bp, u, p) if which == "x" else vector_field_np(x, bp, p)
                fm = vector_field_np(bm, u, p) if which == "x" else vector_field_np(x, bm, p)
                fd[:, j] = (fp - fm) / (2 * hstep)
            scale = max(1.0, np.max(np.abs(J)))
            assert np.max(np.abs(fd - J)) <= 1e-6 * scale, (which, np.max(np.abs(fd - J)))


# --- (f) no roll authority: omega_x has zero dynamics ---------------------------------------------------
def test_roll_rate_has_no_dynamics(p, F):
    assert p.roll_uncontrolled
    rng = np.random.default_rng(13)
    for _ in range(N_RANDOM):
        x, u = random_point(rng, omega_x=0.0)
        # |gyro| ~ J w^2 / J_x ~ 1: allow a few ulps from (w2 (J w3) - w3 (J w2))
        assert abs(vector_field_np(x, u, p)[IW.start]) <= 1e-14
        assert abs(float(F(x, u)[IW.start])) <= 1e-14
        # and more: with J_y = J_z the roll rate itself never feeds back into its own rate
        x[11] = rng.uniform(-0.5, 0.5)
        assert abs(vector_field_np(x, u, p)[IW.start]) <= 1e-14
    # structurally, the CasADi expression for d(omega_x)/dt depends on omega_y, omega_z only through a
    # difference that cancels: its value is 0 at random points (checked above) and off the x-axis it is not
    p_off = replace(p, r_TB=(-0.25, 0.01, 0.0))
    assert not p_off.roll_uncontrolled
    x, u = random_point(rng, omega_x=0.0)
    u[2] = 1.0
    assert abs(vector_field_np(x, u, p_off)[IW.start]) > 1e-3


# --- (g) config validation -----------------------------------------------------------------------------
ROCKET_TOML = (CONFIG_DIR / "rocket.toml").read_text()


def _write(tmp_path, text, name="rocket.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _edit(key, new_line):
    """Replace the (unique) line that assigns `key` by `new_line` (None: delete it), keeping TOML valid."""
    pattern = re.compile(rf"^{re.escape(key)}\s*=.*$", re.M)
    assert len(pattern.findall(ROCKET_TOML)) == 1, key
    return pattern.sub("" if new_line is None else new_line, ROCKET_TOML)


def test_unmodified_copy_loads_identically(tmp_path, p):
    assert ocp.load_problem(_write(tmp_path, ROCKET_TOML)) == p
    assert p.nodes == 15 and p.m_wet == 2.0 and p.m_dry == 1.0
    assert p.x_init == (2.0, 5.5, 4.5, 0.0, -0.5, -2.5, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("key, line, needles", [
    ("m_dry", "m_dry = 3.0", ["vehicle.m_dry", "3.0", "(0.0, 2.0)"]),
    ("m_dry", "m_dry = 0.0", ["vehicle.m_dry", "(0.0, 2.0)"]),
    ("beta_mdt", None, ["missing", "vehicle.beta_mdt"]),
    ("s_max", None, ["missing", "constraints.s_max"]),
    ("glide_slope_deg", "glide_slope_deg = 95", ["constraints.glide_slope_deg", "95", "(0.0, 90.0)"]),
    ("gimbal_max_deg", "gimbal_max_deg = 90.0", ["constraints.gimbal_max_deg", "(0.0, 90.0)"]),
    ("q_init", "q_init = [0.0, 0.0, 0.1, 1.0]", ["boundary.q_init", "unit quaternion"]),
    ("q_final", "q_final = [0.0, 0.0, 0.0, 0.9]", ["boundary.q_final", "unit quaternion"]),
    ("q_init", "q_init = [0.0, 0.0, 0.0, 2.0]", ["boundary.q_init[3]", "[-1.0, 1.0]"]),
    ("V_max", 'V_max = "3.0"', ["constraints.V_max", "number", "(0.0, 100.0]"]),
    ("m_wet", "m_wet = true", ["vehicle.m_wet", "number"]),
    ("r_init", 'r_init = [5.5, "4.5", 0.0]', ["boundary.r_init[1]", "finite number"]),
    ("r_init", "r_init = [5.5, 4.5]", ["boundary.r_init", "list of 3"]),
    ("nodes", "nodes = 15.5", ["grid.nodes", "integer", "[3, 200]"]),
    ("nodes", "nodes = 2", ["grid.nodes", "[3, 200]"]),
    ("nodes", "nodes = inf", ["grid.nodes"]),
    ("nodes", "nodes = nan", ["grid.nodes"]),
    ("T_max", "T_max = 1.0", ["constraints.T_max", "(1.5, 1000.0]"]),
    ("s_min", "s_min = -1.0", ["constraints.s_min", "(0.0, 1000.0]"]),
    ("m_init", "m_init = 2.5", ["boundary.m_init", "(1.0, 2.0]"]),
    ("J_B", "J_B = [0.0, 0.168, 0.168]", ["vehicle.J_B", "positive"]),
    ("V_max", "V_max = inf", ["constraints.V_max", "finite"]),
    ("terminal_attitude", 'terminal_attitude = "quat"', ["boundary.terminal_attitude", "'vector'", "'full'"]),
    ("bdf4_startup", 'bdf4_startup = "euler"', ["transcription.bdf4_startup", "'rk4'"]),
])
def test_bad_config_names_the_key(tmp_path, key, line, needles):
    path = _write(tmp_path, _edit(key, line))
    with pytest.raises(ocp.ConfigError) as exc:
        ocp.load_problem(path)
    msg = str(exc.value)
    for needle in needles:
        assert needle in msg, (needle, msg)


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ocp.ConfigError, match="not found"):
        ocp.load_problem(tmp_path / "nope.toml")


# --- a known limitation, documented -----------------------------------------------------------------
@pytest.mark.xfail(strict=True, reason="drag -1/2 rho S_A |v| C_A C_BI v is C^1 at v = 0 (derivative 0), but "
                   "the sqrt in |v| makes CasADi's derivative 0 * inf = NaN there; guesses and iterates must "
                   "keep v != 0 (the straight-line guess and the touchdown state v = [-0.1, 0, 0] do)")
def test_jacobian_at_zero_velocity_is_finite(p, F):
    xs, us = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    J = ca.Function("J", [xs, us], [ca.jacobian(F(xs, us), xs)])
    x = np.zeros(NX)
    x[0], x[10] = 1.5, 1.0
    assert np.all(np.isfinite(J(x, [2.0, 0.0, 0.0]).full()))
