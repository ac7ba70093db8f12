"""Issue 23 (2026-12-22): the Newton polish with a lifted scheme's stages condensed out of its KKT matrices
(scvx/kkt_condense.py) against the full factor, SCvx default, from the default guess (s = 5, lateral
thrust 0.1), min- and max-fuel:

1. per scheme: SCP iterations, the polish tries (iteration, status, Newton iterations), the objective and
   node differences, and the polish's seconds, full factor -> condensed (TR-BDF2, one stage per interval,
   was left on the full factor until 2026-12-24, when this command showed it gaining too);
2. gl3 max-fuel, the last Newton KKT matrix of the polish: its size, SuperLU's factor entries, and the
   median of 20 factorizations and of 50 solves, full and condensed.

Run from the project's root: python docs/notes/2026-12-22-polish-condensed.py (about 2 minutes).
"""
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path.cwd()))
import scvx.polish as P  # noqa: E402
from compare import solvers  # noqa: E402
from ocp.problem import load_problem, straight_line_guess  # noqa: E402
from ocp.transcription import Transcription  # noqa: E402


def solve(p, m, obj, guess, min_stages):
    """A fresh transcription's SCvx solve (warm: the second of two) with the polish condensing from
    min_stages lifted unknowns per interval."""
    P.CONDENSE_MIN_STAGES = min_stages
    t = Transcription(p, m, objective=obj)
    S = solvers.get("scvx")
    o = S.load_options()
    S.solve(t, guess, o)
    return t, S.solve(t, guess, o)


def timed(f, n):
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(out)


def main():
    p = load_problem()
    guess = straight_line_guess(p, 5.0, lateral_thrust=0.1)
    default = P.CONDENSE_MIN_STAGES
    print("| scheme | objective | SCP iterations | same polish tries | objective diff | node diff | polish s, full -> condensed |")
    print("|---|---|---|---|---|---|---|")
    for m in ("gl2", "gl3", "lobatto3a", "trbdf2"):
        for obj in ("min-fuel", "max-fuel"):
            _, a = solve(p, m, obj, guess, 10 ** 9)
            _, b = solve(p, m, obj, guess, 1)
            same = [e[:3] for e in a.stats["polish_log"]] == [e[:3] for e in b.stats["polish_log"]]
            print(f"| {m} | {obj} | {a.stats['iterations']} / {b.stats['iterations']} | {same} | "
                  f"{abs(a.objective - b.objective):.1e} | {np.max(np.abs(a.X - b.X)):.1e} | "
                  f"{a.stats['polish_s']:.2f} -> {b.stats['polish_s']:.2f} |", flush=True)
    P.CONDENSE_MIN_STAGES = default
    # the last Newton matrix of gl3 max-fuel's polish, factored both ways
    t, sol = solve(p, "gl3", "max-fuel", guess, default)
    z = t.pack(sol.X, sol.U, sol.s, sol.Y)
    y = np.zeros(t.g.shape[0])
    row = []
    for condense in (False, True):
        pol = P.NewtonPolish(t, condense=condense)
        g, jn, _gf, _f = pol.parts(z)
        rows, _b, bnd, _bv = pol.identify(z, g, np.arange(t.n_z), 1e-2)
        F = np.setdiff1d(np.arange(t.n_z), bnd)
        pat = pol.pattern(rows, F, np.ones(t.n_z))
        hn = pol.hess_nz(z, y)
        fac = pat.newton(hn, jn, 1e-3)
        lu = fac.lu
        rhs = np.random.default_rng(0).normal(size=pat.n)
        row.append((lu.shape[0], lu.L.nnz + lu.U.nnz, timed(lambda: pat.newton(hn, jn, 1e-3), 20),
                    timed(lambda: fac.solve(rhs), 50)))
    print("\n| gl3 max-fuel KKT | rows factored | factor entries | factorization ms | solve ms |")
    print("|---|---|---|---|---|")
    for name, (n, nnz, f_ms, s_ms) in zip(("full", "condensed"), row):
        print(f"| {name} | {n:,} | {nnz:,} | {f_ms:.2f} | {s_ms:.3f} |")


if __name__ == "__main__":
    main()
