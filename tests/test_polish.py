"""Newton polish (scvx/polish.py): Newton's method on the KKT conditions of the transcription's NLP at
the active set an SCP iterate identifies, and its use in the SCP loop (`[polish]` in configs/scvx.toml)."""
import dataclasses

import numpy as np
import pytest
import scipy.sparse as sps

import scvx
from compare import solvers
from compare.judge.validate import state_distance
from ocp import ConfigError
from ocp.problem import load_problem, straight_line_guess
from ocp.transcription import Transcription
from scvx.build import subproblem_for
from compare.store.stored_options import fingerprint_view
from scvx.polish import KKTPattern, NewtonPolish, polisher_for


def _fo(**overrides) -> dict:
    """First-order SCvx (the counts below were measured on it), with overrides."""
    return scvx.load_options(**{**scvx.FIRST_ORDER, **scvx.SUBPROBLEM_AS_MEASURED, **overrides})


def _rk4(nodes, objective):
    return Transcription(dataclasses.replace(load_problem(), nodes=nodes), "rk4", objective=objective)


@pytest.fixture(scope="module")
def max_fuel_kkt():
    """rk4 max-fuel on 8 nodes: a transcription and Ipopt's KKT point from s = 7."""
    t = _rk4(8, "max-fuel")
    ip = solvers.get("ipopt").solve(t, straight_line_guess(t.problem, 7.0, lateral_thrust=0.1))
    assert ip.success
    return t, ip


def test_step_on_a_convex_model_is_newtons():
    """Positive definite H: no regularization, and the step solves the KKT system exactly."""
    H = sps.csc_matrix(np.diag([2.0, 1.0, 3.0]))
    J = sps.csc_matrix(np.array([[0.0, 0.0, 1.0]]))
    rhs = -np.array([1.0, -2.0, 0.5, 0.2])
    d, y, delta, neg = NewtonPolish._curved_step(*KKTPattern.of(H, J, np.ones(3)), rhs, np.ones(3), 0.0)
    K = np.block([[H.toarray(), J.T.toarray()], [J.toarray(), np.zeros((1, 1))]])
    np.testing.assert_allclose(np.concatenate([d, y]), np.linalg.solve(K, rhs), atol=1e-9)
    assert delta == 0.0 and neg is None


def test_step_on_a_saddle_is_regularized_and_goes_downhill():
    """H indefinite on the constraint's null space: the unregularized step is handed back as a direction
    of negative curvature, and the step taken is regularized until it passes the curvature test, which
    makes it a descent direction that keeps the linearized row."""
    H = sps.csc_matrix(np.diag([1.0, -1.0, 2.0]))
    J = sps.csc_matrix(np.array([[0.0, 0.0, 1.0]]))
    grad, c = np.array([0.3, 0.4, 0.0]), np.array([0.0])
    d, y, delta, neg = NewtonPolish._curved_step(*KKTPattern.of(H, J, np.ones(3)), -np.concatenate([grad, c]), np.ones(3), 0.0)
    assert delta > 1.0                      # more than the negative eigenvalue
    assert grad @ d < 0.0                   # downhill
    assert abs(J.toarray() @ d)[0] < 1e-12  # on the linearized row
    assert neg is not None and neg @ (H @ neg) < 0.0


def test_polish_from_a_perturbed_kkt_point_converges_quadratically_to_it(max_fuel_kkt):
    """Ipopt's max-fuel KKT point, perturbed by 1e-3 (scaled): the polish returns to it, a checked strict
    minimizer (multiplier signs, second-order condition), the stationarity falling quadratically."""
    t, ip = max_fuel_kkt
    o = _fo(polish="newton")
    L, _, _ = subproblem_for(t, o)
    zs = t.pack(ip.X, ip.U, ip.s, ip.Y)
    z0 = zs.copy()
    z0[L.free] += 1e-3 * L.scale[L.free] * np.random.default_rng(0).standard_normal(L.free.size)
    r = polisher_for(t).polish(z0, L.free, L.scale, o)
    assert r.success and r.status == "kkt_point", r.summary()
    assert r.finsler_rho is not None and r.stationarity <= o.polish_stat_tol
    assert t.max_violation(r.z) <= 1e-9
    assert np.max(np.abs((r.z - zs)[t.ix_X:t.ix_U])) < 1e-5  # Ipopt's own tolerance, not ours
    stat = [row[0] for row in r.trace]
    assert stat[-1] < 1e-9 and stat[-2] < 1e-4 and stat[-1] < stat[-2] ** 1.5  # quadratic, not linear
    assert r.iterations == POLISH_ITERATIONS


def test_polish_refuses_a_point_far_from_an_answer(max_fuel_kkt):
    """From the straight-line guess (no KKT point nearby on its active set) the polish fails with a
    status and no point: a failed polish never replaces the SCP's iterate by a worse one."""
    t, _ = max_fuel_kkt
    o = _fo(polish="newton")
    L, _, _ = subproblem_for(t, o)
    X, U, s = straight_line_guess(t.problem, 7.0, lateral_thrust=0.1)
    r = polisher_for(t).polish(L.project(t.pack(X, U, s)), L.free, L.scale, o)
    assert not r.success and r.z is None and r.status != "kkt_point"
    if r.z_better is not None:  # whatever it hands back holds every path row
        assert t.max_violation(r.z_better, path_only=True) <= o.feas_tol


# Deterministic (fresh transcription, one BLAS thread, fixed start): measured once, asserted exactly.
POLISH_ITERATIONS = 2
MAX_FUEL_ITERATIONS = {"second-order-aa": 25, "scvx": 70}


@pytest.mark.parametrize("variant", ["second-order-aa", "scvx"])
def test_scp_with_polish_ends_at_the_kkt_point(variant):
    """rk4 max-fuel on 8 nodes from s = 7: with the polish the second-order model with Anderson ends in 25
    iterations (89 without it) and first-order SCvx in 70, both at a KKT point, which Ipopt warm-started
    there confirms (it moves the nodes by less than its own tolerance)."""
    t = _rk4(8, "max-fuel")
    extra = {"algorithm": "second-order", "acceleration": "anderson"} if variant == "second-order-aa" else {}
    sol = scvx.solve_from(t, None, _fo(s_guess=7.0, max_iter=300, polish="newton", **extra))
    assert sol.status == "converged" and sol.stats["polished"]
    assert sol.stats["iterations"] == MAX_FUEL_ITERATIONS[variant]
    assert sol.stats["polish"]["status"] == "kkt_point"
    assert [row[1] for row in sol.stats["polish_log"]][-1] == "kkt_point"
    assert any(h["polish"] == "kkt_point" for h in sol.history)
    ip = solvers.get("ipopt").solve(t, guess=(sol.X, sol.U, sol.s), warm=True)
    assert ip.success
    assert abs(ip.objective - sol.objective) < 1e-8
    assert state_distance(sol.X, sol.U, ip.X, ip.U) < 1e-5


def test_polish_only_at_convergence_keeps_the_scp_iterates():
    """trigger = 0: the polish runs only once the SCP has converged, so the iterations are the plain
    run's; the answer then moves onto the KKT point (rk4 min-fuel, 8 nodes, default guess)."""
    t = _rk4(8, "min-fuel")
    plain = scvx.solve_from(t, None, _fo())
    pol = scvx.solve_from(t, None, _fo(polish="newton", polish_trigger=0.0))
    assert plain.status == pol.status == "converged"
    assert pol.stats["iterations"] == plain.stats["iterations"]
    assert pol.stats["polish_tries"] == 1 and pol.stats["polished"]
    assert pol.objective <= plain.objective + 1e-9
    assert "polished" not in plain.stats


def test_polish_options_are_checked_and_neutral_in_fingerprints():
    with pytest.raises(ConfigError, match="polish.method"):
        scvx.load_options(polish="newtn")
    with pytest.raises(ConfigError, match="polish.act_tol"):
        scvx.load_options(polish_act_tol=2.0)
    plain, pol = _fo(), _fo(polish="newton")
    plain, pol = plain.to_dict(), pol.to_dict()
    assert not any(k.startswith("polish") for k in fingerprint_view(plain))
    assert fingerprint_view(pol)["polish"] == "newton" and "polish_act_tol" in fingerprint_view(pol)


def test_a_code_revision_makes_the_solves_under_its_setting_stale(monkeypatch):
    """A bumped polish revision changes the fingerprint of every polished solve and of no other; with no
    revisions (today) the views are what they were before the mechanism existed."""
    import compare.store.stored_options as so
    from compare.store import provenance
    plain, pol = _fo().to_dict(), _fo(polish="newton").to_dict()
    assert not any(k.startswith("code_") for k in {**fingerprint_view(plain), **fingerprint_view(pol)})
    now_plain, now_pol = provenance.fingerprint(options=plain), provenance.fingerprint(options=pol)
    monkeypatch.setattr(so, "CODE_REVISIONS", {("polish", "newton"): 2})
    assert fingerprint_view(pol)["code_polish"] == 2
    assert provenance.fingerprint(options=pol) != now_pol
    assert provenance.fingerprint(options=plain) == now_plain


def test_a_failed_polish_at_convergence_leaves_the_scp_answer():
    """rk4 min-fuel, 15 nodes, from s = 10 (lateral thrust 0.1): the SCP converges in 29 iterations and
    the polish there finds a saddle of its active set ('not_a_minimizer'). The answer stays the SCP's
    converged point: the lower point the failed polish reached is not handed on (before this was fixed
    the last try read 'not_a_minimizer, moved' and that uncertified point was returned)."""
    t = Transcription(load_problem(), "rk4", objective="min-fuel")
    guess = straight_line_guess(t.problem, 10.0, lateral_thrust=0.1)
    sol = scvx.solve_from(t, guess, _fo(max_iter=300, polish="newton"))
    assert sol.status == "converged" and not sol.stats["polished"]
    assert sol.stats["iterations"] == 29
    assert sol.stats["polish_log"][-1][:2] == [29, "not_a_minimizer"]
    assert sol.history[-1]["polish"] == "not_a_minimizer"
    assert sol.stats["max_dyn_violation"] <= 1e-8
