"""The second-order model's adaptive curvature scale (`curvature_scaling = "adaptive"` in configs/scvx.toml):
P = clip(theta H_k + sigma J_k^T J_k), theta lowered where accepted interior steps beat their prediction by
curvature_over or more, raised back where a step is poor."""
import dataclasses

import numpy as np
import pytest

import scvx
from ocp import ConfigError
from ocp.problem import load_problem
from ocp.transcription import Transcription
from scvx.anderson import AndersonMemory
from scvx.build import subproblem_for
from compare.store.stored_options import fingerprint_view
from scvx.models import model_for
from scvx.models.second_order import SecondOrderState, convexified_hessian, update_curvature_scale
from scvx.solver import start_state
from scvx.state import IterationRecord
from scvx.subproblem import reference_values


def _fo(**overrides) -> scvx.Options:
    """SCvx options on the first-order recipe (scvx.FIRST_ORDER) and the lifted Clarabel subproblem, the base
    these tests were measured on."""
    return scvx.load_options(**{**scvx.FIRST_ORDER, **scvx.SUBPROBLEM_AS_MEASURED, **overrides})


@dataclasses.dataclass
class _Step:  # the one field update_curvature_scale reads of a Candidate
    rho: float


def _rec(step, radius=1.0):
    return IterationRecord(iteration=1, objective=0.0, radius=radius, defect_inf=0.0, lambda_scale=1.0, step=step)


@pytest.fixture
def opts():
    return _fo(algorithm="second-order", curvature_scaling="adaptive", curv_over=1.5, curv_down=0.3,
               curv_min=1e-3)


class _State:  # the fields update_curvature_scale reads of an IterationState
    def __init__(self):
        self.model, self.anderson = SecondOrderState(), None


def test_an_interior_step_that_beats_its_prediction_lowers_theta(opts):
    st = _State()
    update_curvature_scale(st, _Step(rho=1.9), True, opts, _rec(step=0.01))
    assert st.model.theta == pytest.approx(0.3)
    update_curvature_scale(st, _Step(rho=1.9), True, opts, _rec(step=0.01))
    assert st.model.theta == pytest.approx(0.09)


@pytest.mark.parametrize("rho, accepted, step", [(1.9, True, 1.0),    # on the region's edge: the region cut it
                                                 (1.9, False, 0.01),  # not accepted
                                                 (1.2, True, 0.01),   # a fair model
                                                 (0.5, True, 0.01)])
def test_other_steps_leave_theta(opts, rho, accepted, step):
    st = _State()
    st.model.theta = 0.3
    update_curvature_scale(st, _Step(rho=rho), accepted, opts, _rec(step=step))
    assert st.model.theta == 0.3


def test_a_poor_step_raises_theta_back_to_at_most_one_and_the_floor_holds(opts):
    st = _State()
    st.model.theta = 0.5
    update_curvature_scale(st, _Step(rho=0.05), True, opts, _rec(step=0.01))
    assert st.model.theta == 1.0
    st.model.theta = 1.5e-3
    update_curvature_scale(st, _Step(rho=1.9), True, opts, _rec(step=0.01))
    assert st.model.theta == 1e-3


def test_a_new_theta_restarts_andersons_memory(opts):
    st = _State()
    st.anderson = AndersonMemory(3, np.ones(2))
    st.anderson.push(np.zeros(2), np.ones(2))
    st.anderson.push(np.ones(2), 2 * np.ones(2))
    update_curvature_scale(st, _Step(rho=1.9), True, opts, _rec(step=0.01))
    assert st.anderson.extrapolate() is None


def test_theta_scales_the_lagrangian_blocks_not_the_penalty_part():
    """With clipping off the blocks are H_k theta + sigma J_k^T J_k exactly (hessian_repair "shift" keeps
    the blocks and only adds a shift where the assembled matrix is not definite; rk4 min-fuel, 8 nodes,
    at the default guess with unit multipliers)."""
    t = Transcription(dataclasses.replace(load_problem(), nodes=8), "rk4", objective="min-fuel")
    o = _fo(algorithm="second-order", hessian_repair="shift")
    L, _sub, _ = subproblem_for(t, o)
    st, _ = start_state(t, L, model_for(o), None, o)
    st.model.y = np.ones(L.n_dyn)
    vals = reference_values(L, st.z, st.g, st.eta, st.lam, st.blocks)
    rec = _rec(step=None)
    B1, *_ = convexified_hessian(L, st, vals, o, rec)
    st.model.theta = 0.25
    Bq, *_ = convexified_hessian(L, st, vals, o, rec)
    assert rec.curvature_scale == 0.25
    for b1, bq, J in zip(B1, Bq, vals["J"]):
        pen = o.sigma * (J.T @ J)
        np.testing.assert_allclose(bq - pen, 0.25 * (b1 - pen), atol=1e-10 * max(1.0, np.max(np.abs(b1))))
    assert any(np.max(np.abs(b1 - o.sigma * (J.T @ J))) > 1e-3 for b1, J in zip(B1, vals["J"]))  # a real H


def test_curvature_scaling_options_are_checked_and_neutral_in_fingerprints():
    with pytest.raises(ConfigError, match="algorithm.curvature_scaling"):
        _fo(curvature_scaling="adaptive")  # first-order SCvx has no curvature to scale
    with pytest.raises(ConfigError, match="algorithm.curvature_down"):
        _fo(algorithm="second-order", curv_down=1.0)
    plain = fingerprint_view(_fo(algorithm="second-order").to_dict())
    assert not {"curvature_scaling", "curv_over", "curv_down", "curv_min"} & set(plain)
    on = fingerprint_view(_fo(algorithm="second-order", curvature_scaling="adaptive").to_dict())
    assert on["curvature_scaling"] == "adaptive" and "curv_min" in on


# Deterministic (fresh transcription, one BLAS thread, fixed start): measured once, asserted exactly.
GL2_MAX_FUEL_ITERATIONS = {"adaptive": 18, "none": 41}


def test_the_scale_shortens_a_max_fuel_crawl_to_the_same_answer():
    """gl2 max-fuel on 8 nodes from s = 14, second-order + Anderson + polish: the adaptive scale ends in 18
    iterations where the fixed model takes 41, at the same polished KKT point; theta fell below 1."""
    runs = {}
    for cs in ("adaptive", "none"):
        t = Transcription(dataclasses.replace(load_problem(), nodes=8), "gl2", objective="max-fuel")
        o = _fo(algorithm="second-order", acceleration="anderson", polish="newton", max_iter=300,
                curvature_scaling=cs, s_guess=14.0)
        runs[cs] = sol = scvx.solve_from(t, None, o)
        assert sol.status == "converged" and sol.stats["polished"], cs
        assert sol.stats["iterations"] == GL2_MAX_FUEL_ITERATIONS[cs], cs
    scales = [h["curvature_scale"] for h in runs["adaptive"].history]
    assert min(scales) < 1.0 and all(s == 1.0 for s in (h["curvature_scale"] for h in runs["none"].history))
    assert runs["adaptive"].objective == pytest.approx(runs["none"].objective, abs=1e-9)
    assert np.max(np.abs(runs["adaptive"].X - runs["none"].X)) < 1e-6
