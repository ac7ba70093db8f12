"""Issue 26's first measurement (2026-12-20): why Fatrop takes 3-5x Ipopt's iterations. Min-fuel from the
default guess (s = 5, lateral thrust 0.1) on rk4, rk6, gl2 and gl3, iteration counts (deterministic) and m_N:

1. Ipopt as configured (L-BFGS phase 1, then exact-Hessian phase 2), Ipopt with the exact Hessian only
   (phase1.enabled = false), and Fatrop (one exact-Hessian phase), each from the same guess;
2. Ipopt's phase 1 alone (phase2.max_iter = 0), then Fatrop from that point, with Fatrop's default barrier
   start and with mu_init = 1e-6 (a Fatrop setting configs/fatrop.toml does not expose yet).

Run from the project's root: python docs/notes/2026-12-20-fatrop-iterations.py (about 3 minutes).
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
    print("| scheme | Ipopt two phases | Ipopt exact only | Fatrop | Ipopt phase 1 + 2 | Fatrop from phase 1 "
          "| same, mu_init 1e-6 |")
    print("|---|---|---|---|---|---|---|")
    for m in ("rk4", "rk6", "gl2", "gl3"):
        t = Transcription(p, m, objective="min-fuel")
        both = ipopt.solve(t, guess, ipopt.load_options())
        exact = ipopt.solve(t, guess, ipopt.load_options(**{"phase1.enabled": False}))
        cold = fat.solve(t, guess, fat.load_options())
        phase1 = ipopt.solve(t, guess, ipopt.load_options(**{"phase2.max_iter": 0}))
        z1 = t.pack(phase1.X, phase1.U, phase1.s, phase1.Y)
        warm = fatrop.solve_from(t, z1, fat.load_options(), "phase 1")
        o = copy.deepcopy(fat.load_options())
        o["fatrop"]["mu_init"] = 1e-6
        low_mu = fatrop.solve_from(t, z1, o, "phase 1")
        phases = "+".join(str(x["iterations"]) for x in both.stats["phases"])

        def cell(s):
            ok = "" if s.success else f", {s.status}"
            return f"{s.stats['iterations']} ({s.m_final:.7f}{ok})"
        print(f"| {m} | {cell(both)} | {cell(exact)} | {cell(cold)} | {phases} | {cell(warm)} | {cell(low_mu)} |",
              flush=True)


if __name__ == "__main__":
    main()
