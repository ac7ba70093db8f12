"""The stale-case, failed-case, corrupt-file and split-table scenarios of the robustness rules, as the
`python -m compare` command line runs them, on a reduced case (8 nodes, one start of the multi-start set, rk4
min-fuel, a gl3 + rk6 reference).

One finished reduced study (module fixture, a real `python -m compare` process) is copied into each
scenario's own `--out`; the configs are a copy of `configs/` passed with `--configs DIR`. The scenarios run
the command line's `main` in this process (a process start costs more than a reduced case; the command
line as a process is what the fixture, tests/test_fuzz.py and tests/test_executor.py run). Every run but one
is serial (`--workers 0`); the failed-case scenario runs on a one-worker Dask cluster (`--workers 1`) to show
the same rule through the executor.
"""
import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from compare import cli
from compare.store import provenance
from test_fuzz import REDUCED, _configs

ROOT = Path(__file__).resolve().parent.parent
ARGS = ["--solver", "ipopt", "--objectives", "min-fuel"]
CASE = Path("ipopt") / "cases" / "rk4_min-fuel.json"
# rk6 for dop853 as the second (and stored) reference method: on 8 nodes it agrees with gl3 too (state
# distance 3e-4, tolerance 1e-3), and the three scenarios that solve a reference save most of dop853's
# build and solve, the costliest of every scheme's
SCENARIO = REDUCED + [("study.toml", "reference", "methods", '["gl3", "rk6"]'),
                      ("study.toml", "reference", "primary", '"rk6"')]


def _process(*argv, workers="0", timeout=300):
    """One `python -m compare` process: (exit code, stdout, stderr). The timeout is a hang guard only."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "compare", *map(str, argv), "--workers", workers],
                          cwd=ROOT, capture_output=True, text=True, env=env, timeout=timeout)
    return proc.returncode, proc.stdout, proc.stderr


def _compare(*argv, workers="0"):
    """The same command line run by its `main` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([*map(str, argv), "--workers", workers])
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    """(configs folder, results folder) of one finished reduced study with both rk4 and trapezoidal:
    the min-fuel reference and two min-fuel cases."""
    base = tmp_path_factory.mktemp("reduced")
    cfg = _configs(base / "cfg", SCENARIO)
    out = base / "out"
    rc, text, err = _process("--configs", cfg, *ARGS, "--methods", "rk4,trapezoidal", "--out", out)
    assert rc == 0, err
    assert "solving with gl3, rk6" in text and "(agreed: True)" in text and "2 cases solved" in text
    return cfg, out


def _copy(reduced, tmp_path, name="out"):
    cfg, out = reduced
    shutil.copytree(out, tmp_path / name)
    return cfg, tmp_path / name


def _rows(out):
    """table1.json rows without the wall times (the only numbers two solves of one case may differ in)."""
    rows = json.loads((out / "ipopt" / "table1.json").read_text())["rows"]
    for row in rows:
        for cell in row.values():
            if isinstance(cell, dict):
                cell.pop("wall_s", None)
    return rows


def test_split_study_gives_the_table_of_one_run(reduced, tmp_path):
    """`--methods rk4` then `--methods trapezoidal` (two processes) give the table1.json rows of the one
    run with both; the first process, a plain rerun of a stored case, solves nothing."""
    cfg, out = _copy(reduced, tmp_path)
    (out / "ipopt" / "cases" / "trapezoidal_min-fuel.json").unlink()
    for name in ("table1.json", "table1.md"):
        (out / "ipopt" / name).unlink()
    rc, text, err = _compare("--configs", cfg, *ARGS, "--methods", "rk4", "--out", out)
    assert rc == 0, err
    assert f"reused {out / CASE}" in text
    assert "recomputing" not in text and "solving with" not in text and "solved" not in text
    assert [r["id"] for r in _rows(out)] == ["rk4"]
    rc, text, err = _compare("--configs", cfg, *ARGS, "--methods", "trapezoidal", "--out", out)
    assert rc == 0, err
    assert "1 cases solved" in text
    rows = _rows(out)
    assert [r["id"] for r in rows] == ["trapezoidal", "rk4"]  # Table I order, whichever run made the case
    assert rows == _rows(reduced[1])


def test_rerun_that_solves_nothing_leaves_every_file_as_it_was(reduced, tmp_path):
    """Every case and the reference reused, on another executor: table1.json and table1.md keep their bytes
    (the machine, executor and wall time they record are the solving run's), and so does every other file."""
    cfg, out = _copy(reduced, tmp_path)
    before = {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    rc, text, err = _compare("--configs", cfg, *ARGS, "--methods", "rk4,trapezoidal", "--out", out, workers="1")
    assert rc == 0, err
    assert "Dask LocalCluster, 1 worker process" in text and "solved" not in text and "solving" not in text
    assert {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()} == before


def test_stale_case_and_reference_are_recomputed_naming_what_changed(reduced, tmp_path):
    """The problem changes (T_max): the reference and the case say 'problem changed' and are solved
    again, and the new table and files record the new problem."""
    _, out = _copy(reduced, tmp_path)
    cfg = _configs(tmp_path / "cfg2", SCENARIO + [("rocket.toml", "constraints", "T_max", "6.0")])
    rc, text, err = _compare("--configs", cfg, *ARGS, "--methods", "rk4", "--out", out)
    assert rc == 0, err
    ref = out / "reference" / "min-fuel.json"  # the study needs the references of its objectives only
    assert f"stored reference {ref} is stale (problem changed); recomputing" in text
    assert f"stored case {out / CASE} is stale (problem, reference changed); recomputing" in text
    assert json.loads((out / "ipopt" / "table1.json").read_text())["meta"]["problem"]["T_max"] == 6.0
    assert json.loads((out / CASE).read_text())["problem"]["T_max"] == 6.0
    assert json.loads((out / "reference" / "min-fuel.json").read_text())["problem"]["T_max"] == 6.0
    # the trapezoidal case of the old problem is not in the new table
    assert [r["id"] for r in _rows(out)] == ["rk4"]


def test_failed_case_is_recomputed_through_dask(reduced, tmp_path):
    """A case stored as an exception is never reused: the rerun (on a one-worker Dask cluster) says so
    and stores the solved case in its place."""
    cfg, out = _copy(reduced, tmp_path)
    path = out / CASE
    good = json.loads(path.read_text())
    path.write_text(json.dumps({**good, "status": "exception: Invalid options", "success": False,
                                "traceback": "..."}))
    rc, text, err = _compare("--configs", cfg, *ARGS, "--methods", "rk4", "--out", out, workers="1")
    assert rc == 0, err
    assert "Dask LocalCluster, 1 worker process" in text
    assert f"stored case {path} ended in an error (exception: Invalid options); recomputing" in text
    rec = json.loads(path.read_text())
    assert rec["status"] == good["status"] and rec["success"] and "traceback" not in rec
    assert rec["fingerprint"] == good["fingerprint"] and rec["m_final"] == good["m_final"]


def test_corrupt_case_and_reference_are_set_aside_and_recomputed(reduced, tmp_path):
    cfg, out = _copy(reduced, tmp_path)
    case, ref = out / CASE, out / "reference" / "min-fuel.json"
    case.write_text('{"method": "rk4", "objective": "min-')  # truncated
    r = json.loads(ref.read_text())
    r["X"][3][2] = float("nan")
    ref.write_text(json.dumps(r))
    rc, text, err = _compare("--configs", cfg, *ARGS, "--methods", "rk4", "--out", out)
    assert rc == 0, err
    assert f"bad stored file {case} (not valid JSON" in text
    assert "set aside as rk4_min-fuel.json.bad-1, recomputing" in text
    assert f"bad stored reference {ref} ('X' holds non-finite numbers (NaN or inf)); set aside as " \
           "min-fuel.json.bad-1, recomputing" in text
    assert (case.parent / "rk4_min-fuel.json.bad-1").read_text() == '{"method": "rk4", "objective": "min-'
    assert "NaN" in (ref.parent / "min-fuel.json.bad-1").read_text()
    provenance.check_case(case, "rk4", "min-fuel", "ipopt")
    provenance.check_reference(ref, "min-fuel")
    assert not list(out.rglob("*.tmp"))
    assert _rows(out) == _rows(reduced[1])  # the same answers again


def test_case_and_reference_for_another_problem_are_not_reused(reduced):
    """In process, no solve: the fingerprint sees a changed problem."""
    import dataclasses

    from compare.judge.reference import reference_config, stored_reference
    from compare.sweeps.study import _reusable, case_path, solver_function
    from compare.judge.validate import load_validation
    from ocp import load_problem
    from ocp.config import set_config_dir

    cfg, out = reduced
    set_config_dir(cfg)
    try:
        p = dataclasses.replace(load_problem(), T_max=4.0)
        _, opts = solver_function("ipopt")
        vcfg = load_validation()
        said = []
        ref = json.loads((out / "reference" / "min-fuel.json").read_text())
        fp = provenance.fingerprint(**provenance.case_parts(p, opts, vcfg, "rk4", "min-fuel", "ipopt", ref))
        path = case_path(out, "ipopt", "rk4", "min-fuel")
        assert _reusable(path, fp, "rk4", "min-fuel", "ipopt", said.append) is None
        assert "problem changed" in said[0]
        rfp = provenance.fingerprint(**provenance.reference_parts(p, opts, reference_config(), "min-fuel"))
        assert stored_reference(p, out, "min-fuel", rfp, opts, said.append) is None
        assert "problem changed" in said[1]
    finally:
        set_config_dir(None)
