"""compare.judge.replay: open loop through the continuous dynamics, and through each scheme's own map."""
import time

import numpy as np
import pytest

from compare.judge.replay import (MapReplay, Replay, ReplayError, eps_ol, node_defects, open_loop,
                            quaternion_drift, through_map)
from ocp import load_problem, straight_line_guess
from ocp.map_replay import interval_functions
from ocp.methods import ALL_IDS
from ocp.transcription import Transcription

MINIMAL = ("trbdf2", "gl2", "lobatto3a", "gl3")


@pytest.fixture(scope="module")
def problem():
    return load_problem()


@pytest.fixture(scope="module")
def guess(problem):
    X, U, s = straight_line_guess(problem, 6.0)
    return X, U, s


@pytest.fixture(scope="module")
def lateral(problem, guess):
    """Controls with lateral (body y, z) thrust, so the vehicle rotates about two axes."""
    _, U, s = guess
    U = U.copy()
    k = np.arange(problem.intervals)
    U[:, 1] = 0.25 * np.sin(2 * np.pi * k / problem.intervals)
    U[:, 2] = 0.15 * np.cos(2 * np.pi * k / problem.intervals)
    return U, s


@pytest.fixture(scope="module")
def trans(problem):
    cache = {}

    def get(method, **kw):
        key = (method, tuple(sorted(kw.items())))
        if key not in cache:
            cache[key] = Transcription(problem, method, **kw)
        return cache[key]

    return get


@pytest.fixture(scope="module")
def reference(problem, guess):
    _, U, s = guess
    return open_loop(problem, U, s, rtol=1e-12, atol=1e-12)


# --- (a) accurate maps agree with the continuous dynamics -------------------------------------------
def test_accurate_maps_agree_with_open_loop(trans, guess, reference):
    _, U, s = guess
    err = {}
    for m in ("dop853", "gl3", "rk4"):
        rep = through_map(trans(m), U, s)
        assert isinstance(rep, MapReplay) and rep.converged
        err[m] = np.max(np.abs(rep.X_nodes - reference.X_nodes))
    # measured: dop853 ~1e-9, gl3 ~6e-8, rk4 ~4e-4 (h s = 6/14 per step)
    assert err["dop853"] < 1e-8
    assert err["gl3"] < 1e-6
    assert err["rk4"] > 1e-5 > 100 * err["dop853"]


def test_through_map_reuses_its_functions(problem, guess):
    # Behaviour, not timing: the per-interval Newton functions are built once and reused.
    _, U, s = guess
    tr = Transcription(problem, "gl3")
    first = through_map(tr, U, s)
    cache = interval_functions(tr)
    again = through_map(tr, U, s)
    assert interval_functions(tr) is cache and not hasattr(tr, "_replay_cache")
    assert np.array_equal(first.X_nodes, again.X_nodes)


# --- (b) the map satisfies its own dynamics equations -----------------------------------------------
def _g_dyn_residual(tr, rep, U, s):
    z = tr.pack(rep.X_nodes, U, s, rep.Y)
    return float(np.max(np.abs(tr.function("g_dyn")(z).full())))


@pytest.mark.parametrize("method", ALL_IDS)
def test_map_satisfies_own_equations(trans, guess, method):
    _, U, s = guess
    tr = trans(method)
    rep = through_map(tr, U, s)
    assert rep.converged and rep.max_residual <= 1e-12
    assert rep.X_nodes.shape == (tr.N, 14) and rep.Y.size == sum(tr.lift_per_interval)
    assert np.all(np.isfinite(rep.X_nodes)) and np.all(np.isfinite(rep.Y))
    assert _g_dyn_residual(tr, rep, U, s) <= 1e-10
    assert rep.newton_iterations.shape == (tr.K,) and rep.newton_iterations.max() <= 6
    np.testing.assert_array_equal(rep.X_nodes[0], tr.problem.x_init)


@pytest.mark.parametrize("method", MINIMAL)
def test_minimal_lifting_is_the_same_map(trans, guess, method):
    _, U, s = guess
    paper, minimal = trans(method), trans(method, lifting="minimal")
    assert minimal.n_z < paper.n_z
    rp, rm = through_map(paper, U, s), through_map(minimal, U, s)
    assert _g_dyn_residual(minimal, rm, U, s) <= 1e-10
    assert np.max(np.abs(rp.X_nodes - rm.X_nodes)) <= 1e-10


# --- (c) quadratic invariant ||q|| = 1 ---------------------------------------------------------------
def test_gauss_maps_preserve_quaternion_norm(trans, lateral):
    U, s = lateral
    drift = {}
    for m in ("gl1", "gl2", "gl3", "rk4", "lobatto3a"):
        rep = through_map(trans(m), U, s)
        # the attitude really moves, about both pitch and yaw axes
        assert np.all(np.abs(rep.X_nodes[:, 12:14]).max(axis=0) > 1e-2), m
        drift[m] = np.max(np.abs(quaternion_drift(rep.X_nodes)))
    for m in ("gl1", "gl2", "gl3"):
        assert drift[m] <= 1e-12, (m, drift[m])
    for m in ("rk4", "lobatto3a"):
        assert drift[m] > 1e-12, (m, drift[m])


def test_open_loop_preserves_quaternion_norm_to_tolerance(problem, lateral):
    U, s = lateral
    rep = open_loop(problem, U, s)
    assert np.max(np.abs(rep.X[:, 11:14])) > 1e-2
    assert np.max(np.abs(quaternion_drift(rep.X))) < 1e-8


# --- (d) the open loop itself ------------------------------------------------------------------------
def test_open_loop_converged_in_tolerance(problem, guess, reference):
    _, U, s = guess
    rep = open_loop(problem, U, s)
    assert isinstance(rep, Replay) and rep.method == "DOP853" and rep.nfev > 0
    assert (rep.rtol, rep.atol) == (1e-10, 1e-10)
    assert np.linalg.norm(rep.r_final - reference.r_final) < 1e-8
    np.testing.assert_array_equal(rep.r_final, rep.X_nodes[-1, 1:4])


def test_open_loop_nodes_and_samples(problem, guess):
    _, U, s = guess
    d = 7
    rep = open_loop(problem, U, s, dense_points=d)
    K = problem.intervals
    np.testing.assert_array_equal(rep.X_nodes[0], problem.x_init)
    assert rep.X_nodes.shape == (K + 1, 14)
    assert rep.X.shape == (K * (d - 1) + 1, 14) and rep.t.shape == (rep.X.shape[0],)
    # every node is a sample of the dense trajectory (the state is carried across restarts)
    np.testing.assert_array_equal(rep.X[:: d - 1], rep.X_nodes)
    np.testing.assert_allclose(rep.t[:: d - 1], s * np.linspace(0, 1, K + 1), rtol=0, atol=1e-14)
    assert np.all(np.diff(rep.t) > 0) and rep.t[-1] == pytest.approx(s)


def test_open_loop_holds_each_control_on_its_interval(problem, lateral):
    # m' = -alpha |T_k| - beta is constant on each interval, so node masses are known in closed form;
    # an integrator run across a node (or a control shifted by one interval) would miss them.
    U, s = lateral
    rep = open_loop(problem, U, s)
    h = problem.h
    mdot = -problem.alpha_mdt * np.linalg.norm(U, axis=1) - problem.beta_mdt
    m_exact = problem.x_init[0] + np.concatenate([[0.0], np.cumsum(s * h * mdot)])
    np.testing.assert_allclose(rep.X_nodes[:, 0], m_exact, rtol=0, atol=1e-12)


def test_eps_ol_and_node_defects(problem, trans, guess, reference):
    _, U, s = guess
    eps, rep = eps_ol(problem, reference.X_nodes, U, s)
    assert eps < 1e-8 and isinstance(rep, Replay)
    X_rk4 = through_map(trans("rk4"), U, s).X_nodes
    eps4, _ = eps_ol(problem, X_rk4, U, s)
    assert eps4 == pytest.approx(np.linalg.norm(reference.r_final - X_rk4[-1, 1:4]), rel=1e-6)
    assert eps4 > 1e-5

    own = node_defects(problem, reference.X_nodes, U, s, rtol=1e-12, atol=1e-12)
    assert own.state.shape == (problem.intervals,) and own.state.max() < 1e-9
    d4 = node_defects(problem, X_rk4, U, s, rtol=1e-12, atol=1e-12)
    d8 = node_defects(problem, through_map(trans("dop853"), U, s).X_nodes, U, s, rtol=1e-12, atol=1e-12)
    assert np.all(d4.position <= d4.state + 1e-15)
    assert d4.state.max() > 1e-6 > 1e-2 * d4.state.max() > d8.state.max()


# --- (e) bad inputs ------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, field", [
    ({"U": np.ones((3, 3))}, "U"),
    ({"U": "nan"}, "U"),
    ({"s": 0.0}, "s"),
    ({"s": -2.0}, "s"),
    ({"s": float("inf")}, "s"),
    ({"rtol": 1e-5}, "rtol"),
    ({"rtol": 0.0}, "rtol"),
    ({"atol": -1e-9}, "atol"),
    ({"atol": float("nan")}, "atol"),
    ({"x0": np.zeros(13)}, "x0"),
    ({"dense_points": 1}, "dense_points"),
])
def test_open_loop_rejects_bad_inputs(problem, guess, kw, field):
    _, U, s = guess
    if isinstance(kw.get("U"), str):
        bad = U.copy()
        bad[2, 1] = np.nan
        kw = {"U": bad}
    args = {"U": U, "s": s, **kw}
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        open_loop(problem, **args)


@pytest.mark.parametrize("kw, field", [
    ({"U": np.ones((14, 2))}, "U"),
    ({"s": float("nan")}, "s"),
    ({"tol": 1e-3}, "tol"),
    ({"max_newton": 0}, "max_newton"),
])
def test_through_map_rejects_bad_inputs(trans, guess, kw, field):
    _, U, s = guess
    args = {"U": U, "s": s, **kw}
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        through_map(trans("gl1"), **args)


def test_newton_failure_is_loud(trans, guess):
    _, U, s = guess
    tr = trans("gl3")
    with pytest.raises(ReplayError, match="interval 0"):
        through_map(tr, U, s, max_newton=1)
    rep = through_map(tr, U, s, max_newton=1, strict=False)
    assert not rep.converged and rep.failed_interval == 0
    assert np.isfinite(rep.max_residual) and rep.max_residual > 1e-12


# --- (f) projected maps --------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ("rk4", "lobatto3a"))
def test_projected_maps_keep_unit_quaternions(trans, lateral, method):
    U, s = lateral
    tr = trans(method, project_quaternion=True)
    rep = through_map(tr, U, s)
    assert np.max(np.abs(quaternion_drift(rep.X_nodes))) <= 1e-12
    assert _g_dyn_residual(tr, rep, U, s) <= 1e-10
