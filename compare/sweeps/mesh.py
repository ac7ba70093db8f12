"""`python -m compare mesh`: Table I's marks against the number of nodes N.

For each N of the node list: the best-known minimizers recomputed on the N-node problem
(`reference.ensure_references`, folder `<out>/mesh/N<k>/`), then every scheme x objective case judged exactly as
Table I's (`study.run_study` with that problem and folder: reuse, fingerprints and resume as the study's),
then each case re-solved warm from its own answer `repeats` times (one executor task a case, stored in
`<out>/mesh/N<k>/<solver>/warm/`, fingerprinted and reused). Writes `<out>/mesh/mesh.md`, `mesh.json` and
the figures, from every N and case stored for the current setup, whichever run solved them (`stored_view`).
"""
from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import time
from pathlib import Path

from ocp import load_problem
from ocp import methods as M
from ocp.config import (ConfigError, check_keys, choice, choice_list, config_path, in_file, load_checked, number,
                        number_list)
from ocp.problem import NODES_RANGE
from ocp.solution import versions
from ocp.transcription import Transcription, check_grid

from compare import solvers
from compare.judge import validate
from compare.judge.reference import ReferenceFailed, current_references, ensure_references, reference_config
from compare.judge.validate import load_study, load_validation
from compare.store import executor, provenance, reuse, view
from compare.store.records import check_warm
from compare.store.summary import write_summary
from compare.sweeps import mesh_report
from compare.sweeps.study import case_path, run_study

COMMAND = "mesh"
HELP = "Table I's marks against the number of nodes N (references recomputed per N), warm-solve times"

OBJECTIVES = ("min-fuel", "max-fuel")
KEYS = ("mesh.nodes", "mesh.solver", "mesh.methods", "mesh.objectives", "multistart.s",
        "multistart.lateral_thrust", "timing.repeats", "timing.workers")
MAX_NODE_VALUES = 20      # each N costs a full Table I study; a longer list is a typo or a runaway sweep
REPEATS_RANGE = (1, 100)
TIMING_WORKERS_RANGE = (0, 64)


# ---------------------------------------------------------------- config

def check_nodes(values, name: str, kind: str = "config key") -> list:
    """A node list: integers in NODES_RANGE, strictly increasing, at most MAX_NODE_VALUES of them."""
    lo, hi = NODES_RANGE
    if not isinstance(values, list) or not values or len(values) > MAX_NODE_VALUES:
        raise ConfigError(f"{kind} '{name}' must be a list of 1 to {MAX_NODE_VALUES} node counts, each an "
                          f"integer in [{lo}, {hi}], got {values!r}")
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ConfigError(f"{kind} '{name}[{i}]' = {v!r} must be an integer in [{lo}, {hi}] "
                              f"(ocp.problem.NODES_RANGE)")
    if any(b <= a for a, b in zip(values, values[1:])):
        raise ConfigError(f"{kind} '{name}' must be strictly increasing, got {values!r}")
    return list(values)


def load_config(path: str = "mesh.toml") -> dict:
    return load_checked(path, _config)


def _config(d: dict) -> dict:
    check_keys(d, KEYS, "mesh.toml")
    mesh = d.get("mesh", {})
    if "nodes" not in mesh:
        raise ConfigError("missing config key 'mesh.nodes'")
    out = {"nodes": check_nodes(mesh["nodes"], "mesh.nodes"),
           "solver": choice(d, "mesh.solver", tuple(solvers.names())),
           "methods": (choice_list(d, "mesh.methods", M.ALL_IDS) if "methods" in mesh
                       else list(load_study()["methods"])),
           "objectives": (choice_list(d, "mesh.objectives", OBJECTIVES) if "objectives" in mesh
                          else list(OBJECTIVES))}
    ms = d.get("multistart")
    if ms is None:
        out["multistart"] = None  # the study's one set, as Table I uses it
    else:
        for key in ("s", "lateral_thrust"):
            if key not in ms:
                raise ConfigError(f"missing config key 'multistart.{key}' (give both or neither)")
        out["multistart"] = {"s": number_list(d, "multistart.s", 0.0, 1e3, lo_open=True),
                             "lateral_thrust": number_list(d, "multistart.lateral_thrust", -10.0, 10.0)}
    tm = d.get("timing", {})
    out["repeats"] = number(d, "timing.repeats", *REPEATS_RANGE, integer=True) if "repeats" in tm else 5
    out["timing_workers"] = (number(d, "timing.workers", *TIMING_WORKERS_RANGE, integer=True)
                             if "workers" in tm else 1)
    return out


def _nodes_arg(text: str) -> list:
    try:
        vals = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--nodes must be comma-separated integers in "
                                         f"[{NODES_RANGE[0]}, {NODES_RANGE[1]}], got {text!r}") from None
    return vals  # range and order checked with the config (settings): one line, before any solve


def _count(name: str, lo: int, hi: int):
    def parse(text):
        try:
            n = int(text)
        except ValueError:
            n = None
        if n is None or not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"{name} must be an integer in [{lo}, {hi}], got {text!r}")
        return n
    return parse


def add_arguments(p, csv) -> None:
    p.add_argument("--nodes", type=_nodes_arg, default=None,
                   help="node counts N, comma-separated (default: configs/mesh.toml mesh.nodes)")
    p.add_argument("--solver", choices=solvers.names(), default=None, help="default: mesh.solver")
    p.add_argument("--methods", type=csv("method", M.ALL_IDS), default=None)
    p.add_argument("--objectives", type=csv("objective", OBJECTIVES), default=None)
    p.add_argument("--repeats", type=_count("--repeats", *REPEATS_RANGE), default=None,
                   help="warm re-solves per case (default: timing.repeats)")
    p.add_argument("--timing-workers", type=_count("--timing-workers", *TIMING_WORKERS_RANGE), default=None,
                   help="timing cases run at once (default: timing.workers = 1, a quiet machine's timings)")
    p.add_argument("--out", type=Path, default=Path("results"))
    p.add_argument("--force", action="store_true", help="solve and time every case again")
    executor.add_arguments(p)


def settings(args) -> dict:
    """mesh.toml with the command line's choices on top."""
    cfg = load_config()
    if getattr(args, "nodes", None) is not None:
        try:
            args.nodes = check_nodes(args.nodes, "--nodes", "argument")
        except ConfigError as exc:  # a command-line value, not a file's: no file name in front
            raise ValueError(str(exc)) from None
    for key in ("nodes", "solver", "methods", "objectives", "repeats"):
        if getattr(args, key, None) is not None:
            cfg[key] = getattr(args, key)
    if getattr(args, "timing_workers", None) is not None:
        cfg["timing_workers"] = args.timing_workers
    return cfg


def options_for(solver: str, cfg: dict) -> dict:
    """The solver's options with the mesh's start set (the same for the references and the cases)."""
    ms = cfg["multistart"]
    over = {} if ms is None else {"multistart.s": ms["s"], "multistart.lateral_thrust": ms["lateral_thrust"]}
    return solvers.get(solver).load_options(**over)


def check(args, problem) -> set:
    """Everything the command reads, before any solve (through check_configs, the CLI's pre-check)."""
    cfg = settings(args)
    load_validation()
    ref = reference_config()
    executor.load_settings()
    for name in {cfg["solver"], ref["solver"]}:
        try:
            options_for(name, cfg)
        except ConfigError as exc:
            raise ConfigError(f"{config_path('mesh.toml')}: multistart with solver {name}: {exc}") from None
    for n in cfg["nodes"]:  # the reference schemes must exist on every grid
        for m in ref["methods"]:
            try:
                check_grid(dataclasses.replace(problem, nodes=n), m)
            except ValueError as exc:
                raise ConfigError(f"{config_path('mesh.toml')}: mesh.nodes: {exc}") from None
    return {cfg["solver"], ref["solver"]}


# ---------------------------------------------------------------- the warm-solve timing (one task a case)

def applicable(problem, method: str) -> str | None:
    """None if the scheme can be transcribed on this grid, else why not (a BDF with only start-up steps)."""
    try:
        check_grid(problem, method)
    except ValueError as exc:
        return str(exc)
    return None


def startup_steps(problem, method: str) -> int:
    """How many of the N-1 intervals a k-step BDF spends in its explicit start-up scheme (0 otherwise)."""
    k = getattr(M.get(method), "k", None)
    return min(k - 1, problem.intervals) if isinstance(k, int) and k > 1 else 0


def warm_case(problem, solver: str, options: dict, method: str, objective: str, answer: dict,
              repeats: int) -> dict:
    """Re-solve one case warm from its own answer `repeats` times, after one untimed solve that builds the
    solver objects. Worker side: everything comes as arguments."""
    tr = Transcription(problem, method, objective=objective)
    guess = tuple(answer[k] for k in ("X", "U", "s", "Y") if k in answer)
    sv = solvers.get(solver)
    first = sv.solve(tr, guess=guess, options=options, warm=True)
    sols = [sv.solve(tr, guess=guess, options=options, warm=True) for _ in range(int(repeats))]
    walls = [s.stats["wall_s"] for s in sols]
    return {"method": method, "objective": objective, "solver": solver, "nodes": problem.nodes,
            "status": sols[-1].status, "success": all(s.success for s in sols),
            "statuses": sorted({s.status for s in sols}), "repeats": int(repeats), "wall_s": walls,
            "median": statistics.median(walls), "min": min(walls), "max": max(walls),
            "iterations": [s.stats.get("iterations") for s in sols],
            "cold_s": first.stats.get("wall_s"), "build_s": first.stats.get("build_s"),
            "versions": versions()}


def warm_path(folder: Path, solver: str, method: str, objective: str) -> Path:
    return Path(folder) / solver / "warm" / f"{method}_{objective}.json"


def _answer(rec: dict) -> dict | None:
    sol = rec.get("solution") if rec.get("success") else None
    if not isinstance(sol, dict):
        return None
    return {k: sol[k] for k in ("X", "U", "s", "Y") if k in sol}


# ---------------------------------------------------------------- the driver

def node_problem(problem, n: int):
    return dataclasses.replace(problem, nodes=int(n))


def run(args, problem) -> int:
    t0 = time.perf_counter()
    cfg = settings(args)
    ex = executor.from_args(args)
    say = (lambda *_: None) if ex["quiet"] else print
    vcfg = load_validation()
    ref_cfg = reference_config()
    solver = cfg["solver"]
    opts = options_for(solver, cfg)
    ref_opts = options_for(ref_cfg["solver"], cfg)
    root = Path(args.out) / "mesh"
    say(f"mesh: N = {', '.join(map(str, cfg['nodes']))}; {solver}; {len(cfg['methods'])} schemes x "
        f"{len(cfg['objectives'])} objectives; {len(opts['multistart']['s']) * len(opts['multistart']['lateral_thrust'])}"
        f" starts; cases run on: {executor.describe(ex['workers'], ex['scheduler'])}")
    records, timings, refs_by_n = {}, {}, {}
    for n in cfg["nodes"]:
        p = node_problem(problem, n)
        folder = root / f"N{n}"
        methods = [m for m in cfg["methods"] if applicable(p, m) is None]
        tn = time.perf_counter()
        try:
            refs = ensure_references(p, ref_cfg["solver"], folder, cfg["objectives"], force=args.force,
                                     progress=say, options=ref_opts, workers=ex["workers"], scheduler=ex["scheduler"])
        except ReferenceFailed as exc:  # no case at this N could be judged: the N is refused, naming it
            raise ReferenceFailed(f"mesh N = {n}: {exc}; leave N = {n} out of --nodes / mesh.nodes") from None
        refs_by_n[n] = refs
        recs = run_study(p, solver, methods, cfg["objectives"], folder, refs, vcfg, force=args.force,
                         options=opts, progress=say, workers=ex["workers"], scheduler=ex["scheduler"],
                         quiet=ex["quiet"])
        here = {(n, r["method"], r["objective"]): r for r in recs}
        records.update(here)
        # timed right after this N's cases, with none of them running: a stopped run keeps whole N columns
        timings.update(_time_cases(problem, cfg, solver, opts, here, root, args.force, say, ex))
        say(f"mesh N = {n}: references, {len(recs)} cases and their warm-solve timing in "
            f"{time.perf_counter() - tn:.1f} s")
    # the summary covers every N and case stored for this setup, not this run's subset (compare.store.view)
    cfg = stored_view(problem, cfg, solver, opts, ref_opts, vcfg, root, records, timings, refs_by_n, say)
    skipped = {n: {m: applicable(node_problem(problem, n), m) for m in cfg["methods"]
                   if applicable(node_problem(problem, n), m) is not None} for n in cfg["nodes"]}
    meta = {"solver": solver, "nodes": cfg["nodes"], "versions": versions(), "problem": problem.to_dict(),
            "validation": vcfg, "methods": cfg["methods"], "objectives": cfg["objectives"],
            "multistart": opts["multistart"], "multistart_starts": len(opts["multistart"]["s"])
            * len(opts["multistart"]["lateral_thrust"]), "reduced_start_set": cfg["multistart"] is not None,
            "timing": {"repeats": cfg["repeats"], "workers": max(cfg["timing_workers"], 1),
                       "executor": executor.describe(cfg["timing_workers"], None)},
            "executor": executor.describe(ex["workers"], ex["scheduler"]), "machine": platform.platform(),
            "cores": executor.available_cores(),
            "references": {str(n): {o: _ref_summary(refs_by_n[n][o]) for o in OBJECTIVES if o in refs_by_n[n]}
                           for n in cfg["nodes"] if n in refs_by_n},
            "skipped": {str(n): s for n, s in skipped.items() if s}, "wall_s": time.perf_counter() - t0}
    rows = build_rows(cfg, solver, records, timings, problem)
    data = {"meta": meta, "rows": rows}
    write_summary(root / "mesh.json", data)
    meta["wall_s"] = time.perf_counter() - t0
    md = mesh_report.markdown(data, table1_marks(Path(args.out), solver))
    provenance.write_text(root / "mesh.md", md)
    figs = mesh_report.figures(data, root)
    meta["wall_s"] = time.perf_counter() - t0
    write_summary(root / "mesh.json", data)
    print(f"\n{md}\n\nwrote {root / 'mesh.md'}, mesh.json, " + ", ".join(f.name for f in figs))
    print(f"mesh wall time {meta['wall_s']:.1f} s")
    return 0


def stored_view(problem, cfg, solver, opts, ref_opts, vcfg, root, records, timings, refs_by_n, say) -> dict:
    """Complete `records`, `timings` and `refs_by_n` (in place) with every sound record of `root`'s N folders
    that this run did not reach and that belongs to its setup (the N-node problem, the options, the validation
    settings, that N's stored references: the fingerprints); returns the config of what the summary shows:
    the N, schemes and objectives present, in the order of configs/mesh.toml."""
    ref_solver = reference_config()["solver"]
    for folder in sorted(f for f in Path(root).glob("N*") if f.is_dir() and f.name[1:].isdigit()):
        n, p = int(folder.name[1:]), node_problem(problem, int(folder.name[1:]))
        if not NODES_RANGE[0] <= n <= NODES_RANGE[1]:
            continue
        refs = dict(refs_by_n.get(n) or {})
        refs.update(current_references(p, ref_solver, folder, set(OBJECTIVES) - set(refs), ref_opts))
        for path in view.files(folder / solver / "cases"):
            m, _, o = path.stem.rpartition("_")
            if (n, m, o) in records or m not in M.ALL_IDS or o not in OBJECTIVES:
                continue
            fp = provenance.fingerprint(**provenance.case_parts(p, opts, vcfg, m, o, solver, refs.get(o)))
            rec, why = view.sound(path, fp, parse=lambda f, m=m, o=o: provenance.check_case(f, m, o, solver))
            view.note_left_out(say, "the mesh summary", path, why or "")
            if rec is not None:
                records[(n, m, o)] = validate.rejudge(rec, vcfg)  # current marks, in memory
                t, _ = view.sound(warm_path(folder, solver, m, o), warm_fingerprint(problem, cfg, solver, opts,
                                                                                    (n, m, o), rec),
                                  parse=lambda f, n=n, m=m, o=o: check_warm(f, m, o, solver, n))
                if t is not None:
                    timings[(n, m, o)] = t
        if any(k[0] == n for k in records):
            refs_by_n[n] = {o: r for o, r in refs.items() if o in {k[2] for k in records if k[0] == n}}
    base, keys = load_config(), list(records)
    return {**cfg, "nodes": sorted({k[0] for k in keys} | set(cfg["nodes"])),
            "methods": view.in_order({k[1] for k in keys} | set(cfg["methods"]), base["methods"], M.ALL_IDS),
            "objectives": view.in_order({k[2] for k in keys} | set(cfg["objectives"]), base["objectives"], OBJECTIVES)}


def _ref_summary(ref: dict | None):
    if not ref:
        return None
    return {"m_final": ref.get("m_final"), "t_final": ref.get("t_final"), "agreed": ref.get("agreed"),
            "agreement": ref.get("agreement")}


def warm_fingerprint(problem, cfg, solver, opts, key, rec) -> dict:
    """What the warm-solve timing of the case `key` = (N, method, objective) with record `rec` depends on."""
    n, m, o = key
    return provenance.fingerprint(problem=node_problem(problem, n).to_dict(), options=opts,
                                  case=(rec.get("fingerprint") or {}).get("sha256"),
                                  scheme={"method": m, "objective": o, "solver": solver},
                                  timing={"repeats": cfg["repeats"], "workers": max(cfg["timing_workers"], 1),
                                          "warm": True})


def _time_cases(problem, cfg, solver, opts, records, root, force, say, ex) -> dict:
    """The warm re-solve timing of every case with an answer: stored ones reused (fingerprint rule), the
    rest run on their own executor (`timing.workers` at once) and written as each finishes."""
    workers = cfg["timing_workers"]
    out, tasks, fps = {}, [], {}
    cases = [k for k, r in records.items() if _answer(r) is not None]
    bar = executor.Progress(len(cases), f"{solver} warm timing", quiet=ex["quiet"], log=say)
    for key in cases:
        n, m, o = key
        rec = records[key]
        path = warm_path(root / f"N{n}", solver, m, o)
        fp = warm_fingerprint(problem, cfg, solver, opts, key, rec)
        old = None if force else reuse.stored(path, fp, lambda msg: bar.note(f"warm {n} {m} {o}: {msg}"),
                                              parse=lambda f, n=n, m=m, o=o: check_warm(f, m, o, solver, n))
        if old is not None:
            out[key] = old
            bar.step(f"warm N={n} {m} {o}: reused {path}")
        else:
            fps[key] = fp
            tasks.append(executor.Task(key, warm_case, (node_problem(problem, n), solver, opts, m, o,
                                                        _answer(rec), cfg["repeats"]),
                                       label=f"warm N={n} {m} {o}"))

    def done(task, value):
        n, m, o = task.key
        if isinstance(value, executor.Failure):
            value = {"method": m, "objective": o, "solver": solver, "nodes": n, "status": value.status,
                     "success": False, "traceback": value.traceback}
        value["fingerprint"] = fps[task.key]
        value["workers"] = max(workers, 1)
        provenance.write_json(warm_path(root / f"N{n}", solver, m, o), value)
        out[task.key] = value
        med = value.get("median")
        bar.step(f"warm N={n} {m} {o}: {value['status']}"
                 + (f", median {med:.3f} s, iterations {value['iterations']}" if med is not None else ""))

    if tasks:
        say(f"warm-solve timing: {len(tasks)} cases, {cfg['repeats']} repeats each, on "
            f"{executor.describe(workers, None)}")
    try:
        # on this machine, never on a remote cluster: the timings are of one known machine and concurrency
        executor.run(tasks, done, workers=workers, scheduler=None)
    finally:
        bar.close()
    return out


def build_rows(cfg, solver, records, timings, problem) -> list:
    """One row per (N, scheme), in node then Table I order; the keys of the mesh.json schema."""
    order = [m for m in M.TABLE_ORDER if m in cfg["methods"]] + [m for m in cfg["methods"] if m not in M.TABLE_ORDER]
    rows = []
    for n in cfg["nodes"]:
        p = node_problem(problem, n)
        for m in order:
            why = applicable(p, m)
            row = {"nodes": n, "method": m, "name": M.get(m).name, "solver": solver,
                   "startup_steps": startup_steps(p, m), "intervals": p.intervals}
            if why is not None:
                row["not_applicable"] = why
            warm, workers = {}, None
            for o in OBJECTIVES:
                rec = records.get((n, m, o))
                cell = None
                if rec is not None:
                    cell = {"status": rec.get("status"), "optim": rec.get("optim"), "ol": rec.get("ol"),
                            "eps_ol": rec.get("eps_ol"), "success": rec.get("success"),
                            "m_final": rec.get("m_final"), "t_final": rec.get("t_final"),
                            "objective_gap": rec.get("objective_gap"), "state_distance": rec.get("state_distance"),
                            "iterations": rec.get("iterations"), "wall_s": rec.get("wall_s"), "vars": rec.get("vars"),
                            "case_wall_s": rec.get("case_wall_s"),
                            "answer_vs_basin_distance": rec.get("answer_vs_basin_distance"),
                            "answer_vs_basin_gap": rec.get("answer_vs_basin_gap"),
                            "basin_objective_gap": rec.get("basin_objective_gap"),
                            "basin_state_distance": rec.get("basin_state_distance"),
                            "start": (rec.get("solution") or {}).get("guess")}
                    if o == "max-fuel":
                        cell["ref_ol"] = rec.get("ref_ol")
                        cell["eps_ref_ol"] = rec.get("eps_ref_ol")
                elif why is not None and o in cfg["objectives"]:
                    cell = {"status": "not applicable", "optim": None, "ol": None, "eps_ol": None}
                    if o == "max-fuel":
                        cell.update(ref_ol=None, eps_ref_ol=None)
                row[o.replace("-", "_")] = cell
                t = timings.get((n, m, o))
                if t is not None and t.get("median") is not None:
                    warm[o] = {"median": t["median"], "min": t["min"], "max": t["max"], "repeats": t["repeats"],
                               "iterations": _mid(t.get("iterations")), "status": t.get("status"),
                               "cold_s": t.get("cold_s")}
                    workers = t.get("workers")
                elif rec is not None:
                    warm[o] = None
            row["warm_solve_s"] = warm
            row["workers"] = workers
            rows.append(row)
    return rows


def _mid(vals):
    vals = [v for v in (vals or []) if v is not None]
    return int(statistics.median(vals)) if vals else None


def table1_marks(out: Path, solver: str) -> dict | None:
    """The committed Table I marks of this solver ({method: {objective_key: {optim, ol, ref_ol}}}), if any."""
    path = Path(out) / solver / "table1.json"
    if not path.is_file():
        return None
    try:
        rows = provenance.read_json(path)["rows"]
    except (ValueError, KeyError, TypeError):
        return None
    keys = ("optim", "ol", "ref_ol", "eps_ol", "eps_ref_ol", "m_final", "answer_vs_basin_distance")
    marks = {r["id"]: {k: {x: (r.get(k) or {}).get(x) for x in keys} for k in ("min_fuel", "max_fuel")} for r in rows}
    for mid, cells in marks.items():  # the start that won each Table I case (explains an Optim difference)
        for k, cell in cells.items():
            try:
                rec = provenance.read_json(case_path(out, solver, mid, k.replace("_", "-")))
                cell["start"] = (rec.get("solution") or {}).get("guess")
            except (OSError, ValueError):
                cell["start"] = None
    return marks


# the CLI's pre-check (compare/cli.py): this command's own configs, validated before any solve; the solvers it uses
def check_configs(args) -> set:
    return in_file("mesh.toml", lambda: check(args, load_problem(args.problem)))
