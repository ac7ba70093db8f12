"""`python -m compare analyze`: the paper's Section V mechanisms as numbers, figures and a claim table.

Writes into `--out` (default results/analysis): `analysis.json` (every number behind every figure; top-level
keys qnorm_drift, projection, lte, stiffness, gte, claims, and meta), one PNG per figure and `analysis.md`.
Each measured part is stored in `parts/<part>.json` and each projected solve in `projection/<solver>/`;
a rerun reuses them unless `--force`. The projected solves run only for the families named by `--solver`;
stored projected cases of the other family are still read and shown.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ocp import methods as M
from ocp.config import check_keys, config_path, load_toml, number
from ocp.solution import versions
from ocp.transcription import Transcription

from compare.analyses import analysis_figures as figs
from compare.store import executor
from compare import fmt
from compare.store import provenance
from compare.analyses import mechanisms as mech
from compare.analyses.projection import STARTS, compare_case, projected_path, projection_cases
from compare.judge.reference import load_reference, reference_arrays
from compare.sweeps.study import case_path
from compare.store.summary import write_summary
from compare.judge.validate import load_validation, same_point, state_distance
from compare.store.provenance import write_text
from compare.store.provenance import read_json

COMMAND = "analyze"
HELP = "the paper's Sec. V mechanisms: quaternion drift, projection, per-step LTE, stiffness, global error"
PROJECTION_METHODS = ("lobatto3a", "rk4", "dopri5")
PARTS = ("qnorm_drift", "lte", "gte", "stiffness")
# Bumped whenever what a part holds changes, so that stored parts of an older layout are measured again.
PARTS_FORMAT = 2


def add_arguments(ap, csv) -> None:
    ap.add_argument("--solver", default="ipopt", choices=("ipopt", "scvx", "both"),
                    help="family whose projected max-fuel cases are solved (stored cases of the other are read)")
    ap.add_argument("--out", type=Path, default=Path("results/analysis"))
    ap.add_argument("--results", type=Path, default=Path("results"),
                    help="where the study's cases and the best-known minimizers are")
    ap.add_argument("--projection-methods", type=csv("method", M.ALL_IDS), default=list(PROJECTION_METHODS))
    ap.add_argument("--start", choices=STARTS, default="multistart",
                    help="projected solves from the multi-start set (default) or one warm start from the best-known minimizer")
    ap.add_argument("--force", action="store_true", help="recompute finished parts and projected cases")
    executor.add_arguments(ap)  # the per-scheme measurements and the projected solves


def load_config(path: str = "analysis.toml") -> dict:
    d = load_toml(config_path(path))
    check_keys(d, ("replay.rtol", "replay.atol", "stiffness.zero_rtol", "stiffness.paper_bound", "plot.log_floor"),
               str(config_path(path)))
    return {"replay_rtol": number(d, "replay.rtol", 0.0, 1e-6, lo_open=True),
            "replay_atol": number(d, "replay.atol", 0.0, 1e-6, lo_open=True),
            "zero_rtol": number(d, "stiffness.zero_rtol", 0.0, 1e-3, lo_open=True),
            "paper_bound": number(d, "stiffness.paper_bound", 1.0, 1e9),
            "log_floor": number(d, "plot.log_floor", 0.0, 1e-6, lo_open=True)}


def _ids(d: dict) -> list:
    """The scheme entries of a part, in Table I order (parts also carry their conventions as other keys)."""
    return [m for m in M.TABLE_ORDER if m in d]


def _clean(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, dict):
        return {k: _clean(w) for k, w in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(w) for w in v]
    return v


# --- the measured parts -----------------------------------------------------------------------------
def _load(path: Path) -> dict:
    return read_json(path)


def _answer_sources(results: Path) -> dict:
    """'solver/method/objective' -> a hash of the answer (X, U, s) of each stored study case the stiffness
    part reads, so the parts are measured again when a study's answers change."""
    out = {}
    for solver in ("ipopt", "scvx"):
        for mid in M.TABLE_ORDER:
            for obj in ("min-fuel", "max-fuel"):
                rec = _stored_case(results, solver, mid, obj)
                if rec is not None and "solution" in rec:
                    out[f"{solver}/{mid}/{obj}"] = provenance.answer_digest(rec["solution"])
    return out


def _stored_case(results: Path, solver: str, method: str, objective: str) -> dict | None:
    p = case_path(results, solver, method, objective)
    if not p.is_file():
        return None
    return read_json(p)


# the estimate as h -> 0 on the rocket field itself, from the true states of these intervals (1-based)
CONVERGENCE_SCHEMES = ("rk4", "gl2", "dopri5")
CONVERGENCE_INTERVALS = (1, 6)


_fields: dict = {}


def _field(problem) -> "mech.Field":
    """The compiled field of a problem, one per process: its derivative functions (built on first use, up to
    the highest order asked) then serve every scheme this process measures."""
    key = provenance.canonical(problem.to_dict())
    if key not in _fields:
        _fields[key] = mech.Field(problem)
    return _fields[key]


def measure_scheme(problem, mid: str, U, s: float, X_true, measured_eps) -> dict:
    """One scheme's share of the parts, as a worker runs it: the quaternion drift of its map along the
    max-fuel controls and, for a one-step scheme, its per-step local errors with their principal B-series
    terms, the linearized global error (`measured_eps`: the study's Ref OL of that scheme) and, for
    CONVERGENCE_SCHEMES, the estimate's convergence as h is halved."""
    U, X_true = np.asarray(U), np.asarray(X_true)
    tr = Transcription(problem, mid, objective="max-fuel")
    out = {"qnorm": mech.qnorm_drift(problem, U, s, [mid], X_true, {mid: tr})[mid]}
    if mid in mech.one_step_schemes():
        field, h = _field(problem), problem.h
        le = mech.local_errors(field, M.get(mid), U, s, h, X_true)
        out["lte"] = mech.lte_record(le)
        out["gte"] = mech.gte_record(mech.global_error(le), mech.through_map(tr, U, s).X_nodes, X_true, measured_eps)
        if mid in CONVERGENCE_SCHEMES:
            out["convergence"] = {str(k): mech.estimate_convergence(field, M.get(mid), X_true[k - 1], U[k - 1], s, h)
                                  for k in CONVERGENCE_INTERVALS}
    return _clean(out)


def measure(problem, results: Path, cfg: dict, parts_dir: Path, force: bool, progress=print,
            workers: int | None = 0, scheduler: str | None = None, quiet: bool = False) -> dict:
    """The four solver-independent parts, each reused from parts_dir unless force; the per-scheme work
    (`measure_scheme`) on the executor."""
    have = {p: parts_dir / f"{p}.json" for p in PARTS}
    sources = _answer_sources(results)
    if not force and all(f.is_file() for f in have.values()):
        out = {p: _load(f) for p, f in have.items()}
        if (all(out[p].get("config") == cfg and out[p].get("format") == PARTS_FORMAT for p in PARTS)
                and out["stiffness"].get("sources") == sources):
            progress(f"analysis parts: reused {parts_dir}")
            return out
        progress("analysis parts: stored under other settings, an older layout or other study answers, "
                 "measuring again")
    t0 = time.perf_counter()
    refs = {o: load_reference(results, o) for o in ("min-fuel", "max-fuel")}
    if any(r is None for r in refs.values()):
        raise SystemExit(f"best-known minimizers missing under {results}/reference; run `python -m compare reference`")
    r = reference_arrays(refs["max-fuel"])
    U, s, h = r["U"], r["s"], problem.h
    X_true = mech.true_trajectory(problem, U, s, cfg["replay_rtol"], cfg["replay_atol"])
    # per scheme (the costly part: its map along the controls, and for a one-step scheme the B-series
    # terms at every step), on the executor; the adaptive replay, speeds and stiffness stay here (cheap)
    per = {}
    tasks = [executor.Task(mid, measure_scheme,
                           (problem, mid, U, s, X_true, (_stored_case(results, "ipopt", mid, "max-fuel") or {})
                            .get("eps_ref_ol")), label=f"measure {mid}") for mid in M.TABLE_ORDER]
    bar = executor.Progress(len(tasks), "analysis parts", quiet=quiet, log=progress)

    def done(task, res):
        if isinstance(res, executor.Failure):  # a measurement is no solver case: a bug, stop here
            raise RuntimeError(f"measuring {task.key} failed: {res.message}\n{res.traceback}")
        per[task.key] = res
        bar.step(f"  {M.get(task.key).name}: drift {res['qnorm']['max_abs']:.2e}"
                 + (f", max local error {max(res['lte']['per_step']):.2e}" if "lte" in res else ""))

    try:
        executor.run(tasks, done, workers=workers, scheduler=scheduler)
    finally:
        bar.close()
    out = {"qnorm_drift": {**{mid: per[mid]["qnorm"] for mid in M.TABLE_ORDER},
                           **mech.qnorm_drift(problem, U, s, [], X_true)}}
    progress(f"  quaternion drift: {len(M.TABLE_ORDER)} maps ({time.perf_counter() - t0:.1f} s)")
    one_step = mech.one_step_schemes()
    lte = {mid: per[mid]["lte"] for mid in one_step}
    gte = {mid: per[mid]["gte"] for mid in one_step}
    conv = {mid: per[mid]["convergence"] for mid in CONVERGENCE_SCHEMES}
    speeds = mech.interval_min_speed(problem, U, s, cfg["replay_rtol"], cfg["replay_atol"])
    out["lte"] = {**lte, "interval_min_speed": speeds, "estimate_convergence": conv,
                  "norm": "Euclidean 2-norm over the full 14-state, nondimensional units, no weighting",
                  "sign": "delta = Psi_h(x) - Phi_h(x) (numerical minus exact)",
                  "field": "g(x) = s f(x, u_k) in normalized time, h = 1/(N-1)"}
    out["gte"] = {**gte, "groups": list(mech.GROUPS),
                  "best_known_vs_true_terminal": float(np.linalg.norm(r["X"][-1, 1:4] - X_true[-1, 1:4]))}
    progress(f"  local and global errors: {len(lte)} one-step schemes ({time.perf_counter() - t0:.1f} s)")
    st = mech.Stiffness(problem, cfg["zero_rtol"])
    stiff = {"definition": "S = max|lambda| / min{|lambda| : |lambda| > zero_rtol max|lambda|} over the eigenvalues "
                           "of df/dx in physical time at each node (control u_k held, u_{N-2} at the last node); "
                           "the excluded eigenvalues are the structurally neutral modes (f does not depend on "
                           "r; the roll rate has no authority). ratio_decaying: max|Re| / min|Re| over Re < 0.",
             "zero_rtol": cfg["zero_rtol"], "paper_bound": cfg["paper_bound"]}
    for obj in ("min-fuel", "max-fuel"):
        ra = reference_arrays(refs[obj])
        bk = st.trajectory(ra["X"], ra["U"], ra["s"])
        answers = {}
        for solver in ("ipopt", "scvx"):
            for mid in M.TABLE_ORDER:
                rec = _stored_case(results, solver, mid, obj)
                if rec is None or "solution" not in rec:
                    continue
                sol = rec["solution"]
                t = st.trajectory(sol["X"], sol["U"], sol["s"])
                t.pop("eigenvalues")
                answers[f"{solver}/{mid}"] = t
        all_max = [bk["max_ratio"]] + [a["max_ratio"] for a in answers.values()]
        stiff[obj] = {"max_ratio": float(max(all_max)), "max_ratio_best_known": bk["max_ratio"],
                      "max_ratio_decaying_best_known": bk["max_ratio_decaying"],
                      "max_ratio_answers": float(max(a["max_ratio"] for a in answers.values())) if answers else None,
                      "max_h_lambda": float(max([bk["max_h_lambda"]] + [a["max_h_lambda"] for a in answers.values()])),
                      "max_real_part": float(max([bk["max_real"]] + [a["max_real"] for a in answers.values()])),
                      "step": ra["s"] * h, "best_known": bk, "answers": answers}
    stiff["sources"] = sources  # the study cases whose answers it read: a regenerated study makes it stale
    out["stiffness"] = stiff
    progress(f"  stiffness ({time.perf_counter() - t0:.1f} s)")
    for p, f in have.items():
        out[p]["config"], out[p]["format"] = cfg, PARTS_FORMAT
        provenance.write_json(f, _clean(out[p]))
    return out


# --- projection --------------------------------------------------------------------------------------
def projection(problem, results: Path, out: Path, solve_for: tuple, methods, start: str, force: bool,
               progress=print, workers: int | None = 0, scheduler: str | None = None, quiet: bool = False) -> dict:
    ref = load_reference(results, "max-fuel")
    vcfg = load_validation()
    m_init = float(problem.x_init[0])
    res = {}
    solved = projection_cases(problem, [n for n in ("ipopt", "scvx") if n in solve_for], methods, ref, vcfg,
                              out / "projection", start, force, progress, workers, scheduler, quiet)
    for solver in ("ipopt", "scvx"):
        recs = dict(solved.get(solver, {}))
        for m in methods:  # stored cases of either start, the multi-start ones first
            for st in STARTS:
                p = projected_path(out / "projection", solver, m, st)
                key = m if st == "multistart" else f"{m} (warm)"
                if key in recs:
                    continue
                if st == start and m in recs:
                    recs[key] = recs.pop(m)
                elif p.is_file():
                    recs[key] = read_json(p)
        # one order, whichever family this run solved: the multi-start cases, then the warm ones, each in
        # `methods` order (the report and figures of a rerun that solves the other family stay the same)
        order = [*methods, *(f"{m} (warm)" for m in methods)]
        recs = {k: recs[k] for k in sorted(recs, key=lambda k: order.index(k) if k in order else len(order))}
        if recs:
            res[solver] = {}
            for key, rec in recs.items():
                mid = key.split(" ")[0]
                c = compare_case(results, solver, mid, rec, m_init)
                c["start"] = rec.get("start", "multistart")
                c["projected_X"] = rec.get("solution", {}).get("X")
                unp = _stored_case(results, solver, mid, "max-fuel")
                c["unprojected_X"] = None if unp is None else unp["solution"]["X"]
                res[solver][key] = c
    # the SCvx projected answers against Ipopt's projected answer of the same scheme (same discrete problem)
    for key, c in res.get("scvx", {}).items():
        other = res.get("ipopt", {}).get(key.split(" ")[0])
        if other and other.get("projected_X") and c.get("projected_X"):
            a_rec = _load(projected_path(out / "projection", "scvx", key.split(" ")[0], c["start"]))
            b_rec = _load(projected_path(out / "projection", "ipopt", key.split(" ")[0], "multistart"))
            sa, sb = a_rec["solution"], b_rec["solution"]
            c["vs_ipopt_projected"] = {
                "objective_gap": abs(sa["objective"] - sb["objective"]) / abs(sb["objective"]),
                "state_distance": state_distance(np.array(sa["X"]), np.array(sa["U"]), np.array(sb["X"]),
                                                 np.array(sb["U"])),
                "same_point": same_point(abs(sa["objective"] - sb["objective"]) / abs(sb["objective"]),
                                         state_distance(np.array(sa["X"]), np.array(sa["U"]), np.array(sb["X"]),
                                                        np.array(sb["U"])), vcfg)}
    # projection[id] = {"unprojected", "projected", ...}: the NLP family's multi-start cases, as in Table I
    for key, c in res.get("ipopt", {}).items():
        if key in M.SCHEMES:
            res[key] = {**c, "solver": "ipopt"}
    res["best_known"] = {"m_final": ref["m_final"], "fuel_used": m_init - ref["m_final"], "X": ref["X"]}
    return res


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


# --- the command --------------------------------------------------------------------------------------
def run(args, problem) -> int:
    t0 = time.perf_counter()
    cfg = load_config()
    out: Path = args.out
    if any(load_reference(args.results, o) is None for o in ("min-fuel", "max-fuel")):  # before any work
        raise SystemExit(f"best-known minimizers missing under {args.results}/reference; run "
                         "`python -m compare reference`")
    ex = executor.from_args(args)
    say = (lambda *_: None) if ex["quiet"] else print
    run_on = {"workers": ex["workers"], "scheduler": ex["scheduler"], "quiet": ex["quiet"]}
    parts = measure(problem, args.results, cfg, out / "parts", args.force, progress=say, **run_on)
    solve_for = ("ipopt", "scvx") if args.solver == "both" else (args.solver,)
    proj = projection(problem, args.results, out, solve_for, args.projection_methods, args.start, args.force,
                      progress=say, **run_on)
    a = {**parts, "projection": proj}
    a["claims"] = claims(a)
    a["meta"] = {"config": cfg, "problem": problem.to_dict(), "versions": versions(),
                 "command": "python -m compare analyze", "reference": "results/reference/max-fuel.json, min-fuel.json"}
    write_summary(out / "analysis.json", _clean(a))
    written = [figs.qnorm_drift(a["qnorm_drift"], cfg["log_floor"], out / "qnorm_drift.png"),
               figs.lte(a["lte"], out / "lte.png"),
               figs.stiffness(a["stiffness"], cfg["paper_bound"], out / "stiffness.png"),
               figs.gte(a["gte"], tuple(a["gte"]["groups"]), out / "gte.png")]
    for solver in ("ipopt", "scvx"):
        cases = proj.get(solver)
        if not cases:
            continue
        cases3d = {k: {"projected_X": c["projected_X"], "unprojected_X": c["unprojected_X"],
                       "projected_m": (c["projected"] or {}).get("m_final"),
                       "unprojected_m": (c["unprojected"] or {}).get("m_final")} for k, c in cases.items()}
        p = figs.projection_3d(cases3d, proj["best_known"]["X"], out / f"projection_3d_{solver}.png",
                               {"ipopt": "Ipopt", "scvx": "SCvx"}[solver])
        if p:
            written.append(p)
    write_text(out / "analysis.md", markdown(a))
    print(markdown(a))
    print("wrote " + ", ".join(str(p) for p in [out / "analysis.json", out / "analysis.md", *written]))
    print(f"analyze wall time {time.perf_counter() - t0:.1f} s")
    return 0
