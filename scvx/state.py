"""What the SCP loop carries: one history row per iteration, the iteration state every variant uses, a
candidate step, and the merit function J = f + sum_i lam_i |g_i| (+ 1/2 sigma ||g||^2).

A convex model's own state (the second-order model's multipliers and curvature scale) lives in
`IterationState.model`, an object of that model's module (scvx/models/); the Newton polish's in
`IterationState.polish`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ocp.problem import NU

from .anderson import AndersonMemory


@dataclass
class IterationRecord:
    """One row of a Solution's history (None: not computed in that iteration)."""
    iteration: int
    objective: float
    radius: float
    defect_inf: float
    lambda_scale: float
    accepted: bool = False
    solver_status: str = ""
    objective_candidate: float | None = None
    virtual_control: float | None = None
    nu_l1: float | None = None
    step: float | None = None
    radius_next: float | None = None
    predicted: float | None = None
    actual: float | None = None
    rho: float | None = None
    defect_inf_candidate: float | None = None
    curvature: float | None = None        # 1/2 dz^T H dz of the step (second-order, PTR)
    stationarity: float | None = None     # ||scale * W dz||_inf: the step's first-order KKT residual
    sigma: float | None = None            # second-order: the weight of sigma J^T J in P
    delta: float | None = None            # second-order: shift of the Hessian ("shift" repair)
    curvature_scale: float | None = None  # second-order: theta, the scale of the Lagrangian blocks in P
    correction: bool | None = None        # the step is the second-order correction
    accelerated: bool | None = None       # acceleration "anderson": the next reference is Anderson's point
    polish: str | None = None             # polish "newton": the outcome of a polish tried here (scvx/polish.py)
    linearize_ms: float | None = None
    clarabel_ms: float | None = None      # the conic solver's own time of the last solve (whichever back-end)
    solve_call_ms: float | None = None
    solves: dict | None = None            # conic solves this iteration, by why: step, correction, anderson,
                                          # anderson-correction (the trial's own correction)
    conic_iterations: int | None = None   # interior-point iterations over those solves


HISTORY_KEYS = tuple(f.name for f in dataclasses.fields(IterationRecord))
# Per-iteration tallies: kept when a record's other fields are restored after a discarded trial.
TALLIES = ("solves", "conic_iterations")


@dataclass
class PolishState:
    """The Newton polish's bookkeeping (polish "newton")."""
    tries: int = 0                # polishes tried, their time, the last one's summary
    seconds: float = 0.0
    last: dict | None = None
    log: list = field(default_factory=list)  # (iteration, status, Newton iterations, seconds) per try
    polished: bool = False        # the answer is a polished KKT point
    gap: int = 0                  # iterations to wait after a failed polish (doubling, at most polish_max_gap)
    next: int = 0                 # the first iteration the next polish may be tried at


@dataclass
class IterationState:
    """Everything the loop carries from one iteration to the next, for every variant."""
    z: np.ndarray                 # the reference point
    g: np.ndarray                 # g_dyn(z)
    blocks: list                  # Jacobian blocks at z
    lam: np.ndarray               # per-row penalty weights
    eta: float                    # trust-region radius
    J: float = 0.0                # penalized cost at z under lam
    sigma: float = 0.0            # quadratic penalty weight in the merit (the second-order model's sigma)
    increases: int = 0
    worse_streak: int = 0
    failures: int = 0
    outside: bool = False         # the reference is known to violate the convex constraints
    lin_s: float = 0.0            # linearization time not yet attributed to an iteration
    in_clarabel: float = 0.0
    solves: int = 0               # convex subproblems solved (corrections and Anderson trials included)
    # each solve's time inside the conic solver's solve call; an Anderson trial's state (a shallow copy)
    # appends to the same list
    conic_times: list = field(default_factory=list)
    status: str = "max_iterations"
    iteration: int = 0
    model: object = None          # the convex model's own state (scvx/models/), None where it has none
    anderson: AndersonMemory | None = None  # acceleration "anderson": the last accepted (z, F(z)) pairs
    polish: PolishState | None = None       # polish "newton"


@dataclass
class Candidate:
    z: np.ndarray
    g: np.ndarray
    J: float
    model: float                  # the model's value at the candidate, virtual control included
    vc_inf: float
    predicted: float
    actual: float
    rho: float
    duals: np.ndarray | None
    lin: np.ndarray | None = None  # the linearized dynamics rows at the candidate (-nu)
    z_ref: np.ndarray | None = None  # the reference the step was taken from


def inf_norm(v):
    return float(np.max(np.abs(v))) if np.all(np.isfinite(v)) else float("nan")


def merit(L, st, z, g) -> float:
    """J = f + sum lam_i |g_i| + 1/2 sigma ||g||^2 under the state's penalty weights."""
    return L.objective(z) + float(st.lam @ np.abs(g)) + 0.5 * st.sigma * float(g @ g)


def lift_thrust(t, z):
    """Controls below T_min violate that constraint and, at zero, make d||T||/dT (in the mass equation)
    NaN: scale them up to T_min along their direction (the body x-axis when zero). NaN stays NaN."""
    z = z.copy()
    p = t.problem
    U = z[t.ix_U:t.ix_s].reshape(t.K, NU)
    nrm = np.linalg.norm(U, axis=1)
    low = nrm < p.T_min  # False for NaN
    U[low & (nrm > 0)] *= (p.T_min / nrm[low & (nrm > 0)])[:, None]
    U[low & ~(nrm > 0)] = [p.T_min, 0.0, 0.0]
    z[t.ix_U:t.ix_s] = U.ravel()
    return z, int(np.count_nonzero(low))
