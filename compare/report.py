"""Tables as Markdown and JSON: Table I's left half (scheme properties and footprint), the per-solver
Table I, the paper comparison, and the two families side by side."""
from __future__ import annotations

import functools

import numpy as np

from ocp import methods as M
from ocp import properties as P
from ocp.transcription import Transcription

from compare import fmt, paper
from compare.judge.validate import CONVERGED_STATUSES, relative_gap, same_point, state_distance


@functools.lru_cache(maxsize=None)
def footprint(problem, method: str, lifting: str = "paper") -> dict:
    """A scheme's footprint, computed once per process (its Hessian structure is the costly part)."""
    return Transcription(problem, method, lifting=lifting).footprint()


def methods_rows(problem, lifting: str = "paper", ids=M.TABLE_ORDER) -> list:
    rows = []
    for i, mid in enumerate(ids, 1):
        pr = P.properties(M.get(mid))
        fp = footprint(problem, mid, lifting)
        rows.append({
            "#": i, "id": mid, "name": pr["name"], "type": pr["type"], "order": pr["order"],
            "stages": pr["stages"], "symplectic": pr["symplectic"], "a_stable": pr["a_stable"],
            "a_alpha_deg": pr["a_alpha_deg"], "l_stable": pr["l_stable"],
            "quadratic_invariants": pr["quadratic_invariants"], "vars": fp["vars"], "nnz": fp["nnz"],
            "jac_nnz": fp["jac_nnz"], "hess_nnz_lower": fp["hess_nnz_lower"], "lifting": lifting,
            "paper": dict(zip(("type", "order", "stages", "symplectic", "a_stable", "vars", "nnz"),
                              paper.PROPERTIES[mid])) if mid in paper.PROPERTIES else None,
        })
    return rows


def methods_markdown(rows: list) -> str:
    out = ["| # | Method | Type | Order | Stages | Symplectic | A-stable | Vars | NNZ (Jac + Hess lower) |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        a = fmt.mark(r["a_stable"])
        if r["a_alpha_deg"] is not None and not r["a_stable"]:
            a = f"× (A({r['a_alpha_deg']:.1f}°))"
        if r["l_stable"]:
            a += " (L)"
        out.append(f"| {r['#']} | {r['name']} | {r['type']} | {r['order']} | {r['stages']} | {fmt.mark(r['symplectic'])} "
                   f"| {a} | {r['vars']} | {r['nnz']:,} ({r['jac_nnz']:,} + {r['hess_nnz_lower']:,}) |")
    diffs = []
    for r in rows:
        pp = r["paper"]
        if not pp:
            continue
        for key in ("order", "stages", "symplectic", "a_stable", "vars"):
            if pp[key] != r[key]:
                diffs.append(f"- {r['name']}: {key} computed {r[key]}, paper {pp[key]}")
        if pp["nnz"] != r["nnz"]:
            diffs.append(f"- {r['name']}: NNZ computed {r['nnz']:,}, paper {pp['nnz']:,}")
    if diffs:
        out += ["", "Where the computed column differs from the paper's Table I:", *diffs]
    return "\n".join(out)


def _cell(c: dict | None, key: str) -> str:
    return fmt.mark(c.get(key)) if c else fmt.DASH


def table1(records: list, problem) -> list:
    """One object per scheme with the footprint and, per objective, the marks and the numbers behind them."""
    by = {}
    for r in records:
        by.setdefault(r["method"], {})[r["objective"]] = r
    rows = []
    for mid in [m for m in M.TABLE_ORDER if m in by] + [m for m in by if m not in M.TABLE_ORDER]:
        fp = footprint(problem, mid)
        row = {"id": mid, "name": M.get(mid).name, "vars": fp["vars"], "nnz": fp["nnz"]}
        for obj, rec in by[mid].items():
            cell = {k: rec.get(k) for k in ("status", "success", "objective_value", "m_final", "t_final",
                                            "optim", "objective_gap", "state_distance", "eps_ol", "ol",
                                            "iterations", "wall_s", "ol_qnorm_drift_max", "basin_objective_gap",
                                            "basin_state_distance", "answer_vs_basin_gap", "answer_vs_basin_distance",
                                            "solution_qnorm_drift_max")}
            cell["objective"] = cell.pop("objective_value")
            if obj == "max-fuel":
                cell["ref_ol"] = rec.get("ref_ol")
                cell["eps_ref_ol"] = rec.get("eps_ref_ol")
            row[obj.replace("-", "_")] = cell
        rows.append(row)
    return rows


def table1_markdown(rows: list, solver: str, refs: dict) -> str:
    out = [f"# Table I — {solver}", ""]
    for obj, ref in refs.items():
        if ref:
            out.append(f"- best-known {obj}: m_N = {ref['m_final']:.7f}, t_f = {ref['t_final']:.5f} "
                       f"({ref['method']}, {ref['solver']}; gl3/dop853 agreed: {ref['agreed']}, "
                       f"objective gap {ref['agreement']['objective_rgap']:.1e}, "
                       f"state distance {ref['agreement']['state_distance']:.1e})")
    out += ["", "| # | Method | Vars | NNZ | Min-fuel Optim | Min-fuel OL | Max-fuel Optim | Max-fuel OL | Max-fuel Ref OL |",
            "|---|---|---|---|---|---|---|---|---|"]
    for i, r in enumerate(rows, 1):
        mn, mx = r.get("min_fuel"), r.get("max_fuel")
        out.append(f"| {i} | {r['name']} | {r['vars']} | {r['nnz']:,} | {_cell(mn, 'optim')} | {_cell(mn, 'ol')} "
                   f"| {_cell(mx, 'optim')} | {_cell(mx, 'ol')} | {_cell(mx, 'ref_ol')} |")
    out += ["", "Numbers behind the marks. Optim: relative objective gap and max node distance of the answer to "
            "the best-known minimizer; of the scheme's own minimizer in that basin (warm-started from it) to the "
            "best-known one ('basin'); and of the answer to that basin minimizer ('answer-basin'). OL: eps_OL. "
            "Ref OL: eps of the best-known max-fuel controls through the scheme's own map.", "",
            "| Method | objective | status | m_N | t_f | iters | wall s | gap | node dist. | basin gap / dist. | answer-basin gap / dist. | eps_OL | eps_RefOL | max \\|‖q‖−1\\| (OL) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for obj in ("min_fuel", "max_fuel"):
            c = r.get(obj)
            if not c:
                continue
            e = [fmt.sci(c.get(k), 1) for k in ("objective_gap", "state_distance", "basin_objective_gap",
                                                 "basin_state_distance", "answer_vs_basin_gap",
                                                 "answer_vs_basin_distance", "eps_ol", "eps_ref_ol",
                                                 "ol_qnorm_drift_max")]
            out.append(f"| {r['name']} | {obj.replace('_', '-')} | {c['status']} | {fmt.fixed(c['m_final'], 6)} | "
                       f"{fmt.fixed(c['t_final'], 4)} | {c['iterations']} | {fmt.fixed(c['wall_s'], 2)} | {e[0]} | "
                       f"{e[1]} | {e[2]} / {e[3]} | {e[4]} / {e[5]} | {e[6]} | {e[7]} | {e[8]} |")
    return "\n".join(out)


def paper_comparison(rows: list) -> tuple[str, dict]:
    """Cell-by-cell: our marks against the paper's Table I."""
    lines = ["| Method | " + " | ".join(paper.COLUMNS) + " |", "|---|" + "---|" * len(paper.COLUMNS)]
    agree = total = 0
    for r in rows:
        if r["id"] not in paper.TABLE1:
            continue
        cells = []
        for col, pv in zip(paper.COLUMNS, paper.TABLE1[r["id"]]):
            obj, key = col.split(".")
            ours = (r.get(obj) or {}).get(key)
            if ours is None:
                cells.append(f"- / {fmt.mark(pv)}")
                continue
            total += 1
            agree += ours == pv
            cells.append(f"{fmt.mark(ours)} / {fmt.mark(pv)}" + ("" if ours == pv else " ≠"))
        lines.append(f"| {r['name']} | " + " | ".join(cells) + " |")
    summary = {"cells": total, "agree": agree}
    lines.insert(0, f"Ours / paper, {agree} of {total} cells agree:\n")
    return "\n".join(lines), summary


def starts_at_best(recs: list, rtol: float) -> list:
    """Per record (None: no record), how many of its converged starts end within rtol (relative) of the
    lowest objective any converged start in `recs` reached, out of its starts: how often each solver's
    multi-start lands in the best basin found, where the marks judge only each solver's best answer."""
    starts = [(r or {}).get("solution", {}).get("stats", {}).get("starts") or [] for r in recs]
    done = [[s["objective"] for s in st if s.get("status") in CONVERGED_STATUSES
             and np.isfinite(s.get("objective", np.nan))] for st in starts]
    if not any(done):
        return [None] * len(recs)
    best = min(min(d) for d in done if d)
    return [None if r is None or not st else (sum(relative_gap(v, best) <= rtol for v in d), len(st))
            for r, st, d in zip(recs, starts, done)]


def side_by_side(rows: dict, records: dict, tol: dict, labels: dict, left_out: dict | None = None) -> str:
    """Several solvers per scheme and objective (dicts keyed by solver name, first one the baseline), and
    whether each reached the same minimizer as the first. left_out: solver -> {scheme: why it cannot take it}."""
    names = list(records)
    base = names[0]
    by = {n: {(r["method"], r["objective"]): r for r in records[n]} for n in names}
    lab = [labels.get(n, n) for n in names]
    title = lab[0] if len(lab) == 1 else f"{', '.join(lab[:-1])} and {lab[-1]}"
    out = [f"# Table I — {title} side by side", "",
           f"Marks are Optim / OL (/ Ref OL for max-fuel), {lab[0]} first. 'Same minimizer': both converged, "
           f"objectives within {tol['optim_same_objective_rtol']:g} relative and nodes within "
           f"{tol['optim_same_state_tol']:g} (mirror-aligned)" + (f", each against {lab[0]}" if len(names) > 2 else "")
           + ". 'Starts at best': converged starts whose objective is within "
           f"{tol['optim_same_objective_rtol']:g} relative of the lowest any converged start in the row reached "
           "(by objective alone), out of each solver's starts.", "",
           "| Method | objective | " + " | ".join(f"{x} marks" for x in lab) + " | " + " | ".join(f"{x} m_N" for x in lab)
           + " | same minimizer | node dist. | starts at best | " + " | ".join(f"{x} wall s" for x in lab) + " |",
           "|---|---|" + "---|" * (3 * len(names) + 3)]
    for mid in [r["id"] for r in rows[base]]:
        for obj in ("min-fuel", "max-fuel"):
            recs = [by[n].get((mid, obj)) for n in names]
            if recs[0] is None:
                continue
            keys = ("optim", "ol", "ref_ol") if obj == "max-fuel" else ("optim", "ol")
            marks = [" / ".join(fmt.mark(r.get(k)) for k in keys) if r else "-" for r in recs]
            sames, dists = [], []
            a = recs[0]
            for b in recs[1:]:
                same, dist = "-", None
                if b and a.get("success") and b.get("success"):
                    sa, sb = a["solution"], b["solution"]
                    dist = state_distance(np.array(sa["X"]), np.array(sa["U"]), np.array(sb["X"]), np.array(sb["U"]))
                    gap = relative_gap(b["objective_value"], a["objective_value"])
                    same = fmt.mark(same_point(gap, dist, tol))
                sames.append(same)
                dists.append(fmt.sci(dist, 1))
            at_best = " / ".join("-" if c is None else f"{c[0]}/{c[1]}"
                                 for c in starts_at_best(recs, tol["optim_same_objective_rtol"]))
            out.append(f"| {M.get(mid).name} | {obj} | " + " | ".join(marks) + " | "
                       + " | ".join(fmt.fixed(r.get("m_final"), 6) if r else "-" for r in recs) + f" | {' / '.join(sames)} | "
                       f"{' / '.join(dists)} | {at_best} | "
                       + " | ".join(fmt.fixed(r.get("wall_s"), 2) if r else "-" for r in recs) + " |")
    for n, schemes in (left_out or {}).items():
        for mid, why in schemes.items():
            out += ["", f"{labels.get(n, n)} does not take {M.get(mid).name} ('-' above): {why}."]
    return "\n".join(out)
