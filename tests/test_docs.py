"""The front door and the docs say what the code and configs make true (so they cannot drift again)."""
from __future__ import annotations

import importlib
import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_readme_is_short_and_lists_every_subcommand():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    from compare.cli import PLUGINS

    listed = set(re.findall(r"`python -m compare (\w[\w-]*)", text))
    commands = {importlib.import_module(m).COMMAND for m in PLUGINS} | {"methods", "reference"}
    assert commands <= listed, commands - listed


def test_every_link_of_the_readme_and_the_docs_points_at_a_file():
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", page.read_text()):
            if target.startswith("http"):
                continue
            assert (page.parent / target).exists(), f"{page.name}: {target}"


def test_the_optimality_tolerances_named_in_the_docs_are_the_study_configs():
    validation = tomllib.loads((ROOT / "configs" / "study.toml").read_text())["validation"]
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text[text.index("## Judging optimality"):]
    named = set(re.findall(r"`([a-z_]+_(?:tol|rtol|atol))`", section))
    assert named and named <= set(validation), named - set(validation)
