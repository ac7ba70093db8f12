"""The closed-loop report's figures, from the stored episodes: touchdown errors per scheme, solve time per
re-plan against Delta, fuel against the first plan's (the open-loop optimum from the same initial state),
and one flown trajectory with its plans. Units are nondimensional (the problem's)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ocp import methods as M

from compare import solvers, style
from compare.store.provenance import save_figure

MARKERS = {"ipopt": "o", "scvx": "s", "fatrop": "^", "pipeline": "D", "scvx-aa": "v", "scvx-fo": "<", "ptr": ">"}
FLOOR = 1e-12  # a zero error drawn on a log axis


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _flown(records: dict):
    return [(k, r) for k, r in records.items() if r.get("status") == "flown"]


def _methods(records: dict) -> list:
    return sorted({k[1] for k in records}, key=M.ALL_IDS.index)


def _solvers(records: dict) -> list:
    return sorted({k[0] for k in records}, key=list(solvers.names()).index)


def _empty(ax, text):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)
    ax.set_axis_off()


def _major_labels_only(ax):
    """Log axes over less than a decade label every minor tick, and the labels overlap: label 1, 2 and 5
    of each decade, in plain numbers."""
    from matplotlib.ticker import LogLocator, NullFormatter, FuncFormatter

    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() != "log":
            continue
        axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:.3g}"))
        axis.set_minor_formatter(NullFormatter())


def main_period(records: dict):
    """The Delta most campaign episodes were flown at (the scatter shows one Delta)."""
    counts: dict = {}
    for k in records:
        counts[k[2]] = counts.get(k[2], 0) + 1
    return max(sorted(counts), key=lambda d: counts[d]) if counts else None


def touchdown(records: dict, cfg: dict, ol_tol: float, path: Path) -> Path:
    plt = _plt()
    camp = records["campaign"]
    d = main_period(camp)
    shown = {k: r for k, r in _flown(camp) if k[2] == d}
    methods = _methods(shown) or ["rk4"]
    cols = min(4, len(methods))
    rows_ = -(-len(methods) // cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(3.6 * cols, 3.3 * rows_ + 0.6), squeeze=False, sharex=True, sharey=True)
    for ax, m in zip(axes.flat, methods):
        for s in _solvers(shown):
            pts = np.array([(r["position_error"], r["velocity_error"]) for k, r in shown.items() if k[:2] == (s, m)])
            if pts.size:
                ax.scatter(np.maximum(pts[:, 0], FLOOR), np.maximum(pts[:, 1], FLOOR), s=16, alpha=0.7,
                           marker=MARKERS.get(s, "o"), color=style.color(m), edgecolor="k", linewidth=0.3,
                           label=solvers.get(s).label)
        ax.axvline(ol_tol, color="r", ls="--", lw=1, label=f"ol_tol = {ol_tol:g}")
        ax.axhline(cfg["judge"]["velocity_tol"], color="0.4", ls=":", lw=1,
                   label=f"velocity_tol = {cfg['judge']['velocity_tol']:g}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        _major_labels_only(ax)
        ax.set_title(style.name(m), color=style.color(m))
        ax.grid(which="both", alpha=0.2)
        ax.legend(fontsize=7, loc="upper left")
    for ax in axes.flat[len(methods):]:
        ax.set_axis_off()
    if not shown:
        _empty(axes.flat[0], "no campaign episodes flown yet")
    for ax in axes[-1]:
        ax.set_xlabel("touchdown position error |r - r_site| [-]")
    for ax in axes[:, 0]:
        ax.set_ylabel("touchdown velocity error [-]")
    fig.suptitle(f"Closed loop under disturbances, Δ = {d:g} (nondimensional units)" if d is not None
                 else "Closed loop under disturbances", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def solve_time(records: dict, cfg: dict, path: Path) -> Path:
    """Per solver family one panel: each scheme's p95 solve time per re-plan against Delta (the nominal and
    the disturbed episodes' successful re-plans pooled), with the lateness budget; one legend of schemes."""
    plt = _plt()
    pool = {**records["campaign"], **{("nominal",) + k: r for k, r in records["nominal"].items()}}
    series: dict = {}
    for k, r in pool.items():
        s, m, d = k[-4], k[-3], k[-2]
        series.setdefault((s, m), {}).setdefault(d, []).extend(p["solve_s"] for p in r.get("replans", []) if p.get("success"))
    fams = sorted({s for s, _ in series}, key=list(solvers.names()).index) or ["-"]
    fig, axes = plt.subplots(1, len(fams), figsize=(4.2 * len(fams) + 1.0, 4.6), sharey=True, squeeze=False)
    axes = axes[0]
    periods = sorted({d for v in series.values() for d in v})
    shown = {}
    for ax, fam in zip(axes, fams):
        for (s, m), by in sorted(series.items(), key=lambda kv: M.ALL_IDS.index(kv[0][1])):
            ds = [d for d in sorted(by) if by[d]]
            if s != fam or not ds:
                continue
            line, = ax.plot(ds, [np.percentile(by[d], 95) for d in ds], marker=MARKERS.get(s, "o"),
                            color=style.color(m), lw=1.2, ms=4)
            shown.setdefault(style.name(m), line)
        if periods:
            t = cfg["timing"]
            grid = np.array([min(periods) * 0.8, max(periods) * 1.25])
            budget, = ax.plot(grid, t["budget"] * grid * t["time_unit_s"], color="k", ls="--", lw=1)
            shown.setdefault(f"budget = {t['budget']:g} Δ x {t['time_unit_s']:g} s", budget)
            ax.set_xscale("log")
            ax.set_yscale("log")
            _major_labels_only(ax)
            ax.set_xticks(periods, [f"{d:g}" for d in periods])
        else:
            _empty(ax, "no re-plans stored yet")
        ax.set_title(solvers.get(fam).label if fam != "-" else "", fontsize=10)
        ax.set_xlabel("re-planning period Δ [nondimensional time]")
        ax.grid(which="both", alpha=0.2)
    axes[0].set_ylabel("p95 solve time per re-plan [s wall clock]")
    fig.suptitle("Solve time per re-plan against Δ (nominal and disturbed re-plans pooled; above the dashed "
                 "line a re-plan is late)", fontsize=10)
    if shown:
        fig.legend(list(shown.values()), list(shown), fontsize=7, loc="lower center", ncol=min(8, len(shown)),
                   frameon=False)
    fig.tight_layout(rect=(0, 0.12 if len(shown) > 8 else 0.08, 1, 0.95))
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def fuel(records: dict, path: Path) -> Path:
    """Per scheme, the fuel burnt in closed loop over the first plan's (the open-loop optimum from the same
    initial state): campaign episodes as small jittered points, the nominal loop (every Delta) as large ones."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9.0, 4.6))
    methods = sorted({k[1] for recs in records.values() for k in recs}, key=M.ALL_IDS.index)
    rng = np.random.default_rng(0)  # horizontal jitter of the points only
    seen = set()
    for j, m in enumerate(methods):
        for part, size, alpha in (("campaign", 12, 0.6), ("nominal", 50, 1.0)):
            recs = records[part]
            for si, s in enumerate(_solvers(recs)):
                ratio = np.array([r["fuel"] / r["planned_fuel"] for k, r in _flown(recs) if k[:2] == (s, m)
                                  and r.get("planned_fuel")])
                if not ratio.size:
                    continue
                shift = (si - 0.5 * (len(_solvers(recs)) - 1)) * 0.25
                ax.scatter(j + shift + rng.uniform(-0.06, 0.06, ratio.size), ratio, s=size, alpha=alpha,
                           marker=MARKERS.get(s, "o"), color=style.color(m), edgecolor="k", linewidth=0.3)
                seen.add((s, part, size))
    if methods:
        from matplotlib.lines import Line2D

        # the legend says what marker and size mean; the colour is the scheme's, named on its tick
        handles = [Line2D([], [], ls="", marker=MARKERS.get(s, "o"), ms=size ** 0.5, color="0.6", mec="k", mew=0.3,
                          label=f"{solvers.get(s).label}, {part}") for s, part, size in sorted(seen)]
        handles.append(ax.axhline(1.0, color="k", lw=0.8, ls="--", label="closed loop = open-loop optimum"))
        ax.set_xticks(range(len(methods)), [style.name(m) for m in methods], rotation=40, ha="right")
        for tick, m in zip(ax.get_xticklabels(), methods):
            tick.set_color(style.color(m))
        ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    else:
        _empty(ax, "no episodes flown yet")
    ax.set_xlabel("scheme")
    ax.set_ylabel("fuel burnt / first plan's fuel [-]")
    ax.set_title("Fuel in closed loop against the open-loop optimum from the same initial state "
                 "(nondimensional mass)", fontsize=9)
    ax.grid(axis="y", alpha=0.2)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def pick_episode(records: dict):
    """The episode the trajectory figure shows: the first campaign episode of RK4 (else of the first scheme),
    else the nominal one."""
    for recs in (records["campaign"], records["nominal"]):
        flown = sorted(_flown(recs), key=lambda kv: (kv[0][1] != "rk4", list(solvers.names()).index(kv[0][0]),
                                                       M.ALL_IDS.index(kv[0][1]), kv[0][2], kv[0][3]))
        if flown:
            return flown[0]
    return None


def trajectory(records: dict, path: Path) -> Path:
    plt = _plt()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.4))
    got = pick_episode(records)
    if got is None:
        _empty(ax, "no episodes flown yet")
        _empty(bx, "")
    else:
        (s, m, d, i), r = got
        fl = r["flight"]
        rr = np.array(fl["r"])
        plans = [r["first_plan"]] + [p for p in r["replans"] if p.get("used")]
        cmap = plt.get_cmap("viridis")
        for j, p in enumerate(plans):
            c = cmap(j / max(len(plans) - 1, 1))
            pr = np.array(p["r"])
            ax.plot(pr[:, 1], pr[:, 0], ls="--", marker=".", ms=4, lw=0.8, color=c,
                    label=f"plan at t = {p['t']:.2f}" if j in (0, len(plans) - 1) else None)
            U = np.array(p["U"])
            tt = p["t"] + p["s"] * np.linspace(0.0, 1.0, U.shape[0] + 1)
            bx.step(tt, np.append(np.linalg.norm(U, axis=1), np.linalg.norm(U[-1])), where="post", ls="--", lw=0.8,
                    color=c)
        ax.plot(rr[:, 1], rr[:, 0], color=style.color(m), lw=2, label="flown (true dynamics)")
        ax.plot([0], [0], marker="x", color="k", ms=8, label="landing site")
        pieces = np.array(fl["pieces"])
        bx.hlines(np.linalg.norm(pieces[:, 2:], axis=1), pieces[:, 0], pieces[:, 1], color=style.color(m), lw=2,
                  label="flown command |T|")
        for p in r["replans"]:
            if not p.get("used"):
                bx.axvline(p["t"], color="r", lw=0.8, ls=":")
        ax.set_xlabel("downrange r_y [-]")
        ax.set_ylabel("altitude r_x [-]")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.2)
        what = "nominal" if got[1] in records["nominal"].values() else f"episode {i}"
        ax.set_title(f"{style.name(m)}, {solvers.get(s).label}, Δ = {d:g}, {what}: flown path and plans", fontsize=9)
        bx.set_xlabel("time t [-]")
        bx.set_ylabel("commanded thrust |T_B| [-]")
        bx.set_title("commanded thrust: flown (solid), each plan (dashed); red: a re-plan not used", fontsize=9)
        bx.legend(fontsize=7)
        bx.grid(alpha=0.2)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path
