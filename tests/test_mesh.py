"""The mesh study end to end on a reduced mesh (two small N, two schemes, max-fuel, one start, serial): files written,
marks present, every stored case reused by a rerun that leaves every file as it was, the references' disagreement
said once, bad node lists refused with one line."""
import contextlib
import io
import json

import pytest

from compare import cli
from compare.sweeps import mesh, study
from compare.judge import reference
from test_fuzz import ROOT, _configs

MESH_TOML = """
[mesh]
nodes = [5, 7]
solver = "ipopt"
methods = ["rk4", "bdf6"]
objectives = ["max-fuel"]

[multistart]
s = [7.0]
lateral_thrust = [0.3]

[timing]
repeats = 1
workers = 0
"""


# Each N's max-fuel reference from gl3 and gl2 instead of gl3 and dop853: the two disagree on 5 and 7 nodes
# either way (what is tested is the study's files and marks, not the references), and this pair costs a
# quarter of the time
REFERENCE = [("study.toml", "reference", "methods", '["gl3", "gl2"]'), ("study.toml", "reference", "primary", '"gl3"')]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("mesh")
    configs = _configs(root / "configs", REFERENCE)
    (configs / "mesh.toml").write_text(MESH_TOML)
    out = root / "out"
    argv = ["--configs", str(configs), "mesh", "--workers", "0", "--out", str(out)]
    said = io.StringIO()
    with contextlib.redirect_stdout(said):
        assert cli.main(argv) == 0
    return argv, out, said.getvalue()


def test_files_and_marks(run):
    _, out, _ = run
    folder = out / "mesh"
    for name in ("mesh.md", "mesh.json", "mesh_min_nodes.png", "mesh_eps_ol.png", "mesh_warm_time.png"):
        assert (folder / name).is_file(), name
    data = json.loads((folder / "mesh.json").read_text())
    assert data["meta"]["nodes"] == [5, 7] and data["meta"]["solver"] == "ipopt"
    assert data["meta"]["multistart_starts"] == 1
    for key in ("versions", "problem", "validation"):
        assert key in data["meta"]
    rows = {(r["nodes"], r["method"]): r for r in data["rows"]}
    assert sorted(rows) == [(5, "bdf6"), (5, "rk4"), (7, "bdf6"), (7, "rk4")]
    # bdf6 on 5 nodes: its 4 intervals would all be rk6 start-up steps, so it is not transcribed there
    na = rows[(5, "bdf6")]
    assert na["not_applicable"] and na["max_fuel"]["ol"] is None and na["warm_solve_s"] == {}
    assert rows[(7, "bdf6")]["startup_steps"] == 5 and rows[(7, "bdf6")]["intervals"] == 6
    for key in [(5, "rk4"), (7, "rk4"), (7, "bdf6")]:
        r = rows[key]
        assert r["min_fuel"] is None  # not in this run's objectives
        assert set(r["max_fuel"]) >= {"status", "optim", "ol", "ref_ol", "eps_ol", "eps_ref_ol"}
        assert isinstance(r["max_fuel"]["ol"], bool) and isinstance(r["max_fuel"]["ref_ol"], bool)
        assert r["max_fuel"]["eps_ol"] > 0
        w = r["warm_solve_s"]["max-fuel"]
        assert w["repeats"] == 1 and w["min"] <= w["median"] <= w["max"] and w["iterations"] >= 0
        assert r["workers"] == 1
    for n in (5, 7):
        assert (folder / f"N{n}" / "reference" / "max-fuel.json").is_file()
        assert (folder / f"N{n}" / "ipopt" / "cases" / "rk4_max-fuel.json").is_file()
        assert (folder / f"N{n}" / "ipopt" / "warm" / "rk4_max-fuel.json").is_file()
    md = (folder / "mesh.md").read_text()
    assert "N = 5" in md and "Smallest N at which max-fuel OL passes" in md and "n/a" in md


def test_reference_disagreement_is_said_once_when_solved(run):
    """gl3 and gl2 disagree on both grids: one plain line each when the reference is solved, no WARNING."""
    _, _, said = run
    notes = [line for line in said.splitlines() if "disagree" in line]
    assert len(notes) == 2, notes
    assert all(line.startswith("note: the max-fuel reference methods gl3 and gl2 disagree: objective gap ")
               and "stored with agreed = false" in line for line in notes)
    assert "WARNING" not in said


def test_rerun_reuses_every_case(run, monkeypatch, capsys):
    """Nothing solved: mesh.json and mesh.md keep their bytes (the run facts of the run that solved the
    cases), and the references' known disagreement is not said again."""
    argv, out, _ = run
    files = sorted((out / "mesh").glob("mesh.*"))
    before = {f: f.read_bytes() for f in files}

    def never(*a, **k):
        pytest.fail("a stored case was solved again")

    monkeypatch.setattr(reference, "reference_solve", never)
    monkeypatch.setattr(study, "study_case", never)
    monkeypatch.setattr(mesh, "warm_case", never)
    capsys.readouterr()
    assert cli.main([*argv, "--workers", "1"]) == 0  # another executor: a run fact, kept
    assert {f: f.read_bytes() for f in files} == before
    assert "disagree" not in capsys.readouterr().out


@pytest.mark.parametrize("nodes, match", [("2,7", r"'--nodes\[0\]' = 2 must be an integer in \[3, 200\]"),
                                          ("7,5", "'--nodes' must be strictly increasing"),
                                          ("201", r"'--nodes\[0\]' = 201 must be an integer in \[3, 200\]")])
def test_bad_node_list_is_one_line(nodes, match, capsys, tmp_path):
    assert cli.main(["mesh", "--nodes", nodes, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    import re

    assert re.search(match, err)


def test_bad_config_is_one_line(tmp_path, capsys):
    (tmp_path / "mesh.toml").write_text(MESH_TOML.replace("nodes = [5, 7]", "nodes = [6, 500]"))
    assert cli.main(["--configs", str(tmp_path), "mesh", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "mesh.toml" in err and "'mesh.nodes[1]' = 500" in err and "[3, 200]" in err
    (tmp_path / "mesh.toml").write_text(MESH_TOML + "\n[extra]\nx = 1\n")
    assert cli.main(["--configs", str(tmp_path), "mesh", "--out", str(tmp_path / "out")]) == 2
    assert "unknown config key 'extra" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_the_summary_covers_every_case_stored_not_the_runs_subset(tmp_path):
    """mesh.json is a view of the store (compare.store.view): from the committed N = 8 folder and a run that
    reached one case, the rows of every scheme and objective stored there with their timings, as committed."""
    import shutil

    from ocp import load_problem
    from compare.judge.validate import load_validation

    root = tmp_path / "mesh"
    shutil.copytree(ROOT / "results" / "mesh" / "N8", root / "N8")
    p, cfg = load_problem(), mesh.load_config()
    run = {**cfg, "nodes": [8], "methods": ["gl3"], "objectives": ["max-fuel"]}
    opts, ref_opts = mesh.options_for(cfg["solver"], cfg), mesh.options_for(reference.reference_config()["solver"], cfg)
    records, timings, refs = {}, {}, {}
    shown = mesh.stored_view(p, run, cfg["solver"], opts, ref_opts, load_validation(), root, records, timings,
                             refs, print)
    assert (shown["nodes"], shown["methods"], shown["objectives"]) == ([8], cfg["methods"], cfg["objectives"])
    assert len(records) == 28 and set(refs[8]) == {"min-fuel", "max-fuel"}
    committed = json.loads((ROOT / "results" / "mesh" / "mesh.json").read_text())["rows"]
    assert mesh.build_rows(shown, cfg["solver"], records, timings, p) == [r for r in committed if r["nodes"] == 8]
