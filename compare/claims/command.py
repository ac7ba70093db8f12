"""`python -m compare claims [--results DIR] [--out DIR]`: every claim of the paper's Sections III-V beside
ours, written to `<out>/claims.md` and `<out>/claims.json` from the stored results alone (nothing solved)."""
from __future__ import annotations

from pathlib import Path

from compare.claims import section3, section4, section5
from compare.claims.sources import Store
from compare.claims.table import counts, markdown
from compare.store.provenance import write_json, write_text

COMMAND = "claims"
HELP = "every claim of the paper's Sections III-V beside ours, with a verdict and its source file (no solving)"
SECTIONS = (("Sec. III", section3.rows), ("Sec. IV", section4.rows), ("Sec. V", section5.rows))


def add_arguments(ap, csv) -> None:
    ap.add_argument("--results", type=Path, default=Path("results"), help="the stored results to read")
    ap.add_argument("--out", type=Path, default=None, help="folder for claims.md and claims.json (default: --results)")


def build(results: Path) -> list:
    """The claim rows, section by section. A stored result of another shape than its command writes is a
    one-line error naming the section (its command writes it again), never a traceback."""
    st = Store(results)
    rows = []
    for name, fn in SECTIONS:
        try:
            rows += fn(st)
        except (KeyError, TypeError, IndexError, AttributeError) as exc:
            raise SystemExit(f"claims: a stored result read for {name} lacks or mistypes {exc!s:.120}; regenerate "
                             "it with its command (results/claims.md names each file's)") from None
    return rows


def run(args, problem) -> int:
    if not args.results.is_dir():
        raise SystemExit(f"claims: no results folder {args.results}")
    rows = build(args.results)
    out = args.out or args.results
    command = "python -m compare claims" + (f" --results {args.results}" if args.results != Path("results") else "")
    write_json(out / "claims.json", {"command": command, "counts": counts(rows), "claims": rows})
    write_text(out / "claims.md", markdown(rows, command))
    c = counts(rows)
    print(f"{len(rows)} claims: {c['holds']} hold, {c['differs']} differ, {c['not measured']} not measured")
    print(f"wrote {out / 'claims.md'}, {out / 'claims.json'}")
    return 0
