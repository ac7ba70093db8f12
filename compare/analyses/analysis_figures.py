"""The five figures of `python -m compare analyze`, each drawn from `analysis.json` alone."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ocp import methods as M  # noqa: E402

from compare import style  # noqa: E402
from compare.judge.validate import canonical  # noqa: E402
from compare.store.provenance import save_figure

NONDIM = "nondimensional"
_name, _color = style.name, style.color


def _save(fig, path: Path) -> Path:
    save_figure(fig, path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def qnorm_drift(data: dict, floor: float, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(10, 5.5))
    ids = [m for m in M.TABLE_ORDER if m in data]
    styles = ["-", "--", ":", "-."]
    for i, mid in enumerate(ids):
        d = np.maximum(np.abs(np.array(data[mid]["per_node"])), floor)
        ax.semilogy(np.arange(1, d.size + 1), d, styles[i % 4], marker="o", ms=3, color=_color(mid),
                    lw=2.2 if mid in style.FOCUS else 1.2, label=_name(mid))
    d = np.maximum(np.abs(np.array(data["adaptive_replay"]["per_node"])), floor)
    ax.semilogy(np.arange(1, d.size + 1), d, "k-", lw=2.5, label="adaptive replay (DOP853, rtol 1e-13)")
    ax.axhline(floor, color="0.6", lw=0.8)
    ax.text(d.size, floor * 0.35, f"exact zero shown at {floor:g}", fontsize=8, color="0.4", ha="right", va="top")
    ax.set_xlabel("node k")
    ax.set_ylabel(r"$|\,\|q_k\|_2 - 1\,|$  (" + NONDIM + ")")
    ax.set_title("Quaternion-norm drift: best-known max-fuel controls through each scheme's own map")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=7.5, ncol=2, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return _save(fig, path)


def _canon(X):
    # minimizers come in z-mirror pairs; show each in the orientation with sum(r_z) >= 0
    X = np.asarray(X, float)
    return canonical(X, np.zeros((X.shape[0] - 1, 3)))[0]


def projection_3d(cases: dict, reference_X, path: Path, solver_label: str) -> Path | None:
    ids = [m for m, c in cases.items() if c.get("projected_X") is not None]
    if not ids:
        return None
    fig = plt.figure(figsize=(5.2 * len(ids), 5.4))
    R = _canon(reference_X)
    for i, mid in enumerate(ids, 1):
        ax = fig.add_subplot(1, len(ids), i, projection="3d")
        c = cases[mid]
        ax.plot(R[:, 2], R[:, 3], R[:, 1], "k-o", ms=3, lw=2.5, label="best-known (dop853)")
        if c.get("unprojected_X") is not None:
            U = _canon(c["unprojected_X"])
            ax.plot(U[:, 2], U[:, 3], U[:, 1], "--s", ms=3, color="0.55",
                    label=f"unprojected, m_N = {c['unprojected_m']:.5f}")
        P = _canon(c["projected_X"])
        ax.plot(P[:, 2], P[:, 3], P[:, 1], "-^", ms=3, color=_color(mid.split(" ")[0]),
                label=f"projected P∘Ψ, m_N = {c['projected_m']:.5f}")
        ax.set_xlabel("r_y (" + NONDIM + ")")
        ax.set_ylabel("r_z (" + NONDIM + ")")
        ax.set_zlabel("r_x, up (" + NONDIM + ")")
        base = mid.split(" ")[0]
        title = f"{_name(base)} ({solver_label})"
        if base != mid:  # a warm-started projected case beside the multi-start unprojected one
            title += "\nprojected: one warm start from the best-known;\nunprojected: the study's multi-start answer"
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=7.5, loc="upper left")
        ax.view_init(elev=20, azim=-60)
    warm = any(" " in m for m in ids)  # three-line subplot titles need the headline higher up
    fig.suptitle("Max-fuel minimizers with and without quaternion projection (mirror pairs aligned: z ↦ −z)",
                 fontsize=11, y=1.08 if warm else 1.0)
    return _save(fig, path)


def lte(data: dict, path: Path) -> Path:
    fig, (a, b) = plt.subplots(1, 2, figsize=(14, 5.2), sharey=True)
    for mid in ("rk4", "gl2", "dopri5"):
        if mid not in data:
            continue
        d, e = np.array(data[mid]["per_step"]), np.array(data[mid]["estimate"])
        k = np.arange(1, d.size + 1)
        c = _color(mid)
        a.semilogy(k, d, "-o", color=c, lw=2, label=f"{_name(mid)}: true one-step error")
        a.semilogy(k, e, "--", marker="x", color=c, lw=1.4,
                   label=f"{_name(mid)}: principal B-series term (h^{data[mid]['order'] + 1})")
    a.set_title("As paper Fig. 4: RK4, GL2, RK5")
    for mid in M.TABLE_ORDER:
        if mid not in data:
            continue
        d = np.array(data[mid]["per_step"])
        b.semilogy(np.arange(1, d.size + 1), d, "-o", ms=3, color=_color(mid),
                   lw=2 if mid in style.FOCUS else 1, label=f"{_name(mid)} (p={data[mid]['order']})")
    b.set_title("True one-step error, every one-step scheme")
    for ax in (a, b):
        ax.set_xlabel("interval k (step from node k-1 to node k)")
        ax.grid(True, which="major", alpha=0.3)
    a.set_ylabel(r"$\|\Psi_h(x_{k-1}) - \Phi_h(x_{k-1})\|_2$, full state (" + NONDIM + ")")
    a.legend(fontsize=7.5)
    b.legend(fontsize=7, ncol=2, loc="lower right")
    fig.suptitle("Per-step local error along the best-known max-fuel trajectory (each step from the true state)",
                 fontsize=11)
    return _save(fig, path)


def _answer_scheme(key: str) -> tuple[str, str]:
    """'ipopt/bdf6' -> ('ipopt', 'bdf6'): how the stiffness part names a stored answer."""
    solver, mid = key.split("/", 1)
    return solver, mid


def _peak_labels(ax, labels, gap: float = 0.09) -> None:
    """Name each peak (text, x, y, colour) at its height on a log axis, the names pushed apart to at least
    `gap` decades (highest first) and kept inside the axes, each joined to its peak by a thin line."""
    if not labels:
        return
    labels = sorted(labels, key=lambda t: -t[2])
    ys, last = [], None
    for _text, _x, y, _c in labels:
        ly = np.log10(y) if last is None else min(np.log10(y), last - gap)
        ys.append(ly)
        last = ly
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, max(hi, 10 ** (ys[0] + 0.25)))
    x_text = ax.get_xlim()[1] + 0.2
    for (text, x, y, c), ly in zip(labels, ys):
        ax.annotate(text, (x, y), xytext=(x_text, 10 ** ly), textcoords="data", fontsize=7.5, color=c,
                    va="center", annotation_clip=False,
                    arrowprops={"arrowstyle": "-", "color": c, "lw": 0.6, "alpha": 0.7})


def stiffness(data: dict, bound: float, path: Path) -> Path:
    """Left: the ratio at every node of the best-known minimizers (black) and of every scheme's own answer
    (grey; an answer whose ratio passes the paper's bound in its scheme's colour, named at its maximum).
    Right: the spectral radius times the physical step. Legends sit below the axes, off the data."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(15, 6.2), gridspec_kw={"wspace": 0.5})
    dash = {"min-fuel": "--", "max-fuel": "-"}
    above = []
    for obj in ("min-fuel", "max-fuel"):
        d = data[obj]
        for j, (key, rec) in enumerate(d["answers"].items()):
            k = np.arange(1, len(rec["ratio"]) + 1)
            if rec["max_ratio"] > bound:
                above.append((obj, key, rec))
                continue
            a.semilogy(k, rec["ratio"], dash[obj], color="0.6", alpha=0.35, lw=0.8,
                       label=f"{obj}: the schemes' own answers, all below {bound:g}" if j == 0 else None)
        bk = d["best_known"]
        a.semilogy(np.arange(1, len(bk["ratio"]) + 1), bk["ratio"], dash[obj], marker="o", color="k", lw=2.2,
                   label=f"{obj}: best-known minimizer (max {bk['max_ratio']:.1f})")
        b.plot(np.arange(1, len(bk["spectral_radius"]) + 1), np.array(bk["spectral_radius"]) * d["step"], dash[obj],
               marker="o", color="k", lw=2, label=f"{obj} best-known (Δt = s h = {d['step']:.3f})")
    # an answer above the bound: its scheme's colour, its name and value at its peak; two answers of one
    # scheme and objective (Ipopt and SCvx at the same point) share one label
    shown, labels = {}, []
    for obj, key, rec in sorted(above, key=lambda t: -t[2]["max_ratio"]):
        solver, mid = _answer_scheme(key)
        r = np.array(rec["ratio"])
        k = np.arange(1, r.size + 1)
        a.semilogy(k, r, dash[obj], color=_color(mid), lw=1.6,
                   label=f"{_name(mid)}, {obj}, {'Ipopt' if solver == 'ipopt' else 'SCvx'}: max {rec['max_ratio']:.0f}")
        i = int(np.argmax(r))
        tag = (mid, obj, round(float(r[i])))
        if tag not in shown:
            shown[tag] = True
            labels.append((f"{_name(mid)} ({obj}) {r[i]:.0f}", k[i], r[i], _color(mid)))
    _peak_labels(a, labels)
    a.axhline(bound, color="k", ls=":", lw=1.4, label=f"paper's bound {bound:g}")
    a.set_xlabel("node k")
    a.set_ylabel("stiffness ratio max|λ| / min|λ≠0|  (dimensionless)")
    a.set_title(f"Stiffness ratio of ∂f/∂x (physical time) at every node\n(answers above {bound:g} in their scheme's colour)",
                fontsize=10)
    a.grid(True, which="major", alpha=0.3)
    a.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    b.set_xlabel("node k")
    b.set_ylabel("max|λ| · Δt  (dimensionless)")
    b.set_title("Spectral radius times the physical step (best-known minimizers)", fontsize=10)
    b.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13))
    b.grid(True, alpha=0.3)
    return _save(fig, path)


def projection_measures(cases: dict, best_m: float, vcfg: dict, path: Path, solver_label: str) -> Path | None:
    """Per scheme, without and with the projection P∘Ψ: m_N against the best-known, the two Optim
    distances (objective gap and node distance of the scheme's own minimizer in the best-known basin) with
    their tolerances, and ε_OL with its tolerance: the quantities the paper's projection claim is about."""
    ids = [k for k, c in cases.items() if (c.get("projected") or {}).get("m_final") is not None]
    if not ids:
        return None
    panels = (("m_final", "terminal mass m_N (" + NONDIM + ")", None, False),
              ("basin_objective_gap", "objective gap |J − J_best| / |J_best|", vcfg["optim_basin_objective_rtol"], True),
              ("basin_state_distance", "node distance to the best-known (" + NONDIM + ")", vcfg["optim_basin_state_tol"], True),
              ("eps_ol", "ε_OL, open-loop terminal miss (" + NONDIM + ")", vcfg["ol_tol"], True))
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.8))
    x = np.arange(len(ids))
    w = 0.38
    for ax, (key, label, tol, log) in zip(axes, panels):
        for side, dx, hatch in (("unprojected", -w / 2, "//"), ("projected", w / 2, "")):
            v = [(cases[k].get(side) or {}).get(key) for k in ids]
            v = [np.nan if y is None else y for y in v]
            bars = ax.bar(x + dx, v, w, color=[_color(k.split(" ")[0]) for k in ids], hatch=hatch,
                          edgecolor="k", alpha=0.55 if side == "unprojected" else 1.0,
                          label="Ψ (unprojected)" if side == "unprojected" else "P∘Ψ (projected)")
            for rect, y, k in zip(bars, v, ids):
                mark = ""
                if key == "basin_state_distance":  # Optim needs both distances within their tolerances
                    mark = " ✓" if (cases[k].get(side) or {}).get("optim") else " ×"
                if key == "eps_ol":
                    mark = " ✓" if (cases[k].get(side) or {}).get("ol") else " ×"
                fmt_ = ".6f" if key == "m_final" else ".1e"
                ax.annotate(f"{y:{fmt_}}{mark}", (rect.get_x() + rect.get_width() / 2, y), xytext=(0, 2),
                            textcoords="offset points", ha="center", va="bottom", fontsize=6.5, rotation=90)
        if key == "m_final":
            ax.axhline(best_m, color="k", ls="--", lw=1.2, label=f"best-known m_N = {best_m:.6f}")
            lo = min(best_m, *[(cases[k].get(s) or {}).get("m_final", best_m) for k in ids for s in ("unprojected", "projected")])
            hi = max(best_m, *[(cases[k].get(s) or {}).get("m_final", best_m) for k in ids for s in ("unprojected", "projected")])
            ax.set_ylim(lo - 0.6 * (hi - lo), hi + 0.9 * (hi - lo))
            ax.set_title("m_N (max-fuel minimizes it: lower is better)", fontsize=9.5)
        else:
            ax.axhline(tol, color="k", ls=":", lw=1.4, label=f"tolerance {tol:g}")
            ax.set_yscale("log")
            ax.set_title({"basin_objective_gap": "Optim distance 1: objective gap",
                          "basin_state_distance": "Optim distance 2: node distance (mark: Optim)",
                          "eps_ol": "open-loop replay (mark: OL)"}[key], fontsize=9.5)
            lo_, hi_ = ax.get_ylim()
            ax.set_ylim(lo_, hi_ * 30)
        ax.set_ylabel(label, fontsize=8.5)
        ax.set_xticks(x, [_name(k.split(" ")[0]) + (" (warm)" if " " in k else "") for k in ids], fontsize=8.5)
        ax.grid(True, axis="y", which="major", alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"Quaternion projection P∘Ψ, max-fuel, {solver_label}: hatched = without, solid = with "
                 "(colour: the scheme)", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def gte(data: dict, groups: tuple, path: Path) -> Path:
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(17, 5.2))
    ref = data["gl2"]
    k = np.arange(1, len(ref["amplification"]) + 1)
    for g, st in zip(groups, ("-", "--", ":", "-.", "-")):
        v = np.array(ref["amplification_by_group"][g])
        if np.any(v > 0):
            a.semilogy(k, v, st, marker="o", ms=3, lw=1.8, label=f"defect in {'ω' if g == 'omega' else g} only")
    a.semilogy(k, ref["amplification"], "k-", lw=2.5, label="any direction (full state)")
    a.set_title("Amplification of a defect made on interval k\nto the terminal position (GL2's map; all maps alike)",
                fontsize=10)
    a.set_xlabel("interval k")
    a.set_ylabel(r"$\|P_r\, T_k\|_2$ (spectral norm, dimensionless)")
    a.legend(fontsize=8)
    for mid in ("rk4", "dopri5", "gl2", "rk6"):
        if mid in data:
            b.semilogy(k, data[mid]["contribution"], "-o", ms=3, color=_color(mid), lw=2, label=_name(mid))
    b.set_title("Each interval's share of the terminal miss", fontsize=10)
    b.set_xlabel("interval k")
    b.set_ylabel(r"$\|P_r\, T_k\, \delta_k\|_2$ (" + NONDIM + ")")
    b.legend(fontsize=8)
    ids = [m for m in M.TABLE_ORDER if m in data]
    x = np.arange(len(ids))
    w = 0.27
    # measure types in greys: the colours belong to the schemes
    c.bar(x - w, [data[m]["predicted_eps"] for m in ids], w, label="predicted (linearized, vs true flow)",
          color="0.2")
    c.bar(x, [data[m]["nonlinear_eps"] for m in ids], w, label="nonlinear map vs true flow", color="0.55")
    c.bar(x + w, [data[m]["measured_eps"] or np.nan for m in ids], w, label="Ref OL (study: vs best-known node)",
          color="0.85", edgecolor="k")
    c.axhline(1e-2, color="k", ls="--", lw=1, label="Ref OL tolerance 1e-2")
    c.set_yscale("log")
    c.set_xticks(x, [_name(m) for m in ids], rotation=60, ha="right", fontsize=8)
    c.set_ylabel("terminal position miss (" + NONDIM + ")")
    c.set_title("Terminal miss of the best-known controls through each map", fontsize=10)
    c.legend(fontsize=7.5)
    for ax in (a, b, c):
        ax.grid(True, which="major", alpha=0.3)
    return _save(fig, path)
