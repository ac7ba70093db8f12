"""Issue 26 (2026-12-24): Fatrop after a capped Ipopt phase 1, over the study's whole multi-start set. Not kept.

Fatrop's recipe (configs/fatrop.toml) hands Ipopt's limited-memory phase-1 point to Fatrop; on gl3 min-fuel
from the default guess phase 1 is 92 % of the solve (results/bench/nlp.md), so handing over earlier is where
Fatrop could gain. docs/notes/2026-12-22-fatrop-handover.py measured a cap of 30 phase-1 iterations from
the default guess only. This runs the study's 15 starts (configs/study.toml [multistart]) of rk4 and gl3,
both objectives, with the full phase 1 (today) and capped at 30: the best answer's m_N against the stored
Fatrop and Ipopt answers (results/<solver>/cases/), the wall time of the 15 starts, and each start's status
and Fatrop-side iterations.

Run from the project's root: python docs/notes/2026-12-24-fatrop-phase1-cap.py (about 3 minutes).
"""
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path.cwd()))
from compare import solvers  # noqa: E402
from ocp.problem import load_problem  # noqa: E402
from ocp.transcription import Transcription  # noqa: E402


def main():
    p = load_problem()
    fat = solvers.get("fatrop")
    print("| scheme | objective | phase 1 | best m_N | stored Fatrop | stored Ipopt | failed starts | wall s (15 starts) |")
    print("|---|---|---|---|---|---|---|---|")
    for m in ("rk4", "gl3"):
        for obj in ("min-fuel", "max-fuel"):
            stored = {s: json.load(open(f"results/{s}/cases/{m}_{obj}.json"))["m_final"] for s in ("fatrop", "ipopt")}
            for cap in (None, 30):
                t = Transcription(p, m, objective=obj)
                o = fat.load_options()
                if cap:
                    o["phase1"]["settings"]["max_iter"] = cap
                t0 = time.perf_counter()
                sol = fat.solve(t, None, o)
                wall = time.perf_counter() - t0
                bad = [f"{st['guess']}: {st['status']}" for st in sol.stats["starts"] if st["status"] != "Solve_Succeeded"]
                print(f"| {m} | {obj} | {'full' if cap is None else f'capped at {cap}'} | {sol.m_final:.7f} | "
                      f"{stored['fatrop']:.7f} | {stored['ipopt']:.7f} | {len(bad)}{': ' + '; '.join(bad) if bad else ''} "
                      f"| {wall:.1f} |", flush=True)


if __name__ == "__main__":
    main()
