"""`python -m compare claims`: every row regenerated from the stored results, its numbers those of the JSON
it names; a missing result is 'not measured' with the command that writes it; bad input is one line."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from compare.claims import command, table
from compare.claims.sources import WRITES

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"


@pytest.fixture(scope="module")
def rows():
    return {r["id"]: r for r in command.build(RESULTS)}


def test_every_row_has_a_verdict_and_a_stored_source(rows):
    for r in rows.values():
        assert r["verdict"] in table.VERDICTS
        assert r["source"] and all(s.startswith("results/") for s in r["source"]), r["id"]
        if r["verdict"] == table.NOT_MEASURED:
            assert "`python -m compare" in r["reason"] or "no command" in r["reason"], r["id"]
        else:
            assert all((ROOT / s).is_file() for s in r["source"]), r["id"]


def test_the_issue_minimum_claims_are_there(rows):
    for cid in ("table1-max-fuel-ipopt", "fig1-max-fuel-p2", "fig1-min-fuel-p4", "fig1-p2-shortfall",
                "surrogate-thrust", "drift-rk6", "proj-lobatto-optim", "proj-2.6x", "proj-lobatto-m", "proj-rk4-optim",
                "table1-nnz", "table1-nnz-paper-form", "divert-rk5-blowup", "divert-gl2-similar", "divert-footprint",
                "divert-gl2-2x", "stiffness", "conclusion-gl2"):
        assert cid in rows, cid


def test_the_fig1_row_is_the_adversarial_json(rows):
    adv = json.loads((RESULTS / "adversarial" / "adversarial.json").read_text())
    for p in (2, 3, 4):
        r = rows[f"fig1-max-fuel-p{p}"]
        assert r["values"]["ours_pct"] == adv[f"p{p}"]["max_fuel_pct"]
        assert f"{adv[f'p{p}']['max_fuel_pct']:.1f} %" in r["ours"]


def test_the_table1_headline_is_the_ipopt_json(rows):
    t1 = json.loads((RESULTS / "ipopt" / "table1.json").read_text())
    passing = [row["id"] for row in t1["rows"] if row["max_fuel"]["optim"] and row["max_fuel"]["ol"]]
    r = rows["table1-max-fuel-ipopt"]
    assert r["values"]["passing"] == passing
    assert r["ours"].startswith(f"{len(passing)}/{len(t1['rows'])}")
    assert r["verdict"] == (table.HOLDS if passing == ["rk6", "gl2", "gl3"] else table.DIFFERS)


def test_a_missing_result_is_not_measured_with_its_command(tmp_path, rows):
    shutil.copytree(RESULTS / "ipopt", tmp_path / "ipopt", ignore=shutil.ignore_patterns("cases"))
    got = {r["id"]: r for r in command.build(tmp_path)}
    assert got["fig1"]["verdict"] == table.NOT_MEASURED and WRITES["adversarial/adversarial.json"] in got["fig1"]["reason"]
    assert got["table1-max-fuel-ipopt"]["values"] == rows["table1-max-fuel-ipopt"]["values"]
    assert not any("/" in s and not s.startswith(tmp_path.name) for r in got.values() for s in r["source"])


def test_a_bad_stored_result_is_one_line(tmp_path):
    (tmp_path / "adversarial").mkdir()
    (tmp_path / "adversarial" / "adversarial.json").write_text("{not json")
    out = subprocess.run([sys.executable, "-m", "compare", "claims", "--results", str(tmp_path)], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert "adversarial.json" in out.stderr and "python -m compare adversarial" in out.stderr
    (tmp_path / "adversarial" / "adversarial.json").write_text('{"p2": 1}')
    out = subprocess.run([sys.executable, "-m", "compare", "claims", "--results", str(tmp_path)], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode != 0 and "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_the_committed_claims_are_what_the_command_writes(tmp_path):
    """results/claims.md is regenerated, not edited: writing it again from the same results changes nothing."""
    rows = command.build(RESULTS)
    assert (RESULTS / "claims.md").read_text() == table.markdown(rows, "python -m compare claims")
