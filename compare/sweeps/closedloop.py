"""`python -m compare closedloop`: each scheme x solver flown as a guidance law (issue 29).

One case is one episode: a scheme x solver x re-planning period x disturbance draw, flown by
`compare.sweeps.guidance.run_episode` on the executor. The driver writes each finished episode to
`<out>/cases/<draw>/<solver>/<method>_d<period>_<index>.json` (<draw> = seed<seed>, or `nominal` for
`--nominal`: every disturbance zero, one episode) and a rerun reuses it by the fingerprint rule (problem,
solver options, guidance settings, the episode's drawn disturbance, the replay tolerances, the nominal
answer a first plan starts from); `--force` flies every episode again. The report (closedloop.json, .md,
the figures; `closedloop_report`) is rebuilt every run from every sound episode stored for the current
setup.
"""
from __future__ import annotations

import itertools
import time
from pathlib import Path

from ocp import load_problem
from ocp import methods as M
from ocp.config import ConfigError, in_file
from ocp.solution import versions
from ocp.solver import refuses
from ocp.transcription import TRANSCRIPTION_VERSION

from compare import fmt, solvers
from compare.judge import validate
from compare.store import executor, provenance, reuse, view
from compare.store.read import BadFile, read_record
from compare.store.schema import claims, fields, fingerprint, required
from compare.sweeps import closedloop_config as C
from compare.sweeps import dispersion
from compare.sweeps.disturbances import Disturbance, draw
from compare.sweeps.guidance import run_episode

COMMAND = "closedloop"
HELP = "closed-loop guidance: each scheme x solver re-planning from the true state under disturbances"
OUT, RESULTS = Path("results/closedloop"), Path("results")
# Bump when the simulator's flight or measures change (what a stored episode holds): part of every fingerprint.
CLOSEDLOOP_VERSION = "2"
NOMINAL = "nominal"


# --- the setup --------------------------------------------------------------------------------------
def settings(args, problem) -> dict:
    """configs/closedloop.toml with the command line's overrides, all checked (before any solve)."""
    check_flags(args)
    cfg = C.load_config(problem=problem)
    if args.episodes is not None:
        cfg["episodes"] = C.check_count(args.episodes, "--episodes", C.EPISODES_RANGE)
    if args.seed is not None:
        cfg["seed"] = C.check_count(args.seed, "--seed", C.SEED_RANGE)
    if args.methods is not None:
        cfg["methods"] = list(args.methods)
    if args.solver is not None:
        cfg["solvers"] = list(args.solver)
    if args.periods is not None:
        cfg["periods"] = C.check_periods_arg(args.periods)
    for s in cfg["solvers"]:
        for m in cfg["methods"]:
            why = refuses(solvers.get(s), m)
            if why:
                raise ConfigError(f"solver {s} cannot take scheme {m} ({why}); leave it out of --methods")
    if args.nominal:
        cfg["disturbances"], cfg["episodes"] = C.zero(cfg["disturbances"]), 1
    elif C.is_zero(cfg["disturbances"]):
        cfg["episodes"] = 1  # every episode would be the same flight
    return cfg


def check_flags(args) -> None:
    """A flag that does not apply to the run is refused, not ignored."""
    if args.nominal and (args.episodes is not None or args.seed is not None):
        raise ConfigError("--nominal flies one episode with every disturbance zero: --episodes and --seed do not "
                          "apply to it")


def draw_folder(cfg: dict) -> str:
    return NOMINAL if C.is_zero(cfg["disturbances"]) else f"seed{cfg['seed']}"


def episode_disturbance(cfg: dict, index: int) -> Disturbance:
    d = cfg["disturbances"]
    box = dispersion.load_config()["ranges"] if d["initial"]["dispersion"] else None
    return draw(d, box, cfg["seed"], index)


def guidance_part(cfg: dict) -> dict:
    """What of the config changes a flight (the judge tolerances only mark stored numbers)."""
    return {k: cfg[k] for k in ("objective", "min_time_to_go", "first_plan", "warm", "timing")}


def case_path(out: Path, folder: str, solver: str, method: str, period: float, index: int) -> Path:
    return Path(out) / "cases" / folder / solver / f"{method}_d{period:g}_{index:04d}.json"


def case_fingerprint(problem, cfg, method, solver, options, period, dist: Disturbance, nominal, vcfg) -> dict:
    return provenance.fingerprint(
        problem=problem.to_dict(), options=options, guidance=guidance_part(cfg), period=period,
        disturbance=dist.to_dict(), scheme={"method": method, "objective": cfg["objective"], "solver": solver},
        validation=reuse.validation_part(vcfg), start=None if nominal is None else provenance.answer_digest(nominal),
        code={"transcription": TRANSCRIPTION_VERSION, "closedloop": CLOSEDLOOP_VERSION})


def nominal_answer(cfg: dict, results: Path, solver: str, method: str, nodes: int):
    """The stored Table I answer a "nominal" first plan starts from (None for "multistart")."""
    if cfg["first_plan"] != "nominal":
        return None
    return dispersion.nominal_guess(results, solver, method, cfg["objective"], nodes)


# --- one case, as a worker runs it -------------------------------------------------------------------
def run_case(problem, method, solver, options, cfg, dist: dict, period, vcfg, nominal, index) -> dict:
    rec = run_episode(problem, method, solver, options, cfg, Disturbance.from_dict(dist), period, vcfg, nominal)
    rec.update({"index": index, "name": M.get(method).name, "disturbance": dist, "versions": versions(),
                "guidance": guidance_part(cfg)})
    return provenance.plain(rec)


EPISODE_SPEC = {"status": "str!", "period": "num", "position_error": "num", "velocity_error": "num",
                "attitude_error_deg": "num", "rate_error": "num", "fuel": "num", "planned_fuel": "num",
                "max_path_violation": "num", "t_touchdown": "num", "solve_s_max": "num", "solve_s_p95": "num",
                "replan_count": "int", "failed": "int", "late": "int", "used": "int", "replans": "list",
                "first_plan": "obj", "disturbance": "obj", "path_violation": "obj", "flight": "obj"}


def parse(path: Path, method: str, solver: str, index: int) -> dict:
    """A stored episode: its keys, of the types the report reads, and the names its file gives it."""
    rec = read_record(path)
    required(rec, ("method", "solver", "index", "status", "period", "replans", "disturbance"))
    claims(rec, {"method": method, "solver": solver, "index": index})
    fields(rec, EPISODE_SPEC)
    fingerprint(rec)
    if rec["status"] == "flown":
        if rec.get("position_error") is None or not isinstance((rec.get("flight") or {}).get("pieces"), list):
            raise BadFile("a flown episode without its 'position_error' or its flown pieces")
        if not isinstance(rec.get("first_plan"), dict) or rec["first_plan"].get("U") is None:
            raise BadFile("a flown episode without its first plan")
    return rec


# --- the sweep ----------------------------------------------------------------------------------------
def sweep(problem, cfg: dict, out: Path, results: Path, vcfg: dict, force=False, progress=print, workers=0,
          scheduler=None, quiet=False) -> dict:
    folder = draw_folder(cfg)
    opts = {s: solvers.get(s).load_options() for s in cfg["solvers"]}
    nominals = {(s, m): nominal_answer(cfg, results, s, m, problem.nodes) for s in cfg["solvers"] for m in cfg["methods"]}
    dists = [episode_disturbance(cfg, i) for i in range(cfg["episodes"])]
    keys = list(itertools.product(cfg["solvers"], cfg["methods"], cfg["periods"], range(cfg["episodes"])))
    bar = executor.Progress(len(keys), "closedloop", quiet=quiet, log=progress)
    records, tasks, fps = {}, [], {}
    t0 = time.perf_counter()
    for key in keys:
        s, m, d, i = key
        fp = case_fingerprint(problem, cfg, m, s, opts[s], d, dists[i], nominals[(s, m)], vcfg)
        path = case_path(out, folder, s, m, d, i)
        rec = None if force else reuse.stored(path, fp, bar.note, parse=lambda p, m=m, s=s, i=i: parse(p, m, s, i))
        if rec is not None:
            records[key] = rec
            bar.step()
            continue
        fps[key] = fp
        tasks.append(executor.Task(key, run_case, (problem, m, s, opts[s], cfg, dists[i].to_dict(), d, vcfg,
                                                   nominals[(s, m)], i), label=f"{s} {m} d={d:g} #{i}"))
    reused = len(records)
    if reused:
        bar.note(f"closedloop: {reused} stored episodes reused")

    def done(task, rec):
        s, m, d, i = task.key
        if isinstance(rec, executor.Failure):
            rec = {"method": m, "solver": s, "index": i, "period": d, "status": rec.status, "replans": [],
                   "disturbance": dists[i].to_dict(), "traceback": rec.traceback}
        rec["fingerprint"], rec["seed"] = fps[task.key], cfg["seed"]
        provenance.write_json(case_path(out, folder, s, m, d, i), rec, indent=None)
        records[task.key] = rec
        bar.step(f"{s} {m} d={d:g} #{i}: {rec['status']}, touchdown error "
                 f"{fmt.num(rec.get('position_error'), '.3g')}, {rec.get('failed', 0)} failed / "
                 f"{rec.get('late', 0)} late of {rec.get('replan_count', 0)} re-plans")

    try:
        info = executor.run(tasks, done, workers=workers, scheduler=scheduler)
    finally:
        bar.close()
    if tasks:
        progress(f"closedloop: {len(tasks)} episodes flown ({info['where']}), {reused} reused, in "
                 f"{time.perf_counter() - t0:.1f} s")
    return {"records": records, "solved": len(tasks), "reused": reused, "options": opts,
            "nominals": {f"{s}/{m}": (v or {}).get("source") for (s, m), v in nominals.items()}}


def stored(problem, cfg: dict, out: Path, results: Path, vcfg: dict, skip: set, say=print) -> dict:
    """{(solver, method, period, index): record} of the sound episodes of the draw's folder that this run did
    not reach and that belong to its setup (the fingerprint, recomputed for each file found)."""
    folder = draw_folder(cfg)
    found, opts, nominals, dists = {}, {}, {}, {}
    for path in view.files(Path(out) / "cases" / folder, "*/*.json"):
        name = path.stem.split("_")  # <method>_d<period>_<index>, in <solver>/
        s = path.parent.name
        if len(name) != 3 or s not in solvers.names() or name[0] not in M.ALL_IDS or not name[2].isdigit():
            continue
        try:
            m, d, i = name[0], float(name[1][1:]), int(name[2])
        except ValueError:
            continue
        if (s, m, d, i) in skip or (folder == NOMINAL and i != 0):
            continue
        try:
            if s not in opts:
                opts[s] = solvers.get(s).load_options()
            if (s, m) not in nominals:
                nominals[(s, m)] = nominal_answer(cfg, results, s, m, problem.nodes)
        except (ConfigError, ValueError) as exc:
            say(f"left out of the closed-loop report: {path} ({exc})")
            continue
        if i not in dists:
            dists[i] = episode_disturbance(cfg, i)
        fp = case_fingerprint(problem, cfg, m, s, opts[s], d, dists[i], nominals[(s, m)], vcfg)
        rec, why = view.sound(path, fp, parse=lambda p, m=m, s=s, i=i: parse(p, m, s, i))
        if rec is None:
            view.note_left_out(say, "the closed-loop report", path, why)
            continue
        found[(s, m, d, i)] = rec
    return found


# --- CLI ------------------------------------------------------------------------------------------------
def add_arguments(p, csv) -> None:
    p.add_argument("--nominal", action="store_true",
                   help="every disturbance zero (one episode per scheme, solver and period): the nominal closed loop")
    p.add_argument("--episodes", type=int, default=None,
                   help=f"episodes per scheme, solver and period (default: campaign.episodes; "
                        f"[{C.EPISODES_RANGE[0]}, {C.EPISODES_RANGE[1]}])")
    p.add_argument("--seed", type=int, default=None, help="disturbance seed (default: campaign.seed)")
    p.add_argument("--methods", type=csv("method", M.ALL_IDS), default=None)
    p.add_argument("--solver", type=csv("solver", solvers.names()), default=None)
    p.add_argument("--periods", default=None, metavar="D1,D2",
                   help=f"re-planning periods Delta (default: guidance.periods; each in "
                        f"[{C.PERIOD_RANGE[0]}, {C.PERIOD_RANGE[1]}])")
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--results", type=Path, default=RESULTS,
                   help="where the Table I answers are (<results>/<solver>/cases/): the nominal first plans "
                        "and Table I's OL marks")
    p.add_argument("--force", action="store_true", help="fly every episode again")
    executor.add_arguments(p)


def run(args, problem) -> int:
    from compare.sweeps.closedloop_report import write_report

    t0 = time.perf_counter()
    cfg = settings(args, problem)
    vcfg = validate.load_validation()
    provenance.check_writable_folder(args.out)
    ex = executor.from_args(args)
    say = (lambda *_: None) if ex["quiet"] else print
    n = len(cfg["solvers"]) * len(cfg["methods"]) * len(cfg["periods"]) * cfg["episodes"]
    say(f"closedloop: {draw_folder(cfg)}, {cfg['episodes']} episodes x {','.join(cfg['methods'])} x "
        f"{','.join(cfg['solvers'])} x Delta {','.join(f'{d:g}' for d in cfg['periods'])} = {n} episodes; "
        f"on {executor.describe(ex['workers'], ex['scheduler'])}")
    res = sweep(problem, cfg, args.out, args.results, vcfg, force=args.force, progress=say, workers=ex["workers"],
                scheduler=ex["scheduler"], quiet=ex["quiet"])
    records = gather(problem, cfg, args.out, args.results, vcfg, res["records"], say)
    where = [f"{flag} {path}" for flag, path, default in (("--out", args.out, OUT), ("--results", args.results, RESULTS))
             if Path(path) != default]
    summary = write_report(problem, cfg, vcfg, records, args.out, args.results, commands=commands(records, cfg, where),
                           options=res["options"], executor=executor.describe(ex["workers"], ex["scheduler"]),
                           wall_s=time.perf_counter() - t0)
    print(summary["text"])
    print(f"wrote {args.out / 'closedloop.md'}, closedloop.json and the figures; wall time "
          f"{time.perf_counter() - t0:.1f} s ({res['solved']} flown, {res['reused']} reused)")
    return 0


def gather(problem, cfg: dict, out: Path, results: Path, vcfg: dict, run_records: dict, say=print) -> dict:
    """{"nominal": ..., "campaign": ...}: every sound episode of both draws for the current setup (this run's
    and those stored by others: the report is a view of the store)."""
    nominal = {**cfg, "disturbances": C.zero(cfg["disturbances"]), "episodes": 1}
    campaign = cfg if not C.is_zero(cfg["disturbances"]) else \
        {**cfg, "disturbances": C.load_config(problem=problem)["disturbances"]}
    mine = "nominal" if C.is_zero(cfg["disturbances"]) else "campaign"
    out_ = {}
    for part, c in (("nominal", nominal), ("campaign", campaign)):
        if part == "campaign" and C.is_zero(c["disturbances"]):  # the config itself is all zero: no campaign
            out_[part] = {}
            continue
        own = run_records if part == mine else {}
        out_[part] = {**own, **stored(problem, c, out, results, vcfg, set(own), say)}
    return out_


FULL = ("python -m compare closedloop --episodes 100 --solver ipopt,scvx,fatrop --methods rk4,rk6,gl2,gl3",
        "python -m compare closedloop --episodes 20 --solver ipopt --methods " + ",".join(M.TABLE_ORDER),
        "python -m compare closedloop --episodes 100 --solver ipopt --methods rk4,gl2 --periods 0.25,0.5,1,2")


def commands(records: dict, cfg: dict, where: list) -> dict:
    """The commands that fly what the report covers (one per group of schemes with the same solvers,
    periods and episode count), and issue 29's full campaign."""
    def cmd(recs, nominal):
        episodes: dict = {}
        for (s, m, d, i) in recs:
            episodes[(s, m, d)] = max(episodes.get((s, m, d), 0), i + 1)
        by_pair: dict = {}  # (solver, method) -> {episodes: [periods]}
        for (s, m, d), n in episodes.items():
            by_pair.setdefault((s, m), {}).setdefault(n, []).append(d)
        solvers_of: dict = {}  # (episodes, periods, method) -> solvers
        for (s, m), groups in by_pair.items():
            for n, periods in groups.items():
                solvers_of.setdefault((n, tuple(sorted(periods)), m), []).append(s)
        merged: dict = {}  # (episodes, periods, solvers) -> methods
        for (n, periods, m), ss in solvers_of.items():
            merged.setdefault((n, periods, tuple(sorted(ss, key=list(solvers.names()).index))), []).append(m)
        out = []
        for (n, periods, ss), ms in sorted(merged.items(), key=lambda kv: (-kv[0][0], kv[0][1], kv[0][2])):
            out.append(" ".join(["python -m compare closedloop"] + (["--nominal"] if nominal else
                                                                     [f"--episodes {n}", f"--seed {cfg['seed']}"])
                                + [f"--solver {','.join(ss)}", f"--methods {','.join(sorted(ms, key=M.ALL_IDS.index))}",
                                   f"--periods {','.join(f'{d:g}' for d in periods)}"] + where))
        return " ; ".join(out) or ("python -m compare closedloop --nominal" if nominal else "python -m compare closedloop")
    return {"nominal_command": cmd(records["nominal"], True), "campaign_command": cmd(records["campaign"], False),
            "full_command": " ; ".join(FULL)}


def check_configs(args) -> set:
    """The CLI's pre-check: this command's configs, validated before any solve; the solvers it uses."""
    check_flags(args)
    problem = load_problem(args.problem)
    cfg = in_file("closedloop.toml", lambda: settings(args, problem))
    validate.load_validation()
    executor.load_settings()
    return set(cfg["solvers"])
