"""Section V and the conclusion: quaternion drift, the projection, LTE and its amplification, the divert
benchmark, and "GL2 is the best choice"."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ocp import methods as M

from compare import recommend, style
from compare.claims.table import DIFFERS, HOLDS, not_measured, row, verdict_of
from compare.fmt import mark

ANALYSIS, IPOPT, DIVERT = "analysis/analysis.json", "ipopt/table1.json", "divert/divert.json"
# Sec. V-A, Fig. 2: GL2's drift "up to roundoff 1e-12"; RK5's and Lobatto IIIA's "on the order of 1e-4"
ROUNDOFF = 1e-11
ORDER_1E4 = (3e-5, 3e-4)
# Sec. V-A, Fig. 3: "quat. normalization producing optimal and 2.6x lower objective value"
PAPER_PROJECTION_RATIO = 2.6
# Sec. V-C: RK5 "nearly an order of magnitude longer than GL2"; GL2 "up to twice the end-to-end solve speed
# of RK6" and "a substantially larger (x3) derivative footprint"; "similar iteration counts across maneuvers"
RK5_BLOWUP = 10.0
GL2_SPEEDUP = 2.0
FOOTPRINT = 3.0
# how close a ratio must be to the paper's factor to be the same factor; "similar" counts: max/min at most this
FACTOR_TOL = 0.25
SIMILAR = 1.5
SOLVERS = ("ipopt", "scvx", "fatrop")
LABEL = {"ipopt": "Ipopt", "scvx": "SCvx", "fatrop": "Fatrop"}


def drift(st) -> list:
    a, t1 = st.get(ANALYSIS), st.rows_by_method(IPOPT)
    where = "Sec. V-A, Fig. 2"
    if a is None:
        return [not_measured("drift", where, "quaternion-norm drift: GL2 at round-off, RK5 and Lobatto IIIA ~1e-4",
                             "1e-12; 1e-4", st.name(ANALYSIS), st.command(ANALYSIS))]
    q = {m: a["qnorm_drift"][m]["max_abs"] for m in M.TABLE_ORDER}
    out = [row("drift-gl2", where, "GL2 keeps ‖q‖ − 1 at round-off along the best-known max-fuel controls", "≈ 1e-12",
               f"{q['gl2']:.1e}", verdict_of(q["gl2"] < ROUNDOFF), f"rule: below {ROUNDOFF:g}", st.name(ANALYSIS),
               {"gl2": q["gl2"]})]
    for m in ("dopri5", "lobatto3a"):
        out.append(row(f"drift-{m}", where, f"{style.name(m)} drifts on the order of 1e-4", "≈ 1e-4", f"{q[m]:.2e}",
                       verdict_of(ORDER_1E4[0] <= q[m] <= ORDER_1E4[1]), "rule: within a factor 3 of 1e-4",
                       st.name(ANALYSIS), {m: q[m]}))
    if t1 is not None:
        opt = {m: bool(t1[m]["max_fuel"]["optim"]) for m in M.TABLE_ORDER}
        drifting = [m for m in M.TABLE_ORDER if q[m] >= ORDER_1E4[0]]
        exceptions = [m for m in drifting if opt[m]]
        out.append(row("drift-rk6", "Sec. V-A, Table I",
                       "drift in the quadratic invariant distorts the landscape (Lobatto IIIA), yet RK6 passes Optim",
                       "RK6 Optim ✓ (its drift not reported)",
                       f"RK6 drifts {q['rk6']:.2e} (RK5 {q['dopri5']:.2e}, Lobatto IIIA {q['lobatto3a']:.2e}); RK6 "
                       f"max-fuel Optim {mark(opt['rk6'])}; Optim ✓ only where the drift is at round-off: "
                       + ", ".join(f"{style.name(m)} {q[m]:.0e}" for m in M.TABLE_ORDER if opt[m]),
                       verdict_of(opt["rk6"]),
                       "RK6 drifts as much as the schemes the paper says drift misleads, and in ours it is misled too: "
                       f"no scheme drifting ≥ {ORDER_1E4[0]:g} passes Optim "
                       + (f"(exceptions: {', '.join(map(style.name, exceptions))})" if exceptions else "(no exception)")
                       + ", so the drift mechanism holds without an order-6 exemption; the paper's RK6 ✓ is the "
                       "outlier", [st.name(ANALYSIS), st.name(IPOPT)],
                       {"drift": q, "optim": opt, "exceptions": exceptions}))
    return out


def projection(st) -> list:
    a = st.get(ANALYSIS)
    where = "Sec. V-A, Fig. 3"
    if a is None or not a.get("projection", {}).get("ipopt"):
        return [not_measured("projection", where, "projection P∘Ψ remedies Lobatto IIIA, not RK4 and RK5",
                             "Lobatto ✓; RK4, RK5 no remedy", st.name(ANALYSIS), st.command(ANALYSIS))]
    pr = a["projection"]
    best = pr["best_known"]["m_final"]
    out = []

    def side(solver, m):
        c = pr.get(solver, {}).get(m) or {}
        return c.get("unprojected") or {}, c.get("projected") or {}

    u, p = side("ipopt", "lobatto3a")
    su, sp = side("scvx", "lobatto3a")
    out.append(row("proj-lobatto-optim", where, "projection brings Lobatto IIIA to the best-known minimizer",
                   "Optim × → ✓", f"Ipopt Optim {mark(u.get('optim'))} → {mark(p.get('optim'))}; SCvx "
                   f"{mark(su.get('optim'))} → {mark(sp.get('optim'))}", verdict_of(not u["optim"] and p["optim"]),
                   f"node distance of its minimizer to the best-known {u['basin_state_distance']:.3f} → "
                   f"{p['basin_state_distance']:.3f} (tolerance 0.05)", st.name(ANALYSIS),
                   {"basin_state_distance": [u["basin_state_distance"], p["basin_state_distance"]]}))
    ratios = pr["ipopt"]["lobatto3a"]["ratio_unprojected_over_projected"]
    shown = {k: v for k, v in ratios.items() if v is not None}
    near = {k: v for k, v in shown.items() if abs(v - PAPER_PROJECTION_RATIO) <= FACTOR_TOL * PAPER_PROJECTION_RATIO}
    out.append(row("proj-2.6x", where, "with the projection Lobatto IIIA's objective is 2.6× lower",
                   f"{PAPER_PROJECTION_RATIO:g}×", f"m_N unprojected/projected {ratios['m_final']:.4f}×, fuel used "
                   f"{ratios['fuel_used']:.4f}×; largest ratio of any measure: "
                   + max(((k, v) for k, v in shown.items()), key=lambda kv: max(kv[1], 1 / kv[1]))[0]
                   + f" {max(max(v, 1 / v) for v in shown.values()):.2f}×", verdict_of(bool(near)),
                   "no measured quantity shows 2.6×: the two minimizers' m_N differ in the fourth decimal" if not near
                   else "within a quarter of 2.6×: " + ", ".join(near), st.name(ANALYSIS), {"ratios": shown}))
    out.append(row("proj-lobatto-m", where, "the projected Lobatto IIIA answer is the better (lower-m_N) one",
                   "lower objective", f"m_N {u['m_final']:.6f} → {p['m_final']:.6f} (best-known {best:.6f}); objective "
                   f"gap {u['objective_gap']:.1e} → {p['objective_gap']:.1e}",
                   verdict_of(p["m_final"] < u["m_final"]),
                   "the projection moves m_N away from the best-known: Optim turns ✓ because the minimizer moves into "
                   "the best-known basin (node distance), while its objective gets worse (both within Optim's 1e-3)"
                   if p["m_final"] >= u["m_final"] else "", st.name(ANALYSIS),
                   {"m_final": [u["m_final"], p["m_final"]], "best_known": best}))
    for m in ("rk4", "dopri5"):
        u, p = side("ipopt", m)
        if not p:
            continue
        out.append(row(f"proj-{m}-ol", where, f"projection does not remedy {style.name(m)}: its truncation error alone "
                       "breaks open-loop replay", "OL stays ×", f"OL {mark(u['ol'])} → {mark(p['ol'])} (ε_OL "
                       f"{u['eps_ol']:.1e} → {p['eps_ol']:.1e})", verdict_of(not p["ol"]), "", st.name(ANALYSIS),
                       {"eps_ol": [u["eps_ol"], p["eps_ol"]]}))
        out.append(row(f"proj-{m}-optim", where, f"… nor {style.name(m)}'s optimization outcome",
                       "no remedy (Optim stays ×)", f"Optim {mark(u['optim'])} → {mark(p['optim'])} (basin node "
                       f"distance {u['basin_state_distance']:.3f} → {p['basin_state_distance']:.3f}; m_N "
                       f"{u['m_final']:.6f} → {p['m_final']:.6f})", verdict_of(not p["optim"]),
                       "the projection does remedy Optim: like Lobatto IIIA's, its minimizer moves into the best-known "
                       "basin; only OL stays ×" if p["optim"] else "", st.name(ANALYSIS),
                       {"basin_state_distance": [u["basin_state_distance"], p["basin_state_distance"]]}))
    return out


def lte(st) -> list:
    """The per-step and global-error claims as `analyze` measured and judged them (analysis.json claims)."""
    a = st.get(ANALYSIS)
    where = "Sec. V-B, Fig. 4"
    if a is None:
        return [not_measured("lte", where, "RK4's per-step error ~5× GL2's; RK5 comparable to GL2", "5×; comparable",
                             st.name(ANALYSIS), st.command(ANALYSIS))]
    by_id = {c["id"]: c for c in a["claims"]}
    out = []
    for cid in ("lte-rk4-gl2", "lte-rk5-gl2", "lte-remainder", "gte-rk5"):
        c = by_id.get(cid)
        if c is None:
            continue
        verdict = {True: HOLDS, False: DIFFERS, None: DIFFERS}[c["holds"]]
        reason = c["note"] if c["holds"] is not False else (c["note"] or "")
        if c["holds"] is None:
            reason = "partly: " + reason
        out.append(row(cid, where if cid != "gte-rk5" else "Sec. V-B", c["claim"], c["paper"], c["ours"], verdict,
                       reason, st.name(ANALYSIS)))
    t1 = st.rows_by_method(IPOPT)
    if t1 is not None:
        r5, r6 = t1["dopri5"]["max_fuel"], t1["rk6"]["max_fuel"]
        explicit_ol = [m for m in ("rk38", "rk4", "dopri5", "rk6") if t1[m]["max_fuel"]["ol"]]
        out.append(row("rk5-ol", "Sec. V-B", "RK5, though its per-step errors match GL2's, misses under replay; "
                       "only RK6 lands among the explicit schemes", "RK5 severe miss; RK6 needed",
                       f"RK5 ε_OL {r5['eps_ol']:.1e} ({mark(r5['ol'])}), RK6 {r6['eps_ol']:.1e} ({mark(r6['ol'])}); "
                       f"explicit schemes landing: {', '.join(map(style.name, explicit_ol)) or 'none'}",
                       verdict_of(not r5["ol"] and explicit_ol == ["rk6"]),
                       "RK5's miss is 3× the tolerance, not orders of magnitude", st.name(IPOPT),
                       {"eps_ol": {"dopri5": r5["eps_ol"], "rk6": r6["eps_ol"]}}))
    return out


def _divert(st):
    d = st.get(DIVERT)
    if d is None:
        return None
    out = {}
    for r in d:
        out.setdefault((r["solver"], r["method"]), []).append(r)
    for v in out.values():
        v.sort(key=lambda r: r["distance"])
    return out


def _ratio(recs, solver, a, b, key="wall_s"):
    """Per site a's over b's (a list of (site, ratio))."""
    ra = {r["site"]: r.get(key) for r in recs.get((solver, a), [])}
    rb = {r["site"]: r.get(key) for r in recs.get((solver, b), [])}
    return [(s, ra[s] / rb[s]) for s in ra if ra[s] and rb.get(s)]


def divert(st) -> list:
    where = "Sec. V-C, Fig. 6"
    recs = _divert(st)
    if recs is None:
        return [not_measured("divert", where, "the lateral-divert claims", "RK5 ~10× GL2; GL2 ~2× RK6",
                             st.name(DIVERT), st.command(DIVERT))]
    solvers = [n for n in SOLVERS if (n, "gl2") in recs]
    src = st.name(DIVERT)
    out = []

    def per(fn):
        return {n: fn(n) for n in solvers}

    blow = per(lambda n: _ratio(recs, n, "dopri5", "gl2"))
    far = {n: r[-1] for n, r in blow.items() if r}
    it5 = per(lambda n: [r["iterations"] for r in recs[(n, "dopri5")]])
    out.append(row("divert-rk5-blowup", where, "RK5 blows up at larger diverts: prohibitive iterations, nearly 10× "
                   "GL2's time", "~10× at large diverts",
                   "; ".join(f"{LABEL[n]}: RK5/GL2 wall {far[n][1]:.2f}× at {far[n][0]}, max "
                             f"{max(blow[n], key=lambda t: t[1])[1]:.2f}× ({max(blow[n], key=lambda t: t[1])[0]}); "
                             f"RK5 iterations {min(it5[n])}-{max(it5[n])}" for n in solvers),
                   verdict_of(any(v[1] >= RK5_BLOWUP * (1 - FACTOR_TOL) for v in far.values())),
                   "not reproduced under any of our solvers: RK5 is feasible at every site and its largest ratio, "
                   "Fatrop's at the nearest site, is no large-divert blow-up", src,
                   {"rk5_over_gl2_wall": blow}))
    feas = per(lambda n: {m: sum(1 for r in recs[(n, m)] if r["feasible"]) for m in ("gl2", "rk6")})
    out.append(row("divert-feasible", where, "GL2 and RK6 are feasible at all six sites", "6/6 each",
                   "; ".join(f"{LABEL[n]}: GL2 {feas[n]['gl2']}/6, RK6 {feas[n]['rk6']}/6" for n in solvers),
                   verdict_of(all(v == 6 for f in feas.values() for v in f.values())), "", src, {"feasible": feas}))

    def mean(n, m, k):
        return float(np.mean([r[k] for r in recs[(n, m)] if r.get(k) is not None]))

    fewer = per(lambda n: (mean(n, "gl2", "iterations"), mean(n, "rk6", "iterations"), mean(n, "gl2", "eval_s"),
                           mean(n, "rk6", "eval_s")))
    out.append(row("divert-gl2-fewer", where, "GL2 needs fewer iterations and much less function-evaluation time "
                   "than RK6", "fewer; significantly less",
                   "; ".join(f"{LABEL[n]}: iterations {v[0]:.1f} vs {v[1]:.1f}, eval {v[2]:.3f} vs {v[3]:.3f} s"
                             for n, v in fewer.items()),
                   verdict_of(all(v[0] < v[1] and v[2] < v[3] for v in fewer.values())),
                   "means over the six sites (GL2 vs RK6)", src, {"gl2_rk6": fewer}))
    t1, a = st.rows_by_method(IPOPT), st.get(ANALYSIS)
    if t1 is not None:
        ours = t1["gl2"]["nnz"] / t1["rk6"]["nnz"]
        pf = (a or {}).get("footprint")
        pform = pf["gl2"]["nnz"] / pf["rk6"]["nnz"] if pf else None
        out.append(row("divert-footprint", "Sec. V-C, Table I", "GL2's derivative footprint is ~3× RK6's", "×3",
                       f"{ours:.2f}× ({t1['gl2']['nnz']:,} / {t1['rk6']['nnz']:,})"
                       + (f"; counted the paper's way {pform:.2f}×" if pform else ""),
                       verdict_of(abs(ours - FOOTPRINT) <= FACTOR_TOL * FOOTPRINT),
                       "our transcription lifts GL2's stage states, a sparser Hessian than the paper's stage "
                       "derivatives; the 3× is the paper's counting (row table1-nnz-paper-form), and the NLP solved "
                       "here is the 2.17× one", [st.name(IPOPT), st.name(ANALYSIS)], {"ours": ours, "paper_form": pform}))
    speed = per(lambda n: _ratio(recs, n, "rk6", "gl2"))
    ok = {n: max(v[1] for v in r) for n, r in speed.items()}
    out.append(row("divert-gl2-2x", where, "GL2 reaches up to twice the end-to-end solve speed of RK6", "up to 2×",
                   "; ".join(f"{LABEL[n]}: RK6/GL2 wall max {ok[n]:.2f}× ({max(speed[n], key=lambda t: t[1])[0]}), "
                             f"min {min(v[1] for v in speed[n]):.2f}×, GL2 faster at "
                             f"{sum(1 for v in speed[n] if v[1] > 1)}/{len(speed[n])}" for n in solvers),
                   verdict_of(all(abs(v - GL2_SPEEDUP) <= FACTOR_TOL * GL2_SPEEDUP for v in ok.values())),
                   "depends on the solver: " + ", ".join(
                       f"{LABEL[n]} " + ("about 2×" if abs(v - GL2_SPEEDUP) <= FACTOR_TOL * GL2_SPEEDUP else
                                         "GL2 slower" if v < 1 else f"{v:.1f}×") for n, v in ok.items())
                   + f" (rule: the largest per-site ratio within {100 * FACTOR_TOL:g} % of 2×)", src,
                   {"rk6_over_gl2_wall": speed}))
    spread = per(lambda n: [r["iterations"] for r in recs[(n, "gl2")]])
    six = per(lambda n: [r["iterations"] for r in recs[(n, "rk6")]])
    sim = {n: max(v) / min(v) for n, v in spread.items()}
    out.append(row("divert-gl2-similar", where, "GL2 keeps similar iteration counts across the six manoeuvres",
                   "similar", "; ".join(f"{LABEL[n]}: GL2 {min(v)}-{max(v)} ({sim[n]:.1f}×), RK6 {min(six[n])}-"
                                         f"{max(six[n])}" for n, v in spread.items()),
                   verdict_of(all(v <= SIMILAR for v in sim.values())),
                   f"rule: max/min at most {SIMILAR:g}; holds under " + (", ".join(LABEL[n] for n, v in sim.items()
                                                                               if v <= SIMILAR) or "no solver")
                   + ", and GL2's spread is no narrower than RK6's", src, {"gl2_iterations": spread}))
    tf = per(lambda n: [r["t_final"] for r in recs[(n, "gl2")]])
    mono = {n: bool(np.all(np.diff(v) > 0)) for n, v in tf.items()}
    out.append(row("divert-longer", where, "a larger divert flies longer, so the physical step s·h grows",
                   "t_f grows with the divert", "; ".join(f"{LABEL[n]} GL2 t_f {v[0]:.2f} → {v[-1]:.2f}"
                                                          + ("" if mono[n] else " (not monotone)") for n, v in tf.items()),
                   verdict_of(all(mono.values())), "" if all(mono.values()) else
                   "monotone under " + ", ".join(LABEL[n] for n in mono if mono[n]) + "; "
                   + ", ".join(LABEL[n] for n in mono if not mono[n]) + " lands the nearest site at another, longer "
                   "minimizer", src, {"t_final": tf}))
    return out


def conclusion(st) -> list:
    where = "Sec. V-C, Conclusion"
    claim = "GL2 is the most suitable transcription across all studies (more reliable and efficient than RK4/5/6)"
    results = st.results
    try:
        ev = recommend.evidence(st.get(IPOPT)["meta"]["problem"]["nodes"] if st.get(IPOPT) else 15, "max-fuel",
                                "ipopt", Path(results), recommend.load_config())
    except (recommend.MissingSweep, ValueError) as exc:
        return [not_measured("conclusion-gl2", where, claim, "GL2", st.name("mesh/mesh.json") + f" ({exc})",
                             "python -m compare mesh")]
    res = recommend.recommend(ev)
    by = {r["method"]: r for r in ev["rows"]}
    best = res["recommended"]["method"] if res["recommended"] else None

    def disp(m):
        d = by[m].get("dispersion")
        return f"{100 * d['pass_rate']:.1f} %" if d else "-"

    def ms(m):
        w = by[m].get("warm_solve_s")
        return f"{1000 * w['median']:.0f} ms" if w else "-"

    srcs = sorted({v for v in ev["sources"].values() if v})
    return [row("conclusion-gl2", where, claim, "GL2",
                f"`recommend`: {style.name(best) if best else 'none'}; GL2 "
                + ("; ".join(by["gl2"]["fails"]) or "passes") + f". Dispersion pass GL2 {disp('gl2')}, RK6 "
                f"{disp('rk6')}, RK4 {disp('rk4')}; warm solve GL2 {ms('gl2')}, RK4 {ms('rk4')}, RK5 {ms('dopri5')}, "
                f"RK6 {ms('rk6')}, GL3 {ms('gl3')}", verdict_of(best == "gl2"),
                "GL2 is cheaper than RK4/5/6 and passes Table I where they do not, but over 200 dispersed max-fuel "
                "starts it lands only about half the time: the cheapest scheme that passes every test is "
                + (style.name(best) if best else "none"), [s.replace(str(results), results.name) for s in srcs],
                {"recommended": best, "gl2_fails": by["gl2"]["fails"]})]


def rows(st) -> list:
    return drift(st) + projection(st) + lte(st) + divert(st) + conclusion(st)
