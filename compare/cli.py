"""`python -m compare`: the command line. It parses the flags, validates every config a command will read
before anything is solved, and hands the command to its module (the study here, each other subcommand in
its own module; where they write is the results store's, compare/store/).

    python -m compare methods [--json] [--lifting paper|minimal]
    python -m compare reference [--solver NAME] [--out DIR]
    python -m compare [--solver NAME[,NAME...]|both] [--methods rk4,gl2] [--objectives min-fuel] [--out DIR] [--force]
    python -m compare bench [--solver NAME[,NAME...]] [--repeats 5] [--json]

Solver names are those of `compare.solvers.REGISTRY`; the defaults and what 'both' means are in
configs/study.toml.

Subcommands that live in their own modules are listed in `PLUGINS`: each module has COMMAND, HELP,
add_arguments(parser, csv), run(args, problem) -> int and, when it reads configs, check_configs(args) -> the
names of the solvers it will use.
"""
from __future__ import annotations

import argparse
import importlib
import json
import platform
import re
import sys
import time
import tomllib
from pathlib import Path

from ocp import load_problem
from ocp import interrupt
from ocp.config import (CONFIG_DIR, CONFIGS_ENV, ConfigError, clear_files_read, clip, config_path, files_read,
                        set_config_dir)
from ocp.solver import multistart_set, refuses
from ocp import methods as M
from ocp.solution import versions

from compare import report, solvers
from compare.judge.reference import current_references, ensure_references, reference_config
from compare.judge.validate import load_study, load_validation
from compare.store import executor, provenance, view
from compare.store.summary import write_summary
from compare.sweeps.study import run_study


# Subcommands defined in their own modules (see the module docstring).
PLUGINS = ("compare.sweeps.bench", "compare.analyses.analyze", "compare.plot", "compare.sweeps.divert", "compare.sweeps.scp",
           "compare.sweeps.adversarial", "compare.sweeps.mesh", "compare.sweeps.dispersion", "compare.recommend",
           "compare.claims.command", "compare.sweeps.closedloop", "compare.export.command")
SUBCOMMANDS = ("methods", "reference", "study")


def _plugins() -> dict:
    return {mod.COMMAND: mod for mod in (importlib.import_module(name) for name in PLUGINS)}


def _csv(kind, allowed):
    def parse(text):
        items = [t.strip() for t in text.split(",") if t.strip()]
        bad = [t for t in items if t not in allowed]
        if bad or not items:
            named = clip(', '.join(bad), 160) or '(none)'
            raise argparse.ArgumentTypeError(f"unknown {kind} {named}; allowed: {', '.join(allowed)}")
        twice = sorted({t for t in items if items.count(t) > 1})
        if twice:  # the same case twice is two solves of one question (and one file written twice)
            raise argparse.ArgumentTypeError(f"{kind} {clip(', '.join(twice), 160)} given twice")
        return items
    return parse


def _solver_list(text):
    both = ",".join(load_study()["both"])
    return _csv("solver", solvers.names())(both if text == "both" else text)


class _Parser(argparse.ArgumentParser):
    """argparse's parser with its error line bounded like every other: an invalid choice of 100,000
    characters is quoted, not echoed whole (the subcommands' parsers are of this class too)."""

    def error(self, message):
        super().error(bounded(message))


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="python -m compare", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", default="rocket.toml", help="problem config (default configs/rocket.toml)")
    ap.add_argument("--debug", action="store_true", help=GLOBAL_HELP["--debug"])
    ap.add_argument("--configs", metavar="DIR", help=GLOBAL_HELP["--configs"])
    sub = ap.add_subparsers(dest="command")
    m = sub.add_parser("methods", help="left half of Table I (properties computed from the coefficients)")
    m.add_argument("--json", action="store_true")
    m.add_argument("--lifting", choices=("paper", "minimal"), default="paper")
    m.add_argument("--all", action="store_true", help="include the dop853 reference scheme")
    r = sub.add_parser("reference", help="recompute the best-known minimizers (gl3 and dop853 must agree)")
    r.add_argument("--solver", choices=solvers.names(), default=reference_config()["solver"])
    r.add_argument("--objectives", type=_csv("objective", ("min-fuel", "max-fuel")), default=["min-fuel", "max-fuel"])
    r.add_argument("--out", type=Path, default=Path("results"))
    executor.add_arguments(r)
    s = sub.add_parser("study", help="the Table I study (default command)")
    study_cfg = load_study()
    s.add_argument("--solver", type=_solver_list, default=list(study_cfg["solvers"]),
                   help=f"one or more of {', '.join(solvers.names())}, comma-separated ('both' = "
                        f"{','.join(study_cfg['both'])})")
    s.add_argument("--methods", type=_csv("method", M.ALL_IDS), default=None)
    s.add_argument("--objectives", type=_csv("objective", ("min-fuel", "max-fuel")), default=None)
    s.add_argument("--out", type=Path, default=Path("results"))
    s.add_argument("--force", action="store_true", help="recompute cases that already have a result file")
    executor.add_arguments(s)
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


def _say(ex: dict):
    """The log of a sweep command: print, or nothing under --quiet."""
    return (lambda *_: None) if ex["quiet"] else print


def cmd_reference(args, problem) -> int:
    ex = executor.from_args(args)
    refs = ensure_references(problem, args.solver, args.out, args.objectives, force=True,
                              progress=_say(ex), workers=ex["workers"], scheduler=ex["scheduler"])
    return 0 if all(r["agreed"] for r in refs.values()) else 1


def _write(path: Path, text: str) -> None:
    """Atomically: a temporary file in the same folder, then a rename."""
    provenance.write_text(path, text)


def _all_cases(out: Path, solver: str, fresh: list, problem=None, say=print) -> list:
    """Every case present for a solver (this run's fresh records first), so a table made by a
    `--methods` run covers the cases other runs left in the folder too. Files that are unreadable, hold
    another scheme than their name says, or were solved for another problem are left out (the study names
    and sets aside a bad file when it reaches that case)."""
    seen = {(r["method"], r["objective"]) for r in fresh}
    records = list(fresh)
    current = provenance.canonical(problem.to_dict()) if problem is not None else None
    for path in sorted((Path(out) / solver / "cases").glob("*.json")):
        method, _, objective = path.stem.rpartition("_")
        if (method, objective) in seen:
            continue  # this run's own record of the case
        try:
            rec = provenance.check_case(path, method, objective, solver)
        except (OSError, provenance.BadFile) as exc:
            say(f"left out of the {solver} table: {path} ({exc}); a run with --methods {method} sets it "
                f"aside and solves it again")
            continue
        if current is not None and provenance.canonical(rec.get("problem")) != current:
            continue
        key = (rec.get("method"), rec.get("objective"))
        if key not in seen and None not in key:
            seen.add(key)
            records.append(rec)
    return records


def _in_study_order(records: list, study: dict) -> list:
    """The table's records objective by objective, scheme by scheme, in the order of study.toml: the table
    (its JSON keys too) is the same whichever run solved which case."""
    objs = view.in_order({r["objective"] for r in records}, study["objectives"])
    meths = view.in_order({r["method"] for r in records}, study["methods"], M.ALL_IDS)
    return sorted(records, key=lambda r: (objs.index(r["objective"]), meths.index(r["method"])))


def _shown_references(problem, out: Path, refs: dict, records: list) -> dict:
    """The best-known minimizers of every objective the table shows, in the study's order: this run's, and
    the stored ones of the objectives only other runs solved (a --objectives run keeps the table's lines)."""
    shown = {r.get("objective") for r in records} - {None}
    others = current_references(problem, reference_config()["solver"], out, shown - set(refs))
    every = {**others, **refs}
    return {o: every[o] for o in view.in_order(every, load_study()["objectives"])}


def cmd_study(args, problem) -> int:
    vcfg = load_validation()
    study = load_study()
    methods = args.methods or study["methods"]
    objectives = args.objectives or study["objectives"]
    names = args.solver
    t0 = time.perf_counter()
    # The best-known minimizers come from the NLP family (paper Sec. IV); both families are judged by them.
    ex = executor.from_args(args)
    say = _say(ex)
    say(f"cases run on: {executor.describe(ex['workers'], ex['scheduler'])}")
    # only the objectives this run solves need their best-known minimizer
    refs = ensure_references(problem, reference_config()["solver"], args.out, objectives,
                              progress=say, workers=ex["workers"], scheduler=ex["scheduler"])
    all_records, all_rows, left_out = {}, {}, {}
    for solver in names:
        # a scheme the solver cannot take at all is left out of its table, with the reason said once
        refused = {m: why for m in methods if (why := refuses(solvers.get(solver), m))}
        for m, why in refused.items():
            say(f"{solver} leaves out {m}: {why}")
        taken = [m for m in methods if m not in refused]
        if refused:
            left_out[solver] = refused
        fresh = run_study(problem, solver, taken, objectives, args.out, refs, vcfg, force=args.force,
                          progress=say, workers=ex["workers"], scheduler=ex["scheduler"], quiet=ex["quiet"])
        records = _in_study_order(_all_cases(args.out, solver, fresh, problem, say), study)
        rows = report.table1(records, problem)
        md = report.table1_markdown(rows, solver, _shown_references(problem, args.out, refs, records))
        cmp_md, summary = report.paper_comparison(rows)
        md += "\n\n## Against the paper's Table I\n\n" + cmp_md + "\n"
        _write(args.out / solver / "table1.md", md)
        meta = {"solver": solver, "versions": versions(), "problem": problem.to_dict(), "validation": vcfg,
                "machine": platform.platform(), "cores": executor.available_cores(),
                "executor": executor.describe(ex["workers"], ex["scheduler"]), "wall_s": time.perf_counter() - t0}
        write_summary(args.out / solver / "table1.json", {"meta": meta, "rows": rows})
        print(f"\n{md}\n\nwrote {args.out / solver / 'table1.md'} and table1.json")
        all_records[solver], all_rows[solver] = records, rows
    if len(names) >= 2:
        md = report.side_by_side(all_rows, all_records, vcfg, {n: solvers.get(n).label for n in names}, left_out)
        both = load_study()["both"]
        name = "table1.md" if list(names) == list(both) else f"table1_{'_'.join(names)}.md"
        _write(args.out / name, md)
        print(f"\n{md}\n\nwrote {args.out / name}")
    print(f"study wall time {time.perf_counter() - t0:.1f} s")
    return 0


# What the error boundary turns into one line on stderr (exit 2): bad configs, arguments, inputs, outputs.
# OSError covers the file errors named in full (missing, not a folder, a folder, no permission, exists as a
# file, disk full): each carries the file name, which the line shows.
ANTICIPATED = (ConfigError, ValueError, OSError, json.JSONDecodeError, tomllib.TOMLDecodeError)
GLOBAL_HELP = {"--debug": "show the traceback of an error instead of one line",
               "--configs": "folder of config files (same names as configs/) used instead of the project's; "
                            f"the environment variable {CONFIGS_ENV} does the same"}


def _split_globals(argv: list) -> tuple[list, dict]:
    """Pull --debug, --configs DIR and --problem FILE out of argv wherever they are (they are global, and
    `python -m compare --solver ipopt --debug` has no subcommand word before them)."""
    rest, glob = [], {"debug": False, "configs": None, "problem": None}
    for prev, a in zip([None, *argv], argv):
        # an empty value is never meant: --out "" would write into the working folder, --configs "" read it
        if a.startswith("--") and a.endswith("=") or (a == "" and prev is not None and prev.startswith("--")):
            raise ValueError(f"{(a or prev).rstrip('=')} needs a value, got an empty one")
    it = iter(argv)
    for a in it:
        name, eq, val = a.partition("=")
        if a == "--debug":
            glob["debug"] = True
        elif name in ("--configs", "--problem"):
            if not eq:
                val = next(it, None)
                if val is None or val.startswith("--"):
                    raise ValueError(f"{name} needs a value")
            glob[name[2:]] = val
        else:
            rest.append(a)
    return rest, glob


def bounded(text: str) -> str:
    """An error text as one line of bounded length, whoever wrote it: each run of more than 160 non-blank
    characters (a user value, a path) cut to its head and tail, then the line to 1,000 characters. The
    messages quote their values shortly themselves (ocp.config.short); this holds where one does not."""
    text = " ".join(str(text).split())
    text = re.sub(r"\S{161,}", lambda m: clip(m.group(), 160), text)
    return clip(text, 1000)


def _error_line(exc: BaseException) -> str:
    if isinstance(exc, json.JSONDecodeError):
        return bounded(f"not valid JSON: {exc}")
    if isinstance(exc, OSError) and exc.filename is not None:
        return bounded(f"{exc.filename}: {exc.strerror or exc}")
    return bounded(str(exc)) or type(exc).__name__


def _study_outputs(args) -> tuple[list, list]:
    """(folders, files) the study or reference command writes under --out."""
    out = args.out
    objectives = ("min-fuel", "max-fuel")
    folders, files = [out / "reference"], [out / "reference" / f"{o}.json" for o in objectives]
    if args.command == "study":
        study = load_study()
        methods, objs = args.methods or study["methods"], args.objectives or study["objectives"]
        for solver in args.solver:
            folders.append(out / solver / "cases")
            files += [out / solver / name for name in ("table1.md", "table1.json")]
            files += [out / solver / "cases" / f"{m}_{o}.json" for m in methods for o in objs]
        if len(args.solver) >= 2:
            both = list(args.solver) == list(study["both"])
            files.append(out / ("table1.md" if both else f"table1_{'_'.join(args.solver)}.md"))
    return folders, files


def _check_outputs(args) -> None:
    """--out (and, for the study, every folder and file it writes there) can take results, and a Dask
    scheduler, if one is named, answers: all before any work."""
    out = getattr(args, "out", None)
    if isinstance(out, Path):
        provenance.check_writable_folder(out)
        if args.command in ("study", "reference"):
            folders, files = _study_outputs(args)
            for folder in folders:
                provenance.check_writable_folder(folder, "--out")
            for f in files:
                if f.is_dir():
                    raise IsADirectoryError(f"--out {out}: {f} is a folder where a result file goes")
    if hasattr(args, "workers"):  # a sweep command: its cluster is reachable before any work
        ex = executor.from_args(args)
        if ex["scheduler"]:
            try:
                executor.check_scheduler(ex["scheduler"])
            except ConfigError as exc:
                if getattr(args, "scheduler", None) is not None:
                    raise
                # the address came from the config, not from a --scheduler the user typed: name the key
                why = str(exc).removeprefix("--scheduler ")
                raise ConfigError(f"{config_path('study.toml')}: config key 'executor.scheduler' = {why}") from None


def _check_configs(args, problem) -> None:
    """Every config the command will read, validated before any solve (each error names file and key)."""
    plugin = _plugins().get(args.command)
    if plugin is not None:
        # each plugin checks its own configs and names the solvers it will use; their options are validated
        # once here, and a command that takes them (scp) solves with these very values
        names = plugin.check_configs(args) if hasattr(plugin, "check_configs") else set()
        args.solver_options = solvers.checked_options(names, getattr(args, "_overrides", {}))
        return
    if args.command not in ("study", "reference"):
        return
    study = load_study()
    from ocp.transcription import check_grid

    for m in (getattr(args, "methods", None) or study["methods"]) + reference_config()["methods"]:
        try:
            check_grid(problem, m)
        except ValueError as exc:
            raise ConfigError(f"{config_path(args.problem)}: {exc}") from None
    load_validation()
    reference_config()
    multistart_set()
    executor.load_settings()
    names = set(getattr(args, "solver", None) or [])
    names = names if isinstance(getattr(args, "solver", None), list) else {args.solver}
    solvers.checked_options(names | {reference_config()["solver"]})


def main(argv=None) -> int:
    command_line = argv is None  # the process exits after this call
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        argv, glob = _split_globals(argv)
        debug = glob["debug"]
        clear_files_read()
        set_config_dir(glob["configs"])
        with interrupt.watching(ignore_after=command_line):  # the message is printed while further Ctrl-C are still ignored
            try:
                return _main(argv, glob)
            except KeyboardInterrupt:
                print("interrupted: every case finished before Ctrl-C is stored (the interrupted one is not); "
                      "run the same command again to resume", file=sys.stderr)
                return 130
    except ANTICIPATED as exc:
        if debug:
            raise
        print(f"error: {_error_line(exc)}", file=sys.stderr)
        return 2
    except SystemExit as exc:
        if not isinstance(exc.code, str):  # argparse's usage errors (2) and plain exits keep their status
            raise
        if debug:
            raise
        print(f"error: {bounded(exc.code)}", file=sys.stderr)  # e.g. plot's "case: no such file"
        return 2
    finally:
        set_config_dir(None)


def _shown(file: str) -> str:
    """A config file as a run prints it: the project's own as configs/<name>, any other as its path."""
    p = Path(file)
    return f"configs/{p.name}" if p.parent.resolve() == CONFIG_DIR else str(p)


def _main(argv: list, glob: dict) -> int:
    plugins = _plugins()
    if not any(a in SUBCOMMANDS or a in plugins for a in argv if not a.startswith("-")) \
            and not (argv and argv[0] in ("-h", "--help")):
        argv.insert(0, "study")  # `python -m compare --solver NAME` runs the study
    if glob["problem"] is not None:
        argv = ["--problem", glob["problem"], *argv]
    args = build_parser().parse_args(argv)
    if args.command is None:
        build_parser().print_help()
        return 0
    problem = load_problem(args.problem)
    _check_configs(args, problem)
    _check_outputs(args)
    handlers = {"methods": cmd_methods, "reference": cmd_reference, "study": cmd_study}
    handlers.update({name: mod.run for name, mod in plugins.items()})
    rc = handlers[args.command](args, problem)
    if not getattr(args, "json", False):  # which files the settings came from (a JSON answer stays JSON alone)
        print(f"configs read: {', '.join(_shown(f) for f in files_read())}")
    return rc
