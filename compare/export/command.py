"""`python -m compare export`: one transcription's PTR guidance as a self-contained C project.

    python -m compare export --method rk4 --objective min-fuel --out DIR [--check] [--nodes N] [--repeats R]
    python -m compare export --method rk4,rk6 --objective min-fuel --out DIR --table results/export

One scheme and objective: DIR is the project. Several (comma-separated): one project each, in
DIR/<method>_<objective>/. --check builds the project (CMake, make -j1, cached by its files), runs it,
and compares its answer with the same variant solved in Python from the same guess, then replays its
controls (eps_OL). --table does the check of every project and writes TABLE/export.md and export.json
with the C solve times beside the same variant in Python, the Python default and Ipopt (compare/export/
table.py). Every error is one line (exit 2).
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from ocp.transcription import Transcription

from . import build as builder
from . import check as checker
from .csource import write_project
from .plan import OBJECTIVES, ExportError, check_objective, check_scheme, export_options, exportable_schemes, make_plan

COMMAND = "export"
HELP = "one transcription's PTR guidance as a self-contained C program (CMake), checked against Python"


def _names(text: str) -> list:
    items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise ExportError("needs a value")
    return items


def add_arguments(p, csv) -> None:
    p.add_argument("--method", default="rk4",
                   help=f"scheme, or comma-separated schemes (exported: {', '.join(exportable_schemes())})")
    p.add_argument("--objective", default="min-fuel", help=f"objective(s): {', '.join(OBJECTIVES)}")
    p.add_argument("--out", type=Path, required=True, help="folder of the C project (one per case when several)")
    p.add_argument("--check", action="store_true", help="build, run, and compare with Python (and replay: eps_OL)")
    p.add_argument("--nodes", type=int, default=None, help="grid nodes instead of configs/rocket.toml's (3..200)")
    p.add_argument("--repeats", type=int, default=10, help="timed solves of the C program (1..1000)")
    p.add_argument("--table", type=Path, default=None, metavar="DIR",
                   help="check every case and write DIR/export.md and DIR/export.json (timing beside Python and Ipopt)")


def cases(args) -> list:
    """(method, objective) pairs, each checked before any work."""
    methods, objectives = _names(args.method), _names(args.objective)
    for m in methods:
        check_scheme(m)
    for o in objectives:
        check_objective(o)
    return [(m, o) for m in methods for o in objectives]


def check_configs(args) -> set:
    cases(args)
    if args.nodes is not None and not (isinstance(args.nodes, int) and 3 <= args.nodes <= 200):
        raise ExportError(f"--nodes {args.nodes}: must be an integer in [3, 200]")
    if not 1 <= args.repeats <= 1000:
        raise ExportError(f"--repeats {args.repeats}: must be in [1, 1000]")
    export_options()  # configs/scvx.toml under the ptr recipe, validated before any build
    if args.check or args.table is not None:
        from compare.judge.validate import load_validation

        load_validation()  # the open-loop check's tolerances
    return {"ptr", "scvx", "ipopt"} if args.table is not None else set()


def export_case(problem, method: str, objective: str, out: Path, check: bool, repeats: int, say=print) -> dict:
    """Export one case into `out`; with `check`, build, run, compare and replay. The case's record."""
    t = Transcription(problem, method, objective=objective)
    t0 = time.perf_counter()
    plan = make_plan(t)
    plan_s = time.perf_counter() - t0
    manifest = write_project(plan, out)
    say(f"{method} {objective}, {t.N} nodes: wrote {out} (plan {plan_s:.1f} s; generated solver "
        f"{'reused' if plan.qoco_build.get('reused') else 'generated'}: pattern {manifest['qoco_pattern']})")
    record = {"method": method, "objective": objective, "nodes": t.N, "project": str(out), "manifest": manifest,
              "plan_s": plan_s}
    if not check:
        return record
    b = builder.build(out)
    say(f"  built {b['program']} ({'cached build' if b['reused'] else 'built now'}: configure "
        f"{b['configure_s']:.1f} s, make {b['build_s']:.1f} s)")
    answer = checker.run_program(b["program"], repeats=repeats)
    sol = checker.python_answer(t)
    cmp = checker.compare_answers(answer, sol)
    ol = checker.open_loop(t, answer)
    tm = answer["times"]
    say(f"  C: {answer['status']} in {answer['iterations']} iterations, m_N = {answer['m_final']:.12g}, "
        f"t_f = {answer['t_final']:.9g}; solve min {1e3 * tm['total_s']['min']:.2f} ms, median "
        f"{1e3 * tm['total_s']['median']:.2f} ms over {answer['repeats']}")
    say(f"  Python (ptr, qoco-custom): {sol.status} in {sol.stats['iterations']} iterations, "
        f"m_N = {sol.m_final:.12g}; |dm_N|/m_N = {cmp['m_final_rel_diff']:.1e}, nodes {cmp['nodes_max_diff']:.1e}, "
        f"controls {cmp['controls_max_diff']:.1e} -> {'same answer' if cmp['same'] else 'DIFFERENT'}")
    eps = ol.get("eps_ol")
    say(f"  eps_OL = {eps:.3e} ({'OL pass' if ol.get('ol') else 'OL fail'})" if eps is not None else
        "  eps_OL: not computed (no finite controls)")
    record.update(build=b, c=answer, python={"status": sol.status, "iterations": sol.stats["iterations"],
                                             "m_final": sol.m_final, "t_final": sol.t_final,
                                             "wall_s": sol.stats["wall_s"]},
                  comparison=cmp, open_loop={k: ol.get(k) for k in ("ol", "eps_ol", "ol_qnorm_drift_max")})
    return record


def run(args, problem) -> int:
    builder.tools()  # no compiler (or cmake, make): said before any generation
    if args.nodes is not None:
        problem = dataclasses.replace(problem, nodes=args.nodes)
    todo = cases(args)
    check = args.check or args.table is not None
    records = []
    for method, objective in todo:
        out = args.out if len(todo) == 1 else args.out / f"{method}_{objective}"
        records.append(export_case(problem, method, objective, out, check, args.repeats))
    if args.table is not None:
        from .table import write_table

        write_table(args, problem, records)
    failed = [r for r in records if check and not r["comparison"]["same"]]
    for r in failed:
        print(f"error: {r['method']} {r['objective']}: the C answer differs from Python's "
              f"({json.dumps({k: r['comparison'][k] for k in ('status_c', 'status_python', 'm_final_rel_diff')})})")
    return 1 if failed else 0
