"""The stored results the claims read, each loaded once and named as `results/...` (never a machine path).

A file that is not there is None: its claims say "not measured" and name the command that writes it. A
file that is there but cannot be read is a one-line error naming it and that command.
"""
from __future__ import annotations

from pathlib import Path

from compare.store.read import BadFile, load_json

# Which command writes each stored result a claim reads (relative to the results folder).
WRITES = {
    "ipopt/table1.json": "python -m compare --solver ipopt",
    "scvx/table1.json": "python -m compare --solver scvx",
    "pipeline/table1.json": "python -m compare --solver pipeline",
    "fatrop/table1.json": "python -m compare --solver fatrop",
    "reference/max-fuel.json": "python -m compare reference",
    "reference/min-fuel.json": "python -m compare reference",
    "analysis/analysis.json": "python -m compare analyze",
    "adversarial/adversarial.json": "python -m compare adversarial",
    "divert/divert.json": "python -m compare divert",
    "mesh/mesh.json": "python -m compare mesh",
    "dispersion/dispersion.json": "python -m compare dispersion",
}


class Store:
    def __init__(self, results: Path):
        self.results = Path(results)
        self._cache: dict = {}

    def name(self, rel: str) -> str:
        """How a row names the file: the results folder's own name and the path inside it."""
        return f"{self.results.name}/{rel}"

    def command(self, rel: str) -> str | None:
        return WRITES.get(rel)

    def get(self, rel: str):
        """The stored JSON value of `rel`, or None when the file does not exist."""
        if rel not in self._cache:
            path = self.results / rel
            if not path.exists() and not path.is_symlink():
                self._cache[rel] = None
            else:
                try:
                    self._cache[rel] = load_json(path)
                except BadFile as exc:
                    how = f"; `{WRITES[rel]}` writes it again" if rel in WRITES else ""
                    raise SystemExit(f"claims: {self.name(rel)}: {exc}{how}") from None
        return self._cache[rel]

    def rows_by_method(self, rel: str) -> dict | None:
        """A Table I summary's rows by scheme id, or None when it is missing."""
        data = self.get(rel)
        if data is None:
            return None
        try:
            return {r["method"] if "method" in r else r["id"]: r for r in data["rows"]}
        except (TypeError, KeyError):
            raise SystemExit(f"claims: {self.name(rel)}: not a Table I summary (a JSON object with 'rows', each "
                             f"with its scheme 'id'); `{WRITES.get(rel, 'its command')}` writes it again") from None
