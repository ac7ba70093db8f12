"""A sweep's summary is a view of its store: rebuilt from every sound record in its folder that belongs to
the current setup, whichever run wrote it, never from the cases of the current run alone.

A run that names a subset (`--methods rk4`, `--nodes 8`, `--objectives min-fuel`) solves or reuses only its
subset, but the other cases stay on disk and are still answers of the same setup; a summary written from the
subset alone would drop them, and `recommend`, which reads the summaries, would change its answer although no
case changed. So each sweep lists the case files of its folder, keeps those that `sound` accepts for the
current setup, and writes its summary from them and the run's own records. The study's table does the same
(`cli._all_cases`).

A record belongs to the current setup by the reuse rule (`compare.store.reuse`): its fingerprint matches what
the case would be solved with now (a record without one belongs to none). Unlike the reuse rule, a view
never sets a file aside and keeps a record that ended in an error: a case the run does not reach is left as
the store holds it (a run that reaches it judges it, sets it aside or solves it again).
"""
from __future__ import annotations

from pathlib import Path

from compare.store import provenance


def files(folder: Path, pattern: str = "*.json") -> list:
    """The regular files of `folder` matching `pattern`, sorted (a FIFO or a folder of that name is no record;
    a missing folder holds none)."""
    folder = Path(folder)
    return sorted(p for p in folder.glob(pattern) if p.is_file()) if folder.is_dir() else []


def sound(path: Path, fp: dict, parse=None) -> tuple[dict | None, str | None]:
    """(record, None) when the file at `path` is a sound record of the setup that `fp` describes
    (the arguments of `reuse.stored`), else (None, why). `why` starts with "bad" for a file that cannot be
    read as a record (the caller names it), with "stale" for a record of another setup (left out quietly)."""
    try:
        rec = (parse or provenance.read_record)(Path(path))
    except (OSError, provenance.BadFile) as exc:
        return None, f"bad: {exc}"
    if rec.get("fingerprint") is None:
        return None, "stale: no fingerprint"
    diff = provenance.changed(rec["fingerprint"], fp)
    return (None, f"stale: {', '.join(diff)} changed") if diff else (rec, None)


def note_left_out(say, what: str, path: Path, why: str) -> None:
    """One line for a file a summary leaves out because it cannot be read (a stale one is left out quietly:
    it is another setup's answer, not a fault)."""
    if why.startswith("bad"):
        say(f"left out of {what}: {path} ({why[len('bad: '):]}); a run that covers the case sets it aside "
            f"and solves it again")


def in_order(names, *orders) -> list:
    """`names` (each once) in the order of the first of `orders` that holds them, then the next's; names no
    order holds come last, sorted. A summary lists what it covers in the config's order, whichever run (and in
    whichever order its flags named them) wrote the records."""
    names = set(names)
    out = []
    for order in orders:
        out += [n for n in order if n in names and n not in out]
    return out + sorted(n for n in names if n not in out)
