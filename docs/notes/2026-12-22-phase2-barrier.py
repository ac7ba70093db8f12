"""Issue 26 (2026-12-22): what the exact-Hessian phase does after the limited-memory phase 1, for both NLP
families, by its initial barrier mu_init (Fatrop with bound_push 1e-9, as configs/fatrop.toml):

1. min-fuel from the default guess (s = 5, lateral thrust 0.1) on rk4, rk6, gl2, gl3: Ipopt's phase 2 at
   mu_init 1e-6 (configs/ipopt.toml), 1e-8, 1e-9, and Fatrop after the same phase 1 at the same values;
2. Fatrop at mu_init 1e-6, 1e-8, 1e-9 after phase 1 from three starts of the study's set (s = 4, 7, 14 s),
   both objectives, rk4, gl2, gl3, against Ipopt's two phases as configured ("OTHER": another m_N).

Run from the project's root: python docs/notes/2026-12-22-phase2-barrier.py (about 4 minutes).
"""
import copy
import sys
from pathlib import Path

sys.path.insert(0, str(Path.cwd()))
from compare import solvers  # noqa: E402
from nlp import fatrop  # noqa: E402
from nlp.solver import run_phase  # noqa: E402
from ocp.problem import load_problem, straight_line_guess  # noqa: E402
from ocp.solver import as_z  # noqa: E402
from ocp.transcription import Transcription  # noqa: E402

MU = (1e-6, 1e-8, 1e-9)


def fatrop_after(t, z, base, mu):
    o = copy.deepcopy(base)
    o["fatrop"].update(mu_init=mu, bound_push=1e-9)
    return fatrop.solve_from(t, z, o, "phase 1")


def main():
    p = load_problem()
    ipopt, fat = solvers.get("ipopt"), solvers.get("fatrop")
    io = ipopt.load_options()
    base = fat.load_options(**{"phase1.enabled": False})
    guess = straight_line_guess(p, 5.0, lateral_thrust=0.1)
    print("1. default guess, min-fuel: phase 1 + phase 2 iterations (m_N)")
    for m in ("rk4", "rk6", "gl2", "gl3"):
        t = Transcription(p, m, objective="min-fuel")
        cells = []
        for mu in MU:
            s = ipopt.solve(t, guess, ipopt.load_options(**{"phase2.mu_init": mu}))
            cells.append(f"Ipopt mu {mu:g}: {'+'.join(str(x['iterations']) for x in s.stats['phases'])} "
                         f"({s.m_final:.7f})")
        _rec, z, _ = run_phase(t, "phase1", as_z(t, guess), None, io["ipopt"], io["phase1"])
        for mu in MU:
            s = fatrop_after(t, z, base, mu)
            cells.append(f"Fatrop mu {mu:g}: {_rec['iterations']}+{s.stats['iterations']} ({s.m_final:.7f})")
        print(f"{m}: " + " | ".join(cells), flush=True)
    print("2. Fatrop after phase 1 from three starts, both objectives")
    for obj in ("min-fuel", "max-fuel"):
        for m in ("rk4", "gl2", "gl3"):
            t = Transcription(p, m, objective=obj)
            for sg in (4.0, 7.0, 14.0):
                g = straight_line_guess(p, sg, lateral_thrust=0.1)
                ref = ipopt.solve(t, g, io)
                _rec, z, _ = run_phase(t, "phase1", as_z(t, g), None, io["ipopt"], io["phase1"])
                line = [f"{obj} {m} s={sg}: Ipopt {'+'.join(str(x['iterations']) for x in ref.stats['phases'])} "
                        f"{ref.m_final:.7f}"]
                for mu in MU:
                    s = fatrop_after(t, z, base, mu)
                    same = abs(s.m_final - ref.m_final) <= 1e-6 * abs(ref.m_final)
                    line.append(f"mu {mu:g}: {s.stats['iterations']} {s.m_final:.7f} "
                                f"{'ok' if s.success else s.status}{'' if same else ' OTHER'}")
                print(" | ".join(line), flush=True)


if __name__ == "__main__":
    main()
