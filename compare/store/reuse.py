"""Fingerprint-keyed reuse of the case files of the divert, scp, adversarial and analysis-projection sweeps,
the rule the study applies to its own cases (compare.provenance):

- a record written now carries `fingerprint` = provenance.fingerprint(**parts) of what it depends on;
- a stored record with a fingerprint is reused only when every part's hash matches; otherwise the rerun
  says which parts changed and recomputes;
- a record without a fingerprint (written before fingerprints existed) is stale: said in one line and
  recomputed;
- a record that ended in an exception or setup error is never reused; one that fails its kind's check
  (compare.store.records) is named in one line, set aside and recomputed.
"""
from __future__ import annotations

import os
from pathlib import Path

from compare.store import provenance


def stored(path: Path, fp: dict, progress=print, parse=None) -> dict | None:
    """The record at `path` if it may be reused for the setup `fp` describes, else None (and why).

    `parse(path)` reads and checks the file: every command passes its record kind's check
    (`compare.store.records`: the schema, the names the file claims, the answer's plausibility; the default,
    `provenance.read_record`, only reads a JSON object)."""
    path = Path(path)
    if not os.path.lexists(path):  # a FIFO, a folder or a dangling symlink in its place is a bad file, named
        return None
    try:
        rec = (parse or provenance.read_record)(path)
    except provenance.BadFile as exc:
        aside = provenance.set_aside(path)
        progress(f"bad stored file {path} ({exc}); set aside as {aside.name}, recomputing")
        return None
    if provenance.is_failed(rec):
        progress(f"stored case {path} ended in an error ({str(rec.get('status'))[:80]}); recomputing")
        return None
    if rec.get("fingerprint") is None:
        progress(f"stored case {path} has no fingerprint (written before fingerprints existed); recomputing")
        return None
    diff = provenance.changed(rec["fingerprint"], fp)
    if diff:
        progress(f"stored case {path} is stale ({', '.join(diff)} changed); recomputing")
        return None
    return rec


def validation_part(vcfg: dict) -> dict:
    """The validation settings that change stored numbers (the judge-only ones are re-applied on reuse)."""
    return {k: v for k, v in (vcfg or {}).items() if k not in provenance.JUDGE_ONLY}
