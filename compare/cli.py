"""`python -m compare`: the only place that knows about files, processes and progress.

    python -m compare methods [--json] [--lifting paper|minimal]
    python -m compare reference [--solver ipopt|scvx] [--out DIR]
    python -m compare [--solver ipopt|scvx|both] [--methods rk4,gl2] [--objectives min-fuel] [--out DIR] [--force]
    python -m compare bench [--solver ipopt|scvx] [--repeats 5]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from ocp import load_problem
from ocp.config import config_path, load_toml
from ocp import methods as M
from ocp.solution import versions
from ocp.transcription import OBJECTIVES, Transcription

from . import report
from .reference import compute_reference, load_reference, reference_config, save_reference
from .study import run_study, solver_function
from .validate import load_validation

SUBCOMMANDS = ("methods", "reference", "study", "bench")


def _csv(kind, allowed):
    def parse(text):
        items = [t.strip() for t in text.split(",") if t.strip()]
        bad = [t for t in items if t not in allowed]
        if bad or not items:
            raise argparse.ArgumentTypeError(f"unknown {kind} {', '.join(bad) or '(none)'}; allowed: {', '.join(allowed)}")
        return items
    return parse


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", default="rocket.toml", help="problem config (default configs/rocket.toml)")
    sub = ap.add_subparsers(dest="command")
    m = sub.add_parser("methods", help="left half of Table I (properties computed from the coefficients)")
    m.add_argument("--json", action="store_true")
    m.add_argument("--lifting", choices=("paper", "minimal"), default="paper")
    m.add_argument("--all", action="store_true", help="include the dop853 reference scheme")
    r = sub.add_parser("reference", help="recompute the best-known minimizers (gl3 and dop853 must agree)")
    r.add_argument("--solver", choices=("ipopt", "scvx"), default="ipopt")
    r.add_argument("--objectives", type=_csv("objective", ("min-fuel", "max-fuel")), default=["min-fuel", "max-fuel"])
    r.add_argument("--out", type=Path, default=Path("results"))
    s = sub.add_parser("study", help="the Table I study (default command)")
    s.add_argument("--solver", choices=("ipopt", "scvx", "both"), default="ipopt")
    s.add_argument("--methods", type=_csv("method", M.ALL_IDS), default=None)
    s.add_argument("--objectives", type=_csv("objective", ("min-fuel", "max-fuel")), default=None)
    s.add_argument("--out", type=Path, default=Path("results"))
    s.add_argument("--force", action="store_true", help="recompute cases that already have a result file")
    b = sub.add_parser("bench", help="repeated warm solves on min-fuel (median, min, max)")
    b.add_argument("--solver", choices=("ipopt", "scvx"), default="ipopt")
    b.add_argument("--methods", type=_csv("method", M.ALL_IDS), default=["rk4", "rk6", "gl2", "gl3"])
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument("--s-guess", type=float, default=5.0, help="t_f of the straight-line guess")
    b.add_argument("--lateral-thrust", type=float, default=0.1,
                   help="body-z thrust of the guess; 0 keeps both families in the plane (a saddle)")
    return ap


def cmd_methods(args, problem) -> int:
    ids = M.ALL_IDS if args.all else M.TABLE_ORDER
    rows = report.methods_rows(problem, args.lifting, ids)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(f"Table I, left half ({args.lifting} lifting; NNZ = constraint-Jacobian non-zeros + lower-triangle "
              f"Hessian-of-Lagrangian non-zeros, structural, over all decision variables)\n")
        print(report.methods_markdown(rows))
    return 0


def _ensure_references(problem, solver_name, out, objectives, force=False, progress=print, options=None) -> dict:
    refs = {}
    for obj in objectives:
        rec = None if force else load_reference(out, obj)
        if rec is None:
            progress(f"best-known {obj} minimizer: solving with {', '.join(reference_config()['methods'])} ...")
            solve, _ = solver_function(solver_name, options)
            rec = compute_reference(problem, obj, solve, solver_name, progress=progress)
            path = save_reference(out, rec)
            progress(f"  stored {path} (agreed: {rec['agreed']})")
        refs[obj] = rec
        if not rec["agreed"]:
            progress(f"WARNING: the {obj} reference methods disagree: {rec['agreement']}")
    return refs


def cmd_reference(args, problem) -> int:
    refs = _ensure_references(problem, args.solver, args.out, args.objectives, force=True)
    return 0 if all(r["agreed"] for r in refs.values()) else 1


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def cmd_study(args, problem) -> int:
    vcfg = load_validation()
    study = load_toml(config_path("study.toml"))["study"]
    methods = args.methods or study["methods"]
    objectives = args.objectives or study["objectives"]
    solvers = ("ipopt", "scvx") if args.solver == "both" else (args.solver,)
    t0 = time.perf_counter()
    # The best-known minimizers come from the NLP family (paper Sec. IV); both families are judged by them.
    refs = _ensure_references(problem, "ipopt", args.out, ("min-fuel", "max-fuel"))
    all_records, all_rows = {}, {}
    for solver in solvers:
        records = run_study(problem, solver, methods, objectives, args.out, refs, vcfg, force=args.force)
        rows = report.table1(records, problem)
        md = report.table1_markdown(rows, solver, refs)
        cmp_md, summary = report.paper_comparison(rows)
        md += "\n\n## Against the paper's Table I\n\n" + cmp_md + "\n"
        _write(args.out / solver / "table1.md", md)
        meta = {"solver": solver, "versions": versions(), "problem": problem.to_dict(), "validation": vcfg,
                "machine": platform.platform(), "wall_s": time.perf_counter() - t0}
        _write(args.out / solver / "table1.json", json.dumps({"meta": meta, "rows": rows}, indent=1))
        print(f"\n{md}\n\nwrote {args.out / solver / 'table1.md'} and table1.json")
        all_records[solver], all_rows[solver] = records, rows
    if len(solvers) == 2:
        md = report.side_by_side(all_rows["ipopt"], all_rows["scvx"], all_records["ipopt"], all_records["scvx"], vcfg)
        _write(args.out / "table1.md", md)
        print(f"\n{md}\n\nwrote {args.out / 'table1.md'}")
    print(f"study wall time {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_bench(args, problem) -> int:
    if args.repeats < 1:
        print("--repeats must be at least 1", file=sys.stderr)
        return 2
    print(f"bench: {args.solver}, min-fuel, {args.repeats} warm repeats from the straight-line guess "
          f"(s = {args.s_guess:g}, lateral thrust {args.lateral_thrust:g}); {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, python {platform.python_version()}")
    share = "function-evaluation share" if args.solver == "ipopt" else "share outside Clarabel"
    print(f"| method | transcription build s | cold (solver build + first solve) s | warm median s | min s | max s "
          f"| iterations | {share} | status |")
    print("|---|---|---|---|---|---|---|---|---|")
    for mid in args.methods:
        t0 = time.perf_counter()
        tr = Transcription(problem, mid, objective="min-fuel")
        build_s = time.perf_counter() - t0
        if args.solver == "ipopt":
            from nlp.bench import bench as nb

            res = nb(tr, args.repeats, s_guess=args.s_guess, lateral_thrust=args.lateral_thrust)
        else:
            import scvx
            from ocp import straight_line_guess

            res = scvx.bench(tr, repeats=args.repeats,
                             guess=straight_line_guess(problem, args.s_guess, lateral_thrust=args.lateral_thrust))
        share = res.get("eval_share", res.get("outside_share"))
        print(f"| {mid} | {build_s:.2f} | {res.get('cold_build_s', float('nan')):.2f} | {res['median_s']:.3f} | {res['min_s']:.3f} | {res['max_s']:.3f} "
              f"| {res.get('iterations')} | {share if share is None else f'{share:.0%}'} | {res.get('status')} "
              f"(m_N {res.get('m_final', float('nan')):.6f}) |")
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not any(a in SUBCOMMANDS for a in argv if not a.startswith("-")):
        # `python -m compare --solver ipopt` runs the study
        idx = 0
        if argv[:1] == ["--problem"]:
            idx = 2
        argv.insert(idx, "study")
    args = build_parser().parse_args(argv)
    problem = load_problem(args.problem)
    return {"methods": cmd_methods, "reference": cmd_reference, "study": cmd_study, "bench": cmd_bench}[args.command](args, problem)
