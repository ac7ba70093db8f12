"""Fingerprint-keyed reuse of the case files of the divert, scp, adversarial and analysis-projection sweeps,
the rule the study applies to its own cases (compare.provenance):

- a record written now carries `fingerprint` = provenance.fingerprint(**parts) of what it depends on;
- a stored record with a fingerprint is reused only when every part's hash matches; otherwise the rerun
  says which parts changed and recomputes;
- a legacy record (no fingerprint) is reused only when what it records equals the current setup, part by
  part (`legacy`: part name -> (recorded value, current value)); a part it does not record counts as changed;
- a record that ended in an exception or setup error is never reused; one that fails its kind's check
  (compare.store.records) is named in one line, set aside and recomputed.
"""
from __future__ import annotations

import os
from pathlib import Path

from compare.store import provenance, stored_options


# parts compared on the keys the legacy record has: settings added to a config since (with the value the
# code used before) are not a difference
SUBSET_PARTS = ("options", "config", "validation")


# Options the SCvx code no longer has, with the value that made them a no-op. A legacy record holding one at
# that value was solved by the same arithmetic as today's code for that option, so the key is not a
# difference: sigma_active (removed with the active-set experiment) only ever added sigma_active * (...) to
# the model Hessian, and every committed record holding it has 0.0.
REMOVED_OPTIONS = {"sigma_active": 0.0}


def _without_removed(options):
    """A recorded options dict without the removed no-op options and, for an SCvx solve that records its
    variant, without the options that variant never reads (`compare.stored_options.VARIANT_ONLY`): retuning the
    second-order model's sigma does not make a first-order solve stale."""
    if not isinstance(options, dict):
        return options
    unread = set()
    if isinstance(options.get("algorithm"), str):
        if stored_options.is_scvx(options):
            unread = stored_options.unread_by(options["algorithm"])
    return {k: v for k, v in options.items()
            if not (k in REMOVED_OPTIONS and v == REMOVED_OPTIONS[k]) and k not in unread}


def legacy_changes(legacy: dict) -> list:
    """Names of the parts whose recorded value differs from the current one (SUBSET_PARTS on the keys the
    record has, as the study does)."""
    out = []
    for name, (recorded, current) in legacy.items():
        if recorded is None:
            out.append(name)
        elif name in SUBSET_PARTS:
            if name == "options":
                recorded = _without_removed(recorded)
            if not provenance.same_recorded(recorded, current):
                out.append(name)
        elif not provenance.same(recorded, current):
            out.append(name)
    return sorted(out)


def stored(path: Path, fp: dict, legacy, progress=print, parse=None, legacy_diff=None) -> dict | None:
    """The record at `path` if it may be reused for the setup `fp` / `legacy` describe, else None (and why).

    `parse(path)` reads and checks the file: every command passes its record kind's check
    (`compare.store.records`: the schema, the names the file claims, the answer's plausibility; the default,
    `provenance.read_record`, only reads a JSON object); `legacy_diff(rec)` lists the changed parts of a
    record without a fingerprint (default: `legacy_changes(legacy(rec))`)."""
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
    if rec.get("fingerprint") is not None:
        diff = provenance.changed(rec["fingerprint"], fp)
    else:
        diff = legacy_diff(rec) if legacy_diff is not None else legacy_changes(legacy(rec))
    if diff:
        progress(f"stored case {path} is stale ({', '.join(diff)} changed); recomputing")
        return None
    return rec


def validation_part(vcfg: dict) -> dict:
    """The validation settings that change stored numbers (the judge-only ones are re-applied on reuse)."""
    return {k: v for k, v in (vcfg or {}).items() if k not in provenance.JUDGE_ONLY}
