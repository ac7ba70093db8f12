"""Anderson acceleration of the SCP map (scvx/anderson.py, scvx/solver.py `_accelerate`)."""
import dataclasses

import numpy as np
import pytest

import scvx
from compare import solvers
from compare.judge.validate import state_distance
from ocp import ConfigError
from ocp.problem import load_problem
from ocp.transcription import Transcription
from scvx.anderson import AndersonMemory


def _fo(**overrides) -> dict:
    """SCvx options on the first-order recipe (scvx.FIRST_ORDER) and the lifted Clarabel subproblem, the base
    these tests were measured on."""
    return scvx.load_options(**{**scvx.FIRST_ORDER, **scvx.SUBPROBLEM_AS_MEASURED, **overrides})


def _linear_map(n, seed=0):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = Q @ np.diag(np.linspace(0.5, 0.99, n)) @ Q.T  # a slow contraction: plain iteration crawls
    b = rng.standard_normal(n)
    return A, b, np.linalg.solve(np.eye(n) - A, b)


def test_memory_of_n_finds_the_fixed_point_of_a_linear_map_in_n_plus_one_steps():
    # For an affine map, type-II Anderson with memory n is GMRES: exact after n + 1 pairs.
    n = 3
    A, b, x_star = _linear_map(n)
    mem = AndersonMemory(n, scale=np.array([1.0, 10.0, 0.1]))
    x = np.zeros(n)
    for _ in range(n + 1):
        Fx = A @ x + b
        mem.push(x, Fx)
        x = Fx  # the plain iteration's next point
    np.testing.assert_allclose(mem.extrapolate(), x_star, rtol=0, atol=1e-8)
    assert np.max(np.abs(x - x_star)) > 0.1  # plain iteration is nowhere near


def test_scaling_does_not_change_the_exact_answer_and_memory_is_bounded():
    n = 2
    A, b, x_star = _linear_map(n, seed=3)
    for scale in (np.ones(n), np.array([1e-3, 1e3])):
        mem = AndersonMemory(n, scale=scale)
        x = np.ones(n)
        for _ in range(6):  # more pairs than the memory keeps: the oldest are dropped
            Fx = A @ x + b
            mem.push(x, Fx)
            x = Fx
        assert len(mem.x) == n + 1
        np.testing.assert_allclose(mem.extrapolate(), x_star, rtol=0, atol=1e-8)


def test_no_point_from_fewer_than_two_pairs_and_after_a_reset():
    mem = AndersonMemory(2, scale=np.ones(2))
    assert mem.extrapolate() is None
    mem.push(np.zeros(2), np.ones(2))
    assert mem.extrapolate() is None
    mem.push(np.ones(2), 1.5 * np.ones(2))
    assert mem.extrapolate() is not None
    mem.reset()
    assert mem.extrapolate() is None


def test_repeated_pairs_give_a_finite_point():
    # Two identical residual differences: the ridge keeps the least squares solvable.
    mem = AndersonMemory(3, scale=np.ones(2))
    for _ in range(4):
        mem.push(np.zeros(2), np.array([1.0, 2.0]))
    p = mem.extrapolate()
    assert p is not None and np.all(np.isfinite(p))


# --- on the rocket ------------------------------------------------------------------------------------


def test_accelerated_second_order_model_halves_the_min_fuel_iterations():
    """rk4 min-fuel on 8 nodes from the default guess: 19 iterations (37 convex solves) without,
    10 iterations (26 solves, 4 of them from Anderson's point) with; the same m_N."""
    t = Transcription(dataclasses.replace(load_problem(), nodes=8), "rk4", objective="min-fuel")
    o = _fo(algorithm="second-order", acceleration="anderson")
    sol, again = scvx.solve_from(t, None, o), scvx.solve_from(t, None, o)
    assert sol.status == "converged"
    assert (sol.stats["iterations"], sol.stats["solves"]) == (10, 26)
    assert np.array_equal(sol.X, again.X)  # deterministic
    assert sum(1 for h in sol.history if h["accelerated"]) == 4
    assert sol.m_final == pytest.approx(1.6109559, abs=1e-6)


def test_accelerated_second_order_model_converges_on_max_fuel_to_its_kkt_point():
    """rk4 max-fuel on 8 nodes from s = 7: the second-order model alone crawls (not converged in 300
    iterations, its last iterate 0.49 from the KKT point Ipopt finds from there); accelerated it converges
    in 89 iterations to that KKT point (Ipopt warm-started from the answer moves the nodes < 1e-4, and m_N
    < 1e-8). Clarabel is set up at the planar straight-line guess of the options' s_guess at every solve
    (scvx.build.setup_values), so the count holds on any transcription, not only a fresh one."""
    t = Transcription(dataclasses.replace(load_problem(), nodes=8), "rk4", objective="max-fuel")
    sol = scvx.solve_from(t, None, _fo(algorithm="second-order", acceleration="anderson", s_guess=7.0,
                                       max_iter=300))
    assert sol.status == "converged" and sol.stats["iterations"] == 89
    ip = solvers.get("ipopt").solve(t, guess=(sol.X, sol.U, sol.s), warm=True)
    assert ip.success
    assert abs(ip.objective - sol.objective) < 1e-8
    assert state_distance(sol.X, sol.U, ip.X, ip.U) < 1e-4


def test_acceleration_needs_a_step_test():
    with pytest.raises(ConfigError, match="algorithm.acceleration"):
        _fo(algorithm="ptr", acceleration="anderson")
