"""The closed-loop report: closedloop.json and closedloop.md (pass rates with 95 % Wilson intervals, medians
and tails of every per-episode measure, the nominal closed loop beside Table I's OL marks, the Delta sweep)
and four figures, rebuilt from the stored episodes. The judge tolerances are applied here, to stored
numbers: changing them re-marks without flying again."""
from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np

from ocp import methods as M
from ocp.solution import versions

from compare import fmt, solvers, style
from compare.store import provenance
from compare.store.provenance import write_text
from compare.store.summary import write_summary
from compare.sweeps.dispersion_report import wilson

FULL_EPISODES = 100  # issue 29's campaign: at least this many episodes per (scheme, solver) of FULL_SCHEMES,
FULL_SCHEMES = ("rk4", "rk6", "gl2", "gl3")
OTHER_EPISODES = 20  # and this many for every other scheme (under Ipopt)


# --- marks and rows -----------------------------------------------------------------------------------
def marks(rec: dict, judge: dict, ol_tol: float) -> dict:
    """landed: touchdown within the OL tolerance of Table I; passed: landed and within every judge tolerance."""
    if rec.get("status") != "flown":
        return {"landed": False, "passed": False}
    landed = rec["position_error"] <= ol_tol
    passed = bool(landed and rec["velocity_error"] <= judge["velocity_tol"]
                  and rec["attitude_error_deg"] <= judge["attitude_tol_deg"] and rec["rate_error"] <= judge["rate_tol"]
                  and rec["max_path_violation"] <= judge["path_tol"])
    return {"landed": bool(landed), "passed": passed}


def _count(values) -> dict:
    out: dict = {}
    for v in values:
        out[str(v)] = out.get(str(v), 0) + 1
    return dict(sorted(out.items(), key=lambda kv: (-kv[1], kv[0])))


def _q(v, p):
    v = [x for x in v if x is not None]
    return float(np.percentile(v, p)) if v else None


def table1_ol(results: Path, solver: str, method: str, objective: str) -> dict:
    """Table I's OL mark and eps_OL of the scheme's stored case (None when it is not there or unreadable)."""
    path = Path(results) / solver / "cases" / f"{method}_{objective}.json"
    try:
        rec = provenance.check_case(path, method, objective, solver)
    except (OSError, provenance.BadFile):
        return {"table1_ol": None, "table1_eps_ol": None}
    return {"table1_ol": rec.get("ol"), "table1_eps_ol": rec.get("eps_ol")}


def rows(records: dict, judge: dict, ol_tol: float, results: Path, objective: str) -> list:
    """One row per (solver, method, period) of the records ({(solver, method, period, index): record})."""
    groups: dict = {}
    for (s, m, d, _i), rec in sorted(records.items(), key=lambda kv: (
            list(solvers.names()).index(kv[0][0]), M.ALL_IDS.index(kv[0][1]), kv[0][2], kv[0][3])):
        groups.setdefault((s, m, d), []).append(rec)
    out = []
    for (s, m, d), rs in groups.items():
        mk = [marks(r, judge, ol_tol) for r in rs]
        flown = [r for r in rs if r.get("status") == "flown"]
        n, landed, passed = len(rs), sum(x["landed"] for x in mk), sum(x["passed"] for x in mk)
        solve = [p["solve_s"] for r in rs for p in r.get("replans", []) if p.get("success")]
        replans = sum(len(r.get("replans", [])) for r in rs)

        def col(key, pool=flown):
            return [r.get(key) for r in pool]
        ratio = [r["fuel"] / r["planned_fuel"] for r in flown if r.get("planned_fuel")]
        out.append({
            "solver": s, "method": m, "name": M.get(m).name, "period": d, "episodes": n, "flown": len(flown),
            "landed": landed, "passed": passed, "landed_rate": landed / n, "pass_rate": passed / n,
            "landed_ci95": wilson(landed, n), "pass_ci95": wilson(passed, n),
            **{f"{q}_{key}": _q(col(key), p) for key in ("position_error", "velocity_error", "attitude_error_deg",
                                                          "rate_error", "max_path_violation")
               for q, p in (("median", 50), ("p90", 90), ("max", 100))},
            "path_violation_max": {c: max(r["path_violation"][c] for r in flown) for c in flown[0]["path_violation"]}
            if flown else {},
            "median_fuel": _q(col("fuel"), 50), "median_fuel_ratio": _q(ratio, 50), "max_fuel_ratio": _q(ratio, 100),
            "replans": replans, "failed": sum(r.get("failed", 0) for r in rs), "late": sum(r.get("late", 0) for r in rs),
            "refused": sum(1 for r in rs for p in r.get("replans", []) if str(p.get("status")).startswith("refused")),
            "solve_s_median": _q(solve, 50), "solve_s_p95": _q(solve, 95), "solve_s_max": _q(solve, 100),
            "statuses": sorted({r.get("status") for r in rs}),
            "failed_statuses": _count(p.get("status") for r in rs for p in r.get("replans", []) if not p.get("success")),
            **table1_ol(results, s, m, objective)})
    return out


# --- markdown --------------------------------------------------------------------------------------------
def _pct(k, n):
    return f"{k}/{n} ({100 * k / n:.0f} %)" if n else fmt.DASH


def _ci(ci):
    return f"[{100 * ci[0]:.0f}, {100 * ci[1]:.0f}] %"


def _label(s):
    return solvers.get(s).label


def _nominal_table(rs: list) -> list:
    lines = ["| scheme | solver | Δ | Table I OL (eps_OL) | closed loop: touchdown error | velocity error | "
             "attitude error [deg] | max path residual | re-plans (failed / late) | max solve [s] | fuel / first plan's |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in rs:
        lines.append(f"| {x['name']} | {_label(x['solver'])} | {x['period']:g} | "
                     f"{fmt.mark(x['table1_ol'])} ({fmt.sci(x['table1_eps_ol'])}) | "
                     f"{fmt.sci(x['median_position_error'])} {fmt.mark(x['landed'] == x['episodes'])} | "
                     f"{fmt.sci(x['median_velocity_error'])} | {fmt.sci(x['median_attitude_error_deg'])} | "
                     f"{fmt.sci(x['median_max_path_violation'])} | {x['replans']} ({x['failed']} / {x['late']}) | "
                     f"{fmt.num(x['solve_s_max'], '.3f')} | {fmt.num(x['median_fuel_ratio'], '.4f')} |")
    return lines


def _campaign_table(rs: list) -> list:
    lines = ["| scheme | solver | Δ | episodes | landed (≤ ol_tol) | 95 % CI | pass (all criteria) | 95 % CI | "
             "touchdown error median / p90 / max | velocity error median / p90 | max path residual median / p90 | "
             "re-plans: failed / late / of | solve [s] median / p95 / max | fuel / first plan's, median |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in rs:
        lines.append(
            f"| {x['name']} | {_label(x['solver'])} | {x['period']:g} | {x['episodes']} | "
            f"{_pct(x['landed'], x['episodes'])} | {_ci(x['landed_ci95'])} | {_pct(x['passed'], x['episodes'])} | "
            f"{_ci(x['pass_ci95'])} | {fmt.sci(x['median_position_error'])} / {fmt.sci(x['p90_position_error'])} / "
            f"{fmt.sci(x['max_position_error'])} | {fmt.sci(x['median_velocity_error'])} / "
            f"{fmt.sci(x['p90_velocity_error'])} | {fmt.sci(x['median_max_path_violation'])} / "
            f"{fmt.sci(x['p90_max_path_violation'])} | {x['failed']} / {x['late']} / {x['replans']} | "
            f"{fmt.num(x['solve_s_median'], '.3f')} / {fmt.num(x['solve_s_p95'], '.3f')} / "
            f"{fmt.num(x['solve_s_max'], '.3f')} | {fmt.num(x['median_fuel_ratio'], '.4f')} |")
    return lines


def nominal_findings(rs: list, ol_tol: float) -> list:
    """What the nominal closed loop does to the schemes that pass and fail OL in Table I, per solver and
    Delta, from the rows."""
    out = []
    for (s, d) in dict.fromkeys((x["solver"], x["period"]) for x in rs):
        mine = [x for x in rs if (x["solver"], x["period"]) == (s, d)]
        ok = [x for x in mine if x["table1_ol"]]
        bad = [x for x in mine if x["table1_ol"] is False]
        land_ok = [x for x in ok if x["landed"] == x["episodes"]]
        head = f"- {_label(s)}, Δ = {d:g}: "
        if ok:
            out.append(head + f"{len(land_ok)} of the {len(ok)} schemes that pass OL in Table I land within "
                       f"ol_tol = {ol_tol:g} in closed loop" + (
                           "." if len(land_ok) == len(ok) else
                           f"; not: {', '.join(style.name(x['method']) for x in ok if x not in land_ok)}."))
        if bad:
            fixed = [x for x in bad if x["landed"] == x["episodes"]]
            out.append(head + f"of the {len(bad)} schemes that fail OL in Table I, {len(fixed)} land within ol_tol "
                       f"in closed loop ({', '.join(style.name(x['method']) for x in fixed) or 'none'})"
                       + (f"; still outside: {', '.join(style.name(x['method']) + ' ' + fmt.sci(x['median_position_error']) for x in bad if x not in fixed)}"
                          if len(fixed) < len(bad) else "") + ".")
    if any(x["table1_ol"] is False for x in rs):
        out.append("- Each re-plan starts the scheme's discretization error again from the true state, so what is "
                   "left at touchdown is what the last plan, flown out for its time to go, accumulates.")
    return out


def ranking_findings(rs: list) -> list:
    """Does Table I's eps_OL order the schemes as the closed loop does? Per solver and Delta, both orders."""
    out = []
    for (s, d) in dict.fromkeys((x["solver"], x["period"]) for x in rs):
        mine = [x for x in rs if (x["solver"], x["period"]) == (s, d) and x["table1_eps_ol"] is not None
                and x["median_position_error"] is not None]
        if len(mine) < 2:
            continue
        ol = [style.name(x["method"]) for x in sorted(mine, key=lambda x: x["table1_eps_ol"])]
        cl = [style.name(x["method"]) for x in sorted(mine, key=lambda x: x["median_position_error"])]
        out.append(f"- {_label(s)}, Δ = {d:g}: open loop (eps_OL, Table I) {' < '.join(ol)}; closed loop (median "
                   f"touchdown error) {' < '.join(cl)}: {'the same order' if ol == cl else 'a different order'}.")
    return out


def period_findings(rs: list) -> list:
    """Per scheme and solver with more than one Delta: the touchdown error and pass rate against Delta."""
    out = []
    for (s, m) in dict.fromkeys((x["solver"], x["method"]) for x in rs):
        mine = sorted((x for x in rs if (x["solver"], x["method"]) == (s, m)), key=lambda x: x["period"])
        if len(mine) < 2:
            continue
        out.append(f"- {style.name(mine[0]['method'])}, {_label(s)}: " + "; ".join(
            f"Δ = {x['period']:g}: median touchdown error {fmt.sci(x['median_position_error'])}, landed "
            f"{_pct(x['landed'], x['episodes'])}, {x['late']} late of {x['replans']} re-plans" for x in mine) + ".")
    return out


def contrast_findings(rs: list) -> list:
    """Per solver and Delta with two schemes or more: do the schemes' landed rates differ by more than their
    95 % intervals allow (the intervals of the best and the worst do not overlap)?"""
    out = []
    for (s, d) in dict.fromkeys((x["solver"], x["period"]) for x in rs):
        mine = [x for x in rs if (x["solver"], x["period"]) == (s, d) and x["episodes"]]
        if len(mine) < 2:
            continue
        best = max(mine, key=lambda x: x["landed_rate"])
        worst = min(mine, key=lambda x: x["landed_rate"])
        apart = worst["landed_ci95"][1] < best["landed_ci95"][0]
        if best["landed_rate"] == worst["landed_rate"]:
            out.append(f"- {_label(s)}, Δ = {d:g}: every scheme landed {_pct(best['landed'], best['episodes'])}.")
            continue
        out.append(f"- {_label(s)}, Δ = {d:g}: landed from {_pct(worst['landed'], worst['episodes'])} "
                   f"({style.name(worst['method'])}) to {_pct(best['landed'], best['episodes'])} ({style.name(best['method'])}); "
                   + ("the intervals do not overlap: the schemes differ." if apart else
                      "the 95 % intervals overlap: no difference between the schemes is measurable with these "
                      "episodes."))
    return out


def markdown(meta: dict, nominal: list, campaign: list) -> str:
    reduced = [x for x in campaign
               if x["episodes"] < (FULL_EPISODES if x["method"] in FULL_SCHEMES else OTHER_EPISODES)]
    lines = ["# Closed-loop guidance: does a transcription's open-loop failure survive re-planning?", "",
             "Made by these commands (the nominal closed loop, then the campaign; each reuses every episode stored):",
             "", *[f"    {c}" for c in (meta["nominal_command"] + " ; " + meta["campaign_command"]).split(" ; ")], "",
             "Units are the problem's nondimensional ones (|g| = 1, m_dry = 1; a time of 1 is sqrt(L/g)).", "",
             "Every re-planning period Δ the free-final-time problem (objective "
             f"{meta['objective']}) is solved again from the measured true state, warm-started from the plan in use; "
             "the first Δ of the new plan's controls (held on each interval) is flown on the true dynamics with "
             "the replay integrator (DOP853, rtol = atol = "
             f"{meta['validation']['replay_rtol']:g}). A failed, refused or late re-plan (solve time above "
             f"{meta['timing']['budget']:g} Δ x {meta['timing']['time_unit_s']:g} s per time unit"
             + ("" if meta["timing"]["check_late"] else "; not checked") + ") keeps the plan in use. Below a time to go "
             f"of {meta['min_time_to_go']:g} the last plan is flown out (re-plans may ask for t_f down to "
             f"{min(meta['min_time_to_go'], meta['problem']['s_min']):g}); touchdown is its end. The first plan is "
             f"made before the flight ({meta['first_plan']}). **Landed**: touchdown position error ≤ ol_tol = "
             f"{meta['ol_tol']:g} (Table I's OL tolerance); **pass**: landed, velocity error ≤ "
             f"{meta['judge']['velocity_tol']:g}, attitude error ≤ {meta['judge']['attitude_tol_deg']:g} deg, rate error ≤ "
             f"{meta['judge']['rate_tol']:g}, largest path-constraint residual along the flown path (6 samples per "
             f"held piece) ≤ {meta['judge']['path_tol']:g}. Solve times are the solver's call alone, measured on "
             f"{meta['machine']} (load average at the end {', '.join(f'{v:.2f}' for v in meta['load_average'])}).",
             "", "## Nominal closed loop (no disturbances)", ""]
    if nominal:
        lines += _nominal_table(nominal) + ["", *nominal_findings(nominal, meta["ol_tol"]), ""]
        per = period_findings(nominal)
        if per:
            lines += ["Against the re-planning period Δ (nominal):", "", *per, ""]
    else:
        lines += [f"Not flown: run `{meta['nominal_command']}`.", ""]
    lines += ["## Monte-Carlo campaign", ""]
    if reduced:
        lo, hi = min(x["episodes"] for x in reduced), max(x["episodes"] for x in reduced)
        lines += [f"**Reduced campaign**: {lo if lo == hi else f'{lo}–{hi}'} episodes per row where issue 29 asks for "
                  f"at least {FULL_EPISODES} ({OTHER_EPISODES} for the schemes outside {', '.join(map(style.name, FULL_SCHEMES))}); "
                  "the intervals say how little that pins down. The full campaign, which reuses every episode "
                  "stored here:", "", *[f"    {c}" for c in meta["full_command"].split(" ; ")], ""]
    if campaign:
        lines += ["Disturbances (configs/closedloop.toml, seed " f"{meta['seed']}; each episode drawn from "
                  "default_rng([seed, index])): " + meta["disturbance_text"], "", *_campaign_table(campaign), ""]
        failed = [x for x in campaign if x["failed_statuses"]]
        if failed:
            lines += ["What the failed re-plans ended with:", ""] + [
                f"- {style.name(x['method'])}, {_label(x['solver'])}, Δ = {x['period']:g}: "
                + ", ".join(f"{k} {v}" for k, v in x["failed_statuses"].items()) for x in failed] + [""]
        rank, per, contrast = ranking_findings(campaign), period_findings(campaign), contrast_findings(campaign)
        if rank:
            lines += ["Open-loop against closed-loop order:", "", *rank, ""]
        if contrast:
            lines += ["Between the schemes:", "", *contrast, ""]
        if per:
            lines += ["Against the re-planning period Δ:", "", *per, ""]
    else:
        lines += [f"Not flown: run `{meta['campaign_command']}`.", ""]
    lines += ["![touchdown errors](touchdown.png)", "", "![solve time per re-plan against Δ](solve_time.png)", "",
              "![fuel against the first plan](fuel.png)", "", "![a flown trajectory with its plans](trajectory.png)", ""]
    return "\n".join(lines)


def disturbance_text(d: dict) -> str:
    parts = ["initial state: configs/dispersion.toml's box" if d["initial"]["dispersion"] else "initial state nominal"]
    for table, keys in (("wind", ("speed", "gust_count", "gust_amplitude", "gust_duration", "gust_onset")),
                        ("thrust", ("magnitude_error", "misalignment_deg")),
                        ("vehicle", ("mass_error", "inertia_error", "cp_offset"))):
        parts.append(f"{table} ({d[table]['distribution']}): " + ", ".join(
            f"{k} [{d[table][k][0]:g}, {d[table][k][1]:g}]" for k in keys))
    parts.append(f"wind shear exponent {d['wind']['shear_exponent']:g}")
    return "; ".join(parts) + "."


def write_report(problem, cfg: dict, vcfg: dict, records: dict, out: Path, results: Path, commands: dict,
                 options: dict, executor: str = "", wall_s=None) -> dict:
    """records: {"nominal": {...}, "campaign": {...}}, each {(solver, method, period, index): record}."""
    from compare.sweeps import closedloop_figures as F

    out = Path(out)
    nominal = rows(records["nominal"], cfg["judge"], vcfg["ol_tol"], results, cfg["objective"])
    campaign = rows(records["campaign"], cfg["judge"], vcfg["ol_tol"], results, cfg["objective"])
    meta = {**commands, "objective": cfg["objective"], "min_time_to_go": cfg["min_time_to_go"],
            "first_plan": cfg["first_plan"], "warm": cfg["warm"], "timing": cfg["timing"], "judge": cfg["judge"],
            "ol_tol": vcfg["ol_tol"], "validation": vcfg, "seed": cfg["seed"], "disturbances": cfg["disturbances"],
            "disturbance_text": disturbance_text(cfg["disturbances"]), "options": provenance.plain(options),
            "problem": problem.to_dict(), "interval": "Wilson score, 95 %", "versions": versions(),
            "machine": platform.platform(), "executor": executor, "wall_s": wall_s,
            "load_average": list(os.getloadavg())}
    write_summary(out / "closedloop.json", {"meta": meta, "nominal": nominal, "campaign": campaign})
    write_text(out / "closedloop.md", markdown(meta, nominal, campaign))
    F.touchdown(records, cfg, vcfg["ol_tol"], out / "touchdown.png")
    F.solve_time(records, cfg, out / "solve_time.png")
    F.fuel(records, out / "fuel.png")
    F.trajectory(records, out / "trajectory.png")
    text = "\n".join(f"  {'nominal ' if x in nominal else 'campaign'} {x['name']:24s} {x['solver']:7s} Δ={x['period']:<5g}"
                     f" landed {x['landed']}/{x['episodes']} pass {x['passed']}/{x['episodes']}"
                     f"  touchdown error median {fmt.sci(x['median_position_error'])}"
                     f"  re-plans {x['replans']} ({x['failed']} failed, {x['late']} late)" for x in nominal + campaign)
    return {"nominal": nominal, "campaign": campaign, "meta": meta, "text": text}


def style_of(method: str) -> dict:
    return {"color": style.color(method), "label": style.name(method)}
