"""The analysis' report: the claim table (each Section V claim of the paper beside our number, with its
verdict) and `analysis.md`, both made from the measured parts and the projected cases alone.
"""
from __future__ import annotations

import numpy as np

from ocp import methods as M

from compare import fmt
from compare.judge.validate import load_validation

def _ids(d: dict) -> list:
    """The scheme entries of a part, in Table I order (parts also carry their conventions as other keys)."""
    return [m for m in M.TABLE_ORDER if m in d]


# --- claims ------------------------------------------------------------------------------------------
# the analysis writes a missing number as an em dash
NONE = "—"


def claims(a: dict) -> list:
    q, lte, gte, st, pr = a["qnorm_drift"], a["lte"], a["gte"], a["stiffness"], a["projection"]
    out = []

    def add(cid, claim, paper, ours, holds, note=""):
        out.append({"id": cid, "claim": claim, "paper": paper, "ours": ours, "holds": holds, "note": note})

    g2 = q["gl2"]["max_abs"]
    add("drift-gl2", "GL2 keeps ‖q‖ − 1 at round-off along the max-fuel controls (Fig. 2)", "≈ 1e-12",
        f"{g2:.1e} (max over nodes)", bool(g2 < 1e-11))
    for mid in ("dopri5", "lobatto3a"):
        v = q[mid]["max_abs"]
        add(f"drift-{mid}", f"{M.get(mid).name} drifts by about 1e-4 (Fig. 2)", "≈ 1e-4", f"{v:.1e}",
            bool(3e-5 <= v <= 3e-4), "order of magnitude: within a factor 3 of 1e-4")
    ip = pr.get("ipopt", {})
    lob = ip.get("lobatto3a")
    if lob and lob.get("projected") and lob.get("unprojected"):
        u, p = lob["unprojected"], lob["projected"]
        ratios = lob["ratio_unprojected_over_projected"]
        shown = {k: v for k, v in ratios.items() if v is not None}
        near = [k for k, v in shown.items() if 2.0 <= v <= 3.2]
        add("proj-lobatto-optim", "Projection P∘Ψ brings Lobatto IIIA to the best-known optimum (Fig. 3, Ipopt)",
            "Optim ✓ with projection, × without",
            f"Optim {'✓' if p['optim'] else '×'} projected, {'✓' if u['optim'] else '×'} unprojected",
            bool(p["optim"] and not u["optim"]))
        add("proj-lobatto-2.6x", "Projection gives a 2.6× lower objective for Lobatto IIIA", "2.6×",
            "; ".join(f"{k} {v:.5g}×" for k, v in shown.items()) + " (unprojected / projected)",
            bool(near), ("quantities within [2.0, 3.2]×: " + ", ".join(near)) if near else
            "no measured quantity shows 2.6×; the objective (m_N) differs by "
            f"{abs(u['m_final'] - p['m_final']):.2e}")
    for mid in ("rk4", "dopri5"):
        c = ip.get(mid)
        if c and c.get("projected"):
            p = c["projected"]
            add(f"proj-{mid}", f"Projection does not remedy {M.get(mid).name} (OL still fails)", "no remedy",
                f"projected: OL {'✓' if p['ol'] else '×'} (ε_OL = {fmt.num(p['eps_ol'], '.2e', NONE)}), "
                f"Optim {'✓' if p['optim'] else '×'}, Ref OL ε = {fmt.num(p['eps_ref_ol'], '.2e', NONE)}",
                bool(not p["ol"]),
                f"OL still fails, but Optim is remedied: the scheme's own minimizer in the best-known basin moves from "
                f"{fmt.num(c['unprojected'].get('basin_state_distance'), '.3f', NONE)} to {fmt.num(p.get('basin_state_distance'), '.3f', NONE)} "
                "(max node distance) of the best-known one")
    r4, g2l, r5 = (np.array(lte[m]["per_step"]) for m in ("rk4", "gl2", "dopri5"))
    early = r4[:3] / g2l[:3]
    add("lte-rk4-gl2", "RK4's per-step error reaches ~5× GL2's at early nodes (Fig. 4)", "≈ 5×",
        "RK4/GL2 on intervals 1-3: " + ", ".join(f"{v:.1f}×" for v in early) +
        f"; max over all intervals {np.max(r4 / g2l):.1f}×", bool(3.0 <= early.max() <= 8.0))
    med = float(np.median(r5 / g2l))
    add("lte-rk5-gl2", "RK5's per-step errors are comparable to GL2's (Fig. 4)", "comparable",
        f"RK5/GL2 median {med:.2f}×, range {np.min(r5 / g2l):.2f}–{np.max(r5 / g2l):.2f}×",
        bool(0.2 <= med <= 5.0))
    rel = {m: float(np.median(lte[m]["estimate_relative_error"])) for m in ("rk4", "gl2", "dopri5")}
    add("lte-remainder", "The h^5 estimate differs visibly from the true error (higher-order remainder)",
        "visible gap", "median ‖est − true‖ / ‖true‖: " + ", ".join(f"{M.get(m).name.split(' (')[0]} {v:.2f}"
                                                                    for m, v in rel.items()),
        bool(min(rel.values()) > 0.1), "on this mesh the step is far from the asymptotic regime")
    bk_ok = max(st[o]["max_ratio_best_known"] for o in ("min-fuel", "max-fuel")) < st["paper_bound"]
    all_ok = max(st[o]["max_ratio"] for o in ("min-fuel", "max-fuel")) < st["paper_bound"]
    hl = max(st[o]["max_h_lambda"] for o in ("min-fuel", "max-fuel"))
    add("stiffness", "Stiffness ratio below 100 on min- and max-fuel trajectories", "< 100 everywhere",
        f"best-known: max {st['min-fuel']['max_ratio_best_known']:.1f} (min-fuel), "
        f"{st['max-fuel']['max_ratio_best_known']:.1f} (max-fuel); over all stored answers "
        f"{st['min-fuel']['max_ratio']:.0f} and {st['max-fuel']['max_ratio']:.0f}; max ‖λ‖Δt = {hl:.2f}",
        True if all_ok else (None if bk_ok else False),
        "" if all_ok else "the ratios above 100 come from a slow, near-neutral mode (‖λ‖ of 1e-3 to 1e-2) on some schemes' own answers, "
        "not from a fast one: the fastest mode has ‖λ‖Δt of about one step, so no mode forces small steps")
    amp0 = np.array([gte[m]["amplification"][0] for m in _ids(gte)])
    spread = float((amp0.max() - amp0.min()) / amp0.min())
    g5, gg = gte["dopri5"], gte["gl2"]
    gr = gte["gl2"]["amplification_by_group"]
    b5, bg = (lte[m]["per_step_by_group"] for m in ("dopri5", "gl2"))
    add("gte-rk5", "RK5 misses where GL2 lands because its local defects are amplified more over the N nodes "
        "(paper: future work)", "disproportionate amplification by the map",
        f"predicted miss RK5 {g5['predicted_eps']:.2e} vs GL2 {gg['predicted_eps']:.2e} (nonlinear "
        f"{g5['nonlinear_eps']:.2e} vs {gg['nonlinear_eps']:.2e}); interval 1 alone: {g5['contribution'][0]:.2e} vs "
        f"{gg['contribution'][0]:.2e}; ‖P_r T_1‖ equal for all maps to {spread:.1%}", None,
        "the amplification is the flow's, not the map's: from interval 1 a defect in r reaches the landing point "
        f"×{gr['r'][0]:.0f}, in v ×{gr['v'][0]:.0f}, in q ×{gr['q'][0]:.0f}, in ω ×{gr['omega'][0]:.0f}. RK5's interval-1 "
        f"defect lies in v and ω ({b5['v'][0]:.1e}, {b5['omega'][0]:.1e}; r {b5['r'][0]:.1e}), GL2's mostly in r "
        f"({bg['r'][0]:.1e}; v {bg['v'][0]:.1e}, ω {bg['omega'][0]:.1e}): the direction of the defect, not its "
        "2-norm, decides the miss")
    return out


# --- markdown ----------------------------------------------------------------------------------------
def markdown(a: dict) -> str:
    mark = {True: "✓ holds", False: "✗ does not hold", None: "partly"}
    L = ["# Why schemes fail: the paper's Section V, measured", "",
         "Generated by `python -m compare analyze`; every number is in `analysis.json`.", "",
         "| claim | paper | ours | verdict | note |", "|---|---|---|---|---|"]
    for c in a["claims"]:
        L.append(f"| {c['claim']} | {c['paper']} | {c['ours']} | {mark[c['holds']]} | {c['note']} |")
    q = a["qnorm_drift"]
    L += ["", "## Quaternion-norm drift (`qnorm_drift.png`)", "",
          "Max |‖q_k‖ − 1| over the nodes, best-known max-fuel controls through each scheme's own map:", "",
          "| scheme | max abs drift |", "|---|---|"]
    for mid in M.TABLE_ORDER:
        L.append(f"| {M.get(mid).name} | {q[mid]['max_abs']:.2e} |")
    L.append(f"| adaptive replay | {q['adaptive_replay']['max_abs']:.2e} |")
    L += ["", "## Projection P∘Ψ (`projection_3d_<solver>.png`)", "",
          "| solver | scheme | projected from | m_N unproj. → proj. | fuel used | objective gap | basin node distance | ε_OL | Optim | Ref OL ε |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for solver in ("ipopt", "scvx"):
        for key, c in a["projection"].get(solver, {}).items():
            u, p = c.get("unprojected") or {}, c.get("projected") or {}

            def pair(k, spec=".2e"):
                return f"{fmt.num(u.get(k), spec, NONE)} → {fmt.num(p.get(k), spec, NONE)}"

            def om(d):
                return fmt.mark(d.get("optim"), empty=NONE)

            L.append(f"| {solver} | {key} | {c['start']} | {pair('m_final', '.6f')} | {pair('fuel_used', '.6f')} | "
                     f"{pair('objective_gap')} | {pair('basin_state_distance', '.3f')} | {pair('eps_ol')} | {om(u)} → {om(p)} | {pair('eps_ref_ol')} |")
    for key, c in a["projection"].get("scvx", {}).items():
        v = c.get("vs_ipopt_projected")
        if v:
            L += ["", f"SCvx {key} against Ipopt's projected {key.split(' ')[0]}: objective within "
                  f"{v['objective_gap']:.1e}, nodes {v['state_distance']:.3f} apart (same point by the study's rule: "
                  f"{'yes' if v['same_point'] else 'no'})."]
    bk = a["projection"]["best_known"]
    L += ["", f"Best-known: m_N = {bk['m_final']:.6f}, fuel used {bk['fuel_used']:.6f}. Objective gap = "
          "|J − J_best| / |J_best| of the answer. The unprojected side is always the study's multi-start case; "
          "a projected case 'from best-known' is one warm start from the best-known minimizer, so that row "
          "compares a warm start with a multi-start answer. Basin node distance: max node distance (mirror-aligned) "
          "between the scheme's own minimizer in the best-known basin and the best-known one; Optim needs it "
          f"≤ {load_validation()['optim_basin_state_tol']:g} and the objective gap ≤ "
          f"{load_validation()['optim_basin_objective_rtol']:g}."]
    lte = a["lte"]
    L += ["", "## Per-step local error (`lte.png`)", "",
          f"Norm: {lte['norm']}; {lte['sign']}; field {lte['field']}.", "",
          "| scheme | order p | max true | max h^(p+1) estimate | median ‖est − true‖ / ‖true‖ |", "|---|---|---|---|---|"]
    for mid in _ids(lte):
        d = lte[mid]
        L.append(f"| {M.get(mid).name} | {d['order']} | {max(d['per_step']):.2e} | {max(d['estimate']):.2e} | "
                 f"{np.median(d['estimate_relative_error']):.2f} |")
    sp = lte["interval_min_speed"]
    g3 = np.array(lte["gl3"]["per_step"])
    k3 = int(np.argmax(g3))
    L += ["", "The principal term on the rocket field as the step is halved from h = 1/14 (relative deviation "
          "‖est − true‖ / ‖true‖ of one step from the true state; it must fall like h):", "",
          "| scheme | interval | " + " | ".join(f"h/{2 ** j}" if j else "h" for j in range(6)) + " |",
          "|---|---|" + "---|" * 6]
    for mid, per in lte["estimate_convergence"].items():
        for k, d in per.items():
            L.append(f"| {M.get(mid).name} | {k} | " + " | ".join(f"{v:.3f}" for v in d["relative_deviation"]) + " |")
    e3 = np.array(lte["gl3"]["estimate"])
    L += ["", f"GL3's largest one-step error is on interval {k3 + 1}, {g3[k3] / np.median(g3):.0f}× its median and "
          f"{g3[k3] / e3[k3]:.0f}× its own principal h^7 term there, so higher-order terms dominate that step. It "
          f"coincides with the lowest interior speed of the trajectory, {sp[k3]:.3f} inside that interval (per-interval "
          "minima in `analysis.json` lte.interval_min_speed), where the drag ‖v‖v, only C¹ at v = 0, has large "
          "higher derivatives.", "",
          "BDF4 and BDF6 are multistep: their error is not a one-step B-series, so they appear in the drift only. "
          "The paper's Definition 1 writes δ = Φ − Ψ (exact − numerical) while its B-series formula has "
          "Φ(t) − 1/γ(t), i.e. numerical − exact; we use the latter throughout (the norms do not depend on it)."]
    st = a["stiffness"]
    L += ["", "## Stiffness (`stiffness.png`)", "", st["definition"], "",
          "| objective | max ratio (all) | best-known | best-known, decaying modes | max ‖λ‖Δt | max Re λ |",
          "|---|---|---|---|---|---|"]
    for o in ("min-fuel", "max-fuel"):
        d = st[o]
        L.append(f"| {o} | {d['max_ratio']:.1f} | {d['max_ratio_best_known']:.1f} | "
                 f"{fmt.num(d['max_ratio_decaying_best_known'], '.1f', NONE)} | {d['max_h_lambda']:.2f} | {d['max_real_part']:.3f} |")
    g = a["gte"]
    L += ["", "## Global-error amplification (`gte.png`)", "",
          "| scheme | predicted miss | nonlinear miss | Ref OL (study) | coherence | ‖P_r T_1‖ | miss from r, v, q, ω defects |",
          "|---|---|---|---|---|---|---|"]
    for mid in _ids(g):
        d = g[mid]
        mg = d["miss_by_group"]
        L.append(f"| {M.get(mid).name} | {d['predicted_eps']:.2e} | {d['nonlinear_eps']:.2e} | "
                 f"{fmt.num(d['measured_eps'], '.2e', NONE)} | {d['coherence']:.2f} | {d['amplification'][0]:.1f} | "
                 f"{mg['r']:.1e}, {mg['v']:.1e}, {mg['q']:.1e}, {mg['omega']:.1e} |")
    L += ["", "Coherence = |Σ_k P_r T_k δ_k| / Σ_k |P_r T_k δ_k| (1: every defect pushes the landing point the same "
          f"way). The best-known node and the true flow differ by {g['best_known_vs_true_terminal']:.1e} at touchdown "
          "(the reference scheme's own error), which is why the Ref OL column and the nonlinear miss differ slightly.",
          ""]
    return "\n".join(L)
