"""The study pipeline end to end on a reduced case: references, a resumable study, reports, the CLI."""
import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from compare import report
from compare.judge import validate
from compare.cli import main
from compare.sweeps.study import case_path, run_study
from ocp.solution import Solution


@pytest.fixture(scope="module")
def study(tmp_path_factory, problem, small_options, min_fuel_refs):
    """The reference (solved once a test run, conftest.py) copied into a fresh results folder, and a serial
    study of rk4 and trapezoidal there."""
    out = tmp_path_factory.mktemp("results")
    shutil.copytree(min_fuel_refs[0] / "reference", out / "reference")
    refs = min_fuel_refs[1]
    vcfg = validate.load_validation()
    lines = []
    records = run_study(problem, "ipopt", ["rk4", "trapezoidal"], ["min-fuel"], out, refs, vcfg,
                        options=small_options, progress=lines.append)
    return out, refs, vcfg, records, lines


def test_reference_is_found_by_both_methods_and_stored(study):
    out, refs, *_ = study
    ref = refs["min-fuel"]
    assert ref["agreed"], ref["agreement"]
    assert ref["agreement"]["objective_rgap"] < 1e-4 and ref["agreement"]["state_distance"] < 1e-3
    stored = json.loads((out / "reference" / "min-fuel.json").read_text())
    assert stored["m_final"] == ref["m_final"] and set(stored["found_by"]) == {"gl3", "dop853"}


def test_cases_are_judged_and_written(study):
    out, refs, vcfg, records, _ = study
    by = {r["method"]: r for r in records}
    for m in ("rk4", "trapezoidal"):
        assert case_path(out, "ipopt", m, "min-fuel").is_file()
        r = by[m]
        for key in ("status", "optim", "ol", "eps_ol", "objective_gap", "basin_objective_gap", "solution",
                    "versions", "problem", "validation_config"):
            assert key in r, key
    # rk4 (4th order) reaches the best-known minimizer and survives replay; the 2nd-order trapezoidal
    # answer misses the landing site in open loop by far more
    assert by["rk4"]["ol"] and by["rk4"]["eps_ol"] < 1e-3
    assert by["trapezoidal"]["eps_ol"] > 10 * by["rk4"]["eps_ol"]
    assert by["rk4"]["optim"] is True


def test_rerun_reuses_finished_cases(study, problem, small_options):
    out, refs, vcfg, records, _ = study
    lines = []
    again = run_study(problem, "ipopt", ["rk4"], ["min-fuel"], out, refs, vcfg, options=small_options,
                      progress=lines.append)
    assert "reused" in lines[0]
    assert again[0]["m_final"] == [r for r in records if r["method"] == "rk4"][0]["m_final"]


def test_reports_and_paper_comparison(study, problem):
    out, refs, vcfg, records, _ = study
    rows = report.table1(records, problem)
    assert [r["id"] for r in rows] == ["trapezoidal", "rk4"]  # Table I order
    assert rows[1]["vars"] == 253 and rows[1]["min_fuel"]["ol"] is True
    md = report.table1_markdown(rows, "ipopt", refs)
    assert "| 2 | RK4 | 253 |" in md
    cmp_md, summary = report.paper_comparison(rows)
    assert summary["cells"] == 4 and "Ours / paper" in cmp_md


def test_mirror_images_compare_equal(study):
    *_, records, _ = study
    sol = Solution.from_dict([r for r in records if r["method"] == "rk4"][0]["solution"])
    Xm, Um, flipped = validate.canonical(sol.X, sol.U)
    Xmm, Umm, _ = validate.canonical(Xm * validate._MIRROR_X, Um * validate._MIRROR_U)
    assert validate.state_distance(sol.X, sol.U, Xm * validate._MIRROR_X, Um * validate._MIRROR_U) == 0.0
    assert np.array_equal(Xmm, Xm)


def test_methods_command_json(capsys):
    assert main(["methods", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    by = {r["id"]: r for r in rows}
    assert len(rows) == 14
    for r in rows:
        for key in ("id", "name", "type", "order", "stages", "symplectic", "a_stable", "vars", "nnz"):
            assert key in r
    paper_vars = {"trbdf2": 449, "gl2": 645, "lobatto3a": 841, "gl3": 841}
    for mid, r in by.items():
        assert r["vars"] == paper_vars.get(mid, 253), mid
    assert [m for m, r in by.items() if r["symplectic"]] == ["gl1", "gl2", "gl3"]
    assert by["bdf4"]["type"] == "multistep" and not by["bdf4"]["a_stable"]


def test_bad_cli_arguments_fail_clearly(capsys):
    with pytest.raises(SystemExit):
        main(["--solver", "ipopt", "--methods", "rk5"])
    assert "unknown method rk5" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["ipopt", "scvx"])
def test_full_study(tmp_path, solver):
    """The whole Table I study for one family, as the README's main command runs it."""
    subprocess.run([sys.executable, "-m", "compare", "--solver", solver, "--out", str(tmp_path)], check=True,
                   timeout=5400)
    table = json.loads((tmp_path / solver / "table1.json").read_text())
    committed = json.loads((Path(__file__).parent.parent / "results" / solver / "table1.json").read_text())
    assert [r["id"] for r in table["rows"]] == [r["id"] for r in committed["rows"]] and len(table["rows"]) == 14
    keys = {"min_fuel": ("optim", "ol"), "max_fuel": ("optim", "ol", "ref_ol")}
    for row, ref in zip(table["rows"], committed["rows"]):
        for obj, marks in keys.items():
            assert row[obj]["status"] == ref[obj]["status"], (row["id"], obj)
            assert {k: row[obj][k] for k in marks} == {k: ref[obj][k] for k in marks}, (row["id"], obj)


def test_rejudge_applies_new_tolerances_without_solving(study):
    *_, vcfg, records, _ = study
    rec = [r for r in records if r["method"] == "rk4"][0]
    strict = dict(vcfg, optim_same_state_tol=0.0, optim_same_objective_rtol=0.0, ol_tol=1e-12)
    judged = validate.rejudge(rec, strict)
    assert judged["optim"] is (rec["answer_vs_basin_distance"] == 0.0 and rec["answer_vs_basin_gap"] == 0.0)
    assert judged["ol"] is False and rec["ol"] is True
    assert validate.rejudge(judged, vcfg)["optim"] == rec["optim"]


def test_bench_times_both_families_side_by_side(problem):
    from compare.sweeps.bench import bench

    p8 = dataclasses.replace(problem, nodes=8)
    rows = bench(p8, ["ipopt", "scvx"], ["rk4"], repeats=2)
    assert [(r["method"], r["solver"]) for r in rows] == [("rk4", "ipopt"), ("rk4", "scvx")]
    for r in rows:
        assert r["status"] in ("Solve_Succeeded", "converged") and r["success"]
        assert r["min_s"] <= r["median_s"] <= r["max_s"] and r["repeats"] == 2
        assert 0.0 < r["eval_share"] < 1.0 and 0.0 < r["other_share"] < 1.0
        assert r["eval_share"] + r["other_share"] <= 1.0 + 1e-9
    assert abs(rows[0]["m_final"] - rows[1]["m_final"]) < 1e-3


def test_tables_cover_every_case_in_the_folder(study, problem):
    from compare.cli import _all_cases

    out, refs, vcfg, records, _ = study
    rk4 = [r for r in records if r["method"] == "rk4"]
    # a `--methods rk4` run's table still shows the trapezoidal case another run left there
    both = _all_cases(out, "ipopt", rk4)
    assert sorted(r["method"] for r in both) == ["rk4", "trapezoidal"]
    assert both[0] is rk4[0]
    rows = report.table1(both, problem)
    assert [r["id"] for r in rows] == ["trapezoidal", "rk4"]


def test_starts_at_best_counts_each_solvers_starts_in_the_rows_best_basin():
    """Two solvers' multi-starts on one case: the row's best objective is the lowest converged start of
    either; a start counts when it is within rtol of it, an unconverged one never (however low)."""
    from compare.report import starts_at_best

    def rec(*starts):
        return {"solution": {"stats": {"starts": [{"status": st, "objective": ob} for st, ob in starts]}}}
    a = rec(("converged", -1.61978), ("converged", -1.61954), ("converged", -1.6197800001))
    b = rec(("converged", -1.61967), ("max_iterations", -1.7), ("Solve_Succeeded", -1.61978))
    assert starts_at_best([a, b, None], 1e-6) == [(2, 3), (1, 3), None]
    assert starts_at_best([rec(("max_iterations", -1.0))], 1e-6) == [None]
