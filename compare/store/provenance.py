"""What a stored result depends on, and whether a stored file may be reused.

Every case and reference file records a fingerprint: the sha256 of the canonical JSON of each part it
depends on (the problem, the solver options, the validation settings, the scheme, the transcription's code
version) and of all of them together. A rerun reuses a file only when the fingerprint matches and says
which parts changed otherwise; a file without a fingerprint (written before fingerprints existed) is stale.

Reading a stored file checks it (compare.store.read: a regular file of bounded JSON; compare.store.records: the
schema of its kind and the plausibility of its answer); a bad file is set aside as `<name>.bad-<n>` (never
deleted) and recomputed.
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

from compare.store import read, records, stored_options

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
    """A stored JSON file, read as `load_json` does; a bad one names the file (ValueError, one line at the
    CLI's boundary)."""
    path = Path(path)
    try:
        return load_json(path)
    except BadFile as exc:
        raise ValueError(f"{path}: {exc}") from None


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
    inner = {k: _plain(v) for k, v in stored_options.nlp_view(options).items()}
    return {k: (stored_options.fingerprint_view(v) if stored_options.is_scvx(v)
                else stored_options.nlp_view(v) if isinstance(v, dict) else v) for k, v in inner.items()}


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


# ---- reading stored files ------------------------------------------------------------------------------
# Reading (compare.store.read) and each record kind's schema and plausibility (compare.store.records) have their
# own modules; their names are kept here too, where the commands have always found them.
BadFile, load_json, read_record = read.BadFile, read.load_json, read.read_record
is_failed, check_case, check_reference = records.is_failed, records.check_case, records.check_reference


def set_aside(path: Path) -> Path:
    """Rename a bad file to `<name>.bad-<n>` (the first n free); never delete it."""
    n = 1
    while os.path.lexists(target := path.with_name(f"{path.name}.bad-{n}")):
        n += 1
    path.replace(target)
    return target
