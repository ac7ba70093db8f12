"""SCvx: real solves on reduced grids, the NLP cross-check, failure paths and configuration."""
from __future__ import annotations

import dataclasses

import casadi as ca
import cvxpy as cp
import numpy as np
import pytest

import scvx
from ocp.config import ConfigError
from ocp.problem import load_problem, straight_line_guess
from ocp.solution import Solution
from ocp.transcription import OBJECTIVES, Transcription
from scvx.conic import ClarabelSubproblem
from scvx.build import cached_subproblems, subproblem_for
from scvx.state import HISTORY_KEYS
from scvx.subproblem import CvxpySubproblem, all_finite

STATS_KEYS = ("status", "iterations", "wall_s", "build_s", "time_in_clarabel_s", "time_outside_clarabel_s",
              "objective", "max_dyn_violation", "m_final", "t_final")


@pytest.fixture(scope="module")
def problem8():
    return dataclasses.replace(load_problem(), nodes=8)


@pytest.fixture(scope="module")
def rk4_8(problem8):
    return Transcription(problem8, "rk4")


@pytest.fixture(scope="module")
def rk4_8_solution(rk4_8):
    return scvx.solve_from(rk4_8)


# Ipopt warm-started at the SCvx answer: a cold barrier start (mu_init = 0.1, bound push) first moves
# 0.1 away from any point and may then settle at a neighbouring minimizer of this multimodal problem;
# started warm it stays at a KKT point it accepts, which is what this test asks of SCvx.
IPOPT_WARM = {"ipopt.mu_init": 1e-9, "ipopt.warm_start_init_point": "yes", "ipopt.bound_push": 1e-12,
              "ipopt.bound_frac": 1e-12}


def test_converges_to_the_ipopt_kkt_point(rk4_8, rk4_8_solution):
    t, sol = rk4_8, rk4_8_solution
    opts = scvx.load_options()
    assert sol.status == "converged" and sol.success
    assert sol.stats["max_dyn_violation"] <= opts.feas_tol
    z0 = t.pack(sol.X, sol.U, sol.s, sol.Y)
    nlp = ca.nlpsol("S", "ipopt", {"x": t.z, "f": t.f, "g": t.g},
                    {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.max_iter": 500, **IPOPT_WARM})
    r = nlp(x0=z0, lbx=t.lbz, ubx=t.ubz, lbg=t.lbg, ubg=t.ubg)
    assert nlp.stats()["return_status"] == "Solve_Succeeded"
    f_ipopt = float(r["f"])
    assert abs(f_ipopt - sol.objective) <= 1e-4 * abs(f_ipopt)
    X_ipopt = t.unpack(np.array(r["x"]).ravel())["X"]
    assert np.max(np.abs(X_ipopt - sol.X)) <= 1e-3


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_every_objective_returns_a_full_solution(problem8, objective):
    t = Transcription(problem8, "rk4", objective=objective)
    sol = scvx.solve_from(t, options={"max_iter": 60})
    assert isinstance(sol, Solution) and sol.solver == "scvx" and sol.objective_name == objective
    for key in STATS_KEYS:
        assert key in sol.stats
    assert sol.stats["iterations"] == len(sol.history) >= 1
    for rec in sol.history:
        assert set(HISTORY_KEYS) <= set(rec)
    assert sol.stats["time_in_clarabel_s"] > 0 and sol.stats["wall_s"] >= sol.stats["time_in_clarabel_s"] * 0.5
    assert sol.transcription == t.describe() and sol.options["lam"] > 0
    assert sol.status in ("converged", "max_iterations")
    if objective != "max-fuel":
        assert sol.status == "converged"
    if sol.success:
        assert sol.stats["max_dyn_violation"] <= sol.options["feas_tol"]


def test_lifted_scheme_converges(problem8, rk4_8_solution):
    t = Transcription(problem8, "gl2")
    assert t.n_z > t.ix_Y  # stages are variables
    sol = scvx.solve_from(t)
    assert sol.status == "converged"
    assert sol.stats["max_dyn_violation"] <= sol.options["feas_tol"]
    assert sol.Y.size == t.n_z - t.ix_Y
    assert abs(sol.m_final - rk4_8_solution.m_final) < 1e-2  # a different scheme, the same landing


def test_nan_guess_is_a_failed_solution_not_an_exception(rk4_8, problem8):
    X, U, s = straight_line_guess(problem8, 5.0)
    U = U.copy()
    U[2, 1] = np.nan
    sol = scvx.solve_from(rk4_8, guess=(X, U, s))
    assert not sol.success and sol.status == "nonfinite_linearization"
    assert sol.history[-1]["solver_status"].startswith("not solved")
    z = rk4_8.pack(X, np.nan_to_num(U), s)
    z[rk4_8.ix_s] = np.nan
    sol = scvx.solve_from(rk4_8, guess=z)
    assert sol.status == "nonfinite_linearization"


def test_a_nonfinite_curvature_block_is_caught_before_clarabel(rk4_8):
    """The finite check covers the model's quadratic part and gradient, not only the linearization: a
    Hessian can be NaN where the Jacobian is finite."""
    from scvx.models import model_for
    from scvx.solver import start_state
    from scvx.state import IterationRecord
    from scvx.step import model_values

    o = scvx.load_options()  # the default: second-order
    L, _, _ = subproblem_for(rk4_8, o)
    st, _ = start_state(rk4_8, L, model_for(o), None, o)
    vals = model_values(L, st, model_for(o), o, IterationRecord(iteration=1, objective=0.0, radius=st.eta, defect_inf=0.0,
                                            lambda_scale=1.0))
    assert all_finite(vals) and any(B is not None for B in vals["H_blocks"])
    for key in ("H_blocks", "q_free"):
        bad = dict(vals)
        if key == "H_blocks":
            k = next(i for i, B in enumerate(vals["H_blocks"]) if B is not None)
            bad[key] = [B.copy() if B is not None else None for B in vals["H_blocks"]]
            bad[key][k][0, 0] = np.nan
        else:
            bad[key] = vals[key].copy()
            bad[key][0] = np.inf
        assert not all_finite(bad), key


def test_zero_thrust_guess_is_lifted_to_t_min(rk4_8, problem8, rk4_8_solution):
    X, U, s = straight_line_guess(problem8, 5.0)
    sol = scvx.solve_from(rk4_8, guess=(X, np.zeros_like(U), s))  # d||T||/dT would be NaN at T = 0
    assert "thrust raised to T_min" in sol.guess
    assert sol.status == "converged"


def test_too_small_lambda_is_raised_until_the_penalty_is_exact(rk4_8, rk4_8_solution):
    sol = scvx.solve_from(rk4_8, options={"lam": 0.05})  # far below the multipliers: the model runs away
    assert sol.status == "converged" and sol.stats["penalty_increases"] >= 1
    assert sol.stats["lambda_final"] > 0.05 and sol.history[-1]["lambda_scale"] > 1
    assert sol.stats["max_dyn_violation"] <= sol.options["feas_tol"]


def test_bad_knobs_raise_config_errors_naming_the_key(tmp_path):
    with pytest.raises(ConfigError, match=r"trust_region\.rho1"):
        scvx.load_options(rho0=0.5, rho1=0.4)
    with pytest.raises(ConfigError, match=r"penalty\.lambda"):
        scvx.load_options(lam=-1.0)
    with pytest.raises(ConfigError, match=r"trust_region\.shrink"):
        scvx.load_options(**{"trust_region.shrink": 1.5})
    with pytest.raises(ConfigError, match="lamda"):
        scvx.load_options(lamda=3.0)
    with pytest.raises(ConfigError, match=r"clarabel\.tol_fees"):
        scvx.load_options(clarabel={"tol_fees": 1e-8})
    bad = tmp_path / "scvx.toml"
    bad.write_text((scvx.options.config_path("scvx.toml")).read_text() + "\n[extra]\nknob = 1\n")
    with pytest.raises(ConfigError, match=r"extra"):
        scvx.load_options(bad)
    o = scvx.load_options(lam=7.0, **{"trust_region.eta0": 0.5})
    assert o.lam == 7.0 and o.eta0 == 0.5


def test_clarabel_failure_shrinks_the_radius_and_recovers(rk4_8, rk4_8_solution, monkeypatch):
    real = ClarabelSubproblem.solve
    calls = {"n": 0}

    def flaky(self, settings):
        calls["n"] += 1
        if calls["n"] == 1:
            raise cp.error.SolverError("forced failure")
        return real(self, settings)

    monkeypatch.setattr(ClarabelSubproblem, "solve", flaky)
    sol = scvx.solve_from(rk4_8)
    o = sol.options
    first = sol.history[0]
    assert first["solver_status"].startswith("SolverError") and not first["accepted"]
    assert first["radius_next"] == pytest.approx(o["eta0"] * o["shrink"])
    assert sol.history[1]["radius"] == pytest.approx(o["eta0"] * o["shrink"])
    assert sol.status == "converged"
    assert abs(sol.m_final - rk4_8_solution.m_final) < 1e-3


@pytest.mark.parametrize("tr_norm", ["inf", "2"])
def test_direct_backend_matches_the_cvxpy_dpp_problem(tr_norm):
    # the cvxpy back-end takes first-order SCvx only (its model has no quadratic part)
    t = Transcription(dataclasses.replace(load_problem(), nodes=5), "rk4")
    direct = scvx.solve_from(t, options={**scvx.FIRST_ORDER, "tr_norm": tr_norm})
    via_cvxpy = scvx.solve_from(t, options={**scvx.FIRST_ORDER, "backend": "cvxpy", "tr_norm": tr_norm})
    _, sub, _ = subproblem_for(t, scvx.load_options(**scvx.FIRST_ORDER, backend="cvxpy", tr_norm=tr_norm))
    assert isinstance(sub, CvxpySubproblem) and sub.problem.is_dcp(dpp=True)
    assert direct.status == via_cvxpy.status == "converged"
    assert direct.m_final == pytest.approx(via_cvxpy.m_final, abs=1e-6)
    assert np.max(np.abs(direct.X - via_cvxpy.X)) < 1e-4
    assert len(cached_subproblems(t)) == 2  # one subproblem per back-end, built once


def test_build_once(rk4_8, rk4_8_solution):
    cache = dict(cached_subproblems(rk4_8))
    again = scvx.solve_from(rk4_8)
    assert cached_subproblems(rk4_8) == cache and again.stats["build_s"] == rk4_8_solution.stats["build_s"]
    assert again.m_final == pytest.approx(rk4_8_solution.m_final, abs=1e-9)
    assert not hasattr(rk4_8, "_scvx_cache")  # the family owns its cache, not the shared Transcription


def test_a_solve_does_not_depend_on_the_transcriptions_earlier_solves(problem8):
    """Clarabel is set up anew at every solve, at a point of the solve's own options: rk4 max-fuel from
    s = 10 (second-order + Anderson) repeats its iterates on a transcription first solved from s = 14
    with s_guess = 14. With one set-up shared by the transcription's solves the second took 90
    iterations instead of 62."""
    o = scvx.load_options(**{**scvx.FIRST_ORDER, "algorithm": "second-order", "acceleration": "anderson",
                             "max_iter": 300})
    fresh = Transcription(problem8, "rk4", objective="max-fuel")
    used = Transcription(problem8, "rk4", objective="max-fuel")
    g10, g14 = (straight_line_guess(problem8, s, lateral_thrust=0.1) for s in (10.0, 14.0))
    a = scvx.solve_from(fresh, g10, o)
    scvx.solve_from(used, g14, o.replace(s_guess=14.0))
    b = scvx.solve_from(used, g10, o)
    assert a.status == b.status == "converged" and a.stats["iterations"] == b.stats["iterations"] == 62
    assert np.array_equal(a.X, b.X)


def test_multistart_breaks_the_mirror_symmetry_and_keeps_the_best():
    p = load_problem()
    t = Transcription(p, "rk4", objective="min-fuel")
    opts = scvx.load_options(multistart_s=[5.0], multistart_lateral=[0.0, 0.1])
    sol = scvx.solve(t, options=opts)
    starts = sol.stats["starts"]
    assert [s["guess"] for s in starts] == ["line(s=5, Tz=0)", "line(s=5, Tz=0.1)"]
    planar, lateral = starts
    # the planar start stays in the plane (a saddle); the lateral one lands more mass, and is kept
    assert sol.success and sol.guess == "line(s=5, Tz=0.1)"
    assert -lateral["objective"] > -planar["objective"] + 1e-4
    assert np.max(np.abs(sol.X[:, 3])) > 1e-3
