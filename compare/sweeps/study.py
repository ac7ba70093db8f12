"""The Table I study: every scheme x objective solved by one optimizer family, judged by the shared checks.

Each finished case is written to `<out>/<solver>/cases/<method>_<objective>.json` as soon as it finishes;
a rerun reuses those files unless `force`. A case that fails keeps its status; nothing here raises on
a solver failure.
"""
from __future__ import annotations

import time
import traceback
from pathlib import Path

from ocp import adversary
from ocp.methods import get as get_method
from ocp.solution import versions
from ocp.transcription import Transcription

from ocp import interrupt

from compare import fmt, solvers
from compare.judge import validate
from compare.judge.reference import reference_arrays
from compare.store import executor, provenance, reuse


def solver_function(name: str, options=None):
    """(solve(tr, guess=None, warm=False) -> Solution, options) for a registered solver name."""
    solver = solvers.get(name)
    opts = options if options is not None else solver.load_options()
    return (lambda tr, guess=None, warm=False: solver.solve(tr, guess=guess, options=opts, warm=warm)), opts


def case_path(out: Path, solver: str, method: str, objective: str) -> Path:
    return Path(out) / solver / "cases" / f"{method}_{objective}.json"


def run_case(problem, solver: str, solve, method: str, objective: str, refs: dict, vcfg: dict) -> dict:
    t0 = time.perf_counter()
    tr = Transcription(problem, method, objective=objective)
    build_s = time.perf_counter() - t0
    try:
        sol = solve(tr)
    except Exception as exc:  # a bug or an unexpected solver crash is recorded, never lost
        return {"method": method, "objective": objective, "solver": solver, "status": f"exception: {exc}",
                "success": False, "traceback": traceback.format_exc()}
    rec = {"method": method, "name": get_method(method).name, "objective": objective, "solver": solver,
           "status": sol.status, "success": sol.success, "objective_value": sol.objective,
           "m_final": sol.m_final, "t_final": sol.t_final, "iterations": sol.stats.get("iterations"),
           "wall_s": sol.stats.get("multistart_wall_s", sol.stats.get("wall_s")),
           "transcription_build_s": build_s, "vars": tr.n_z}
    ref = refs.get(objective)
    if ref is not None:
        r = reference_arrays(ref)
        try:  # the scheme's own minimizer in the basin of the best-known one
            basin = solve(tr, guess=(r["X"], r["U"], r["s"]), warm=True)
        except Exception as exc:
            basin = None
            rec["basin_error"] = str(exc)
        rec.update(validate.optimality(sol, basin, r, vcfg))
        rec["reference_agreed"] = ref.get("agreed")
        if basin is not None:
            rec["basin_solution"] = {"status": basin.status, "objective": basin.objective, "m_final": basin.m_final,
                                     "t_final": basin.t_final, "X": basin.X.tolist(), "U": basin.U.tolist()}
    else:
        rec.update({"optim": None, "objective_gap": None, "state_distance": None})
    rec.update(validate.open_loop_check(problem, sol, vcfg))
    if (objective == "max-fuel" or adversary.is_objective(objective)) and ref is not None:  # J_r: its maximizer
        rec.update(validate.ref_open_loop(tr, reference_arrays(ref), vcfg))
    rec["solution"] = sol.to_dict()
    rec["case_wall_s"] = time.perf_counter() - t0  # build, multi-start, basin solve and the checks
    rec["problem"] = problem.to_dict()
    rec["validation_config"] = vcfg
    rec["versions"] = versions()
    return rec


def study_case(problem, solver: str, options: dict, method: str, objective: str, refs: dict, vcfg: dict) -> dict:
    """One case, as a worker runs it (everything it needs comes as arguments; nothing is written here)."""
    solve, _ = solver_function(solver, options)
    return run_case(problem, solver, solve, method, objective, refs, vcfg)


def cost_hint(method: str, objective: str, path: Path | None = None) -> float:
    """A rough cost of a case in seconds, for the executor to start the long ones first (so that the last
    case to finish is a short one): the wall time a file at `path` recorded, even a stale one, else a
    guess from Table I's case files: a max-fuel case takes 2-10x its min-fuel one, a scheme with more
    stages costs more."""
    if path is not None and path.is_file():
        try:
            rec = provenance.read_json(path)
            t = rec.get("case_wall_s", rec.get("wall_s"))
            if isinstance(t, (int, float)) and t == t and t >= 0:
                return float(t)
        except Exception:  # an unreadable file is judged (and set aside) by the reuse rule, not here
            pass
    stages = getattr(get_method(method), "s", 1)
    return (5.0 if objective == "min-fuel" else 10.0) * (1.0 + 0.3 * stages) / 2.0


def run_study(problem, solver: str, methods, objectives, out: Path, refs: dict, vcfg: dict,
              force: bool = False, options=None, progress=print, workers: int | None = 0,
              scheduler: str | None = None, quiet: bool = False) -> list:
    """Every scheme x objective case of one solver: stored ones reused (fingerprint rule), the rest run on
    the executor (`workers`, `scheduler`: compare.executor.run) and written here, in the driver, as each
    finishes. Returns the records in case order."""
    opts = options if options is not None else solvers.get(solver).load_options()
    cases = [(m, o) for o in objectives for m in methods]
    records, tasks, fps = {}, [], {}
    t_all = time.perf_counter()
    bar = executor.Progress(len(cases), f"{solver} study", quiet=quiet, log=progress)
    for m, o in cases:
        path = case_path(out, solver, m, o)
        fp = provenance.fingerprint(**provenance.case_parts(problem, opts, vcfg, m, o, solver, refs.get(o)))
        rec = None if force else _reusable(path, fp, m, o, solver,
                                           lambda msg, m=m, o=o: bar.note(f"{solver} {m} {o}: {msg}"))
        if rec is not None:
            judged = validate.rejudge(rec, vcfg)  # current tolerances and rules, no new solve
            if judged != rec:
                rec = judged
                provenance.write_json(path, rec)
            records[(m, o)] = rec
            bar.step(f"{solver} {m} {o}: reused {path}")
        else:
            fps[(m, o)] = fp
            tasks.append(executor.Task((m, o), study_case, (problem, solver, opts, m, o, refs, vcfg),
                                       label=f"{solver} {m} {o}", priority=cost_hint(m, o, path)))

    def done(task, rec):
        m, o = task.key
        if isinstance(rec, executor.Failure):  # the worker itself failed: recorded, never reused as finished
            rec = {"method": m, "objective": o, "solver": solver, "status": rec.status, "success": False,
                   "traceback": rec.traceback}
        rec["fingerprint"] = fps[(m, o)]
        path = case_path(out, solver, m, o)
        provenance.write_json(path, rec)
        records[(m, o)] = rec
        bar.step(f"{solver} {m} {o}: {rec['status']}, m_N = {fmt.fixed(rec.get('m_final'), 6)}"
                 f", optim={fmt.mark(rec.get('optim'), 'Y', 'N')} eps_OL={fmt.sci(rec.get('eps_ol'))}"
                 + (f" eps_refOL={fmt.sci(rec.get('eps_ref_ol'))}" if o == "max-fuel" else "")
                 + (f" ({rec['case_wall_s']:.1f} s)" if rec.get("case_wall_s") is not None else ""))

    try:
        info = executor.run(tasks, done, workers=workers, scheduler=scheduler)
    finally:
        bar.close()
    if tasks:
        progress(f"{solver}: {len(tasks)} cases solved ({info['where']}), {len(cases) - len(tasks)} reused, "
                 f"in {time.perf_counter() - t_all:.1f} s")
    return [records[c] for c in cases]


def _reusable(path: Path, fp: dict, method, objective, solver, say):
    """The stored record at `path` if it may be reused as this case's answer, else None (saying why):
    the shared rule of `compare.reuse.stored`, with the study's check of the file."""
    return reuse.stored(path, fp, say, parse=lambda p: provenance.check_case(p, method, objective, solver))
