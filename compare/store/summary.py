"""A sweep's summary file (table1.json, mesh.json, dispersion.json, adversarial.json, analysis.json), written
so that a rerun which makes the same summary leaves the file byte for byte as it is.

A summary's `meta` holds two kinds of facts. Most of it is what the answers depend on and were judged under
(the problem, the options, the validation settings, the command): part of the result. RUN_FACTS describe
the run that wrote the file: the machine, its cores, the executor, the package versions, the wall time and
the load. A rerun that reuses every case makes the same result under other run facts; writing them would
change a committed summary on every rerun although no answer changed. So `write_summary` keeps the stored
run facts when the new summary equals the stored one in everything else: the run facts are those of the run
that last changed the summary. A run that solves a case changes it (every case records its wall time, and
the tables show it), so its own facts are written. Each case file records its own machine and versions.
"""
from __future__ import annotations

from pathlib import Path

from compare.store import provenance

RUN_FACTS = ("machine", "cores", "executor", "versions", "wall_s", "load_average")


def _without_run_facts(data: dict) -> str:
    meta = {k: v for k, v in data["meta"].items() if k not in RUN_FACTS}
    return provenance.canonical({**data, "meta": meta})


def with_stored_run_facts(path: str | Path, data):
    """`data`, with the run facts of the summary stored at `path` when the two agree on everything else
    (else `data` as it is: no stored summary, an unreadable one, or another result)."""
    path = Path(path)
    if not (isinstance(data, dict) and isinstance(data.get("meta"), dict) and path.is_file()):
        return data
    try:
        stored = provenance.read_json(path)
    except (OSError, ValueError):  # an unreadable summary is simply written again
        return data
    if not (isinstance(stored, dict) and isinstance(stored.get("meta"), dict)):
        return data
    if _without_run_facts(stored) != _without_run_facts(data):
        return data
    old = stored["meta"]
    return {**data, "meta": {k: old[k] if k in RUN_FACTS and k in old else v for k, v in data["meta"].items()}}


def write_summary(path: str | Path, data) -> Path:
    """Write a summary {"meta": ..., ...} as JSON (atomically), keeping the stored run facts when nothing
    else changed."""
    return provenance.write_json(path, with_stored_run_facts(path, data))
