"""The 6-DOF vector field f(x, u), written once over scalar components and rendered twice:
as CasADi SX (for the transcriptions and both solvers) and as plain numpy (for replay and validation).

Writing it over scalars keeps one source of truth; the numpy rendering is held against an independent
matrix-form reference in the tests.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .problem import IQ, NU, NX, Problem


class _Numpy:
    sqrt = staticmethod(np.sqrt)

    @staticmethod
    def stack(items):
        return np.array(items, dtype=float)


class _Casadi:
    sqrt = staticmethod(ca.sqrt)

    @staticmethod
    def stack(items):
        return ca.vertcat(*items)


def dcm_rows(q):
    """C_BI(q) as 3 rows of 3 scalars (maps inertial vectors to the body frame), scalar-last q."""
    q1, q2, q3, q4 = q
    return (
        (q4 * q4 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 + q3 * q4), 2 * (q1 * q3 - q2 * q4)),
        (2 * (q1 * q2 - q3 * q4), q4 * q4 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 + q1 * q4)),
        (2 * (q1 * q3 + q2 * q4), 2 * (q2 * q3 - q1 * q4), q4 * q4 - q1 * q1 - q2 * q2 + q3 * q3),
    )


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _vector_field(x, u, p: Problem, ops):
    m = x[0]
    v = [x[4], x[5], x[6]]
    q = [x[7], x[8], x[9], x[10]]
    w = [x[11], x[12], x[13]]
    T = [u[0], u[1], u[2]]
    C = dcm_rows(q)
    speed = ops.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    v_B = [C[i][0] * v[0] + C[i][1] * v[1] + C[i][2] * v[2] for i in range(3)]
    k_aero = -0.5 * p.rho * p.S_A * speed
    A_B = [k_aero * p.C_A[i] * v_B[i] for i in range(3)]
    F_B = [T[i] + A_B[i] for i in range(3)]
    # C_BI^T F_B: columns of C_BI
    a_I = [(C[0][j] * F_B[0] + C[1][j] * F_B[1] + C[2][j] * F_B[2]) / m + p.g_I[j] for j in range(3)]
    thrust = ops.sqrt(T[0] * T[0] + T[1] * T[1] + T[2] * T[2])
    mdot = -p.alpha_mdt * thrust - p.beta_mdt
    w1, w2, w3 = w
    q1, q2, q3, q4 = q
    # q_dot = 1/2 Omega(w) q  (scalar last), no renormalization
    qdot = [
        0.5 * (w3 * q2 - w2 * q3 + w1 * q4),
        0.5 * (-w3 * q1 + w1 * q3 + w2 * q4),
        0.5 * (w2 * q1 - w1 * q2 + w3 * q4),
        0.5 * (-w1 * q1 - w2 * q2 - w3 * q3),
    ]
    tau_T = _cross(p.r_TB, T)
    tau_A = _cross(p.r_cpB, A_B)
    Jw = [p.J_B[i] * w[i] for i in range(3)]
    gyro = _cross(w, Jw)
    wdot = [(tau_T[i] + tau_A[i] - gyro[i]) / p.J_B[i] for i in range(3)]
    return ops.stack([mdot, v[0], v[1], v[2], *a_I, *qdot, *wdot])


def vector_field_np(x, u, p: Problem) -> np.ndarray:
    """f(x, u) for one state (14,) and one control (3,), in numpy."""
    return _vector_field(np.asarray(x, float), np.asarray(u, float), p, _Numpy)


def vector_field_sx(x, u, p: Problem):
    """f(x, u) as a CasADi expression; x and u are SX/MX column vectors."""
    return _vector_field([x[i] for i in range(NX)], [u[i] for i in range(NU)], p, _Casadi)


def dynamics_function(p: Problem) -> ca.Function:
    """CasADi Function F(x, u) -> f(x, u); the autonomous field without the dilation s."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    return ca.Function("f", [x, u], [vector_field_sx(x, u, p)], ["x", "u"], ["f"])


def quaternion_norm_drift(X: np.ndarray) -> np.ndarray:
    """||q|| - 1 along an array of states (rows)."""
    X = np.atleast_2d(X)
    return np.linalg.norm(X[:, IQ], axis=1) - 1.0


def deg(x: float) -> float:
    return math.radians(x)
