"""Issue 26's second measurement (2026-12-22): Fatrop after Ipopt's limited-memory phase. Min-fuel from the
default guess (s = 5, lateral thrust 0.1) on rk4, rk6, gl2 and gl3; deterministic iteration counts and m_N:

1. Fatrop from Ipopt's full phase-1 point with mu_init = 1e-6, with Fatrop's default bound_push and with
   bound_push = 1e-9 (Ipopt's phase 2 pushes its warm start off the bounds by warm_start_bound_push = 1e-9;
   Fatrop's bound_push is its push of the initial point, 1e-2 by default);
2. an earlier hand-over: Ipopt's phase 1 capped at 10, 20 and 30 iterations, then Fatrop (mu_init 1e-6,
   bound_push 1e-9), against Ipopt's own two phases: does Fatrop still reach the same minimizer?

Run from the project's root: python docs/notes/2026-12-22-fatrop-handover.py (a few minutes).
"""
import copy
import sys
from pathlib import Path

sys.path.insert(0, str(Path.cwd()))
from compare import solvers  # noqa: E402
from nlp import fatrop  # noqa: E402
from ocp.problem import load_problem, straight_line_guess  # noqa: E402
from ocp.transcription import Transcription  # noqa: E402


def main():
    p = load_problem()
    guess = straight_line_guess(p, 5.0, lateral_thrust=0.1)
    ipopt, fat = solvers.get("ipopt"), solvers.get("fatrop")
    caps = (10, 20, 30)
    print("| scheme | Ipopt two phases | full phase 1 + Fatrop, bound_push 1e-2 | same, bound_push 1e-9 | "
          + " | ".join(f"phase 1 capped at {c} + Fatrop" for c in caps) + " |")
    print("|---|---|---|---|" + "---|" * len(caps))

    def cell(s, first=None):
        ok = "" if s.success else f", {s.status}"
        head = f"{first} + " if first is not None else ""
        return f"{head}{s.stats['iterations'] - (first or 0)} ({s.m_final:.7f}{ok})"

    for m in ("rk4", "rk6", "gl2", "gl3"):
        t = Transcription(p, m, objective="min-fuel")
        both = ipopt.solve(t, guess, ipopt.load_options())
        base = fat.load_options(**{"phase1.enabled": False})
        cells = [f"{'+'.join(str(x['iterations']) for x in both.stats['phases'])} ({both.m_final:.7f})"]
        for push, cap in ((1e-2, None), (1e-9, None)) + tuple((1e-9, c) for c in caps):
            over = {"phase2.max_iter": 0}
            if cap is not None:
                over["phase1.max_iter"] = cap
            phase1 = ipopt.solve(t, guess, ipopt.load_options(**over))
            z1 = t.pack(phase1.X, phase1.U, phase1.s, phase1.Y)
            o = copy.deepcopy(base)
            o["fatrop"].update(mu_init=1e-6, bound_push=push)
            s = fatrop.solve_from(t, z1, o, "phase 1")
            cells.append(f"{phase1.stats['iterations']} + {cell(s)}")
        print(f"| {m} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
