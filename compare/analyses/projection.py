"""Quaternion projection P o Psi (paper Sec. V-A, Fig. 3): max-fuel solved with `project_quaternion=True`
and judged exactly as a Table I case is (`compare.study.run_case`: multi-start answer, the scheme's own
minimizer in the best-known basin, Optim, OL, Ref OL), beside the stored unprojected case.

Each case is written atomically to `<out>/<solver>/<method>_max-fuel_projected[_warm].json` as it finishes
and reused unless `force`. `start="best-known"` solves one warm start from the best-known minimizer instead
of the multi-start set (used for SCvx, whose max-fuel multi-start is slow); the case name says so.
"""
from __future__ import annotations

import time
import traceback
from pathlib import Path

from ocp import methods as M
from ocp.solution import versions
from ocp.transcription import TRANSCRIPTION_VERSION, Transcription

from compare import solvers
from compare.judge import validate
from compare.judge.reference import reference_arrays
from compare.store import executor, provenance, reuse, view
from compare.store.records import check_projected, input_case
from compare.sweeps.study import case_path

STARTS = ("multistart", "best-known")
# what the comparison shows for every case, projected and unprojected alike
SUMMARY_KEYS = ("status", "success", "m_final", "fuel_used", "t_final", "objective_gap", "signed_objective_gap",
                "state_distance", "basin_objective_gap", "basin_state_distance", "optim", "eps_ol", "ol", "eps_ref_ol", "ref_ol", "solution_qnorm_drift_max",
                "ref_map_qnorm_drift_max", "iterations", "wall_s")


def projected_path(out: Path, solver: str, method: str, start: str = "multistart") -> Path:
    tail = "" if start == "multistart" else "_warm"
    return Path(out) / solver / f"{method}_max-fuel_projected{tail}.json"


def solve_projected(problem, solver_name: str, method: str, ref: dict, vcfg: dict, start: str = "multistart") -> dict:
    if start not in STARTS:
        raise ValueError(f"start must be one of {STARTS}, got {start!r}")
    solver = solvers.get(solver_name)
    opts = solver.load_options()
    t0 = time.perf_counter()
    tr = Transcription(problem, method, objective="max-fuel", project_quaternion=True)
    build_s = time.perf_counter() - t0
    r = reference_arrays(ref)
    rec = {"method": method, "objective": "max-fuel", "solver": solver_name, "project_quaternion": True,
           "start": start, "transcription_build_s": build_s, "vars": tr.n_z}
    try:
        warm = (r["X"], r["U"], r["s"])
        sol = solver.solve(tr, guess=None if start == "multistart" else warm, options=opts,
                           warm=start == "best-known")
        basin = sol if start == "best-known" else solver.solve(tr, guess=warm, options=opts, warm=True)
    except Exception as exc:  # recorded, never lost
        rec.update({"status": f"exception: {exc}", "success": False, "traceback": traceback.format_exc()})
        return rec
    rec.update({"status": sol.status, "success": sol.success, "objective_value": sol.objective,
                "m_final": sol.m_final, "t_final": sol.t_final, "iterations": sol.stats.get("iterations"),
                "wall_s": sol.stats.get("multistart_wall_s", sol.stats.get("wall_s"))})
    rec.update(validate.optimality(sol, basin, r, vcfg))
    rec.update(validate.open_loop_check(problem, sol, vcfg))
    rec.update(validate.ref_open_loop(tr, r, vcfg))
    rec["basin_solution"] = {"status": basin.status, "objective": basin.objective, "m_final": basin.m_final,
                             "t_final": basin.t_final, "X": basin.X.tolist(), "U": basin.U.tolist()}
    rec["solution"] = sol.to_dict()
    rec["problem"] = problem.to_dict()
    rec["validation_config"] = vcfg
    rec["solver_options"] = opts
    rec["versions"] = versions()
    return rec


def case_setup(problem, solver_name: str, method: str, ref: dict, vcfg: dict, start: str):
    """The fingerprint a stored projected case must match to be reused."""
    opts = solvers.get(solver_name).load_options()
    scheme = {"method": method, "objective": "max-fuel", "solver": solver_name, "start": start,
              "project_quaternion": True}
    fp = provenance.fingerprint(problem=problem.to_dict(), options=opts, validation=reuse.validation_part(vcfg),
                                scheme=scheme, code={"transcription": TRANSCRIPTION_VERSION},
                                reference=(ref or {}).get("fingerprint", {}).get("sha256"))
    return fp


def projection_cases(problem, solver_names, methods, ref: dict, vcfg: dict, out: Path, start: str = "multistart",
                     force: bool = False, progress=print, workers: int | None = 0, scheduler: str | None = None,
                     quiet: bool = False) -> dict:
    """{solver: {method: record}} for the projected cases of every solver named: stored ones reused
    (fingerprint rule), the rest run together on the executor and written here as each finishes."""
    cases = [(n, m) for n in solver_names for m in methods]
    recs, fps, tasks = {n: {} for n in solver_names}, {}, []
    bar = executor.Progress(len(cases), "projection", quiet=quiet, log=progress)
    for n, m in cases:
        path = projected_path(out, n, m, start)
        fp = case_setup(problem, n, m, ref, vcfg, start)
        parse = (lambda f, n=n, m=m: check_projected(f, m, n, start, problem))
        if not force and (rec := reuse.stored(path, fp, bar.note, parse=parse)) is not None:
            recs[n][m] = validate.rejudge(rec, vcfg)
            bar.step(f"projection {n} {m} ({start}): reused {path}")
            continue
        fps[(n, m)] = fp
        tasks.append(executor.Task((n, m), solve_projected, (problem, n, m, ref, vcfg, start),
                                   label=f"projection {n} {m} {start}"))

    def done(task, rec):
        n, m = task.key
        if isinstance(rec, executor.Failure):  # recorded, never reused as finished
            rec = {"method": m, "objective": "max-fuel", "solver": n, "project_quaternion": True, "start": start,
                   "status": rec.status, "success": False, "traceback": rec.traceback}
        rec["fingerprint"] = fps[task.key]
        provenance.write_json(projected_path(out, n, m, start), rec)
        recs[n][m] = rec
        bar.step(f"projection {n} {m} ({start}): {rec['status']}, m_N = {rec.get('m_final', float('nan')):.6f}, "
                 f"optim = {rec.get('optim')}, eps_OL = {rec.get('eps_ol')}"
                 + (f" ({rec['wall_s']:.1f} s solve)" if rec.get("wall_s") is not None else ""))

    try:
        executor.run(tasks, done, workers=workers, scheduler=scheduler)
    finally:
        bar.close()
    return {n: {m: recs[n][m] for m in methods} for n in solver_names}


def stored_cases(problem, solver_name: str, ref: dict, vcfg: dict, out: Path, progress=print) -> dict:
    """{(method, start): record} of the projected cases stored in `out/<solver>/` that belong to this setup
    (`case_setup`: problem, options, validation, start, the best-known minimizer), re-judged in memory: the
    analysis shows every one stored, whichever run solved it (compare.store.view)."""
    found = {}
    for path in view.files(Path(out) / solver_name, "*_max-fuel_projected*.json"):
        method, _, tail = path.stem.partition("_max-fuel_projected")
        start = {"": "multistart", "_warm": "best-known"}.get(tail)
        if start is None or method not in M.ALL_IDS:
            continue
        fp = case_setup(problem, solver_name, method, ref, vcfg, start)
        rec, why = view.sound(path, fp,
                              parse=lambda f, m=method, st=start: check_projected(f, m, solver_name, st, problem))
        view.note_left_out(progress, "the analysis", path, why or "")
        if rec is not None:
            found[(method, start)] = validate.rejudge(rec, vcfg)
    return found


def run_projection(problem, solver_name: str, methods, ref: dict, vcfg: dict, out: Path, start: str = "multistart",
                   force: bool = False, progress=print, workers: int | None = 0, scheduler: str | None = None,
                   quiet: bool = False) -> dict:
    """{method: record} for the projected cases of one solver, solving only those without a finished file."""
    return projection_cases(problem, [solver_name], methods, ref, vcfg, out, start, force, progress, workers,
                            scheduler, quiet)[solver_name]


def summary(rec: dict | None, m_init: float) -> dict | None:
    if rec is None:
        return None
    out = {k: rec.get(k) for k in SUMMARY_KEYS}
    if rec.get("m_final") is not None:
        out["fuel_used"] = m_init - rec["m_final"]
    return out


def compare_case(results: Path, solver_name: str, method: str, projected: dict | None, m_init: float) -> dict:
    """{"unprojected": stored Table I case, "projected": ...} as summaries, and the ratios between them."""
    p = case_path(results, solver_name, method, "max-fuel")
    unproj = input_case(p, method, "max-fuel", solver_name)
    a, b = summary(unproj, m_init), summary(projected, m_init)
    out = {"unprojected": a, "projected": b}
    if a and b:
        def ratio(key):
            x, y = a.get(key), b.get(key)
            return float(x / y) if isinstance(x, (int, float)) and isinstance(y, (int, float)) and y else None
        # unprojected over projected: > 1 means projection reduced the quantity by that factor
        out["ratio_unprojected_over_projected"] = {k: ratio(k) for k in (
            "m_final", "fuel_used", "objective_gap", "eps_ol", "eps_ref_ol", "state_distance", "basin_state_distance")}
    return out
