"""Table I under J_r (beyond the paper; `python -m compare adversarial --study`): every scheme maximizes J_r
from one warm start at the GL3 J_r maximizer, judged like Table I's cases (OL, Ref OL through the scheme's
own map, near GL3), each stored as it finishes and reused by the fingerprint rule.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ocp import adversary as A
from ocp import methods as M
from ocp.transcription import TRANSCRIPTION_VERSION


from compare import fmt, solvers
from compare.judge import validate
from compare.store import executor, provenance, reuse, view
from compare.store.records import input_case
from compare.sweeps.study import case_path, run_case as study_case

JR_STUDY_START = "warm: GL3 J_r maximizer"


def guess_of(record: dict):
    return np.array(record["X"]), np.array(record["U"]), float(record["s"])


def jr_study_case(problem, method: str, ref: dict, vcfg: dict, options: dict) -> dict:
    """One scheme of the J_r study, as a worker runs it: J_r maximized from one warm start at the GL3
    maximizer `ref` (nothing is written here).

    run_case's 'answer' and 'basin' solves start from the same point, so the answer is the basin solve
    (solved once) and Optim reduces to: is this scheme's own maximizer near the GL3 one."""
    S = solvers.get("ipopt")
    start = guess_of(ref)
    solved = {}

    def solve(tr, guess=None, warm=False):
        same = guess is None or all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(guess, start))
        if not same:
            return S.solve(tr, guess, options, warm=warm)
        if id(tr) not in solved:
            solved[id(tr)] = (tr, S.solve(tr, start, options, warm=True))
        return solved[id(tr)][1]

    name = ref["objective_name"]
    rec = study_case(problem, "ipopt", solve, method, name, {name: ref}, vcfg)
    rec["start"] = JR_STUDY_START
    rec["start_objective"] = ref["objective"]
    return rec


def start_point(ref: dict) -> dict:
    """What a J_r study case starts from (and is judged against): the GL3 maximizer's point and objective."""
    return {k: ref.get(k) for k in ("objective_name", "objective", "X", "U", "s")}


def jr_study_setup(problem, method: str, ref: dict, vcfg: dict, options: dict):
    """The fingerprint a stored J_r study case must match to be reused: the problem, the
    Ipopt options, the validation settings that change stored numbers, the scheme and objective, the GL3
    maximizer it starts from, the transcription's code version."""
    name = ref["objective_name"]
    scheme = {"method": method, "objective": name, "solver": "ipopt"}
    fp = provenance.fingerprint(problem=problem.to_dict(), options=options, validation=reuse.validation_part(vcfg),
                                scheme={**scheme, "start": JR_STUDY_START}, reference=start_point(ref),
                                code={"transcription": TRANSCRIPTION_VERSION})
    return fp


def run_jr_study(problem, p: int, out: Path, ref: dict, vcfg: dict, methods, force: bool, progress=print,
                 workers: int | None = 0, scheduler: str | None = None, quiet: bool = False,
                 solve: bool = True) -> list:
    """Every scheme maximizes J_r from one warm start at the GL3 maximizer (no multi-start): stored cases
    reused by the fingerprint rule, the rest run on the executor and written here as each finishes.
    `solve=False`: only the stored cases that may be reused (a report of what is there; nothing solved)."""
    opts = solvers.get("ipopt").load_options()
    name = f"{A.PREFIX}{p}"
    if ref.get("objective_name") != name:
        raise ValueError(f"the J_r study of p = {p} needs the {name} maximizer, got {ref.get('objective_name')!r}")
    records, fps, tasks = {}, {}, []
    bar = executor.Progress(len(methods), f"J_r p={p} study", quiet=quiet, log=progress)
    for m in methods:
        path = case_path(out, "ipopt", m, name)
        fp = jr_study_setup(problem, m, ref, vcfg, opts)
        rec = None if force else reuse.stored(path, fp, lambda msg, m=m: bar.note(f"{m} {name}: {msg}"),
                                              parse=lambda f, m=m: provenance.check_case(f, m, name, "ipopt"))
        if rec is not None:
            records[m] = validate.rejudge(rec, vcfg)  # current tolerances and rules, no new solve (not written)
            bar.step(f"{m} {name}: reused {path}")
        elif solve:
            fps[m] = fp
            tasks.append(executor.Task(m, jr_study_case, (problem, m, ref, vcfg, opts), label=f"J_r study {m}"))

    def done(task, rec):
        m = task.key
        if isinstance(rec, executor.Failure):  # recorded, never reused as finished
            rec = {"method": m, "objective": name, "solver": "ipopt", "status": rec.status, "success": False,
                   "traceback": rec.traceback, "start": JR_STUDY_START, "start_objective": ref["objective"]}
        rec["fingerprint"] = fps[m]
        path = case_path(out, "ipopt", m, name)
        provenance.write_json(path, rec)
        records[m] = rec
        bar.step(f"{m} {name}: {rec['status']}, eps_OL = {rec.get('eps_ol')}, eps_RefOL = {rec.get('eps_ref_ol')}"
                 + (f" ({rec['case_wall_s']:.1f} s)" if rec.get("case_wall_s") is not None else ""))

    try:
        executor.run(tasks, done, workers=workers, scheduler=scheduler)
    finally:
        bar.close()
    return [records[m] for m in methods if m in records]


def stored_jr_cases(problem, p: int, out: Path, ref: dict, vcfg: dict, skip, progress=print) -> dict:
    """{method: record} of the J_r study cases stored in `out` for schemes other than `skip` (the run's) that
    belong to this setup (`jr_study_setup`: problem, options, validation, the GL3 maximizer they start from),
    re-judged in memory: the table shows every scheme stored, whichever run solved it (compare.store.view)."""
    opts = solvers.get("ipopt").load_options()
    name, found = f"{A.PREFIX}{p}", {}
    for path in view.files(case_path(out, "ipopt", "any", name).parent, f"*_{name}.json"):
        m = path.name[:-len(f"_{name}.json")]
        if m in skip or m not in M.ALL_IDS:
            continue
        fp = jr_study_setup(problem, m, ref, vcfg, opts)
        rec, why = view.sound(path, fp, parse=lambda f, m=m: provenance.check_case(f, m, name, "ipopt"))
        view.note_left_out(progress, "the J_r study table", path, why or "")
        if rec is not None:
            found[m] = validate.rejudge(rec, vcfg)
    return found


def _max_fuel_marks(out: Path, method: str):
    """OL and Ref OL of the stored Ipopt max-fuel case (the surrogate's Table I), if there is one."""
    rec = input_case(case_path(out, "ipopt", method, "max-fuel"), method, "max-fuel", "ipopt")
    return (None, None) if rec is None else (rec.get("ol"), rec.get("ref_ol"))


def study_markdown(records: list, p: int, results_dir: Path = Path("results")) -> str:
    out = [f"## Table I under J_r (p = {p}; beyond the paper)", "",
           "Each scheme maximizes J_r from one warm start at the GL3 J_r maximizer (single start, exact-Hessian "
           "phase only). OL: its own maximizer replayed open loop, eps_OL <= 1e-2. Ref OL: the GL3 maximizer's "
           "controls through the scheme's own map. Near GL3: the scheme's maximizer lies within the basin "
           "tolerances of the GL3 one (objective 1e-3, nodes 5e-2).", "",
           "The last column is the max-fuel OL / Ref OL of the Ipopt Table I study (results/ipopt/cases).", "",
           "| Method | status | J_r (NLP) | eps_OL | OL | eps_RefOL | Ref OL | near GL3 | max abs(‖q‖ − 1) at its nodes | max-fuel OL / Ref OL |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    same = 0
    for r in records:
        mf = _max_fuel_marks(results_dir, r["method"])
        same += mf == (bool(r.get("ol")), bool(r.get("ref_ol")))
        out.append(f"| {r.get('name', r['method'])} | {r['status']} | {fmt.num(_jr_of(r), '.6g')} "
                   f"| {fmt.num(r.get('eps_ol'), '.1e')} | {fmt.mark(r.get('ol'))} | {fmt.num(r.get('eps_ref_ol'), '.1e')} "
                   f"| {fmt.mark(r.get('ref_ol'))} | {fmt.mark(r.get('optim'))} "
                   f"| {fmt.num(r.get('solution_qnorm_drift_max'), '.1e')} | {fmt.mark(mf[0])} / {fmt.mark(mf[1])} |")
    passed = [r.get("name", r["method"]) for r in records if r.get("ol") and r.get("ref_ol")]
    out += ["", f"Pass both OL and Ref OL: {len(passed)}/{len(records)} ({', '.join(passed) or 'none'}). "
            f"Same OL and Ref OL marks as under max-fuel: {same}/{len(records)} schemes."]
    return "\n".join(out)


def _jr_of(rec):
    info = (rec.get("solution") or {}).get("transcription", {}).get("objective_info")
    f = rec.get("objective_value")
    return None if f is None or info is None else A.jr_from_objective(f, info)
