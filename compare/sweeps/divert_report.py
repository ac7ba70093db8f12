"""The divert benchmark's report: `divert.json` (rows), `divert.md` (tables and the paper's claims beside
ours, per solver) and three figures, all rebuilt from the case files under `<out>/cases/`."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ocp import methods as M
from ocp.transcription import Transcription

from compare import fmt, solvers, style
from compare.judge.replay import open_loop
from compare.judge.validate import load_validation
from compare.store import provenance
from compare.store.provenance import is_failed, read_json, save_figure, write_text
from compare.store.records import check_limit
from compare.sweeps.divert_sites import site_problem

# How the paper names the three schemes of its claims (RK5 is Dormand-Prince 5(4), our dopri5).
PAPER_NAME = {m: style.name(m) for m in ("dopri5", "rk6", "gl2")}
# The keys of a case record that the tables and divert.json show (every record has them, None where a case
# that ended in an exception has no number).
ROW_KEYS = ("site", "distance", "method", "solver", "status", "feasible", "iterations", "wall_s", "eval_s",
            "other_s", "eps_ol", "t_final")


def load_records(out: Path) -> list:
    """Every readable case file, each with every row key (None where a case that ended in an exception
    has no number), so the report covers failed cases instead of stopping at them."""
    recs = []
    for p in sorted((Path(out) / "cases").glob("*.json")):
        try:
            rec = read_json(p)
        except (OSError, ValueError) as exc:
            print(f"left out of the report: {exc}")
            continue
        if isinstance(rec, dict) and all(k in rec for k in ("site", "distance", "method", "solver")):
            recs.append(rec)
        else:
            print(f"left out of the report: {p} (not a divert case record)")
    return ordered(recs)


def ordered(recs: list) -> list:
    """Case records, each with every row key (None where a case that ended in an exception has no number),
    in site, Table I and solver order."""
    recs = [{**{k: None for k in ROW_KEYS}, **r} for r in recs]
    order = {m: i for i, m in enumerate(M.TABLE_ORDER)}
    sorder = {n: i for i, n in enumerate(solvers.names())}
    return sorted(recs, key=lambda r: (r["distance"], order.get(r["method"], 99), sorder.get(r["solver"], 99)))


def rows(records: list) -> list:
    """The divert.json rows: the fixed keys plus the timing spread and the repeat count."""
    out = []
    for r in records:
        row = {k: r.get(k) for k in ROW_KEYS}
        row.update({k: r.get(k) for k in ("wall_min_s", "wall_max_s", "build_s", "transcription_build_s",
                                          "repeats", "max_violation", "vars")})
        out.append(row)
    return out


def _solver_order(recs):
    names = list(solvers.names())
    return [n for n in names if any(r["solver"] == n for r in recs)]


def _label(name):
    return solvers.get(name).label


def _title(recs, name):
    """The solver's label, with any `--option` overrides of this run (so a figure says what it shows)."""
    ov = sorted({f"{k}={json.dumps(v)}" for r in recs if r["solver"] == name
                 for k, v in (r.get("option_overrides") or {}).items()})
    return _label(name) + (f" ({', '.join(ov)})" if ov else "")


def _get(recs, site=None, method=None, solver=None):
    return [r for r in recs if (site is None or r["site"] == site) and (method is None or r["method"] == method)
            and (solver is None or r["solver"] == solver)]


def _mean(v):
    v = [x for x in v if x is not None]
    return float(np.mean(v)) if v else None


# --- claims --------------------------------------------------------------------------------------------
def footprints(problem, methods=("rk6", "gl2")) -> dict:
    """NNZ (Jacobian + lower Hessian) of the nominal transcription, as in Table I."""
    return {m: Transcription(problem, m, objective="feasibility").footprint()["nnz"] for m in methods}


def claims(recs: list, problem, solver_names) -> list:
    """(claim, paper, {solver: ours}) rows."""
    fp = footprints(problem)
    sites = sorted({(r["distance"], r["site"]) for r in recs})
    far = sites[-1][1] if sites else None
    out = []

    def per(fn):
        return {n: fn(n) for n in solver_names}

    def ratio_text(n, a, b):
        ra, rb = _get(recs, method=a, solver=n), _get(recs, method=b, solver=n)
        pairs = [(x, y) for x in ra for y in rb if x["site"] == y["site"] and x.get("wall_s") and y.get("wall_s")]
        if not pairs:
            return "not measured"
        rs = [(x["wall_s"] / y["wall_s"], x["site"]) for x, y in pairs]
        at_far = [q for q, s in rs if s == far]
        mx = max(rs)
        feas_a = sum(1 for x in ra if x.get("feasible"))
        txt = f"{at_far[0]:.2f}x at {far}" if at_far else "-"
        return f"{txt}; max {mx[0]:.2f}x ({mx[1]}); {PAPER_NAME.get(a, a)} feasible at {feas_a}/{len(ra)}"

    out.append(("RK5 blows up at large diverts: ~10x GL2's time",
                "RK5 needs prohibitive iterations and nearly 10x GL2's time at larger diverts",
                per(lambda n: "RK5/GL2 wall " + ratio_text(n, "dopri5", "gl2") + "; RK5 iterations "
                    + ", ".join(f"{r['site']}:{r['iterations']}" for r in _get(recs, method="dopri5", solver=n)))))

    def feas(n):
        parts = []
        for m in ("gl2", "rk6"):
            rr = _get(recs, method=m, solver=n)
            bad = [r["site"] for r in rr if not r.get("feasible")]
            parts.append(f"{PAPER_NAME[m]} {len(rr) - len(bad)}/{len(rr)}" + (f" (fails {', '.join(bad)})" if bad else ""))
        return "; ".join(parts)

    out.append(("GL2 and RK6 feasible at all six sites", "both feasible at all six", per(feas)))

    def iters_eval(n):
        g, r6 = _get(recs, method="gl2", solver=n), _get(recs, method="rk6", solver=n)
        if not g or not r6:
            return "not measured"
        gi, ri = _mean([r["iterations"] for r in g]), _mean([r["iterations"] for r in r6])
        if gi is None or ri is None:
            return "not measured"
        ge, re_ = _mean([r.get("eval_s") for r in g]), _mean([r.get("eval_s") for r in r6])
        fewer = "fewer" if gi < ri else "more"
        less = "less" if (ge is not None and re_ is not None and ge < re_) else "more"
        return (f"mean iterations GL2 {gi:.1f} vs RK6 {ri:.1f} ({fewer}); mean eval s GL2 {fmt.num(ge, '.4f')} vs RK6 "
                f"{fmt.num(re_, '.4f')} ({less}); NNZ GL2/RK6 = {fp['gl2'] / fp['rk6']:.2f}")

    out.append(("GL2: fewer iterations and less evaluation time than RK6 despite a 3x footprint",
                "fewer iterations, significantly less function-evaluation time, 3x the derivative footprint",
                per(iters_eval)))

    def speed(n):
        g, r6 = _get(recs, method="gl2", solver=n), _get(recs, method="rk6", solver=n)
        pairs = [(a["wall_s"] / b["wall_s"], a["site"]) for a in r6 for b in g
                 if a["site"] == b["site"] and a.get("wall_s") and b.get("wall_s")]
        if not pairs:
            return "not measured"
        mean_r = float(np.mean([p[0] for p in pairs]))
        mx, mn = max(pairs), min(pairs)
        wins = sum(1 for p in pairs if p[0] > 1)
        return (f"RK6/GL2 wall per site: max {mx[0]:.2f}x ({mx[1]}), min {mn[0]:.2f}x ({mn[1]}), mean of the "
                f"ratios {mean_r:.2f}x; "
                f"GL2 faster at {wins}/{len(pairs)} sites")

    out.append(("GL2 up to 2x the end-to-end speed of RK6", "up to 2x", per(speed)))

    def spread(n):
        parts = []
        for m in ("gl2", "rk6", "dopri5"):
            it = [r["iterations"] for r in _get(recs, method=m, solver=n) if r.get("iterations")]
            if it:
                parts.append(f"{PAPER_NAME[m]} {min(it)}-{max(it)}")
        return "iterations over the sites: " + "; ".join(parts) if parts else "not measured"

    out.append(("GL2 keeps similar iteration counts across the maneuvers", "similar across the six", per(spread)))
    return out


def inversion_finding(recs: list, solver_names) -> str:
    """Where GL2 beats RK6 in mean wall time under one solver and not under another."""
    holds = {}
    for n in solver_names:
        g = _mean([r.get("wall_s") for r in _get(recs, method="gl2", solver=n)])
        r6 = _mean([r.get("wall_s") for r in _get(recs, method="rk6", solver=n)])
        if g is not None and r6 is not None:
            holds[n] = (g < r6, r6 / g)
    if not holds:
        return ""
    yes = [f"{_label(n)} ({v[1]:.2f}x)" for n, v in holds.items() if v[0]]
    no = [f"{_label(n)} ({v[1]:.2f}x)" for n, v in holds.items() if not v[0]]
    if yes and no:
        return (f"**The inversion depends on the solver.** GL2 is faster than RK6 on average over the sites under "
                f"{', '.join(yes)} but not under {', '.join(no)} (in brackets: RK6's mean wall time over the sites "
                f"divided by GL2's).")
    if yes:
        return (f"GL2 is faster than RK6 on average under every solver measured: {', '.join(yes)} (RK6's mean wall "
                f"time over the sites divided by GL2's).")
    return (f"GL2 is not faster than RK6 on average under any solver measured: {', '.join(no)} (RK6's mean wall "
            f"time over the sites divided by GL2's).")


def sharing(recs: list) -> str | None:
    """How many cases were solving at once when these were timed (cases record it since the sweeps run on
    the executor; older cases were solved one after another, and record nothing)."""
    runs = {}
    for r in recs:
        ex = r.get("executor")
        if isinstance(ex, dict):
            runs.setdefault((ex.get("where"), ex.get("at_once")), []).append(r)
    if not runs:
        return None
    parts = [f"{len(rr)} case{'s' if len(rr) != 1 else ''}: {where}"
             + (f", up to {n} solving at once" if n else "") for (where, n), rr in sorted(runs.items(), key=str)]
    rest = len(recs) - sum(map(len, runs.values()))
    return ("Shared timings: " + "; ".join(parts)
            + (f"; the other {rest} cases record no executor (solved one after another)" if rest else "")
            + ". A wall time measured beside other solves on the same cores is longer than the solve alone; "
            "compare timings of one sharing level only.")


# --- markdown ------------------------------------------------------------------------------------------
def markdown(recs: list, problem, cfg: dict, limit: dict | None, command: str = "python -m compare divert") -> str:
    names = _solver_order(recs)
    sites = sorted({(r["distance"], r["site"]) for r in recs})
    reps = sorted({r.get("repeats") for r in recs if r.get("repeats") and r.get("feasible")})
    L = ["# Lateral-divert feasibility benchmark (paper Sec. V-C)", "",
         f"Generated by `{command}`. Feasibility problem (zero objective), 15 nodes, one start per "
         f"case: the straight-line guess to the site with t_f = {cfg['guess_s']:g} and body-z thrust "
         f"{cfg['guess_lateral_thrust']:g} toward the site. Sites across range (inertial z) from the nominal one: "
         + ", ".join(f"{s} = {d:g}" for d, s in sites) + " (nondimensional); glide-slope cone and terminal "
         "conditions at the site.", ""]
    if limit:
        L += [f"Feasibility limit ({limit['method']} + {limit['solver']}, bisection from the same guess): "
              f"{limit['limit']:.3f} +- {limit['half_width']:.3f} (last feasible {limit['last_feasible']:.4f}, first "
              f"infeasible {limit['first_infeasible']:.4f}; `results/divert/limit.json`).", ""]
    ov = sorted({(r["solver"], k, json.dumps(v)) for r in recs for k, v in (r.get("option_overrides") or {}).items()})
    if ov:
        L += ["Solver options overridden for this run (`--option`): "
              + ", ".join(f"{_label(n)} `{k} = {v}`" for n, k, v in ov) + ".", ""]
    L += [f"Timing: wall = median of the warm repeats of the solve alone ({'/'.join(map(str, reps)) or '-'} per "
          "converged case; a failed case is timed once), build apart; eval = CasADi's function/derivative "
          "timers (Ipopt, Fatrop) or linearization and assembly (SCvx); rest = the solver's own work (linear "
          "algebra, Clarabel). eps_OL = |r_OL(t_f) - r_site| with the controls replayed through the continuous "
          "dynamics (DOP853, 1e-10). `feasible` = the solver converged on the discrete problem (Ipopt, Fatrop: a "
          "success status and max violation <= 1e-7; SCvx: `converged`, which includes dynamics residual <= 1e-8); "
          "Ipopt's iterations are its two phases (L-BFGS, then exact Hessian) summed.", ""]
    shared = sharing(recs)
    if shared:
        L += [shared, ""]
    L += ["## The paper's claims and ours", "", "| claim | paper (KNITRO) | " + " | ".join(_label(n) for n in names) + " |",
          "|---|---|" + "---|" * len(names)]
    for claim, paper, ours in claims(recs, problem, names):
        L.append(f"| {claim} | {paper} | " + " | ".join(ours.get(n, "-") for n in names) + " |")
    L += ["", inversion_finding(recs, names), ""]

    L += ["## Average over the sites, per scheme and solver", "",
          "| scheme | " + " | ".join(f"{_label(n)} feasible | {_label(n)} wall s (eval + rest) | {_label(n)} iterations"
                                      for n in names) + " |", "|---|" + "---|---|---|" * len(names)]
    for m in M.TABLE_ORDER:
        cells = []
        for n in names:
            rr = _get(recs, method=m, solver=n)
            if not rr:
                cells += ["-", "-", "-"]
                continue
            if all(r["status"].startswith("structure:") for r in rr):
                cells += ["not taken", "-", "-"]
                continue
            nf = sum(1 for r in rr if r.get("feasible"))
            w, e, o = (fmt.num(_mean([r.get(k) for r in rr]), ".3f") for k in ("wall_s", "eval_s", "other_s"))
            it = _mean([r.get("iterations") for r in rr])
            cells += [f"{nf}/{len(rr)}", f"{w} ({e} + {o})", fmt.num(it, ".1f")]
        L.append(f"| {m} | " + " | ".join(cells) + " |")
    tol = load_validation()["ol_tol"]
    far = sites[-1][1] if sites else None
    L += ["", f"## Does the feasible answer land? Open loop, eps_OL <= {tol:g}", "",
          f"A feasible discrete answer is only useful if its controls land the vehicle: sites (of {len(sites)}) where "
          f"eps_OL <= {tol:g} (the Table I OL threshold), and eps_OL at the farthest site {far}.", "",
          "| scheme | " + " | ".join(f"{_label(n)} sites landed | {_label(n)} eps_OL at {far}" for n in names) + " |",
          "|---|" + "---|---|" * len(names)]
    for m in M.TABLE_ORDER:
        cells = []
        for n in names:
            rr = [r for r in _get(recs, method=m, solver=n) if not r["status"].startswith("structure:")]
            if not rr:
                cells += ["-", "-"]
                continue
            ok = sum(1 for r in rr if r.get("feasible") and r.get("eps_ol") is not None and r["eps_ol"] <= tol)
            at = [r.get("eps_ol") for r in rr if r["site"] == far]
            cells += [f"{ok}/{len(rr)}", fmt.num(at[0] if at else None, ".2e")]
        L.append(f"| {m} | " + " | ".join(cells) + " |")
    reasons = {(r["method"], r["solver"]): r["status"] for r in recs if r["status"].startswith("structure:")}
    if reasons:
        L += ["", "Not taken (structure):"]
        for (m, n), why in sorted(reasons.items()):
            L.append(f"- {m}, {_label(n)}: {why[len('structure: '):]}")
    L += ["", "## Every case", "",
          "| site | distance | scheme | solver | status | feasible | iterations | wall s (min-max) | eval s | rest s "
          "| build s (transcription + solver) | eps_OL | t_f |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in recs:
        spread = f"{fmt.num(r.get('wall_s'), '.4f')} ({fmt.num(r.get('wall_min_s'), '.4f')}-{fmt.num(r.get('wall_max_s'), '.4f')})"
        L.append(f"| {r['site']} | {r['distance']:g} | {r['method']} | {r['solver']} | {r['status'][:60]} "
                 f"| {'yes' if r.get('feasible') else 'no'} | {r.get('iterations', '-')} | {spread} "
                 f"| {fmt.num(r.get('eval_s'), '.4f')} | {fmt.num(r.get('other_s'), '.4f')} "
                 f"| {fmt.num(r.get('transcription_build_s'), '.2f')} + {fmt.num(r.get('build_s'), '.2f')} "
                 f"| {fmt.num(r.get('eps_ol'), '.2e')} | {fmt.num(r.get('t_final'), '.3f')} |")
    return "\n".join(L) + "\n"


# --- figures -------------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_trajectories(recs, problem, method, solver_name, path: Path) -> bool:
    rr = [r for r in _get(recs, method=method, solver=solver_name) if r.get("feasible")]
    if not rr:
        return False
    plt = _plt()
    fig = plt.figure(figsize=(13, 5.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    cmap = plt.get_cmap("viridis")
    tan_gs = np.tan(np.radians(problem.glide_slope_deg))
    for i, r in enumerate(rr):
        p = site_problem(problem, r["distance"])
        X, U = np.array(r["X"]), np.array(r["U"])
        rep = open_loop(p, U, r["s"], rtol=1e-10, atol=1e-10)
        c = cmap(i / max(len(rr) - 1, 1))
        lab = f"{r['site']}: z = {r['distance']:g}, t_f = {r['t_final']:.2f}"
        ax3.plot(rep.X[:, 3], rep.X[:, 2], rep.X[:, 1], color=c, lw=1.5, label=lab)
        ax3.scatter(X[:, 3], X[:, 2], X[:, 1], color=c, s=10)
        ax2.plot(rep.X[:, 3], rep.X[:, 1], color=c, lw=1.5, label=lab)
        ax2.plot(X[:, 3], X[:, 1], "o", color=c, ms=3)
        h = np.array([0.0, 6.0])
        zs = r["distance"]
        ax2.plot(zs - h * tan_gs, h, ":", color=c, lw=0.8)
        ax2.plot(zs + h * tan_gs, h, ":", color=c, lw=0.8)
        ax2.plot([zs], [0.0], "v", color=c, ms=8)
    x0 = problem.x_init
    ax2.plot([x0[3]], [x0[1]], "k*", ms=10, label="initial position")
    ax3.set_xlabel("cross-range z (nondimensional)")
    ax3.set_ylabel("down-range y (nondimensional)")
    ax3.set_zlabel("altitude x (nondimensional)")
    ax3.set_title(f"{len(rr)} divert landings, {style.name(method)} + {_title(recs, solver_name)}\n(lines: open-loop replay; dots: nodes)")
    ax2.set_xlabel("cross-range z (nondimensional)")
    ax2.set_ylabel("altitude x (nondimensional)")
    ax2.set_ylim(-0.3, 6.5)
    zmax = max(r["distance"] for r in rr)
    ax2.set_xlim(-3.0, zmax + 3.0)
    ax2.set_title(f"Cross-range / altitude plane\n(dotted: each site's glide-slope cone, {problem.glide_slope_deg:g} deg "
                  "from vertical; triangles: sites)")
    ax2.legend(fontsize=8, loc="upper left")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return True


def fig_cost(recs, path: Path) -> None:
    """Per solver, per scheme: the mean over the sites of one solve's wall time (evaluation + rest, stacked)
    and of its iterations, each with every site's own value on top (dots, joined by a min-max whisker), so
    the spread across the manoeuvres the paper's claims are about is visible, not only the average."""
    plt = _plt()
    names = _solver_order(recs)
    methods = [m for m in M.TABLE_ORDER if any(r["method"] == m for r in recs)]
    fig, axes = plt.subplots(len(names), 1, figsize=(15, 3.9 * len(names)), squeeze=False)
    x = np.arange(len(methods))
    w = 0.38
    for ax, n in zip(axes[:, 0], names):
        ax2 = ax.twinx()
        top, taken, ticks, seen = 1e-3, [], [], set()

        def once(label):  # each legend entry from the first scheme that draws it
            if label in seen:
                return None
            seen.add(label)
            return label

        for i, m in enumerate(methods):
            rr = [r for r in _get(recs, method=m, solver=n) if not r["status"].startswith("structure:")]
            taken.append(bool(rr))
            nf = sum(1 for r in rr if r.get("feasible"))
            ticks.append(f"{style.name(m)}\n{nf}/{len(rr)}" if rr else style.name(m))
            if not rr:
                continue
            ev, rest = _mean([r.get("eval_s") for r in rr]) or 0.0, _mean([r.get("other_s") for r in rr]) or 0.0
            ax.bar(x[i] - w / 2, ev, w, color=style.color(m), edgecolor="k", lw=0.5,
                   label=once("function/derivative evaluation (mean)"))
            ax.bar(x[i] - w / 2, rest, w, bottom=ev, color=style.color(m), alpha=0.4, edgecolor="k", lw=0.5,
                   hatch="//", label=once("rest of the solver (mean)"))
            walls = [r["wall_s"] for r in rr if r.get("wall_s")]
            if walls:
                ax.plot([x[i] - w / 2] * 2, [min(walls), max(walls)], "k-", lw=0.8)
                ax.plot([x[i] - w / 2] * len(walls), walls, "k.", ms=5,
                        label=once("each site's wall time"))
                top = max(top, ev + rest, max(walls))
            its = [r["iterations"] for r in rr if r.get("iterations")]
            if its:
                ax2.bar(x[i] + w / 2, np.mean(its), w, color="0.8", edgecolor="0.4", lw=0.5,
                        label=once("iterations (mean)"))
                ax2.plot([x[i] + w / 2] * 2, [min(its), max(its)], "-", color="0.3", lw=0.8)
                ax2.plot([x[i] + w / 2] * len(its), its, "d", color="0.3", ms=3.5,
                         label=once("each site's iterations"))
        for i, t in enumerate(taken):
            if not t:
                ax.text(x[i], top * 0.05, "not taken\n(multistep)", ha="center", va="bottom", fontsize=7, rotation=90)
        ax.set_ylabel("wall time per solve (s)")
        ax2.set_ylabel("iterations")
        ax.set_ylim(0, top * 1.12)
        ax2.set_ylim(0, None)
        ax.set_xticks(x)
        ax.set_xticklabels(ticks, fontsize=8)
        ax.set_title(f"{_title(recs, n)}: one solve from the default guess, over the sites (bars: mean; dots: each "
                     "site; under a name: sites feasible)", fontsize=10)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="upper left", bbox_to_anchor=(1.06, 1.0))
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def fig_scaling(recs, methods, path: Path) -> None:
    plt = _plt()
    names = _solver_order(recs)
    fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 4.3), squeeze=False, sharey=True)
    for ax, n in zip(axes[0], names):
        for m in methods:
            rr = sorted(_get(recs, method=m, solver=n), key=lambda r: r["distance"])
            rr = [r for r in rr if r.get("wall_s")]
            if not rr:
                continue
            d = [r["distance"] for r in rr]
            wv = [r["wall_s"] for r in rr]
            lo = [r["wall_s"] - r["wall_min_s"] for r in rr]
            hi = [r["wall_max_s"] - r["wall_s"] for r in rr]
            ax.errorbar(d, wv, yerr=[lo, hi], color=style.color(m), marker="o", ms=4, capsize=2, label=style.name(m))
            bad = [r for r in rr if not r.get("feasible")]
            if bad:
                ax.plot([r["distance"] for r in bad], [r["wall_s"] for r in bad], "x", color="k", ms=9)
        ax.set_yscale("log")
        ax.set_xlabel("divert distance (nondimensional)")
        ax.set_title(_title(recs, n))
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel("wall time per solve, median (s)\n(bars: min-max; x: not feasible)")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def write_report(problem, cfg: dict, out: Path, command: str = "python -m compare divert", records=None) -> None:
    """divert.json, divert.md and the figures from `records` (the sound cases of the current setup, as
    `divert.run` gathers them), else from every readable case file of `out`."""
    out = Path(out)
    recs = [r for r in (load_records(out) if records is None else ordered(records)) if "status" in r]
    limit_path = out / "limit.json"
    limit = None
    if limit_path.is_file():
        try:  # a failed or unreadable bisection is left out of the report (--find-limit says why and redoes it)
            limit = check_limit(limit_path)
        except provenance.BadFile:
            pass
        if limit is not None and is_failed(limit):
            limit = None
    provenance.write_json(out / "divert.json", rows(recs))
    write_text(out / "divert.md", markdown(recs, problem, cfg, limit, command))
    tm = cfg["trajectory_method"]
    for n in ("ipopt", *[s for s in _solver_order(recs) if s != "ipopt"]):
        if fig_trajectories(recs, problem, tm, n, out / "divert_trajectories.png"):
            break
    fig_cost(recs, out / "divert_cost.png")
    fig_scaling(recs, cfg["scaling_methods"], out / "divert_scaling.png")
