"""The onboard export (compare/export/): a real reduced case (rk4 min-fuel on 5 nodes) exported, built and
run once a session, its answer equal to the Python variant it mirrors; the run-time inputs; the index maps
held against the Python subproblem; and the errors a user meets, each one line with exit 2.

The generated parts are cached by what shapes them (the QOCOGEN solver by its pattern, the built program
by its files), so only a session on a fresh cache pays their build (about half a minute)."""
import dataclasses
import json

import numpy as np
import pytest

from compare.export import build as builder
from compare.export import check as checker
from compare.export.command import export_case
from compare.export.plan import ExportError, check_assembly, export_options, make_plan
from ocp import load_problem
from ocp.transcription import Transcription
from scvx.build import subproblem_for

NODES = 5  # the fewest on which PTR converges on rk4 from the default guess (3 and 4 end at the cap)


@pytest.fixture(scope="session")
def small_problem():
    return dataclasses.replace(load_problem(), nodes=NODES)


@pytest.fixture(scope="session")
def exported(tmp_path_factory, small_problem):
    """rk4 min-fuel on 5 nodes exported, built and checked once (the record `export_case` returns)."""
    out = tmp_path_factory.mktemp("export") / "rk4"
    return export_case(small_problem, "rk4", "min-fuel", out, check=True, repeats=2, say=lambda *_: None)


def test_the_c_program_gives_the_python_answer(exported):
    cmp = exported["comparison"]
    assert exported["c"]["status"] == "converged" == cmp["status_python"]
    assert cmp["m_final_rel_diff"] <= 1e-8
    assert max(cmp["nodes_max_diff"], cmp["controls_max_diff"], cmp["t_final_diff"]) <= 1e-6
    assert cmp["same"]
    assert np.isfinite(exported["open_loop"]["eps_ol"])


def test_the_program_prints_its_answer_and_phases(exported):
    c = exported["c"]
    assert len(c["nodes"]) == NODES and len(c["controls"]) == NODES - 1
    for phase in ("total_s", "derivatives_s", "conic_s", "rest_s"):
        assert len(c["times"][phase]["all"]) == 2 and c["times"][phase]["min"] >= 0
    assert c["times"]["conic_s"]["min"] <= c["times"]["total_s"]["min"]


def test_the_project_is_self_contained(exported):
    project = exported["manifest"]
    root = exported["project"]
    from pathlib import Path

    files = {p.relative_to(root).as_posix() for p in Path(root).rglob("*") if p.is_file()}
    for f in ("CMakeLists.txt", "export.json", "src/ptr.c", "src/main.c", "src/ptr_data.c", "src/derivatives.c",
              "qoco/ldl.c", "qoco/workspace.h"):
        assert f in files
    assert not any(f.endswith(".py") for f in files)
    assert project["variant"] == "ptr" and project["conic_solver"] == "qoco-custom"
    assert json.loads((Path(root) / "export.json").read_text())["nodes"] == NODES


def test_guess_final_time_and_initial_state_are_run_time_inputs(exported, small_problem):
    """The same program from another t_f guess and another initial state: Python's answer from the same."""
    program = exported["build"]["program"]
    other = checker.run_program(program, repeats=1, tf=6.0)
    t = Transcription(small_problem, "rk4", objective="min-fuel")
    cmp = checker.compare_answers(other, checker.python_answer(t, export_options(s_guess=6.0)))
    assert cmp["same"], cmp
    x0 = np.array(small_problem.x_init)
    x0[1:4] += [0.2, -0.1, 0.1]
    moved = checker.run_program(program, repeats=1, x0=x0)
    assert np.allclose(moved["nodes"][0], x0, rtol=0, atol=0)
    t2 = Transcription(dataclasses.replace(small_problem, x_init=tuple(x0)), "rk4", objective="min-fuel")
    cmp = checker.compare_answers(moved, checker.python_answer(t2))
    assert cmp["same"], cmp


def test_the_index_maps_are_held_against_the_python_subproblem(small_problem):
    t = Transcription(small_problem, "rk4", objective="min-fuel")
    plan = make_plan(t)  # checks itself; a wrong map must not pass that check
    L, sub, _ = subproblem_for(t, export_options())
    plan.arrays["jac_eq"] = plan.arrays["jac_eq"][::-1].copy()
    with pytest.raises(ExportError, match="index maps give Aeq"):
        check_assembly(plan, L, sub)


@pytest.mark.parametrize("argv, says", [
    (["--method", "rk5x"], "--method 'rk5x' is not a scheme; allowed: bdf4, bdf6, trapezoidal"),
    (["--method", "rk4,gl9"], "--method 'gl9' is not a scheme; allowed: "),
    (["--objective", "j_r-p2"], "--objective 'j_r-p2': not exported (nonlinear"),
    (["--objective", "min-fuels"], "--objective 'min-fuels': unknown; allowed: min-fuel, max-fuel"),
    (["--objective", "feasibility"], "--objective 'feasibility': not exported"),
    (["--nodes", "2"], "--nodes 2: must be an integer in [3, 200]"),
])
def test_what_the_export_does_not_take_is_a_one_line_error(run_cli, tmp_path, argv, says):
    rc, out, err = run_cli(["export", "--out", tmp_path / "p", *argv])
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and says in err
    assert not (tmp_path / "p").exists()


def test_a_missing_compiler_is_a_one_line_error(run_cli, tmp_path, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    rc, out, err = run_cli(["export", "--nodes", str(NODES), "--out", tmp_path / "p", "--check"])
    assert rc == 2
    assert err.count("\n") == 1 and "no C compiler" in err


def test_a_build_failure_is_a_one_line_error(exported, tmp_path):
    import shutil

    project = tmp_path / "broken"
    shutil.copytree(exported["project"], project, ignore=shutil.ignore_patterns("ptr_guidance"))
    main = project / "src" / "main.c"
    main.write_text(main.read_text() + "\nthis is not C;\n")
    with pytest.raises(ExportError, match=r"^make \(build\) failed \(exit \d+\): .*error") as exc:
        builder.build(project, root=tmp_path / "cache")
    assert "\n" not in str(exc.value)
    assert not any((tmp_path / "cache" / builder.KIND).glob("*/key.json"))  # nothing half-built is kept


def test_the_table_is_written_by_the_command(run_cli, exported, tmp_path):
    """--table: the checked case's C times beside the same variant in Python, the Python default and Ipopt."""
    rc, out, err = run_cli(["export", "--nodes", NODES, "--out", tmp_path / "p", "--repeats", 2,
                            "--table", tmp_path / "results"])
    assert rc == 0, err
    data = json.loads((tmp_path / "results" / "export.json").read_text())
    (row,) = data["rows"]
    assert row["check"]["same"] and set(row["python"]) == {"ptr", "scvx", "ipopt"}
    assert row["c"]["total_s"]["median"] > 0 and row["speedup_vs_c_median"]["ipopt"] > 0
    md = (tmp_path / "results" / "export.md").read_text()
    assert f"--nodes {NODES}" in md.splitlines()[2] and "| rk4 | min-fuel | 5 |" in md
    # a second run's case joins the table; the first one's row stays, with its command
    rc, out, err = run_cli(["export", "--nodes", NODES, "--objective", "max-fuel", "--out", tmp_path / "q",
                            "--repeats", 1, "--table", tmp_path / "results"])
    rows = json.loads((tmp_path / "results" / "export.json").read_text())["rows"]
    assert [(r["objective"], r["command"].count("max-fuel")) for r in rows] == [("min-fuel", 0), ("max-fuel", 1)]


@pytest.mark.slow  # each its own pattern: QOCOGEN takes minutes on gl2's, and each build about one more
@pytest.mark.parametrize("method, nodes, stages", [("gl2", 5, 2), ("bdf4", 6, 0)])
def test_lifted_and_multistep_schemes_export_too(tmp_path, method, nodes, stages):
    problem = dataclasses.replace(load_problem(), nodes=nodes)
    rec = export_case(problem, method, "min-fuel", tmp_path / method, check=True, repeats=1, say=lambda *_: None)
    assert rec["manifest"]["sizes"]["n_stages"] == stages
    assert rec["c"]["status"] == "converged" and rec["comparison"]["same"], rec["comparison"]
