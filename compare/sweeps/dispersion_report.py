"""The dispersion campaign's report: per scheme x solver x objective the share of samples that converge
and the share that converge AND pass OL, each with a 95 % Wilson score interval; `dispersion.json`
(read by `python -m compare recommend`), `dispersion.md` and two figures, rebuilt from the case records."""
from __future__ import annotations

import math
import os
import platform
import statistics
from pathlib import Path

import numpy as np

from ocp import methods as M
from ocp.solution import versions

from compare import fmt, solvers
from compare.store.provenance import save_figure, write_text
from compare.store.summary import write_summary

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile: a two-sided 95 % interval


def wilson(successes: int, n: int, z: float = Z95) -> list:
    """The Wilson score interval [lo, hi] of a binomial proportion successes / n. Unlike the normal
    (Wald) interval it stays inside [0, 1] and is not empty at 0 or n successes, which is where a pass
    rate of a good scheme sits."""
    if n <= 0:
        return [0.0, 1.0]
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return [max(0.0, centre - half), min(1.0, centre + half)]


def _median(v):
    v = [x for x in v if x is not None]
    return float(statistics.median(v)) if v else None


def rows(records: list, cfg: dict) -> list:
    """One row per (solver, objective, method) in config order."""
    out = []
    for s in cfg["solvers"]:
        for o in cfg["objectives"]:
            for m in cfg["methods"]:
                rs = [r for r in records if (r["solver"], r["objective"], r["method"]) == (s, o, m)]
                n = len(rs)
                conv = sum(1 for r in rs if r.get("success"))
                ok = sum(1 for r in rs if r.get("success") and r.get("ol"))
                eps_conv = [r.get("eps_ol") for r in rs if r.get("success")]
                out.append({
                    "method": m, "name": M.get(m).name, "solver": s, "objective": o, "samples": n,
                    "converged": conv, "passed_ol": ok,
                    "converged_rate": conv / n if n else None, "pass_rate": ok / n if n else None,
                    "pass_ci95": wilson(ok, n), "converged_ci95": wilson(conv, n),
                    # eps_OL over the converged samples (a failed solve's replay error is not an answer's)
                    "median_eps_ol": _median(eps_conv),
                    "p90_eps_ol": float(np.percentile([e for e in eps_conv if e is not None], 90))
                    if any(e is not None for e in eps_conv) else None,
                    "max_eps_ol": max((e for e in eps_conv if e is not None), default=None),
                    # the solver's wall time per sample (its one-time build of this sample's NLP included)
                    "median_wall_s": _median([r.get("wall_s") for r in rs]),
                    "median_solve_s": _median([r.get("solve_s") for r in rs]),  # the solver's calls alone
                    "min_solve_s": min((r["solve_s"] for r in rs if r.get("solve_s") is not None), default=None),
                    "max_solve_s": max((r["solve_s"] for r in rs if r.get("solve_s") is not None), default=None),
                    "median_iterations": _median([r.get("iterations") for r in rs]),
                    "median_m_final": _median([r.get("m_final") for r in rs if r.get("success")]),
                    "median_t_final": _median([r.get("t_final") for r in rs if r.get("success")]),
                    "statuses": _count(r.get("status") for r in rs),
                })
    return out


def _short(method: str) -> str:
    """rk4 -> RK4, gl3 -> GL3: the tick labels (the table has the full names)."""
    return method.upper()


def _count(values) -> dict:
    out: dict = {}
    for v in values:
        out[str(v)] = out.get(str(v), 0) + 1
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _pct(x):
    return fmt.DASH if fmt.missing(x) else f"{100 * x:.1f} %"


def _ci(ci):
    return f"[{100 * ci[0]:.1f}, {100 * ci[1]:.1f}] %"


def markdown(rows_: list, meta: dict) -> str:
    r = meta["ranges"]
    lines = [
        "# Monte-Carlo dispersions of the initial state", "",
        f"Made by `{meta['command']}`"
        + f". {meta['samples']} samples, seed {meta['seed']}, drawn once ({meta['distribution']} in the box, "
          "numpy `default_rng(seed)`), the same samples for every scheme, solver and objective.", "",
        "Offsets from the nominal initial state (normalized units; `configs/dispersion.toml`):", "",
        "| quantity | nominal | offset range |", "|---|---|---|",
    ]
    x0 = meta["problem"]["x_init"]
    nominal = {"m": x0[0], "r_x": x0[1], "r_y": x0[2], "r_z": x0[3], "v_x": x0[4], "v_y": x0[5], "v_z": x0[6]}
    for a, (lo, hi) in r.items():
        lines.append(f"| {a} | {nominal[a]:g} | [{lo:g}, {hi:g}] |")
    st = meta["start"]
    lines += ["", f"Start of each sample: `{st['mode']}`" + (
        " — the same scheme's nominal answer (Table I study case), its first node moved to the sample's "
        "initial state with the offset blended out linearly to touchdown, solved warm (exact-Hessian phase "
        "only)." if st["mode"] == "nominal" and st["warm"] else "."),
        "",
        f"Judged: **converged** = the solver's success; **pass** = converged and OL ✓ (the controls replayed "
        f"through the continuous dynamics from the sample's initial state land within eps_OL <= "
        f"{meta['ol_tol']:g} of the site). Rates with 95 % Wilson score intervals; eps_OL over the converged "
        "samples; wall = the solver's time per sample (Ipopt's build is paid once per scheme, objective and "
        "worker, in that worker's first sample). "
        f"The cases took {meta['cases_wall_s']:.0f} s of worker time in all (build, solve and replay, summed over "
        "the case files; cases solved beside each other on shared cores, or beside other work, take longer than "
        "alone: read the times as upper bounds).", "",
        "| objective | scheme | solver | converged | pass (conv. & OL) | pass 95 % CI | median eps_OL | p90 eps_OL "
        "| median iterations | median wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for x in rows_:
        lines.append(f"| {x['objective']} | {x['name']} | {solvers.get(x['solver']).label} "
                     f"| {x['converged']}/{x['samples']} ({_pct(x['converged_rate'])}) "
                     f"| {x['passed_ol']}/{x['samples']} ({_pct(x['pass_rate'])}) | {_ci(x['pass_ci95'])} "
                     f"| {fmt.sci(x['median_eps_ol'])} | {fmt.sci(x['p90_eps_ol'])} | {fmt.fixed(x['median_iterations'], 0)} "
                     f"| {fmt.fixed(x['median_wall_s'])} |" if x["samples"] else
                     f"| {x['objective']} | {x['name']} | {x['solver']} | no samples | | | | | | |")
    fails = [x for x in rows_ if x["samples"] and x["converged"] < x["samples"]]
    if fails:
        lines += ["", "Solver statuses where not every sample converged:", ""]
        lines += [f"- {x['objective']} {x['name']}: " + ", ".join(f"{k} {v}" for k, v in x["statuses"].items())
                  for x in fails]
    lines += ["", "![pass rate](pass_rate.png)", "", "![eps_OL](eps_ol.png)", ""]
    return "\n".join(lines)


def figure_pass_rate(rows_: list, cfg: dict, ol_tol: float, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    objs = cfg["objectives"]
    fig, axes = plt.subplots(1, len(objs), figsize=(5.2 * len(objs), 4.2), sharey=True, squeeze=False)
    for ax, o in zip(axes[0], objs):
        rs = [x for x in rows_ if x["objective"] == o and x["samples"]]
        labels = [_short(x["method"]) + ("" if len(cfg["solvers"]) == 1 else f"\n{x['solver']}") for x in rs]
        xs = np.arange(len(rs))
        w = 0.38
        for shift, key, ci, label, color in ((-w / 2, "converged_rate", "converged_ci95", "converged", "#9ab"),
                                             (w / 2, "pass_rate", "pass_ci95",
                                              f"converged and OL ✓ (eps_OL ≤ {ol_tol:g})", "#2a6")):
            val = np.array([100 * x[key] for x in rs])
            lo = np.array([100 * x[ci][0] for x in rs])
            hi = np.array([100 * x[ci][1] for x in rs])
            ax.bar(xs + shift, val, w, color=color, label=label,
                   yerr=np.vstack([val - lo, hi - val]), capsize=4, ecolor="k")
            for xv, v, h in zip(xs + shift, val, hi):
                ax.text(xv, h + 1.5, f"{v:.0f}", ha="center", va="bottom", fontsize=8)
        ax.set_xticks(xs, labels)
        ax.set_ylim(0, 118)
        ax.set_title(f"{o} ({rs[0]['samples'] if rs else 0} samples)")
        ax.set_xlabel("scheme")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("share of samples [%] (95 % Wilson interval)")
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=2, fontsize=8, frameon=False)
    fig.suptitle("Initial-state dispersions: convergence and OL pass rate per scheme", fontsize=11)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def figure_eps(records: list, cfg: dict, ol_tol: float, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    objs = cfg["objectives"]
    fig, axes = plt.subplots(1, len(objs), figsize=(5.2 * len(objs), 4.2), sharey=True, squeeze=False)
    rng = np.random.default_rng(0)  # horizontal jitter of the points only
    for ax, o in zip(axes[0], objs):
        keys = [(s, m) for s in cfg["solvers"] for m in cfg["methods"]]
        for i, (s, m) in enumerate(keys):
            e = np.array([r["eps_ol"] for r in records if (r["solver"], r["method"], r["objective"]) == (s, m, o)
                          and r.get("success") and r.get("eps_ol") is not None])
            if e.size:
                e = np.maximum(e, 1e-12)
                ax.scatter(i + rng.uniform(-0.18, 0.18, e.size), e, s=7, alpha=0.5)
                ax.hlines(np.median(e), i - 0.3, i + 0.3, color="k", lw=1.5)
        ax.axhline(ol_tol, color="r", ls="--", lw=1, label=f"ol_tol = {ol_tol:g}")
        ax.set_yscale("log")
        ax.set_xticks(range(len(keys)), [_short(m) + ("" if len(cfg["solvers"]) == 1 else f"\n{s}")
                                         for s, m in keys])
        ax.set_xlabel("scheme")
        ax.set_title(f"{o}: converged samples (bar = median)")
        ax.grid(axis="y", which="both", alpha=0.2)
    axes[0][0].set_ylabel("eps_OL = |r_OL(t_f) - r_site| [normalized length]")
    axes[0][-1].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def summary_command(shown: dict, base: dict, where: list) -> str:
    """The command that makes this summary from an empty folder: what it covers (`shown`), named by the flags
    that differ from configs/dispersion.toml (`base`), and `where` (--out, --results when not the defaults);
    not where a run's cases ran, nor the subset a run named (the summary covers every sound case stored)."""
    cmd = ["python -m compare dispersion", f"--samples {shown['samples']}", f"--seed {shown['seed']}"]
    for flag, key in (("--methods", "methods"), ("--objectives", "objectives"), ("--solver", "solvers")):
        if shown[key] != base[key]:
            cmd.append(f"{flag} {','.join(shown[key])}")
    if shown["start"]["mode"] != base["start"]["mode"]:
        cmd.append(f"--start {shown['start']['mode']}")
    return " ".join(cmd + list(where))


def write_report(problem, cfg: dict, vcfg: dict, res: dict, out: Path, command=None, executor: str = "",
                 wall_s: float | None = None) -> dict:
    out = Path(out)
    rs = rows(res["records"], cfg)
    meta = {"command": command or f"python -m compare dispersion --samples {cfg['samples']} --seed {cfg['seed']}",
            "seed": cfg["seed"], "samples": cfg["samples"], "distribution": cfg["distribution"],
            "ranges": cfg["ranges"], "start": {**cfg["start"], "nominal_cases": res.get("nominals")},
            "methods": cfg["methods"], "solvers": cfg["solvers"], "objectives": cfg["objectives"],
            "ol_tol": vcfg["ol_tol"], "validation": vcfg, "options": res.get("options"),
            "versions": versions(), "problem": problem.to_dict(), "machine": platform.platform(),
            "executor": executor, "wall_s": wall_s,
            # the machine may be shared: read the wall times with this (1, 5, 15 min, at the end of the run)
            "load_average": list(os.getloadavg()), "solved": res.get("solved"), "reused": res.get("reused"),
            "case_folder": f"cases/seed{cfg['seed']}",
            "cases_wall_s": float(sum(r.get("case_wall_s") or 0.0 for r in res["records"])), "interval": "Wilson score, 95 %",
            "sample_offsets": [s["offsets"] for s in res["samples"]]}
    write_summary(out / "dispersion.json", {"meta": meta, "rows": rs})
    write_text(out / "dispersion.md", markdown(rs, meta))
    figure_pass_rate(rs, cfg, vcfg["ol_tol"], out / "pass_rate.png")
    figure_eps(res["records"], cfg, vcfg["ol_tol"], out / "eps_ol.png")
    text = "\n".join(f"  {x['objective']:9s} {x['name']:24s} {x['solver']:6s} converged {x['converged']}/{x['samples']}"
                     f"  pass {x['passed_ol']}/{x['samples']} = {_pct(x['pass_rate'])} {_ci(x['pass_ci95'])}"
                     f"  median eps_OL {fmt.sci(x['median_eps_ol'])}  median wall {fmt.fixed(x['median_wall_s'])} s"
                     for x in rs)
    return {"rows": rs, "meta": meta, "text": text}
