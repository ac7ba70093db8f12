"""`python -m compare plot CASE.json [--out DIR]`: one stored case as a picture.

3-D path with the thrust vectors (inertial frame, at each node where the held control starts) and the
glide-slope cone; states and controls against physical time with their limits; for SCvx cases also the
convergence history (objective, virtual control, trust-region radius, rho). The PNG is written next to
the case (same stem) unless --out.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ocp.model import dcm_rows  # noqa: E402
from ocp.config import short  # noqa: E402
from ocp.problem import Problem, check_problem  # noqa: E402
from compare.store.provenance import read_json, save_figure

COMMAND = "plot"
HELP = "plot one stored case: 3-D path, states and controls with limits, SCvx convergence history"
ND = "nondimensional"


def add_arguments(ap, csv) -> None:
    ap.add_argument("case", type=Path, help="a case file, e.g. results/ipopt/cases/gl2_max-fuel.json")
    ap.add_argument("--out", type=Path, default=None, help="folder for the PNG (default: next to the case)")


HISTORY_KEYS = ("iteration", "objective", "virtual_control", "radius", "rho")  # what the SCvx panels draw


def _kind(value) -> str:
    return "null" if value is None else f"a JSON {type(value).__name__}".replace("dict", "object").replace(
        "str", "string").replace("NoneType", "null")


def load_case(path: Path) -> dict:
    """The record of a stored case, refused in one line naming the file and key where it is not one
    plot can draw (another shape, non-numbers, non-finite states or final time)."""
    if not path.is_file():
        raise SystemExit(f"case: no such file {path}")
    rec = read_json(path)
    if not isinstance(rec, dict):
        raise SystemExit(f"case: {path} is not a stored case (a JSON object); it holds {_kind(rec)}")
    sol = rec.get("solution")
    if not isinstance(sol, dict) or not all(k in sol for k in ("X", "U", "s")):
        raise SystemExit(f"case: {path} has no solution with X, U and s (status {short(rec.get('status'))})")
    try:
        X, U = np.asarray(sol["X"], float), np.asarray(sol["U"], float)
    except (TypeError, ValueError):
        raise SystemExit(f"case: {path} solution X must be finite (N, 14) and U (N-1, 3) arrays of numbers, "
                         f"got {_kind(sol['X'])} and {_kind(sol['U'])} that are not") from None
    if X.ndim != 2 or X.shape[1] != 14 or U.shape != (X.shape[0] - 1, 3) or not np.all(np.isfinite(X)):
        raise SystemExit(f"case: {path} solution X must be finite (N, 14) and U (N-1, 3), got {X.shape}, {U.shape}")
    s = sol["s"]
    if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or s <= 0:
        raise SystemExit(f"case: {path} key 'solution.s' (the final time) must be a finite number > 0, "
                         f"got {short(s)}")
    hist = sol.get("history")
    if hist is not None and not (isinstance(hist, list) and all(
            isinstance(h, dict) and all(isinstance(h.get(k), (int, float)) for k in HISTORY_KEYS) for h in hist)):
        raise SystemExit(f"case: {path} key 'solution.history' must be a list of SCvx iterations, each with "
                         f"the numbers {', '.join(HISTORY_KEYS)}")
    return rec


def _problem(rec: dict, fallback: Problem, path: Path, say) -> Problem:
    """The problem the case was solved for (its limits are drawn): the record's own, checked by the
    rocket.toml rules and against the node count of its X. Only a record that stores none (older ones) is
    drawn with the configured problem, said in a line."""
    nodes = len(rec["solution"]["X"])
    if "problem" not in rec:
        if fallback.nodes != nodes:
            raise SystemExit(f"case: {path} records no problem, and the configured one has {fallback.nodes} "
                             f"nodes where solution.X has {nodes}")
        say(f"note: {path} records no problem; the limits drawn are the configured problem's")
        return fallback
    d = rec["problem"]
    if not isinstance(d, dict):
        raise SystemExit(f"case: {path} key 'problem' must be an object of the problem's values "
                         f"(Problem.to_dict()), got {_kind(d)}")
    missing = [k for k in Problem.__dataclass_fields__ if k not in d]
    if missing:
        raise SystemExit(f"case: {path} key 'problem' lacks {', '.join(missing)}")
    fields = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in Problem.__dataclass_fields__}
    try:
        p = check_problem(Problem(**fields))
    except ValueError as exc:
        raise SystemExit(f"case: {path} key 'problem': {str(exc).removeprefix('Problem: ')}") from None
    if p.nodes != nodes:
        raise SystemExit(f"case: {path} key 'problem.nodes' = {p.nodes}, but solution.X has {nodes} nodes")
    return p


def nonfinite_intervals(U) -> list:
    """The intervals k whose held control U[k] is not finite."""
    return [int(k) for k in np.flatnonzero(~np.all(np.isfinite(np.asarray(U, float)), axis=1))]


def thrust_inertial(X, U) -> np.ndarray:
    """C_IB T_B at each node k < N-1 (the held control of interval k, rotated by the attitude at node k)."""
    out = []
    for x, u in zip(X[:-1], U):
        C = np.array(dcm_rows(x[7:11]))  # C_BI
        out.append(C.T @ u)
    return np.array(out)


def _path3d(ax, X, U, p: Problem):
    T = thrust_inertial(X, U)
    ok = np.all(np.isfinite(T), axis=1)  # an interval whose control is not finite gets no arrow
    ax.plot(X[:, 2], X[:, 3], X[:, 1], "-o", color="tab:blue", ms=3, lw=2, label="path (nodes)")
    top = np.max(np.linalg.norm(T[ok], axis=1)) if ok.any() else 0.0
    scale = 0.25 * max(np.ptp(X[:, 1]), 1e-3) / max(top, 1e-9)
    # the thrust force on the vehicle, drawn as the exhaust direction (opposite) so arrows point away from it
    Xa, Ta = X[:-1][ok], T[ok]
    ax.quiver(Xa[:, 2], Xa[:, 3], Xa[:, 1], -Ta[:, 1] * scale, -Ta[:, 2] * scale, -Ta[:, 0] * scale,
              color="tab:red", lw=1.2, arrow_length_ratio=0.2, label="exhaust (−thrust), to scale")
    h = float(np.max(X[:, 1])) * 1.05
    lim = max(np.max(np.abs(X[:, 2:4])), 1.0) * 1.2
    tg = math.tan(math.radians(p.glide_slope_deg))
    th = np.linspace(0, 2 * np.pi, 48)
    hh = np.linspace(0, min(h, lim / tg), 12)  # the cone up to where it leaves the box
    Th, Hh = np.meshgrid(th, hh)
    ax.plot_surface(Hh * tg * np.cos(Th), Hh * tg * np.sin(Th), Hh, color="0.5", alpha=0.08, lw=0)
    ax.plot([], [], color="0.6", lw=6, alpha=0.4, label=f"glide-slope cone ({p.glide_slope_deg:g}° from vertical)")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_zlim(0, h)
    ax.set_xlabel(f"r_y ({ND})")
    ax.set_ylabel(f"r_z ({ND})")
    ax.set_zlabel(f"r_x, up ({ND})")
    ax.legend(fontsize=7, loc="upper left")


def _limit(ax, y, label, color="k"):
    ax.axhline(y, color=color, ls="--", lw=1, label=label)


def figure(rec: dict, p: Problem):
    sol = rec["solution"]
    X, U, s = np.asarray(sol["X"], float), np.asarray(sol["U"], float), float(sol["s"])
    bad = nonfinite_intervals(U)
    U[bad] = np.nan  # NaN, never inf, where a control is not finite: a gap in its panels, axes still scaled
    N = X.shape[0]
    t = np.linspace(0.0, s, N)
    hist = sol.get("history") or []
    rows = 4 if hist else 3
    fig = plt.figure(figsize=(17, 4.0 * rows))
    gs = fig.add_gridspec(rows, 3, width_ratios=(1.4, 1, 1))
    _path3d(fig.add_subplot(gs[0:2, 0], projection="3d"), X, U, p)

    ax = fig.add_subplot(gs[0, 1])
    for i, n in zip(range(1, 4), ("r_x (up)", "r_y", "r_z")):
        ax.plot(t, X[:, i], "-o", ms=3, label=n)
    ax.set_ylabel(f"position ({ND})")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[0, 2])
    ax.plot(t, X[:, 0], "-o", ms=3, label="mass m")
    _limit(ax, p.m_dry, f"m_dry = {p.m_dry:g}")
    ax.set_ylabel(f"mass ({ND})")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[1, 1])
    for i, n in zip(range(4, 7), ("v_x", "v_y", "v_z")):
        ax.plot(t, X[:, i], "-", lw=1, label=n)
    ax.plot(t, np.linalg.norm(X[:, 4:7], axis=1), "k-o", ms=3, label="|v|")
    _limit(ax, p.V_max, f"V_max = {p.V_max:g}", "tab:red")
    ax.set_ylabel(f"velocity ({ND})")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[1, 2])
    tilt = np.degrees(2 * np.arcsin(np.clip(np.hypot(X[:, 7], X[:, 8]), 0, 1)))
    ax.plot(t, tilt, "-o", ms=3, label="tilt angle")
    _limit(ax, p.tilt_max_deg, f"tilt max = {p.tilt_max_deg:g}°", "tab:red")
    ax.set_ylabel("tilt (deg)")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[2, 0])
    ax.plot(t, np.degrees(np.linalg.norm(X[:, 11:14], axis=1)), "k-o", ms=3, label="|ω|")
    for i, n in zip(range(11, 14), ("ω_x", "ω_y", "ω_z")):
        ax.plot(t, np.degrees(X[:, i]), "-", lw=1, label=n)
    _limit(ax, math.degrees(p.omega_max), f"ω_max = {math.degrees(p.omega_max):.1f}°/time unit", "tab:red")
    ax.set_ylabel("angular rate (deg per time unit)")
    ax.legend(fontsize=8)
    tu = np.append(t[:-1], t[-1])
    ax = fig.add_subplot(gs[2, 1])
    Tn = np.linalg.norm(U, axis=1)
    ax.step(tu, np.append(Tn, Tn[-1]), where="post", color="k", label="|T_B| (held)")
    _limit(ax, p.T_min, f"T_min = {p.T_min:g}", "tab:blue")
    _limit(ax, p.T_max, f"T_max = {p.T_max:g}", "tab:red")
    ax.set_ylabel(f"thrust magnitude ({ND})")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[2, 2])
    gimbal = np.degrees(np.arccos(np.clip(U[:, 0] / np.maximum(Tn, 1e-12), -1, 1)))
    ax.step(tu, np.append(gimbal, gimbal[-1]), where="post", color="k", label="gimbal angle (held)")
    _limit(ax, p.gimbal_max_deg, f"gimbal max = {p.gimbal_max_deg:g}°", "tab:red")
    ax.set_ylabel("gimbal (deg)")
    ax.legend(fontsize=8)
    for a in fig.axes[1:]:
        a.set_xlabel("time t = s τ (" + ND + ")")
        a.grid(True, alpha=0.3)
        if bad:  # the whole time span, so a gap at either end shows as one, not as a shorter axis
            a.set_xlim(-0.02 * s, 1.02 * s)
    if hist:
        it = np.array([h["iteration"] for h in hist])
        ax = fig.add_subplot(gs[3, 0])
        ax.plot(it, [h["objective"] for h in hist], "k-", label="objective (reference point)")
        ax.set_ylabel(f"objective ({ND})")
        ax3 = fig.add_subplot(gs[3, 1])
        ax3.semilogy(it, np.maximum([h["virtual_control"] for h in hist], 1e-16), label="virtual control")
        ax3.semilogy(it, np.maximum([h.get("defect_inf", np.nan) for h in hist], 1e-16), label="defect ‖g_dyn‖∞")
        ax3.semilogy(it, [h["radius"] for h in hist], label="trust-region radius")
        ax3.set_ylabel(f"magnitude ({ND})")
        ax4 = fig.add_subplot(gs[3, 2])
        rho = np.array([h["rho"] for h in hist], float)
        acc = np.array([bool(h.get("accepted")) for h in hist])
        ax4.plot(it[acc], rho[acc], ".", color="tab:green", label="ρ (accepted)")
        ax4.plot(it[~acc], rho[~acc], "x", color="tab:red", label="ρ (rejected)")
        ax4.set_ylim(-1, 2)
        ax4.set_ylabel("ρ = actual / predicted reduction")
        for a in (ax, ax3, ax4):
            a.set_xlabel("SCvx iteration")
            a.grid(True, alpha=0.3)
            a.legend(fontsize=8)
    title = (f"{rec.get('name', rec.get('method'))} · {rec.get('objective')} · {rec.get('solver')} · "
             f"{rec.get('status')} · m_N = {X[-1, 0]:.6f}, t_f = {s:.3f}")
    if rec.get("project_quaternion"):
        title += " · projected P∘Ψ"
    if bad:
        title += f"\nU not finite on {len(bad)} of {N - 1} intervals (k = {_ranges(bad)}): not drawn"
    fig.suptitle(title, fontsize=12)
    fig.tight_layout()
    return fig


def _ranges(ks: list) -> str:
    """[0, 1, 2, 5, 7, 8] -> '0-2, 5, 7-8'."""
    runs = []
    for k in ks:
        if runs and k == runs[-1][1] + 1:
            runs[-1][1] = k
        else:
            runs.append([k, k])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs)


def plot_case(path: Path, fallback: Problem, out: Path | None = None, say=None) -> Path:
    """The PNG of a case. A case whose controls are not finite on some intervals (a failed solve) is still
    drawn, since where it failed is what one looks for, with those intervals left out: named on a warning
    line and in the figure's title, so the gaps are never read as a plotting fault or as zero thrust."""
    say = say or (lambda line: print(line, file=sys.stderr))  # beside the figure, not in it: stderr
    rec = load_case(path)
    p = _problem(rec, fallback, path, say)
    bad = nonfinite_intervals(rec["solution"]["U"])
    if bad:
        say(f"warning: {path}: solution.U is not finite on {len(bad)} of {len(rec['solution']['U'])} intervals "
            f"(k = {_ranges(bad)}); drawn without them (gaps in the thrust and gimbal panels, no arrow there)")
    fig = figure(rec, p)
    # next to the case its stem is unique; in another folder the solver name keeps the families apart
    name = path.stem + ".png" if out is None else f"{rec.get('solver', 'case')}_{path.stem}.png"
    dest = (out if out is not None else path.parent) / name
    save_figure(fig, dest, dpi=100)
    plt.close(fig)
    return dest


def run(args, problem) -> int:
    print(f"wrote {plot_case(args.case, problem, args.out)}")
    return 0
