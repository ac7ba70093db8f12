"""The one-off migration of the committed results store on 2026-12-20, kept as the record of what was done.

The SCvx recipes were pruned (the augmented model and its five options removed; first-order SCvx named
`scvx-fo`, the default `scvx`, the default with Anderson `scvx-aa` everywhere). Every stored record whose
fingerprint hashes SCvx options was checked, before the change, to hash exactly the options it records
(274 of 274). The removed options were read by the augmented model alone, so for every other record they
changed no arithmetic; this rewrite drops them from the recorded options and puts the options part's new
hash in the fingerprint (the old one kept under `migrated_from`). The scp variants records are renamed to
their recipe's name (file and `variant`, the scheme part's hash checked and renewed alike); the records
of the recipes that were removed are deleted (their numbers stay in git history and in
docs/notes/2026-12-20-lab-notebook.md).

Run from the project's root: python docs/notes/2026-12-20-store-migration.py
"""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path.cwd()))
from compare.store import provenance  # noqa: E402

REMOVED = ("active_tol", "aug_increase", "aug_sigma_max", "aug_rho_grow", "aug_model")
RENAMED = {"scvx": "scvx-fo", "ptr": "ptr", "default": "scvx", "default-aa": "scvx-aa"}
DELETED = ("second-order", "augmented", "scvx-aa", "second-order-aa", "scvx-polish", "second-order-aa-polish",
           "second-order-aa-polish-cs")
OLD_SCVX = ("scvx", "ptr", "second-order", "augmented")


def _is_old_scvx(o):
    return isinstance(o, dict) and o.get("algorithm") in OLD_SCVX and "eta0" in o


def _drop(o):
    """The recorded options without the removed keys (an SCvx dict, or one level down: the pipeline's)."""
    if _is_old_scvx(o):
        return {k: v for k, v in o.items() if k not in REMOVED}
    if isinstance(o, dict):
        return {k: (_drop(v) if _is_old_scvx(v) else v) for k, v in o.items()}
    return o


def main(root=Path("results")):
    variants = root / "scvx" / "variants" / "cases"
    # idempotent: a store whose variants records are named already (no `default_*` file) is not touched again
    fresh = any(variants.glob("default_*.json"))
    for f in sorted(variants.glob("*.json")) if fresh else ():
        if f.name.split("_")[0] in DELETED:
            f.unlink()
    migrated, out = 0, []  # (source, target, record): written once all are read (renames may cross)
    files = sorted({*root.glob("**/cases/**/*.json"), *root.glob("analysis/projection/**/*.json")})
    for f in files:
        rec = json.loads(f.read_text())
        fp = rec.get("fingerprint")
        if not fp or (f.parent == variants and not fresh):
            continue
        holder = rec["solution"] if isinstance(rec.get("solution"), dict) and isinstance(rec["solution"].get("options"), dict) else rec
        o = holder.get("options")
        if not isinstance(o, dict) or '"eta0"' not in json.dumps(o):
            continue
        new = _drop(o)
        if new == o and f.parent != variants:
            continue
        old_hash = fp["parts"]["options"]
        fp.setdefault("migrated_from", {})["options"] = old_hash
        holder["options"] = new
        if "solver_options" in rec:
            rec["solver_options"] = _drop(rec["solver_options"])
        fp["parts"]["options"] = provenance.fingerprint(options=new)["parts"]["options"]
        if f.parent == variants:
            scheme = {k: rec[k] for k in ("variant", "method", "objective", "max_iter")}
            assert provenance.fingerprint(scheme=scheme)["parts"]["scheme"] == fp["parts"]["scheme"], f
            rec["variant"] = RENAMED[rec["variant"]]
            fp["migrated_from"]["scheme"] = fp["parts"]["scheme"]
            fp["parts"]["scheme"] = provenance.fingerprint(scheme={**scheme, "variant": rec["variant"]})["parts"]["scheme"]
            target = f.with_name(f"{rec['variant']}_{rec['method']}_{rec['objective']}.json")
        else:
            target = f
        out.append((f, target, rec))
        migrated += 1
    for f, target, _ in out:
        if target != f:
            f.unlink()
    for _, target, rec in out:
        provenance.write_json(target, rec)
    print(f"migrated {migrated} records")


if __name__ == "__main__":
    main()
