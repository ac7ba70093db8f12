"""`python -m compare bench`: warm-solve timing of one or more solvers, side by side in one process.

For every scheme the transcription is built once; each solver then makes one untimed cold solve (it builds
and caches its solver objects: `cold_s`), and the timed repeats are interleaved solver by solver
(repeat 1 of every solver, then repeat 2, ...) so that a drift of the machine's speed during the run
hits every family alike and their ratio is measured fairly. Every figure is read from the Solution's
shared statistics (`ocp.solver.STAT_KEYS`): wall_s (the solve alone), eval_s (function and derivative
evaluation; SCvx: linearization and assembly), other_s (the rest: Ipopt's linear algebra, Clarabel).

`--conic` runs every SCvx-family solver (the pipeline's SCvx stage included) once per conic back-end
(scvx/backends), as rows `scvx[qoco]`; their rows add the SCP's phases (conic solver inside, linearization,
polish, the rest), the conic solves by why, the interior-point iterations and the per-subproblem time
(median over one solve's subproblems, the conic solver's solve call alone).
"""
from __future__ import annotations

import json
import os
import platform
import statistics
import time

from ocp import straight_line_guess
from ocp import methods as M
from ocp.transcription import Transcription

from pathlib import Path

from ocp.solution import versions
from scvx.options import CONIC_SOLVERS, Options

from compare import solvers
from compare.store.provenance import write_json, write_text


COMMAND = "bench"
HELP = "repeated warm solves of one or more solvers, side by side (median, min, max)"


def _scvx_options(opts):
    """The SCvx options inside a solver's options (the pipeline keeps them under "scvx"), None if none."""
    if isinstance(opts, Options):
        return opts
    inner = opts.get("scvx") if isinstance(opts, dict) else None
    return inner if isinstance(inner, Options) else None


def check_conic(conics, options: dict) -> None:
    """--conic sets the convex subproblem's back-end of SCvx-family solvers; a run with none of them would
    accept it and never use it. `options`: solver name -> its loaded options, for the run's solvers."""
    if conics and not any(_scvx_options(o) is not None for o in options.values()):
        raise ValueError(f"--conic {','.join(conics)}: sets the conic back-end of SCvx-family solvers, and none of "
                         f"this run's solvers ({', '.join(options)}) solves convex subproblems; add one to --solver "
                         "(e.g. scvx) or leave --conic out")


# --compiled: each family's override that runs its functions as generated C (ocp/compiled.py)
COMPILED_KEYS = {"ipopt": ("build.compiled_functions",), "fatrop": ("build.compiled_functions",),
                 "pipeline": ("scvx.compiled", "ipopt.build.compiled_functions")}
COMPILED_CHOICES = ("off", "on")


def _compiled_overrides(name: str, opts, on: bool) -> dict:
    keys = COMPILED_KEYS.get(name) or (("compiled",) if isinstance(opts, Options) else ())
    return {k: bool(on) for k in keys}


def entries(solver_names, conics=None, options=None, compiled=None) -> list:
    """(row label, solver, options) for every solver, an SCvx-family one once per conic back-end, every one
    once per --compiled setting (rows `ipopt[compiled]`)."""
    options = options or {}
    out = []
    for name in solver_names:
        solver = solvers.get(name)
        opts = options.get(name) or solver.load_options()
        inner = _scvx_options(opts)
        variants = [(name, {})]
        if inner is not None and conics:
            key = "conic_solver" if isinstance(opts, Options) else "scvx.conic_solver"  # the pipeline nests SCvx's
            variants = [(f"{name}[{c}]", {key: c}) for c in conics]
        for label, over in variants:
            for setting in (compiled or [None]):
                if setting is None:
                    out.append((label, solver, solver.load_options(**over) if over else opts))
                    continue
                on = setting == "on"
                more = _compiled_overrides(name, opts, on)
                tag = label + ("[compiled]" if on else "")
                out.append((tag, solver, solver.load_options(**over, **more)))
    return out


def _phases(sol) -> dict | None:
    """The SCP's phases of one solve, seconds: conic solver, linearization, polish, the rest."""
    st = sol.stats
    if "time_in_clarabel_s" not in st:
        stage = (st.get("stages") or {}).get("scvx")
        return None if stage is None else {"scvx_stage_s": stage.get("wall_s")}
    conic, lin, pol = st["time_in_clarabel_s"], st["eval_s"], st.get("polish_s", 0.0)
    return {"conic_s": conic, "linearize_s": lin, "polish_s": pol, "rest_s": st["wall_s"] - conic - lin - pol}


def bench(problem, solver_names, methods, repeats: int = 5, objective: str = "min-fuel", s_guess: float = 5.0,
          lateral_thrust: float = 0.1, options: dict | None = None, conics=None, compiled=None) -> list:
    """One row per (method, solver[, conic back-end]): median/min/max wall seconds over `repeats`,
    iterations, shares, and for the SCP its phases and conic solves."""
    if int(repeats) < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    rows = []
    runs = entries(solver_names, conics, options, compiled)
    for mid in methods:
        t0 = time.perf_counter()
        tr = Transcription(problem, mid, objective=objective)
        build_s = time.perf_counter() - t0
        guess = straight_line_guess(problem, s_guess, lateral_thrust=lateral_thrust)
        per = {}
        for name, solver, opts in runs:
            t0 = time.perf_counter()
            first = solver.solve(tr, guess, opts)
            per[name] = {"solver": solver, "opts": opts, "cold_s": time.perf_counter() - t0,
                         "first": first, "sols": []}
        for _ in range(int(repeats)):
            for name, _s, _o in runs:
                p = per[name]
                p["sols"].append(p["solver"].solve(tr, guess, p["opts"]))
        for name, _s, _o in runs:
            p = per[name]
            sols = p["sols"]
            walls = [s.stats["wall_s"] for s in sols]
            last = sols[-1]
            rows.append({
                "method": mid, "solver": name, "objective": objective, "repeats": int(repeats),
                "transcription_build_s": build_s, "cold_s": p["cold_s"], "solver_build_s": p["first"].stats.get("build_s"),
                "median_s": statistics.median(walls), "min_s": min(walls), "max_s": max(walls),
                "iterations": last.stats.get("iterations"),
                "eval_share": statistics.median(s.stats["eval_s"] / s.stats["wall_s"] for s in sols),
                "other_share": statistics.median(s.stats["other_s"] / s.stats["wall_s"] for s in sols),
                "status": last.status, "success": last.success, "m_final": last.m_final, "t_final": last.t_final,
                "max_violation": last.stats.get("max_violation"),
                **_scp_columns(sols), **_nlp_columns(sols), **_compiled_build(p["first"]),
            })
    return rows


def _build(info):
    """A generated solver's build facts without the machine's cache path (its folder name is its key)."""
    if not info:
        return None
    return {**info, "folder": Path(str(info.get("folder", ""))).name}


def _compiled_build(sol) -> dict:
    """An NLP solve's compiled functions (each phase's, once each) and what building them took when they were
    built: generate and compile seconds, instructions. Empty when it ran no compiled functions."""
    funs = {}
    for ph in sol.stats.get("phases") or []:
        for name, facts in (ph.get("compiled") or {}).items():
            # one library per build (Ipopt's two phases share their constraint Jacobian's)
            funs.setdefault(facts.get("build", f"{ph.get('phase')}:{name}"), {"function": name, **facts})
    if not funs:
        return {}
    total = sum(f.get("generate_s", 0.0) + f.get("compile_s", 0.0) for f in funs.values())
    return {"compiled_build": {"functions": funs, "build_once_s": total,
                               "instructions": sum(f.get("instructions", 0) for f in funs.values())}}


def _nlp_columns(sols) -> dict:
    """The NLP families' phases (Ipopt's phase1/phase2, Fatrop's phase1/fatrop), medians over the repeats:
    iterations, wall seconds, evaluation seconds and the rest (linear algebra and the solver's own work)."""
    runs = [s.stats.get("phases") for s in sols]
    if not runs or not all(isinstance(r, list) and r for r in runs) or "solves" in sols[-1].stats:
        return {}
    out = []
    for i, ph in enumerate(runs[-1]):
        same = [r[i] for r in runs if len(r) > i and r[i].get("phase") == ph.get("phase")]
        wall = statistics.median(p.get("wall_s", 0.0) for p in same)
        ev = statistics.median(p.get("eval_s", 0.0) for p in same)
        out.append({"phase": ph.get("phase"), "iterations": ph.get("iterations"), "wall_s": wall, "eval_s": ev,
                    "rest_s": max(wall - ev, 0.0)})
    return {"nlp_phases": out}


def _scp_columns(sols) -> dict:
    """The SCP's own columns (medians over the repeats); empty for the NLP families."""
    phases = [_phases(s) for s in sols]
    if not phases or phases[0] is None:
        return {}
    st = sols[-1].stats
    out = {"phases_s": {k: statistics.median(ph[k] for ph in phases) for k in phases[0]}}
    if "conic_solver" in st:
        out.update(conic_solver=st["conic_solver"], solves=st["solves"], solves_by_kind=st["solves_by_kind"],
                   conic_iterations=st["conic_iterations"], subproblem_s=st["subproblem_s"],
                   conic_build=_build(st.get("conic_build")), condensed=st.get("condensed"))
    else:
        scvx = (st.get("stages") or {}).get("scvx") or {}
        out.update(conic_solver=scvx.get("conic_solver"))
    return out


def markdown(rows: list) -> str:
    out = ["| method | solver | cold s | warm median s | min s | max s | iterations | eval share | rest share "
           "| status (m_N) | vs first solver |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    first = {}
    for r in rows:
        first.setdefault(r["method"], r)
        ratio = r["median_s"] / first[r["method"]]["median_s"]
        out.append(f"| {r['method']} | {r['solver']} | {r['cold_s']:.2f} | {r['median_s']:.3f} | {r['min_s']:.3f} "
                   f"| {r['max_s']:.3f} | {r['iterations']} | {r['eval_share']:.0%} | {r['other_share']:.0%} "
                   f"| {r['status']} ({r['m_final']:.6f}) | {ratio:.2f}x |")
    nlp = [r for r in rows if r.get("nlp_phases")]
    if nlp:
        out += ["", "NLP rows: each phase's iterations, wall, function and derivative evaluation, and the rest (linear "
                "algebra and the solver's own work); medians over the repeats, ms", "",
                "| method | solver | phases: iterations, wall ms (evaluation ms + rest ms) | compiled functions: "
                "instructions, build once s (generate + compile, each library once) |", "|---|---|---|---|"]
        for r in nlp:
            cells = "; ".join(f"{p['phase']} {p['iterations']} it, {1e3 * p['wall_s']:.1f} ({1e3 * p['eval_s']:.1f} + "
                              f"{1e3 * p['rest_s']:.1f})" for p in r["nlp_phases"])
            cb = r.get("compiled_build")
            built = f"{cb['instructions']:,}, {cb['build_once_s']:.0f}" if cb else "-"
            out.append(f"| {r['method']} | {r['solver']} | {cells} | {built} |")
    scp = [r for r in rows if "solves" in r]
    if scp:
        out += ["", "SCP rows: phases (medians over the repeats, ms), conic solves by why, interior-point iterations, "
                "per-subproblem time (one solve's subproblems: median [min, max] ms)", "",
                "| method | solver | conic back-end | conic ms | linearize ms | polish ms | rest ms | solves (step / "
                "correction / Anderson / its correction) | IPM iterations | per subproblem ms |",
                "|---|---|---|---|---|---|---|---|---|---|"]
        for r in scp:
            ph, k, sp = r["phases_s"], r["solves_by_kind"], r["subproblem_s"]
            kinds = " / ".join(str(k.get(n, 0)) for n in ("step", "correction", "anderson", "anderson-correction"))
            per = f"{1e3 * sp['median']:.2f} [{1e3 * sp['min']:.2f}, {1e3 * sp['max']:.2f}]" if sp.get("n") else "-"
            out.append(f"| {r['method']} | {r['solver']} | {r['conic_solver']} | {1e3 * ph['conic_s']:.1f} "
                       f"| {1e3 * ph['linearize_s']:.1f} | {1e3 * ph['polish_s']:.1f} | {1e3 * ph['rest_s']:.1f} "
                       f"| {r['solves']} ({kinds}) | {r['conic_iterations']} | {per} |")
    return "\n".join(out)


def _command(args) -> str:
    parts = ["python -m compare bench", f"--solver {','.join(args.solver)}", f"--methods {','.join(args.methods)}",
             f"--objective {args.objective}", f"--repeats {args.repeats}"]
    if args.conic:
        parts.append(f"--conic {','.join(args.conic)}")
    if getattr(args, "compiled", None):
        parts.append(f"--compiled {','.join(args.compiled)}")
    if args.s_guess != 5.0 or args.lateral_thrust != 0.1:
        parts.append(f"--s-guess {args.s_guess:g} --lateral-thrust {args.lateral_thrust:g}")
    return " ".join(parts + [f"--save {args.save}"])


def _save(args, head, rows) -> None:
    """PATH.md and PATH.json: the table as printed, what made it, and the generated solvers' build times."""
    builds = {}
    for r in rows:
        if r.get("conic_build"):
            builds.setdefault(r["conic_build"].get("folder", r["method"]), {**r["conic_build"], "method": r["method"]})
    cmd = _command(args)
    md = [f"# Bench: {', '.join(args.solver)} on {', '.join(args.methods)}, {args.objective}", "",
          f"Generated by `{cmd}`; {machine()}. One process, warm solves from the straight-line guess, "
          f"{args.repeats} interleaved repeats per row (median, min, max of the solve's wall time). "
          f"Load average at the start and the end of the run: {args.start_load} / {_load()}.", "", markdown(rows)]
    if builds:
        md += ["", "Generated solvers (qoco-custom), built once per sparsity pattern and cached:", "",
               "| pattern folder | first scheme | built in this run | generate s | compile s |", "|---|---|---|---|---|"]
        for b in builds.values():
            md.append(f"| {b.get('folder', '')} | {b['method']} | {b.get('built_in_process')} "
                      f"| {b.get('generate_s', float('nan')):.1f} | {b.get('compile_s', float('nan')):.1f} |")
    text = "\n".join(md) + "\n"
    write_text(args.save.with_suffix(".md"), text)
    write_json(args.save.with_suffix(".json"), {"command": cmd, "machine": machine(), "versions": versions(),
                                                "head": head, "rows": rows, "builds": list(builds.values())})


def _load() -> str:
    try:
        return "{:.2f}".format(os.getloadavg()[0])
    except OSError:
        return "?"


def machine() -> str:
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, python "
            f"{platform.python_version()}, {platform.system()}")


def _number(lo, hi, cast=float):
    """An argparse type: a finite number in [lo, hi] (nan or 0 repeats would fail deep inside the bench)."""
    import argparse
    import math

    def parse(text):
        try:
            v = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v) or not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text} is outside the allowed range [{lo}, {hi}]")
        return v
    return parse


def add_arguments(p, csv) -> None:
    p.add_argument("--solver", type=csv("solver", solvers.names()), default=["ipopt"],
                   help="comma-separated solvers timed side by side in one run (e.g. ipopt,scvx)")
    p.add_argument("--methods", type=csv("method", M.ALL_IDS), default=["rk4", "rk6", "gl2", "gl3"])
    p.add_argument("--objective", choices=("min-fuel", "max-fuel", "feasibility"), default="min-fuel")
    p.add_argument("--repeats", type=_number(1, 1000, int), default=5)
    p.add_argument("--s-guess", type=_number(1e-3, 1e3), default=5.0, help="t_f of the straight-line guess")
    p.add_argument("--lateral-thrust", type=_number(-1e3, 1e3), default=0.1,
                   help="body-z thrust of the guess; 0 keeps both families in the plane (a saddle)")
    p.add_argument("--conic", type=csv("conic back-end", CONIC_SOLVERS), default=None,
                   help="run each SCvx-family solver once per conic back-end (e.g. clarabel,qoco,qoco-custom)")
    p.add_argument("--compiled", type=csv("compiled setting", COMPILED_CHOICES), default=None,
                   help="run each solver with its functions interpreted (off) and/or as generated C (on), e.g. "
                        "off,on; the first build of a scheme's functions compiles them (minutes), later runs reuse it")
    p.add_argument("--json", action="store_true", help="print the rows as JSON instead of a table")
    p.add_argument("--save", type=Path, default=None, metavar="PATH",
                   help="also write PATH.md and PATH.json (e.g. results/bench/backends), with the machine, "
                        "the command and the package versions")


def run(args, problem) -> int:
    if args.repeats < 1:
        raise ValueError("--repeats must be at least 1")
    args.start_load = _load()
    rows = bench(problem, args.solver, args.methods, args.repeats, args.objective, args.s_guess, args.lateral_thrust,
                 conics=args.conic, compiled=args.compiled)
    head = (f"bench: {', '.join(args.solver)}, {args.objective}, {args.repeats} warm repeats (interleaved) from the "
            f"straight-line guess (s = {args.s_guess:g}, lateral thrust {args.lateral_thrust:g}); {machine()}")
    if args.save is not None:
        _save(args, head, rows)
    if args.json:
        print(json.dumps({"machine": machine(), "command": head, "rows": rows}, indent=1))
    else:
        print(head)
        print(markdown(rows))
    return 0


# the CLI's pre-check (compare/cli.py): this command's own configs, validated before any solve; the solvers it uses
def check_configs(args) -> set:
    check_conic(args.conic, solvers.checked_options(args.solver))
    return set(args.solver)
