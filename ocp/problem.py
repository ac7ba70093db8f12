"""The rocket-landing problem data as an immutable value, built from `configs/rocket.toml`."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from .config import ConfigError, check_keys, choice, load_checked, number, vector

# State layout x = [m, r_I(3), v_I(3), q(4), omega_B(3)], control u = T_B(3).
NX, NU = 14, 3
IM, IR, IV, IQ, IW = 0, slice(1, 4), slice(4, 7), slice(7, 11), slice(11, 14)
STATE_NAMES = ("m", "rx", "ry", "rz", "vx", "vy", "vz", "q1", "q2", "q3", "q4", "wx", "wy", "wz")


@dataclass(frozen=True)
class Problem:
    nodes: int
    m_wet: float
    m_dry: float
    J_B: tuple
    r_TB: tuple
    r_cpB: tuple
    alpha_mdt: float
    beta_mdt: float
    g_I: tuple
    rho: float
    S_A: float
    C_A: tuple
    T_min: float
    T_max: float
    gimbal_max_deg: float
    tilt_max_deg: float
    glide_slope_deg: float
    omega_max: float
    V_max: float
    s_min: float
    s_max: float
    x_init: tuple
    r_final: tuple
    v_final: tuple
    q_final: tuple
    omega_final: tuple
    terminal_attitude: str
    bdf4_startup: str
    bdf6_startup: str

    @property
    def h(self) -> float:
        """Interval length on the normalized horizon tau in [0, 1]."""
        return 1.0 / (self.nodes - 1)

    @property
    def intervals(self) -> int:
        return self.nodes - 1

    def fixed_terminal(self) -> dict[int, float]:
        """State index -> value fixed at the last node."""
        fixed = {}
        for sl, vals in ((IR, self.r_final), (IV, self.v_final), (IW, self.omega_final)):
            for i, v in zip(range(sl.start, sl.stop), vals):
                fixed[i] = v
        if self.roll_uncontrolled and self.omega_final[0] == self.x_init[IW.start]:
            # omega_x has identically zero dynamics here, so every scheme's map keeps it at its initial
            # value; fixing it again at touchdown would be one redundant equation (LICQ fails).
            del fixed[IW.start]
        nq = 3 if self.terminal_attitude == "vector" else 4
        for i in range(nq):
            fixed[IQ.start + i] = self.q_final[i]
        return fixed

    @property
    def roll_uncontrolled(self) -> bool:
        """No roll authority: thrust point and centre of pressure on the body x-axis and J_y = J_z,
        so d(omega_x)/dt = 0 identically."""
        return (self.r_TB[1] == self.r_TB[2] == 0.0 and self.r_cpB[1] == self.r_cpB[2] == 0.0
                and self.J_B[1] == self.J_B[2])

    def fixed_initial(self) -> dict[int, float]:
        return {i: v for i, v in enumerate(self.x_init)}

    def with_target(self, r_final) -> "Problem":
        """The same problem with another landing site (used by the divert benchmark). The terminal
        position and the glide-slope cone (apex at r_final, `ocp.constraints`) move with it."""
        return replace(self, r_final=tuple(float(v) for v in r_final))

    def to_dict(self) -> dict:
        return asdict(self)


SCHEMES_FOR_STARTUP = ("rk4", "rk38", "dopri5", "rk6", "dop853")


# Every key of rocket.toml: anything else is a typo (V_mxa) that would otherwise be silently ignored.
KEYS = ("grid.nodes", "vehicle.m_wet", "vehicle.m_dry", "vehicle.J_B", "vehicle.r_TB", "vehicle.r_cpB",
        "vehicle.alpha_mdt", "vehicle.beta_mdt", "vehicle.g_I", "aero.rho", "aero.S_A", "aero.C_A",
        "constraints.T_min", "constraints.T_max", "constraints.gimbal_max_deg", "constraints.tilt_max_deg",
        "constraints.glide_slope_deg", "constraints.omega_max", "constraints.V_max", "constraints.s_min",
        "constraints.s_max", "boundary.m_init", "boundary.r_init", "boundary.v_init", "boundary.q_init",
        "boundary.omega_init", "boundary.r_final", "boundary.v_final", "boundary.q_final", "boundary.omega_final",
        "boundary.terminal_attitude", "transcription.bdf4_startup", "transcription.bdf6_startup")
# N nodes: every cost grows without bound in N (variables ~ 17 N + stages, the NLP's factorizations and the
# SCvx subproblems superlinearly; N = 500 runs for hours). 200 is 13x the paper's 15 and still solves in
# minutes per case; 3 is the fewest that leaves one interior node.
NODES_RANGE = (3, 200)
# Ranges of the vehicle and boundary values, nondimensional like the model (the defaults' length scale is 1,
# their reach V_max s_max = 60). Wide enough for every divert site and dispersion sample, narrow enough that
# a typo of several orders (r_init = 1e6) is refused here instead of ending in two failed reference solves.
POSITION_MAX, SPEED_MAX, RATE_MAX = 1e3, 1e2, 1e2
LEVER_MAX, GRAVITY_MAX, AERO_MAX, MASS_MAX, THRUST_MAX, TIME_MAX, INERTIA_MAX = 10.0, 1e2, 1e2, 1e3, 1e3, 1e3, 1e3


def load_problem(path: str | Path = "rocket.toml") -> Problem:
    return load_checked(path, _problem)


def _problem(d: dict) -> Problem:
    check_keys(d, KEYS, "rocket.toml")
    pos = dict(lo=0.0, lo_open=True)
    m_wet = number(d, "vehicle.m_wet", 0.0, MASS_MAX, lo_open=True)
    m_dry = number(d, "vehicle.m_dry", 0.0, m_wet, lo_open=True, hi_open=True)
    T_min = number(d, "constraints.T_min", 0.0, THRUST_MAX, lo_open=True)
    T_max = number(d, "constraints.T_max", T_min, THRUST_MAX, lo_open=True)
    s_min = number(d, "constraints.s_min", 0.0, TIME_MAX, lo_open=True)
    s_max = number(d, "constraints.s_max", s_min, TIME_MAX, lo_open=True)
    r_init = vector(d, "boundary.r_init", 3, -POSITION_MAX, POSITION_MAX)
    v_init = vector(d, "boundary.v_init", 3, -SPEED_MAX, SPEED_MAX)
    q_init = vector(d, "boundary.q_init", 4, -1.0, 1.0)
    w_init = vector(d, "boundary.omega_init", 3, -RATE_MAX, RATE_MAX)
    m_init = number(d, "boundary.m_init", m_dry, m_wet, lo_open=True)
    for key, q in (("boundary.q_init", q_init), ("boundary.q_final", vector(d, "boundary.q_final", 4))):
        if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-12:
            raise ConfigError(f"config key '{key}' must be a unit quaternion (scalar last), got {q}")
    p = Problem(
        nodes=number(d, "grid.nodes", *NODES_RANGE, integer=True),
        m_wet=m_wet, m_dry=m_dry,
        J_B=vector(d, "vehicle.J_B", 3, 0.0, INERTIA_MAX),
        r_TB=vector(d, "vehicle.r_TB", 3, -LEVER_MAX, LEVER_MAX),
        r_cpB=vector(d, "vehicle.r_cpB", 3, -LEVER_MAX, LEVER_MAX),
        alpha_mdt=number(d, "vehicle.alpha_mdt", 0.0, AERO_MAX),
        beta_mdt=number(d, "vehicle.beta_mdt", 0.0, AERO_MAX),
        g_I=vector(d, "vehicle.g_I", 3, -GRAVITY_MAX, GRAVITY_MAX),
        rho=number(d, "aero.rho", 0.0, AERO_MAX), S_A=number(d, "aero.S_A", 0.0, AERO_MAX),
        C_A=vector(d, "aero.C_A", 3, 0.0, AERO_MAX),
        T_min=T_min, T_max=T_max,
        gimbal_max_deg=number(d, "constraints.gimbal_max_deg", 0.0, 90.0, lo_open=True, hi_open=True),
        tilt_max_deg=number(d, "constraints.tilt_max_deg", 0.0, 180.0, lo_open=True),
        glide_slope_deg=number(d, "constraints.glide_slope_deg", 0.0, 90.0, lo_open=True, hi_open=True),
        omega_max=number(d, "constraints.omega_max", 0.0, RATE_MAX, lo_open=True),
        V_max=number(d, "constraints.V_max", 0.0, SPEED_MAX, lo_open=True),
        s_min=s_min, s_max=s_max,
        x_init=(m_init, *r_init, *v_init, *q_init, *w_init),
        r_final=vector(d, "boundary.r_final", 3, -POSITION_MAX, POSITION_MAX),
        v_final=vector(d, "boundary.v_final", 3, -SPEED_MAX, SPEED_MAX),
        q_final=vector(d, "boundary.q_final", 4, -1.0, 1.0),
        omega_final=vector(d, "boundary.omega_final", 3, -RATE_MAX, RATE_MAX),
        terminal_attitude=choice(d, "boundary.terminal_attitude", ("vector", "full")),
        bdf4_startup=choice(d, "transcription.bdf4_startup", SCHEMES_FOR_STARTUP),
        bdf6_startup=choice(d, "transcription.bdf6_startup", SCHEMES_FOR_STARTUP),
    )
    if any(v <= 0 for v in p.J_B):
        raise ConfigError("config key 'vehicle.J_B' must have positive entries (0, inf)")
    return p


def as_config(p: Problem) -> dict:
    """The rocket.toml tables of a Problem (the inverse of `_problem`), so a Problem built or changed in
    Python (dataclasses.replace) is checked by the same rules as the file."""
    d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(p).items()}
    x = list(d.pop("x_init")) if isinstance(d.get("x_init"), (list, tuple)) and len(d["x_init"]) == 14 else None
    tables: dict = {}
    for key in KEYS:
        section, name = key.split(".")
        if name in d:
            tables.setdefault(section, {})[name] = d[name]
    if x is not None:
        tables["boundary"].update(m_init=x[0], r_init=x[1:4], v_init=x[4:7], q_init=x[7:11], omega_init=x[11:14])
    return tables


def check_problem(p) -> Problem:
    """`p` if it is a Problem whose every value the rocket.toml rules accept; else ValueError (a
    ConfigError naming the dotted key)."""
    if not isinstance(p, Problem):
        raise ValueError(f"problem must be an ocp.problem.Problem (e.g. ocp.load_problem()), got {type(p).__name__}")
    if not (isinstance(p.x_init, (list, tuple)) and len(p.x_init) == 14):
        raise ConfigError(f"Problem.x_init must hold the 14 initial state values, got {p.x_init!r}")
    try:
        _problem(as_config(p))
    except ConfigError as exc:
        raise ConfigError(f"Problem: {exc}") from None
    return p


def straight_line_guess(p: Problem, s: float, thrust_scale: float = 1.0, lateral_thrust: float = 0.0):
    """X (N x 14), U (N-1 x 3): linear r, v, m between the boundary values, upright attitude,
    thrust along the body x-axis balancing gravity (never zero, so no norm derivative is NaN), plus a
    constant body-z component `lateral_thrust`. Zero keeps every solver in the plane of the initial
    state, where this problem's stationary points are saddles (z-mirror symmetry)."""
    for name, v, positive in (("s", s, True), ("thrust_scale", thrust_scale, True),
                              ("lateral_thrust", lateral_thrust, False)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v) \
                or (positive and v <= 0):
            raise ValueError(f"straight_line_guess: {name} must be a finite{' positive' if positive else ''} "
                             f"number, got {v!r}")
    N = p.nodes
    t = np.linspace(0.0, 1.0, N)[:, None]
    x0 = np.array(p.x_init)
    X = np.zeros((N, NX))
    m_end = p.m_wet - 0.5 * (p.m_wet - p.m_dry)
    X[:, IM] = (1 - t[:, 0]) * x0[IM] + t[:, 0] * m_end
    X[:, IR] = (1 - t) * x0[IR] + t * np.array(p.r_final)
    X[:, IV] = (1 - t) * x0[IV] + t * np.array(p.v_final)
    X[:, IQ] = np.array([0.0, 0.0, 0.0, 1.0])
    X[:, IW] = 0.0
    g = np.linalg.norm(p.g_I)
    T = np.clip(thrust_scale * X[:-1, IM] * g, p.T_min, p.T_max)
    U = np.zeros((N - 1, NU))
    U[:, 0] = T
    U[:, 2] = lateral_thrust
    return X, U, float(s)


def starting_set(p: Problem, s_values, lateral_values) -> list:
    """The deterministic multi-start set both families use: (label, (X, U, s)) per (s, lateral) pair."""
    return [(f"line(s={s:g}, Tz={tz:g})", straight_line_guess(p, s, lateral_thrust=tz))
            for s in s_values for tz in lateral_values]
