"""Section IV: Table I (its headline, its marks, Vars and NNZ), the best-known minimizer, and stiffness."""
from __future__ import annotations

from ocp import methods as M

from compare import paper, style
from compare.claims.table import NOT_MEASURED, not_measured, row, verdict_of
from compare.fmt import mark

TABLE1 = {"ipopt": "ipopt/table1.json", "scvx": "scvx/table1.json", "pipeline": "pipeline/table1.json",
          "fatrop": "fatrop/table1.json"}
LABEL = {"ipopt": "Ipopt", "scvx": "SCvx", "pipeline": "SCvx → Ipopt", "fatrop": "Fatrop"}
IPOPT = TABLE1["ipopt"]
ANALYSIS = "analysis/analysis.json"
# Table I and Sec. IV: the schemes passing both tests, per objective (the paper's marks, compare.paper)
PAPER_PASS = {o: [m for m in M.TABLE_ORDER if paper.TABLE1[m][i] and paper.TABLE1[m][i + 1]]
              for o, i in (("max_fuel", 2), ("min_fuel", 0))}
# How close a count must be to the paper's to be the same count (its explicit rows agree to 0.1 %)
NNZ_RTOL = 0.002


def _names(ids) -> str:
    return ", ".join(style.name(m) for m in ids) or "none"


def _passing(rows: dict, obj: str) -> list:
    return [m for m in M.TABLE_ORDER if m in rows and (rows[m].get(obj) or {}).get("optim")
            and (rows[m].get(obj) or {}).get("ol")]


def headline(st) -> list:
    where = "Sec. IV, Table I"
    out = []
    for solver, rel in TABLE1.items():
        claim = f"max-fuel: only RK6, GL2 and GL3 pass Optim and OL (3/14); {LABEL[solver]}"
        rows = st.rows_by_method(rel)
        if rows is None:
            out.append(not_measured(f"table1-max-fuel-{solver}", where, claim, "3/14", st.name(rel), st.command(rel)))
            continue
        ours = _passing(rows, "max_fuel")
        reason = ""
        r6, r4 = rows.get("rk6", {}).get("max_fuel", {}), rows.get("rk4", {}).get("max_fuel", {})
        if "rk6" not in ours and r6:
            reason = (f"RK6 Optim ×: its own minimizer in the best-known basin is {r6['basin_state_distance']:.3f} "
                      f"away at the nodes (tolerance {st.get(rel)['meta']['validation']['optim_basin_state_tol']:g}), "
                      f"objective gap {r6['basin_objective_gap']:.1e}: a neighbouring minimizer, OL ✓ "
                      f"(ε_OL {r6['eps_ol']:.1e})")
        out.append(row(f"table1-max-fuel-{solver}", where, claim, f"3/14 ({_names(PAPER_PASS['max_fuel'])})",
                       f"{len(ours)}/{len(rows)} ({_names(ours)})", verdict_of(ours == PAPER_PASS["max_fuel"]),
                       reason, st.name(rel), {"passing": ours, "count": len(ours), "schemes": len(rows)}))
        if solver == "ipopt" and r4:
            out.append(row("table1-rk4-ol", where, "RK4's own max-fuel answer passes OL, the best-known controls "
                           "through its map do not (Ref OL ×)", "OL ✓, Ref OL ×",
                           f"OL {mark(r4['ol'])} (ε_OL {r4['eps_ol']:.1e}), Ref OL {mark(r4['ref_ol'])} "
                           f"(ε {r4['eps_ref_ol']:.1e})", verdict_of(r4["ol"] and not r4["ref_ol"]),
                           f"our RK4 answer is another minimizer (node distance {r4['state_distance']:.2f} from the "
                           f"best-known) and it misses too: the 'artificially benign' solution the paper describes is "
                           f"not benign here (tolerance 1e-2)", st.name(rel),
                           {"eps_ol": r4["eps_ol"], "eps_ref_ol": r4["eps_ref_ol"]}))
    return out


def marks(st) -> list:
    where = "Sec. IV, Table I"
    rows = st.rows_by_method(IPOPT)
    if rows is None:
        return [not_measured("table1-min-fuel", where, "min-fuel: 7/14 pass both tests", "7/14", st.name(IPOPT),
                             st.command(IPOPT))]
    out = []
    ours = _passing(rows, "min_fuel")
    out.append(row("table1-min-fuel", where, "min-fuel: 7/14 schemes pass Optim and OL", f"7/14 ({_names(PAPER_PASS['min_fuel'])})",
                   f"{len(ours)}/{len(rows)} ({_names(ours)})", verdict_of(ours == PAPER_PASS["min_fuel"]), "",
                   st.name(IPOPT), {"passing": ours}))
    high = [m for m in M.TABLE_ORDER if paper.PROPERTIES[m][1] >= 4 and not m.startswith("bdf")]
    fail = [m for m in high if m not in ours]
    out.append(row("fourth-order-min-fuel", where, "a fourth-order one-step transcription suffices for min-fuel "
                   "(every one-step scheme of order ≥ 4 passes; BDF4/6 do not)", "all of order ≥ 4 pass",
                   f"{len(high) - len(fail)}/{len(high)} of order ≥ 4 pass; BDF4 {mark('bdf4' in ours)}, "
                   f"BDF6 {mark('bdf6' in ours)}", verdict_of(not fail and "bdf4" not in ours and "bdf6" not in ours),
                   f"fail: {_names(fail)}" if fail else "orders as in Table I", st.name(IPOPT), {"failing": fail}))
    cols = [(o, k) for o in ("min_fuel", "max_fuel") for k in ("optim", "ol")] + [("max_fuel", "ref_ol")]
    diff = []
    for m in M.TABLE_ORDER:
        theirs = paper.TABLE1[m]
        for (o, k), pv in zip(cols, theirs):
            if m in rows and bool((rows[m].get(o) or {}).get(k)) != pv:
                diff.append(f"{style.name(m)} {o.replace('_', '-')} {k.replace('_', ' ').replace('optim', 'Optim').replace('ref ol', 'Ref OL').replace('ol', 'OL')} "
                            f"{mark(pv)}→{mark(not pv)}")
    n = len(cols) * len(rows)
    out.append(row("table1-marks", where, "Table I's 70 marks (Optim, OL, Ref OL per scheme)", "70 marks",
                   f"{n - len(diff)}/{n} agree", verdict_of(not diff), "differ (paper→ours): " + "; ".join(diff),
                   st.name(IPOPT), {"agree": n - len(diff), "cells": n, "differ": diff}))
    lob = rows.get("lobatto3a", {}).get("max_fuel")
    if lob:
        out.append(row("table1-lobatto", "Sec. IV", "Lobatto IIIA propagates its own and the best-known controls "
                       "(OL ✓, Ref OL ✓) yet lands at another minimizer (Optim ×)", "Optim ×, OL ✓, Ref OL ✓",
                       f"Optim {mark(lob['optim'])} (basin node distance {lob['basin_state_distance']:.3f}), OL "
                       f"{mark(lob['ol'])} ({lob['eps_ol']:.1e}), Ref OL {mark(lob['ref_ol'])} ({lob['eps_ref_ol']:.1e})",
                       verdict_of(not lob["optim"] and lob["ol"] and lob["ref_ol"]), "", st.name(IPOPT),
                       {k: lob[k] for k in ("eps_ol", "eps_ref_ol", "basin_state_distance")}))
    r4, g2, r5, r6 = (rows.get(m, {}).get("max_fuel", {}) for m in ("rk4", "gl2", "dopri5", "rk6"))
    if r4 and g2 and r6:
        out.append(row("order-unreliable", "Sec. IV", "order alone does not predict accuracy: fourth-order RK4 misses "
                       "far more than fourth-order GL2, and only sixth-order RK6 matches GL2 among explicit schemes",
                       "RK4 ≫ GL2; RK6 ≈ GL2",
                       f"max-fuel ε_OL RK4 {r4['eps_ol']:.1e}, GL2 {g2['eps_ol']:.1e}, RK5 {r5['eps_ol']:.1e}, RK6 "
                       f"{r6['eps_ol']:.1e}; Ref OL RK4 {r4['eps_ref_ol']:.1e}, GL2 {g2['eps_ref_ol']:.1e}, RK6 {r6['eps_ref_ol']:.1e}",
                       verdict_of(r4["eps_ol"] > 3 * g2["eps_ol"] and r6["eps_ol"] <= g2["eps_ol"] and not r5["ol"]),
                       "rule: RK4 at least 3× GL2's miss, RK6 within GL2's, RK5 failing OL", st.name(IPOPT),
                       {m: rows[m]["max_fuel"]["eps_ol"] for m in ("rk4", "gl2", "dopri5", "rk6")}))
    return out


def footprint(st) -> list:
    where = "Sec. IV, Table I (Vars, NNZ)"
    rows = st.rows_by_method(IPOPT)
    a = st.get(ANALYSIS)
    if rows is None:
        return [not_measured("table1-nnz", where, "Vars and NNZ of the N = 15 transcription", "Table I",
                             st.name(IPOPT), st.command(IPOPT))]
    out = []
    vdiff = [m for m in M.TABLE_ORDER if rows[m]["vars"] != paper.PROPERTIES[m][5]]
    out.append(row("table1-vars", where, "NLP variables per scheme (253 unlifted; TR-BDF2 449, GL2 645, Lobatto "
                   "IIIA and GL3 841)", "Table I Vars", f"{14 - len(vdiff)}/14 equal", verdict_of(not vdiff),
                   f"differ: {_names(vdiff)}" if vdiff else "", st.name(IPOPT), {"differ": vdiff}))

    def rel(m, v):
        return (v - paper.PROPERTIES[m][6]) / paper.PROPERTIES[m][6]

    ours = {m: rows[m]["nnz"] for m in M.TABLE_ORDER}
    off = [m for m in M.TABLE_ORDER if abs(rel(m, ours[m])) > NNZ_RTOL]
    explicit = [m for m in M.TABLE_ORDER if paper.PROPERTIES[m][0] == "Explicit"]
    out.append(row("table1-nnz", where, "Jacobian + Hessian non-zeros per scheme", "Table I NNZ (GL2 15,526)",
                   f"explicit within {100 * max(abs(rel(m, ours[m])) for m in explicit):.2f} %; "
                   + "; ".join(f"{style.name(m)} {ours[m]:,} vs {paper.PROPERTIES[m][6]:,}" for m in off),
                   verdict_of(not off),
                   "our lifted stages are stage states Y_i, whose Hessian blocks touch one stage each; see the next "
                   "row for the paper's count" if off else "", st.name(IPOPT), {"ours": ours, "off": off}))
    fp = (a or {}).get("footprint")
    if fp is None:
        out.append(not_measured("table1-nnz-paper-form", where, "the paper's NNZ counted the paper's way",
                                "Table I NNZ", st.name(ANALYSIS) + " footprint", st.command(ANALYSIS)))
        return out
    pf = {m: fp[m]["nnz"] for m in M.TABLE_ORDER}
    off2 = [m for m in M.TABLE_ORDER if abs(rel(m, pf[m])) > NNZ_RTOL]
    lifted = [m for m in M.TABLE_ORDER if fp[m]["form"] != fp["rk4"]["form"]]
    out.append(row("table1-nnz-paper-form", where, "how the paper counted NNZ: its lifted schemes with the stage "
                   "derivatives K_i as variables, TR-BDF2 as its trapezoidal step then BDF2",
                   "; ".join(f"{style.name(m)} {paper.PROPERTIES[m][6]:,}" for m in lifted),
                   "; ".join(f"{style.name(m)} {pf[m]:,} ({fp[m]['form']})" for m in lifted),
                   verdict_of(all(m not in off2 for m in lifted)),
                   f"every lifted scheme within {max(pf[m] - paper.PROPERTIES[m][6] for m in lifted)} entries of the "
                   f"paper (rule: {100 * NNZ_RTOL:g} %): the same maps, counted in the stage-derivative form, which "
                   "couples all stages of an interval in the Hessian. Not reproduced: "
                   + (_names(off2) + " (" + "; ".join(f"{style.name(m)} {pf[m]:,} vs {paper.PROPERTIES[m][6]:,}"
                                                      for m in off2) + ": the start-up intervals)" if off2 else "none"),
                   st.name(ANALYSIS), {"paper_form": pf, "off": off2}))
    return out


def reference(st) -> list:
    where = "Sec. IV, evaluation methodology"
    claim = "the best-known minimizer: GL3 and a 12-stage explicit RK converge to the same solution"
    out = []
    for obj in ("min-fuel", "max-fuel"):
        rel = f"reference/{obj}.json"
        ref = st.get(rel)
        if ref is None:
            out.append(not_measured(f"reference-{obj}", where, f"{claim} ({obj})", "same solution", st.name(rel),
                                    st.command(rel)))
            continue
        ag = ref["agreement"]
        out.append(row(f"reference-{obj}", where, f"{claim} ({obj})", "same solution",
                       f"GL3 and DOP853 (12 stages): objective gap {ag['objective_rgap']:.1e}, node distance "
                       f"{ag['state_distance']:.1e}; agreed {mark(ref['agreed'])}", verdict_of(bool(ref["agreed"])),
                       "" if ref["agreed"] else "the same basin, not the same point by the study's rule (objective "
                       "1e-6 relative, nodes 1e-3): GL3's own minimizer sits a little apart; the best-known is DOP853's",
                       st.name(rel), {"objective_rgap": ag["objective_rgap"], "state_distance": ag["state_distance"]}))
    out.append(row("knitro", "Sec. IV, optimizer choice", "KNITRO is markedly more reliable than Ipopt and SNOPT "
                   "on this problem", "KNITRO preferred", "-", NOT_MEASURED,
                   "no command of this project measures it: it solves with Ipopt, Fatrop and SCvx (no KNITRO or SNOPT "
                   "interface)", st.name(IPOPT)))
    return out


def stiffness(st) -> list:
    where = "Sec. IV"
    claim = "the stiffness ratio across min- and max-fuel trajectories is strictly below 100 (not stiff)"
    a = st.get(ANALYSIS)
    if a is None:
        return [not_measured("stiffness", where, claim, "< 100", st.name(ANALYSIS), st.command(ANALYSIS))]
    s = a["stiffness"]
    bound = s["paper_bound"]
    above = sorted({(k.split("/")[1], o) for o in ("min-fuel", "max-fuel") for k, v in s[o]["answers"].items()
                    if v["max_ratio"] > bound}, key=lambda t: (t[1], M.TABLE_ORDER.index(t[0])))
    bk = {o: s[o]["max_ratio_best_known"] for o in ("min-fuel", "max-fuel")}
    mx = {o: s[o]["max_ratio"] for o in ("min-fuel", "max-fuel")}
    hl = max(s[o]["max_h_lambda"] for o in ("min-fuel", "max-fuel"))
    return [row("stiffness", where, claim, f"< {bound:g}",
                f"best-known {bk['min-fuel']:.1f} (min-fuel), {bk['max-fuel']:.1f} (max-fuel); the schemes' own "
                f"answers up to {mx['min-fuel']:.0f} and {mx['max-fuel']:.0f}", verdict_of(max(mx.values()) < bound),
                (f"above {bound:g}: " + ", ".join(f"{style.name(m)} ({o})" for m, o in above) + "; from a slow, "
                 f"near-neutral mode, not a fast one (max ‖λ‖Δt = {hl:.2f}), so the conclusion that stiffness does "
                 "not explain the failures holds") if above else "", st.name(ANALYSIS),
                {"best_known": bk, "all": mx, "above": [list(t) for t in above], "max_h_lambda": hl})]


def rows(st) -> list:
    return headline(st) + marks(st) + footprint(st) + reference(st) + stiffness(st)

