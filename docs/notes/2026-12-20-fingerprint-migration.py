"""The migration of the stored records to the current fingerprint (issue 24), kept as the record of what was done.

Records written before fingerprints existed were reused only through each command's legacy comparison. This
script gives each of them the fingerprint its command computes for it today, through the command itself: it
runs a command (`python -m compare ...`, in this process) with the store's reuse functions wrapped, so every
fingerprint written is the one the command passes for that case, never one recomputed beside it.

    check  CMD...   run the command and note, per record it reaches, whether the rule accepts it today (a
                    record without a fingerprint by its legacy comparison, one with a fingerprint by it);
                    nothing is written but what the command itself writes
    write  CMD...   run the command again: a record without a fingerprint that every check run accepted gets
                    the command's fingerprint (the only key added; the rest of the file byte-identical), and a
                    record with a fingerprint that the check runs found fresh, and whose only changed parts
                    are its reference's (`reference`, `references`: the references got theirs), gets the new one

The notes live in one JSON file (--state). The order matters: every check run first, then the write runs of
the commands that read the references (so the references get theirs), then every write run again (the cases,
whose `reference` part is the sha256 of their reference's fingerprint). A record the legacy comparison does
not accept is left as it is and listed by `report`. It wraps the store's functions as they were then, with
their `legacy` arguments: the commit after it deleted those paths, so it runs only against its own commit.

What was run (from the repository root, the project importable), `check` with each of these, then `write`
with each in this order (the Ipopt study first: its references are the ones every other case keys on):

    --solver ipopt | --solver scvx | --solver pipeline | --solver both | divert
    divert --solver ipopt,fatrop --methods dopri5,rk6,gl2 --out results/divert/rerun --no-report
    divert --solver ipopt --methods dopri5,rk6,gl2 --option ipopt:phase1.enabled=false --out results/divert/ipopt-exact-hessian
    adversarial --study | analyze --solver both | scp | mesh | dispersion --samples 200 --seed 0

Every record without a fingerprint that a command reaches was accepted by its legacy comparison, and every
fingerprinted one was fresh, except the 18 SCvx cases of results/divert/rerun: stale before this migration
(solved with acceleration = anderson and condense = false, which today's SCvx defaults are not), so they were
left as they are and the rerun's folder was migrated by its Ipopt and Fatrop cases alone.
results/reference/j_r-p3.json has no fingerprint and gets none: `adversarial` writes it from the p = 3
maximizer at every run, and no command reuses it by a rule (the J_r study keys on its point, not on a
fingerprint). The `scp` run also wrote `ipopt_case` again in the variants' cases and results/scvx/variants.json:
that key is the sha256 of the Ipopt case file judged against, and those files now hold a fingerprint.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from compare.judge import reference
from compare.store import provenance, reuse, view

REFERENCE_PARTS = {"reference", "references"}


def _raw(path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def _note(state, path, accepted):
    entry = state.setdefault(str(path), {"accepted": True, "legacy": None})
    raw = _raw(path)
    entry["legacy"] = isinstance(raw, dict) and "fingerprint" not in raw
    entry["accepted"] = entry["accepted"] and accepted


def _migrate(state, path, fp, written):
    """Give the record at `path` the fingerprint `fp` when the check runs allow it; say what was done."""
    entry, raw = state.get(str(path)), _raw(path)
    if entry is None or not entry["accepted"] or not isinstance(raw, dict):
        return
    if "fingerprint" not in raw:
        assert entry["legacy"], path
        out = {**raw, "fingerprint": fp}  # appended: every other key keeps its place and bytes
    else:
        diff = provenance.changed(raw["fingerprint"], fp)
        if not diff:
            return
        if entry["legacy"] or not set(diff) <= REFERENCE_PARTS:
            raise SystemExit(f"{path}: changed parts {diff} are not only its reference's; not migrated")
        out = {**raw, "fingerprint": fp}  # the key keeps its place
    text = json.dumps(out, indent=1)
    assert Path(path).read_text() == json.dumps(raw, indent=1), f"{path} is not written as write_json writes"
    provenance.write_json(path, out)
    assert Path(path).read_text() == text
    written[str(path)] = "added" if "fingerprint" not in raw else "reference part updated"


def wrap(mode, state, written):
    stored, sound, sound_reference = reuse.stored, view.sound, reference.sound_reference

    def stored_(path, fp, legacy, progress=print, parse=None, legacy_diff=None):
        if mode == "write":
            _migrate(state, path, fp, written)
        rec = stored(path, fp, legacy, progress, parse, legacy_diff)
        if mode == "check" and Path(path).is_file():
            _note(state, path, rec is not None)
        return rec

    def sound_(path, fp, legacy=None, parse=None, legacy_diff=None):
        if mode == "write":
            _migrate(state, path, fp, written)
        rec, why = sound(path, fp, legacy, parse, legacy_diff)
        if mode == "check" and Path(path).is_file():
            _note(state, path, rec is not None)
        return rec, why

    def sound_reference_(problem, out, obj, fp, opts):
        path = reference.reference_path(out, obj)
        if mode == "write":
            _migrate(state, path, fp, written)
        rec, why = sound_reference(problem, out, obj, fp, opts)
        if mode == "check" and Path(path).is_file():
            _note(state, path, rec is not None)
        return rec, why

    reuse.stored, view.sound, reference.sound_reference = stored_, sound_, sound_reference_


def main(argv):
    state_file = Path(argv.pop(0)[len("--state="):])
    mode = argv.pop(0)
    state = json.loads(state_file.read_text()) if state_file.is_file() else {}
    if mode == "report":
        for path, entry in sorted(state.items()):
            if not entry["accepted"]:
                print(f"not accepted today, left as it is: {path} ({'legacy' if entry['legacy'] else 'fingerprinted'})")
        return 0
    written: dict = {}
    wrap(mode, state, written)
    from compare.cli import main as compare_main
    rc = compare_main(argv)
    state_file.write_text(json.dumps(state, indent=1, sort_keys=True))
    for path, what in sorted(written.items()):
        print(f"migrated: {path}: fingerprint {what}")
    print(f"{mode}: {len(written)} records migrated, exit {rc}")
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
