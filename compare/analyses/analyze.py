"""`python -m compare analyze`: the paper's Section V mechanisms as numbers, figures and a claim table.

Writes into `--out` (default results/analysis): `analysis.json` (every number behind every figure; top-level
keys qnorm_drift, projection, lte, stiffness, gte, footprint, claims, and meta), one PNG per figure and
`analysis.md`. The footprint (Table I's NNZ as the paper counted them) is structural and recounted every run.
Each measured part is stored in `parts/<part>.json` and each projected solve in `projection/<solver>/`;
a rerun reuses them unless `--force`. The projected solves run only for the families named by `--solver`;
stored projected cases of the other family are still read and shown.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from ocp import methods as M
from ocp.config import check_keys, config_path, in_file, load_toml, number
from ocp.solution import versions
from ocp.transcription import Transcription

from compare.analyses import analysis_figures as figs, footprint, mechanisms as mech
from compare.analyses.analysis_report import claims, markdown
from compare.analyses.projection import compare_case, projected_path, projection_cases, stored_cases, STARTS
from compare.judge.reference import load_reference, reference_arrays
from compare.judge.validate import load_validation, same_point, state_distance
from compare.store import executor, provenance, view
from compare.store.provenance import read_json, write_text
from compare.store.records import check_part, input_case
from compare.store.summary import write_summary
from compare.sweeps.study import case_path

COMMAND = "analyze"
HELP = "the paper's Sec. V mechanisms: quaternion drift, projection, per-step LTE, stiffness, global error"
PROJECTION_METHODS = ("lobatto3a", "rk4", "dopri5")
PARTS = ("qnorm_drift", "lte", "gte", "stiffness")
# Bumped whenever what a part holds changes, so that stored parts of an older layout are measured again.
PARTS_FORMAT = 2


def add_arguments(ap, csv) -> None:
    ap.add_argument("--solver", default="ipopt", choices=("ipopt", "scvx", "both"),
                    help="family whose projected max-fuel cases are solved (stored cases of the other are read)")
    ap.add_argument("--out", type=Path, default=Path("results/analysis"))
    ap.add_argument("--results", type=Path, default=Path("results"),
                    help="where the study's cases and the best-known minimizers are")
    ap.add_argument("--projection-methods", type=csv("method", M.ALL_IDS), default=list(PROJECTION_METHODS))
    ap.add_argument("--start", choices=STARTS, default="multistart",
                    help="projected solves from the multi-start set (default) or one warm start from the best-known minimizer")
    ap.add_argument("--force", action="store_true", help="recompute finished parts and projected cases")
    executor.add_arguments(ap)  # the per-scheme measurements and the projected solves


def load_config(path: str = "analysis.toml") -> dict:
    d = load_toml(config_path(path))
    check_keys(d, ("replay.rtol", "replay.atol", "stiffness.zero_rtol", "stiffness.paper_bound", "plot.log_floor"),
               str(config_path(path)))
    return {"replay_rtol": number(d, "replay.rtol", 0.0, 1e-6, lo_open=True),
            "replay_atol": number(d, "replay.atol", 0.0, 1e-6, lo_open=True),
            "zero_rtol": number(d, "stiffness.zero_rtol", 0.0, 1e-3, lo_open=True),
            "paper_bound": number(d, "stiffness.paper_bound", 1.0, 1e9),
            "log_floor": number(d, "plot.log_floor", 0.0, 1e-6, lo_open=True)}


def _clean(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, dict):
        return {k: _clean(w) for k, w in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(w) for w in v]
    return v


# --- the measured parts -----------------------------------------------------------------------------
def _load(path: Path) -> dict:
    return read_json(path)


def _answer_sources(results: Path) -> dict:
    """'solver/method/objective' -> a hash of the answer (X, U, s) of each stored study case the stiffness
    part reads, so the parts are measured again when a study's answers change."""
    out = {}
    for solver in ("ipopt", "scvx"):
        for mid in M.TABLE_ORDER:
            for obj in ("min-fuel", "max-fuel"):
                rec = _stored_case(results, solver, mid, obj)
                if rec is not None and "solution" in rec:
                    out[f"{solver}/{mid}/{obj}"] = provenance.answer_digest(rec["solution"])
    return out


def _stored_case(results: Path, solver: str, method: str, objective: str) -> dict | None:
    """A study case the analysis reads, checked as the study checks it (a bad one is a one-line error)."""
    return input_case(case_path(results, solver, method, objective), method, objective, solver)


def _stored_parts(have: dict, progress) -> dict | None:
    """The stored parts, each checked (compare.store.records.check_part); a bad one is named, set aside and
    measured again with the others (None)."""
    out = {}
    for p, f in have.items():
        schemes = {"qnorm_drift": M.TABLE_ORDER, "lte": mech.one_step_schemes(), "gte": mech.one_step_schemes()}
        try:
            out[p] = check_part(f, p, schemes.get(p, ()), PARTS_FORMAT)
        except provenance.BadFile as exc:
            progress(f"bad stored file {f} ({exc}); set aside as {provenance.set_aside(f).name}, measuring again")
            return None
    return out


# the estimate as h -> 0 on the rocket field itself, from the true states of these intervals (1-based)
CONVERGENCE_SCHEMES = ("rk4", "gl2", "dopri5")
CONVERGENCE_INTERVALS = (1, 6)


_fields: dict = {}


def _field(problem) -> "mech.Field":
    """The compiled field of a problem, one per process: its derivative functions (built on first use, up to
    the highest order asked) then serve every scheme this process measures."""
    key = provenance.canonical(problem.to_dict())
    if key not in _fields:
        _fields[key] = mech.Field(problem)
    return _fields[key]


def measure_scheme(problem, mid: str, U, s: float, X_true, measured_eps) -> dict:
    """One scheme's share of the parts, as a worker runs it: the quaternion drift of its map along the
    max-fuel controls and, for a one-step scheme, its per-step local errors with their principal B-series
    terms, the linearized global error (`measured_eps`: the study's Ref OL of that scheme) and, for
    CONVERGENCE_SCHEMES, the estimate's convergence as h is halved."""
    U, X_true = np.asarray(U), np.asarray(X_true)
    tr = Transcription(problem, mid, objective="max-fuel")
    out = {"qnorm": mech.qnorm_drift(problem, U, s, [mid], X_true, {mid: tr})[mid]}
    if mid in mech.one_step_schemes():
        field, h = _field(problem), problem.h
        le = mech.local_errors(field, M.get(mid), U, s, h, X_true)
        out["lte"] = mech.lte_record(le)
        out["gte"] = mech.gte_record(mech.global_error(le), mech.through_map(tr, U, s).X_nodes, X_true, measured_eps)
        if mid in CONVERGENCE_SCHEMES:
            out["convergence"] = {str(k): mech.estimate_convergence(field, M.get(mid), X_true[k - 1], U[k - 1], s, h)
                                  for k in CONVERGENCE_INTERVALS}
    return _clean(out)


def measure(problem, results: Path, cfg: dict, parts_dir: Path, force: bool, progress=print,
            workers: int | None = 0, scheduler: str | None = None, quiet: bool = False) -> dict:
    """The four solver-independent parts, each reused from parts_dir unless force; the per-scheme work
    (`measure_scheme`) on the executor."""
    have = {p: parts_dir / f"{p}.json" for p in PARTS}
    sources = _answer_sources(results)
    if not force and all(os.path.lexists(f) for f in have.values()):
        out = _stored_parts(have, progress)
        if out is not None and (all(out[p].get("config") == cfg and out[p].get("format") == PARTS_FORMAT for p in PARTS)
                and out["stiffness"].get("sources") == sources):
            progress(f"analysis parts: reused {parts_dir}")
            return out
        progress("analysis parts: stored under other settings, an older layout or other study answers, "
                 "measuring again")
    t0 = time.perf_counter()
    refs = {o: load_reference(results, o) for o in ("min-fuel", "max-fuel")}
    if any(r is None for r in refs.values()):
        raise SystemExit(f"best-known minimizers missing under {results}/reference; run `python -m compare reference`")
    r = reference_arrays(refs["max-fuel"])
    U, s, h = r["U"], r["s"], problem.h
    X_true = mech.true_trajectory(problem, U, s, cfg["replay_rtol"], cfg["replay_atol"])
    # per scheme (the costly part: its map along the controls, and for a one-step scheme the B-series
    # terms at every step), on the executor; the adaptive replay, speeds and stiffness stay here (cheap)
    per = {}
    tasks = [executor.Task(mid, measure_scheme,
                           (problem, mid, U, s, X_true, (_stored_case(results, "ipopt", mid, "max-fuel") or {})
                            .get("eps_ref_ol")), label=f"measure {mid}") for mid in M.TABLE_ORDER]
    bar = executor.Progress(len(tasks), "analysis parts", quiet=quiet, log=progress)

    def done(task, res):
        if isinstance(res, executor.Failure):  # a measurement is no solver case: a bug, stop here
            raise RuntimeError(f"measuring {task.key} failed: {res.message}\n{res.traceback}")
        per[task.key] = res
        bar.step(f"  {M.get(task.key).name}: drift {res['qnorm']['max_abs']:.2e}"
                 + (f", max local error {max(res['lte']['per_step']):.2e}" if "lte" in res else ""))

    try:
        executor.run(tasks, done, workers=workers, scheduler=scheduler)
    finally:
        bar.close()
    out = {"qnorm_drift": {**{mid: per[mid]["qnorm"] for mid in M.TABLE_ORDER},
                           **mech.qnorm_drift(problem, U, s, [], X_true)}}
    progress(f"  quaternion drift: {len(M.TABLE_ORDER)} maps ({time.perf_counter() - t0:.1f} s)")
    one_step = mech.one_step_schemes()
    lte = {mid: per[mid]["lte"] for mid in one_step}
    gte = {mid: per[mid]["gte"] for mid in one_step}
    conv = {mid: per[mid]["convergence"] for mid in CONVERGENCE_SCHEMES}
    speeds = mech.interval_min_speed(problem, U, s, cfg["replay_rtol"], cfg["replay_atol"])
    out["lte"] = {**lte, "interval_min_speed": speeds, "estimate_convergence": conv,
                  "norm": "Euclidean 2-norm over the full 14-state, nondimensional units, no weighting",
                  "sign": "delta = Psi_h(x) - Phi_h(x) (numerical minus exact)",
                  "field": "g(x) = s f(x, u_k) in normalized time, h = 1/(N-1)"}
    out["gte"] = {**gte, "groups": list(mech.GROUPS),
                  "best_known_vs_true_terminal": float(np.linalg.norm(r["X"][-1, 1:4] - X_true[-1, 1:4]))}
    progress(f"  local and global errors: {len(lte)} one-step schemes ({time.perf_counter() - t0:.1f} s)")
    st = mech.Stiffness(problem, cfg["zero_rtol"])
    stiff = {"definition": "S = max|lambda| / min{|lambda| : |lambda| > zero_rtol max|lambda|} over the eigenvalues "
                           "of df/dx in physical time at each node (control u_k held, u_{N-2} at the last node); "
                           "the excluded eigenvalues are the structurally neutral modes (f does not depend on "
                           "r; the roll rate has no authority). ratio_decaying: max|Re| / min|Re| over Re < 0.",
             "zero_rtol": cfg["zero_rtol"], "paper_bound": cfg["paper_bound"]}
    for obj in ("min-fuel", "max-fuel"):
        ra = reference_arrays(refs[obj])
        bk = st.trajectory(ra["X"], ra["U"], ra["s"])
        answers = {}
        for solver in ("ipopt", "scvx"):
            for mid in M.TABLE_ORDER:
                rec = _stored_case(results, solver, mid, obj)
                if rec is None or "solution" not in rec:
                    continue
                sol = rec["solution"]
                t = st.trajectory(sol["X"], sol["U"], sol["s"])
                t.pop("eigenvalues")
                answers[f"{solver}/{mid}"] = t
        all_max = [bk["max_ratio"]] + [a["max_ratio"] for a in answers.values()]
        stiff[obj] = {"max_ratio": float(max(all_max)), "max_ratio_best_known": bk["max_ratio"],
                      "max_ratio_decaying_best_known": bk["max_ratio_decaying"],
                      "max_ratio_answers": float(max(a["max_ratio"] for a in answers.values())) if answers else None,
                      "max_h_lambda": float(max([bk["max_h_lambda"]] + [a["max_h_lambda"] for a in answers.values()])),
                      "max_real_part": float(max([bk["max_real"]] + [a["max_real"] for a in answers.values()])),
                      "step": ra["s"] * h, "best_known": bk, "answers": answers}
    stiff["sources"] = sources  # the study cases whose answers it read: a regenerated study makes it stale
    out["stiffness"] = stiff
    progress(f"  stiffness ({time.perf_counter() - t0:.1f} s)")
    for p, f in have.items():
        out[p]["config"], out[p]["format"] = cfg, PARTS_FORMAT
        provenance.write_json(f, _clean(out[p]))
    return out


# --- projection --------------------------------------------------------------------------------------
def projection(problem, results: Path, out: Path, solve_for: tuple, methods, start: str, force: bool,
               progress=print, workers: int | None = 0, scheduler: str | None = None, quiet: bool = False) -> dict:
    ref = load_reference(results, "max-fuel")
    vcfg = load_validation()
    m_init = float(problem.x_init[0])
    res = {}
    solved = projection_cases(problem, [n for n in ("ipopt", "scvx") if n in solve_for], methods, ref, vcfg,
                              out / "projection", start, force, progress, workers, scheduler, quiet)
    for solver in ("ipopt", "scvx"):
        # this run's cases and every other one stored for this setup, of either start, whichever run solved
        # it (not only --projection-methods: compare.store.view)
        have = {(m, start): r for m, r in solved.get(solver, {}).items()}
        for key, rec in stored_cases(problem, solver, ref, vcfg, out / "projection", progress).items():
            have.setdefault(key, rec)
        # one order, whichever family and schemes this run solved: the multi-start cases, then the warm ones,
        # each in PROJECTION_METHODS order (a rerun that solves another subset leaves the report the same)
        shown = view.in_order({m for m, _ in have}, PROJECTION_METHODS, M.ALL_IDS)
        recs = {m if st == "multistart" else f"{m} (warm)": have[(m, st)]
                for st in STARTS for m in shown if (m, st) in have}
        if recs:
            res[solver] = {}
            for key, rec in recs.items():
                mid = key.split(" ")[0]
                c = compare_case(results, solver, mid, rec, m_init)
                c["start"] = rec.get("start", "multistart")
                c["projected_X"] = rec.get("solution", {}).get("X")
                unp = _stored_case(results, solver, mid, "max-fuel")
                c["unprojected_X"] = None if unp is None else (unp.get("solution") or {}).get("X")
                res[solver][key] = c
    # the SCvx projected answers against Ipopt's projected answer of the same scheme (same discrete problem)
    for key, c in res.get("scvx", {}).items():
        other = res.get("ipopt", {}).get(key.split(" ")[0])
        if other and other.get("projected_X") and c.get("projected_X"):
            a_rec = _load(projected_path(out / "projection", "scvx", key.split(" ")[0], c["start"]))
            b_rec = _load(projected_path(out / "projection", "ipopt", key.split(" ")[0], "multistart"))
            sa, sb = a_rec["solution"], b_rec["solution"]
            c["vs_ipopt_projected"] = {
                "objective_gap": abs(sa["objective"] - sb["objective"]) / abs(sb["objective"]),
                "state_distance": state_distance(np.array(sa["X"]), np.array(sa["U"]), np.array(sb["X"]),
                                                 np.array(sb["U"])),
                "same_point": same_point(abs(sa["objective"] - sb["objective"]) / abs(sb["objective"]),
                                         state_distance(np.array(sa["X"]), np.array(sa["U"]), np.array(sb["X"]),
                                                        np.array(sb["U"])), vcfg)}
    # projection[id] = {"unprojected", "projected", ...}: the NLP family's multi-start cases, as in Table I
    for key, c in res.get("ipopt", {}).items():
        if key in M.SCHEMES:
            res[key] = {**c, "solver": "ipopt"}
    res["best_known"] = {"m_final": ref["m_final"], "fuel_used": m_init - ref["m_final"], "X": ref["X"]}
    return res


# --- the command --------------------------------------------------------------------------------------
def run(args, problem) -> int:
    t0 = time.perf_counter()
    cfg = load_config()
    out: Path = args.out
    if any(load_reference(args.results, o) is None for o in ("min-fuel", "max-fuel")):  # before any work
        raise SystemExit(f"best-known minimizers missing under {args.results}/reference; run "
                         "`python -m compare reference`")
    ex = executor.from_args(args)
    say = (lambda *_: None) if ex["quiet"] else print
    run_on = {"workers": ex["workers"], "scheduler": ex["scheduler"], "quiet": ex["quiet"]}
    parts = measure(problem, args.results, cfg, out / "parts", args.force, progress=say, **run_on)
    solve_for = ("ipopt", "scvx") if args.solver == "both" else (args.solver,)
    proj = projection(problem, args.results, out, solve_for, args.projection_methods, args.start, args.force,
                      progress=say, **run_on)
    a = {**parts, "projection": proj, "footprint": footprint.paper_form_counts(problem)}
    a["claims"] = claims(a)
    a["meta"] = {"config": cfg, "problem": problem.to_dict(), "versions": versions(),
                 "command": "python -m compare analyze", "reference": "results/reference/max-fuel.json, min-fuel.json"}
    write_summary(out / "analysis.json", _clean(a))
    written = [figs.qnorm_drift(a["qnorm_drift"], cfg["log_floor"], out / "qnorm_drift.png"),
               figs.lte(a["lte"], out / "lte.png"),
               figs.stiffness(a["stiffness"], cfg["paper_bound"], out / "stiffness.png"),
               figs.gte(a["gte"], tuple(a["gte"]["groups"]), out / "gte.png")]
    for solver in ("ipopt", "scvx"):
        cases = proj.get(solver)
        if not cases:
            continue
        cases3d = {k: {"projected_X": c["projected_X"], "unprojected_X": c["unprojected_X"],
                       "projected_m": (c["projected"] or {}).get("m_final"),
                       "unprojected_m": (c["unprojected"] or {}).get("m_final")} for k, c in cases.items()}
        label = {"ipopt": "Ipopt", "scvx": "SCvx"}[solver]
        p = figs.projection_3d(cases3d, proj["best_known"]["X"], out / f"projection_3d_{solver}.png", label)
        if p:
            written.append(p)
        # the quantities the projection claim is about (m_N, the Optim distances, eps_OL), per scheme
        p = figs.projection_measures(cases, proj["best_known"]["m_final"], load_validation(),
                                     out / f"projection_{solver}.png", label)
        if p:
            written.append(p)
    write_text(out / "analysis.md", markdown(a))
    print(markdown(a))
    print("wrote " + ", ".join(str(p) for p in [out / "analysis.json", out / "analysis.md", *written]))
    print(f"analyze wall time {time.perf_counter() - t0:.1f} s")
    return 0


# the CLI's pre-check (compare/cli.py): this command's own configs, validated before any solve; the solvers it uses
def check_configs(args) -> set:
    in_file("analysis.toml", load_config)
    load_validation()
    executor.load_settings()
    return {"ipopt", "scvx"} if args.solver == "both" else {args.solver}
