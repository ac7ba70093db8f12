"""The closed loop: one scheme x solver flown as a guidance law on the true vehicle (one episode).

Every re-planning period Delta the free-final-time problem is solved again from the measured state
(`TrueVehicle.estimate`), warm-started from the plan in use moved to the present; the new plan's controls,
held constant on each of its intervals as the transcription holds them, are flown for Delta on the true
dynamics by the replay integrator (`compare.judge.replay.integrate`: DOP853, restarted wherever the held
control jumps or a gust starts or ends). A re-plan that fails, is refused (the measured state outside a
node-0 path constraint, which the problem fixes and cannot satisfy) or is late (its solve took longer than
the budget) leaves the plan in use flying, and is counted. Below the time-to-go threshold the plan in use
is flown out; touchdown is its end.

The solve time of a re-plan is the solver's call alone (`stats["wall_s"]`): building the NLP or the
conic data is an onboard solver's offline step (Ipopt's build is shared by every re-plan of a process,
`dispersion.sample_transcription`; SCvx and Fatrop build each re-plan's, which is not counted).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from ocp.constraints import PATH_CONSTRAINTS, Placement, max_violation
from ocp.problem import IM, IQ, IR, IV, IW
from ocp.transcription import Transcription

from compare import solvers
from compare.judge.replay import ReplayError, integrate
from compare.sweeps import dispersion
from compare.sweeps.disturbances import TrueVehicle

SAMPLES_PER_PIECE = 6      # states kept per flown piece (the ends included) for the path check and figures


@dataclass
class Plan:
    t0: float          # the time of the state it was planned from
    X: np.ndarray
    U: np.ndarray
    s: float

    @property
    def end(self) -> float:
        return self.t0 + self.s

    @property
    def h(self) -> float:
        return self.s / self.U.shape[0]

    def control(self, t: float) -> np.ndarray:
        """The held control at time t (the last one after the plan's end)."""
        k = int(math.floor((t - self.t0) / self.h))
        return self.U[min(max(k, 0), self.U.shape[0] - 1)]

    def switches(self, a: float, b: float) -> list:
        """The times in (a, b) where the held control jumps."""
        k = np.arange(1, self.U.shape[0])
        t = self.t0 + k * self.h
        return [float(v) for v in t if a < v < b]

    def moved(self, t: float, x_hat, s_min: float) -> tuple:
        """(X, U, s): this plan from time t on, as a guess on the same grid: nodes interpolated at the new
        node times with the first moved to the measured state (the offset blended out to touchdown, as
        `dispersion.shifted_guess`), controls the ones held at each new interval's middle."""
        N = self.X.shape[0]
        s = max(self.end - t, s_min)
        tn = t + s * np.linspace(0.0, 1.0, N)
        told = self.t0 + self.s * np.linspace(0.0, 1.0, N)
        X = np.column_stack([np.interp(tn, told, self.X[:, i]) for i in range(self.X.shape[1])])
        U = np.array([self.control(a + 0.5 * (b - a)) for a, b in zip(tn[:-1], tn[1:])])
        return dispersion.shifted_guess({"X": X, "U": U, "s": s}, x_hat)


class Planner:
    """Solves the guidance problem from a measured state with one scheme and solver."""

    def __init__(self, problem, method: str, solver_name: str, options: dict, objective: str,
                 s_floor: float | None = None):
        self.problem, self.method, self.solver_name = problem, method, solver_name
        self.solver, self.options, self.objective = solvers.get(solver_name), options, objective
        # the least t_f a plan may ask: the problem's s_min, or less (`final_time_floor`)
        self.s_floor = problem.s_min if s_floor is None else min(problem.s_min, s_floor)

    def problem_from(self, x_hat):
        """The problem from the measured state. The roll rate has no control authority, so the terminal
        roll rate asked for is the measured one (any other is infeasible; equal, the row is not imposed)."""
        w = self.problem.omega_final
        return dataclasses.replace(self.problem, x_init=tuple(float(v) for v in x_hat),
                                   omega_final=(float(x_hat[IW.start]), w[1], w[2]))

    def refusal(self, x_hat) -> str | None:
        """Why no plan can start at x_hat (the mass estimate at or below the dry mass), else None. A state
        outside a state constraint is planned from: a gust can push the angular rate over omega_max where
        the plan rides it, node 0 is fixed, no transcription imposes a constraint there, and the plan has
        to be back inside by node 1 (a fresh Transcription would refuse the state; `transcription` builds
        the nominal one and sets the state as node 0's bounds, as the dispersion's shared build does)."""
        if not x_hat[IM] > self.problem.m_dry:
            return f"refused: mass estimate {x_hat[IM]:.6g} <= m_dry"
        return None

    def transcription(self, p):
        if self.solver_name in dispersion.SHARED_BUILD:
            tr = dispersion.sample_transcription(self.problem, p, self.method, self.objective, self.solver_name)[0]
        else:  # a solver that builds the bounds in: a fresh build, its node 0 set before the solve
            tr = dispersion.with_initial_state(Transcription(self.problem, self.method, objective=self.objective), p)
        return with_final_time_floor(tr, self.s_floor)

    def solve(self, x_hat, guess, warm: bool) -> dict:
        """{"status", "success", "solution" (or None), "solve_s", "build_s", "iterations"}; never raises on a
        state or solver failure."""
        outside = max(0.0, *(con.residual(x_hat, None, 1.0, self.problem) for con in PATH_CONSTRAINTS
                             if con.where is Placement.NODE))
        none = {"success": False, "solution": None, "solve_s": 0.0, "build_s": 0.0, "iterations": 0,
                "start_violation": outside}
        why = self.refusal(x_hat)
        if why is not None:
            return {**none, "status": why}
        t0 = time.perf_counter()
        try:
            tr = self.transcription(self.problem_from(x_hat))
        except ValueError as exc:  # the problem's rules refuse the state (a ConfigError is a ValueError)
            return {**none, "status": f"refused: {exc}"}
        build = time.perf_counter() - t0
        sol = self.solver.solve(tr, guess, self.options, warm=warm)
        ok = bool(sol.success) and np.all(np.isfinite(sol.U)) and math.isfinite(sol.s)
        return {"status": sol.status, "success": bool(ok), "solution": sol if ok else None,
                "solve_s": float(sol.stats.get("multistart_wall_s", sol.stats.get("wall_s", 0.0))),
                "build_s": float(build + sol.stats.get("build_s", 0.0)),
                "iterations": int(sol.stats.get("iterations", 0)), "start_violation": outside}


def final_time_floor(problem, gcfg: dict) -> float:
    """The least t_f a plan may ask for: min(s_min, min_time_to_go). s_min bounds the landing's duration
    (the problem's rule for the whole descent); a guidance law re-planning to within min_time_to_go of
    touchdown must be allowed plans that short, or it flies the last s_min open loop."""
    return min(problem.s_min, gcfg["min_time_to_go"])


def with_final_time_floor(tr, s_floor: float):
    """`tr` with its t_f lower bound (the bound of s, the problem's only use of s_min) set to s_floor; set,
    not lowered, because one shared build (dispersion.SHARED_BUILD) serves planners of other floors."""
    if tr.lbz[tr.ix_s] != s_floor:
        lbz = tr.lbz.copy()
        lbz[tr.ix_s] = s_floor
        tr.lbz = lbz
    return tr


# --- the flight ---------------------------------------------------------------------------------------
def fly(vehicle: TrueVehicle, plan: Plan, x, a: float, b: float, tol: tuple, flight: dict) -> np.ndarray:
    """The true state at b, flying `plan`'s held controls from state x at a; the samples are appended
    to `flight` ({"t", "X", "U"}, and each held piece as [start, end, u])."""
    cuts = {a, b, *plan.switches(a, b)}
    for g in vehicle.dist.gusts:  # the gust's derivative jumps at its ends: restart there as at a control jump
        cuts.update(v for v in (g.onset, g.onset + g.duration) if a < v < b)
    edges = sorted(cuts)
    for lo, hi in zip(edges[:-1], edges[1:]):
        if hi - lo <= 1e-14 * max(1.0, abs(hi)):
            continue
        u = plan.control(0.5 * (lo + hi))
        sol = integrate(lambda t, y, u=u: vehicle.field(t, y, u), x, lo, hi, *tol,
                        t_eval=np.linspace(lo, hi, SAMPLES_PER_PIECE), variable="t")
        x = sol.y[:, -1].copy()
        flight["t"].extend(sol.t[1:].tolist())
        flight["X"].extend(sol.y[:, 1:].T.tolist())
        flight["U"].extend([u.tolist()] * (sol.t.size - 1))
        flight["pieces"].append([float(lo), float(hi), *u.tolist()])
    return x


def run_episode(problem, method: str, solver_name: str, options: dict, gcfg: dict, dist, period: float,
                vcfg: dict, nominal: dict | None = None) -> dict:
    """One closed-loop episode (nothing written here). `gcfg`: objective, min_time_to_go, first_plan, warm,
    timing of closedloop_config; `nominal`: the stored answer a "nominal" first plan starts from."""
    t_start = time.perf_counter()
    vehicle = TrueVehicle(problem, dist)
    s_floor = final_time_floor(problem, gcfg)
    planner = Planner(problem, method, solver_name, options, gcfg["objective"], s_floor)
    tol = (vcfg["replay_rtol"], vcfg["replay_atol"])
    x_believed = dispersion.sample_problem(problem, {"offsets": dist.offsets}).x_init
    x = vehicle.initial_state(x_believed)
    x0_true = x.copy()
    timing = gcfg["timing"]
    deadline = timing["budget"] * period * timing["time_unit_s"] if timing["check_late"] else math.inf
    rec = {"method": method, "solver": solver_name, "period": period, "objective": gcfg["objective"],
           "deadline_s": deadline if math.isfinite(deadline) else None, "x_init_true": x0_true.tolist()}

    x_hat = vehicle.estimate(x)
    first_guess = None if gcfg["first_plan"] == "multistart" else dispersion.shifted_guess(nominal, x_hat)
    res = planner.solve(x_hat, first_guess, warm=gcfg["warm"] and first_guess is not None)
    rec["first_plan"] = _plan_entry(0.0, res, used=res["success"], late=False)
    if not res["success"]:
        rec.update({"status": "no first plan", "replans": []})
        return _finish(rec, t_start)
    sol = res["solution"]
    plan = Plan(0.0, sol.X.copy(), sol.U.copy(), float(sol.s))
    planned_fuel = float(x_hat[IM] - sol.X[-1, IM])
    flight = {"t": [0.0], "X": [x.tolist()], "U": [plan.control(0.0).tolist()], "pieces": []}
    replans, t = [], 0.0
    max_replans = int(math.ceil(problem.s_max / period)) + 2  # a plan's t_f is at most s_max
    try:
        while True:
            if plan.end - t < gcfg["min_time_to_go"] or len(replans) >= max_replans:
                x = fly(vehicle, plan, x, t, plan.end, tol, flight)
                t = plan.end
                break
            t_next = min(t + period, plan.end)
            x = fly(vehicle, plan, x, t, t_next, tol, flight)
            t = t_next
            if t >= plan.end:
                break
            if plan.end - t < gcfg["min_time_to_go"]:
                continue  # flown out at the top of the loop
            x_hat = vehicle.estimate(x)
            res = planner.solve(x_hat, plan.moved(t, x_hat, s_floor), warm=gcfg["warm"])
            late = bool(res["success"] and res["solve_s"] > deadline)
            used = bool(res["success"] and not late)
            replans.append(_plan_entry(t, res, used=used, late=late))
            if used:
                s = res["solution"]
                plan = Plan(t, s.X.copy(), s.U.copy(), float(s.s))
    except ReplayError as exc:
        rec.update({"status": f"flight failed: {exc}", "replans": replans})
        return _finish(rec, t_start)
    rec.update({"status": "flown", "replans": replans, "planned_fuel": planned_fuel})
    rec.update(measures(problem, x0_true, x, t, flight, replans))
    return _finish(rec, t_start)


def _plan_entry(t: float, res: dict, used: bool, late: bool) -> dict:
    sol = res["solution"]
    out = {"t": float(t), "status": res["status"], "success": res["success"], "used": used, "late": late,
           "solve_s": res["solve_s"], "build_s": res["build_s"], "iterations": res["iterations"],
           "start_violation": res["start_violation"]}
    if sol is not None:
        out.update({"s": float(sol.s), "m_final": float(sol.X[-1, IM]), "r": sol.X[:, IR].tolist(),
                    "U": sol.U.tolist()})
    return out


def measures(problem, x0_true, x_td, t_td: float, flight: dict, replans: list) -> dict:
    """Item 3 of issue 29: touchdown errors, fuel, the flown path's constraint residuals, re-plan counts and
    solve times."""
    X, U = np.array(flight["X"]), np.array(flight["U"])
    q = x_td[IQ] / np.linalg.norm(x_td[IQ])
    solve = np.array([r["solve_s"] for r in replans if r["success"]])
    path = max_violation(X, U, t_td, problem)
    return {
        "t_touchdown": float(t_td),
        "r_touchdown": x_td[IR].tolist(), "v_touchdown": x_td[IV].tolist(),
        "position_error": float(np.linalg.norm(x_td[IR] - np.array(problem.r_final))),
        "velocity_error": float(np.linalg.norm(x_td[IV] - np.array(problem.v_final))),
        "attitude_error_deg": attitude_error_deg(q, problem.q_final),
        "rate_error": float(np.linalg.norm(x_td[IW] - np.array(problem.omega_final))),
        "fuel": float(x0_true[IM] - x_td[IM]), "m_touchdown": float(x_td[IM]),
        "path_violation": path, "max_path_violation": float(max(0.0, *path.values())),
        "replan_count": len(replans), "failed": sum(1 for r in replans if not r["success"]),
        "late": sum(1 for r in replans if r["late"]), "used": sum(1 for r in replans if r["used"]),
        "solve_s_max": float(solve.max()) if solve.size else None,
        "solve_s_p95": float(np.percentile(solve, 95)) if solve.size else None,
        "flight": {"t": flight["t"][::2] + flight["t"][-1:], "r": X[::2, IR].tolist() + [X[-1, IR].tolist()],
                   "m": X[::2, IM].tolist() + [float(X[-1, IM])],
                   "pieces": flight["pieces"]},
    }


def attitude_error_deg(q, q_ref) -> float:
    """The rotation angle from q_ref to q (scalar-last unit quaternions): 2 atan2(|dq_v|, |dq_4|) of
    dq = conj(q_ref) (x) q, which keeps its digits for small angles where 2 acos(q . q_ref) rounds to 0."""
    q, r = np.asarray(q, float), np.asarray(q_ref, float)
    v = r[3] * q[:3] - q[3] * r[:3] - np.cross(r[:3], q[:3])
    w = r[3] * q[3] + float(np.dot(r[:3], q[:3]))
    return math.degrees(2.0 * math.atan2(float(np.linalg.norm(v)), abs(w)))


def _finish(rec: dict, t_start: float) -> dict:
    rec["episode_wall_s"] = time.perf_counter() - t_start
    return rec
