"""Issue 23 (2026-12-24): does the trust region shrink too slowly after a poor step inside it? Not kept.

rk4 min-fuel from the default guess rejects three steps in a row (iterations 8-10, six conic solves) whose
length stays 0.087 while the radius goes 1.52 -> 0.46 -> 0.14: the step was inside the region, so shrinking
the radius alone did not change it. The textbook rule (Nocedal & Wright, Algorithm 4.1) shrinks from the
step: eta <- shrink * min(eta, |step|). This measures that rule ("step") against today's ("radius"), and
each with rho2 = 0.75 instead of 0.9 (grow sooner), SCvx default otherwise, on six starts (s = 4, 7, 14 x
lateral thrust 0.1, 1) of rk4 and gl2, both objectives: converged starts, total SCP iterations and conic
solves, and the best m_N reached (min-fuel: highest; max-fuel: lowest).

Run from the project's root: python docs/notes/2026-12-24-shrink-from-step.py (about 6 minutes on 2 cores).
"""
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path.cwd()))

RULES = {"radius": {}, "step": {}, "radius, rho2 0.75": {"rho2": 0.75}, "step, rho2 0.75": {"rho2": 0.75}}
STARTS = [(s, tz) for s in (4.0, 7.0, 14.0) for tz in (0.1, 1.0)]


def _shrink_from_step():
    """Replace the first-order step rule's radius update by the shrink-from-the-step one."""
    from scvx.models import first_order

    def update_radius(self, st, c, o, rec):
        if c.rho < o.rho1:
            st.eta = o.shrink * (min(st.eta, rec.step) if rec.step is not None else st.eta)
        elif c.rho >= o.rho2:
            st.eta = min(st.eta * o.grow, o.eta_max)
    first_order.FirstOrder.update_radius = update_radius


def run(job):
    rule, method, objective, s, tz = job
    if rule.startswith("step"):
        _shrink_from_step()
    from ocp.problem import load_problem, straight_line_guess
    from ocp.transcription import Transcription
    from scvx.solver import solve_from

    p = load_problem()
    t = Transcription(p, method, objective=objective)
    t0 = time.perf_counter()
    sol = solve_from(t, straight_line_guess(p, s, lateral_thrust=tz), RULES[rule] or None)
    return (rule, method, objective, sol.status == "converged", sol.stats["iterations"], sol.stats["solves"],
            sol.stats["m_final"], time.perf_counter() - t0)


def main():
    jobs = [(r, m, o, s, tz) for m in ("rk4", "gl2") for o in ("min-fuel", "max-fuel") for s, tz in STARTS
            for r in RULES]
    with ProcessPoolExecutor(2, max_tasks_per_child=1) as ex:  # one rule per process: the patch stays there
        res = list(ex.map(run, jobs))
    print("| rule | scheme | objective | converged | SCP iterations | conic solves | best m_N | wall s (2 processes) |")
    print("|---|---|---|---|---|---|---|---|")
    for m in ("rk4", "gl2"):
        for o in ("min-fuel", "max-fuel"):
            for r in RULES:
                rows = [x for x in res if x[:3] == (r, m, o)]
                ok = [x[6] for x in rows if x[3]]
                best = (max(ok) if o == "min-fuel" else min(ok)) if ok else float("nan")
                print(f"| {r} | {m} | {o} | {len(ok)}/{len(rows)} | {sum(x[4] for x in rows)} | "
                      f"{sum(x[5] for x in rows)} | {best:.7f} | {sum(x[7] for x in rows):.1f} |", flush=True)


if __name__ == "__main__":
    main()
