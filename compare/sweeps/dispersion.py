"""`python -m compare dispersion`: Monte-Carlo dispersions of the initial state.

Samples of the initial mass, position and velocity (offsets drawn uniformly in the box of
`configs/dispersion.toml`, once, in the driver, from the seed) are each solved by every scheme x solver x
objective, one executor Task a case, and judged as the study judges an answer: converged (the solver's
success) and OL (its controls replayed through the continuous dynamics from the sample's initial state,
eps_OL <= ol_tol of configs/study.toml). Each case is written to
`<out>/cases/seed<seed>/<solver>/<method>_<objective>_<index>.json` by the driver as it finishes and reused
by a rerun (fingerprint rule) unless `--force`; the summary (`dispersion.json`, `dispersion.md`, the
figures) is rebuilt from the case records every run.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import time
from pathlib import Path

import numpy as np

from ocp import load_problem
from ocp import methods as M
from ocp.config import ConfigError, check_keys, choice, choice_list, flag, in_file, load_checked, number
from ocp.problem import IM, IR, IV
from ocp.solution import versions
from ocp.transcription import TRANSCRIPTION_VERSION, Transcription

from compare import fmt, solvers
from compare.judge import validate
from compare.store import executor, provenance, reuse, view
from compare.store.records import check_dispersion

COMMAND = "dispersion"
HELP = "Monte-Carlo dispersions of the initial state: convergence and OL pass rates per scheme"

# The sampled quantities, in the column order of the sample array, with the state index each offsets and
# the stated bounds of its range (a box beyond them is not a dispersion of this landing any more).
AXES = (("m", IM, (-0.5, 0.0)),
        ("r_x", IR.start, (-2.0, 2.0)), ("r_y", IR.start + 1, (-2.0, 2.0)), ("r_z", IR.start + 2, (-2.0, 2.0)),
        ("v_x", IV.start, (-1.0, 1.0)), ("v_y", IV.start + 1, (-1.0, 1.0)), ("v_z", IV.start + 2, (-1.0, 1.0)))
DISPERSION_KEYS = tuple(f"ranges.{a}" for a, _, _ in AXES) + (
    "sampling.distribution", "sampling.samples", "sampling.seed", "study.methods", "study.solvers",
    "study.objectives", "start.mode", "start.warm")
SAMPLES_RANGE = (1, 10000)   # each sample costs one solve per scheme x objective x solver
SEED_RANGE = (0, 2 ** 32 - 1)
START_MODES = ("nominal", "multistart", "best")
OBJECTIVES = ("min-fuel", "max-fuel")
OUT, RESULTS = Path("results/dispersion"), Path("results")  # the defaults of --out and --results


# --- configuration ------------------------------------------------------------------------------
def load_config(path: str = "dispersion.toml", problem=None) -> dict:
    """configs/dispersion.toml, every key checked; the box is checked against the problem's initial-state
    constraints when `problem` is given. Raises ConfigError naming the file and the dotted key."""
    return load_checked(path, lambda d: _config(d, problem))


def _config(d: dict, problem) -> dict:
    check_keys(d, DISPERSION_KEYS, "dispersion.toml")
    ranges = {}
    for name, _, (lo, hi) in AXES:
        key = f"ranges.{name}"
        val = d.get("ranges", {}).get(name)
        if not isinstance(val, list) or len(val) != 2:
            raise ConfigError(f"config key '{key}' must be a list [lo, hi] of two numbers in [{lo}, {hi}], "
                              f"got {val!r}")
        a, b = _bound(val[0], f"{key}[0]", lo, hi), _bound(val[1], f"{key}[1]", lo, hi)
        if a > b:
            raise ConfigError(f"config key '{key}' = {val!r} must have lo <= hi")
        ranges[name] = [a, b]
    cfg = {"ranges": ranges,
           "distribution": choice(d, "sampling.distribution", ("uniform",)),
           "samples": number(d, "sampling.samples", *SAMPLES_RANGE, integer=True),
           "seed": number(d, "sampling.seed", *SEED_RANGE, integer=True),
           "methods": choice_list(d, "study.methods", M.ALL_IDS),
           "solvers": choice_list(d, "study.solvers", solvers.names()),
           "objectives": choice_list(d, "study.objectives", OBJECTIVES),
           "start": {"mode": choice(d, "start.mode", START_MODES), "warm": flag(d, "start.warm")}}
    if problem is not None:
        check_box(problem, ranges)
    return cfg


def _bound(v, key: str, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
        raise ConfigError(f"config key '{key}' = {v!r} must be a finite number in [{lo}, {hi}]")
    return float(v)


def check_box(problem, ranges: dict) -> None:
    """Every corner of the box gives a valid fixed initial state (so every sample does: the conditions
    are convex sets). The mass: m_dry < m_init <= m_wet; the position: r_x > 0 and inside the glide-slope
    cone; the speed: |v| <= V_max."""
    x0 = np.array(problem.x_init)
    m_lo, m_hi = x0[IM] + ranges["m"][0], x0[IM] + ranges["m"][1]
    if not (m_lo > problem.m_dry and m_hi <= problem.m_wet):
        raise ConfigError(f"config key 'ranges.m' = {ranges['m']} gives an initial mass in [{m_lo:g}, {m_hi:g}]; "
                          f"it must lie in (m_dry, m_wet] = ({problem.m_dry:g}, {problem.m_wet:g}]")
    tan = math.tan(math.radians(problem.glide_slope_deg))
    for corner in itertools.product(*(ranges[a] for a in ("r_x", "r_y", "r_z"))):
        r = x0[IR] + np.array(corner)
        if r[0] <= 0.0 or math.hypot(r[1], r[2]) > r[0] * tan:
            raise ConfigError(f"config keys 'ranges.r_x/r_y/r_z': the corner r = {r.round(6).tolist()} of the box "
                              f"is below ground or outside the {problem.glide_slope_deg:g} deg glide-slope cone")
    for corner in itertools.product(*(ranges[a] for a in ("v_x", "v_y", "v_z"))):
        v = x0[IV] + np.array(corner)
        if np.linalg.norm(v) > problem.V_max:
            raise ConfigError(f"config keys 'ranges.v_x/v_y/v_z': the corner v = {v.round(6).tolist()} of the box "
                              f"has speed {np.linalg.norm(v):.4g} > V_max = {problem.V_max:g}")


def check_samples(n) -> int:
    lo, hi = SAMPLES_RANGE
    if isinstance(n, bool) or not isinstance(n, int) or not lo <= n <= hi:
        raise ConfigError(f"--samples must be an integer in [{lo}, {hi}], got {n!r}")
    return n


def check_seed(n) -> int:
    lo, hi = SEED_RANGE
    if isinstance(n, bool) or not isinstance(n, int) or not lo <= n <= hi:
        raise ConfigError(f"--seed must be an integer in [{lo}, {hi}], got {n!r}")
    return n


# --- samples ------------------------------------------------------------------------------------------
def draw_samples(ranges: dict, samples: int, seed: int) -> list:
    """The Monte-Carlo samples: [{"index", "offsets": {axis: value}}], uniform in the box. One N x 7 array
    of standard uniforms from default_rng(seed), filled row by row, so a prefix of a larger draw is the
    draw of fewer samples (a run of 3 reuses the first 3 cases of a run of 200)."""
    u = np.random.default_rng(seed).random((samples, len(AXES)))
    lo = np.array([ranges[a][0] for a, _, _ in AXES])
    hi = np.array([ranges[a][1] for a, _, _ in AXES])
    x = lo + (hi - lo) * u
    return [{"index": i, "offsets": {a: float(x[i, j]) for j, (a, _, _) in enumerate(AXES)}}
            for i in range(samples)]


def sample_problem(problem, sample: dict):
    """The problem with the sample's initial state: x_init + the offsets (attitude and rate nominal)."""
    x = np.array(problem.x_init, float)
    for a, idx, _ in AXES:
        x[idx] += sample["offsets"][a]
    return dataclasses.replace(problem, x_init=tuple(float(v) for v in x))


# --- the start --------------------------------------------------------------------------------------
def nominal_path(results: Path, solver: str, method: str, objective: str) -> Path:
    return Path(results) / solver / "cases" / f"{method}_{objective}.json"


def nominal_guess(results: Path, solver: str, method: str, objective: str, nodes: int | None = None) -> dict:
    """The same scheme's stored answer to the nominal problem (of `nodes` nodes), as {X, U, s}. A missing,
    malformed or failed case is a one-line error naming the file and the command that makes it: a bad start
    would fail every sample, and a 0 % pass rate would read as the scheme's."""
    path = nominal_path(results, solver, method, objective)
    make = f"python -m compare --solver {solver} --methods {method} --objectives {objective}"
    if not path.is_file():
        raise ValueError(f"{path} is missing: the nominal answer that starts every {method} {objective} sample; "
                         f"run `{make}` (or set start.mode = \"multistart\" in configs/dispersion.toml)")
    try:
        rec = provenance.check_case(path, method, objective, solver)
    except provenance.BadFile as exc:
        raise ValueError(f"{path}: not a usable nominal {method} {objective} answer ({exc}); rerun "
                         f"`{make} --force` or use start.mode = \"multistart\"") from None
    sol = rec.get("solution") or {}
    if not rec["success"] or any(sol.get(k) is None for k in ("X", "U", "s")):
        raise ValueError(f"{path}: the nominal {method} {objective} answer did not converge, so it cannot start "
                         f"the samples; rerun `{make} --force` or use start.mode = \"multistart\"")
    if nodes is not None and len(sol["X"]) != nodes:
        raise ValueError(f"{path}: the nominal {method} {objective} answer has {len(sol['X'])} nodes, the problem "
                         f"{nodes}; rerun `{make} --force` for this problem")
    return {"X": sol["X"], "U": sol["U"], "s": sol["s"], "source": str(path)}


def shifted_guess(nominal: dict, x_init) -> tuple:
    """(X, U, s): the nominal answer with its first node moved to x_init, the offset blended out linearly
    to zero at the last node (which keeps the nominal terminal state); the controls and t_f unchanged."""
    X = np.array(nominal["X"], float)
    dx = np.array(x_init, float) - X[0]
    tau = np.linspace(0.0, 1.0, X.shape[0])[:, None]
    return X + (1.0 - tau) * dx, np.array(nominal["U"], float), float(nominal["s"])


def _guess_digest(nominal: dict | None):
    return None if nominal is None else provenance.answer_digest(nominal)


# --- one case ------------------------------------------------------------------------------------------
# Solvers whose built objects take the variable bounds at every call (lbx/ubx are arguments of the nlpsol
# call: Ipopt's, and Fatrop's, whose stage-wise NLP reads them from the transcription per call), so one
# build serves every sample. SCvx bakes the bounds into its subproblem's layout.
SHARED_BUILD = ("ipopt", "fatrop")
_BUILT: dict = {}  # per process: (nominal problem, method, objective) -> its Transcription


def sample_transcription(problem, p, method: str, objective: str, solver: str):
    """(the transcription of the sample problem `p`, whether its build is shared).

    The initial state enters a Transcription only as the fixed bounds of node 0: every path constraint
    at node 0 is omitted (all its variables are fixed; check_box has checked the box against them), so
    the functions of z (dynamics, path rows, objective) are the same for every sample. For a solver in
    SHARED_BUILD this process keeps one Transcription per scheme and objective and sets the sample's
    initial state into its bounds, so the solver's build (about 1 s for rk4, most of a case) is paid
    once per worker instead of once per sample. `tests/test_dispersion.py` holds it equal to a fresh
    build (bounds, rows and the solve)."""
    if solver not in SHARED_BUILD:
        return Transcription(p, method, objective=objective), False
    key = (provenance.canonical(problem.to_dict()), method, objective)
    tr = _BUILT.get(key)
    if tr is None:
        tr = _BUILT[key] = Transcription(problem, method, objective=objective)
    return with_initial_state(tr, p), True


def with_initial_state(tr, p):
    """`tr`, a transcription of a problem that differs from `p` only in its initial state, made `p`'s: the
    initial state is the fixed bounds of node 0 and nothing else (see `sample_transcription`). Call it
    before the transcription's first solve for a solver that builds the bounds into its objects."""
    nx = len(p.x_init)
    lbz, ubz = tr.lbz.copy(), tr.ubz.copy()
    lbz[:nx] = ubz[:nx] = p.x_init
    tr.problem, tr.lbz, tr.ubz = p, lbz, ubz
    return tr

def run_case(problem, sample: dict, method: str, objective: str, solver_name: str, options: dict, start: dict,
             nominal: dict | None, vcfg: dict) -> dict:
    """One sample x scheme x solver x objective, as a worker runs it (nothing is written here)."""
    t0 = time.perf_counter()
    p = sample_problem(problem, sample)
    rec = {"index": sample["index"], "offsets": sample["offsets"], "x_init": list(p.x_init), "method": method,
           "name": M.get(method).name, "objective": objective, "solver": solver_name, "start": start["mode"]}
    tr, rec["shared_build"] = sample_transcription(problem, p, method, objective, solver_name)
    rec["transcription_build_s"] = time.perf_counter() - t0
    solver = solvers.get(solver_name)
    runs = []
    if start["mode"] in ("nominal", "best"):
        sol = solver.solve(tr, shifted_guess(nominal, p.x_init), options, warm=start["warm"])
        sol.guess = "nominal"
        runs.append(sol)
    if start["mode"] in ("multistart", "best"):
        sol = solver.solve(tr, None, options)
        sol.guess = "multistart"
        runs.append(sol)
    sol = _better(runs)
    wall = float(sum(r.stats.get("multistart_wall_s", r.stats.get("wall_s", 0.0)) for r in runs))
    rec.update({"status": sol.status, "success": bool(sol.success), "converged": bool(sol.success),
                "kept_start": sol.guess, "objective_value": _finite(sol.objective), "m_final": _finite(sol.m_final),
                "t_final": _finite(sol.t_final), "iterations": int(sum(r.stats.get("iterations", 0) for r in runs)),
                "wall_s": wall, "solve_s": float(sum(r.stats.get("multistart_wall_s", r.stats.get("solver_wall_s", 0.0))
                                                      for r in runs)),  # the solver's calls, no build
                "build_s": float(sum(r.stats.get("build_s", 0.0) for r in runs)),
                "max_violation": _finite(sol.stats.get("max_violation"))})
    rec.update(validate.open_loop_check(p, sol, vcfg))
    # the controls and t_f are what flies (and replay eps_OL exactly); the nodes are left out to keep 1600
    # case files small
    rec["solution"] = {"U": sol.U.tolist(), "s": _finite(sol.s)} if sol.success else None
    rec["case_wall_s"] = time.perf_counter() - t0
    rec["versions"] = versions()
    return provenance.plain(rec)


def _better(runs: list):
    ok = [r for r in runs if r.success]
    return min(ok, key=lambda r: r.objective) if ok else runs[0]


def _finite(v):
    return float(v) if v is not None and np.isfinite(v) else None


def case_path(out: Path, seed: int, solver: str, method: str, objective: str, index: int) -> Path:
    return Path(out) / "cases" / f"seed{seed}" / solver / f"{method}_{objective}_{index:04d}.json"


def case_fingerprint(problem, sample, method, objective, solver, options, start, nominal, vcfg) -> dict:
    return provenance.fingerprint(
        problem=sample_problem(problem, sample).to_dict(), options=options, sample=sample,
        scheme={"method": method, "objective": objective, "solver": solver},
        start={**start, "guess": _guess_digest(nominal)},
        validation=reuse.validation_part(vcfg), code={"transcription": TRANSCRIPTION_VERSION})


def _parse(path: Path, method: str, objective: str, solver: str, index: int, problem) -> dict:
    """A sample's case, checked by the store against the nominal problem's bounds (it records its initial
    state, not its problem)."""
    return check_dispersion(path, method, objective, solver, index, problem)


# --- the sweep -----------------------------------------------------------------------------------------
def sweep(problem, cfg: dict, out: Path, results: Path, vcfg: dict, force: bool = False, progress=print,
          workers: int | None = 0, scheduler: str | None = None, quiet: bool = False) -> dict:
    """Every sample x scheme x solver x objective case: stored ones reused (fingerprint rule), the rest run
    on the executor and written here, in the driver, as each finishes. Returns {"samples", "records",
    "solved", "reused", "wall_s"}."""
    samples = draw_samples(cfg["ranges"], cfg["samples"], cfg["seed"])
    start = cfg["start"]
    combos = [(s, m, o) for s in cfg["solvers"] for o in cfg["objectives"] for m in cfg["methods"]]
    opts = {s: solvers.get(s).load_options() for s in cfg["solvers"]}
    nominals = {c: (nominal_guess(results, *c, problem.nodes) if start["mode"] != "multistart" else None)
                for c in combos}
    bar = executor.Progress(len(combos) * len(samples), "dispersion", quiet=quiet, log=progress)
    records, tasks, fps = {}, [], {}
    t0 = time.perf_counter()
    for (s, m, o) in combos:
        for smp in samples:
            key = (s, m, o, smp["index"])
            path = case_path(out, cfg["seed"], s, m, o, smp["index"])
            fp = case_fingerprint(problem, smp, m, o, s, opts[s], start, nominals[(s, m, o)], vcfg)
            rec = None if force else reuse.stored(
                path, fp, lambda msg: bar.note(msg),
                parse=lambda p, m=m, o=o, s=s, i=smp["index"]: _parse(p, m, o, s, i, problem))
            if rec is not None:
                judged = validate.rejudge(rec, vcfg)  # the current ol_tol, no new solve
                judged.pop("validation_config", None)
                if judged.get("ol") != rec.get("ol"):
                    rec = judged
                    provenance.write_json(path, rec, indent=None)
                records[key] = rec
                bar.step()
                continue
            fps[key] = fp
            tasks.append(executor.Task(key, run_case, (problem, smp, m, o, s, opts[s], start, nominals[(s, m, o)],
                                                       vcfg), label=f"{s} {m} {o} #{smp['index']}"))
    reused = len(records)
    if reused:
        bar.note(f"dispersion: {reused} stored cases reused")

    def done(task, rec):
        s, m, o, i = task.key
        if isinstance(rec, executor.Failure):
            rec = {"index": i, "method": m, "objective": o, "solver": s, "status": rec.status, "success": False,
                   "converged": False, "ol": False, "eps_ol": None, "traceback": rec.traceback,
                   "offsets": samples[i]["offsets"]}
        rec["fingerprint"] = fps[task.key]
        rec["seed"] = cfg["seed"]
        provenance.write_json(case_path(out, cfg["seed"], s, m, o, i), rec, indent=None)
        records[task.key] = rec
        bar.step(f"{s} {m} {o} #{i}: {rec['status']}, OL {'pass' if rec.get('ol') else 'fail'}, "
                 f"eps_OL = {fmt.num(rec.get('eps_ol'), '.3g')}, {fmt.num(rec.get('wall_s'), '.3g')} s")

    try:
        info = executor.run(tasks, done, workers=workers, scheduler=scheduler)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    if tasks:
        progress(f"dispersion: {len(tasks)} cases solved ({info['where']}), {reused} reused, in {wall:.1f} s")
    # the summary covers every sound case of the seed's folder, not this run's subset (compare.store.view)
    records.update(stored_cases(problem, cfg, out, results, vcfg, set(records), opts, nominals, progress))
    shown = covered(cfg, records, load_config())
    samples = draw_samples(cfg["ranges"], shown["samples"], cfg["seed"])
    ordered = [records[k] for s, o, m in itertools.product(shown["solvers"], shown["objectives"], shown["methods"])
               for k in sorted(k for k in records if k[:3] == (s, m, o))]
    return {"samples": samples, "records": ordered, "solved": len(tasks), "reused": len(records) - len(tasks),
            "run_reused": reused, "wall_s": wall, "config": shown, "options": {s: opts[s] for s in shown["solvers"]},
            "nominals": {f"{s}/{m}/{o}": (nominals.get((s, m, o)) or {}).get("source")
                         for s in shown["solvers"] for o in shown["objectives"] for m in shown["methods"]}}


def stored_cases(problem, cfg: dict, out: Path, results: Path, vcfg: dict, skip: set, opts: dict, nominals: dict,
                 say=print) -> dict:
    """{(solver, method, objective, index): record} of the sound cases of the seed's folder that this run did
    not reach and that belong to its setup (the box, the start, each solver's options, the validation
    settings: the fingerprint). `opts` and `nominals` are filled in for the solvers and schemes found."""
    found, paths = {}, []
    for p in view.files(Path(out) / "cases" / f"seed{cfg['seed']}", "*/*.json"):
        name = p.stem.split("_")  # <method>_<objective>_<index>, in <solver>/
        if (len(name) == 3 and p.parent.name in solvers.names() and name[0] in M.ALL_IDS and name[1] in OBJECTIVES
                and name[2].isdigit()):
            paths.append((p, p.parent.name, name[0], name[1], int(name[2])))
    draw = draw_samples(cfg["ranges"], max((x[4] for x in paths), default=-1) + 1, cfg["seed"])
    for path, s, m, o, i in paths:
        if (s, m, o, i) in skip:
            continue
        try:
            if s not in opts:
                opts[s] = solvers.get(s).load_options()
            if (s, m, o) not in nominals:
                nominals[(s, m, o)] = (None if cfg["start"]["mode"] == "multistart"
                                       else nominal_guess(results, s, m, o, problem.nodes))
        except (ConfigError, ValueError) as exc:  # no current setup to judge the case by
            say(f"left out of the dispersion summary: {path} ({exc})")
            nominals.setdefault((s, m, o), None)
            continue
        fp = case_fingerprint(problem, draw[i], m, o, s, opts[s], cfg["start"], nominals[(s, m, o)], vcfg)
        rec, why = view.sound(path, fp, parse=lambda p, m=m, o=o, s=s, i=i: _parse(p, m, o, s, i, problem))
        if rec is None:
            view.note_left_out(say, "the dispersion summary", path, why)
            continue
        judged = validate.rejudge(rec, vcfg)  # the current ol_tol, in memory (the run that reaches it stores it)
        found[(s, m, o, i)] = judged if judged.get("ol") != rec.get("ol") else rec
    return found


def covered(cfg: dict, records: dict, base: dict) -> dict:
    """The config of what the summary shows: the solvers, objectives and schemes of the records in the order
    of configs/dispersion.toml (`base`; whichever order a run's flags named them in), and the draw up to the
    last sample present."""
    keys = list(records)
    return {**cfg, "samples": max(k[3] for k in keys) + 1 if keys else cfg["samples"],
            "solvers": view.in_order({k[0] for k in keys}, base["solvers"], solvers.names()),
            "objectives": view.in_order({k[2] for k in keys}, base["objectives"], OBJECTIVES),
            "methods": view.in_order({k[1] for k in keys}, base["methods"], M.ALL_IDS)}


# --- CLI ------------------------------------------------------------------------------------------------
def add_arguments(p, csv) -> None:
    p.add_argument("--samples", type=int, default=None,
                   help=f"Monte-Carlo samples (default: configs/dispersion.toml sampling.samples; "
                        f"[{SAMPLES_RANGE[0]}, {SAMPLES_RANGE[1]}])")
    p.add_argument("--seed", type=int, default=None, help="sampling seed (default: sampling.seed)")
    p.add_argument("--methods", type=csv("method", M.ALL_IDS), default=None)
    p.add_argument("--objectives", type=csv("objective", OBJECTIVES), default=None)
    p.add_argument("--solver", type=csv("solver", solvers.names()), default=None)
    p.add_argument("--start", choices=START_MODES, default=None, help="the start of each sample (default: start.mode)")
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--results", type=Path, default=RESULTS,
                   help="where the nominal answers are (<results>/<solver>/cases/, from the Table I study)")
    p.add_argument("--force", action="store_true", help="solve every case again")
    executor.add_arguments(p)


def settings(args, problem) -> dict:
    """The config with the command line's overrides, all checked (the CLI calls this before any solve)."""
    cfg = load_config(problem=problem)
    if args.samples is not None:
        cfg["samples"] = check_samples(args.samples)
    if args.seed is not None:
        cfg["seed"] = check_seed(args.seed)
    for key in ("methods", "objectives"):
        if getattr(args, key) is not None:
            cfg[key] = list(getattr(args, key))
    if args.solver is not None:
        cfg["solvers"] = list(args.solver)
    if args.start is not None:
        cfg["start"] = {**cfg["start"], "mode": args.start}
    return cfg


def run(args, problem) -> int:
    from compare.sweeps.dispersion_report import summary_command, write_report

    t0 = time.perf_counter()
    cfg = settings(args, problem)
    vcfg = validate.load_validation()
    ex = executor.from_args(args)
    say = (lambda *_: None) if ex["quiet"] else print
    n = len(cfg["solvers"]) * len(cfg["methods"]) * len(cfg["objectives"]) * cfg["samples"]
    say(f"dispersion: {cfg['samples']} samples (seed {cfg['seed']}, {cfg['distribution']} in the box) x "
        f"{','.join(cfg['methods'])} x {','.join(cfg['objectives'])} x {','.join(cfg['solvers'])} = {n} cases, "
        f"start {cfg['start']['mode']}{' (warm)' if cfg['start']['warm'] else ''}; "
        f"on {executor.describe(ex['workers'], ex['scheduler'])}")
    res = sweep(problem, cfg, args.out, args.results, vcfg, force=args.force, progress=say,
                workers=ex["workers"], scheduler=ex["scheduler"], quiet=ex["quiet"])
    shown = res["config"]
    summary = write_report(problem, shown, vcfg, res, args.out,
                           command=summary_command(shown, load_config(), [
                               f"{flag} {path}" for flag, path, default in (("--out", args.out, OUT),
                                                                            ("--results", args.results, RESULTS))
                               if Path(path) != default]),
                           executor=executor.describe(ex["workers"], ex["scheduler"]),
                           wall_s=time.perf_counter() - t0)
    print(summary["text"])
    print(f"wrote {args.out / 'dispersion.md'}, dispersion.json and the figures, from the {len(res['records'])} "
          f"sound cases stored; wall time {time.perf_counter() - t0:.1f} s ({res['solved']} solved, "
          f"{res['run_reused']} reused)")
    return 0


# the CLI's pre-check (compare/cli.py): this command's own configs, validated before any solve; the solvers it uses
def check_configs(args) -> set:
    problem = load_problem(args.problem)
    cfg = in_file("dispersion.toml", lambda: settings(args, problem))
    validate.load_validation()
    executor.load_settings()
    return set(cfg["solvers"])
