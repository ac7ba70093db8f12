"""Issue 26 (2026-12-22): can Fatrop take over from Ipopt's limited-memory phase earlier? Ipopt's phase 1
stopped at tol 1e-3, 1e-4, 1e-6 and its configured 1e-8, then Fatrop (mu_init 1e-6, bound_push 1e-9), on
rk4 and gl2, both objectives, from three starts of the study's set (s = 4, 7, 14 s, lateral thrust 0.1),
beside Ipopt's own two phases (iterations phase 1 + phase 2, m_N, success).

Run from the project's root: python docs/notes/2026-12-22-fatrop-early-handover.py (about 3 minutes).
"""
import copy
import sys
from pathlib import Path

sys.path.insert(0, str(Path.cwd()))

from compare import solvers  # noqa: E402
from nlp import fatrop  # noqa: E402
from nlp.solver import run_phase  # noqa: E402
from ocp.problem import load_problem, straight_line_guess  # noqa: E402
from ocp.transcription import Transcription  # noqa: E402
from ocp.solver import as_z  # noqa: E402


def main():
    p = load_problem()
    ipopt, fat = solvers.get("ipopt"), solvers.get("fatrop")
    io = ipopt.load_options()
    base = fat.load_options(**{"phase1.enabled": False})
    for obj in ("min-fuel", "max-fuel"):
        for m in ("rk4", "gl2"):
            t = Transcription(p, m, objective=obj)
            for sg in (4.0, 7.0, 14.0):
                g = straight_line_guess(p, sg, lateral_thrust=0.1)
                ref = ipopt.solve(t, g, io)
                phases = "+".join(str(x["iterations"]) for x in ref.stats["phases"])
                line = [f"{obj} {m} s={sg}: ipopt {phases} {ref.m_final:.6f} {ref.success}"]
                for tol in (1e-3, 1e-4, 1e-6, 1e-8):
                    common = dict(io["ipopt"], tol=tol, acceptable_tol=max(tol, 1e-6))
                    rec, z, _ = run_phase(t, "phase1x", as_z(t, g), None, common, io["phase1"])
                    o = copy.deepcopy(base)
                    o["fatrop"].update(mu_init=1e-6, bound_push=1e-9)
                    s = fatrop.solve_from(t, z, o, "x")
                    line.append(f"tol {tol:g}: {rec['iterations']}+{s.stats['iterations']} {s.m_final:.6f} "
                                f"{'ok' if s.success else s.status}")
                print(" | ".join(line), flush=True)


if __name__ == "__main__":
    main()
