"""Best-known minimizers (paper Sec. IV): solved with two high-fidelity transcriptions from the same
multi-start set, accepted only when both agree. Stored in `results/reference/<objective>.json`;
`ensure_references` is the one search every command uses (the stored one when sound and current, else
solved on the executor). A failed solve is never a reference: when a reference method does not succeed,
nothing is stored and the run ends with one line (`ReferenceFailed`).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ocp import methods as M
from ocp.config import ConfigError, choice, choice_list, config_path, load_toml, number
from ocp.transcription import Transcription

from compare import solvers
from compare.judge.validate import relative_gap, state_distance
from compare.store import executor, provenance


def reference_config(path: str = "study.toml") -> dict:
    file = config_path(path)
    d = load_toml(file)
    try:
        methods = choice_list(d, "reference.methods", M.ALL_IDS, min_len=2)
        return {"solver": choice(d, "reference.solver", tuple(solvers.names())), "methods": methods,
                "primary": choice(d, "reference.primary", tuple(methods)),
                "agree_objective_rtol": number(d, "reference.agree_objective_rtol", 0.0, 1.0, lo_open=True),
                "agree_state_tol": number(d, "reference.agree_state_tol", 0.0, 1.0, lo_open=True)}
    except ConfigError as exc:
        raise ConfigError(f"{file}: {exc}") from None


def reference_solve(problem, objective: str, method: str, solver_name: str, options: dict):
    """One reference method's multi-start solve (a sweep case: everything comes as arguments)."""
    tr = Transcription(problem, method, objective=objective)
    return solvers.get(solver_name).solve(tr, options=options)


def assemble_reference(objective: str, sols: dict, solver_name: str, cfg: dict | None = None) -> dict:
    """The reference record from each reference method's answer: agreement checked, the primary's stored."""
    cfg = cfg or reference_config()
    a, b = (sols[m] for m in cfg["methods"][:2])
    gap = relative_gap(a.objective, b.objective)
    dist = state_distance(a.X, a.U, b.X, b.U)
    agreed = bool(a.success and b.success and gap <= cfg["agree_objective_rtol"] and dist <= cfg["agree_state_tol"])
    prim = sols[cfg["primary"]]
    return {
        "objective_name": objective, "objective": prim.objective, "m_final": prim.m_final,
        "t_final": prim.t_final, "X": prim.X.tolist(), "U": prim.U.tolist(), "s": prim.s,
        "method": prim.method, "solver": solver_name, "agreed": agreed,
        "agreement": {"objective_rgap": float(gap), "state_distance": float(dist),
                      "objective_rtol": cfg["agree_objective_rtol"], "state_tol": cfg["agree_state_tol"]},
        "found_by": {m: {"status": s.status, "objective": s.objective, "m_final": s.m_final,
                         "t_final": s.t_final, "guess": s.guess, "starts": s.stats.get("starts")}
                     for m, s in sols.items()},
        "solutions": {m: s.to_dict() for m, s in sols.items()},
    }


def reference_path(out: Path, objective: str) -> Path:
    return Path(out) / "reference" / f"{objective}.json"


def load_reference(out: Path, objective: str) -> dict | None:
    """The stored reference of `objective` under `out`, checked (finite arrays of the right shapes, the
    objective its name says); None when there is none. A bad file is named (ValueError), not used: the
    commands that only read references leave it in place for `python -m compare reference` to replace."""
    p = reference_path(out, objective)
    if not os.path.lexists(p):
        return None
    try:
        rec = provenance.check_reference(p, objective)
        failed = failed_methods(rec)
        if failed:
            raise provenance.BadFile("a failed solve is no reference: "
                                     + ", ".join(f"{m} {s}" for m, s in failed.items()))
        return rec
    except provenance.BadFile as exc:
        raise ValueError(f"stored reference {p} is not usable ({exc}); run `python -m compare reference` "
                         f"to compute it again") from None


def save_reference(out: Path, record: dict) -> Path:
    return provenance.write_json(reference_path(out, record["objective_name"]), record)


def reference_arrays(record: dict) -> dict:
    return {"X": np.array(record["X"]), "U": np.array(record["U"]), "s": float(record["s"]),
            "objective": float(record["objective"])}


class ReferenceFailed(ValueError):
    """The reference solves of an objective did not succeed: no best-known minimizer, so nothing to judge a
    case by. A ValueError, so the CLI's error boundary ends the run with this one line and exit 2, as for a
    refused input: every value was in range, but the problem they make has no answer the tool can trust
    (exit 1 is a finished run with a negative verdict, such as reference methods that converge and disagree)."""


def failed_methods(rec: dict) -> dict:
    """{method: status} of the reference methods whose solve did not succeed: a failed solve is never a
    best-known minimizer, whatever its m_N (a record written before this rule may hold one)."""
    sols = rec.get("solutions") if isinstance(rec.get("solutions"), dict) else {}
    return {m: str((s or {}).get("status") if isinstance(s, dict) else s)
            for m, s in sols.items() if not (isinstance(s, dict) and s.get("success") is True)}


def sound_reference(problem, out, obj, fp, opts) -> tuple[dict | None, str | None]:
    """(the stored reference for `obj`, None) if it is sound, solved by every method and computed for this
    problem and these options; else (None, why), why starting with "bad" for a file to set aside. Reads only."""
    path = reference_path(out, obj)
    if not os.path.lexists(path):  # a FIFO or a folder in its place is a bad file, named and set aside
        return None, None
    try:
        rec = provenance.check_reference(path, obj, problem)
    except provenance.BadFile as exc:
        return None, f"bad: {exc}"
    failed = failed_methods(rec)
    if failed:
        return None, f"bad: a failed solve is no reference ({', '.join(f'{m}: {s}' for m, s in failed.items())})"
    if rec.get("fingerprint") is None:
        return None, "stale (no fingerprint: written before fingerprints existed)"
    diff = provenance.changed(rec["fingerprint"], fp)
    return (None, f"stale ({', '.join(diff)} changed)") if diff else (rec, None)


def stored_reference(problem, out, obj, fp, opts, progress):
    """The stored reference for `obj` if it is sound and was computed for this problem and these options (a
    bad one is set aside, so that no command that only reads references uses it)."""
    rec, why = sound_reference(problem, out, obj, fp, opts)
    path = reference_path(out, obj)
    if why is not None and why.startswith("bad"):
        aside = provenance.set_aside(path)
        progress(f"bad stored reference {path} ({why[len('bad: '):]}); set aside as {aside.name}, recomputing")
    elif why is not None:
        progress(f"stored reference {path} is {why}; recomputing")
    return rec


def current_references(problem, solver_name, out, objectives, options=None) -> dict:
    """{objective: reference} of those of `objectives` whose stored reference is sound and current; nothing
    solved, nothing set aside: what a table made from stored cases shows beside the run's own references."""
    cfg = reference_config()
    opts = options if options is not None else solvers.get(solver_name).load_options()
    found = {o: sound_reference(problem, out, o, provenance.fingerprint(**provenance.reference_parts(
        problem, opts, cfg, o)), opts)[0] for o in objectives}
    return {o: r for o, r in found.items() if r is not None}


def failure_line(problem, failed: dict) -> str:
    """One line on the objectives whose reference solves did not all succeed ({objective: {method:
    Solution}}): what each solve ended with, and that nothing was stored."""
    ends = "; ".join(f"{obj}: " + ", ".join(f"{m} {str(s.status)[:160]}" for m, s in sols.items())
                     for obj, sols in failed.items())
    return (f"no best-known {' or '.join(failed)} minimizer for the {problem.nodes}-node problem, the reference "
            f"solves did not succeed ({ends}); nothing stored as best-known: a problem without one has no answer "
            f"to judge cases by (check the values of rocket.toml, or the reference solver's options)")


def disagreement(objective: str, rec: dict, cfg: dict) -> str:
    """One line on a reference whose two methods did not agree: how far apart they ended, against what."""
    a = rec["agreement"]
    return (f"note: the {objective} reference methods {' and '.join(cfg['methods'][:2])} disagree: objective "
            f"gap {a['objective_rgap']:.1e} (allowed {a['objective_rtol']:g}), node distance "
            f"{a['state_distance']:.1e} (allowed {a['state_tol']:g}); stored with agreed = false, and the tables "
            f"say so")


def ensure_references(problem, solver_name, out, objectives, force=False, progress=print, options=None,
                      workers: int | None = 0, scheduler: str | None = None) -> dict:
    """The best-known minimizer of each objective: the stored one when sound and current, else solved by
    each reference method (one sweep case a method and objective, on the executor) and stored.

    A disagreement of the two methods is said once, when the reference is solved; a stored reference records
    it (`agreed`, `agreement`) and every table made from it reports it, so a rerun that reuses it is quiet."""
    refs, fps, tasks = {}, {}, []
    cfg = reference_config()
    opts = options if options is not None else solvers.get(solver_name).load_options()
    for obj in objectives:
        fps[obj] = provenance.fingerprint(**provenance.reference_parts(problem, opts, cfg, obj))
        rec = None if force else stored_reference(problem, out, obj, fps[obj], opts, progress)
        if rec is None:
            progress(f"best-known {obj} minimizer: solving with {', '.join(cfg['methods'])} ...")
            tasks += [executor.Task((obj, m), reference_solve, (problem, obj, m, solver_name, opts),
                                    label=f"reference {obj} {m}") for m in cfg["methods"]]
        else:
            refs[obj] = rec
    sols: dict = {}
    failed: dict = {}

    def done(task, sol):
        obj, m = task.key
        if isinstance(sol, executor.Failure):  # a solve that raised is a failed solve too, said the same way
            progress(f"  reference {obj} {m}: {sol.status[:200]}")
        else:
            progress(f"  reference {obj} {m}: {sol.status}, m_N = {sol.m_final:.7f}, t_f = {sol.t_final:.4f} "
                     f"({sol.stats.get('multistart_wall_s', sol.stats.get('wall_s', 0.0)):.1f} s)")
        sols.setdefault(obj, {})[m] = sol
        if len(sols[obj]) == len(cfg["methods"]) and not all(getattr(s, "success", False) is True
                                                            for s in sols[obj].values()):
            failed[obj] = sols[obj]  # said once, after the other objective's solves
        elif len(sols[obj]) == len(cfg["methods"]):  # both methods in: judge, store
            rec = assemble_reference(obj, sols[obj], solver_name, cfg)
            rec["fingerprint"] = fps[obj]
            rec["problem"] = problem.to_dict()
            path = save_reference(out, rec)
            progress(f"  stored {path} (agreed: {rec['agreed']})")
            refs[obj] = rec
            if not rec["agreed"]:
                progress(disagreement(obj, rec, cfg))

    executor.run(tasks, done, workers=workers, scheduler=scheduler)
    if failed:
        raise ReferenceFailed(failure_line(problem, failed))
    return {obj: refs[obj] for obj in objectives}
