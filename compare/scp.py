"""`python -m compare scp`: the SCP variants side by side on the same transcriptions and starts.

Per variant ([algorithm] variant of configs/scvx.toml) x scheme x objective, every start of the study's
multi-start set is solved with an iteration cap (default 300, the bar a variant must clear); the table
gives converged starts out of the set, median iterations and wall time over the starts, the best
converged objective, and whether that answer is the same point as Ipopt's stored answer for the case
(`results/ipopt/cases/<method>_<objective>.json`, the study's same-point rule). One file per case in
`<out>/scvx/variants/cases/`, written as it finishes and reused unless --force; the table is rebuilt from
every case present.
"""
from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import numpy as np

from ocp import methods as M
from ocp.problem import starting_set
from ocp.solution import versions
from ocp.transcription import TRANSCRIPTION_VERSION, Transcription

from . import provenance, reuse, solvers
from .study import _write_json
from .validate import load_validation, relative_gap, same_point, state_distance
from .provenance import is_failed, read_json, write_text

COMMAND = "scp"
HELP = "the SCP variants (scvx, ptr, second-order, augmented) side by side: converged starts, iterations, time, same point as Ipopt"
VARIANTS = ("scvx", "ptr", "second-order", "augmented")


def case_file(out: Path, variant: str, method: str, objective: str) -> Path:
    return Path(out) / "scvx" / "variants" / "cases" / f"{variant}_{method}_{objective}.json"


def case_setup(problem, variant, method, objective, max_iter):
    """(fingerprint, legacy comparison) a stored variants case must match to be reused. The Ipopt comparison
    columns are not part of it: they are read from the stored Ipopt case."""
    o = solvers.get("scvx").load_options(algorithm=variant, max_iter=max_iter)
    scheme = {"variant": variant, "method": method, "objective": objective, "max_iter": max_iter}
    fp = provenance.fingerprint(problem=problem.to_dict(), options=o, scheme=scheme,
                                code={"transcription": TRANSCRIPTION_VERSION})

    def legacy(rec: dict) -> dict:
        return {"problem": (rec.get("problem"), problem.to_dict()), "options": (rec.get("options"), o),
                "scheme": ({k: rec.get(k) for k in scheme}, scheme)}
    return fp, legacy


def run_case(problem, variant, method, objective, max_iter, out, vcfg) -> dict:
    S = solvers.get("scvx")
    o = S.load_options(algorithm=variant, max_iter=max_iter)
    tr = Transcription(problem, method, objective=objective)
    runs = []
    for label, g in starting_set(problem, o["multistart_s"], o["multistart_lateral"]):
        sol = S.solve(tr, g, o)
        runs.append({"guess": label, "status": sol.status, "success": sol.success,
                     "iterations": sol.stats["iterations"], "wall_s": sol.stats["wall_s"],
                     "objective": sol.objective, "X": sol.X.tolist(), "U": sol.U.tolist()})
    ok = [r for r in runs if r["success"]]
    best = min(ok, key=lambda r: r["objective"]) if ok else None
    rec = {"variant": variant, "method": method, "objective": objective, "max_iter": max_iter,
           "starts": len(runs), "converged": len(ok),
           "median_iterations": statistics.median(r["iterations"] for r in runs),
           "median_wall_s": statistics.median(r["wall_s"] for r in runs),
           "median_iterations_converged": statistics.median(r["iterations"] for r in ok) if ok else None,
           "best_objective": best["objective"] if best else None,
           "runs": [{k: v for k, v in r.items() if k not in ("X", "U")} for r in runs],
           "best_X": best["X"] if best else None, "best_U": best["U"] if best else None,
           "options": o, "problem": problem.to_dict(), "versions": versions()}
    rec.update(_against_ipopt(out, rec, vcfg))
    return rec


def _against_ipopt(out, rec, vcfg) -> dict:
    path = Path(out) / "ipopt" / "cases" / f"{rec['method']}_{rec['objective']}.json"
    if rec["best_X"] is None or not path.is_file():
        return {"same_as_ipopt": None, "ipopt_objective": None, "node_distance_to_ipopt": None}
    ip = read_json(path)
    if not ip.get("success"):
        return {"same_as_ipopt": None, "ipopt_objective": ip.get("objective_value"), "node_distance_to_ipopt": None}
    sol = ip["solution"]
    dist = state_distance(np.array(rec["best_X"]), np.array(rec["best_U"]), np.array(sol["X"]), np.array(sol["U"]))
    gap = relative_gap(rec["best_objective"], ip["objective_value"])
    return {"same_as_ipopt": same_point(gap, dist, vcfg), "ipopt_objective": ip["objective_value"],
            "objective_gap_to_ipopt": gap, "node_distance_to_ipopt": dist}


def markdown(records: list, max_iter: int) -> str:
    out = ["# SCP variants side by side", "",
           f"Every start of the study's multi-start set, at most {max_iter} iterations each. Median iterations "
           "and wall time are over all starts (a start that did not converge counts with its cap); 'best' is "
           "the lowest converged objective; 'same as Ipopt' applies the study's same-point rule to that answer "
           "and Ipopt's stored answer of the case.", "",
           "| variant | method | objective | converged | median iterations | median wall s | best objective "
           "| Ipopt objective | node dist. to Ipopt | same as Ipopt |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    order = {v: i for i, v in enumerate(VARIANTS)}
    for r in sorted(records, key=lambda r: (r["objective"], M.ALL_IDS.index(r["method"]), order.get(r["variant"], 9))):
        best = "-" if r["best_objective"] is None else f"{r['best_objective']:.7f}"
        ipo = "-" if r.get("ipopt_objective") is None else f"{r['ipopt_objective']:.7f}"
        dist = "-" if r.get("node_distance_to_ipopt") is None else f"{r['node_distance_to_ipopt']:.1e}"
        same = "-" if r.get("same_as_ipopt") is None else ("✓" if r["same_as_ipopt"] else "×")
        out.append(f"| {r['variant']} | {r['method']} | {r['objective']} | {r['converged']}/{r['starts']} "
                   f"| {r['median_iterations']:g} | {r['median_wall_s']:.2f} | {best} | {ipo} | {dist} | {same} |")
    out += ["", "Totals per variant (all cases present):", "",
            "| variant | converged starts | cases same as Ipopt | summed wall s |", "|---|---|---|---|"]
    for v in VARIANTS:
        rs = [r for r in records if r["variant"] == v]
        if not rs:
            continue
        conv = sum(r["converged"] for r in rs)
        total = sum(r["starts"] for r in rs)
        same = sum(1 for r in rs if r.get("same_as_ipopt"))
        wall = sum(x["wall_s"] for r in rs for x in r["runs"])
        out.append(f"| {v} | {conv}/{total} | {same}/{len(rs)} | {wall:.0f} |")
    return "\n".join(out)


def add_arguments(p, csv) -> None:
    p.add_argument("--variants", type=csv("variant", VARIANTS), default=list(VARIANTS))
    p.add_argument("--methods", type=csv("method", M.ALL_IDS), default=["rk4", "rk6", "gl2", "gl3"])
    p.add_argument("--objectives", type=csv("objective", ("min-fuel", "max-fuel")), default=["min-fuel", "max-fuel"])
    p.add_argument("--max-iter", type=int, default=300, help="iteration cap per start (default 300)")
    p.add_argument("--out", type=Path, default=Path("results"))
    p.add_argument("--force", action="store_true")


def run(args, problem) -> int:
    if not 1 <= args.max_iter <= 100000:
        raise ValueError("--max-iter must be in [1, 100000]")
    vcfg = load_validation()
    t0 = time.perf_counter()
    cases = [(v, m, o) for o in args.objectives for m in args.methods for v in args.variants]
    for i, (v, m, o) in enumerate(cases, 1):
        path = case_file(args.out, v, m, o)
        fp, legacy = case_setup(problem, v, m, o, args.max_iter)
        if not args.force and reuse.stored(path, fp, legacy) is not None:
            print(f"[{i}/{len(cases)}] {v} {m} {o}: reused {path}", flush=True)
            continue
        t1 = time.perf_counter()
        rec = run_case(problem, v, m, o, args.max_iter, args.out, vcfg)
        rec["fingerprint"] = fp
        _write_json(path, rec)
        done = time.perf_counter() - t0
        print(f"[{i}/{len(cases)}] {v} {m} {o}: {rec['converged']}/{rec['starts']} converged, median "
              f"{rec['median_iterations']:g} iterations, same as Ipopt {rec['same_as_ipopt']} "
              f"({time.perf_counter() - t1:.0f} s; elapsed {done:.0f} s, about {done / i * (len(cases) - i):.0f} s left)",
              flush=True)
    records = [read_json(p) for p in sorted((Path(args.out) / "scvx" / "variants" / "cases").glob("*.json"))]
    records = [r for r in records if r.get("max_iter") == args.max_iter]
    md = markdown(records, args.max_iter)
    base = Path(args.out) / "scvx" / "variants"
    _write_json(base.parent / "variants.json", {"max_iter": args.max_iter, "versions": versions(),
                                                "records": [{k: v for k, v in r.items() if k not in ("best_X", "best_U", "options", "problem")}
                                                            for r in records]})
    write_text(base.parent / "variants.md", md + "\n")
    print(md)
    print(f"wrote {base.parent / 'variants.md'} and variants.json ({time.perf_counter() - t0:.0f} s)")
    return 0
