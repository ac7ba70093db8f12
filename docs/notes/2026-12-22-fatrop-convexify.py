"""Issue 26 (2026-12-22): can Fatrop get past the planar saddle alone, with its Hessian convexified instead
of Ipopt's limited-memory phase? Fatrop from the default guess (s = 5, lateral thrust 0.1), min-fuel, rk4
and gl2, with CasADi's convexify_strategy (none, regularize, eigen-reflect, eigen-clip; margin 1e-7, and
1e-4 for eigen-clip): iterations, Fatrop's return flag, m_N, wall time.

Run from the project's root: python docs/notes/2026-12-22-fatrop-convexify.py (about 1 minute).
"""
import sys
import time
from pathlib import Path

import casadi as ca

sys.path.insert(0, str(Path.cwd()))
from compare import solvers  # noqa: E402
from nlp import fatrop  # noqa: E402
from ocp.problem import load_problem, straight_line_guess  # noqa: E402
from ocp.solver import as_z  # noqa: E402
from ocp.transcription import Transcription  # noqa: E402

STRATEGIES = (("none", None), ("regularize", 1e-7), ("eigen-reflect", 1e-7), ("eigen-clip", 1e-7),
              ("eigen-clip", 1e-4))


def main():
    p = load_problem()
    guess = straight_line_guess(p, 5.0, lateral_thrust=0.1)
    fo = solvers.get("fatrop").load_options()
    print("| scheme | convexify_strategy | margin | iterations | return flag | m_N | wall s |")
    print("|---|---|---|---|---|---|---|")
    for m in ("rk4", "gl2"):
        t = Transcription(p, m, objective="min-fuel")
        nlp = fatrop.FatropNLP(t)
        w0 = nlp.embed(as_z(t, guess))
        for strategy, margin in STRATEGIES:
            opts = {**nlp.structure(), "print_time": False, "fatrop": dict(fo["fatrop"])}
            if margin is not None:
                opts.update(convexify_strategy=strategy, convexify_margin=margin)
            S = ca.nlpsol("x", "fatrop", {"x": nlp.w, "f": nlp.f, "g": nlp.g}, opts)
            t0 = time.perf_counter()
            r = S(x0=w0, lbx=nlp.lbw, ubx=nlp.ubw, lbg=nlp.lbg, ubg=nlp.ubg)
            wall = time.perf_counter() - t0
            st = S.stats()
            print(f"| {m} | {strategy} | {margin or '-'} | {st['iter_count']} | "
                  f"{st.get('fatrop', {}).get('return_flag')} | {-float(r['f']):.7f} | {wall:.3f} |", flush=True)


if __name__ == "__main__":
    main()
