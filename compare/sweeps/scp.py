"""`python -m compare scp`: the SCP variants side by side on the same transcriptions and starts.

Per recipe (the SCvx solvers of the registry, scvx/recipes.py) x scheme x objective, every start of the study's
multi-start set is solved with an iteration cap (default 300, the bar a variant must clear); the table
gives converged starts out of the set, median iterations and wall time over the starts, the best
converged objective, and whether that answer is the same point as Ipopt's stored answer for the case
(`results/ipopt/cases/<method>_<objective>.json`, the study's same-point rule). One file per case in
`<out>/scvx/variants/cases/`, written as it finishes and reused unless --force; the table is rebuilt from
every case present.
"""
from __future__ import annotations

import hashlib
import statistics
import time
from pathlib import Path

import numpy as np

from ocp import methods as M
from ocp.problem import starting_set
from ocp.solution import versions
from ocp.transcription import TRANSCRIPTION_VERSION, Transcription

from compare import solvers
from compare.judge import kkt
from compare.judge.validate import load_validation, relative_gap, same_point, state_distance
from compare.store import executor, provenance, reuse, view
from compare.store.provenance import is_failed, write_text
from compare.store.records import check_variants

COMMAND = "scp"
HELP = ("the SCP recipes (scvx: the default, scvx-aa: with Anderson acceleration, scvx-fo: first-order SCvx, "
        "ptr) side by side: converged starts, iterations, time, same point as Ipopt")
# Every SCvx recipe of the solver registry (scvx/recipes.py), under its registry name.
VARIANTS = ("scvx-fo", "ptr", "scvx", "scvx-aa")


def variant_options(variant: str, max_iter: int):
    """The SCvx options of a table variant at an iteration cap (validated once for the whole case)."""
    return solvers.get(variant).load_options(max_iter=max_iter)


def case_file(out: Path, variant: str, method: str, objective: str) -> Path:
    return Path(out) / "scvx" / "variants" / "cases" / f"{variant}_{method}_{objective}.json"


def case_setup(problem, variant, method, objective, max_iter, options=None):
    """The fingerprint a stored variants case must match to be reused. The Ipopt comparison
    columns are not part of it: the SCP starts do not depend on Ipopt's answer, so a reused case keeps its
    starts and only its comparison columns are judged again, against the Ipopt case stored now
    (`rejudge_against_ipopt`). options: the variant's, validated by the caller (None: loaded here)."""
    o = options if options is not None else variant_options(variant, max_iter)
    scheme = {"variant": variant, "method": method, "objective": objective, "max_iter": max_iter}
    fp = provenance.fingerprint(problem=problem.to_dict(), options=o, scheme=scheme,
                                code={"transcription": TRANSCRIPTION_VERSION})
    return fp


def run_case(problem, variant, method, objective, max_iter, out, vcfg) -> dict:
    """One variants case judged against the Ipopt case stored under `out`."""
    rec = solve_case(problem, variant, method, objective, max_iter)
    rec.update(_against_ipopt(out, rec, vcfg))
    return kkt_columns(rec, problem, vcfg)[0]


def solve_case(problem, variant, method, objective, max_iter, options=None) -> dict:
    """Every start of the multi-start set under one variant (a sweep case: no file is read or written);
    every start solves with the same validated options."""
    S = solvers.get(variant)
    o = options if options is not None else variant_options(variant, max_iter)
    tr = Transcription(problem, method, objective=objective)
    runs = []
    for label, g in starting_set(problem, list(o.multistart_s), list(o.multistart_lateral)):
        sol = S.solve(tr, g, o)
        runs.append({"guess": label, "status": sol.status, "success": sol.success,
                     "iterations": sol.stats["iterations"], "solves": sol.stats["solves"], "wall_s": sol.stats["wall_s"],
                     **({"solves_by_kind": sol.stats["solves_by_kind"], "conic_solver": sol.stats["conic_solver"]}
                        if "solves_by_kind" in sol.stats else {}),
                     **({"polished": sol.stats["polished"], "polish_s": sol.stats["polish_s"]} if "polished" in sol.stats else {}),
                     "objective": sol.objective, "s": float(sol.s), "X": sol.X.tolist(), "U": sol.U.tolist()})
    ok = [r for r in runs if r["success"]]
    best = min(ok, key=lambda r: r["objective"]) if ok else None
    rec = {"variant": variant, "method": method, "objective": objective, "max_iter": max_iter,
           "starts": len(runs), "converged": len(ok),
           "median_iterations": statistics.median(r["iterations"] for r in runs),
           "median_wall_s": statistics.median(r["wall_s"] for r in runs),
           "median_iterations_converged": statistics.median(r["iterations"] for r in ok) if ok else None,
           "best_objective": best["objective"] if best else None,
           "runs": [{k: v for k, v in r.items() if k not in ("X", "U", "s")} for r in runs],
           "best_X": best["X"] if best else None, "best_U": best["U"] if best else None,
           "best_s": best["s"] if best else None,
           "options": o.to_dict(), "problem": problem.to_dict(), "versions": versions()}
    if best is not None:  # in the worker: the check is one more solve of this case
        rec.update(kkt.measure(tr, best["X"], best["U"], best["s"], best["objective"]))
        rec["kkt_fingerprint"] = kkt.fingerprint(problem, method, objective, best["X"], best["U"], best["s"])
    return rec


IPOPT_COLUMNS = ("same_as_ipopt", "ipopt_objective", "objective_gap_to_ipopt", "node_distance_to_ipopt",
                 "ipopt_case")


def _against_ipopt(out, rec, vcfg) -> dict:
    """The comparison columns of a variants record against Ipopt's stored case of the same scheme and
    objective, with `ipopt_case` = the sha256 of that file's content (None: no usable Ipopt case). An Ipopt
    case that is unreadable, failed, for another problem or of another scheme is not compared against."""
    path = Path(out) / "ipopt" / "cases" / f"{rec['method']}_{rec['objective']}.json"
    none = {"same_as_ipopt": None, "ipopt_objective": None, "objective_gap_to_ipopt": None,
            "node_distance_to_ipopt": None, "ipopt_case": None}
    if not path.is_file():
        return none
    try:
        ip = provenance.check_case(path, rec["method"], rec["objective"], "ipopt")
    except (OSError, provenance.BadFile):
        return none
    if rec.get("problem") is not None and provenance.canonical(ip.get("problem")) != provenance.canonical(rec["problem"]):
        return none  # solved for another problem: not the same question
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if is_failed(ip) or not ip.get("success"):
        return {**none, "ipopt_objective": ip.get("objective_value"), "ipopt_case": digest}
    if rec["best_X"] is None:  # no converged start: nothing to compare
        return {**none, "ipopt_case": digest}
    sol = ip["solution"]
    X, U = np.array(sol["X"], float), np.array(sol["U"], float)
    bX, bU = np.array(rec["best_X"], float), np.array(rec["best_U"], float)
    if X.shape != bX.shape or U.shape != bU.shape:
        return {**none, "ipopt_objective": ip.get("objective_value"), "ipopt_case": digest}
    dist = state_distance(bX, bU, X, U)
    gap = relative_gap(rec["best_objective"], ip["objective_value"])
    return {"same_as_ipopt": same_point(gap, dist, vcfg), "ipopt_objective": ip["objective_value"],
            "objective_gap_to_ipopt": gap, "node_distance_to_ipopt": dist, "ipopt_case": digest}


def rejudge_against_ipopt(out, rec: dict, vcfg: dict) -> tuple[dict, bool]:
    """A stored variants record with its Ipopt columns judged again against the Ipopt case stored now and
    the current same-point tolerances; (record, whether anything changed)."""
    cols = _against_ipopt(out, rec, vcfg)
    if all(rec.get(k) == cols[k] for k in IPOPT_COLUMNS):
        return rec, False
    return {**rec, **cols}, True


KKT_COLUMNS = (*kkt.NUMBERS, "kkt_within", "kkt_reason", "kkt_fingerprint")


def kkt_columns(rec: dict, problem, vcfg: dict) -> tuple[dict, bool]:
    """A variants record with the KKT check of its best answer (compare.kkt): measured once and stored with
    its fingerprint, so a record that has it is only marked again under the current kkt_node_tol. A record
    stored without the answer's t_f gets it from its nodes first (`best_s_recovered`, with the dynamics
    defect reached); when no s makes the nodes satisfy the dynamics, the columns stay None with the reason.
    (record, whether anything changed)."""
    cols, extra = dict.fromkeys(KKT_COLUMNS), {}
    if rec.get("best_X") is None:
        cols["kkt_reason"] = "no converged start"
        return _with_columns(rec, cols, extra, vcfg)
    X, U = np.array(rec["best_X"], float), np.array(rec["best_U"], float)
    tr = None
    if rec.get("best_s") is None:  # a record from before best_s was kept
        tr = Transcription(problem, rec["method"], objective=rec["objective"])
        s, _, defect = kkt.recover_s(tr, X, U)
        extra = {"best_s": s, "best_s_recovered": True, "best_s_defect": defect}
    s = extra.get("best_s", rec.get("best_s"))
    defect = extra.get("best_s_defect", rec.get("best_s_defect"))
    if defect is not None and defect > kkt.RECOVERY_DEFECT_TOL:
        cols["kkt_reason"] = (f"t_f not recoverable from the stored nodes: dynamics defect {defect:.1e} "
                              f"> {kkt.RECOVERY_DEFECT_TOL:g}")
        return _with_columns(rec, cols, extra, vcfg)
    fp = kkt.fingerprint(problem, rec["method"], rec["objective"], rec["best_X"], rec["best_U"], s)
    if rec.get("kkt_fingerprint") == fp:  # measured for this very answer and Ipopt setup: no solve
        cols.update({k: rec.get(k) for k in kkt.NUMBERS})
    else:
        tr = tr or Transcription(problem, rec["method"], objective=rec["objective"])
        cols.update(kkt.measure(tr, X, U, s, rec["best_objective"]))
    cols["kkt_fingerprint"] = fp
    return _with_columns(rec, cols, extra, vcfg)


def _with_columns(rec, cols, extra, vcfg) -> tuple[dict, bool]:
    cols["kkt_within"] = kkt.within(cols, vcfg["kkt_node_tol"])
    if not extra and all(k in rec and rec[k] == cols[k] for k in KKT_COLUMNS):
        return rec, False
    return {**rec, **extra, **cols}, True


def _kkt_note(rec: dict) -> str:
    if rec["kkt_reason"] is not None:
        return f"not checked: {rec['kkt_reason']}"
    note = f"{rec['kkt_status']}, node distance {rec['kkt_node_distance']}"
    if rec.get("best_s_recovered"):
        note += f" (t_f = {rec['best_s']:.9g} recovered from the nodes, dynamics defect {rec['best_s_defect']:.1e})"
    return note


def _kkt_cell(r: dict) -> tuple[str, str]:
    d = r.get("kkt_node_distance")
    if d is None:
        return "-", "-"
    return f"{d:.1e}", "✓" if r.get("kkt_within") else "×"


def _polished_cell(r: dict) -> str:
    """Starts the polish certified, of the starts; '-' for a variant without it (older records)."""
    if not any("polished" in x for x in r["runs"]):
        return "-"
    return f"{sum(1 for x in r['runs'] if x.get('polished'))}/{r['starts']}"


def markdown(records: list, max_iter: int, kkt_tol: float) -> str:
    out = ["# SCP variants side by side", "",
           f"Every start of the study's multi-start set, at most {max_iter} iterations each. Median iterations "
           "and wall time are over all starts (a start that did not converge counts with its cap); 'best' is "
           "the lowest converged objective; 'same as Ipopt' applies the study's same-point rule to that answer "
           "and Ipopt's stored answer of the case. 'Dist. to own KKT point' is the node distance from that "
           "answer to the KKT point Ipopt reaches warm-started from it on the same transcription (the study's "
           f"basin solve); ✓ when at most {kkt_tol:g} ([validation] kkt_node_tol). 'Polished' counts the "
           "starts whose answer the Newton polish certified a strict local minimizer (the recipes with "
           "[polish] method = \"newton\"; scvx/polish.py).", "",
           "| variant | method | objective | converged | polished | median iterations | median wall s | best objective "
           f"| Ipopt objective | node dist. to Ipopt | same as Ipopt | dist. to own KKT point | within {kkt_tol:g} |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    order = {v: i for i, v in enumerate(VARIANTS)}
    for r in sorted(records, key=lambda r: (r["objective"], M.ALL_IDS.index(r["method"]), order.get(r["variant"], 9))):
        best = "-" if r["best_objective"] is None else f"{r['best_objective']:.7f}"
        ipo = "-" if r.get("ipopt_objective") is None else f"{r['ipopt_objective']:.7f}"
        dist = "-" if r.get("node_distance_to_ipopt") is None else f"{r['node_distance_to_ipopt']:.1e}"
        same = "-" if r.get("same_as_ipopt") is None else ("✓" if r["same_as_ipopt"] else "×")
        kdist, kin = _kkt_cell(r)
        out.append(f"| {r['variant']} | {r['method']} | {r['objective']} | {r['converged']}/{r['starts']} "
                   f"| {_polished_cell(r)} | {r['median_iterations']:g} | {r['median_wall_s']:.2f} | {best} | {ipo} | {dist} | {same} "
                   f"| {kdist} | {kin} |")
    out += ["", "Totals per variant (all cases present; 'at own KKT point': of the cases with a converged answer):", "",
            f"| variant | converged starts | cases same as Ipopt | at own KKT point (≤ {kkt_tol:g}) | summed wall s "
            "| conic solves |",
            "|---|---|---|---|---|---|"]
    for v in VARIANTS:
        rs = [r for r in records if r["variant"] == v]
        if not rs:
            continue
        conv = sum(r["converged"] for r in rs)
        total = sum(r["starts"] for r in rs)
        same = sum(1 for r in rs if r.get("same_as_ipopt"))
        wall = sum(x["wall_s"] for r in rs for x in r["runs"])
        answered = sum(1 for r in rs if r["best_objective"] is not None)
        at_kkt = sum(1 for r in rs if r.get("kkt_within"))
        counted = [x["solves"] for r in rs for x in r["runs"] if "solves" in x]
        solves = f"{sum(counted):,}" if len(counted) == sum(len(r["runs"]) for r in rs) else "-"  # older records: not counted
        out.append(f"| {v} | {conv}/{total} | {same}/{len(rs)} | {at_kkt}/{answered} | {wall:.0f} | {solves} |")
    return "\n".join(out)


def _table_records(out, problem, max_iter: int, vcfg: dict, options=None) -> list:
    """Every sound variants case in the folder for this setup (whichever run made it: `case_setup`, the
    problem, the cap and the variant's current options), its Ipopt columns judged against the Ipopt case
    stored now; unreadable or failed files are left out, named. `options`: the variants' validated options
    (others are loaded here)."""
    records, options = [], dict(options or {})
    for path in view.files(Path(out) / "scvx" / "variants" / "cases"):
        try:
            rec = provenance.read_record(path)
        except (OSError, provenance.BadFile) as exc:
            print(f"left out of the table: {path} ({exc})")
            continue
        if is_failed(rec) or rec.get("max_iter") != max_iter:
            continue
        if rec.get("variant") not in VARIANTS:
            print(f"left out of the table: {path} (variant {str(rec.get('variant'))[:40]!r} is not a recipe: "
                  f"{', '.join(VARIANTS)})")
            continue
        missing = [k for k in ("variant", "method", "objective", "converged", "starts", "median_iterations",
                               "median_wall_s", "best_objective", "runs", "best_X", "best_U") if k not in rec]
        if missing:
            print(f"left out of the table: {path} (missing keys {', '.join(missing)})")
            continue
        if rec["variant"] not in options:  # the variant's options now: a case solved under others is stale
            options[rec["variant"]] = variant_options(rec["variant"], max_iter)
        fp = case_setup(problem, rec["variant"], rec["method"], rec["objective"], max_iter,
                                options[rec["variant"]])
        named = path.stem.split("_")  # <variant>_<method>_<objective>: what the file claims to hold
        rec, why = view.sound(path, fp, parse=lambda f, r=rec, n=named: check_variants(
            f, *(n if len(n) == 3 else (r["variant"], r["method"], r["objective"]))))
        view.note_left_out(print, "the table", path, why or "")
        if rec is None:
            continue
        rec, changed = rejudge_against_ipopt(out, rec, vcfg)
        rec, checked = kkt_columns(rec, problem, vcfg)
        if checked:
            print(f"{path.name}: own KKT point {_kkt_note(rec)}")
        if changed or checked:
            provenance.write_json(path, rec)
        records.append(rec)
    return records


def add_arguments(p, csv) -> None:
    p.add_argument("--variants", type=csv("variant", VARIANTS), default=list(VARIANTS))
    p.add_argument("--methods", type=csv("method", M.ALL_IDS), default=["rk4", "rk6", "gl2", "gl3"])
    p.add_argument("--objectives", type=csv("objective", ("min-fuel", "max-fuel")), default=["min-fuel", "max-fuel"])
    p.add_argument("--max-iter", type=int, default=300, help="iteration cap per start (default 300)")
    p.add_argument("--out", type=Path, default=Path("results"))
    p.add_argument("--force", action="store_true")
    executor.add_arguments(p)


def check_max_iter(max_iter: int) -> None:
    if not 1 <= max_iter <= 100000:
        raise ValueError("--max-iter must be in [1, 100000]")


def run(args, problem) -> int:
    check_max_iter(args.max_iter)
    # each variant's options validated once for the whole command (by the CLI's pre-check when it ran)
    checked = getattr(args, "solver_options", None) or {}
    opts = {v: checked.get(v) or variant_options(v, args.max_iter) for v in args.variants}
    vcfg = load_validation()
    t0 = time.perf_counter()
    ex = executor.from_args(args)
    cases = [(v, m, o) for o in args.objectives for m in args.methods for v in args.variants]
    bar = executor.Progress(len(cases), "scp", quiet=ex["quiet"])
    tasks, fps = [], {}
    for v, m, o in cases:
        path = case_file(args.out, v, m, o)
        fp = case_setup(problem, v, m, o, args.max_iter, opts[v])
        stored = None if args.force else reuse.stored(path, fp, bar.note,
                                                      parse=lambda f, v=v, m=m, o=o: check_variants(f, v, m, o))
        if stored is not None:
            rec, changed = rejudge_against_ipopt(args.out, stored, vcfg)
            if changed:  # Ipopt's case (or the same-point tolerances) changed since: only the columns move
                provenance.write_json(path, rec)
                bar.step(f"{v} {m} {o}: reused {path}; 'same as Ipopt' judged again against the current "
                         f"Ipopt case: {stored.get('same_as_ipopt')} -> {rec['same_as_ipopt']}")
            else:
                bar.step(f"{v} {m} {o}: reused {path}")
            continue
        fps[(v, m, o)] = fp
        tasks.append(executor.Task((v, m, o), solve_case, (problem, v, m, o, args.max_iter, opts[v]), label=f"{v} {m} {o}"))

    def done(task, rec):
        v, m, o = task.key
        if isinstance(rec, executor.Failure):
            rec = {"variant": v, "method": m, "objective": o, "max_iter": args.max_iter, "status": rec.status,
                   "traceback": rec.traceback}
            bar.step(f"{v} {m} {o}: {rec['status'][:120]}")
        else:
            rec.update(_against_ipopt(args.out, rec, vcfg))  # in the driver: the Ipopt cases live here
            rec, _ = kkt_columns(rec, problem, vcfg)  # measured in the worker: only marked here
            bar.step(f"{v} {m} {o}: {rec['converged']}/{rec['starts']} converged, median "
                     f"{rec['median_iterations']:g} iterations, same as Ipopt {rec['same_as_ipopt']}")
        rec["fingerprint"] = fps[task.key]
        rec["executor"] = executor.describe(ex["workers"], ex["scheduler"])  # wall times beside other cases
        provenance.write_json(case_file(args.out, v, m, o), rec)

    try:
        executor.run(tasks, done, workers=ex["workers"], scheduler=ex["scheduler"])
    finally:
        bar.close()
    records = _table_records(args.out, problem, args.max_iter, vcfg, opts)
    md = markdown(records, args.max_iter, vcfg["kkt_node_tol"])
    base = Path(args.out) / "scvx" / "variants"
    provenance.write_json(base.parent / "variants.json", {"max_iter": args.max_iter, "versions": versions(),
                                                "records": [{k: v for k, v in r.items() if k not in ("best_X", "best_U", "options", "problem")}
                                                            for r in records]})
    write_text(base.parent / "variants.md", md + "\n")
    print(md)
    print(f"wrote {base.parent / 'variants.md'} and variants.json ({time.perf_counter() - t0:.0f} s)")
    return 0


# the CLI's pre-check (compare/cli.py): this command's own configs, validated before any solve; the solvers it uses
def check_configs(args) -> set:
    load_validation()
    check_max_iter(args.max_iter)
    args._overrides = {v: {"max_iter": args.max_iter} for v in args.variants}
    return set(args.variants)
