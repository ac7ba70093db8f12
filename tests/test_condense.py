"""Lifted stages condensed out of the subproblem: an explicit scheme's size, the lifted scheme's answer."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import scvx
from ocp.problem import load_problem, straight_line_guess
from ocp.transcription import Transcription
from scvx.build import subproblem_for
from scvx.condense import CondensedSubproblem
from scvx.options import load_options


@pytest.fixture(scope="module")
def problem5():
    return dataclasses.replace(load_problem(), nodes=5)


@pytest.fixture(scope="module", params=["gl2", "trbdf2"])
def lifted(request, problem5):
    return Transcription(problem5, request.param)


def test_the_condensed_subproblem_has_an_explicit_schemes_size(lifted, problem5):
    o = load_options(condense=True)
    L, sub, _ = subproblem_for(lifted, o)
    _, explicit, _ = subproblem_for(Transcription(problem5, "rk4"), load_options())
    assert isinstance(sub, CondensedSubproblem)
    assert sub.inner.n_var == explicit.n_var and sub.inner.n_rows == explicit.n_rows
    assert sub.R.n_free == explicit.L.n_free and sub.R.n_dyn == explicit.L.n_dyn
    _, lifted_sub, _ = subproblem_for(lifted, load_options(condense=False))
    assert lifted_sub.n_var > sub.inner.n_var  # the stages were variables of the lifted form


def test_condensed_and_lifted_solves_reach_the_same_point(lifted):
    ref = scvx.solve_from(lifted, options=load_options(condense=False))
    got = scvx.solve_from(lifted, options=load_options(condense=True))
    assert ref.status == got.status == "converged" and got.stats["polished"] == ref.stats["polished"]
    assert got.m_final == pytest.approx(ref.m_final, abs=1e-7)
    assert np.max(np.abs(got.X - ref.X)) < 1e-5 and np.max(np.abs(got.Y - ref.Y)) < 1e-5


def test_a_step_meets_the_linearized_stage_equations_and_its_duals_the_stage_stationarity(lifted, problem5):
    """The expanded solve: stage rows exact in the linear model (no virtual control), and the recovered stage
    multipliers make the lifted subproblem stationary in the stage columns."""
    o = load_options(condense=True)
    L, sub, _ = subproblem_for(lifted, o)
    from scvx.models import model_for
    from scvx.solver import start_state
    from scvx.state import IterationRecord
    from scvx.step import model_values
    st, _ = start_state(lifted, L, model_for(o), straight_line_guess(problem5, 5.0, lateral_thrust=0.1), o)
    rec = IterationRecord(iteration=1, objective=0.0, radius=st.eta, defect_inf=0.0, lambda_scale=1.0)
    st.model.y = np.random.default_rng(0).normal(size=L.n_dyn) * 0.1  # a curvature model with nonzero multipliers
    vals = model_values(L, st, model_for(o), o, rec)
    sub.set(vals)
    r = sub.solve(o.conic_settings())
    assert r.ok
    zf = r.z[L.free]
    q = vals["q_free"].copy()
    Pz = vals["H_diag"] * zf
    for cols, B in zip(L.curvature_sets, vals["H_blocks"]):
        Pz[cols] += B @ zf[cols]
    for k, (b, J, c) in enumerate(zip(L.lin.blocks, vals["J"], vals["c"])):
        iv = sub.R.intervals[k]
        lin = J @ zf[b.cols_free] + c
        assert np.max(np.abs(lin[iv.s_rows])) < 1e-9  # stage equations hold in the model
        grad_y = (Pz + q)[iv.y_free] + J[:, iv.y_loc].T @ r.duals[b.rows]
        assert np.max(np.abs(grad_y)) < 1e-6


def test_the_cvxpy_form_keeps_the_lifted_columns(lifted):
    o = load_options(condense=True, **scvx.FIRST_ORDER, backend="cvxpy")
    L, sub, _ = subproblem_for(lifted, o)
    assert not L.condensed and not isinstance(sub, CondensedSubproblem)


def test_an_explicit_scheme_is_not_condensed(problem5):
    t = Transcription(problem5, "rk4")
    L, sub, _ = subproblem_for(t, load_options(condense=True))
    assert not L.condensed and not isinstance(sub, CondensedSubproblem)


def test_dense_blocks_give_every_one_step_scheme_one_pattern(problem5):
    """With dense interval blocks, explicit and condensed lifted schemes write the same conic pattern (one
    generated solver serves them all) and solve to the same answer as with their own structure."""
    o = load_options(condense=True, dense_blocks=True)
    pats = set()
    for m in ("rk4", "gl2", "trbdf2", "trapezoidal"):
        _, sub, _ = subproblem_for(Transcription(problem5, m), o)
        inner = getattr(sub, "inner", sub)
        pats.add((inner.A.indptr.tobytes(), inner.A.indices.tobytes(), inner.P.indptr.tobytes(),
                  inner.P.indices.tobytes(), tuple(inner.cone_list)))
    assert len(pats) == 1
    t = Transcription(problem5, "rk4")
    own, dense = (scvx.solve_from(t, options=load_options(dense_blocks=d)) for d in (False, True))
    assert own.status == dense.status == "converged" and dense.m_final == pytest.approx(own.m_final, abs=1e-9)
