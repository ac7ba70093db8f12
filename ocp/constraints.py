"""The ten path constraints of the paper, each written once with three renderings.

* `residual(x, u, s)`  — numpy, the paper's own form g <= 0 (used by validation).
* `casadi(x, u, s)`    — rows (expr, lb, ub) in a form whose derivatives are finite everywhere a solver
                         may evaluate them: squared norms instead of norms, since d||y||/dy is NaN at y = 0
                         (r_yz = 0 at touchdown, q_v = 0 upright, a zero thrust guess).
* `cvxpy(x, u, s, ref)` — the exact convex (second-order cone) form; T_min, the one non-convex
                         constraint, is linearized about the reference thrust direction `ref`.

Every rendering describes the same feasible set (T_min: at the reference); tests hold them together.
A constraint is a state constraint (imposed at nodes), a control constraint (at the N-1 held controls),
or a dilation constraint (once).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import casadi as ca
import cvxpy as cp
import numpy as np

from .problem import IV, IW, Problem

INF = math.inf


class Placement(str, Enum):
    """Where a path constraint is imposed."""
    NODE = "node"          # on the state, at every node
    CONTROL = "control"    # on the held control, at every interval
    DILATION = "dilation"  # on s, once


@dataclass(frozen=True)
class PathConstraint:
    name: str
    where: Placement
    uses: tuple           # state indices (node), control indices (control), () for dilation
    bound_index: int | None = None  # a simple bound on one variable: rendered as a variable bound

    def residual(self, x, u, s, p: Problem):
        return _RESIDUAL[self.name](np.asarray(x, float) if x is not None else None,
                                    np.asarray(u, float) if u is not None else None, s, p)

    def casadi(self, x, u, s, p: Problem):
        return _CASADI[self.name](x, u, s, p)

    def cvxpy(self, x, u, s, p: Problem, ref=None):
        return _CVXPY[self.name](x, u, s, p, ref)


def _tan(deg):
    return math.tan(math.radians(deg))


def _sumsq(v, idx):
    return sum(v[i] * v[i] for i in idx)


# The glide-slope cone has its apex at the landing site p.r_final, not at the origin: a diverted target
# (Problem.with_target) moves the cone with it. A zero site component is not subtracted at all, so the
# nominal problem (site at the origin) keeps exactly the expressions it always had.
def _rel(x, i, p):
    """Position component x[i] (i = 1, 2, 3) measured from the landing site."""
    c = p.r_final[i - 1]
    return x[i] if c == 0.0 else x[i] - c


def _cvx_glide_slope(x, p):
    site = np.asarray(p.r_final, float)
    if not np.any(site):
        return [cp.norm(x[2:4]) <= _tan(p.glide_slope_deg) * x[1]]
    return [cp.norm(x[2:4] - site[1:]) <= _tan(p.glide_slope_deg) * (x[1] - site[0])]


# --- numpy: the paper's g_d (feasible where <= 0) --------------------------------------------------
_RESIDUAL = {
    "dry_mass": lambda x, u, s, p: p.m_dry - x[0],
    "glide_slope": lambda x, u, s, p: (math.hypot(_rel(x, 2, p), _rel(x, 3, p))
                                       - _rel(x, 1, p) * _tan(p.glide_slope_deg)),
    "tilt": lambda x, u, s, p: math.hypot(x[7], x[8]) - math.sin(math.radians(p.tilt_max_deg) / 2),
    "angular_rate": lambda x, u, s, p: float(np.linalg.norm(x[IW])) - p.omega_max,
    "thrust_max": lambda x, u, s, p: float(np.linalg.norm(u)) - p.T_max,
    "gimbal": lambda x, u, s, p: math.cos(math.radians(p.gimbal_max_deg)) * float(np.linalg.norm(u)) - u[0],
    "speed": lambda x, u, s, p: float(np.linalg.norm(x[IV])) - p.V_max,
    "thrust_min": lambda x, u, s, p: p.T_min - float(np.linalg.norm(u)),
    "time_max": lambda x, u, s, p: s - p.s_max,
    "time_min": lambda x, u, s, p: p.s_min - s,
}

# --- CasADi: smooth rows (expr, lb, ub) --------------------------------------------------------------
_CASADI = {
    "dry_mass": lambda x, u, s, p: [(x[0], p.m_dry, INF)],
    # |r_yz - site_yz| <= (r_x - site_x) tan(gs)  <=>  r_x - site_x >= 0 and (r_x - site_x)^2 tan^2 - |..|^2 >= 0
    "glide_slope": lambda x, u, s, p: [(_rel(x, 1, p), 0.0, INF),
                                       (_rel(x, 1, p) * _rel(x, 1, p) * _tan(p.glide_slope_deg) ** 2
                                        - sum(_rel(x, i, p) * _rel(x, i, p) for i in (2, 3)), 0.0, INF)],
    "tilt": lambda x, u, s, p: [(_sumsq(x, (7, 8)), -INF, math.sin(math.radians(p.tilt_max_deg) / 2) ** 2)],
    "angular_rate": lambda x, u, s, p: [(_sumsq(x, (11, 12, 13)), -INF, p.omega_max ** 2)],
    "thrust_max": lambda x, u, s, p: [(_sumsq(u, (0, 1, 2)), -INF, p.T_max ** 2)],
    # cos(d)|T| <= T_x  <=>  T_x >= 0 and T_x^2 tan^2(d) - |T_yz|^2 >= 0
    "gimbal": lambda x, u, s, p: [(u[0], 0.0, INF),
                                  (u[0] * u[0] * _tan(p.gimbal_max_deg) ** 2 - _sumsq(u, (1, 2)), 0.0, INF)],
    "speed": lambda x, u, s, p: [(_sumsq(x, (4, 5, 6)), -INF, p.V_max ** 2)],
    "thrust_min": lambda x, u, s, p: [(_sumsq(u, (0, 1, 2)), p.T_min ** 2, INF)],
    "time_max": lambda x, u, s, p: [(s, -INF, p.s_max)],
    "time_min": lambda x, u, s, p: [(s, p.s_min, INF)],
}


# --- CVXPY: exact cones; T_min linearized about the reference direction ---------------------------
def _cvx_thrust_min(x, u, s, p, ref):
    if ref is None:
        raise ValueError("thrust_min needs the reference thrust direction (unit 3-vector) to linearize")
    return [ref @ u >= p.T_min]


_CVXPY = {
    "dry_mass": lambda x, u, s, p, ref: [x[0] >= p.m_dry],
    "glide_slope": lambda x, u, s, p, ref: _cvx_glide_slope(x, p),
    "tilt": lambda x, u, s, p, ref: [cp.norm(x[7:9]) <= math.sin(math.radians(p.tilt_max_deg) / 2)],
    "angular_rate": lambda x, u, s, p, ref: [cp.norm(x[IW]) <= p.omega_max],
    "thrust_max": lambda x, u, s, p, ref: [cp.norm(u) <= p.T_max],
    "gimbal": lambda x, u, s, p, ref: [math.cos(math.radians(p.gimbal_max_deg)) * cp.norm(u) <= u[0]],
    "speed": lambda x, u, s, p, ref: [cp.norm(x[IV]) <= p.V_max],
    "thrust_min": _cvx_thrust_min,
    "time_max": lambda x, u, s, p, ref: [s <= p.s_max],
    "time_min": lambda x, u, s, p, ref: [s >= p.s_min],
}

# The paper's order of g_d.
PATH_CONSTRAINTS = (
    PathConstraint("dry_mass", Placement.NODE, (0,), bound_index=0),
    PathConstraint("glide_slope", Placement.NODE, (1, 2, 3)),
    PathConstraint("tilt", Placement.NODE, (7, 8)),
    PathConstraint("angular_rate", Placement.NODE, (11, 12, 13)),
    PathConstraint("thrust_max", Placement.CONTROL, (0, 1, 2)),
    PathConstraint("gimbal", Placement.CONTROL, (0, 1, 2)),
    PathConstraint("speed", Placement.NODE, (4, 5, 6)),
    PathConstraint("thrust_min", Placement.CONTROL, (0, 1, 2)),
    PathConstraint("time_max", Placement.DILATION, (), bound_index=0),
    PathConstraint("time_min", Placement.DILATION, (), bound_index=0),
)


def by_name(name: str) -> PathConstraint:
    for c in PATH_CONSTRAINTS:
        if c.name == name:
            return c
    raise KeyError(name)


def max_violation(X, U, s, p: Problem) -> dict:
    """Largest paper-form residual (positive = violated) of each constraint along a solution."""
    out = {}
    for c in PATH_CONSTRAINTS:
        if c.where is Placement.NODE:
            vals = [c.residual(x, None, s, p) for x in X]
        elif c.where is Placement.CONTROL:
            vals = [c.residual(None, u, s, p) for u in U]
        else:
            vals = [c.residual(None, None, s, p)]
        out[c.name] = float(max(vals))
    return out
