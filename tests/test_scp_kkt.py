"""The SCP table's own-KKT-point column: t_f recovered from stored nodes, the Ipopt warm check, its cache."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import scvx
from compare.judge import kkt
from compare.sweeps import scp
from compare import solvers
from compare.judge.validate import load_validation
from ocp.problem import load_problem, straight_line_guess
from ocp.transcription import Transcription


@pytest.fixture(scope="module")
def problem8():
    return dataclasses.replace(load_problem(), nodes=8)


@pytest.mark.parametrize("method", ["rk4", "gl2"])  # explicit, and lifted stages recovered with s
def test_s_is_recovered_from_a_converged_scvx_answer(problem8, method):
    t = Transcription(problem8, method, objective="min-fuel")
    sol = scvx.solve_from(t, None, scvx.load_options())
    assert sol.status == "converged"
    s, Y, defect = kkt.recover_s(t, sol.X, sol.U)
    assert abs(s - sol.s) <= 1e-8 * sol.s
    # the nodes hold the dynamics with the recovered (s, Y) as well as with the solver's own
    assert defect <= max(kkt.defect_inf(t, sol.X, sol.U, sol.s, sol.Y), 1e-12) * 1.01
    assert Y.shape == sol.Y.shape


def test_nodes_off_the_dynamics_are_not_given_a_t_f(problem8):
    """A record whose nodes no s reconciles with the dynamics keeps its KKT columns None, with the reason."""
    t = Transcription(problem8, "rk4", objective="min-fuel")
    X, U, _ = straight_line_guess(problem8, 5.0, lateral_thrust=0.1)
    rec = {"method": "rk4", "objective": "min-fuel", "best_X": X.tolist(), "best_U": U.tolist(),
           "best_objective": -float(X[-1, 0])}
    out, changed = scp.kkt_columns(rec, problem8, load_validation())
    assert changed and out["best_s_recovered"] and out["best_s_defect"] > kkt.RECOVERY_DEFECT_TOL
    assert out["kkt_node_distance"] is None and out["kkt_within"] is None and out["kkt_status"] is None
    assert "not recoverable" in out["kkt_reason"]
    assert kkt.recover_s(t, X, U)[2] == out["best_s_defect"]


def test_an_ipopt_answer_is_at_its_own_kkt_point_and_the_check_is_stored(problem8):
    """A record holding Ipopt's own answer (without its t_f, as a legacy record): t_f recovered, Ipopt warm
    from it stays put, the mark holds; the second pass reuses the stored check (no solve, nothing changes)."""
    t = Transcription(problem8, "rk4", objective="min-fuel")
    ip = solvers.get("ipopt").solve(t, straight_line_guess(problem8, 5.0, lateral_thrust=0.1))
    assert ip.success
    rec = {"method": "rk4", "objective": "min-fuel", "best_X": ip.X.tolist(), "best_U": ip.U.tolist(),
           "best_objective": ip.objective}
    vcfg = load_validation()
    out, changed = scp.kkt_columns(rec, problem8, vcfg)
    assert changed and out["best_s_recovered"] and abs(out["best_s"] - ip.s) <= 1e-8 * ip.s
    assert out["kkt_status"] == "Solve_Succeeded" and out["kkt_reason"] is None
    assert out["kkt_node_distance"] <= 1e-6 and out["kkt_objective_gap"] <= 1e-9
    assert out["kkt_within"] is True
    again, changed = scp.kkt_columns(out, problem8, vcfg)
    assert not changed and again is out
    # a tighter tolerance only re-marks the stored distance
    strict, changed = scp.kkt_columns(out, problem8, {**vcfg, "kkt_node_tol": out["kkt_node_distance"] / 2})
    assert changed and strict["kkt_within"] is False and strict["kkt_iterations"] == out["kkt_iterations"]
