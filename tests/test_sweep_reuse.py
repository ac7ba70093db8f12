"""The divert, adversarial and analysis sweeps on the one executor: the J_r study's cases and the divert
feasibility limit reused by the fingerprint rule (stale, failed and corrupt ones recomputed, corrupt ones set
aside), and a divert sweep giving the same records serially and on Dask."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import ocp
from compare.sweeps import adversarial, divert, jr_study
from compare.store import provenance, reuse
from compare import solvers
from compare.judge.validate import load_validation
from ocp import straight_line_guess
from ocp.transcription import Transcription

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def small():
    return dataclasses.replace(ocp.load_problem(), nodes=6)


@pytest.fixture(scope="module")
def start(small):
    """A J_r p = 2 start record (the format of a best-known record): the GL3 maximizer of the 6-node problem."""
    tr = Transcription(small, "gl3", objective="j_r-p2")
    S = solvers.get("ipopt")
    sol = S.solve(tr, straight_line_guess(small, 5.0, lateral_thrust=0.1), S.load_options())
    assert sol.success, sol.status
    return {"objective_name": "j_r-p2", "objective": sol.objective, "m_final": sol.m_final, "t_final": sol.t_final,
            "X": sol.X.tolist(), "U": sol.U.tolist(), "s": float(sol.s), "method": "gl3", "solver": "ipopt",
            "agreed": None}


def _no_solve(*_, **__):
    pytest.fail("a stored case that should be reused was solved again")


def test_jr_study_case_reuse_is_fingerprint_keyed(small, start, tmp_path, monkeypatch):
    vcfg, msgs = load_validation(), []
    recs = jr_study.run_jr_study(small, 2, tmp_path, start, vcfg, ["gl3"], force=False, progress=msgs.append,
                                    workers=0)
    path = jr_study.case_path(tmp_path, "ipopt", "gl3", "j_r-p2")
    stored = json.loads(path.read_text())
    assert recs[0]["success"] and stored["fingerprint"] == recs[0]["fingerprint"]
    assert stored["start_objective"] == start["objective"]
    opts = solvers.get("ipopt").load_options()

    with monkeypatch.context() as mp:  # the same setup: reused, not solved
        mp.setattr(jr_study, "jr_study_case", _no_solve)
        again = jr_study.run_jr_study(small, 2, tmp_path, start, vcfg, ["gl3"], force=False,
                                         progress=msgs.append, workers=0)
    assert again[0]["fingerprint"] == stored["fingerprint"] and any("reused" in m for m in msgs)

    # another start point (same objective value, other nodes): stale, naming the part that changed
    moved = dict(start, X=(np.array(start["X"]) * (1 + 1e-9)).tolist())
    fp = jr_study.jr_study_setup(small, "gl3", moved, vcfg, opts)
    said = []
    assert reuse.stored(path, fp, said.append) is None and "reference changed" in said[0]
    # other Ipopt options: stale
    fp = jr_study.jr_study_setup(small, "gl3", start, vcfg, {**opts, "ipopt": {**opts["ipopt"], "tol": 1e-7}})
    said = []
    assert reuse.stored(path, fp, said.append) is None and "options changed" in said[0]

    # a record without a fingerprint is stale, whatever it records
    fp = jr_study.jr_study_setup(small, "gl3", start, vcfg, opts)
    provenance.write_json(path, {k: v for k, v in stored.items() if k != "fingerprint"})
    said = []
    assert reuse.stored(path, fp, said.append) is None and "has no fingerprint" in said[0]

    # failed: never reused (and kept); corrupt: set aside; another scheme's record under this name: set aside
    provenance.write_json(path, {**stored, "status": "exception: boom", "success": False})
    assert reuse.stored(path, fp, print) is None and path.exists()
    path.write_text("{")
    with monkeypatch.context() as mp:  # the sweep itself recomputes it (here: a record of the attempt)
        mp.setattr(jr_study, "jr_study_case", lambda *a: {**stored, "status": "recomputed"})
        out = jr_study.run_jr_study(small, 2, tmp_path, start, vcfg, ["gl3"], force=False,
                                       progress=msgs.append, workers=0)
    assert out[0]["status"] == "recomputed" and (path.parent / f"{path.name}.bad-1").exists()
    assert any("set aside" in m for m in msgs)
    provenance.write_json(path, {**stored, "method": "rk4"})
    assert reuse.stored(path, fp, print, parse=lambda f: provenance.check_case(f, "gl3", "j_r-p2", "ipopt")) \
        is None and (path.parent / f"{path.name}.bad-2").exists()


def _limit_cfg(**limit):
    cfg = divert.load_divert()
    # lo feasible, hi beyond the initial glide-slope cone (rejected without a solve), one bisection step
    return {**cfg, "limit": {**cfg["limit"], "lo": 3.0, "hi": 21.0, "tol": 10.0, **limit}}


def test_limit_json_is_fingerprinted_and_reused_only_when_it_matches(tmp_path, monkeypatch):
    p = dataclasses.replace(ocp.load_problem(), nodes=8)
    cfg, msgs = _limit_cfg(), []
    rec = divert.find_limit(p, cfg, tmp_path, progress=msgs.append)
    path = tmp_path / "limit.json"
    assert rec["status"] == "bracketed" and rec["last_feasible"] == 12.0 and rec["first_infeasible"] == 21.0
    assert [s["distance"] for s in rec["steps"]] == [3.0, 21.0, 12.0]
    assert json.loads(path.read_text())["fingerprint"] == rec["fingerprint"]

    with monkeypatch.context() as mp:  # reused while the fingerprint matches
        mp.setattr(divert, "feasibility_limit", _no_solve)
        assert divert.find_limit(p, cfg, tmp_path, progress=msgs.append)["fingerprint"] == rec["fingerprint"]
    assert "reused" in msgs[-1]

    msgs.clear()  # another bracket tolerance: stale, recomputed
    again = divert.find_limit(p, _limit_cfg(tol=20.0), tmp_path, progress=msgs.append)
    assert "limit changed" in msgs[0] and [s["distance"] for s in again["steps"]] == [3.0, 21.0]

    msgs.clear()  # a bracket that does not hold: an error record (no exception), never reused
    bad = divert.find_limit(p, _limit_cfg(lo=21.0, hi=22.0), tmp_path, progress=msgs.append)
    assert bad["status"].startswith("error: limit.lo") and provenance.is_failed(bad)
    msgs.clear()
    divert.find_limit(p, _limit_cfg(lo=21.0, hi=22.0), tmp_path, progress=msgs.append)
    assert "ended in an error" in msgs[0]

    path.write_text('{"limit": "x"}')  # corrupt: set aside, recomputed
    msgs.clear()
    assert divert.find_limit(p, cfg, tmp_path, progress=msgs.append)["status"] == "bracketed"
    assert "set aside" in msgs[0] and (tmp_path / "limit.json.bad-1").exists()


def test_committed_limit_is_current_and_jr_study_cases_are_reused():
    from compare.judge.reference import load_reference

    p, vcfg, R = ocp.load_problem(), load_validation(), ROOT / "results"
    assert divert.stored_limit(p, divert.load_divert(), R / "divert", print)[0] is not None
    ref, opts = load_reference(R, "j_r-p3"), solvers.get("ipopt").load_options()
    files = sorted((R / "adversarial" / "ipopt" / "cases").glob("*_j_r-p3.json"))
    assert len(files) == 14
    for f in files:
        m = f.stem.split("_")[0]
        fp = jr_study.jr_study_setup(p, m, ref, vcfg, opts)
        assert reuse.stored(f, fp, print, parse=lambda f, m=m: provenance.check_case(f, m, "j_r-p3", "ipopt")) \
            is not None, f


TIMING = {"load_average_1min", "transcription_build_s", "cold_s", "build_s", "wall_s", "wall_min_s", "wall_max_s",
          "eval_s", "other_s", "eval_min_s", "eval_max_s", "executor", "fingerprint", "solver_stats"}


def test_divert_sweep_serial_and_on_dask_give_the_same_records(tmp_path):
    p = dataclasses.replace(ocp.load_problem(), nodes=8)
    cfg = divert.load_divert()
    sites = [{"site": "D1", "distance": 3.0}, {"site": "D2", "distance": 6.0}]
    args = (p, cfg)
    serial = divert.sweep(*args, tmp_path / "serial", ["ipopt"], ["rk4"], sites, repeats=1, progress=lambda *_: None,
                          workers=0)
    dask = divert.sweep(*args, tmp_path / "dask", ["ipopt"], ["rk4"], sites, repeats=1, progress=lambda *_: None,
                        workers=1)  # one worker process: the cases cross a process boundary, as on a cluster
    assert [r["feasible"] for r in serial] == [True, True]
    for a, b in zip(serial, dask):
        assert {k: v for k, v in a.items() if k not in TIMING} == {k: v for k, v in b.items() if k not in TIMING}
        assert a["fingerprint"] == b["fingerprint"]
    assert serial[0]["executor"] == {"where": "serial, in this process", "workers": 1, "cases_in_sweep": 2,
                                     "at_once": 1}
    assert dask[0]["executor"] == {"where": "Dask LocalCluster, 1 worker process x 1 thread", "workers": 1,
                                   "cases_in_sweep": 2, "at_once": 1}
    assert divert.concurrency(3, None, 2)["at_once"] == 2 and divert.concurrency(2, None, 5)["at_once"] == 2
    assert divert.concurrency(None, "tcp://h:1", 5)["at_once"] is None  # a cluster's size is its own


def test_divert_report_command_names_what_the_report_covers():
    """Not the subset a run typed, nor where its cases ran: the report covers every case stored."""
    cfg = divert.load_divert()
    every = {(x["site"], m, s): {} for x in cfg["sites"] for m in cfg["methods"] for s in cfg["solvers"]}
    assert divert.summary_command(cfg, every, [], divert.OUT) == "python -m compare divert"
    some = {k: v for k, v in every.items() if k[1] in ("gl2", "rk4") and k[2] == "ipopt" and k[0] != "D2"}
    assert divert.summary_command(cfg, some, ["ipopt:phase1.enabled=false"], Path("elsewhere")) == (
        "python -m compare divert --solver ipopt --methods rk4,gl2 --sites D1,D3,D4,D5,D6 "
        "--option ipopt:phase1.enabled=false --out elsewhere")
