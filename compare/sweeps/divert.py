"""`python -m compare divert`: the lateral-divert feasibility benchmark (paper Sec. V-C) under several
solvers.

For every site of `configs/divert.toml` (a landing target moved across range), every scheme and every
solver: the feasibility problem (zero objective) from the one default guess. Per case: the transcription
build and the solver's cold solve (which builds its solver objects) apart, then warm repeats of the same
solve (median, min, max of the solve's wall time, split into function/derivative evaluation and the rest
from the Solution's shared statistics), iterations, status, t_f and the open-loop landing error
eps_OL = |r_OL(t_f) - r_site| (controls replayed through the continuous dynamics).

Each case is written to `<out>/cases/<site>_<method>_<solver>.json` when it finishes (atomic rename) and
reused by a rerun unless `--force`; `divert.json`, `divert.md` and the figures are rebuilt every run from
every case file of the current setup, whichever run wrote it (`stored_cases`).
"""
from __future__ import annotations

import math
import os
import statistics
import time
import traceback
from pathlib import Path

import numpy as np

from ocp import methods as M
from ocp.config import ConfigError, check_keys, config_path, in_file, load_toml, number, number_list, short
from ocp.problem import straight_line_guess
from ocp.solution import versions
from ocp.transcription import Transcription

from ocp.transcription import TRANSCRIPTION_VERSION

from compare import fmt, solvers
from compare.judge.replay import open_loop
from compare.judge.validate import load_validation
from compare.store import executor, provenance, reuse, view
from compare.store.provenance import is_failed
from compare.sweeps.divert_report import write_report
from compare.store.records import check_divert, check_limit
from compare.sweeps.divert_sites import site_problem

COMMAND = "divert"
HELP = "the lateral-divert feasibility benchmark (paper Sec. V-C) under one or more solvers"


# --- configuration ------------------------------------------------------------------------------
MAX_SITES = 50
OUT = Path("results/divert")  # the default of --out
MAX_REPEATS = 1000  # the range of timing.repeats, for --repeats too
DIVERT_KEYS = ("sites.distances", "guess.s", "guess.lateral_thrust", "timing.repeats", "study.methods",
               "study.solvers", "study.trajectory_method", "study.scaling_methods", "limit.method",
               "limit.solver", "limit.lo", "limit.hi", "limit.tol")


def load_divert(path: str = "divert.toml") -> dict:
    d = load_toml(config_path(path))
    check_keys(d, DIVERT_KEYS, str(config_path(path)))
    # finite, >= 0, and a bounded count: every site is one case per scheme and solver
    dist = number_list(d, "sites.distances", 0.0, max_len=MAX_SITES)
    if sorted(dist) != dist or len(set(dist)) != len(dist):
        raise ConfigError(f"config key 'sites.distances' in {path} must be strictly increasing, got {dist}")
    out = {
        "sites": [{"site": f"D{i + 1}", "distance": float(v)} for i, v in enumerate(dist)],
        "guess_s": number(d, "guess.s", 0.0, lo_open=True),
        "guess_lateral_thrust": number(d, "guess.lateral_thrust"),
        "repeats": number(d, "timing.repeats", 1, 1000, integer=True),
        "limit": {k: d.get("limit", {}).get(k) for k in ("method", "solver")},
    }
    for key in ("lo", "hi", "tol"):
        out["limit"][key] = number(d, f"limit.{key}", 0.0, lo_open=(key == "tol"))
    if out["limit"]["lo"] >= out["limit"]["hi"]:
        raise ConfigError(f"config key 'limit.lo' must be below 'limit.hi' in {path}")
    st = d.get("study", {})
    for key, allowed in (("methods", M.ALL_IDS), ("solvers", solvers.names()), ("scaling_methods", M.ALL_IDS)):
        vals = st.get(key)
        if not isinstance(vals, list) or not vals or any(v not in allowed for v in vals):
            raise ConfigError(f"config key 'study.{key}' in {path} must be a non-empty list from {', '.join(allowed)}")
        out[key] = list(vals)
    tm = st.get("trajectory_method")
    if tm not in M.ALL_IDS:
        raise ConfigError(f"config key 'study.trajectory_method' = {tm!r} must be one of {', '.join(M.ALL_IDS)}")
    out["trajectory_method"] = tm
    if out["limit"]["method"] not in M.ALL_IDS or out["limit"]["solver"] not in solvers.names():
        raise ConfigError(f"config keys 'limit.method' / 'limit.solver' in {path} must name a scheme and a solver")
    return out


def default_guess(problem, cfg: dict):
    """The one start: straight line to the site, t_f = guess.s, lateral thrust toward the site (+z)."""
    side = math.copysign(1.0, problem.r_final[2]) if problem.r_final[2] != 0.0 else 1.0
    return straight_line_guess(problem, cfg["guess_s"], lateral_thrust=side * cfg["guess_lateral_thrust"])


# --- one case -----------------------------------------------------------------------------------------
def eps_ol_to_site(problem, U, s, vcfg: dict):
    """|r_OL(t_f) - r_site|: the controls replayed through the continuous dynamics from x_init."""
    if not (np.all(np.isfinite(U)) and np.isfinite(s) and s > 0):
        return None, None
    try:
        rep = open_loop(problem, U, s, rtol=vcfg["replay_rtol"], atol=vcfg["replay_atol"])
    except Exception:  # a replay that cannot be integrated has no landing error
        return None, None
    return float(np.linalg.norm(rep.r_final - np.array(problem.r_final))), rep


def run_case(problem, site: dict, method: str, solver_name: str, cfg: dict, vcfg: dict, repeats: int,
             overrides: dict | None = None, executor_info: dict | None = None) -> dict:
    """One case, as a worker runs it (nothing is written here). `executor_info`: how many cases ran at once
    (`concurrency`), stored with the timings."""
    p = site_problem(problem, site["distance"])
    solver = solvers.get(solver_name)
    overrides = dict(overrides or {})
    opts = solver.load_options(**overrides)
    rec = {"site": site["site"], "distance": site["distance"], "method": method, "solver": solver_name,
           "option_overrides": overrides,
           "load_average_1min": os.getloadavg()[0],  # the machine may be shared: read timings with this
           "executor": executor_info,  # and with how many cases of this sweep were solving at once
           "r_site": list(p.r_final), "guess": {"s": cfg["guess_s"], "lateral_thrust": cfg["guess_lateral_thrust"]}}
    t0 = time.perf_counter()
    tr = Transcription(p, method, objective="feasibility")
    rec["transcription_build_s"] = time.perf_counter() - t0
    guess = default_guess(p, cfg)
    t0 = time.perf_counter()
    cold = solver.solve(tr, guess, opts)
    rec["cold_s"] = time.perf_counter() - t0
    rec["build_s"] = cold.stats.get("build_s", 0.0)
    if cold.status.startswith("structure:"):  # the solver cannot take this scheme: nothing to time
        sols = []
    else:
        n = repeats if cold.success else 1
        sols = [solver.solve(tr, guess, opts) for _ in range(n)]
    last = sols[-1] if sols else cold
    walls = [s.stats["wall_s"] for s in sols]
    evals = [s.stats["eval_s"] for s in sols]
    others = [s.stats["other_s"] for s in sols]
    med = (lambda v: float(statistics.median(v)) if v else None)
    eps, _ = eps_ol_to_site(p, last.U, last.s, vcfg)
    rec.update({
        "status": last.status, "feasible": bool(last.success), "iterations": int(last.stats.get("iterations", 0)),
        "iterations_per_repeat": [int(s.stats.get("iterations", 0)) for s in sols],
        "repeats": len(sols), "wall_s": med(walls), "wall_min_s": min(walls) if walls else None,
        "wall_max_s": max(walls) if walls else None, "eval_s": med(evals), "other_s": med(others),
        "eval_min_s": min(evals) if evals else None, "eval_max_s": max(evals) if evals else None,
        "eps_ol": eps, "t_final": float(last.t_final) if np.isfinite(last.t_final) else None,
        "max_violation": last.stats.get("max_violation"),
        "vars": int(tr.n_z),
        "X": last.X.tolist(), "U": last.U.tolist(), "s": float(last.s) if np.isfinite(last.s) else None,
        "solver_stats": {k: v for k, v in last.stats.items() if k in ("structure", "phases", "fatrop")},
        "options": opts, "problem": p.to_dict(), "versions": versions(),
    })
    return provenance.plain(rec)


def case_path(out: Path, site: str, method: str, solver: str) -> Path:
    return Path(out) / "cases" / f"{site}_{method}_{solver}.json"


def case_setup(problem, site: dict, method: str, solver_name: str, cfg: dict, vcfg: dict, overrides: dict):
    """The fingerprint of one case: what its stored record must match to be reused.
    The repeat count is left out on purpose: it changes only the timing spread, not the answer (as before)."""
    p = site_problem(problem, site["distance"])
    opts = solvers.get(solver_name).load_options(**overrides)
    guess = {"s": cfg["guess_s"], "lateral_thrust": cfg["guess_lateral_thrust"]}
    scheme = {"site": site["site"], "distance": site["distance"], "method": method, "solver": solver_name}
    fp = provenance.fingerprint(problem=p.to_dict(), options=opts, overrides=overrides, guess=guess, scheme=scheme,
                                validation={k: vcfg[k] for k in ("replay_rtol", "replay_atol")},
                                code={"transcription": TRANSCRIPTION_VERSION})
    return fp


def concurrency(workers, scheduler, n_tasks: int) -> dict:
    """How the cases of one sweep shared the machine, recorded in each case beside its wall times: a timing
    measured with other cases solving at once is not the timing of a solve alone."""
    n = None if scheduler else (1 if workers == 0 else (executor.available_cores() if workers is None else workers))
    return {"where": executor.describe(workers, scheduler), "workers": n, "cases_in_sweep": n_tasks,
            "at_once": None if n is None else min(n, n_tasks)}


def sweep(problem, cfg: dict, out: Path, solver_names, methods, sites, repeats: int, force: bool = False,
          progress=print, overrides: dict | None = None, workers: int | None = 0, scheduler: str | None = None,
          quiet: bool = False) -> list:
    """Every (site, method, solver) case, reused from `out/cases` unless `force`; the rest run on the executor
    (`workers`, `scheduler`: compare.executor.run) and written here, in the driver, as each finishes.
    Returns the records in case order.
    `overrides`: solver name -> {dotted option key: value} applied to that solver's configured options."""
    overrides = overrides or {}
    vcfg = load_validation()
    cases = [(site["site"], method, name) for site in sites for method in methods for name in solver_names]
    by_site = {site["site"]: site for site in sites}
    records, fps, todo = {}, {}, []
    bar = executor.Progress(len(cases), "divert", quiet=quiet, log=progress)
    for key in cases:
        site, method, name = by_site[key[0]], key[1], key[2]
        path = case_path(out, *key)
        fp = case_setup(problem, site, method, name, cfg, vcfg, overrides.get(name, {}))
        if not force and (rec := reuse.stored(path, fp, bar.note,
                                              parse=lambda f, s=site, m=method, n=name: check_divert(f, s, m, n))) \
                is not None:
            records[key] = rec
            bar.step()  # counted, not listed: a rerun of the whole benchmark would print every case
        else:
            fps[key] = fp
            todo.append(key)
    where = concurrency(workers, scheduler, len(todo))
    tasks = [executor.Task(key, run_case, (problem, by_site[key[0]], key[1], key[2], cfg, vcfg, repeats,
                                           overrides.get(key[2])), {"executor_info": where},
                           label=f"divert {' '.join(key)}") for key in todo]
    if tasks:
        bar.note(f"divert: {len(cases) - len(tasks)} cases reused, {len(tasks)} to solve ({where['where']})")

    def done(task, rec):
        site = by_site[task.key[0]]
        if isinstance(rec, executor.Failure):  # a bug or a crash is recorded, never lost (nor reused)
            rec = {"site": site["site"], "distance": site["distance"], "method": task.key[1],
                   "solver": task.key[2], "status": rec.status, "feasible": False, "traceback": rec.traceback,
                   "executor": where}
        rec["fingerprint"] = fps[task.key]
        provenance.write_json(case_path(out, *task.key), rec)
        records[task.key] = rec
        bar.step(f"{site['site']} ({site['distance']:g}) {task.key[1]:12s} {task.key[2]:7s} {rec['status'][:40]:40s} "
                 f"it={rec.get('iterations')} wall={fmt.num(rec.get('wall_s'), '.3g')} eps_ol={fmt.num(rec.get('eps_ol'), '.3g')}")

    try:
        executor.run(tasks, done, workers=workers, scheduler=scheduler)
    finally:
        bar.close()
    return [records[key] for key in cases]


# --- the feasibility limit ----------------------------------------------------------------------------
# The bisection stays serial, in the driver: each probe's distance depends on the verdict before it. Probing
# several distances of one step at once (a k-ary search) would make the probed distances, and so the answer
# where the single-start verdict is not monotone near the limit (configs/divert.toml), depend on the worker
# count, and the fingerprint could no longer stand for the result.
def limit_setup(problem, cfg: dict):
    """The fingerprint a stored limit.json must match to be reused."""
    lim = cfg["limit"]
    opts = solvers.get(lim["solver"]).load_options()
    guess = {"s": cfg["guess_s"], "lateral_thrust": cfg["guess_lateral_thrust"]}
    fp = provenance.fingerprint(problem=problem.to_dict(), options=opts, limit=lim, guess=guess,
                                code={"transcription": TRANSCRIPTION_VERSION})
    return fp


def stored_limit(problem, cfg: dict, out: Path, progress=print) -> tuple[dict | None, dict]:
    """(the stored limit.json if it may be reused, else None; the current fingerprint)."""
    fp = limit_setup(problem, cfg)
    return reuse.stored(Path(out) / "limit.json", fp, progress, parse=check_limit), fp


def feasibility_limit(problem, cfg: dict, progress=print) -> dict:
    """Bisection on the cross-range distance: feasible = the limit solver converges from the default guess.
    A bracket that does not hold (lo infeasible, hi feasible) or a probe that raises ends in a record with
    an error status (never reused), not an exception."""
    lim = cfg["limit"]
    solver = solvers.get(lim["solver"])
    opts = solver.load_options()
    lo, hi, steps = lim["lo"], lim["hi"], []
    base = {"method": lim["method"], "solver": lim["solver"], "config": lim, "steps": steps,
            "guess": {"s": cfg["guess_s"], "lateral_thrust": cfg["guess_lateral_thrust"]},
            "problem": problem.to_dict(), "options": opts, "executor": "serial, in this process (bisection)"}

    def feasible(d):
        p = site_problem(problem, d)
        try:
            tr = Transcription(p, lim["method"], objective="feasibility")
        except ValueError as exc:  # the site violates a path constraint at the fixed initial state
            steps.append({"distance": d, "status": f"rejected: {exc}", "feasible": False})
            return False
        sol = solver.solve(tr, default_guess(p, cfg), opts)
        steps.append({"distance": d, "status": sol.status, "feasible": bool(sol.success),
                      "iterations": sol.stats.get("iterations"), "t_final": sol.t_final if sol.success else None})
        progress(f"  limit: d = {d:.4f}: {sol.status} ({sol.stats.get('iterations')} iterations)")
        return bool(sol.success)

    try:
        if not feasible(lo):
            return provenance.plain({**base, "status": f"error: limit.lo = {lo} is not feasible; lower it",
                           "versions": versions()})
        if feasible(hi):
            return provenance.plain({**base, "status": f"error: limit.hi = {hi} is feasible; raise it", "versions": versions()})
        while hi - lo > lim["tol"]:
            mid = 0.5 * (lo + hi)
            if feasible(mid):
                lo = mid
            else:
                hi = mid
    except Exception as exc:  # a bug or a solver crash is recorded, never lost (nor reused)
        return provenance.plain({**base, "status": f"exception: {exc}", "traceback": traceback.format_exc(),
                       "versions": versions()})
    return provenance.plain({**base, "status": "bracketed", "last_feasible": lo, "first_infeasible": hi,
                   "limit": 0.5 * (lo + hi), "half_width": 0.5 * (hi - lo), "versions": versions()})


def find_limit(problem, cfg: dict, out: Path, force: bool = False, progress=print) -> dict:
    """limit.json: reused when its fingerprint matches (unless `force`), else bisected again and written."""
    path = Path(out) / "limit.json"
    rec, fp = stored_limit(problem, cfg, out, progress)
    if rec is not None and not force:
        progress(f"feasibility limit: reused {path}")
        return rec
    rec = feasibility_limit(problem, cfg, progress)
    rec["fingerprint"] = fp
    provenance.write_json(path, rec)
    return rec


# --- CLI ------------------------------------------------------------------------------------------------
def add_arguments(p, csv) -> None:
    p.add_argument("--solver", type=csv("solver", solvers.names()), default=None,
                   help="comma-separated solvers (default: configs/divert.toml study.solvers)")
    p.add_argument("--methods", type=csv("method", M.ALL_IDS), default=None)
    p.add_argument("--sites", type=str, default=None, help="comma-separated site names (D1..D6) to run")
    p.add_argument("--repeats", type=int, default=None, help="warm repeats per case (default: timing.repeats)")
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--force", action="store_true", help="solve every selected case again")
    p.add_argument("--find-limit", action="store_true",
                   help="bisect the feasibility limit on the distance ([limit] of configs/divert.toml) "
                        "into <out>/limit.json (reused while its fingerprint matches, unless --force), then "
                        "stop; serial: each probe depends on the one before (the sweep's flags are refused)")
    p.add_argument("--no-report", action="store_true", help="run the cases only (no divert.md, figures)")
    p.add_argument("--option", action="append", default=[], metavar="SOLVER:KEY=VALUE",
                   help="override one solver option (TOML value), e.g. ipopt:phase1.enabled=false; repeatable; "
                        "use a separate --out, cases record their overrides")
    executor.add_arguments(p)  # the cases; --find-limit bisects serially and refuses --workers, --scheduler


def parse_overrides(items) -> dict:
    """['ipopt:phase1.enabled=false', ...] -> {'ipopt': {'phase1.enabled': False}}."""
    import tomllib

    out = {}
    for item in items:
        head, sep, value = item.partition("=")
        name, colon, key = head.partition(":")
        if not (sep and colon and key) or name not in solvers.names():
            raise ValueError(f"--option {short(item)}: expected SOLVER:KEY=VALUE with SOLVER one of {', '.join(solvers.names())}")
        try:
            out.setdefault(name, {})[key] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"--option {short(item)}: the value is not a TOML value ({exc})") from exc
    return out


# The sweep's own flags. --find-limit reads none of them: it bisects one scheme under one solver ([limit]
# method and solver of divert.toml, with that solver's configured options), serially, into one limit.json
# whose fingerprint stands for exactly that; a sweep flag given with it would be ignored, so it is refused.
SWEEP_FLAGS = {"solver": "--solver", "methods": "--methods", "sites": "--sites", "repeats": "--repeats",
               "option": "--option", "no_report": "--no-report", "workers": "--workers", "scheduler": "--scheduler"}


def check_mode(args, cfg: dict) -> None:
    """Refuse the sweep's flags with --find-limit, naming them and what the bisection runs instead."""
    if not getattr(args, "find_limit", False):
        return
    given = [flag for attr, flag in SWEEP_FLAGS.items() if getattr(args, attr, None) not in (None, [], False)]
    if given:
        lim = cfg["limit"]
        raise ValueError(f"divert --find-limit does not take {', '.join(given)}: it bisects one scheme under one "
                         f"solver, [limit] of divert.toml (limit.method = {lim['method']}, limit.solver = "
                         f"{lim['solver']} with its configured options), serially; leave "
                         f"{'it' if len(given) == 1 else 'them'} out, or run the sweep without --find-limit")


def check_option_solvers(items, names) -> None:
    """Refuse an --option for a solver this run does not solve with: it would be accepted and never used."""
    for item in items:
        name = item.partition("=")[0].partition(":")[0]
        if name not in names:
            raise ValueError(f"--option {short(item)}: solver {name} is not used by this run (its solvers: "
                             f"{', '.join(sorted(names))}); add it to --solver or leave the option out")


def run(args, problem) -> int:
    cfg = load_divert()
    out = Path(args.out)
    ex = executor.from_args(args)
    say = (lambda *_: None) if ex["quiet"] else print
    if args.find_limit:
        res = find_limit(problem, cfg, out, force=args.force, progress=say)
        if is_failed(res):
            print(f"feasibility limit: {res['status']} (written to {out / 'limit.json'})")
            return 1
        print(f"feasibility limit ({res['method']}, {res['solver']}): {res['limit']:.4f} +- {res['half_width']:.4f} "
              f"(last feasible {res['last_feasible']:.4f}, first infeasible {res['first_infeasible']:.4f})")
        return 0
    repeats = cfg["repeats"] if args.repeats is None else args.repeats
    if not 1 <= repeats <= MAX_REPEATS:
        raise ValueError(f"--repeats must be an integer in [1, {MAX_REPEATS}], got {repeats}")
    names = args.solver or cfg["solvers"]
    methods = args.methods or cfg["methods"]
    sites = cfg["sites"]
    if args.sites is not None:
        want = [w.strip() for w in args.sites.split(",") if w.strip()]
        known = [s["site"] for s in sites]
        bad = [w for w in want if w not in known]
        if bad or not want:
            raise ValueError(f"--sites: unknown site {(bad or ['(none)'])[0]!r}; known: {', '.join(known)}")
        if len(set(want)) != len(want):
            raise ValueError(f"--sites names a site twice: {args.sites!r}")
        sites = [s for s in sites if s["site"] in want]
    overrides = parse_overrides(args.option)
    print(f"divert: {len(sites)} sites x {len(methods)} schemes x {', '.join(names)}, {repeats} warm repeats"
          + (f", overrides {overrides}" if overrides else ""))
    say(f"cases run on: {executor.describe(ex['workers'], ex['scheduler'])}")
    recs = sweep(problem, cfg, out, names, methods, sites, repeats, force=args.force, overrides=overrides,
                 progress=say, workers=ex["workers"], scheduler=ex["scheduler"], quiet=ex["quiet"])
    if args.no_report:
        return 0
    # the report covers every case stored for this setup, not this run's subset (compare.store.view)
    recs = {(r["site"], r["method"], r["solver"]): r for r in recs}
    recs.update(stored_cases(problem, cfg, out, overrides, set(recs), say))
    write_report(problem, cfg, out, command=summary_command(cfg, recs, args.option, out), records=list(recs.values()))
    print(f"wrote {out / 'divert.md'}, {out / 'divert.json'} and the figures, from the {len(recs)} cases stored")
    return 0


def stored_cases(problem, cfg: dict, out: Path, overrides: dict, skip: set, say=print) -> dict:
    """{(site, method, solver): record} of the cases stored in `out/cases` that this run did not reach and that
    belong to its setup (`case_setup`: the site's problem, the options with this run's overrides, the guess,
    the replay tolerances); a site the config no longer has is another setup's."""
    vcfg, by_site, found, skip_solvers = load_validation(), {x["site"]: x for x in cfg["sites"]}, {}, set()
    for path in view.files(Path(out) / "cases"):
        key = tuple(path.stem.split("_"))  # <site>_<method>_<solver>
        if len(key) != 3 or key in skip or key[0] not in by_site or key[1] not in M.ALL_IDS \
                or key[2] not in solvers.names():
            continue
        try:
            fp = case_setup(problem, by_site[key[0]], key[1], key[2], cfg, vcfg, overrides.get(key[2], {}))
        except ConfigError as exc:  # a solver this run does not use, with a bad config: no setup to judge by
            if key[2] not in skip_solvers:
                say(f"left out of the divert report: the {key[2]} cases ({exc})")
            skip_solvers.add(key[2])
            continue
        rec, why = view.sound(path, fp, parse=lambda f, k=key: check_divert(f, by_site[k[0]], k[1], k[2]))
        view.note_left_out(say, "the divert report", path, why or "")
        if rec is not None:
            found[key] = rec
    return found


def summary_command(cfg: dict, recs: dict, options: list, out: Path) -> str:
    """The command that makes this report from an empty folder: the sites, schemes and solvers it covers,
    named by the flags that differ from configs/divert.toml, the option overrides and a --out other than the
    default; not where the cases ran, nor the subset a run named."""
    cmd = ["python -m compare divert"]
    for flag, key, i, order in (("--solver", "solvers", 2, solvers.names()), ("--methods", "methods", 1, M.ALL_IDS)):
        shown = view.in_order({k[i] for k in recs}, cfg[key], order)
        if shown and shown != cfg[key]:
            cmd.append(f"{flag} {','.join(shown)}")
    sites = [x["site"] for x in cfg["sites"] if any(k[0] == x["site"] for k in recs)]
    if sites and len(sites) < len(cfg["sites"]):
        cmd.append(f"--sites {','.join(sites)}")
    cmd += [f"--option {o}" for o in options]
    return " ".join(cmd + ([f"--out {out}"] if Path(out) != OUT else []))


# the CLI's pre-check (compare/cli.py): this command's own configs, validated before any solve; the solvers it uses
def check_configs(args) -> set:
    cfg = in_file("divert.toml", load_divert)
    check_mode(args, cfg)
    load_validation()
    executor.load_settings()
    if args.find_limit:  # the bisection's one solver, with its configured options
        return {cfg["limit"]["solver"]}
    args._overrides = parse_overrides(getattr(args, "option", []) or [])
    names = set(args.solver or cfg["solvers"])
    check_option_solvers(getattr(args, "option", []) or [], names)
    return names
