"""`python -m compare recommend`: the cheapest scheme that passes the stress test at N nodes, from the
stored sweeps only (no solving), with the evidence and the runner-up.

Sources, each number shown with the file it comes from:
- marks and eps at N: `results/mesh/mesh.json` (the mesh sweep) when it has N, else the Table I study
  `results/<solver>/table1.json` when N is its node count;
- the dispersion pass rate: `results/dispersion/dispersion.json` when its problem has N nodes;
- the closed loop: `results/closedloop/closedloop.json` when its problem has N nodes and rows of the solver:
  whether the nominal closed loop lands at the configured re-planning period, and the disturbed campaign's
  pass rate there (a criterion only when configs/recommend.toml asks for one);
- the warm-solve time: mesh.json's `warm_solve_s` (re-solves warm from each case's own answer) when it has
  N, else the dispersion's warm solves from the nominal answer (the solver's calls alone, per sample).
What "passes" means is in `configs/recommend.toml` (validated before anything is read).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from ocp import methods as M
from ocp.config import check_keys, flag, in_file, load_checked, number

from compare import fmt, solvers
from compare.judge.validate import CONVERGED_STATUSES
from compare.store.provenance import read_json, write_text
from compare.store.read import BadFile
from compare.store.schema import fields

COMMAND = "recommend"
HELP = "the cheapest scheme that passes the stress test at N nodes, from the stored sweeps (no solving)"
OBJECTIVES = ("min-fuel", "max-fuel")
KEYS = ("stress.min_pass_ci_low", "closedloop.period", "closedloop.nominal_must_land",
        "closedloop.min_pass_ci_low")


class MissingSweep(ValueError):
    """A sweep the recommendation needs is not stored: one line naming the command that makes it."""


def load_config(path: str = "recommend.toml") -> dict:
    return load_checked(path, _config)


def _config(d: dict) -> dict:
    check_keys(d, KEYS, "recommend.toml")
    return {"min_pass_ci_low": number(d, "stress.min_pass_ci_low", 0.0, 1.0),
            "cl_period": number(d, "closedloop.period", 0.05, 20.0),
            "cl_nominal_must_land": flag(d, "closedloop.nominal_must_land"),
            "cl_min_pass_ci_low": number(d, "closedloop.min_pass_ci_low", 0.0, 1.0)}


# --- reading the stored sweeps -------------------------------------------------------------------------
# What the recommendation reads of each summary (compare.store.schema's field kinds; "!" = must be there).
# A summary of another shape is refused in one line naming the file and the key: read past, it ended in a
# traceback, and one read as absent (a null dispersion.json) silently changed the answer.
CELL = {"status": "str", "success": "bool", "ol": "bool", "eps_ol": "num", "ref_ol": "bool",
        "eps_ref_ol": "num", "optim": "bool"}
ROWS = {"mesh": {"nodes": "int!", "method": "str!", "solver": "str", "min_fuel": "obj", "max_fuel": "obj",
                 "warm_solve_s": "obj"},
        "table1": {"id": "str!", "min_fuel": "obj", "max_fuel": "obj"},
        "dispersion": {"method": "str!", "solver": "str!", "objective": "str!", "samples": "int!",
                       "passed_ol": "int!", "converged": "int!", "pass_rate": "num!", "pass_ci95": "list!",
                       "median_solve_s": "num", "min_solve_s": "num", "max_solve_s": "num",
                       "median_iterations": "num"}}
TIMING = {"median": "num", "min": "num", "max": "num", "repeats": "int", "iterations": "int"}
# closedloop.json: its "nominal" and "campaign" lists of (solver, method, period) rows
CLOSEDLOOP_ROW = {"solver": "str!", "method": "str!", "period": "num!", "episodes": "int!", "landed": "int!",
                  "passed": "int!", "pass_ci95": "list!", "median_position_error": "num"}
REMAKE = {"mesh": "python -m compare mesh", "table1": "python -m compare --solver {solver}",
          "dispersion": "python -m compare dispersion", "closedloop": "python -m compare closedloop"}


def _load(path: Path, kind: str, solver: str = "ipopt"):
    """A stored summary, None when there is none; one whose shape recommend cannot read is a ValueError
    naming the file, the key and the command that writes it again."""
    if not Path(path).is_file():
        return None
    data = read_json(path)
    try:
        check_summary(data, kind)
    except BadFile as exc:
        raise ValueError(f"{path}: {exc}; `{REMAKE[kind].format(solver=solver)}` writes it again") from None
    return data


def check_summary(data, kind: str) -> None:
    """BadFile unless `data` is a summary of `kind` with the fields recommend reads, of their types."""
    if kind == "closedloop":
        return check_closedloop(data)
    if not isinstance(data, dict):
        raise BadFile(f"not a summary (a JSON object with 'rows'); it holds {_kind(data)}")
    fields(data, {"meta": "obj", "rows": "list!"})
    problem = (data.get("meta") or {}).get("problem")
    if problem is not None:
        if not isinstance(problem, dict):
            raise BadFile("'meta.problem' is not a JSON object")
        fields(problem, {"nodes": "int"}, "meta.problem.")
    for i, row in enumerate(data["rows"]):
        where = f"rows[{i}]"
        if not isinstance(row, dict):
            raise BadFile(f"'{where}' is not a JSON object (it holds {_kind(row)})")
        fields(row, ROWS[kind], f"{where}.")
        for o in OBJECTIVES:
            key = o.replace("-", "_")
            if isinstance(row.get(key), dict):
                fields(row[key], CELL, f"{where}.{key}.")
            timing = (row.get("warm_solve_s") or {}).get(o)
            if timing is not None:
                if not isinstance(timing, dict):
                    raise BadFile(f"'{where}.warm_solve_s.{o}' is not a JSON object")
                fields(timing, TIMING, f"{where}.warm_solve_s.{o}.")
        ci = row.get("pass_ci95")
        if kind == "dispersion" and not (len(ci) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in ci)):
            raise BadFile(f"'{where}.pass_ci95' is not a [low, high] pair of finite numbers")


def check_closedloop(data) -> None:
    """BadFile unless `data` is a closedloop.json with the fields recommend reads."""
    if not isinstance(data, dict):
        raise BadFile(f"not a closed-loop summary (a JSON object with 'nominal' and 'campaign'); it holds {_kind(data)}")
    fields(data, {"meta": "obj", "nominal": "list", "campaign": "list"})
    for part in ("nominal", "campaign"):
        for i, row in enumerate(data.get(part) or []):
            if not isinstance(row, dict):
                raise BadFile(f"'{part}[{i}]' is not a JSON object (it holds {_kind(row)})")
            fields(row, CLOSEDLOOP_ROW, f"{part}[{i}].")


def _kind(value) -> str:
    return "null" if value is None else {dict: "an object", list: "a list", str: "a string", bool: "true or false"}.get(
        type(value), "a number")


def mesh_rows(mesh: dict | None, nodes: int, solver: str) -> list:
    if not mesh:
        return []
    return [r for r in mesh.get("rows", []) if r.get("nodes") == nodes and r.get("solver", solver) == solver]


def table1_nodes(table1: dict | None):
    return ((table1 or {}).get("meta", {}).get("problem") or {}).get("nodes")


def dispersion_rows(disp: dict | None, nodes: int, solver: str, objective: str) -> dict:
    """method -> dispersion row, when the campaign's problem has `nodes` nodes."""
    if not disp or (disp.get("meta", {}).get("problem") or {}).get("nodes") != nodes:
        return {}
    return {r["method"]: r for r in disp.get("rows", []) if r["solver"] == solver and r["objective"] == objective}


def closedloop_rows(cl: dict | None, nodes: int, solver: str, period: float) -> tuple[dict, dict]:
    """(method -> nominal row, method -> campaign row) of the solver at the period, when the closed loop's
    problem has `nodes` nodes."""
    if not cl or ((cl.get("meta") or {}).get("problem") or {}).get("nodes") != nodes:
        return {}, {}

    def pick(part):
        return {r["method"]: r for r in cl.get(part) or []
                if r["solver"] == solver and math.isclose(r["period"], period, rel_tol=1e-9)}
    return pick("nominal"), pick("campaign")


def _closedloop_evidence(nom: dict | None, camp: dict | None) -> dict | None:
    if nom is None and camp is None:
        return None
    out = {}
    if nom is not None:
        out["nominal_landed"] = nom["landed"] == nom["episodes"] and nom["episodes"] > 0
        out["nominal_position_error"] = nom.get("median_position_error")
    if camp is not None:
        out.update(episodes=camp["episodes"], passed=camp["passed"], pass_ci95=camp["pass_ci95"])
    return out


def _cell_from_table1(row: dict, objective: str) -> dict | None:
    c = row.get(objective.replace("-", "_"))
    if not c:
        return None
    return {"status": c.get("status"), "converged": bool(c.get("success")), "ol": c.get("ol"),
            "eps_ol": c.get("eps_ol"), "ref_ol": c.get("ref_ol"), "eps_ref_ol": c.get("eps_ref_ol"),
            "optim": c.get("optim")}


def _cell_from_mesh(row: dict, objective: str) -> dict | None:
    c = row.get(objective.replace("-", "_"))
    if not c:
        return None
    status = c.get("status")
    converged = c.get("success") if "success" in c else status in CONVERGED_STATUSES
    return {"status": status, "converged": bool(converged), "ol": c.get("ol"), "eps_ol": c.get("eps_ol"),
            "ref_ol": c.get("ref_ol"), "eps_ref_ol": c.get("eps_ref_ol"), "optim": c.get("optim")}


# --- the stress test -----------------------------------------------------------------------------------
def evidence(nodes: int, objective: str, solver: str, results: Path, cfg: dict) -> dict:
    """Every scheme's evidence at N: marks, dispersion, timing, the criteria it fails, and the sources.
    Raises MissingSweep when no stored sweep covers N (or its timing)."""
    results = Path(results)
    paths = {"mesh": results / "mesh" / "mesh.json", "table1": results / solver / "table1.json",
             "dispersion": results / "dispersion" / "dispersion.json",
             "closedloop": results / "closedloop" / "closedloop.json"}
    mesh, table1, disp, cl = (_load(paths[k], k, solver) for k in ("mesh", "table1", "dispersion", "closedloop"))
    notes = []
    m_rows = {r["method"]: r for r in mesh_rows(mesh, nodes, solver)}
    if m_rows:
        marks_src, timing_src = "mesh", "mesh"
        marks = {m: _cell_from_mesh(r, objective) for m, r in m_rows.items()}
    elif table1 is not None and table1_nodes(table1) == nodes:
        marks_src = "table1"
        marks = {r["id"]: _cell_from_table1(r, objective) for r in table1["rows"]}
        timing_src = "dispersion"
        notes.append(f"{paths['mesh']} has no N = {nodes} rows" if mesh else f"{paths['mesh']} not found")
    else:
        make = f"python -m compare mesh --nodes {nodes}"
        if table1 is None and nodes == 15:
            make = f"python -m compare --solver {solver}` (Table I) or `{make}"
        raise MissingSweep(f"no stored sweep at N = {nodes} for {solver}: run `{make}`")
    d_rows = dispersion_rows(disp, nodes, solver, objective)
    if timing_src == "dispersion":
        if not d_rows:
            raise MissingSweep(f"no warm-solve times at N = {nodes}: run `python -m compare dispersion` "
                               f"(or `python -m compare mesh --nodes {nodes}`)")
        notes.append(f"warm-solve times from the dispersion's warm solves ({paths['dispersion']}); "
                     f"`python -m compare mesh --nodes {nodes}` would add the mesh sweep's warm re-solves of "
                     "every scheme, and with them schemes the dispersion campaign did not run")
    disp_applies = bool(d_rows) or (disp is not None and (disp.get("meta", {}).get("problem") or {}).get("nodes") == nodes)
    if not disp_applies:
        notes.append(f"no dispersion campaign at N = {nodes}: the stress test is the nominal marks alone"
                     + ("" if disp else f" (`python -m compare dispersion` makes {paths['dispersion']})"))
    cl_nom, cl_camp = closedloop_rows(cl, nodes, solver, cfg["cl_period"])
    cl_nominal = cfg["cl_nominal_must_land"] and bool(cl_nom)
    cl_campaign = cfg["cl_min_pass_ci_low"] > 0 and bool(cl_camp)
    if not (cl_nom or cl_camp):
        notes.append(f"no closed loop of {solver} at N = {nodes}, Delta = {cfg['cl_period']:g} in {paths['closedloop']}"
                     f" (`python -m compare closedloop --nominal --solver {solver}` makes its nominal rows)")
    out = []
    for m, cell in marks.items():
        if cell is None:
            continue
        d = d_rows.get(m)
        cle = _closedloop_evidence(cl_nom.get(m), cl_camp.get(m))
        timing = _timing(m_rows.get(m), objective) if timing_src == "mesh" else _dispersion_timing(d)
        fails = []
        if not cell["converged"]:
            fails.append("not converged")
        if not cell["ol"]:
            fails.append("OL ×")
        if objective == "max-fuel" and not cell["ref_ol"]:
            fails.append("Ref OL ×")
        if disp_applies:
            if d is None:
                fails.append("not in the dispersion campaign")
            elif d["pass_ci95"][0] < cfg["min_pass_ci_low"]:
                fails.append(f"dispersion pass CI low {d['pass_ci95'][0]:.3f} < {cfg['min_pass_ci_low']:g}")
        if cl_nominal:
            if m not in cl_nom:
                fails.append("not in the nominal closed loop")
            elif not cle["nominal_landed"]:
                fails.append("nominal closed loop does not land")
        if cl_campaign:
            if m not in cl_camp:
                fails.append("not in the closed-loop campaign")
            elif cl_camp[m]["pass_ci95"][0] < cfg["cl_min_pass_ci_low"]:
                fails.append(f"closed-loop pass CI low {cl_camp[m]['pass_ci95'][0]:.3f} < {cfg['cl_min_pass_ci_low']:g}")
        if timing is None:
            fails.append("no warm-solve time")
        out.append({"method": m, "name": M.get(m).name if m in M.ALL_IDS else m, **cell,
                    "dispersion": None if d is None else {k: d[k] for k in ("samples", "passed_ol", "converged",
                                                                              "pass_rate", "pass_ci95")},
                    "closedloop": cle, "warm_solve_s": timing, "passes": not fails, "fails": fails,
                    "sources": {"marks": str(paths[marks_src]),
                                "dispersion": str(paths["dispersion"]) if d is not None else None,
                                "closedloop": str(paths["closedloop"]) if cle is not None else None,
                                "warm_solve_s": str(paths[timing_src]) if timing is not None else None}})
    return {"nodes": nodes, "objective": objective, "solver": solver, "rows": out, "notes": notes,
            "criteria": criteria_text(objective, cfg, disp_applies, cl_nominal, cl_campaign),
            "closedloop_period": cfg["cl_period"], "sources": {k: str(v) for k, v in paths.items()}}


def _timing(row: dict | None, objective: str) -> dict | None:
    t = ((row or {}).get("warm_solve_s") or {}).get(objective)
    if not t or t.get("median") is None:
        return None
    return {k: t.get(k) for k in ("median", "min", "max", "repeats", "iterations")} | {"kind": "mesh warm re-solve"}


def _dispersion_timing(d: dict | None) -> dict | None:
    if not d or d.get("median_solve_s") is None:
        return None
    return {"median": d["median_solve_s"], "min": d.get("min_solve_s"), "max": d.get("max_solve_s"),
            "repeats": d["samples"], "iterations": d.get("median_iterations"),
            "kind": "dispersion warm solve from the nominal answer"}


def criteria_text(objective: str, cfg: dict, dispersion: bool, cl_nominal: bool = False,
                  cl_campaign: bool = False) -> str:
    parts = ["converged", "OL ✓"] + (["Ref OL ✓"] if objective == "max-fuel" else [])
    if dispersion:
        parts.append(f"dispersion pass rate 95 % Wilson interval low end >= {cfg['min_pass_ci_low']:g}")
    if cl_nominal:
        parts.append(f"the nominal closed loop (Delta = {cfg['cl_period']:g}) lands")
    if cl_campaign:
        parts.append(f"closed-loop pass rate 95 % Wilson interval low end >= {cfg['cl_min_pass_ci_low']:g}")
    return ", ".join(parts)


def recommend(ev: dict, budget_ms: float | None = None) -> dict:
    """The cheapest passing scheme (median warm-solve time), the runner-up, or the closest when none passes."""
    rows = ev["rows"]
    for r in rows:
        if budget_ms is not None and r["warm_solve_s"] is not None and r["passes"] \
                and 1000 * r["warm_solve_s"]["median"] > budget_ms:
            r["over_budget"] = True
    ok = sorted((r for r in rows if r["passes"] and not r.get("over_budget")),
                key=lambda r: r["warm_solve_s"]["median"])
    res = {"recommended": ok[0] if ok else None, "runner_up": ok[1] if len(ok) > 1 else None,
           "budget_ms": budget_ms, "closest": None}
    if not ok:
        res["closest"] = min(rows, key=_distance) if rows else None
    return res


def _distance(r: dict):
    """How far a failing scheme is from passing: criteria failed, then eps_OL / ol scale, then cost."""
    eps = r.get("eps_ol")
    disp = (r.get("dispersion") or {}).get("pass_ci95", [0.0])[0]
    t = (r.get("warm_solve_s") or {}).get("median")
    return (len(r["fails"]) + (1 if r.get("over_budget") else 0), -disp, math.inf if eps is None else eps,
            math.inf if t is None else t)


# --- output --------------------------------------------------------------------------------------------
def _ms(v):
    """Seconds as milliseconds."""
    return fmt.fixed(None if fmt.missing(v) else 1000 * v, 1)


def _short_source(path: str | None, sources: dict) -> str:
    if path is None:
        return "-"
    return next((k for k, v in sources.items() if v == path), path)


def table(ev: dict, res: dict) -> str:
    ordered = sorted(ev["rows"], key=lambda r: (not r["passes"] or bool(r.get("over_budget")),
                                               (r["warm_solve_s"] or {}).get("median", math.inf)))
    head = ("| scheme | verdict | converged | OL (eps_OL) | Ref OL (eps_RefOL) | dispersion pass (95 % CI) "
            f"| closed loop, Delta = {ev['closedloop_period']:g}: nominal touchdown error; disturbed pass (95 % CI) "
            "| warm solve median / min / max [ms] | sources (marks, dispersion, closed loop, time) |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|"]
    for r in ordered:
        d = r["dispersion"]
        dtext = "-" if d is None else (f"{d['passed_ol']}/{d['samples']} = {100 * d['pass_rate']:.1f} % "
                                       f"[{100 * d['pass_ci95'][0]:.1f}, {100 * d['pass_ci95'][1]:.1f}]")
        t = r["warm_solve_s"] or {}
        verdict = ("recommended" if r is res["recommended"] else "runner-up" if r is res["runner_up"]
                   else "passes, over budget" if r.get("over_budget") else "passes" if r["passes"]
                   else "fails: " + "; ".join(r["fails"]))
        src = ", ".join(_short_source(r["sources"][k], ev["sources"])
                        for k in ("marks", "dispersion", "closedloop", "warm_solve_s"))
        maxfuel = ev["objective"] == "max-fuel"
        ref = f"{fmt.mark(r['ref_ol'])} ({fmt.sci(r['eps_ref_ol'])})" if maxfuel else "-"
        lines.append(f"| {r['name']} | {verdict} | {fmt.mark(r['converged'])} | {fmt.mark(r['ol'])} ({fmt.sci(r['eps_ol'])}) "
                     f"| {ref} | {dtext} | {_closedloop_text(r['closedloop'])} "
                     f"| {_ms(t.get('median'))} / {_ms(t.get('min'))} / {_ms(t.get('max'))} "
                     f"| {src} |")
    return "\n".join(lines)


def _closedloop_text(c: dict | None) -> str:
    if c is None:
        return "-"
    nom = (f"{fmt.mark(c['nominal_landed'])} {fmt.sci(c['nominal_position_error'])}"
           if "nominal_landed" in c else "-")
    camp = (f"{c['passed']}/{c['episodes']} [{100 * c['pass_ci95'][0]:.0f}, {100 * c['pass_ci95'][1]:.0f}] %"
            if "episodes" in c else "-")
    return f"{nom}; {camp}"


def report(ev: dict, res: dict, command: str) -> str:
    rec, run = res["recommended"], res["runner_up"]
    lines = [f"# Recommendation: {ev['objective']} at N = {ev['nodes']} ({ev['solver']})", "",
             f"Made by `{command}` from the stored sweeps (no solving).", "",
             f"Passes the stress test: {ev['criteria']}; then the cheapest by median warm-solve time"
             + (f", within a budget of {res['budget_ms']:g} ms" if res["budget_ms"] is not None else "") + ".", ""]
    if rec:
        lines.append(f"**Recommended: {rec['name']}** — median warm solve {_ms(rec['warm_solve_s']['median'])} ms "
                     f"({rec['warm_solve_s']['kind']}).")
        lines.append(f"Runner-up: {run['name']} — {_ms(run['warm_solve_s']['median'])} ms." if run
                     else "Runner-up: none (no other scheme passes).")
    else:
        c = res["closest"]
        lines.append("**No scheme passes the stress test" + (" within the budget" if res["budget_ms"] is not None else "")
                     + ".**" + (f" Closest: {c['name']} (" + ("over budget; " if c.get("over_budget") else "")
                                + "; ".join(c["fails"]) + ")." if c else ""))
    lines += ["", table(ev, res), "", "Sources: " + ", ".join(f"{k} = `{v}`" for k, v in ev["sources"].items())]
    lines += [f"- {n}" for n in ev["notes"]]
    return "\n".join(lines) + "\n"


def add_arguments(p, csv) -> None:
    p.add_argument("--nodes", type=int, default=15, help="the node count N (default 15, Table I's)")
    p.add_argument("--objective", choices=OBJECTIVES, default="max-fuel")
    p.add_argument("--budget-ms", type=float, default=None, help="only schemes whose median warm solve takes "
                                                                 "at most this many milliseconds")
    p.add_argument("--solver", default="ipopt", choices=solvers.names(),
                   help="the solver whose sweeps are read (default ipopt)")
    p.add_argument("--results", type=Path, default=Path("results"), help="where the sweeps are stored")
    p.add_argument("--json", action="store_true", help="print the recommendation and evidence as JSON")
    p.add_argument("--md", type=Path, default=None, help="also write the report to this Markdown file")


def check_arguments(args) -> None:
    from ocp.problem import NODES_RANGE

    lo, hi = NODES_RANGE
    if not lo <= args.nodes <= hi:
        raise ValueError(f"--nodes must be an integer in [{lo}, {hi}], got {args.nodes}")
    if args.budget_ms is not None and not (math.isfinite(args.budget_ms) and args.budget_ms > 0):
        raise ValueError(f"--budget-ms must be a finite number > 0, got {args.budget_ms}")


def run(args, problem) -> int:
    import sys

    check_arguments(args)
    cfg = load_config()
    ev = evidence(args.nodes, args.objective, args.solver, args.results, cfg)  # MissingSweep: one line, exit 2
    res = recommend(ev, args.budget_ms)
    command = "python -m compare " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["recommend"] else \
        f"python -m compare recommend --nodes {args.nodes} --objective {args.objective}" + (
            f" --budget-ms {args.budget_ms:g}" if args.budget_ms is not None else "")
    text = report(ev, res, command)
    if args.md is not None:
        write_text(args.md, text)
    if args.json:
        print(json.dumps({"recommended": _name(res["recommended"]), "runner_up": _name(res["runner_up"]),
                          "closest": _name(res["closest"]), "budget_ms": res["budget_ms"], **ev}, indent=1))
    else:
        print(text)
    return 0 if res["recommended"] else 1


def _name(r):
    return None if r is None else r["method"]


# the CLI's pre-check (compare/cli.py): this command's own configs, validated before any solve; the solvers it uses
def check_configs(args) -> set:
    in_file("recommend.toml", load_config)
    check_arguments(args)
    return set()
