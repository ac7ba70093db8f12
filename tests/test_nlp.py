"""The NLP family on real Ipopt solves of reduced cases."""
import dataclasses
import math
import time

import numpy as np
import pytest

import nlp
from ocp.map_replay import through_map
from ocp import ConfigError, load_problem, straight_line_guess
from ocp.transcription import Transcription


@pytest.fixture(scope="module")
def problem():
    return load_problem()


@pytest.fixture(scope="module")
def options():
    return nlp.load_options()


@pytest.fixture(scope="module")
def rk4_min(problem, options):
    tr = Transcription(problem, "rk4", objective="min-fuel")
    X, U, s = straight_line_guess(problem, 5.0)
    U[:, 2] = 0.1
    return tr, nlp.solve(tr, guess=(X, U, s), options=options)


def test_rk4_min_fuel_converges_to_a_feasible_minimizer(problem, rk4_min):
    tr, sol = rk4_min
    assert sol.success, sol.status
    assert sol.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert sol.stats["max_violation"] < 1e-7
    # a physically sensible landing: fuel burned, within the time bounds, dry mass respected
    assert problem.m_dry < sol.m_final < problem.m_wet
    assert problem.s_min <= sol.t_final <= problem.s_max
    # the answer satisfies the discrete dynamics: replaying its controls through rk4's own map lands on it
    rep = through_map(tr, sol.U, sol.s)
    assert np.max(np.abs(rep.X_nodes - sol.X)) < 1e-6
    # boundary conditions hold exactly (fixed variables)
    assert np.allclose(sol.X[0], problem.x_init)
    assert np.allclose(sol.X[-1, 1:4], problem.r_final) and np.allclose(sol.X[-1, 4:7], problem.v_final)


def test_statistics_are_recorded(rk4_min):
    _, sol = rk4_min
    st = sol.stats
    for key in ("status", "iterations", "wall_s", "eval_s", "other_s", "build_s", "max_violation", "phases"):
        assert key in st, key
    assert st["iterations"] > 0 and st["wall_s"] > 0
    assert 0 < st["eval_s"] <= st["solver_wall_s"]
    assert [p["phase"] for p in st["phases"]] == ["phase1", "phase2"]
    d = sol.to_dict()
    assert d["versions"]["casadi"] and d["options"]["ipopt"]["tol"] == 1e-8


def test_planar_guess_stays_planar_and_symmetry_breaking_finds_a_better_minimizer(problem, options, rk4_min):
    # The problem is mirror-symmetric in z; a planar start keeps Ipopt in the plane, where the min-fuel
    # stationary point is a saddle. The lateral-thrust start leaves the plane and lands more mass.
    _, sol3d = rk4_min
    tr = Transcription(problem, "rk4", objective="min-fuel")
    X, U, s = straight_line_guess(problem, 5.0)
    planar = nlp.solve(tr, guess=(X, U, s), options=options)
    assert np.max(np.abs(planar.X[:, 3])) == 0.0
    assert np.max(np.abs(sol3d.X[:, 3])) > 1e-3
    assert sol3d.m_final > planar.m_final + 1e-4


def test_warm_start_from_a_minimizer_stays_there(problem, options, rk4_min):
    tr, sol = rk4_min
    again = nlp.solve(tr, guess=sol, options=options, warm=True)
    assert again.success
    assert [p["phase"] for p in again.stats["phases"]] == ["phase2"]
    assert abs(again.objective - sol.objective) < 1e-7
    assert np.max(np.abs(again.X - sol.X)) < 1e-4


def test_failure_is_a_result_not_an_exception(problem, options):
    tr = Transcription(problem, "rk4", objective="min-fuel")
    X, U, s = straight_line_guess(problem, 5.0)
    X[3, 2] = np.nan
    sol = nlp.solve(tr, guess=(X, U, s), options=options)
    assert not sol.success and sol.status == "nonfinite_guess"
    tight = nlp.load_options(**{"phase1.max_iter": 2, "phase2.max_iter": 1})
    X, U, s = straight_line_guess(problem, 5.0)
    sol = nlp.solve(tr, guess=(X, U, s), options=tight)
    assert not sol.success and "Maximum_Iterations" in sol.status


def test_multistart_is_deterministic_and_breaks_symmetry(problem, options):
    tr = Transcription(problem, "rk4", objective="min-fuel")
    gs = nlp.guesses(tr, options)
    assert len(gs) == len(options["multistart"]["s"]) * len(options["multistart"]["lateral_thrust"])
    again = nlp.guesses(tr, options)
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(gs, again))
    for _, z in gs:
        d = tr.unpack(z)
        assert np.all(d["U"][:, 2] != 0.0)


def test_lifted_scheme_solves(problem, options):
    tr = Transcription(problem, "gl2", objective="min-fuel")
    X, U, s = straight_line_guess(problem, 5.0)
    U[:, 2] = 0.1
    sol = nlp.solve(tr, guess=(X, U, s), options=options)
    assert sol.success, sol.status
    assert sol.Y.size == tr.n_z - tr.ix_Y
    # gl2 keeps |q| = 1 at the nodes up to the constraint tolerance
    assert np.max(np.abs(np.linalg.norm(sol.X[:, 7:11], axis=1) - 1)) < 1e-6


def test_bad_options_name_the_key():
    with pytest.raises(ConfigError, match="ipopt.tol"):
        nlp.load_options(**{"ipopt.tol": -1.0})
    with pytest.raises(ConfigError, match="multistart.s"):
        nlp.load_options(**{"multistart.s": []})
    with pytest.raises(ConfigError, match="phase1.hessian_approximation"):
        nlp.load_options(**{"phase1.hessian_approximation": "bfgs"})


def test_planar_min_fuel_stationary_point_is_a_saddle(problem):
    """The finding behind the symmetry-breaking multi-start: at the planar rk4 min-fuel KKT point the
    Hessian of the Lagrangian, reduced to the null space of the active constraints, has negative
    eigenvalues, and their eigenvectors are purely out of plane."""
    import casadi as ca

    tr = Transcription(problem, "rk4", objective="min-fuel")
    S = ca.nlpsol("S", "ipopt", {"x": tr.z, "f": tr.f, "g": tr.g},
                  {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                   "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": 3000})
    X, U, s = straight_line_guess(problem, 5.0)
    r = S(x0=tr.pack(X, U, s), lbx=tr.lbz, ubx=tr.ubz, lbg=tr.lbg, ubg=tr.ubg)
    assert S.stats()["return_status"] == "Solve_Succeeded"
    z, lam = r["x"].full().ravel(), r["lam_g"].full().ravel()
    d = tr.unpack(z)
    assert np.max(np.abs(d["X"][:, 3])) == 0.0  # planar
    free = np.where(tr.lbz != tr.ubz)[0]
    active = np.concatenate([np.arange(tr.n_dyn), tr.n_dyn + np.where(np.abs(lam[tr.n_dyn:]) > 1e-6)[0]])
    J = tr.function("jac_g")(z).full()[active][:, free]
    _, sv, vt = np.linalg.svd(J)
    Z = vt[(sv > 1e-9 * sv[0]).sum():].T
    ls = ca.SX.sym("l", tr.g.shape[0])
    H = ca.Function("H", [tr.z, ls], [ca.hessian(tr.f + ca.dot(ls, tr.g), tr.z)[0]])(z, lam).full()
    ev, V = np.linalg.eigh(Z.T @ H[np.ix_(free, free)] @ Z)
    assert ev[0] < -1e-4, ev[:3]
    direction = np.zeros(tr.n_z)
    direction[free] = Z @ V[:, 0]
    dd = tr.unpack(direction)
    out = np.r_[dd["X"][:, [3, 6, 7, 8, 11, 12]].ravel(), dd["U"][:, 2]]
    assert np.linalg.norm(out) > 0.999


@pytest.mark.parametrize("family", ["ipopt", "fatrop"])
def test_wall_time_is_the_solve_alone_and_the_build_is_apart(family):
    """ocp/solver.py's contract: wall_s is the solve, build_s the solver objects a transcription's first
    solve builds. Counted in both, the two added up to more than the call took (Fatrop's closed-loop
    re-plans, each on a fresh transcription, were judged late for their build)."""
    from compare import solvers

    p = dataclasses.replace(load_problem(), nodes=6)
    tr = Transcription(p, "rk4", objective="min-fuel")
    S = solvers.get(family)
    t0 = time.perf_counter()
    sol = S.solve(tr, straight_line_guess(p, 5.0, lateral_thrust=0.1), S.load_options())
    elapsed = time.perf_counter() - t0
    st = sol.stats
    assert sol.success and st["build_s"] > 0
    assert st["solver_wall_s"] <= st["wall_s"] and st["wall_s"] + st["build_s"] <= elapsed
    again = S.solve(tr, straight_line_guess(p, 5.0, lateral_thrust=0.1), S.load_options())
    assert again.stats["build_s"] == 0.0
