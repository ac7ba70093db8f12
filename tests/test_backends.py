"""The conic back-ends of the SCP subproblem: the same real subproblem, the same answer and duals; the
SCP under each gives the same solve; the options refuse what a back-end cannot take."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sps

import scvx
from ocp.config import ConfigError
from ocp.problem import load_problem
from ocp.transcription import Transcription
from scvx import backends
from scvx.backends.base import RowSplit, check_cones
from scvx.build import setup_values, subproblem_for
from scvx.options import load_options


@pytest.fixture(scope="module")
def rk4_5():
    return Transcription(dataclasses.replace(load_problem(), nodes=5), "rk4")


@pytest.fixture(scope="module")
def subproblem_data(rk4_5):
    """A real second-order subproblem (P from the Lagrangian blocks) of rk4 on 5 nodes, as Clarabel data."""
    o = load_options()
    sol = scvx.solve_from(rk4_5, options=o)  # a converged reference, so the data are those of a late iteration
    L, sub, _ = subproblem_for(rk4_5, o)
    z = L.project(rk4_5.pack(sol.X, sol.U, sol.s))
    from scvx.subproblem import reference_values
    vals = reference_values(L, z, L.lin.residual(z), 0.05, L.penalty_rows(o))
    rng = np.random.default_rng(3)
    vals["H_blocks"] = [None if B is None else _psd(B.shape[0], rng) for B in [np.zeros((b.cols.size,) * 2)
                                                                           for b in L.lin.blocks]]
    vals["H_objective"] = None
    vals["H_diag"] = np.full(L.n_free, 1e-3)
    sub.set(vals)
    return sub.P.copy(), sub.q.copy(), sub.A.copy(), sub.b.copy(), list(sub.cone_list)


def _psd(n, rng):
    M = rng.normal(size=(n, n)) / n
    return M @ M.T


def _solve(name, data, settings):
    P, q, A, b, cones = data
    be = backends.make(name)
    be.setup(P, q, A, b, cones, settings)
    return be, be.solve()


CLARABEL = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}


def test_qoco_matches_clarabel_on_a_real_subproblem(subproblem_data):
    P, q, A, b, cones = subproblem_data
    _, ref = _solve("clarabel", subproblem_data, CLARABEL)
    _, got = _solve("qoco", subproblem_data, {"abstol": 1e-10, "reltol": 1e-10})
    assert ref.ok and got.ok and got.iterations > 0
    obj = lambda x: 0.5 * x @ (sps.triu(P) @ x + sps.triu(P, 1).T @ x) + q @ x
    assert obj(got.x) == pytest.approx(obj(ref.x), abs=1e-6, rel=1e-8)
    # the duals in Clarabel's convention: stationarity P x + q + A^T z = 0 for both, and the same z
    Pfull = sps.triu(P) + sps.triu(P, 1).T
    for r in (ref, got):
        assert np.max(np.abs(Pfull @ r.x + q + A.T @ r.z)) < 1e-6
    # both dual vectors are optimal: in the dual cone and complementary to the slack (this subproblem is
    # degenerate - an l1 penalty's split variables at zero - so its duals need not be unique)
    for r in (ref, got):
        slack = b - A @ r.x
        assert abs(float(slack @ r.z)) < 1e-6
        assert _in_cone(r.z, cones, skip_zero=True) and _in_cone(slack, cones)


def _in_cone(v, cones, skip_zero=False, tol=1e-7):
    i = 0
    for kind, n in cones:
        part = v[i:i + n]
        if kind == "zero" and not skip_zero and np.max(np.abs(part)) > tol:
            return False
        if kind == "nonneg" and part.min() < -tol:
            return False
        if kind == "soc" and part[0] < np.linalg.norm(part[1:]) - tol:
            return False
        i += n
    return True


def test_duals_come_out_in_clarabels_convention():
    """A small nondegenerate SOCP (unique duals): every back-end's z equals Clarabel's."""
    rng = np.random.default_rng(1)
    n = 6
    M = rng.normal(size=(n, n))
    P = sps.csc_matrix(np.triu(M @ M.T))
    q = rng.normal(size=n)
    G = np.vstack([rng.normal(size=(2, n)), -np.eye(n)[:2], rng.normal(size=(3, n))])
    A = sps.csc_matrix(G)
    b = np.concatenate([rng.normal(size=2), np.ones(2), [5.0, 0.1, 0.2]])
    cones = [("zero", 2), ("nonneg", 2), ("soc", 3)]
    _, ref = _solve("clarabel", (P, q, A, b, cones), CLARABEL)
    _, got = _solve("qoco", (P, q, A, b, cones), {"abstol": 1e-10, "reltol": 1e-10})
    assert ref.ok and got.ok
    assert np.max(np.abs(got.x - ref.x)) < 1e-7 and np.max(np.abs(got.z - ref.z)) < 1e-6
    assert np.max(np.abs(ref.z[:2])) > 1e-2  # the equality duals are not trivially zero


def test_an_update_in_place_solves_the_new_data(subproblem_data):
    P, q, A, b, cones = subproblem_data
    be, _ = _solve("qoco", subproblem_data, {"abstol": 1e-10, "reltol": 1e-10})
    b2 = b.copy()
    b2[:check_cones(cones)[0]] *= 0.5  # other dynamics offsets, same pattern
    be.update(P.data, q, A.data, b2)
    got = be.solve()
    _, ref = _solve("clarabel", (P, q, A, b2, cones), CLARABEL)
    obj = lambda x: 0.5 * x @ (sps.triu(P) @ x + sps.triu(P, 1).T @ x) + q @ x
    assert got.ok and obj(got.x) == pytest.approx(obj(ref.x), abs=1e-6, rel=1e-8)


def test_row_split_keeps_explicit_zeros_and_maps_values():
    A = sps.csc_matrix((np.array([0.0, 2.0, 3.0, 0.0, 5.0]), np.array([0, 2, 1, 3, 0]), np.array([0, 2, 4, 5])),
                       shape=(4, 3))
    s = RowSplit(A, 2)
    assert s.top.nnz + s.bottom.nnz == A.nnz == 5  # explicit zeros are structure
    new = np.arange(1.0, 6.0)
    top, bottom = s.values(new)
    B = A.copy()
    B.data = new
    assert np.array_equal(sps.csc_matrix((top, s.top.indices, s.top.indptr), shape=(2, 3)).toarray(), B.toarray()[:2])
    assert np.array_equal(sps.csc_matrix((bottom, s.bottom.indices, s.bottom.indptr), shape=(2, 3)).toarray(),
                          B.toarray()[2:])


def test_cones_out_of_order_are_refused():
    with pytest.raises(ValueError, match="order"):
        check_cones([("nonneg", 2), ("zero", 1)])
    with pytest.raises(ValueError, match="unknown cone"):
        check_cones([("exp", 3)])


def test_the_scp_under_qoco_gives_clarabels_solve(rk4_5):
    ref = scvx.solve_from(rk4_5, options=load_options())
    got = scvx.solve_from(rk4_5, options=load_options(conic_solver="qoco"))
    assert ref.status == got.status == "converged"
    assert got.stats["conic_solver"] == "qoco" and ref.stats["conic_solver"] == "clarabel"
    assert got.m_final == pytest.approx(ref.m_final, abs=1e-8)
    assert np.max(np.abs(got.X - ref.X)) < 1e-6
    assert got.stats["conic_iterations"] > 0


def test_every_conic_solve_is_counted_by_why(rk4_5):
    sol = scvx.solve_from(rk4_5, options=load_options())
    kinds = sol.stats["solves_by_kind"]
    assert sum(kinds.values()) == sol.stats["solves"]
    assert kinds["step"] == sum(1 for r in sol.history if (r["solves"] or {}).get("step"))
    assert set(kinds) <= {"step", "correction", "anderson", "anderson-correction"}
    assert sum(r["conic_iterations"] or 0 for r in sol.history) == sol.stats["conic_iterations"]


def test_options_name_the_bad_key():
    with pytest.raises(ConfigError, match="subproblem.solver"):
        load_options(conic_solver="mosek")
    with pytest.raises(ConfigError, match="qoco.abstoll"):
        load_options(qoco={"abstoll": 1e-9})
    with pytest.raises(ConfigError, match="qoco_custom.generate_ruiz"):
        load_options(qoco_custom={"generate_ruiz": "yes"})
    with pytest.raises(ConfigError, match="qoco_custom.max_iters"):
        load_options(qoco_custom={"max_iters": 0})
    with pytest.raises(ConfigError, match="subproblem.solver"):
        load_options(**scvx.FIRST_ORDER, backend="cvxpy", conic_solver="qoco")
    o = load_options(conic_solver="qoco", qoco={"max_iters": 50})
    assert o.conic_settings()["max_iters"] == 50


def test_an_unknown_backend_name_is_refused():
    with pytest.raises(ValueError, match="allowed: clarabel, qoco, qoco-custom"):
        backends.make("gurobi")
