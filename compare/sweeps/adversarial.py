"""`python -m compare adversarial`: the paper's J_r adversary (Sec. III-C, Fig. 1) and how well max-fuel
stands in for it.

For each p of configs/adversarial.toml it maximizes J_r on GL3 with Ipopt (the multi-start set and a
start at the best-known max-fuel minimizer; the higher converged J_r is kept), validates the maximizer like
any other answer (converged, open-loop replay, eps_OL, quaternion drift), evaluates J_r with the exact
local trajectories at the maximizer and at the best-known max-fuel and min-fuel answers, and writes
`<out>/adversarial/adversarial.md`, `adversarial.json` and `trajectories.png`. Each maximizer is stored
in `<out>/adversarial/cases/gl3_j_r-p<p>.json` as it finishes and reused unless `--force`; the p of
[study] is also stored as a best-known record, `<out>/reference/j_r-p<p>.json`.

`--study` adds Table I under J_r (beyond the paper): every scheme maximizes J_r from one warm start at the
GL3 maximizer; OL and Ref OL (the GL3 maximizer's controls through the scheme's own map).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from ocp import adversary as A
from ocp import methods as M
from ocp.config import config_path, in_file, load_toml
from ocp.solution import Solution, versions
from ocp.transcription import TRANSCRIPTION_VERSION, Transcription


from compare import fmt, solvers
from compare.judge import validate
from compare.judge.reference import load_reference, save_reference
from compare.store import executor, provenance, reuse, view
from compare.store.provenance import save_figure, write_text
from compare.store.records import check_maximizer
from compare.store.summary import write_summary
from compare.sweeps.jr_study import guess_of, run_jr_study, stored_jr_cases, study_markdown

COMMAND = "adversarial"
HELP = "maximize the paper's J_r (p = 2, 3, 4) on GL3 and score max-fuel and min-fuel by it (Fig. 1)"

# The paper's Sec. III-D: J_r of the max-fuel and min-fuel trajectories as % of the J_r optimum.
PAPER_PCT = {2: (91.0, 5.0), 3: (90.0, 1.0), 4: (78.0, 0.3)}


# SCvx linearizes a nonlinear objective at each reference (and its second-order model takes its Hessian),
# but it builds its path constraints from ocp.constraints only: without the speed floor
# (Transcription.objective_rows) J_r is unbounded for p >= 3, so it would optimize a different problem.
SCVX_STATUS = {"status": "not_supported",
               "reason": "SCvx does not linearize Transcription.objective_rows (the speed floor, without which "
                         "J_r is unbounded for p >= 3); not run"}


def add_arguments(parser, csv) -> None:
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--force", action="store_true", help="solve again cases that already have a file")
    parser.add_argument("--study", action="store_true", help="also Table I under J_r (all schemes, warm start)")
    parser.add_argument("--methods", type=csv("method", _study_methods()), default=None,
                        help="schemes of the --study run (default: configs/study.toml)")
    parser.add_argument("--no-figure", action="store_true")
    executor.add_arguments(parser)  # the maximizers (one case per p), then the --study schemes


def _study_methods() -> tuple:
    return tuple(load_toml(config_path("study.toml"))["study"]["methods"])


def maximize(problem, p: int, cfg: dict, refs: dict, progress=print) -> tuple[Solution, dict]:
    """The J_r maximizer on the configured scheme: best converged of the configured starts."""
    S = solvers.get("ipopt")
    opts = S.load_options()
    t0 = time.perf_counter()
    tr = Transcription(problem, cfg["maximize"]["method"], objective=f"{A.PREFIX}{p}")
    transcription_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    A.lie_derivative.cache_clear()
    A.lie_derivative(problem, p + 1)
    lie_s = time.perf_counter() - t0
    tried = []
    for start in cfg["maximize"]["starts"]:
        t0 = time.perf_counter()
        if start == "multistart":
            sol = S.solve(tr, None, opts)
        elif start in refs:
            sol = S.solve(tr, guess_of(refs[start]), opts)
        else:
            raise ValueError(f"config key 'maximize.starts' entry {start!r} must be 'multistart' or one of "
                             f"{', '.join(refs)}")
        wall = time.perf_counter() - t0
        progress(f"  J_r p={p} from {start}: {sol.status}, J_r (NLP) = "
                 f"{A.jr_from_objective(sol.objective, tr.objective_info):.6g} ({wall:.1f} s)")
        tried.append((start, sol, wall))
    ok = [t for t in tried if t[1].success]
    best = min(ok or tried, key=lambda t: t[1].objective if np.isfinite(t[1].objective) else np.inf)
    info = {"transcription_build_s": transcription_s, "lie_derivatives_s": lie_s,
            "nlpsol_build_s": max(t[1].stats.get("build_s", 0.0) for t in tried), "winner": best[0],
            "starts": {s: {"status": sol.status, "success": sol.success, "J_r_nlp": A.jr_from_objective(sol.objective, tr.objective_info),
                           "wall_s": w, "iterations": sol.stats.get("iterations"), "t_final": sol.t_final}
                       for s, sol, w in tried},
            "objective_info": tr.objective_info, "tr": tr}
    return best[1], info


def evaluate(problem, p: int, r: float, X, U, s, vcfg) -> dict:
    """J_r with the exact local trajectories, and the slowest speed among its samples (the floor's margin)."""
    v = A.jr_value(problem, X, U, s, p, r, samples="exact", rtol=vcfg["replay_rtol"], atol=vcfg["replay_atol"])
    S = A.samples_exact(problem, X, U, s, vcfg["replay_rtol"], vcfg["replay_atol"])
    return {"J_r": v["J_r"], "J_inf": v["J_inf"], "a_max": float(v["a"].max()),
            "min_sample_speed": float(np.min(np.linalg.norm(S[:, :, 4:7], axis=2)))}


def case_setup(problem, p: int, cfg: dict, refs: dict, vcfg: dict):
    """The fingerprint a stored J_r maximizer must match to be reused. Its starts include the
    best-known minimizers, so their fingerprints are part of it."""
    opts = solvers.get("ipopt").load_options()
    scheme = {"p": p, "method": cfg["maximize"]["method"], "objective": f"{A.PREFIX}{p}"}
    fp = provenance.fingerprint(problem=problem.to_dict(), options=opts, config=cfg,
                                validation=reuse.validation_part(vcfg), scheme=scheme,
                                code={"transcription": TRANSCRIPTION_VERSION},
                                references={k: (r or {}).get("fingerprint", {}).get("sha256") for k, r in refs.items()})
    return fp


def run_case(problem, p: int, cfg: dict, refs: dict, vcfg: dict, progress=print) -> dict:
    sol, info = maximize(problem, p, cfg, refs, progress)
    tr = info.pop("tr")
    rec = {"p": p, "r": cfg["r"], "method": tr.method.id, "objective": f"{A.PREFIX}{p}", "status": sol.status,
           "success": sol.success, "J_r_nlp": A.jr_from_objective(sol.objective, tr.objective_info), "t_final": sol.t_final, "m_final": sol.m_final,
           **info}
    rec.update(validate.open_loop_check(problem, sol, vcfg))
    if sol.success:
        rec["exact"] = evaluate(problem, p, cfg["r"], sol.X, sol.U, sol.s, vcfg)
        Y = A.gl3_stage_states(tr, tr.pack(sol.X, sol.U, sol.s, sol.Y))
        rec["stages"] = {"J_r": A.jr_value(problem, sol.X, sol.U, sol.s, p, cfg["r"], samples="stages", Y=Y)["J_r"]}
    rec["solution"] = sol.to_dict()
    rec["problem"] = problem.to_dict()
    rec["adversarial_config"] = {k: v for k, v in cfg.items()}
    rec["validation_config"] = vcfg
    rec["versions"] = versions()
    return rec


def polish(problem, rec: dict, cfg: dict, vcfg: dict, progress=print) -> dict:
    """Restart the stored maximizer warm from its own nodes (stages re-guessed from the nodes, exact-Hessian
    phase only) while that raises J_r: the J_r landscape is rugged, and such a restart from a converged
    maximizer can climb to a higher one (p = 3: 1.94e6 -> 2.04e6). Returns the updated case record."""
    S = solvers.get("ipopt")
    opts = S.load_options()
    tr = Transcription(problem, rec["method"], objective=rec["objective"])
    best = Solution.from_dict(rec["solution"])
    history = []
    for _ in range(cfg["maximize"]["restarts"]):
        t0 = time.perf_counter()
        new = S.solve(tr, (best.X, best.U, best.s), opts, warm=True)
        j_new, j_best = (A.jr_from_objective(x.objective, tr.objective_info) for x in (new, best))
        history.append({"status": new.status, "success": new.success, "J_r_nlp": j_new,
                        "wall_s": time.perf_counter() - t0, "iterations": new.stats.get("iterations")})
        progress(f"  J_r p={rec['p']} restart: {new.status}, J_r (NLP) = {j_new:.6g} (was {j_best:.6g})")
        if not (new.success and j_new > j_best * (1 + 1e-9)):
            break
        best = new
    improved = any(h["success"] and h["J_r_nlp"] > rec["J_r_nlp"] * (1 + 1e-9) for h in history)
    rec = dict(rec, restarts=history)
    if improved:
        rec.update({"status": best.status, "success": best.success, "t_final": best.t_final,
                    "m_final": best.m_final, "winner": rec["winner"] + " + restarts",
                    "J_r_nlp": A.jr_from_objective(best.objective, tr.objective_info)})
        rec.update(validate.open_loop_check(problem, best, vcfg))
        rec["exact"] = evaluate(problem, rec["p"], cfg["r"], best.X, best.U, best.s, vcfg)
        Y = A.gl3_stage_states(tr, tr.pack(best.X, best.U, best.s, best.Y))
        rec["stages"] = {"J_r": A.jr_value(problem, best.X, best.U, best.s, rec["p"], cfg["r"], samples="stages",
                                           Y=Y)["J_r"]}
        rec["solution"] = best.to_dict()
    return rec


def reference_record(rec: dict) -> dict:
    """The J_r maximizer as a best-known record (the format of compare.reference), found by one scheme."""
    sol = rec["solution"]
    return {"objective_name": rec["objective"], "objective": sol["objective"], "m_final": rec["m_final"],
            "t_final": rec["t_final"], "X": sol["X"], "U": sol["U"], "s": sol["s"], "method": rec["method"],
            "solver": "ipopt", "agreed": None,
            "agreement": {"note": f"found by {rec['method']} alone (paper Remark 3); no second scheme",
                          "objective_rgap": None, "state_distance": None},
            "found_by": {rec["method"]: {"status": rec["status"], "objective": sol["objective"],
                                         "starts": rec["starts"]}}}


def _pct(num, den):
    return None if num is None or den in (None, 0) else 100.0 * num / den


def summarize(cases: dict, refs: dict, problem, cfg, vcfg) -> dict:
    """Per p: J_r at its maximizer and at the best-known max-/min-fuel answers (exact local trajectories)."""
    out = {}
    for p, rec in cases.items():
        row = {"status": rec["status"], "success": rec["success"], "eps_ol": rec.get("eps_ol"), "ol": rec.get("ol"),
               "ol_qnorm_drift_max": rec.get("ol_qnorm_drift_max"), "t_final": rec["t_final"],
               "m_final": rec["m_final"], "winner": rec["winner"], "starts": rec["starts"]}
        jmax = rec.get("exact", {}).get("J_r") if rec["success"] else None
        row["jr_max"] = jmax
        if rec["success"]:
            sol = rec["solution"]
            row["min_sample_speed"] = evaluate(problem, p, cfg["r"], sol["X"], sol["U"], sol["s"], vcfg)[
                "min_sample_speed"]
        row["jr_max_stage_samples"] = rec.get("stages", {}).get("J_r")
        for name in ("max-fuel", "min-fuel"):
            X, U, s = guess_of(refs[name])
            ev = evaluate(problem, p, cfg["r"], X, U, s, vcfg)
            key = name.replace("-", "_")
            row[f"jr_{key}"] = ev["J_r"]
            row[f"{key}_pct"] = _pct(ev["J_r"], jmax)
            row[f"{key}_min_sample_speed"] = ev["min_sample_speed"]
        row["paper_max_fuel_pct"], row["paper_min_fuel_pct"] = PAPER_PCT.get(p, (None, None))
        row["scvx"] = SCVX_STATUS
        row["build"] = {k: rec[k] for k in ("lie_derivatives_s", "transcription_build_s", "nlpsol_build_s")}
        out[f"p{p}"] = row
    return out


def markdown(summary: dict, cfg: dict, study_md: str | None) -> str:
    out = ["# The J_r adversary (paper Sec. III, Fig. 1)", "",
           f"J_r = sum_k (sum_i a_(k,i)^r)^(1/r), r = {cfg['r']:g}, a_(k,i) = ||d^(p+1)x/dtau^(p+1)|| at the GL3 "
           "abscissae, maximized by Ipopt on GL3 (lifted stage samples, paper Remark 3). Every J_r below is "
           "evaluated with the exact local trajectories from the nodes (DOP853, the paper's definition).", "",
           "| p | status | J_r at its maximizer | t_f | eps_OL | q-norm drift (OL) | slowest sample speed | max-fuel % (paper) | min-fuel % (paper) | winning start |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for key, r in summary.items():
        if not key.startswith("p"):
            continue
        out.append(f"| {key[1:]} | {r['status']} | {fmt.num(r['jr_max'], '.6g')} | {fmt.num(r['t_final'], '.4f')} "
                   f"| {fmt.num(r['eps_ol'], '.1e')} | {fmt.num(r['ol_qnorm_drift_max'], '.1e')} | {fmt.num(r.get('min_sample_speed'), '.4f')} "
                   f"| {fmt.num(r['max_fuel_pct'], '.1f')} ({fmt.num(r['paper_max_fuel_pct'], 'g')}) "
                   f"| {fmt.num(r['min_fuel_pct'], '.2f')} ({fmt.num(r['paper_min_fuel_pct'], 'g')}) | {r['winner']} |")
    out += ["", f"Samples are held at speed >= {cfg['speed_floor']:g} (the touchdown speed): without the floor J_r "
            "is unbounded for p >= 3, since the drag ||v|| v makes x^(p+1) grow like ||v||^(2-p) as a sample's "
            "speed goes to zero (tests/test_adversary.py). A slowest sample speed at the floor means the maximizer "
            "leans on that near-singularity. The best-known max-fuel and min-fuel landings never fly slower than "
            "their touchdown speed.", "", "J_r (exact samples) of the best-known answers: " + "; ".join(
                f"p = {k[1:]}: max-fuel {fmt.num(r['jr_max_fuel'], '.6g')}, min-fuel {fmt.num(r['jr_min_fuel'], '.6g')}"
                for k, r in summary.items() if k.startswith("p")), "",
            "Starts (J_r as the NLP sees it, lifted stage samples):", ""]
    for key, r in summary.items():
        if key.startswith("p"):
            for s, st in r["starts"].items():
                out.append(f"- p = {key[1:]}, {s}: {st['status']}, J_r = {fmt.num(st['J_r_nlp'], '.6g')}, "
                           f"{st['iterations']} iterations, {st['wall_s']:.1f} s")
    out += ["", "Build times (seconds): Lie derivatives alone / GL3 transcription with J_r / Ipopt solver objects "
            "(Hessian of the Lagrangian):", ""]
    for key, r in summary.items():
        if key.startswith("p"):
            b = r["build"]
            out.append(f"- p = {key[1:]}: {b['lie_derivatives_s']:.3f} / {b['transcription_build_s']:.2f} / "
                       f"{b['nlpsol_build_s']:.1f}")
    out += ["", f"SCvx: {SCVX_STATUS['status']} ({SCVX_STATUS['reason']})."]
    if study_md:
        out += ["", study_md]
    return "\n".join(out) + "\n"




def _quiet(*_):
    return None


def shares_panel(ax, shares: dict) -> None:
    """Fig. 1's claim as bars: the % of each J_r maximum that max-fuel and min-fuel attain, ours beside the
    paper's, per p (log scale: the shares span 0.02 to 91 %)."""
    ps = sorted(shares)
    x = np.arange(len(ps))
    w = 0.2
    bars = (("max_fuel_pct", "max-fuel, ours", "black", ""), ("paper_max_fuel_pct", "max-fuel, paper", "white", "//"),
            ("min_fuel_pct", "min-fuel, ours", "0.55", ""), ("paper_min_fuel_pct", "min-fuel, paper", "white", ".."))
    for i, (key, label, color, hatch) in enumerate(bars):
        v = [shares[p][key] for p in ps]
        rects = ax.bar(x + (i - 1.5) * w, v, w, color=color, hatch=hatch, edgecolor="k", label=label)
        for r, y in zip(rects, v):
            ax.annotate(f"{y:.2g}", (r.get_x() + r.get_width() / 2, y), xytext=(0, 2), textcoords="offset points",
                        ha="center", va="bottom", fontsize=7)
    ax.set_yscale("log")
    ax.set_ylim(0.01, 400)
    ax.set_xticks(x, [f"p = {p}" for p in ps])
    ax.set_ylabel("J_r of the landing / J_r maximum (%)")
    ax.set_title("Fig. 1's claim: share of the J_r maximum (r = 20)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper right", ncol=2)


def figure(path: Path, trajectories: dict, shares: dict | None = None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = 4 if shares else 3
    fig = plt.figure(figsize=(5 * n, 5.2))
    ax3 = fig.add_subplot(1, n, 1, projection="3d")
    ax_alt = fig.add_subplot(1, n, 2)
    ax_cr = fig.add_subplot(1, n, 3)
    if shares:
        shares_panel(fig.add_subplot(1, n, 4), shares)
    # objectives, not schemes (all GL3): colours kept apart from compare.style's scheme colours
    styles = {"J_r p=2": ("#fdae61", "-"), "J_r p=3": ("#d7301f", "-"), "J_r p=4": ("#7f0000", "-"),
              "max-fuel": ("black", "--"), "min-fuel": ("#35978f", ":")}
    for label, (dense, nodes) in trajectories.items():
        color, ls = styles.get(label, (None, "-"))
        ax3.plot(dense[:, 2], dense[:, 3], dense[:, 1], color=color, ls=ls, label=label)
        ax_alt.plot(dense[:, 2], dense[:, 1], color=color, ls=ls, label=label)
        ax_alt.plot(nodes[:, 2], nodes[:, 1], "o", color=color, ms=3)
        ax_cr.plot(dense[:, 2], dense[:, 3], color=color, ls=ls, label=label)
        ax_cr.plot(nodes[:, 2], nodes[:, 3], "o", color=color, ms=3)
    start = next(iter(trajectories.values()))[1][0]
    for ax, (i, j) in ((ax_alt, (2, 1)), (ax_cr, (2, 3))):
        ax.plot(start[i], start[j], "k*", ms=11, label="initial state")
        ax.plot(0.0, 0.0, "kx", ms=9, mew=2, label="landing site")
    ax3.set_xlabel("downrange r_y (nondim.)")
    ax3.set_ylabel("cross-range r_z (nondim.)")
    ax3.set_zlabel("altitude r_x (nondim.)")
    ax3.set_title("landings (open-loop replay)")
    ax_alt.set_xlabel("downrange r_y (nondimensional)")
    ax_alt.set_ylabel("altitude r_x (nondimensional)")
    ax_alt.set_title("altitude")
    ax_cr.set_xlabel("downrange r_y (nondimensional)")
    ax_cr.set_ylabel("cross-range r_z (nondimensional)")
    ax_cr.set_title("cross-range (mirror-aligned: r_z >= 0 on average)")
    for ax in (ax_alt, ax_cr):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("J_r maximizers (r = 20) and the best-known max-fuel and min-fuel landings; dots: nodes")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _trajectory(problem, X, U, s, vcfg):
    from compare.judge.replay import open_loop
    X, U, _ = validate.canonical(np.asarray(X), np.asarray(U))
    rep = open_loop(problem, U, s, rtol=vcfg["replay_rtol"], atol=vcfg["replay_atol"])
    return rep.X, X


def maximizer_path(out: Path, cfg: dict, p: int) -> Path:
    return Path(out) / "adversarial" / "cases" / f"{cfg['maximize']['method']}_{A.PREFIX}{p}.json"


def maximizer_case(problem, p: int, cfg: dict, refs: dict, vcfg: dict, rec: dict | None = None) -> dict:
    """One p, as a worker runs it: the J_r maximizer from the configured starts (unless `rec`, a stored one,
    is given), then its polishing restarts. Nothing is written here."""
    if rec is None:
        rec = run_case(problem, p, cfg, refs, vcfg, progress=_quiet)
    if "restarts" not in rec and rec["success"]:
        rec = polish(problem, rec, cfg, vcfg, progress=_quiet)
    return rec


def maximizers(problem, cfg: dict, refs: dict, vcfg: dict, out: Path, force: bool = False, progress=print,
               workers: int | None = 0, scheduler: str | None = None, quiet: bool = False) -> dict:
    """{p: maximizer record} for every p of the config: stored ones reused (fingerprint rule), the others
    (and stored ones not yet polished) on the executor, each written here as it finishes; the p of [study]
    also stored as a best-known record."""
    cases, fps, tasks = {}, {}, []
    bar = executor.Progress(len(cfg["p"]), "J_r maximizers", quiet=quiet, log=progress)
    for p in cfg["p"]:
        path = maximizer_path(out, cfg, p)
        fp = case_setup(problem, p, cfg, refs, vcfg)
        rec = None if force else reuse.stored(path, fp, lambda msg, p=p: bar.note(f"J_r p={p}: {msg}"),
                                              parse=lambda f, p=p: check_maximizer(f, p, cfg["maximize"]["method"],
                                                                                   problem))
        if rec is not None and ("restarts" in rec or not rec["success"]):
            cases[p] = rec
            bar.step(f"J_r p={p}: reused {path}")
            continue
        fps[p] = fp
        if rec is None:  # else reused, but its polishing restarts are still to run
            bar.note(f"J_r p={p}: maximizing on {cfg['maximize']['method']} ...")
        tasks.append(executor.Task(p, maximizer_case, (problem, p, cfg, refs, vcfg, rec), label=f"J_r p={p}"))

    def done(task, rec):
        p = task.key
        if isinstance(rec, executor.Failure):  # recorded, never reused as finished
            rec = {"p": p, "method": cfg["maximize"]["method"], "objective": f"{A.PREFIX}{p}",
                   "status": rec.status, "success": False, "traceback": rec.traceback}
        rec["fingerprint"] = fps[p]
        path = maximizer_path(out, cfg, p)
        provenance.write_json(path, rec)
        cases[p] = rec
        starts = "; ".join(f"{k}: {v['status']}, J_r (NLP) = {v['J_r_nlp']:.6g} ({v['wall_s']:.1f} s)"
                           for k, v in (rec.get("starts") or {}).items())
        restarts = "; ".join(f"{h['status']}, J_r (NLP) = {h['J_r_nlp']:.6g}" for h in rec.get("restarts") or [])
        bar.step(f"J_r p={p}: {rec['status']}, eps_OL = {rec.get('eps_ol')}; wrote {path}"
                 + (f"\n  starts: {starts}" if starts else "") + (f"\n  restarts: {restarts}" if restarts else ""))

    try:
        executor.run(tasks, done, workers=workers, scheduler=scheduler)
    finally:
        bar.close()
    for p in cfg["p"]:
        if p == cfg["study"]["p"] and cases[p]["success"]:
            save_reference(out, reference_record(cases[p]))
    return {p: cases[p] for p in cfg["p"]}


def run(args, problem) -> int:
    cfg = A.load_config()
    vcfg = validate.load_validation()
    out = args.out
    refs = {name: load_reference(out, name) for name in ("max-fuel", "min-fuel")}
    missing = [n for n, r in refs.items() if r is None]
    if missing:
        raise SystemExit(f"best-known {', '.join(missing)} minimizer missing: run `python -m compare reference` first")
    ex = executor.from_args(args)
    say = _quiet if ex["quiet"] else print
    cases = maximizers(problem, cfg, refs, vcfg, out, args.force, progress=say, workers=ex["workers"],
                       scheduler=ex["scheduler"], quiet=ex["quiet"])
    failed = {p: rec["status"] for p, rec in cases.items() if provenance.is_failed(rec)}
    if failed:  # stored as such (never reused); the others are stored and reused by the next run
        for p, status in failed.items():
            print(f"J_r p={p}: {status[:200]}", file=sys.stderr)
        return 1
    summary = summarize(cases, refs, problem, cfg, vcfg)
    summary["build_s"] = {f"p{p}": cases[p]["lie_derivatives_s"] + cases[p]["transcription_build_s"]
                          + cases[p]["nlpsol_build_s"] for p in cases}
    study_md = None
    ps = cfg["study"]["p"]
    ref = load_reference(out, f"{A.PREFIX}{ps}")
    if args.study and ref is None:
        raise SystemExit(f"no converged J_r p={ps} maximizer to start the study from")
    # without --study the report still covers the study's stored cases that are current (nothing solved)
    methods = args.methods or _study_methods()
    records = [] if ref is None else run_jr_study(
        problem, ps, out / "adversarial", ref, vcfg, methods, args.force and args.study,
        progress=say if args.study else _quiet, workers=ex["workers"], scheduler=ex["scheduler"],
        quiet=ex["quiet"] or not args.study, solve=args.study)
    if ref is not None:  # and every other scheme stored for this setup, not this run's subset (compare.store.view)
        have = {r["method"]: r for r in records}
        have.update(stored_jr_cases(problem, ps, out / "adversarial", ref, vcfg, set(methods), say))
        records = [have[m] for m in view.in_order(have, _study_methods(), M.ALL_IDS)]
    if records:
        study_md = study_markdown(records, ps, out)
        summary["study"] = {"p": ps, "start": "warm, GL3 J_r maximizer", "rows": [
            {k: r.get(k) for k in ("method", "status", "success", "objective_value", "eps_ol", "ol", "eps_ref_ol",
                                   "ref_ol", "optim", "ol_qnorm_drift_max", "solution_qnorm_drift_max", "wall_s")} for r in records]}
    summary["meta"] = {"config": cfg, "validation": vcfg, "versions": versions(), "problem": problem.to_dict()}
    d = out / "adversarial"
    write_summary(d / "adversarial.json", summary)
    write_text(d / "adversarial.md", markdown(summary, cfg, study_md))
    if not args.no_figure:
        trajs = {}
        for p, rec in cases.items():
            if rec["success"]:
                sol = rec["solution"]
                trajs[f"J_r p={p}"] = _trajectory(problem, sol["X"], sol["U"], sol["s"], vcfg)
        for name in ("max-fuel", "min-fuel"):
            trajs[name] = _trajectory(problem, *guess_of(refs[name]), vcfg)
        shares = {p: {k: summary[f"p{p}"][k] for k in ("max_fuel_pct", "paper_max_fuel_pct", "min_fuel_pct",
                                                          "paper_min_fuel_pct")}
                  for p in cases if summary.get(f"p{p}", {}).get("max_fuel_pct") is not None}
        figure(d / "trajectories.png", trajs, shares)
    print((d / "adversarial.md").read_text())
    return 0


# the CLI's pre-check (compare/cli.py): this command's own configs, validated before any solve; the solvers it uses
def check_configs(args) -> set:
    in_file("adversarial.toml", A.load_config)
    validate.load_validation()
    executor.load_settings()
    return {"ipopt"}
