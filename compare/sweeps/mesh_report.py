"""The mesh study's tables (mesh.md) and figures, from the mesh.json data alone."""
from __future__ import annotations

import math
from pathlib import Path

from compare import fmt
from compare.store import provenance

OBJ_KEYS = (("min-fuel", "min_fuel", ("optim", "ol")), ("max-fuel", "max_fuel", ("optim", "ol", "ref_ol")))
LABELS = {"optim": "Optim", "ol": "OL", "ref_ol": "Ref OL"}


def _by(data):
    by = {}
    for r in data["rows"]:
        by.setdefault(r["method"], {})[r["nodes"]] = r
    order = []
    for r in data["rows"]:
        if r["method"] not in order:
            order.append(r["method"])
    return by, order


def min_passing_nodes(data, obj_key: str = "max_fuel", mark: str = "ol") -> dict:
    """Per scheme: the smallest N of the list at which the mark passes (None: never), and whether it also
    passes at every larger N of the list (the mark could come and go)."""
    by, order = _by(data)
    out = {}
    for m in order:
        cells = [(n, ((by[m][n].get(obj_key) or {}).get(mark))) for n in sorted(by[m])]
        passing = [n for n, v in cells if v]
        first = passing[0] if passing else None
        stays = first is not None and all(v for n, v in cells if n >= first)
        out[m] = {"name": by[m][cells[0][0]]["name"], "first": first, "stays": stays,
                  "passes": passing, "fails": [n for n, v in cells if v is False]}
    return out


def markdown(data: dict, table1: dict | None) -> str:
    meta = data["meta"]
    nodes = meta["nodes"]
    by, order = _by(data)
    ms = meta["multistart"]
    out = ["# Mesh study — Table I's marks against the number of nodes N", "",
           f"Solver {meta['solver']}; N = {', '.join(map(str, nodes))}; start set: final times "
           f"{', '.join(f'{v:g}' for v in ms['s'])} x lateral thrust {', '.join(f'{v:g}' for v in ms['lateral_thrust'])}"
           f" ({meta['multistart_starts']} starts"
           + (", reduced from the study's 15: see below" if meta["reduced_start_set"] else ", the study's set") + "), "
           f"the same for each N's best-known minimizers and its cases. Every case is judged exactly as Table I's "
           f"(OL tolerance {meta['validation']['ol_tol']:g}, Ref OL {meta['validation']['ref_ol_tol']:g}).", "",
           "## Best-known minimizers per N", "",
           "| N | min-fuel m_N | t_f | gl3/dop853 agreed | max-fuel m_N | t_f | agreed |", "|---|---|---|---|---|---|---|"]
    for n in nodes:
        r = meta["references"].get(str(n), {})
        cells = []
        for o in ("min-fuel", "max-fuel"):
            x = r.get(o) or {}
            cells += [fmt.fixed(x.get("m_final"), 6), fmt.fixed(x.get("t_final"), 4), fmt.mark(x.get("agreed"))]
        out.append(f"| {n} | " + " | ".join(cells) + " |")
    for obj, key, marks in OBJ_KEYS:
        if not any(key in r and r[key] and "status" in r[key] for r in data["rows"]):
            continue
        out += ["", f"## {obj}: {' / '.join(LABELS[k] for k in marks)}", "",
                "| # | Method | " + " | ".join(f"N = {n}" for n in nodes) + " |", "|---|---|" + "---|" * len(nodes)]
        for i, m in enumerate(order, 1):
            cells = []
            for n in nodes:
                c = (by[m].get(n) or {}).get(key)
                if by[m].get(n, {}).get("not_applicable"):
                    cells.append("n/a")
                elif not c:
                    cells.append("-")
                else:
                    cells.append(" ".join(fmt.mark(c.get(k)) for k in marks))
            out.append(f"| {i} | {by[m][nodes[0]]['name'] if nodes[0] in by[m] else m} | " + " | ".join(cells) + " |")
        out += ["", f"{obj} eps_OL" + (" / eps_RefOL" if key == "max_fuel" else "") + ":", "",
                "| Method | " + " | ".join(f"N = {n}" for n in nodes) + " |", "|---|" + "---|" * len(nodes)]
        for m in order:
            cells = []
            for n in nodes:
                c = (by[m].get(n) or {}).get(key) or {}
                cells.append(fmt.sci(c.get("eps_ol"), 1) + (f" / {fmt.sci(c.get('eps_ref_ol'), 1)}" if key == "max_fuel" else ""))
            out.append(f"| {_name(by, m)} | " + " | ".join(cells) + " |")
    mins = min_passing_nodes(data)
    out += ["", "## Smallest N at which max-fuel OL passes", "",
            "The slopes are least-squares fits of log ε_OL against log N over the three largest N (minus the "
            "observed order of the landing miss; the formal order of each scheme is in `python -m compare methods`).",
            "", "| Method | smallest N | passes at every larger N of the list | fails at | min-fuel OL: smallest N "
            "| min-fuel ε_OL slope | max-fuel ε_OL slope |", "|---|---|---|---|---|---|---|"]
    never = f"never (N ≤ {nodes[-1]})"
    mins_min = min_passing_nodes(data, "min_fuel")
    for m, v in mins.items():
        slopes = [fmt.fixed(eps_slope(by, m, nodes, k), 1) for k in ("min_fuel", "max_fuel")]
        first_min = mins_min[m]["first"]
        out.append(f"| {v['name']} | {v['first'] if v['first'] is not None else never} | "
                   f"{fmt.mark(v['stays']) if v['first'] is not None else '-'} | {', '.join(map(str, v['fails'])) or '-'} "
                   f"| {first_min if first_min is not None else never}"
                   f"{'' if first_min is None or mins_min[m]['stays'] else ' (fails again later)'} "
                   f"| {slopes[0]} | {slopes[1]} |")
    bdf = [r for r in data["rows"] if r.get("startup_steps")]
    if bdf:
        out += ["", "BDF start-up: a k-step BDF takes k-1 explicit steps (bdf4: rk4, bdf6: rk6) before its first "
                "BDF step, so at small N most of its intervals are the start-up scheme's:", ""]
        for m in sorted({r["method"] for r in bdf}):
            parts = [f"N = {r['nodes']}: {r['startup_steps']} of {r['intervals']}"
                     + (" (n/a: no BDF step)" if r.get("not_applicable") else "")
                     for r in bdf if r["method"] == m]
            out.append(f"- {_name(by, m)}: " + "; ".join(parts))
    out += _optim_reasons(data)
    out += _table1_check(data, table1)
    out += _timing(data, by, order, nodes)
    out += ["", "## Cost", "",
            "Time stored in the case files (where and when this report was last assembled is in mesh.json "
            "`meta`), summed over the "
            "schemes and objectives of each N: the multi-start solve, and the whole case (transcription build, "
            "multi-start, warm solve from the best-known minimizer, replay and checks):", "",
            "| N | " + " | ".join(str(n) for n in nodes) + " |", "|---|" + "---|" * len(nodes),
            "| multi-start s | " + " | ".join(fmt.fixed(_sum_wall(data, n), 0) for n in nodes) + " |",
            "| whole case s | " + " | ".join(fmt.fixed(_sum_wall(data, n, "case_wall_s"), 0) for n in nodes) + " |"]
    return "\n".join(out) + "\n"


def _name(by, m):
    return next(iter(by[m].values()))["name"]


def _sum_wall(data, n, field="wall_s"):
    vals = [(r.get(k) or {}).get(field) for r in data["rows"] if r["nodes"] == n for k in ("min_fuel", "max_fuel")]
    vals = [v for v in vals if v is not None]
    return sum(vals) if vals else None


def optim_reason(c: dict, vcfg: dict) -> str | None:
    """Why an Optim mark is × (the two tests of compare.validate.optimality), None when it is ✓ or not judged."""
    if not c or c.get("optim") is not False:
        return None
    keys = ("basin_objective_gap", "basin_state_distance", "answer_vs_basin_gap", "answer_vs_basin_distance")
    if any(c.get(k) is None for k in keys):
        return "no basin"  # the answer or the warm solve from the best-known minimizer failed
    if not (c["basin_objective_gap"] <= vcfg["optim_basin_objective_rtol"]
            and c["basin_state_distance"] <= vcfg["optim_basin_state_tol"]):
        return "basin"
    return "other"


def _optim_reasons(data) -> list:
    vcfg = data["meta"]["validation"]
    nodes = data["meta"]["nodes"]
    out = ["", "## Why Optim is ×", "",
           "Optim needs (1) the scheme's own minimizer in the best-known basin (warm-started from it) within "
           f"{vcfg['optim_basin_objective_rtol']:g} relative in objective and {vcfg['optim_basin_state_tol']:g} in the "
           "nodes of the best-known one ('basin'), and (2) the multi-start answer to be that minimizer "
           f"({vcfg['optim_same_objective_rtol']:g}, {vcfg['optim_same_state_tol']:g}; else 'other minimizer'). "
           "Counts of × by reason ('no basin': the answer or the warm solve failed), and whether the two "
           "reference schemes (gl3, dop853) agreed on the best-known minimizer at that N:", "",
           "| N | min-fuel × (basin / other minimizer / no basin) | reference agreed | max-fuel × (basin / other / no basin) | reference agreed |",
           "|---|---|---|---|---|"]
    for n in nodes:
        cells = []
        for obj, key, _ in OBJ_KEYS:
            reasons = [optim_reason(r.get(key), vcfg) for r in data["rows"] if r["nodes"] == n]
            judged = [r for r in data["rows"] if r["nodes"] == n and (r.get(key) or {}).get("optim") is not None]
            bad = [x for x in reasons if x]
            cells.append(f"{len(bad)} of {len(judged)} ({bad.count('basin')} / {bad.count('other')} / "
                         f"{bad.count('no basin')})")
            ref = (data["meta"]["references"].get(str(n)) or {}).get(obj) or {}
            cells.append(fmt.mark(ref.get("agreed")))
        out.append(f"| {n} | " + " | ".join(cells) + " |")
    return out


def _table1_check(data, table1) -> list:
    n0 = data["meta"]["problem"]["nodes"]
    if n0 not in data["meta"]["nodes"]:
        return []
    out = ["", f"## N = {n0} against the committed Table I", ""]
    if table1 is None:
        return out + [f"No committed Table I of {data['meta']['solver']} to compare with."]
    diffs, total = [], 0
    for r in data["rows"]:
        if r["nodes"] != n0 or r["method"] not in table1:
            continue
        for obj, key, marks in OBJ_KEYS:
            c = r.get(key) or {}
            for k in marks:
                ours, theirs = c.get(k), table1[r["method"]][key].get(k)
                if ours is None and theirs is None:
                    continue
                total += 1
                if ours != theirs:
                    t = table1[r["method"]][key]
                    diffs.append(f"- {r['name']}, {obj} {LABELS[k]}: mesh {fmt.mark(ours)}, Table I {fmt.mark(theirs)}. "
                                 f"m_N mesh {fmt.fixed(c.get('m_final'), 6)}, Table I {fmt.fixed(t.get('m_final'), 6)}; answer to "
                                 f"the scheme's own basin minimizer (max node distance) mesh "
                                 f"{fmt.sci(c.get('answer_vs_basin_distance'), 1)}, Table I {fmt.sci(t.get('answer_vs_basin_distance'), 1)}; "
                                 f"eps_OL mesh {fmt.sci(c.get('eps_ol'), 1)}, Table I {fmt.sci(t.get('eps_ol'), 1)}; mesh answer from "
                                 f"{c.get('start') or '-'}, Table I's from {t.get('start') or '-'}"
                                 + (" (a start the mesh's reduced set does not hold: the mesh's best start ends "
                                    "at another local minimizer)" if k == "optim" and t.get("start")
                                    and t["start"] not in _start_labels(data["meta"]["multistart"]) else ""))
    out.append(f"{total - len(diffs)} of {total} marks agree with `{data['meta']['solver']}/table1.json`."
               + (" Differences:" if diffs else ""))
    return out + (["", *diffs] if diffs else [])


def _start_labels(ms) -> set:
    """The labels ocp.problem.starting_set gives the starts of a multi-start set."""
    return {f"line(s={s:g}, Tz={tz:g})" for s in ms["s"] for tz in ms["lateral_thrust"]}


def _timing(data, by, order, nodes) -> list:
    meta = data["meta"]
    t = meta["timing"]
    out = ["", "## Warm-solve time", "",
           f"Each case re-solved from its own answer (warm: exact-Hessian phase only), {t['repeats']} times after "
           f"one untimed solve that builds the solver; median wall s of the solve alone (min–max), and the median "
           f"iterations. Timing cases ran {t['workers']} at a time ({t['executor']})."]
    for obj, key, _ in OBJ_KEYS:
        rows = []
        for m in order:
            cells = []
            for n in nodes:
                w = ((by[m].get(n) or {}).get("warm_solve_s") or {}).get(obj)
                cells.append("-" if not w else f"{w['median']:.3f} ({w['min']:.3f}–{w['max']:.3f}) {w['iterations']} it")
            rows.append(f"| {_name(by, m)} | " + " | ".join(cells) + " |")
        out += ["", f"{obj}:", "", "| Method | " + " | ".join(f"N = {n}" for n in nodes) + " |",
                "|---|" + "---|" * len(nodes), *rows]
    return out


# ---------------------------------------------------------------- figures

def figures(data: dict, folder: Path) -> list:
    import matplotlib

    matplotlib.use("Agg")
    return [fig_min_nodes(data, Path(folder) / "mesh_min_nodes.png"),
            fig_eps(data, Path(folder) / "mesh_eps_ol.png"),
            fig_warm(data, Path(folder) / "mesh_warm_time.png")]


def _node_axis(ax, nodes, log=True):
    from matplotlib.ticker import NullFormatter

    if log:
        ax.set_xscale("log")
    ax.set_xticks(nodes)
    ax.set_xticklabels([str(n) for n in nodes])
    ax.xaxis.set_minor_formatter(NullFormatter())


def _log_log_panel(ax, nodes, title: str, ncol: int) -> None:
    """A per-objective panel against N: log-log axes, node ticks, grid, the legend under the panel."""
    ax.set_yscale("log")
    _node_axis(ax, nodes)
    ax.set_xlabel("number of nodes N (log scale)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.25)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, ncol=ncol, loc="upper center", bbox_to_anchor=(0.5, -0.13), frameon=False)


def fig_min_nodes(data, path: Path) -> Path:
    import matplotlib.pyplot as plt

    by, order = _by(data)
    nodes = data["meta"]["nodes"]
    mins = min_passing_nodes(data)
    fig, ax = plt.subplots(figsize=(9, 0.42 * len(order) + 1.8))
    ys = {m: len(order) - 1 - i for i, m in enumerate(order)}
    right = nodes[-1] * 1.6 if len(nodes) > 1 else nodes[-1] + 2
    for m in order:
        y = ys[m]
        for n in nodes:
            r = by[m].get(n) or {}
            v = (r.get("max_fuel") or {}).get("ol")
            if r.get("not_applicable"):
                ax.plot(n, y, marker="s", ms=6, mfc="none", mec="0.6", ls="none")
            elif v is True:
                ax.plot(n, y, marker="o", ms=7, color="tab:green", ls="none")
            elif v is False:
                ax.plot(n, y, marker="x", ms=7, mew=2, color="tab:red", ls="none")
            else:
                ax.plot(n, y, marker="o", ms=6, mfc="none", mec="0.5", ls="none")
        first = mins[m]["first"]
        if first is None:
            ax.text(nodes[-1] * 1.08, y, f"never (N ≤ {nodes[-1]})", va="center", color="tab:red", fontsize=9,
                    fontweight="bold")
        else:
            ax.plot(first, y, marker="D", ms=13, mfc="none", mec="k", mew=1.6, ls="none")
            ax.text(nodes[-1] * 1.08, y, f"from N = {first}", va="center", color="tab:green", fontsize=9,
                    fontweight="bold")
            if not mins[m]["stays"]:
                ax.text(nodes[-1] * 1.08, y - 0.3, "fails again at larger N", va="center", color="tab:orange",
                        fontsize=7)
    ax.set_yticks([ys[m] for m in order])
    ax.set_yticklabels([_name(by, m) for m in order])
    _node_axis(ax, nodes)
    ax.set_xlim(nodes[0] / 1.15, right)
    ax.set_ylim(-0.7, len(order) - 0.3)
    ax.set_xlabel("number of nodes N (log scale)")
    ax.set_title(f"Smallest N at which max-fuel OL passes (ε_OL ≤ {data['meta']['validation']['ol_tol']:g}), "
                 f"{data['meta']['solver']}", pad=22)
    ax.grid(True, axis="x", alpha=0.3)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], marker="o", color="tab:green", ls="none", label="OL ✓"),
               Line2D([], [], marker="x", color="tab:red", mew=2, ls="none", label="OL ×"),
               Line2D([], [], marker="D", mfc="none", mec="k", ms=10, ls="none", label="smallest passing N"),
               Line2D([], [], marker="o", mfc="none", mec="0.5", ls="none", label="not judged"),
               Line2D([], [], marker="s", mfc="none", mec="0.6", ls="none", label="n/a (BDF start-up only)")]
    ax.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=5, fontsize=8, frameon=False)
    fig.tight_layout()
    provenance.save_figure(fig, path, dpi=130)
    plt.close(fig)
    return path


def _styles(order):
    import matplotlib.pyplot as plt

    cmap = plt.get_cmap("tab20")
    marks = "o^sv<>DpP*hX8d"
    return {m: dict(color=cmap(i % 20), marker=marks[i % len(marks)]) for i, m in enumerate(order)}


def _eps_points(by, m, nodes, key):
    """(N, eps_OL) of scheme m's stored answers at the node counts that have a positive eps_OL."""
    ns, vs = [], []
    for n in nodes:
        v = ((by[m].get(n) or {}).get(key) or {}).get("eps_ol")
        if v is not None and v > 0:
            ns.append(n)
            vs.append(v)
    return ns, vs


def eps_slope(by, m, nodes, key):
    return _slope(*_eps_points(by, m, nodes, key))


def _slope(ns, vs):
    """Least-squares slope of log eps against log N over the largest three N (the observed order, negated)."""
    pts = [(math.log(n), math.log(v)) for n, v in zip(ns, vs) if v and v > 0][-3:]
    if len(pts) < 2:
        return None
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    den = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / den if den else None


def fig_eps(data, path: Path) -> Path:
    import matplotlib.pyplot as plt

    by, order = _by(data)
    nodes = data["meta"]["nodes"]
    st = _styles(order)
    tol = data["meta"]["validation"]["ol_tol"]
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.6), sharey=True)
    for ax, (obj, key, _) in zip(axes, OBJ_KEYS):
        for m in order:
            ns, vs = _eps_points(by, m, nodes, key)
            if ns:
                k = _slope(ns, vs)
                ax.plot(ns, vs, lw=1.3, ms=5, label=f"{_name(by, m)}" + (f" (slope {k:.1f})" if k is not None else ""),
                        **st[m])
        ax.axhline(tol, color="k", ls="--", lw=1.2, label=f"OL tolerance {tol:g}")
        _log_log_panel(ax, nodes, f"{obj}: open-loop landing miss of each scheme's own answer", ncol=3)
    axes[0].set_ylabel("ε_OL = ‖r_OL(t_f) − r_N‖ (normalized length)")
    fig.suptitle("ε_OL against N (slope: log-log fit over the three largest N, i.e. minus the observed order)",
                 fontsize=10)
    fig.set_size_inches(13, 7.4)
    fig.tight_layout()
    provenance.save_figure(fig, path, dpi=130)
    plt.close(fig)
    return path


def fig_warm(data, path: Path) -> Path:
    import matplotlib.pyplot as plt

    by, order = _by(data)
    nodes = data["meta"]["nodes"]
    st = _styles(order)
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.6), sharey=True)
    for ax, (obj, _, _) in zip(axes, OBJ_KEYS):
        for m in order:
            ns, med, lo, hi = [], [], [], []
            for n in nodes:
                w = ((by[m].get(n) or {}).get("warm_solve_s") or {}).get(obj)
                if w:
                    ns.append(n)
                    med.append(w["median"])
                    lo.append(w["median"] - w["min"])
                    hi.append(w["max"] - w["median"])
            if ns:
                ax.errorbar(ns, med, yerr=[lo, hi], lw=1.2, ms=5, capsize=2, label=_name(by, m), **st[m])
        _log_log_panel(ax, nodes, f"{obj}: warm re-solve from its own answer", ncol=4)
    t = data["meta"]["timing"]
    axes[0].set_ylabel(f"wall time of one solve, s (median of {t['repeats']}, bars min–max)")
    fig.suptitle(f"{data['meta']['solver']} warm-solve time against N ({t['workers']} timing case(s) at a time)",
                 fontsize=10)
    fig.tight_layout()
    provenance.save_figure(fig, path, dpi=130)
    plt.close(fig)
    return path
