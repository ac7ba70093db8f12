"""The adversarial objective J_r of the paper (Sec. III-C): the stage-sampled l_r-smoothed driver of the
one-step local truncation error,

    J_r = sum_k ( sum_i a_{k,i}^r )^(1/r),   a_{k,i} = || x^(p+1)(tau_k + c_i h) ||_2,

with c_i the GL3 abscissae and x(.) the local trajectory of dx/dtau = s f(x, u_k) from x_k (control held).

Time scaling: tau in [0, 1], d/dtau = s d/dt, so x^(p+1) in tau is s^(p+1) L_f^p f (x), where
L_f g = (dg/dx) f is the Lie derivative along the field with u constant. The Lie derivatives are built
once per (problem, order) as CasADi SX by forward directional derivatives (`ca.jtimes`).

Where the samples are taken (`samples` in configs/adversarial.toml):
* "stages": the scheme's own stage state where it has a stage at c_i. For GL3 these are its lifted
  Y_{k,i} (the paper's Remark 3): J_r then depends on (x_k, u_k, s, Y_k), each sample only on one stage
  vector, so the objective's Hessian is block-diagonal per stage and cheap. Y_{k,i} is GL3's
  approximation of x(tau_k + c_i h) (stage order 3), not the exact local trajectory.
* "substep": classical RK4 from x_k through the three sample points (`substeps` steps per piece): an
  explicit function of (x_k, u_k, s), the same for every scheme (schemes without stages at the GL3
  abscissae always use it).
The speed floor. The aerodynamic force -1/2 rho S_A ||v|| C_A v_B is only C^1 at v = 0: the Lie
derivatives of ||v|| grow like ||v||^(1-n), so a_{k,i} (p >= 2) is unbounded as a sample's speed goes to
zero, and so is J_r on the admissible set (Ipopt finds such points: a lifted stage at speed 1e-6 with
J_r 1e4 times the max-fuel value). The maximization is then ill-posed, and we add the rows
||v(tau_k + c_i h)||^2 >= speed_floor^2 at every sample (`speed_floor` in configs/adversarial.toml; 0
turns them off). They are returned with the objective and appended by the transcription.
Reported numbers (`jr_value(..., samples="exact")`) use the paper's definition: the exact local
trajectory from each node by adaptive DOP853.

The NLP minimizes, so `objective_sx` returns -J_r.
"""
from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from . import methods as M
from .config import ConfigError, check_keys, choice, config_path, load_toml, number
from .model import vector_field_np, vector_field_sx
from .constraints import INF
from .problem import IV, NU, NX, Problem

PREFIX = "j_r-p"
SAMPLES = ("stages", "substep")
FORMS = ("plain", "log")
P_RANGE = (1, 6)
_NAME = re.compile(r"^j_r-p(\d+)$")


def gl3_abscissae() -> np.ndarray:
    return np.array(M.get("gl3").c_float, float)


@dataclass(frozen=True)
class Adversary:
    p: int            # order of the method the bound is for: samples are x^(p+1)
    r: float          # l_r exponent
    samples: str      # "stages" | "substep"
    substeps: int

    @property
    def name(self) -> str:
        return f"{PREFIX}{self.p}"


CONFIG_KEYS = ("j_r.r", "j_r.p", "j_r.samples", "j_r.substeps", "j_r.speed_floor", "j_r.form", "maximize.method",
               "maximize.starts", "maximize.restarts", "study.p")


def load_config(path: str = "adversarial.toml") -> dict:
    d = load_toml(config_path(path))
    check_keys(d, CONFIG_KEYS, str(config_path(path)))
    ps = d.get("j_r", {}).get("p")
    if not isinstance(ps, list) or not ps or not all(isinstance(v, int) and not isinstance(v, bool)
                                                     and P_RANGE[0] <= v <= P_RANGE[1] for v in ps):
        raise ConfigError(f"config key 'j_r.p' in {path} must be a non-empty list of integers in "
                          f"[{P_RANGE[0]}, {P_RANGE[1]}], got {ps!r}")
    return {"r": number(d, "j_r.r", 1.0, 1e3), "p": list(ps), "samples": choice(d, "j_r.samples", SAMPLES),
            "substeps": number(d, "j_r.substeps", 1, 64, integer=True),
            "speed_floor": number(d, "j_r.speed_floor", 0.0, 3.0), "form": choice(d, "j_r.form", FORMS),
            "maximize": {"method": _maximize_method(d, path), "starts": _starts(d, path),
                         "restarts": number(d, "maximize.restarts", 0, 20, integer=True)},
            "study": {"p": number(d, "study.p", P_RANGE[0], P_RANGE[1], integer=True)}}


def _maximize_method(d: dict, path: str) -> str:
    m = d.get("maximize", {}).get("method")
    if m not in M.ALL_IDS:
        raise ConfigError(f"config key 'maximize.method' in {path} = {m!r} must be one of {', '.join(M.ALL_IDS)}")
    return m


def _starts(d: dict, path: str) -> list:
    st = d.get("maximize", {}).get("starts")
    allowed = ("multistart", "max-fuel", "min-fuel")  # the multi-start set or a best-known minimizer
    if not isinstance(st, list) or not st or not all(v in allowed for v in st):
        raise ConfigError(f"config key 'maximize.starts' in {path} must be a non-empty list from "
                          f"{', '.join(allowed)}, got {st!r}")
    return list(st)


def is_objective(name: str) -> bool:
    return isinstance(name, str) and _NAME.match(name) is not None


def objective_names(cfg: dict | None = None) -> tuple[str, ...]:
    cfg = cfg or load_config()
    return tuple(f"{PREFIX}{p}" for p in cfg["p"])


def parse(name: str, cfg: dict | None = None) -> Adversary:
    """'j_r-p3' -> Adversary(p=3, r, samples, substeps from configs/adversarial.toml)."""
    mt = _NAME.match(name) if isinstance(name, str) else None
    if mt is None:
        raise ValueError(f"adversarial objective must be named '{PREFIX}<p>' with p in "
                         f"[{P_RANGE[0]}, {P_RANGE[1]}], got {name!r}")
    p = int(mt.group(1))
    if not P_RANGE[0] <= p <= P_RANGE[1]:
        raise ValueError(f"objective {name!r}: p = {p} is outside the allowed range [{P_RANGE[0]}, {P_RANGE[1]}]")
    cfg = cfg or load_config()
    return Adversary(p=p, r=cfg["r"], samples=cfg["samples"], substeps=cfg["substeps"])


# --- Lie derivatives -------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def lie_derivative(problem: Problem, order: int) -> ca.Function:
    """D(x, u) = d^order x / dt^order in physical time along dx/dt = f(x, u), u held: L_f^(order-1) f.

    In tau the derivative is s^order D(x, u)."""
    if not 1 <= int(order) <= P_RANGE[1] + 1:
        raise ValueError(f"order must be an integer in [1, {P_RANGE[1] + 1}], got {order!r}")
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    D = time_derivative_sx(vector_field_sx(x, u, problem), x, int(order))
    return ca.Function(f"d{order}x", [x, u], [D], ["x", "u"], ["d"])


def time_derivative_sx(f, x, order: int):
    """d^order x / dt^order along dx/dt = f(x) (any autonomous SX field): L_f^(order-1) f."""
    D = f
    for _ in range(order - 1):
        D = ca.jtimes(D, x, f)  # L_f D = (dD/dx) f, one forward sweep
    return D


def _rk4_sx(x, u, s, dtau, n, problem):
    hh = dtau / n
    for _ in range(n):
        k1 = s * vector_field_sx(x, u, problem)
        k2 = s * vector_field_sx(x + 0.5 * hh * k1, u, problem)
        k3 = s * vector_field_sx(x + 0.5 * hh * k2, u, problem)
        k4 = s * vector_field_sx(x + hh * k3, u, problem)
        x = x + hh / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def substep_states_sx(problem, xk, u, s, substeps: int) -> list:
    """States at tau_k + c_i h by RK4 from x_k, piece by piece (c_0 = 0)."""
    out, x, prev = [], xk, 0.0
    for c in gl3_abscissae():
        x = _rk4_sx(x, u, s, (c - prev) * problem.h, substeps, problem)
        out.append(x)
        prev = c
    return out


def _stage_samples(tr, k):
    """The scheme's own stage states at the GL3 abscissae, or None where it has none there."""
    states = getattr(tr, "stage_states", {}).get(k)
    c = tr.stage_plan.c if tr.stage_plan is not None else None
    if states is None or c is None:
        return None
    out = []
    for ci in gl3_abscissae():
        hit = [i for i, cj in enumerate(c) if abs(cj - ci) < 1e-12 and states[i] is not None]
        if not hit:
            return None
        out.append(states[hit[0]])
    return out


def sample_source(tr, adv: Adversary) -> str:
    if adv.samples == "stages" and all(_stage_samples(tr, k) is not None for k in range(tr.K)):
        return "stages"
    return "substep"


def _combine_sq(sq_samples, r):
    """(sum_i a_i^r)^(1/r) from the squares a_i^2 (no sqrt at zero inside: (a^2)^(r/2))."""
    return ca.power(sum(ca.power(q, r / 2.0) for q in sq_samples), 1.0 / r)


def objective_sx(tr, name: str, cfg: dict | None = None):
    """-J_r of the transcription's variables (what the NLP minimizes), and a description."""
    cfg = cfg or load_config()
    adv = parse(name, cfg)
    p, D = tr.problem, lie_derivative(tr.problem, adv.p + 1)
    source = sample_source(tr, adv)
    s = tr._s
    scale = s ** (adv.p + 1)
    J, floor = 0, []
    for k in range(tr.K):
        xk, u = tr._X[k], tr._U[k]
        Ys = _stage_samples(tr, k) if source == "stages" else substep_states_sx(p, xk, u, s, adv.substeps)
        sq = [ca.sumsqr(scale * D(Y, u)) for Y in Ys]
        J = J + _combine_sq(sq, adv.r)
        floor += [ca.sumsqr(Y[IV]) for Y in Ys]
    info = {"p": adv.p, "r": adv.r, "samples": source, "substeps": adv.substeps if source == "substep" else None,
            "form": cfg["form"], "speed_floor": cfg["speed_floor"]}
    # ||v|| >= speed_floor at every sample, squared (no sqrt at zero): J_r is unbounded without it (above)
    rows = (ca.vertcat(*floor), cfg["speed_floor"] ** 2, INF) if cfg["speed_floor"] > 0 else None
    return (-ca.log(J) if cfg["form"] == "log" else -J), info, rows


def jr_from_objective(f: float, info: dict) -> float:
    """J_r from the NLP objective value (-J_r, or -log J_r in the "log" form)."""
    return float(np.exp(-f)) if info["form"] == "log" else float(-f)


# --- numerical evaluation -------------------------------------------------------------------------------
def _combine(a: np.ndarray, r: float) -> np.ndarray:
    """Row-wise (sum_i a_i^r)^(1/r), scaled by the row max so a^r cannot overflow."""
    amax = a.max(axis=1)
    safe = np.where(amax > 0, amax, 1.0)
    return amax * np.sum((a / safe[:, None]) ** r, axis=1) ** (1.0 / r)


def samples_exact(problem, X, U, s, rtol=1e-10, atol=1e-10) -> np.ndarray:
    """States x(tau_k + c_i h) of the exact local trajectories from every node (K x m x 14), DOP853."""
    X, U = np.asarray(X, float), np.asarray(U, float)
    c, h, out = gl3_abscissae(), problem.h, []
    for k in range(problem.intervals):
        sol = solve_ivp(lambda _t, y, u=U[k]: s * vector_field_np(y, u, problem), (0.0, c[-1] * h), X[k],
                        method="DOP853", rtol=rtol, atol=atol, t_eval=c * h)
        if not sol.success or not np.all(np.isfinite(sol.y)):
            raise RuntimeError(f"exact local trajectory from node {k} failed: {sol.message}")
        out.append(sol.y.T)
    return np.array(out)


def samples_substep(problem, X, U, s, substeps: int) -> np.ndarray:
    x, u, ss = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("s")
    F = ca.Function("sub", [x, u, ss], substep_states_sx(problem, x, u, ss, substeps))
    return np.array([[np.asarray(y).ravel() for y in F(X[k], U[k], s)] for k in range(problem.intervals)])


def jr_value(problem, X, U, s, p: int, r: float, samples="exact", Y=None, substeps: int = 2,
             rtol=1e-10, atol=1e-10) -> dict:
    """J_r, J_inf and the samples a_{k,i} at (X, U, s[, Y]).

    samples: "exact" (the paper's definition, DOP853 local trajectories), "substep" (RK4 as in the NLP),
    or "stages" with Y an array K x m x 14 of stage states at the GL3 abscissae (see `gl3_stage_states`)."""
    X, U, s = np.asarray(X, float), np.asarray(U, float), float(s)
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U)) and math.isfinite(s) and s > 0):
        raise ValueError("jr_value needs finite X, U and s > 0")
    if samples == "exact":
        S = samples_exact(problem, X, U, s, rtol, atol)
    elif samples == "substep":
        S = samples_substep(problem, X, U, s, substeps)
    elif samples == "stages":
        if Y is None:
            raise ValueError("samples='stages' needs Y (K x 3 x 14 stage states)")
        S = np.asarray(Y, float)
    else:
        raise ValueError(f"samples must be one of 'exact', 'substep', 'stages', got {samples!r}")
    D = lie_derivative(problem, p + 1)
    a = np.array([[s ** (p + 1) * np.linalg.norm(np.asarray(D(S[k, i], U[k])).ravel())
                   for i in range(S.shape[1])] for k in range(S.shape[0])])
    return {"J_r": float(np.sum(_combine(a, r))), "J_inf": float(np.sum(a.max(axis=1))), "a": a,
            "p": int(p), "r": float(r), "samples": samples, "m": int(S.shape[1])}


def gl3_stage_states(tr, z) -> np.ndarray:
    """A GL3 transcription's stage states at z (K x 3 x 14), lifted or eliminated alike."""
    if any(_stage_samples(tr, k) is None for k in range(tr.K)):
        raise ValueError(f"scheme {tr.method.id} has no stages at the GL3 abscissae")
    outs = [Y for k in range(tr.K) for Y in _stage_samples(tr, k)]
    F = ca.Function("stages", [tr.z], outs)
    vals = [np.asarray(v).ravel() for v in F(np.asarray(z, float))]
    return np.array(vals).reshape(tr.K, 3, NX)
