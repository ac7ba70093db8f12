"""What a stored result depends on, and whether a stored file may be reused.

Every case and reference file records a fingerprint: the sha256 of the canonical JSON of each part it
depends on (the problem, the solver options, the validation settings, the scheme, the transcription's code
version) and of all of them together. A rerun reuses a file only when the fingerprint matches and says
which parts changed otherwise. Files written before fingerprints existed ("legacy") are reused only when
the problem, options and validation settings they record equal the current ones.

Reading a stored file checks it (it parses, has the keys a record needs, its arrays are finite numbers, it
is the scheme its name says); a bad file is set aside as `<name>.bad-<n>` (never deleted) and recomputed.
All writes go through `write_text` / `write_json` / `save_figure`: a temporary file in the same folder,
then a rename, so an interrupted run never leaves half a file.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from ocp.transcription import TRANSCRIPTION_VERSION

from compare.store import stored_options

# validation settings that only decide marks from stored numbers (validate.rejudge applies them without a
# solve); the others (replay and map tolerances) change the stored numbers themselves
JUDGE_ONLY = ("ol_tol", "ref_ol_tol", "optim_basin_objective_rtol", "optim_basin_state_tol",
              "optim_same_objective_rtol", "optim_same_state_tol", "kkt_node_tol")


# ---- atomic writes -------------------------------------------------------------------------------------

def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def write_text(path: str | Path, text: str | bytes) -> Path:
    """Write atomically: a temporary file in the same folder, then a rename over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp(path)
    try:
        if isinstance(text, bytes):
            tmp.write_bytes(text)
        else:
            tmp.write_text(text)
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def plain(v):
    """A record as plain JSON values: numpy scalars as Python ones, tuples as lists, and a non-finite float
    as None (JSON has no NaN; a stored NaN would make the file bad by the schema check). A solver's options
    value is stored as the dict it records."""
    if hasattr(v, "to_dict"):
        v = v.to_dict()
    if isinstance(v, dict):
        return {k: plain(w) for k, w in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(w) for w in v]
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def write_json(path: str | Path, data, indent: int = 1) -> Path:
    return write_text(path, json.dumps(data, indent=indent))


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    """fig.savefig atomically (the format from the file's suffix)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp(path)
    kwargs.setdefault("format", path.suffix.lstrip(".") or "png")
    try:
        fig.savefig(tmp, **kwargs)
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def check_writable_folder(folder: str | Path, what: str = "--out") -> None:
    """Fail at once (before any work) if `folder` cannot hold results: it is a file, or not writable."""
    import tempfile

    folder = Path(folder)
    for p in (folder, *folder.parents):
        if p.exists():
            if not p.is_dir():
                raise NotADirectoryError(f"{what} {folder}: {p} is a file, not a folder")
            if not os.access(p, os.W_OK | os.X_OK):
                raise PermissionError(f"{what} {folder}: {p} is not writable")
            try:  # the access bits do not tell everything (read-only mounts, /proc, a full disk)
                with tempfile.TemporaryFile(dir=p):
                    pass
            except OSError as exc:
                raise PermissionError(f"{what} {folder}: cannot write in {p} ({exc.strerror or exc})") from None
            return


def read_json(path: str | Path):
    """A stored JSON file; a parse error names the file (ValueError, one line at the CLI's boundary)."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None


# ---- fingerprints --------------------------------------------------------------------------------------

def canonical(obj) -> str:
    """Canonical JSON (sorted keys, tuples as lists, no whitespace)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_json_default)


def _json_default(obj):
    """Options objects hash as the dict they record; anything else as its string (numpy scalars)."""
    return obj.to_dict() if hasattr(obj, "to_dict") else str(obj)


def _sha(obj) -> str:
    return hashlib.sha256(canonical(obj).encode()).hexdigest()


def fingerprint(**parts) -> dict:
    """{"sha256": of all parts, "parts": {name: sha256 of that part}}. An SCvx options dict in the
    "options" part (itself, or one level down as in the pipeline's) is hashed as
    `compare.stored_options.fingerprint_view` shows it."""
    if "options" in parts:
        parts = {**parts, "options": _options_view(parts["options"])}
    return {"sha256": _sha(parts), "parts": {k: _sha(v) for k, v in sorted(parts.items())}}


def answer_digest(answer: dict) -> str:
    """The sha256 of an answer's trajectory (a dict with X, U and s, as a case file's `solution` holds it):
    what a record keys on when it was computed from another record's answer."""
    return fingerprint(X=answer["X"], U=answer["U"], s=answer["s"])["sha256"]


def _options_view(options):
    options = _plain(options)
    if not isinstance(options, dict):
        return options
    if stored_options.is_scvx(options):
        return stored_options.fingerprint_view(options)
    inner = {k: _plain(v) for k, v in options.items()}
    return {k: (stored_options.fingerprint_view(v) if stored_options.is_scvx(v) else v) for k, v in inner.items()}


def _plain(value):
    """A solver's options value as the dict a record stores (an `Options` object gives its to_dict)."""
    return value.to_dict() if hasattr(value, "to_dict") else value


def case_parts(problem, options, vcfg: dict, method: str, objective: str, solver: str, reference=None) -> dict:
    return {"problem": problem.to_dict(), "options": options,
            "validation": {k: v for k, v in vcfg.items() if k not in JUDGE_ONLY},
            "scheme": {"method": method, "objective": objective, "solver": solver},
            "code": {"transcription": TRANSCRIPTION_VERSION},
            "reference": (reference or {}).get("fingerprint", {}).get("sha256")}


def reference_parts(problem, options, cfg: dict, objective: str) -> dict:
    return {"problem": problem.to_dict(), "options": options, "reference_config": cfg,
            "scheme": {"methods": cfg["methods"], "objective": objective},
            "code": {"transcription": TRANSCRIPTION_VERSION}}


def changed(stored: dict | None, current: dict) -> list:
    """Names of the parts whose hash differs (all of them when nothing is stored)."""
    if not stored or "parts" not in stored:
        return sorted(current["parts"])
    return sorted(k for k in set(stored["parts"]) | set(current["parts"])
                  if stored["parts"].get(k) != current["parts"].get(k))


def same(a, b) -> bool:
    return json.loads(canonical(a)) == json.loads(canonical(b))


def same_recorded(stored, current) -> bool:
    """Legacy files: equal on every key the stored record has. A key it lacks was added to the config after
    it was written, with the value the code used before (acceptance.max_violation = 1e-7 in ipopt.toml)."""
    stored, current = json.loads(canonical(stored)), json.loads(canonical(current))
    if isinstance(stored, dict) and isinstance(current, dict):
        return all(k in current and same_recorded(v, current[k]) for k, v in stored.items())
    return stored == current


def legacy_case_changes(rec: dict, problem, options, vcfg: dict) -> list:
    """For a case without a fingerprint: which of the things it records differ from the current ones."""
    out = []
    if not same(rec.get("problem"), problem.to_dict()):
        out.append("problem")
    recorded = (rec.get("solution") or {}).get("options")
    if recorded is None or not same_recorded(recorded, options):
        out.append("options")
    old = {k: v for k, v in (rec.get("validation_config") or {}).items() if k not in JUDGE_ONLY}
    if not same_recorded(old, {k: v for k, v in vcfg.items() if k not in JUDGE_ONLY}):
        out.append("validation")
    return out


def legacy_reference_changes(rec: dict, problem, options) -> list:
    """A reference without a fingerprint records no problem: it is reused only if its solutions record
    the current solver options and its answer is consistent with the current problem (nodes, initial
    state, terminal position and velocity, thrust and final-time bounds)."""

    out = []
    sols = rec.get("solutions") or {}
    if not sols or not all((s or {}).get("options") is not None and same_recorded(s["options"], options)
                           for s in sols.values()):
        out.append("options")
    X, U, s = np.asarray(rec["X"], float), np.asarray(rec["U"], float), float(rec["s"])
    p = problem
    tol = 1e-6
    T = np.linalg.norm(U, axis=1)
    consistent = (X.shape == (p.nodes, 14) and U.shape[0] in (p.nodes - 1, p.nodes)
                  and np.allclose(X[0], p.x_init, atol=tol)
                  and np.allclose(X[-1, 1:4], p.r_final, atol=1e-4) and np.allclose(X[-1, 4:7], p.v_final, atol=1e-4)
                  and T.min() >= p.T_min - tol and T.max() <= p.T_max + tol
                  and p.s_min - tol <= s <= p.s_max + tol
                  and np.linalg.norm(X[:, 4:7], axis=1).max() <= p.V_max + tol
                  and np.linalg.norm(X[:, 11:14], axis=1).max() <= p.omega_max + tol)
    if not consistent:
        out.append("problem")
    return out


# ---- reading stored files ------------------------------------------------------------------------------

class BadFile(ValueError):
    """A stored result that cannot be used (unparseable, incomplete, non-finite, or another scheme's)."""


CASE_KEYS = ("method", "objective", "solver", "status", "success")
REFERENCE_KEYS = ("objective_name", "objective", "X", "U", "s", "agreed", "agreement", "m_final", "t_final",
                  "method", "solver")


def _finite_array(value, name: str) -> None:

    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise BadFile(f"'{name}' is not an array of numbers") from None
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise BadFile(f"'{name}' holds non-finite numbers (NaN or inf)" if a.size else f"'{name}' is empty")


def read_record(path: Path) -> dict:
    """A stored file as a JSON object; BadFile when it is not UTF-8, not JSON or not an object."""
    try:
        rec = json.loads(path.read_text())
    except UnicodeDecodeError:
        raise BadFile("not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise BadFile(f"not valid JSON ({exc})") from None
    if not isinstance(rec, dict):
        raise BadFile("not a JSON object")
    return rec


# What the tables, the re-judging and the reuse rule read from a stored record, with the type each must have
# (None allowed for the numbers and marks: a check that did not run). A file off this schema is bad, whatever
# else it holds: a string, NaN or inf where a number is read would flip a mark or end the run in a traceback.
CASE_NUMBERS = ("objective_value", "m_final", "t_final", "wall_s", "transcription_build_s", "case_wall_s",
                "objective_gap", "state_distance", "basin_objective_gap", "basin_state_distance",
                "answer_vs_basin_gap", "answer_vs_basin_distance", "signed_objective_gap", "eps_ol", "eps_ref_ol",
                "ol_qnorm_drift_max", "solution_qnorm_drift_max", "ref_map_qnorm_drift_max")
CASE_INTEGERS = ("iterations", "vars")
CASE_MARKS = ("optim", "ol", "ref_ol", "reference_agreed", "better_than_basin")
CASE_TABLES = ("problem", "validation_config", "versions", "basin_solution", "ol_path_violation")
REFERENCE_NUMBERS = ("m_final", "t_final")


def _finite_number(value, name: str, optional: bool = True) -> None:
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise BadFile(f"'{name}' = {value!r} is not a finite number")


def _check_fields(rec: dict, numbers=(), integers=(), marks=(), tables=()) -> None:
    for key in numbers:
        _finite_number(rec.get(key), key)
    for key in integers:
        v = rec.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int)):
            raise BadFile(f"'{key}' = {v!r} is not an integer")
    for key in marks:
        v = rec.get(key)
        if v is not None and not isinstance(v, bool):
            raise BadFile(f"'{key}' = {v!r} is not true, false or null")
    for key in tables:
        if key in rec and rec[key] is not None and not isinstance(rec[key], dict):
            raise BadFile(f"'{key}' is not a JSON object")


def _check_fingerprint(rec: dict) -> None:
    fp = rec.get("fingerprint")
    if fp is None:
        return
    if not (isinstance(fp, dict) and isinstance(fp.get("sha256"), str) and isinstance(fp.get("parts"), dict)
            and all(isinstance(v, str) for v in fp["parts"].values())):
        raise BadFile("'fingerprint' is not {sha256: string, parts: {name: string}}")


def _check_trajectory(X, U, name: str, nodes=None) -> None:
    """X (N, 14) and U (N - 1 or N, 3), finite, N the recorded node count when there is one."""

    _finite_array(X, f"{name}X")
    _finite_array(U, f"{name}U")
    X, U = np.asarray(X, float), np.asarray(U, float)
    n = X.shape[0] if X.ndim == 2 else None
    if X.ndim != 2 or X.shape[1] != 14 or (isinstance(nodes, int) and n != nodes):
        raise BadFile(f"'{name}X' has shape {X.shape}, not ({nodes if isinstance(nodes, int) else 'N'}, 14)")
    if U.ndim != 2 or U.shape[1] != 3 or U.shape[0] not in (n - 1, n):
        raise BadFile(f"'{name}U' has shape {U.shape}, not ({n - 1} or {n}, 3)")


def _nodes(rec: dict):
    prob = rec.get("problem")
    return prob.get("nodes") if isinstance(prob, dict) else None


def check_case(path: Path, method: str, objective: str, solver: str) -> dict:
    rec = read_record(path)
    missing = [k for k in CASE_KEYS if k not in rec]
    if missing:
        raise BadFile(f"missing keys {', '.join(missing)}")
    claimed = (rec["method"], rec["objective"], rec["solver"])
    if claimed != (method, objective, solver):
        raise BadFile(f"holds {'/'.join(map(str, claimed))}, but its name says {method}/{objective}/{solver}")
    if not isinstance(rec["status"], str) or not isinstance(rec["success"], bool):
        raise BadFile(f"'status' must be a string and 'success' true or false, got {rec['status']!r}, "
                      f"{rec['success']!r}")
    _check_fields(rec, CASE_NUMBERS, CASE_INTEGERS, CASE_MARKS, CASE_TABLES)
    _check_fingerprint(rec)
    sol = rec.get("solution")
    if rec["success"]:
        if not isinstance(sol, dict):
            raise BadFile("a successful case without a 'solution' object")
        _check_trajectory(sol.get("X"), sol.get("U"), "solution.", _nodes(rec))
        _finite_number(sol.get("s"), "solution.s", optional=False)
    basin = rec.get("basin_solution")
    if isinstance(basin, dict) and basin.get("X") is not None:
        _check_trajectory(basin.get("X"), basin.get("U"), "basin_solution.", _nodes(rec))
    return rec


def check_reference(path: Path, objective: str) -> dict:
    rec = read_record(path)
    missing = [k for k in REFERENCE_KEYS if k not in rec]
    if missing:
        raise BadFile(f"missing keys {', '.join(missing)}")
    if rec["objective_name"] != objective:
        raise BadFile(f"holds objective {rec['objective_name']!r}, but its name says {objective!r}")
    _check_trajectory(rec["X"], rec["U"], "", _nodes(rec))
    for key in ("s", "objective"):
        _finite_number(rec[key], key, optional=False)
    for key in REFERENCE_NUMBERS:
        _finite_number(rec[key], key, optional=False)
    _check_fields(rec, marks=("agreed",), tables=("problem", "solutions", "found_by"))
    if not isinstance(rec["agreement"], dict):
        raise BadFile("'agreement' is not a JSON object")
    for key in ("objective_rgap", "state_distance"):
        # a reference judged by two methods (agreed true or false) records how far apart they were
        _finite_number(rec["agreement"].get(key), f"agreement.{key}", optional=rec["agreed"] is None)
    for key in ("method", "solver"):
        if not isinstance(rec[key], str):
            raise BadFile(f"'{key}' = {rec[key]!r} is not a string")
    _check_fingerprint(rec)
    return rec


def set_aside(path: Path) -> Path:
    """Rename a bad file to `<name>.bad-<n>` (the first n free); never delete it."""
    n = 1
    while (target := path.with_name(f"{path.name}.bad-{n}")).exists():
        n += 1
    path.replace(target)
    return target


def is_failed(rec: dict) -> bool:
    """A case that ended in an exception or a setup error: never reused as finished."""
    status = str(rec.get("status", ""))
    return status.startswith(("exception:", "setup_error", "error:")) or "traceback" in rec
