"""Hostile input: every bad config value, argument, stored file and API call is refused with one line that
names the key (exit 2, no traceback), before any solve; failed, stale and corrupt results are never reused;
a Ctrl-C stops the study at once (exit 130) without storing the interrupted case.

The CLI runs in process (`compare.cli.main`) against temporary copies of the configs (`--configs DIR`).
The table cases must fail before any solve: the study's solve entry points are replaced by a function that
fails the test if it is reached.
"""
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

import compare.cli as cli
from compare.store import provenance
from ocp.config import CONFIG_DIR

ROOT = Path(__file__).resolve().parent.parent


def _patch(path: Path, section: str, key: str, value: str | None) -> None:
    """Set `key = value` (TOML text) in [section] of a TOML file; None deletes the key; a missing key or
    section is added."""
    lines = path.read_text().splitlines()
    start = next((i for i, l in enumerate(lines) if re.match(rf"^\[{re.escape(section)}\]", l)), None)
    if start is None:
        lines += ["", f"[{section}]", f"{key} = {value}"]
    else:
        end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("[")), len(lines))
        hit = next((i for i in range(start + 1, end) if re.match(rf"^{re.escape(key)}\s*=", lines[i])), None)
        if hit is not None:  # a multi-line array continues until its brackets balance
            depth, last = 0, hit
            for last in range(hit, end):
                code = lines[last].split("#")[0]
                depth += code.count("[") - code.count("]")
                if depth <= 0:
                    break
            del lines[hit + 1:last + 1]
        if value is None:
            assert hit is not None, (section, key)
            del lines[hit]
        elif hit is None:
            lines.insert(start + 1, f"{key} = {value}")
        else:
            lines[hit] = f"{key} = {value}"
    path.write_text("\n".join(lines) + "\n")


def _configs(folder: Path, edits=()) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for f in CONFIG_DIR.glob("*.toml"):
        shutil.copy(f, folder / f.name)
    for name, section, key, value in edits:
        _patch(folder / name, section, key, value)
    return folder


def _run(argv, capsys):
    try:
        rc = cli.main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own usage errors
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture
def no_solve(monkeypatch):
    def reached(*a, **k):
        raise AssertionError("a solve was reached: the bad input was not refused up front")
    monkeypatch.setattr(cli, "ensure_references", reached)
    monkeypatch.setattr(cli, "run_study", reached)


# (file, section, key, TOML value or None to delete, text the message must contain)
CONFIG_CASES = [
    ("rocket.toml", "grid", "nodes", "2", "grid.nodes"),
    ("rocket.toml", "grid", "nodes", "201", "[3, 200]"),
    ("rocket.toml", "grid", "nodes", "500", "[3, 200]"),
    ("rocket.toml", "grid", "nodes", "15.5", "grid.nodes"),
    ("rocket.toml", "grid", "nodes", '"15"', "grid.nodes"),
    ("rocket.toml", "grid", "nodes", "true", "grid.nodes"),
    ("rocket.toml", "grid", "nodes", "nan", "grid.nodes"),
    ("rocket.toml", "grid", "nodes", None, "grid.nodes"),
    ("rocket.toml", "grid", "node", "15", "grid.nodes"),
    ("rocket.toml", "vehicle", "m_wet", "inf", "vehicle.m_wet"),
    ("rocket.toml", "vehicle", "m_dry", "3.0", "vehicle.m_dry"),
    ("rocket.toml", "vehicle", "J_B", "[1.0, 2.0]", "vehicle.J_B"),
    ("rocket.toml", "vehicle", "J_B", '"0.1"', "vehicle.J_B"),
    ("rocket.toml", "vehicle", "J_B", "[0.0, 0.1, 0.1]", "vehicle.J_B"),
    ("rocket.toml", "vehicle", "g_I", "[nan, 0.0, 0.0]", "vehicle.g_I[0]"),
    ("rocket.toml", "vehicle", "r_TB", "[true, 0.0, 0.0]", "vehicle.r_TB[0]"),
    ("rocket.toml", "aero", "rho", "-1.0", "aero.rho"),
    ("rocket.toml", "constraints", "T_min", "0.0", "constraints.T_min"),
    ("rocket.toml", "constraints", "T_max", "1.0", "constraints.T_max"),
    ("rocket.toml", "constraints", "gimbal_max_deg", "90.0", "constraints.gimbal_max_deg"),
    ("rocket.toml", "constraints", "glide_slope_deg", "-5.0", "constraints.glide_slope_deg"),
    ("rocket.toml", "constraints", "V_max", '"fast"', "constraints.V_max"),
    ("rocket.toml", "constraints", "V_mxa", "3.0", "constraints.V_max"),
    ("rocket.toml", "constraints", "s_min", "0.0", "constraints.s_min"),
    ("rocket.toml", "constraints", "s_max", "0.5", "constraints.s_max"),
    ("rocket.toml", "boundary", "q_init", "[0.0, 0.0, 0.0, 2.0]", "boundary.q_init"),
    ("rocket.toml", "boundary", "q_final", "[0.0, 0.0, 0.5, 0.5]", "boundary.q_final"),
    ("rocket.toml", "boundary", "m_init", "0.5", "boundary.m_init"),
    ("rocket.toml", "boundary", "terminal_attitude", '"partial"', "boundary.terminal_attitude"),
    ("rocket.toml", "transcription", "bdf4_startup", '"euler"', "transcription.bdf4_startup"),
    ("rocket.toml", "extra", "foo", "1", "extra"),
    ("rocket.toml", "grid", "nodes", "6", "grid.nodes >= 7"),  # the study's bdf6: all start-up steps
    ("study.toml", "study", "methods", '"rk4"', "study.methods"),
    ("study.toml", "study", "methods", '["rk5"]', "rk5"),
    ("study.toml", "study", "methods", "[]", "study.methods"),
    ("study.toml", "study", "methods", '["rk4", "rk4"]', "study.methods"),
    ("study.toml", "study", "methods", "[4]", "study.methods[0]"),
    ("study.toml", "study", "objectives", '"min-fuel"', "study.objectives"),
    ("study.toml", "study", "objectives", '["min-fuel", "maxfuel"]', "max-fuel"),
    ("study.toml", "study", "solvers", '"ipopt"', "study.solvers"),
    ("study.toml", "study", "solvers", '["ipoptx"]', "ipopt"),
    ("study.toml", "study", "both", '["ipopt"]', "study.both"),
    ("study.toml", "study", "method", '["rk4"]', "study.methods"),
    ("study.toml", "multistart", "s", "[true]", "multistart.s"),
    ("study.toml", "multistart", "s", "[-1.0]", "multistart.s"),
    ("study.toml", "multistart", "s", '"4.0"', "multistart.s"),
    ("study.toml", "multistart", "s", "[]", "multistart.s"),
    ("study.toml", "multistart", "lateral_thrust", "[nan]", "multistart.lateral_thrust"),
    ("study.toml", "validation", "ol_tol", "-1.0", "validation.ol_tol"),
    ("study.toml", "validation", "ol_tol", '"1e-2"', "validation.ol_tol"),
    ("study.toml", "validation", "ol_tl", "1e-2", "validation.ol_tol"),
    ("study.toml", "validation", "replay_rtol", "1.0", "validation.replay_rtol"),
    ("study.toml", "validation", "map_newton_max_iter", "0", "validation.map_newton_max_iter"),
    ("study.toml", "validation", "kkt_node_tol", "0.0", "validation.kkt_node_tol"),
    ("study.toml", "validation", "kkt_node_tol", "2.0", "validation.kkt_node_tol"),
    ("study.toml", "reference", "solver", '"ipoptt"', "reference.solver"),
    ("study.toml", "reference", "methods", '"gl3"', "reference.methods"),
    ("study.toml", "reference", "methods", '["gl3"]', "reference.methods"),
    ("study.toml", "reference", "primary", '"rk4"', "reference.primary"),
    ("study.toml", "reference", "agree_state_tol", "0.0", "reference.agree_state_tol"),
    ("ipopt.toml", "ipopt", "linear_solver", '"mumpz"', "ipopt.linear_solver"),
    ("ipopt.toml", "ipopt", "tol", "nan", "ipopt.tol"),
    ("ipopt.toml", "ipopt", "tl", "1e-8", "ipopt.tol"),
    ("ipopt.toml", "ipopt", "print_level", "13", "ipopt.print_level"),
    ("ipopt.toml", "warm", "mu_init", "-1.0", "warm.mu_init"),
    ("ipopt.toml", "phase1", "enabled", '"no"', "phase1.enabled"),
    ("ipopt.toml", "phase2", "max_iter", "1.5", "phase2.max_iter"),
    ("ipopt.toml", "acceptance", "max_violation", "0.0", "acceptance.max_violation"),
    ("scvx.toml", "clarabel", "verbose", '"no"', "clarabel.verbose"),
    ("scvx.toml", "clarabel", "max_itr", "10", "clarabel.max_iter"),
    ("scvx.toml", "clarabel", "max_iter", "1000000000000", "clarabel.max_iter"),
    ("scvx.toml", "clarabel", "direct_solve_method", '"nope"', "clarabel.direct_solve_method"),
    ("scvx.toml", "clarabel", "direct_solve_method", "3", "clarabel.direct_solve_method"),
    ("scvx.toml", "trust_region", "eta_max", "1e300", "trust_region.eta_max"),
    ("scvx.toml", "convergence", "max_iter", "0", "convergence.max_iter"),
    ("scvx.toml", "trust_region", "eta0", "100.0", "trust_region.eta0"),
    ("scvx.toml", "trust_region", "norm", '"1"', "trust_region.norm"),
    ("scvx.toml", "trust_region", "eta_mn", "1e-8", "trust_region.eta_min"),
    ("scvx.toml", "penalty", "lambda", "-5.0", "penalty.lambda"),
    ("scvx.toml", "algorithm", "variant", '"newton"', "algorithm.variant"),
    ("scvx.toml", "algorithm", "augment_model", '"eig"', "algorithm.augment_model"),
    ("scvx.toml", "algorithm", "acceleration", '"aitken"', "algorithm.acceleration"),
    ("scvx.toml", "algorithm", "anderson_memory", "0", "algorithm.anderson_memory"),
    ("scvx.toml", "algorithm", "anderson_memory", "2.5", "algorithm.anderson_memory"),
    ("scvx.toml", "algorithm", "curvature_scaling", '"auto"', "algorithm.curvature_scaling"),
    ("scvx.toml", "algorithm", "curvature_down", "0.0", "algorithm.curvature_down"),
    ("scvx.toml", "algorithm", "curvature_over", "1.0", "algorithm.curvature_over"),
    ("scvx.toml", "algorithm", "curvature_min", "2.0", "algorithm.curvature_min"),
    ("scvx.toml", "polish", "method", '"sqp"', "polish.method"),
    ("scvx.toml", "polish", "act_tol", "0.0", "polish.act_tol"),
    ("scvx.toml", "polish", "max_gap", "0", "polish.max_gap"),
    ("scvx.toml", "polish", "trigger", "-1.0", "polish.trigger"),
    ("scvx.toml", "convergence", "kkt_tol", "0.0", "convergence.kkt_tol"),
    ("scvx.toml", "convergence", "kkt_tol", "2.0", "convergence.kkt_tol"),
    ("scvx.toml", "guess", "s", "nan", "guess.s"),
    # further classes: unbounded start sets, missing solver keys, scheduler addresses, nested wrong types
    ("study.toml", "multistart", "s", "[1e9]", "multistart.s[0]"),
    ("study.toml", "multistart", "lateral_thrust", "[1e300]", "multistart.lateral_thrust[0]"),
    ("study.toml", "multistart", "s", "[" + ", ".join(["5.0"] * 60) + "]", "at most 50"),
    ("study.toml", "multistart", "s", "[" + ", ".join(str(4.0 + i) for i in range(20)) + "]", "make 60 starts"),
    ("study.toml", "multistart", "s", "[[4.0]]", "multistart.s[0]"),
    ("study.toml", "executor", "scheduler", '"nonsense"', "executor.scheduler"),
    ("study.toml", "executor", "scheduler", '"tcp://host:99999"', "executor.scheduler"),
    ("study.toml", "executor", "workers", '"4"', "executor.workers"),
    ("study.toml", "executor", "worker", "2", "executor.workers"),
    ("study.toml", "reference", "methods", '["gl3", "gl3"]', "reference.methods"),
    ("study.toml", "reference", "agree_objective_rtol", None, "reference.agree_objective_rtol"),
    ("ipopt.toml", "ipopt", "tol", None, "ipopt.tol"),
    ("ipopt.toml", "phase1", "enabled", None, "phase1.enabled"),
    ("ipopt.toml", "warm", "mu_init", None, "warm.mu_init"),
    ("ipopt.toml", "phase2", "warm_start_init_point", "true", "phase2.warm_start_init_point"),
    ("rocket.toml", "vehicle", "J_B", "[[0.1], 0.1, 0.1]", "vehicle.J_B[0]"),
    ("rocket.toml", "boundary", "terminal_attitude", '["vector"]', "boundary.terminal_attitude"),
    ("rocket.toml", "boundary", "r_init", "[1e400, 0.0, 0.0]", "boundary.r_init[0]"),
    ("scvx.toml", "trust_region", "norm", "2", "trust_region.norm"),
    ("scvx.toml", "penalty", "max_increases", "2.5", "penalty.max_increases"),
]


def _assert_refused(rc, err, must):
    assert rc == 2, err
    assert "Traceback" not in err
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1 or lines[0].startswith("usage:"), err
    assert must in err, err


@pytest.mark.parametrize("name,section,key,value,must", CONFIG_CASES,
                         ids=[f"{c[0]}:{c[1]}.{c[2]}={c[3]}" for c in CONFIG_CASES])
def test_bad_config_value_is_one_line_naming_the_key(tmp_path, capsys, monkeypatch, no_solve, name, section, key,
                                                     value, must):
    if section == "executor":  # the environment's worker count would stand in for the file's (see conftest)
        monkeypatch.delenv("TJUDGE_WORKERS", raising=False)
    d = _configs(tmp_path / "cfg", [(name, section, key, value)])
    argv = ["--configs", d, "--out", tmp_path / "out"] + (["--solver", "scvx"] if name == "scvx.toml" else [])
    rc, _, err = _run(argv, capsys)
    _assert_refused(rc, err, must)
    if name != "study.toml" or section in ("validation", "multistart", "reference", "study"):
        assert name in err  # the file is named
    assert not (tmp_path / "out").exists()  # nothing was written before the refusal


RAW_CASES = [(name, kind) for name in ("rocket.toml", "study.toml", "ipopt.toml", "scvx.toml")
             for kind in ("empty", "non-utf8", "duplicate", "top-scalar")]


@pytest.mark.parametrize("name,kind", RAW_CASES, ids=[f"{n}:{k}" for n, k in RAW_CASES])
def test_whole_file_fault_names_the_file(tmp_path, capsys, no_solve, name, kind):
    d = _configs(tmp_path / "cfg")
    text = (d / name).read_text()
    content = {"empty": "", "non-utf8": b"\xff\xfe[grid]\n", "duplicate": text + "\n" + text,
               "top-scalar": "x = 1\n" + text}[kind]
    ((d / name).write_bytes if isinstance(content, bytes) else (d / name).write_text)(content)
    rc, _, err = _run(["--configs", d, "--solver", "ipopt,scvx", "--out", tmp_path / "out"], capsys)
    _assert_refused(rc, err, name)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", ["rocket.toml", "study.toml", "ipopt.toml", "scvx.toml"])
def test_toml_syntax_error_names_the_file(tmp_path, capsys, no_solve, name):
    d = _configs(tmp_path / "cfg")
    (d / name).write_text((d / name).read_text() + "\n[broken\nx = = 1\n")
    rc, _, err = _run(["--configs", d, "--solver", "ipopt,scvx", "--out", tmp_path / "out"], capsys)
    _assert_refused(rc, err, name)
    assert "not valid TOML" in err


CLI_CASES = [
    (["--methods", "rk5"], "rk5"),
    (["--methods", ""], "method"),
    (["--objectives", "minfuel"], "minfuel"),
    (["--solver", "ipoptx"], "ipoptx"),
    (["--solver", ""], "solver"),
    (["--problem", "missing.toml"], "missing.toml"),
    (["--configs"], "--configs"),
    (["--configs", "no/such/folder"], "--configs"),
    (["reference", "--objectives", "xyz"], "xyz"),
    (["reference", "--solver", "nope"], "nope"),
    (["methods", "--lifting", "full"], "full"),
    (["nosuchcommand", "--force"], "nosuchcommand"),
    (["bench", "--s-guess", "nan"], "--s-guess"),
    (["bench", "--s-guess", "-1"], "--s-guess"),
    (["bench", "--repeats", "0"], "--repeats"),
    (["bench", "--lateral-thrust", "inf"], "--lateral-thrust"),
    (["bench", "--methods", "rk4,,rk9"], "rk9"),
    # the same name twice, empty values, executor options, a plugin's own refusal
    (["--methods", "rk4,rk4"], "rk4 given twice"),
    (["--solver", "ipopt,ipopt"], "ipopt given twice"),
    (["--objectives", "min-fuel,min-fuel"], "given twice"),
    (["reference", "--objectives", "max-fuel,max-fuel"], "given twice"),
    (["bench", "--solver", "ipopt,ipopt"], "given twice"),
    (["scp", "--variants", "ptr,ptr"], "given twice"),
    (["--out", ""], "--out needs a value"),
    (["--out="], "--out needs a value"),
    (["--configs", ""], "--configs needs a value"),
    (["--problem", ""], "--problem needs a value"),
    (["--workers", "-1"], "--workers"),
    (["--workers", "1e3"], "--workers"),
    (["reference", "--workers", "abc"], "--workers"),
    (["--scheduler", ""], "--scheduler needs a value"),
    (["--scheduler", "nonsense"], "'nonsense': not a scheduler address"),
    (["--scheduler", "http://x:1"], "http://x:1"),
    (["--scheduler", "tcp://localhost:notaport"], "tcp://localhost:notaport"),
    (["--scheduler", "tcp://127.0.0.1:1"], "tcp://127.0.0.1:1: no Dask scheduler answers"),  # within 3 s
    (["--scheduler", "tcp://:8786"], "tcp://:8786"),
    (["reference", "--scheduler", "bogus://x"], "bogus://x"),
    (["--quiet=yes"], "--quiet"),
    (["plot", "no/such/case.json"], "no such file"),
    (["scp", "--max-iter", "0"], "--max-iter"),
    (["divert", "--repeats", "1000000000"], "[1, 1000]"),
    (["divert", "--sites", "D1,D1"], "twice"),
    (["divert", "--sites", ""], "--sites needs a value"),
    (["divert", "--sites", " , "], "--sites"),
    (["analyze", "--results", "no/such/folder"], "best-known minimizers missing"),
]


@pytest.mark.parametrize("argv,must", CLI_CASES, ids=[" ".join(c[0]) or "empty" for c in CLI_CASES])
def test_bad_argument_is_refused(capsys, no_solve, argv, must):
    rc, _, err = _run(argv, capsys)
    _assert_refused(rc, err, must)


@pytest.mark.parametrize("where", ["file", "below-file"])
def test_out_pointing_at_a_file_fails_before_any_work(tmp_path, capsys, no_solve, where):
    f = tmp_path / "taken"
    f.write_text("x")
    out = f if where == "file" else f / "sub"
    rc, _, err = _run(["--out", out], capsys)
    _assert_refused(rc, err, str(f))


@pytest.mark.parametrize("where", ["ipopt", "ipopt/cases", "reference", "ipopt/cases/rk4_min-fuel.json/",
                                   "reference/min-fuel.json/", "ipopt/table1.json/", "table1.md/"])
def test_a_file_or_folder_in_the_way_is_refused_before_any_work(tmp_path, capsys, no_solve, where):
    """A file where the study makes a folder, or a folder (trailing /) where it writes a file."""
    out = tmp_path / "out"
    target = out / where.rstrip("/")
    target.parent.mkdir(parents=True, exist_ok=True)
    target.mkdir() if where.endswith("/") else target.write_text("not a folder")
    rc, _, err = _run(["--solver", "both", "--out", out], capsys)  # both: the side-by-side is table1.md
    _assert_refused(rc, err, str(target))


def test_a_bad_file_left_out_of_the_table_is_named(tmp_path):
    from compare.cli import _all_cases

    cases = tmp_path / "ipopt" / "cases"
    cases.mkdir(parents=True)
    (cases / "gl2_min-fuel.json").write_text("{")
    said = []
    assert _all_cases(tmp_path, "ipopt", [], None, said.append) == []
    assert len(said) == 1 and str(cases / "gl2_min-fuel.json") in said[0] and "not valid JSON" in said[0]


def test_debug_shows_the_traceback(tmp_path, no_solve):
    d = _configs(tmp_path / "cfg", [("rocket.toml", "grid", "nodes", "2")])
    with pytest.raises(Exception, match="grid.nodes"):
        cli.main(["--configs", str(d), "--debug", "--out", str(tmp_path / "out")])


def test_help_alone_prints_the_top_level_help(capsys):
    rc, out, _ = _run(["--help"], capsys)
    assert rc == 0 and "{methods,reference,study" in out and "--configs" in out


# ---- stored files: each is named, refused, and (in the study) set aside and recomputed -------------------

def _case_record():
    from ocp import load_problem

    return {"method": "rk4", "objective": "min-fuel", "solver": "ipopt", "status": "Solve_Succeeded",
            "success": True, "problem": {**load_problem().to_dict(), "nodes": 3}, "m_final": 1.6, "eps_ol": 1e-3,
            "optim": True, "iterations": 30,
            "solution": {"X": [[1.6] + [1.0] * 13] * 3, "U": [[0.0, 0.0, 1.0]] * 2, "s": 5.0}}


def _ref_record():
    return {"objective_name": "min-fuel", "objective": -1.6, "X": [[1.6] + [1.0] * 13] * 3, "U": [[1.0, 0.0, 0.0]] * 2,
            "s": 4.9, "agreed": True, "agreement": {"objective_rgap": 1e-6, "state_distance": 1e-4},
            "m_final": 1.6, "t_final": 4.9, "method": "dop853", "solver": "ipopt"}


def _mutated(base, **changes):
    rec = base()
    for k, v in changes.items():
        head, _, leaf = k.partition("__")
        if leaf:
            rec[head][leaf] = v
        elif v is KeyError:
            del rec[head]
        else:
            rec[head] = v
    return json.dumps(rec, allow_nan=True)


STORED_CASES = [
    ("case", "{", "not valid JSON"),
    ("case", "", "not valid JSON"),
    ("case", "[1, 2]", "not a JSON object"),
    ("case", b"\xff\xfe\x00garbage", "not UTF-8"),
    ("case", _mutated(_case_record, status=KeyError), "missing keys status"),
    ("case", _mutated(_case_record, method="gl3"), "holds gl3"),
    ("case", _mutated(_case_record, objective="max-fuel"), "holds rk4/max-fuel"),
    ("case", _mutated(_case_record, solution__X=[[math.nan, 1.0]]), "solution.X"),
    ("case", _mutated(_case_record, solution__U=[["a"]]), "solution.U"),
    ("case", _mutated(_case_record, solution__s=math.inf), "solution.s"),
    ("reference", "{\"objective_name\": ", "not valid JSON"),
    ("reference", _mutated(_ref_record, X=[[math.nan]]), "'X'"),
    ("reference", _mutated(_ref_record, U=[]), "'U'"),
    ("reference", _mutated(_ref_record, objective_name="max-fuel"), "max-fuel"),
    ("reference", _mutated(_ref_record, s="x"), "'s'"),
    ("reference", _mutated(_ref_record, objective=None), "'objective'"),
    ("reference", _mutated(_ref_record, agreed=KeyError), "missing keys agreed"),
    # wrong types, non-finite numbers and wrong shapes inside an otherwise sound record
    ("case", _mutated(_case_record, m_final="abc"), "'m_final' = 'abc'"),
    ("case", _mutated(_case_record, eps_ol="x"), "'eps_ol'"),
    ("case", _mutated(_case_record, eps_ol=math.nan), "'eps_ol' = nan"),
    ("case", _mutated(_case_record, basin_objective_gap=math.inf), "'basin_objective_gap' = inf"),
    ("case", _mutated(_case_record, success="yes"), "'success'"),
    ("case", _mutated(_case_record, status=3), "'status'"),
    ("case", _mutated(_case_record, optim="yes"), "'optim'"),
    ("case", _mutated(_case_record, iterations="many"), "'iterations'"),
    ("case", _mutated(_case_record, problem="x"), "'problem'"),
    ("case", _mutated(_case_record, solution=KeyError), "without a 'solution'"),
    ("case", _mutated(_case_record, solution__X=[[1.0] * 14] * 5), "shape (5, 14), not (3, 14)"),
    ("case", _mutated(_case_record, solution__X=[1.0] * 14), "'solution.X' has shape (14,)"),
    ("case", _mutated(_case_record, solution__U=[[1.0, 2.0]] * 2), "'solution.U' has shape (2, 2)"),
    ("case", _mutated(_case_record, fingerprint="abc"), "'fingerprint'"),
    ("case", _mutated(_case_record, fingerprint={"sha256": "x", "parts": [1]}), "'fingerprint'"),
    ("reference", _mutated(_ref_record, X=[[1.0] * 14] * 3 + [[1.0] * 13]), "'X'"),
    ("reference", _mutated(_ref_record, U=[1.0, 0.0, 0.0]), "'U' has shape (3,)"),
    ("reference", _mutated(_ref_record, agreed="no"), "'agreed' = 'no'"),
    ("reference", _mutated(_ref_record, m_final="abc"), "'m_final'"),
    ("reference", _mutated(_ref_record, t_final=math.nan), "'t_final' = nan"),
    ("reference", _mutated(_ref_record, agreement=KeyError), "missing keys agreement"),
    ("reference", _mutated(_ref_record, agreement={"objective_rgap": None, "state_distance": 0.0}),
     "agreement.objective_rgap"),
    ("reference", _mutated(_ref_record, solutions="x"), "'solutions'"),
]


@pytest.mark.parametrize("kind,content,must", STORED_CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(STORED_CASES)])
def test_bad_stored_file_is_refused_and_set_aside(tmp_path, kind, content, must):
    path = tmp_path / ("rk4_min-fuel.json" if kind == "case" else "min-fuel.json")
    (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    with pytest.raises(provenance.BadFile, match=re.escape(must)):
        if kind == "case":
            provenance.check_case(path, "rk4", "min-fuel", "ipopt")
        else:
            provenance.check_reference(path, "min-fuel")
    aside = provenance.set_aside(path)
    assert aside.name == f"{path.name}.bad-1" and aside.exists() and not path.exists()


@pytest.mark.parametrize("content", ["{", "", b"\xff\x00"])
def test_plot_of_a_corrupt_case_names_the_file(tmp_path, capsys, content):
    path = tmp_path / "rk4_min-fuel.json"
    (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    rc, _, err = _run(["plot", path, "--out", tmp_path], capsys)
    _assert_refused(rc, err, str(path))


def test_sound_stored_files_pass():
    for path in sorted((ROOT / "results" / "ipopt" / "cases").glob("*_min-fuel.json"))[:3]:
        method = path.stem.rpartition("_")[0]
        provenance.check_case(path, method, "min-fuel", "ipopt")
    provenance.check_reference(ROOT / "results" / "reference" / "min-fuel.json", "min-fuel")


# ---- the Python API ---------------------------------------------------------------------------------------

def _api_cases():
    import dataclasses

    import nlp
    from compare import solvers
    from ocp import load_problem
    from ocp.problem import straight_line_guess
    from ocp.transcription import Transcription

    p = load_problem()
    return [
        (lambda: Transcription(p, "rk4", project_quaternion="no"), "project_quaternion"),
        (lambda: Transcription(p, "rk4", project_quaternion=1), "project_quaternion"),
        (lambda: Transcription(dataclasses.replace(p, nodes=6), "bdf6"), "grid.nodes"),
        (lambda: Transcription(dataclasses.replace(p, nodes=4), "bdf4"), "grid.nodes"),
        (lambda: Transcription(p, "rk4", lifting="full"), "lifting"),
        (lambda: Transcription(dataclasses.replace(p, nodes=2), "rk4"), "grid.nodes"),
        (lambda: Transcription(dataclasses.replace(p, nodes=8.0), "rk4"), "grid.nodes"),
        (lambda: Transcription(p, "rk4", objective="minfuel"), "objective"),
        (lambda: solvers.get("scvx").load_options(clarabel={"verbose": "no"}), "clarabel.verbose"),
        (lambda: nlp.load_options(**{"phase1.enabled": "no"}), "phase1.enabled"),
        (lambda: nlp.load_options(**{"warm.mu_init": -1.0}), "warm.mu_init"),
        (lambda: nlp.load_options(**{"multistart.s": [True]}), "multistart.s"),
        # wrong argument types and Problems changed in Python get the rules of the file
        (lambda: Transcription(p, None), "method must be"),
        (lambda: Transcription(p, 4), "method must be"),
        (lambda: Transcription(None, "rk4"), "problem must be"),
        (lambda: Transcription(p.to_dict(), "rk4"), "problem must be"),
        (lambda: Transcription(dataclasses.replace(p, T_max=math.nan), "rk4"), "constraints.T_max"),
        (lambda: Transcription(dataclasses.replace(p, s_max=math.inf), "rk4"), "constraints.s_max"),
        (lambda: Transcription(dataclasses.replace(p, J_B="abc"), "rk4"), "vehicle.J_B"),
        (lambda: Transcription(dataclasses.replace(p, m_dry=True), "rk4"), "vehicle.m_dry"),
        (lambda: Transcription(dataclasses.replace(p, terminal_attitude="Vector"), "rk4"), "terminal_attitude"),
        (lambda: Transcription(dataclasses.replace(p, nodes=500), "rk4"), "[3, 200]"),
        (lambda: solvers.get("ipopt").solve(tr8(), guess={"X": 1}), "a guess is"),
        (lambda: solvers.get("ipopt").solve(tr8(), guess=guess8(), options="fast"), "options must be a dict"),
        (lambda: solvers.get("ipopt").solve(tr8(), guess=guess8(), options={"ipopt": {}}), "missing config"),
        (lambda: solvers.get("ipopt").solve(tr8(), guess=guess8(), warm="no"), "warm must be True or False"),
        (lambda: solvers.get("fatrop").solve(tr8(), guess=guess8(), warm=1), "warm must be True or False"),
        (lambda: solvers.get("fatrop").load_options(tol=-1), "fatrop.tol"),
        (lambda: solvers.get("pipeline").solve(tr8(), guess=guess8(), options=[]), "options must be a dict"),
        (lambda: straight_line_guess(p, math.nan), "s must be"),
        (lambda: straight_line_guess(p, 5.0, lateral_thrust=math.inf), "lateral_thrust"),
        (lambda: nlp.load_options(**{"multistart.s": "4.0"}), "multistart.s"),
        (lambda: nlp.load_options(**{"multistart.s": [1e9]}), "multistart.s[0]"),
        (lambda: solvers.get(None), "unknown solver"),
    ]


def tr8():
    import dataclasses

    from ocp import load_problem
    from ocp.transcription import Transcription

    return Transcription(dataclasses.replace(load_problem(), nodes=8), "rk4")


def guess8():
    import dataclasses

    from ocp import load_problem
    from ocp.problem import straight_line_guess

    return straight_line_guess(dataclasses.replace(load_problem(), nodes=8), 5.0, lateral_thrust=0.1)[:3]


@pytest.mark.parametrize("i", range(34))
def test_bad_api_call_raises_naming_the_argument(i):
    call, must = _api_cases()[i]
    with pytest.raises(ValueError, match=re.escape(must)):
        call()


def test_load_problem_refuses_nodes_outside_the_range(tmp_path):
    from ocp import ConfigError, load_problem

    d = _configs(tmp_path, [("rocket.toml", "grid", "nodes", "500")])
    with pytest.raises(ConfigError, match=r"grid\.nodes.*\[3, 200\]"):
        load_problem(d / "rocket.toml")


# ---- the reduced case of the subprocess scenarios (tests/test_scenarios.py) and of the SIGINT one ------

REDUCED = [("rocket.toml", "grid", "nodes", "8"), ("study.toml", "multistart", "s", "[5.0]"),
           ("study.toml", "multistart", "lateral_thrust", "[0.1]")]
ARGS = ["--solver", "ipopt", "--methods", "rk4", "--objectives", "min-fuel"]


def test_committed_study_cases_and_references_are_reused_by_their_fingerprint():
    from compare import solvers
    from compare.judge.reference import load_reference, reference_config, sound_reference
    from compare.judge.validate import load_validation
    from compare.store import reuse
    from compare.sweeps.study import case_path
    from ocp import load_problem

    p, vcfg = load_problem(), load_validation()
    opts = solvers.get("ipopt").load_options()
    refs = {}
    for o in ("min-fuel", "max-fuel"):
        rfp = provenance.fingerprint(**provenance.reference_parts(p, opts, reference_config(), o))
        refs[o], why = sound_reference(p, RESULTS, o, rfp, opts)
        assert why is None and refs[o] == load_reference(RESULTS, o)
    files = sorted((RESULTS / "ipopt" / "cases").glob("*.json"))  # a plain rerun solves nothing
    assert len(files) == 28
    for path in files:
        m, o = path.stem.rsplit("_", 1)
        fp = provenance.fingerprint(**provenance.case_parts(p, opts, vcfg, m, o, "ipopt", refs[o]))
        assert path == case_path(RESULTS, "ipopt", m, o)
        assert reuse.stored(path, fp, print) is not None, path.name


def test_sigint_stops_the_study_without_storing_the_case(tmp_path):
    """One real process: Ctrl-C during the solves ends it within seconds, exit 130, one line on stderr,
    and every file present is whole and fingerprinted."""
    d = _configs(tmp_path / "cfg", REDUCED)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "compare", "--configs", str(d), *ARGS, "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        for line in proc.stdout:  # wait until the solving has started
            if "solving with" in line:
                break
        time.sleep(0.3)
        for _ in range(3):  # a burst: the first stops the run, the others must not cause a traceback
            proc.send_signal(signal.SIGINT)
            time.sleep(0.05)
        _, err = proc.communicate(timeout=30)  # a hang guard, not a timing claim
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err and "run the same command again" in err
    assert not (out / "ipopt" / "cases" / "rk4_min-fuel.json").exists()
    for f in out.rglob("*.json") if out.exists() else ():
        assert "fingerprint" in json.loads(f.read_text())
    assert not list(out.rglob("*.tmp")) if out.exists() else True


# ---- the plugin subcommands: each validates every config it will read before any solve ----------------

@pytest.fixture
def no_plugin_run(monkeypatch):
    import importlib

    def reached(*a, **k):
        raise AssertionError("the command ran: the bad input was not refused up front")
    for name in cli.PLUGINS:
        monkeypatch.setattr(importlib.import_module(name), "run", reached)


# (command line after the subcommand word, file, section, key, TOML value, text the message must contain)
PLUGIN_CASES = [
    (["divert"], "divert.toml", "timing", "repeatz", "5", "timing.repeats"),
    (["divert"], "divert.toml", "timing", "repeats", "0", "timing.repeats"),
    (["divert"], "divert.toml", "study", "solvers", '["ipoptx"]', "study.solvers"),
    (["divert"], "divert.toml", "sites", "distances", "[3.0, nan]", "v"),
    (["divert"], "ipopt.toml", "ipopt", "tol", "nan", "ipopt.tol"),
    (["divert"], "fatrop.toml", "fatrop", "tl", "1e-8", "fatrop.tl"),
    (["divert", "--solver", "scvx"], "scvx.toml", "clarabel", "verbose", '"no"', "clarabel.verbose"),
    (["divert", "--solver", "pipeline"], "pipeline.toml", "scvx", "max_itr", "150", "max_iter"),
    (["divert", "--solver", "ipopt"], "study.toml", "validation", "ol_tol", "-1.0", "validation.ol_tol"),
    (["adversarial"], "adversarial.toml", "j_r", "rr", "20", "j_r.r"),
    (["adversarial"], "adversarial.toml", "j_r", "p", "[7]", "j_r.p"),
    (["adversarial"], "adversarial.toml", "maximize", "method", '"rk9"', "maximize.method"),
    (["adversarial"], "adversarial.toml", "maximize", "starts", '["warm"]', "maximize.starts"),
    (["adversarial"], "ipopt.toml", "warm", "mu_init", "-1.0", "warm.mu_init"),
    (["analyze"], "analysis.toml", "replay", "rtl", "1e-13", "replay.rtol"),
    (["analyze"], "analysis.toml", "replay", "rtol", "-1.0", "replay.rtol"),
    (["analyze", "--solver", "scvx"], "scvx.toml", "trust_region", "eta_mn", "1e-8", "trust_region.eta_min"),
    (["analyze"], "ipopt.toml", "phase1", "enabled", '"no"', "phase1.enabled"),
    (["scp"], "scvx.toml", "penalty", "lambda", "-5.0", "penalty.lambda"),
    (["scp"], "study.toml", "validation", "replay_rtol", "1.0", "validation.replay_rtol"),
    (["scp"], "study.toml", "validation", "kkt_node_tol", "-1e-4", "validation.kkt_node_tol"),
    (["bench", "--solver", "fatrop"], "fatrop.toml", "fatrop", "max_iter", "1.5", "fatrop.max_iter"),
    (["bench", "--solver", "pipeline"], "pipeline.toml", "scvx", "max_iter", "0", "max_iter"),
    (["bench", "--solver", "ipopt,scvx"], "scvx.toml", "convergence", "max_iter", "0", "convergence.max_iter"),
]


@pytest.mark.parametrize("cmd,name,section,key,value,must", PLUGIN_CASES,
                         ids=[f"{' '.join(c[0])}|{c[1]}:{c[2]}.{c[3]}={c[4]}" for c in PLUGIN_CASES])
def test_plugin_command_validates_its_configs_first(tmp_path, capsys, no_plugin_run, cmd, name, section, key,
                                                    value, must):
    d = _configs(tmp_path / "cfg", [(name, section, key, value)])
    out = [] if cmd[0] == "bench" else ["--out", tmp_path / "out"]
    rc, _, err = _run(["--configs", d, *cmd, *out], capsys)
    _assert_refused(rc, err, must)
    assert name in err  # the file is named
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv,must", [
    (["divert", "--option", "ipopt:phase1.enabled=maybe"], "--option"),
    (["divert", "--option", "ipopt:phase1.enabled=\"no\""], "phase1.enabled"),
    (["divert", "--option", "nosolver:tol=1"], "--option"),
    (["divert", "--option", "fatrop:tol=-1"], "fatrop.tol"),  # was silently dropped
    (["divert", "--option", "fatrop:other.tol=1"], "other.tol"),
])
def test_divert_overrides_are_checked_first(tmp_path, capsys, no_plugin_run, argv, must):
    rc, _, err = _run([*argv, "--out", tmp_path / "out"], capsys)
    _assert_refused(rc, err, must)


@pytest.mark.parametrize("cmd", [["divert"], ["adversarial"], ["analyze"], ["scp"]])
def test_plugin_out_pointing_at_a_file_fails_first(tmp_path, capsys, no_plugin_run, cmd):
    f = tmp_path / "afile"
    f.write_text("x")
    rc, _, err = _run([*cmd, "--out", f / "sub"], capsys)
    _assert_refused(rc, err, "afile")


# --- configs come only from where the user said (--configs, TJUDGE_CONFIGS, the project's configs/) -------
def test_a_config_in_the_working_folder_is_not_read(tmp_path, capsys, monkeypatch):
    """A study.toml of one start in the working folder is ignored: the project's file is read, and the run
    says which files it read."""
    work = tmp_path / "work"
    _configs(work, [("study.toml", "multistart", "s", "[9.0]")])
    monkeypatch.chdir(work)
    from ocp.config import config_path, files_read
    assert config_path("study.toml") == CONFIG_DIR / "study.toml"
    rc, out, err = _run(["methods"], capsys)
    assert rc == 0 and "configs read: configs/study.toml" in out and str(work) not in out


def _special(folder: Path, name: str, kind: str) -> None:
    p = folder / name
    p.unlink()
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "dangling":
        p.symlink_to(folder / "no-such-file.toml")
    elif kind == "directory":
        p.mkdir()


@pytest.mark.parametrize("name,kind", [("ipopt.toml", "fifo"), ("rocket.toml", "dangling"),
                                       ("study.toml", "directory")])
def test_a_config_that_is_not_a_regular_file_is_named_not_replaced(tmp_path, capsys, no_solve, name, kind):
    d = _configs(tmp_path / "cfg")
    _special(d, name, kind)
    rc, _, err = _run(["--configs", d, "--solver", "ipopt", "--out", tmp_path / "out"], capsys)
    _assert_refused(rc, err, name)  # one line naming the file, no hang on the FIFO, no fall-back


def test_tjudge_configs_naming_a_file_or_nothing_is_refused(tmp_path, capsys, monkeypatch, no_solve):
    f = tmp_path / "a-file.toml"
    f.write_text("")
    for value in (f, tmp_path / "gone"):
        monkeypatch.setenv("TJUDGE_CONFIGS", str(value))
        rc, _, err = _run(["--solver", "ipopt", "--out", tmp_path / "out"], capsys)
        _assert_refused(rc, err, "TJUDGE_CONFIGS")


@pytest.mark.parametrize("section,key,value,must", [
    ("boundary", "v_init", "[-0.5, 250.0, 0.0]", "boundary.v_init[1]"),
    ("boundary", "r_final", "[0.0, -4000.0, 0.0]", "boundary.r_final[1]"),
    ("vehicle", "r_TB", "[-50.0, 0.0, 0.0]", "vehicle.r_TB[0]"),
    ("vehicle", "m_wet", "5.0e6", "vehicle.m_wet"),
    ("boundary", "omega_init", "[0.0, 0.0, 1.0e3]", "boundary.omega_init[2]")])
def test_every_boundary_and_vehicle_value_has_a_range(tmp_path, capsys, no_solve, section, key, value, must):
    d = _configs(tmp_path / "cfg", [("rocket.toml", section, key, value)])
    rc, _, err = _run(["--configs", d, "--solver", "ipopt", "--out", tmp_path / "out"], capsys)
    _assert_refused(rc, err, must)
    assert "outside the allowed range" in err


# ---- stored records the store refuses, in the command that reads them ------------------------------------
# Copies of committed records, edited as a careless or hostile user might, in a temporary results folder;
# each is read by its command's own reuse call. The solve a refused record triggers is replaced by one that
# records it was asked for (no solve runs).

RESULTS = ROOT / "results"


@pytest.fixture
def no_hang():
    """A read that blocks (a FIFO opened for reading waits for a writer) fails the test instead of hanging it."""
    def hung(*_):
        raise TimeoutError("a stored file's read blocked")
    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def _copy_edited(src: Path, dst: Path, edit) -> Path:
    rec = json.loads(src.read_text())
    edit(rec)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text(json.dumps(rec))
    return dst


def _as_rk6(rec):  # a Lobatto IIIA case passed off as RK6, every name inside it edited too
    from ocp import methods as M

    rec.update(method="rk6", name=M.get("rk6").name)
    rec["solution"]["method"] = "rk6"
    rec["solution"]["transcription"]["method"] = "rk6"


def _below_dry_mass(rec):
    rec["m_final"] = rec["solution"]["m_final"] = rec["solution"]["X"][-1][0] = 0.8


def _above_s_max(rec):
    rec["t_final"] = rec["solution"]["t_final"] = rec["solution"]["s"] = 25.0


def _long_integer(path: Path) -> None:  # beyond what int() converts: json.loads raised a ValueError naming no file
    text = (RESULTS / "ipopt" / "cases" / "rk4_min-fuel.json").read_text()
    path.write_text(re.sub(r'"iterations": \d+', '"iterations": ' + "9" * 10000, text, count=1))


def _fifo_behind_symlink(path: Path) -> None:
    os.mkfifo(path.parent / "elsewhere.fifo")
    path.symlink_to(path.parent / "elsewhere.fifo")


STUDY_RECORDS = [  # (committed source, case name, edit of the record or of the file, what the line says)
    ("lobatto3a_max-fuel", "rk6_max-fuel", _as_rk6, "is not rk6's 253 variables on 15 nodes"),
    ("rk4_min-fuel", "rk4_min-fuel", _below_dry_mass, "= 0.8 is outside [m_dry, m_wet] = [1, 2]"),
    ("gl2_max-fuel", "gl2_max-fuel", _above_s_max, "'solution.s' = 25 is outside [s_min, s_max] = [1, 20]"),
    (None, "rk4_min-fuel", _long_integer, "integer of 10000 digits"),
    (None, "rk4_min-fuel", _fifo_behind_symlink, "a FIFO, not a regular file"),
    (None, "trapezoidal_min-fuel", lambda p: p.write_text("[" * 100000 + "]" * 100000), "nested 100000 deep"),
]


@pytest.mark.parametrize("src,name,edit,must", STUDY_RECORDS, ids=["copied-scheme", "below-dry-mass", "above-s-max",
                                                                 "long-integer", "fifo-symlink", "deep-nesting"])
def test_the_study_sets_an_implausible_record_aside_and_solves_it_again(tmp_path, monkeypatch, no_hang, src, name,
                                                                        edit, must):
    from compare import solvers
    from compare.judge.validate import load_validation
    from compare.sweeps import study
    from ocp import load_problem

    path = tmp_path / "ipopt" / "cases" / f"{name}.json"
    if src is None:
        path.parent.mkdir(parents=True)
        edit(path)
    else:
        _copy_edited(RESULTS / "ipopt" / "cases" / f"{src}.json", path, edit)
    asked = []
    monkeypatch.setattr(study, "study_case", lambda _p, solver, _o, m, o, *a: asked.append((m, o)) or
                        {"method": m, "objective": o, "solver": solver, "status": "asked", "success": False})
    said = []
    method, objective = name.rsplit("_", 1)
    study.run_study(load_problem(), "ipopt", [method], [objective], tmp_path, {}, load_validation(),
                    options=solvers.get("ipopt").load_options(), progress=said.append, workers=0)
    bad = [s for s in said if "bad stored file" in s]
    assert len(bad) == 1 and "\n" not in bad[0] and str(path) in bad[0] and must in bad[0], said
    assert os.path.lexists(path.with_name(path.name + ".bad-1")) and asked == [(method, objective)]


def test_a_fifo_in_the_cases_folder_is_named_in_the_table(tmp_path, no_hang):
    from compare.cli import _all_cases

    (tmp_path / "ipopt" / "cases").mkdir(parents=True)
    os.mkfifo(tmp_path / "ipopt" / "cases" / "gl3_max-fuel.json")
    said = []
    assert _all_cases(tmp_path, "ipopt", [], None, said.append) == []  # no hang: named, left out
    assert len(said) == 1 and "gl3_max-fuel.json" in said[0] and "a FIFO" in said[0]


def test_divert_sets_a_wrong_typed_case_aside(tmp_path, monkeypatch):
    from compare.sweeps import divert
    from ocp import load_problem

    cfg = divert.load_divert()
    site = next(s for s in cfg["sites"] if s["site"] == "D2")
    path = _copy_edited(RESULTS / "divert" / "cases" / "D2_rk4_ipopt.json", tmp_path / "cases" / "D2_rk4_ipopt.json",
                        lambda r: r.update(iterations="40"))
    asked = []
    monkeypatch.setattr(divert, "run_case", lambda _p, s, m, n, *a, **k: asked.append((s["site"], m, n)) or
                        {"site": s["site"], "distance": s["distance"], "method": m, "solver": n, "status": "asked",
                         "feasible": False})
    said = []
    divert.sweep(load_problem(), cfg, tmp_path, ["ipopt"], ["rk4"], [site], 1, progress=said.append, workers=0)
    bad = [s for s in said if "bad stored file" in s]
    assert len(bad) == 1 and str(path) in bad[0] and "'iterations' = '40' is not an integer" in bad[0], said
    assert path.with_name(path.name + ".bad-1").exists() and asked == [("D2", "rk4", "ipopt")]


def _record_rows():
    """(committed record, the command's fingerprint for its reuse, its check, an edit, what the line says):
    one per record kind the sweeps reuse without a full command here."""
    from compare.judge.reference import load_reference
    from compare.judge.validate import load_validation
    from compare.store import records
    from compare.sweeps import adversarial, divert, scp
    from ocp import adversary as A, load_problem

    p, vcfg = load_problem(), load_validation()
    refs = {n: load_reference(RESULTS, n) for n in ("max-fuel", "min-fuel")}
    jr = A.load_config()
    return [
        ("scvx/variants/cases/ptr_rk4_min-fuel.json", scp.case_setup(p, "ptr", "rk4", "min-fuel", 300),
         lambda f: records.check_variants(f, "ptr", "rk4", "min-fuel"), lambda r: r.update(starts="15"),
         "'starts' = '15' is not an integer"),
        ("adversarial/cases/gl3_j_r-p4.json", adversarial.case_setup(p, 4, jr, refs, vcfg),
         lambda f: records.check_maximizer(f, 4, "gl3", p), lambda r: r["restarts"][0].update(success="yes"),
         "'restarts[0].success' = 'yes' is not true, false or null"),
        ("divert/limit.json", divert.limit_setup(p, divert.load_divert()), records.check_limit,
         lambda r: r["steps"][2].update(distance=[17.5]), "'steps[2].distance' = [17.5] is not a finite number"),
        ("dispersion/cases/seed0/ipopt/gl2_max-fuel_0007.json", None,
         lambda f: records.check_dispersion(f, "gl2", "max-fuel", "ipopt", 7, p),
         lambda r: r["solution"].update(s=0.5), "'solution.s' = 0.5 is outside [s_min, s_max]"),
        ("mesh/N10/ipopt/warm/rk4_min-fuel.json", None,
         lambda f: records.check_warm(f, "rk4", "min-fuel", "ipopt", 10), lambda r: r.update(nodes=15),
         "'nodes' = 15, but its folder is N10"),
        ("analysis/projection/ipopt/lobatto3a_max-fuel_projected.json", None,
         lambda f: records.check_projected(f, "lobatto3a", "ipopt", "multistart", p), lambda r: r.update(vars=253),
         "'vars' = 253 is not lobatto3a's 841 variables"),
    ]


@pytest.mark.parametrize("i", range(6))
def test_every_record_kind_is_checked_on_reuse(tmp_path, i):
    from compare.store import reuse

    src, fp, parse, edit, must = _record_rows()[i]
    path = _copy_edited(RESULTS / src, tmp_path / Path(src).name, edit)
    said = []
    assert reuse.stored(path, fp or {"parts": {}}, said.append, parse=parse) is None
    assert len(said) == 1 and "\n" not in said[0] and str(path) in said[0] and must in said[0], said
    assert path.with_name(path.name + ".bad-1").exists() and not path.exists()


def test_a_reference_nested_without_bound_is_set_aside(tmp_path):
    from compare import solvers
    from compare.judge import reference
    from compare.store import provenance
    from ocp import load_problem

    p, opts = load_problem(), solvers.get("ipopt").load_options()
    path = reference.reference_path(tmp_path, "max-fuel")
    path.parent.mkdir(parents=True)
    path.write_text('{"X": ' + "[" * 100000 + "]" * 100000 + "}")
    said = []
    fp = provenance.fingerprint(**provenance.reference_parts(p, opts, reference.reference_config(), "max-fuel"))
    assert reference.stored_reference(p, tmp_path, "max-fuel", fp, opts, said.append) is None
    assert len(said) == 1 and str(path) in said[0] and "nested 100001 deep" in said[0]
    assert path.with_name("max-fuel.json.bad-1").exists()


def test_every_command_reads_its_records_through_a_record_check():
    """Each reuse (`reuse.stored`) and view (`view.sound`) call in compare passes its kind's check as `parse`:
    without it a record is read as any JSON object, and a wrong-typed value ends a run in a traceback."""
    import ast

    calls = []
    for f in sorted((ROOT / "compare").rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and (getattr(node.func.value, "id", None), node.func.attr) in (("reuse", "stored"), ("view", "sound"))):
                calls.append((f.name, node.lineno, any(k.arg == "parse" for k in node.keywords)))
    assert len(calls) >= 12 and all(ok for *_, ok in calls), [c for c in calls if not c[2]]


# ---- a failed solve is never a reference -------------------------------------------------------------
# Every value in range, but Ipopt stopped after one or two iterations: both reference solves fail in seconds.
FAILING_REFERENCES = REDUCED + [("ipopt.toml", "phase1", "max_iter", "2"), ("ipopt.toml", "phase2", "max_iter", "1")]


@pytest.mark.parametrize("argv, must", [
    (["reference", "--objectives", "max-fuel"], "no best-known max-fuel minimizer for the 8-node problem"),
    (["mesh", "--nodes", "5", "--methods", "gl2", "--objectives", "min-fuel"], "mesh N = 5: no best-known min-fuel"),
])
def test_failed_reference_solves_are_refused_and_nothing_is_stored(tmp_path, capsys, argv, must):
    cfg = _configs(tmp_path / "cfg", FAILING_REFERENCES)
    rc, _, err = _run(["--configs", cfg, *argv, "--workers", "0", "--out", tmp_path / "out"], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and must in err, err
    assert "Maximum_Iterations_Exceeded" in err and "nothing stored as best-known" in err
    assert not list((tmp_path / "out").rglob("*.json"))


def test_a_stored_reference_holding_a_failed_solve_is_never_used(tmp_path):
    """A reference file written before the rule (both solves stored although one failed) is refused by the
    commands that read references and set aside by the search, which solves again."""
    from compare import solvers
    from compare.judge import reference
    from ocp import load_problem

    p, opts = load_problem(), solvers.get("ipopt").load_options()
    rec = json.loads((ROOT / "results" / "reference" / "min-fuel.json").read_text())
    rec["solutions"]["gl3"].update(success=False, status="Restoration_Failed")
    path = reference.reference_path(tmp_path, "min-fuel")
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(rec))
    with pytest.raises(ValueError, match="gl3 Restoration_Failed"):
        reference.load_reference(tmp_path, "min-fuel")
    said = []
    fp = provenance.fingerprint(**provenance.reference_parts(p, opts, reference.reference_config(), "min-fuel"))
    assert reference.stored_reference(p, tmp_path, "min-fuel", fp, opts, said.append) is None
    assert len(said) == 1 and "failed solve" in said[0] and path.with_name("min-fuel.json.bad-1").exists()


# --- the smaller findings: stored shapes plot and recommend read, scheduler transports, Ctrl-C while Dask
# workers start, flags of another mode or solver, and long values quoted, never echoed whole ------------------
def _plot_case(tmp_path, edit) -> Path:
    rec = json.loads((ROOT / "results" / "ipopt" / "cases" / "rk4_min-fuel.json").read_text())
    rec = edit(rec)
    path = tmp_path / "rk4_min-fuel.json"
    path.write_text(json.dumps(rec, allow_nan=True))
    return path


def _with(rec, key, value):
    head, _, leaf = key.partition(".")
    (rec[head] if leaf else rec)[leaf or head] = value
    return rec


@pytest.mark.parametrize("edit,must", [
    (lambda r: "a case", "it holds a JSON string"),
    (lambda r: 3.5, "it holds a JSON float"),
    (lambda r: _with(r, "problem", 42), "key 'problem' must be an object"),
    (lambda r: _with(r, "problem", True), "key 'problem' must be an object"),
    (lambda r: _with(r, "problem", {"nodes": 15}), "key 'problem' lacks"),
    (lambda r: _with(r, "problem.glide_slope_deg", [75.0]), "constraints.glide_slope_deg"),
    (lambda r: _with(r, "problem.nodes", 8), "key 'problem.nodes' = 8"),
    (lambda r: _with(r, "solution.X", {"0": [1.0] * 14}), "solution X must be"),
    (lambda r: _with(r, "solution.s", None), "key 'solution.s'"),
    (lambda r: _with(r, "solution.history", [{"iteration": 1}]), "key 'solution.history'"),
])
def test_plot_refuses_a_case_of_another_shape_naming_the_key(tmp_path, capsys, edit, must):
    path = _plot_case(tmp_path, edit)
    rc, _, err = _run(["plot", path, "--out", tmp_path], capsys)
    _assert_refused(rc, err, must)
    assert str(path) in err and not list(tmp_path.glob("*.png"))


def test_plot_of_controls_not_finite_warns_naming_the_intervals(tmp_path, capsys):
    def edit(rec):
        U = rec["solution"]["U"]
        U[0][2] = math.inf
        U[5], U[6] = [math.nan] * 3, [-math.inf, 0.0, 0.0]
        return rec
    path = _plot_case(tmp_path, edit)
    rc, out, err = _run(["plot", path, "--out", tmp_path], capsys)
    assert rc == 0 and "Traceback" not in err, err
    assert "solution.U is not finite on 3 of 14 intervals (k = 0, 5-6)" in err
    png = tmp_path / "ipopt_rk4_min-fuel.png"
    assert png.stat().st_size > 10_000 and f"wrote {png}" in out


def _summaries(root: Path, kind: str, edit) -> Path:
    """A results folder with the committed mesh, Table I and dispersion summaries, one of them edited."""
    files = {"mesh": "mesh/mesh.json", "table1": "ipopt/table1.json", "dispersion": "dispersion/dispersion.json"}
    for k, rel in files.items():
        data = json.loads((ROOT / "results" / rel).read_text())
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(json.dumps(edit(data) if k == kind else data))
    return root / files[kind]


@pytest.mark.parametrize("kind,edit,must", [
    ("mesh", lambda d: _with(d, "rows", "rk4 gl2"), "'rows' is not a list"),
    ("mesh", lambda d: _with(d, "rows", [7]), "'rows[0]' is not a JSON object"),
    ("mesh", lambda d: _with(d, "rows", [_with(r, "max_fuel", [True]) for r in d["rows"]]), ".max_fuel' is not"),
    ("mesh", lambda d: _with(d, "rows", [_with(r, "nodes", "15") for r in d["rows"]]), ".nodes' = '15'"),
    ("dispersion", lambda d: 0, "it holds a number"),
    ("dispersion", lambda d: _with(d, "meta", {"problem": "N15"}), "'meta.problem'"),
    ("dispersion", lambda d: _with(d, "rows", [_with(r, "pass_ci95", [0.1, 0.2, 0.3]) for r in d["rows"]]),
     "pass_ci95' is not a [low, high] pair"),
])
def test_recommend_refuses_a_summary_of_another_shape(tmp_path, capsys, kind, edit, must):
    path = _summaries(tmp_path, kind, edit)
    rc, _, err = _run(["recommend", "--results", tmp_path], capsys)
    _assert_refused(rc, err, must)
    assert str(path) in err and "writes it again" in err


@pytest.mark.parametrize("address,must", [
    ("ucx://127.0.0.1:8786", "ucx transport moved"),
    ("tls://127.0.0.1:8786", "needs the client's TLS certificates"),
    ("wss://127.0.0.1:8786", "needs the client's TLS certificates"),
    ("ws://127.0.0.1:1", "ws://127.0.0.1:1: no Dask scheduler answers"),
    ("inproc://10.0.0.1/1234/1", "in-process transport"),
])
def test_a_scheduler_of_a_transport_a_command_cannot_use_is_refused(capsys, no_solve, address, must):
    rc, _, err = _run(["--scheduler", address], capsys)
    _assert_refused(rc, err, must)
    assert err.startswith("error: --scheduler")


def test_an_inproc_scheduler_in_the_config_names_the_key(tmp_path, capsys, no_solve):
    d = _configs(tmp_path / "cfg", [("study.toml", "executor", "scheduler", '"inproc://127.0.0.1/99/1"')])
    rc, _, err = _run(["--configs", d, "--out", tmp_path / "out"], capsys)
    _assert_refused(rc, err, "config key 'executor.scheduler'")
    assert "in-process transport" in err and "study.toml" in err


def _dask_worker(p) -> bool:
    """A local worker process: spawned, or forked by the fork server (whose command line it shares)."""
    try:
        line, parent = " ".join(p.cmdline()), " ".join(p.parent().cmdline())
    except psutil.Error:
        return False
    return "spawn_main" in line or ("forkserver" in line and "forkserver" in parent)


def test_ctrl_c_while_dask_workers_start_is_the_one_interrupted_line():
    """A terminal's Ctrl-C reaches the whole process group: a burst across a one-worker cluster's start
    (where a worker still importing Dask used to die with its own traceback) ends the driver with one line
    and no worker traceback or log line."""
    code = ("import sys, time\n"
            "from ocp import interrupt\n"
            "from compare.store import executor\n"
            "print('ready', flush=True)\n"
            "with interrupt.watching(ignore_after=True):\n"
            "    try:\n"
            "        executor.run([executor.Task(0, time.sleep, (30,))], lambda t, v: None, workers=1)\n"
            "    except KeyboardInterrupt:\n"
            "        print('interrupted', file=sys.stderr)\n"
            "        sys.exit(130)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        proc.stdout.readline()
        driver, deadline = psutil.Process(proc.pid), time.time() + 20
        while time.time() < deadline and not any(_dask_worker(c) for c in driver.children(recursive=True)):
            time.sleep(0.01)
        for _ in range(4):  # the first while the worker starts, the rest while the cluster shuts down
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.3)
        _, err = proc.communicate(timeout=30)  # a hang guard, not a timing claim
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and err.splitlines() == ["interrupted"], err


@pytest.mark.parametrize("argv,must", [
    (["divert", "--solver", "scvx", "--option", "ipopt:phase2.max_iter=10"], "solver ipopt is not used by this run"),
    (["divert", "--solver", "ipopt,fatrop", "--option", "pipeline:scvx.max_iter=5"], "(its solvers: fatrop, ipopt)"),
    (["bench", "--solver", "fatrop", "--conic", "clarabel"], "none of this run's solvers (fatrop)"),
    (["divert", "--find-limit", "--repeats", "3"], "does not take --repeats"),
    (["divert", "--find-limit", "--no-report", "--scheduler", "tcp://127.0.0.1:1"], "--no-report, --scheduler"),
    (["divert", "--find-limit", "--option", "ipopt:phase1.enabled=false"], "limit.solver = ipopt"),
])
def test_a_flag_that_does_not_apply_to_the_run_is_refused(tmp_path, capsys, no_plugin_run, argv, must):
    out = [] if argv[0] == "bench" else ["--out", tmp_path / "out"]
    rc, _, err = _run([*argv, *out], capsys)
    _assert_refused(rc, err, must)


LONG = "g" * 50_000


@pytest.mark.parametrize("argv", [
    ["--methods", f"rk4,{LONG}"],
    ["reference", "--objectives", LONG],
    ["divert", "--sites", LONG],
    ["divert", "--option", f"ipopt:{LONG}=1"],
    ["mesh", "--nodes", LONG],
    ["--scheduler", f"tcp://{LONG}:8786"],
    ["--out", f"/tmp/{LONG}"],
])
def test_a_long_value_is_quoted_not_echoed_whole(capsys, no_solve, argv):
    rc, _, err = _run(argv, capsys)
    assert rc == 2 and "Traceback" not in err and len(err) < 2_000, len(err)
    assert "characters ...]" in err


def test_a_long_config_value_and_api_argument_are_quoted(tmp_path, capsys, no_solve):
    from ocp import load_problem
    from ocp.transcription import Transcription

    d = _configs(tmp_path / "cfg", [("rocket.toml", "boundary", "terminal_attitude", f'"{LONG}"')])
    rc, _, err = _run(["--configs", d, "--out", tmp_path / "out"], capsys)
    _assert_refused(rc, err, "boundary.terminal_attitude")
    assert len(err) < 1_000
    with pytest.raises(ValueError) as exc:
        Transcription(load_problem(), "rk4", objective=LONG)
    assert len(str(exc.value)) < 1_000 and "characters ...]" in str(exc.value)
