"""The vocabulary of the stored records' schemas (compare.store.records): field types, arrays of a grid's
shapes, and an answer's plausibility against the problem it claims.

- a field is a string, a finite number, an integer, true/false, an object or a list, and may be required;
  a string, NaN or inf where a number is read would flip a mark or end a run in a traceback;
- X is nodes x 14 and U (nodes - 1 or nodes) x 3, for the record's own `problem.nodes`;
- an answer's masses lie between the dry and the wet mass and its t_f inside [s_min, s_max]; m_final is the
  last node's mass and t_final the dilation (one unit); its variable count is its scheme's on its grid
  (`ocp.transcription.variable_count`: no expression built), so a record of another scheme copied under
  this one's name is caught by its own count.
Every failure is a BadFile with a one-line message; values in it are cut to 40 characters.
"""
from __future__ import annotations

import math

import numpy as np

from ocp import methods as M
from ocp.transcription import variable_count

from compare.store.read import BadFile

# Ipopt relaxes variable bounds by ~1e-8 (the committed answers reach m_dry - 1e-8); relative to m_wet and s_max
MASS_TOL = 1e-6
TIME_TOL = 1e-6
PROBLEM_KEYS = ("nodes", "m_dry", "m_wet", "s_min", "s_max")


def is_failed(rec: dict) -> bool:
    """A case that ended in an exception or a setup error: never reused as finished."""
    status = str(rec.get("status", ""))
    return status.startswith(("exception:", "setup_error", "error:")) or "traceback" in rec


def show(v) -> str:
    """A value as a message shows it: its repr, cut to 40 characters."""
    r = repr(v)
    return r if len(r) <= 40 else r[:37] + "..."


# ---- field types -----------------------------------------------------------------------------------------

def finite_number(value, name: str, optional: bool = True) -> None:
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise BadFile(f"'{name}' = {show(value)} is not a finite number")


TYPES = {"str": (str, "a string"), "bool": (bool, "true, false or null"), "obj": (dict, "a JSON object"),
         "list": (list, "a list")}


def fields(rec: dict, spec: dict, where: str = "") -> None:
    """`spec`: key -> "str" | "bool" | "int" | "num" | "obj" | "list", with "!" when the key must be there
    and not null (else absent or null is allowed: a check that did not run)."""
    for key, kind in spec.items():
        name, required, kind = f"{where}{key}", kind.endswith("!"), kind.rstrip("!")
        v = rec.get(key)
        if v is None:
            if required:
                raise BadFile(f"'{name}' is missing" if key not in rec else f"'{name}' is null")
            continue
        if kind == "num":
            finite_number(v, name)
        elif kind == "int":
            if isinstance(v, bool) or not isinstance(v, int):
                raise BadFile(f"'{name}' = {show(v)} is not an integer")
        elif kind == "bool" and not isinstance(v, bool):
            raise BadFile(f"'{name}' = {show(v)} is not true, false or null")
        elif kind in ("obj", "list") and not isinstance(v, TYPES[kind][0]):
            raise BadFile(f"'{name}' is not {TYPES[kind][1]}")
        elif kind == "str" and not isinstance(v, str):
            raise BadFile(f"'{name}' = {show(v)} is not a string")


def required(rec: dict, keys) -> None:
    missing = [k for k in keys if k not in rec]
    if missing:
        raise BadFile(f"missing keys {', '.join(missing)}")


def claims(rec: dict, expected: dict, where: str = "") -> None:
    """The names a record gives itself (scheme, objective, solver, ...) are the ones its file name says."""
    got = {k: rec.get(k) for k in expected}
    if got != expected:
        raise BadFile(f"{where}holds {'/'.join(show(v).strip(chr(39)) for v in got.values())}, but its name "
                      f"says {'/'.join(map(str, expected.values()))}")


def finite_array(value, name: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise BadFile(f"'{name}' is not an array of numbers") from None
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise BadFile(f"'{name}' holds non-finite numbers (NaN or inf)" if a.size else f"'{name}' is empty")
    return a


def trajectory(X, U, name: str, nodes=None) -> tuple:
    """X (nodes, 14) and U (nodes - 1 or nodes, 3), finite; nodes the record's own when it has one."""
    X, U = finite_array(X, f"{name}X"), finite_array(U, f"{name}U")
    n = X.shape[0] if X.ndim == 2 else None
    if X.ndim != 2 or X.shape[1] != 14 or (isinstance(nodes, int) and n != nodes):
        raise BadFile(f"'{name}X' has shape {X.shape}, not ({nodes if isinstance(nodes, int) else 'N'}, 14)")
    if U.ndim != 2 or U.shape[1] != 3 or U.shape[0] not in (n - 1, n):
        raise BadFile(f"'{name}U' has shape {U.shape}, not ({n - 1} or {n}, 3)")
    return X, U


def fingerprint(rec: dict) -> None:
    fp = rec.get("fingerprint")
    if fp is None:
        return
    if not (isinstance(fp, dict) and isinstance(fp.get("sha256"), str) and isinstance(fp.get("parts"), dict)
            and all(isinstance(v, str) for v in fp["parts"].values())):
        raise BadFile("'fingerprint' is not {sha256: string, parts: {name: string}}")


# ---- plausibility against the problem ---------------------------------------------------------------------

def problem_of(rec: dict, fallback=None) -> dict | None:
    """The bounds of the problem a record claims (its own `problem`, else `fallback`, a Problem or its dict),
    checked: None when neither is there."""
    prob = rec.get("problem")
    if prob is None:
        prob = fallback.to_dict() if hasattr(fallback, "to_dict") else fallback
        if prob is None:
            return None
    if not isinstance(prob, dict):
        raise BadFile("'problem' is not a JSON object")
    fields(prob, {"nodes": "int!", **{k: "num!" for k in PROBLEM_KEYS[1:]}}, "problem.")
    if not (3 <= prob["nodes"] and 0 < prob["m_dry"] < prob["m_wet"] and 0 < prob["s_min"] <= prob["s_max"]):
        raise BadFile(f"'problem' bounds are not a problem's (nodes {prob['nodes']}, mass "
                      f"[{prob['m_dry']:g}, {prob['m_wet']:g}], s [{prob['s_min']:g}, {prob['s_max']:g}])")
    return prob


def mass(value, prob: dict, name: str) -> None:
    tol = MASS_TOL * prob["m_wet"]
    if value is not None and not prob["m_dry"] - tol <= value <= prob["m_wet"] + tol:
        raise BadFile(f"'{name}' = {value:.6g} is outside [m_dry, m_wet] = [{prob['m_dry']:g}, {prob['m_wet']:g}]")


def dilation(value, prob: dict, name: str) -> None:
    tol = TIME_TOL * prob["s_max"]
    if value is not None and not prob["s_min"] - tol <= value <= prob["s_max"] + tol:
        raise BadFile(f"'{name}' = {value:.6g} is outside [s_min, s_max] = [{prob['s_min']:g}, {prob['s_max']:g}]")


def same_value(a, b, name_a: str, name_b: str, scale: float) -> None:
    """Two fields that hold one quantity in one unit (m_final and the last node's mass; t_final and s)."""
    if a is not None and b is not None and abs(a - b) > TIME_TOL * max(1.0, abs(scale)):
        raise BadFile(f"'{name_a}' = {a:.9g} is not '{name_b}' = {b:.9g}")


def vars_of(method: str, prob: dict, lifting="paper", project_quaternion=False) -> int:
    if method not in M.ALL_IDS:
        raise BadFile(f"scheme {show(method)} is not one of {', '.join(M.ALL_IDS)}")
    if lifting not in ("paper", "minimal") or not isinstance(project_quaternion, bool):
        raise BadFile(f"'transcription' has lifting {show(lifting)}, project_quaternion {show(project_quaternion)}")
    return variable_count(method, prob["nodes"], lifting, project_quaternion)


def answer(sol: dict, prob: dict, where: str, m_final=None, t_final=None) -> tuple:
    """A solved answer ({X, U, s} and its m_final, t_final): shapes on the problem's grid, masses and t_f
    inside their bounds, m_final the last node's mass, t_final = s."""
    X, U = trajectory(sol.get("X"), sol.get("U"), where, prob["nodes"])
    finite_number(sol.get("s"), f"{where}s", optional=False)
    dilation(sol["s"], prob, f"{where}s")
    lo, hi = int(np.argmin(X[:, 0])), int(np.argmax(X[:, 0]))
    mass(float(X[lo, 0]), prob, f"{where}X[{lo}, 0] (mass)")
    mass(float(X[hi, 0]), prob, f"{where}X[{hi}, 0] (mass)")
    for name, v in (("m_final", m_final), ("t_final", t_final)):
        finite_number(v, name)
    mass(m_final, prob, "m_final")
    dilation(t_final, prob, "t_final")
    same_value(m_final, float(X[-1, 0]), "m_final", f"{where}X[-1, 0]", prob["m_wet"])
    same_value(t_final, sol["s"], "t_final", f"{where}s", prob["s_max"])
    return X, U


def layout(rec: dict, sol: dict | None, method: str, prob: dict, project_quaternion=False) -> None:
    """The variable count a case records (its own `vars` and its solution's transcription) is its scheme's on
    its grid, and its lifted stages Y fill exactly the lifted part: a record of another scheme copied under
    this one's name keeps the other's count."""
    tr = (sol or {}).get("transcription")
    if tr is not None and not isinstance(tr, dict):
        raise BadFile("'solution.transcription' is not a JSON object")
    tr = tr or {}
    fields(tr, {"method": "str", "objective": "str", "lifting": "str", "vars": "int"}, "solution.transcription.")
    if tr.get("method") not in (None, method):
        raise BadFile(f"'solution.transcription.method' is {show(tr['method'])}, but the case is {method}")
    n = vars_of(method, prob, tr.get("lifting", "paper"), tr.get("project_quaternion", project_quaternion))
    for name, v in (("vars", rec.get("vars")), ("solution.transcription.vars", tr.get("vars"))):
        if v is not None and v != n:
            raise BadFile(f"'{name}' = {v} is not {method}'s {n} variables on {prob['nodes']} nodes")
    Y = (sol or {}).get("Y")
    if Y is not None and (sol or {}).get("success"):
        lifted = n - (prob["nodes"] * 14 + (prob["nodes"] - 1) * 3 + 1)
        size = 0 if Y == [] else finite_array(Y, "solution.Y").size
        if size != lifted:
            raise BadFile(f"'solution.Y' holds {size} lifted values, not {method}'s {lifted}")
