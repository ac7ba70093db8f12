"""`python -m compare`: the only place that knows about files, processes and progress.

    python -m compare methods [--json] [--lifting paper|minimal]
    python -m compare reference [--solver NAME] [--out DIR]
    python -m compare [--solver NAME[,NAME...]|both] [--methods rk4,gl2] [--objectives min-fuel] [--out DIR] [--force]
    python -m compare bench [--solver NAME[,NAME...]] [--repeats 5] [--json]

Solver names are those of `compare.solvers.REGISTRY`; the defaults and what 'both' means are in
configs/study.toml.

Subcommands that live in their own modules are listed in `PLUGINS`: each module has COMMAND, HELP,
add_arguments(parser, csv) and run(args, problem) -> int.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

from ocp import load_problem
from ocp.config import config_path, load_toml
from ocp import methods as M
from ocp.solution import versions

from . import report
from .reference import compute_reference, load_reference, reference_config, save_reference
from .study import run_study, solver_function
from .validate import load_validation

import importlib

from . import solvers

# Subcommands defined in their own modules (see the module docstring).
PLUGINS = ("compare.bench", "compare.analyze", "compare.plot", "compare.divert", "compare.scp",
           "compare.adversarial")
SUBCOMMANDS = ("methods", "reference", "study")


def _plugins() -> dict:
    return {mod.COMMAND: mod for mod in (importlib.import_module(name) for name in PLUGINS)}


def _csv(kind, allowed):
    def parse(text):
        items = [t.strip() for t in text.split(",") if t.strip()]
        bad = [t for t in items if t not in allowed]
        if bad or not items:
            raise argparse.ArgumentTypeError(f"unknown {kind} {', '.join(bad) or '(none)'}; allowed: {', '.join(allowed)}")
        return items
    return parse


def _solver_list(text):
    both = ",".join(load_toml(config_path("study.toml"))["study"]["both"])
    return _csv("solver", solvers.names())(both if text == "both" else text)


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
    r.add_argument("--solver", choices=solvers.names(), default=reference_config()["solver"])
    r.add_argument("--objectives", type=_csv("objective", ("min-fuel", "max-fuel")), default=["min-fuel", "max-fuel"])
    r.add_argument("--out", type=Path, default=Path("results"))
    s = sub.add_parser("study", help="the Table I study (default command)")
    study_cfg = load_toml(config_path("study.toml"))["study"]
    s.add_argument("--solver", type=_solver_list, default=list(study_cfg["solvers"]),
                   help=f"one or more of {', '.join(solvers.names())}, comma-separated ('both' = "
                        f"{','.join(study_cfg['both'])})")
    s.add_argument("--methods", type=_csv("method", M.ALL_IDS), default=None)
    s.add_argument("--objectives", type=_csv("objective", ("min-fuel", "max-fuel")), default=None)
    s.add_argument("--out", type=Path, default=Path("results"))
    s.add_argument("--force", action="store_true", help="recompute cases that already have a result file")
    for name, mod in _plugins().items():
        mod.add_arguments(sub.add_parser(name, help=mod.HELP), _csv)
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
    """Atomically: a temporary file in the same folder, then a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _all_cases(out: Path, solver: str, fresh: list) -> list:
    """Every case present for a solver (this run's fresh records first), so a table made by a
    `--methods` run covers the cases other runs left in the folder too."""
    seen = {(r["method"], r["objective"]) for r in fresh}
    records = list(fresh)
    for path in sorted((Path(out) / solver / "cases").glob("*.json")):
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError):
            continue  # an unreadable file is left for the study to report when it reuses it
        key = (rec.get("method"), rec.get("objective"))
        if key not in seen and None not in key:
            seen.add(key)
            records.append(rec)
    return records


def cmd_study(args, problem) -> int:
    vcfg = load_validation()
    study = load_toml(config_path("study.toml"))["study"]
    methods = args.methods or study["methods"]
    objectives = args.objectives or study["objectives"]
    names = args.solver
    t0 = time.perf_counter()
    # The best-known minimizers come from the NLP family (paper Sec. IV); both families are judged by them.
    refs = _ensure_references(problem, reference_config()["solver"], args.out, ("min-fuel", "max-fuel"))
    all_records, all_rows = {}, {}
    for solver in names:
        fresh = run_study(problem, solver, methods, objectives, args.out, refs, vcfg, force=args.force)
        records = _all_cases(args.out, solver, fresh)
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
    if len(names) >= 2:
        md = report.side_by_side(all_rows, all_records, vcfg, {n: solvers.get(n).label for n in names})
        both = load_toml(config_path("study.toml"))["study"]["both"]
        name = "table1.md" if list(names) == list(both) else f"table1_{'_'.join(names)}.md"
        _write(args.out / name, md)
        print(f"\n{md}\n\nwrote {args.out / name}")
    print(f"study wall time {time.perf_counter() - t0:.1f} s")
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    plugins = _plugins()
    if not any(a in SUBCOMMANDS or a in plugins for a in argv if not a.startswith("-")):
        # `python -m compare --solver NAME` runs the study
        idx = 0
        if argv[:1] == ["--problem"]:
            idx = 2
        argv.insert(idx, "study")
    args = build_parser().parse_args(argv)
    problem = load_problem(args.problem)
    handlers = {"methods": cmd_methods, "reference": cmd_reference, "study": cmd_study}
    handlers.update({name: mod.run for name, mod in plugins.items()})
    return handlers[args.command](args, problem)
