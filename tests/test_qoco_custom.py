"""qoco-custom: the QOCOGEN solver generated for a pattern, built once, solved through ctypes; checked
against Clarabel on a random SOCP and on a reduced real subproblem (real generation, real compiler)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import clarabel
import numpy as np
import pytest
import scipy.sparse as sps

from ocp.build_cache import BuildError
from scvx.backends.qoco_custom import ALLOWED_SETTINGS, KIND, QocoCustomBackend, cone_list

# Both solvers are driven well past 1e-9 here: at gap ~1e-9 a weakly active constraint's multiplier is
# only fixed to ~1e-6 (measured: 4e-6 apart at 1e-9, 2e-8 apart at 1e-11), and the test is about the
# mapping (signs, row order), not about which solver stopped first.
TIGHT = {"abstol": 1e-11, "reltol": 1e-11}
CONES = [("zero", 3), ("nonneg", 4), ("soc", 3), ("soc", 4)]


def random_socp(seed=0, extra_entry=False):
    """A strictly feasible SOCP in Clarabel's form: 3 zero rows, 4 nonneg rows, SOC(3), SOC(4); n = 10."""
    rng = np.random.default_rng(seed)
    n, p, l = 10, 3, 4
    socs = [3, 4]
    m = p + l + sum(socs)
    M = rng.standard_normal((n, n))
    P = sps.triu(sps.csc_matrix(0.1 * M @ M.T + 0.1 * np.eye(n)), format="csc")
    A = sps.random(m, n, density=0.5, random_state=np.random.RandomState(seed + 1), format="csc")
    A = sps.csc_matrix(A + sps.csc_matrix((np.ones(p), (range(p), range(p))), shape=(m, n)))
    if extra_entry:  # one more structural entry, at a place that is zero
        dense = A.toarray()
        i, j = np.argwhere(dense == 0)[0]
        dense[i, j] = 0.5
        A = sps.csc_matrix(dense)
    A.sort_indices()
    x0, s0 = rng.standard_normal(n), np.zeros(m)
    s0[p:p + l] = rng.random(l) + 0.1
    o = p + l
    for k in socs:
        v = rng.standard_normal(k - 1)
        s0[o], s0[o + 1:o + k] = np.linalg.norm(v) + 0.5, v
        o += k
    return P, rng.standard_normal(n), A, A @ x0 + s0


def clarabel_solve(P, q, A, b, cones, tol=1e-11):
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol
    st.tol_ktratio = 1e-10
    objs = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT, "soc": clarabel.SecondOrderConeT}
    S = clarabel.DefaultSolver(P, q, A, b, [objs[k](d) for k, d in cones], st).solve()
    assert str(S.status) in ("Solved", "AlmostSolved")
    return S


def assert_matches(backend, r, S, x=True):
    assert r.ok and r.status in ("QOCO_CUSTOM_SOLVED", "QOCO_CUSTOM_SOLVED_INACCURATE")
    assert r.infeasible is False and r.iterations > 0 and r.solve_s > 0
    assert abs(backend.objective - S.obj_val) <= 1e-6 * max(1.0, abs(S.obj_val))
    if x:
        np.testing.assert_allclose(r.x, np.array(S.x), atol=1e-6)
    np.testing.assert_allclose(r.z, np.array(S.z), atol=1e-6)  # Clarabel's z = concat(QOCO's y, z)


def folders(root):
    d = root / KIND
    return sorted(p.name for p in d.iterdir() if p.is_dir() and ".tmp-" not in p.name) if d.exists() else []


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("qoco_custom_builds")


@pytest.fixture(scope="module")
def socp():
    return random_socp(0)


@pytest.fixture(scope="module")
def built(root, socp):
    """A backend set up on the random SOCP with P all explicit zeros (the SCP's linear model at build)."""
    P, q, A, b = socp
    P0 = P.copy()
    P0.data[:] = 0.0
    be = QocoCustomBackend(build_root=root)
    be.setup(P0, q, A, b, CONES, TIGHT)
    return be


def test_matches_clarabel_and_the_duals_are_clarabels(built, socp):
    P, q, A, b = socp
    built.update(P.data, q, A.data, b)  # the zeros at setup were structure: P's values land in place
    r = built.solve()
    assert_matches(built, r, clarabel_solve(P, q, A, b, CONES))
    # the convention itself: P x + q + A^T z = 0
    Pfull = P + sps.triu(P, 1).T
    np.testing.assert_allclose(Pfull @ r.x + q + A.T @ r.z, 0.0, atol=1e-8)


def test_update_values_same_pattern_still_matches(built, socp):
    P, q, A, b = socp
    rng = np.random.default_rng(5)
    A2 = A.copy()
    A2.data = A.data * (1 + 0.2 * rng.standard_normal(A.nnz))
    P2 = P.copy()
    P2.data = 2.0 * P.data
    q2 = q + 0.3 * rng.standard_normal(q.size)
    x0 = np.linalg.lstsq(A.toarray(), b, rcond=None)[0]
    b2 = A2 @ x0 + (b - A @ x0)  # keeps the same strictly feasible slack
    built.update(P2.data, q2, A2.data, b2)
    assert_matches(built, built.solve(), clarabel_solve(P2, q2, A2, b2, CONES))
    built.update(None, q, A.data, b)  # P unchanged (P2 kept)
    assert_matches(built, built.solve(), clarabel_solve(P2, q, A, b, CONES))


def test_second_setup_reuses_the_build_and_a_new_pattern_builds_anew(built, root, socp):
    P, q, A, b = socp
    before = folders(root)
    assert Path(built.build_info()["folder"]).name in before
    again = QocoCustomBackend(build_root=root)
    again.setup(P, q, A, b, CONES, TIGHT)
    info = again.build_info()
    assert info["reused"] is True and info["folder"] == built.build_info()["folder"]
    assert info["built_in_process"] is True  # by the `built` fixture
    assert info["generate_s"] > 0 and info["compile_s"] > 0
    assert folders(root) == before
    assert_matches(again, again.solve(), clarabel_solve(P, q, A, b, CONES))

    P3, q3, A3, b3 = random_socp(0, extra_entry=True)
    assert A3.nnz == A.nnz + 1
    other = QocoCustomBackend(build_root=root)
    other.setup(P3, q3, A3, b3, CONES, TIGHT)
    assert other.build_info()["reused"] is False
    assert len(folders(root)) == len(before) + 1
    assert_matches(other, other.solve(), clarabel_solve(P3, q3, A3, b3, CONES))


def test_two_backends_sharing_one_library_never_see_each_others_data(built, root, socp):
    P, q, A, b = socp
    q_other = -q
    other = QocoCustomBackend(build_root=root)
    other.setup(P, q_other, A, b, CONES, TIGHT)
    assert other.build_info()["folder"] == built.build_info()["folder"]  # one .so, one static Workspace
    built.update(P.data, q, A.data, b)
    S, S_other = clarabel_solve(P, q, A, b, CONES), clarabel_solve(P, q_other, A, b, CONES)
    for _ in range(2):  # interleaved
        assert_matches(built, built.solve(), S)
        assert_matches(other, other.solve(), S_other)


def test_settings_are_checked_and_applied(root, socp):
    P, q, A, b = socp
    be = QocoCustomBackend(build_root=root)
    with pytest.raises(ValueError, match="'max_iter'.*allowed: .*max_iters"):
        be.setup(P, q, A, b, CONES, {"max_iter": 5})
    with pytest.raises(ValueError, match="ruiz_iters"):
        be.setup(P, q, A, b, CONES, {"ruiz_iters": 3})  # no Ruiz code generated
    assert set(ALLOWED_SETTINGS) >= {"max_iters", "abstol", "verbose", "generate_ruiz"}
    be.setup(P, q, A, b, CONES, {**TIGHT, "max_iters": 3})
    r = be.solve()
    assert r.status == "QOCO_CUSTOM_MAX_ITER" and not r.ok and r.x is None and r.z is None
    assert r.iterations == 2  # the generated loop runs max_iters - 1 steps


def test_non_finite_data_is_refused_before_any_build_or_solve(tmp_path, built, socp):
    P, q, A, b = socp
    bad = q.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="q has a non-finite value"):
        QocoCustomBackend(build_root=tmp_path).setup(P, bad, A, b, CONES, TIGHT)
    assert folders(tmp_path) == []  # nothing generated, nothing compiled
    built.update(P.data, q, A.data, b)
    good = built.solve()
    Ab = A.data.copy()
    Ab[0] = np.inf
    with pytest.raises(ValueError, match="A data has a non-finite value"):
        built.update(P.data, q, Ab, b)
    again = built.solve()  # the refused update left the data as they were
    np.testing.assert_array_equal(again.x, good.x)


def test_a_missing_compiler_is_a_clear_build_error(tmp_path, monkeypatch, socp):
    P, q, A, b = socp
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(BuildError, match="/nonexistent/cc") as e:
        QocoCustomBackend(build_root=tmp_path).setup(P, q, A, b, CONES, {})
    assert "\n" not in str(e.value)
    assert folders(tmp_path) == []  # no half build left behind


def test_ruiz_compiled_in_matches_clarabel_and_is_its_own_build(root, built, socp):
    P, q, A, b = socp
    be = QocoCustomBackend(build_root=root)
    be.setup(P, q, A, b, CONES, {**TIGHT, "generate_ruiz": True, "ruiz_iters": 5})
    assert be.build_info()["generate_ruiz"] is True
    assert be.build_info()["folder"] != built.build_info()["folder"]  # generate_ruiz shapes the code
    S = clarabel_solve(P, q, A, b, CONES)
    for _ in range(2):  # the equilibration scales the workspace's data in place: the next solve still matches
        assert_matches(be, be.solve(), S)


def test_cone_list_from_clarabel_cones():
    cones = [clarabel.ZeroConeT(2), clarabel.NonnegativeConeT(3), clarabel.SecondOrderConeT(4)]
    assert cone_list(cones) == [("zero", 2), ("nonneg", 3), ("soc", 4)]


@pytest.mark.slow  # generates and compiles a solver for a real subproblem's pattern (~8 s)
def test_real_rk4_subproblem_on_three_nodes(root):
    """The SCP's own subproblem (rk4, min-fuel, 3 nodes) at its set-up values: same objective and duals
    as Clarabel with the SCP's settings (x is not unique: the linear model leaves flat directions)."""
    from ocp import load_problem
    from ocp.transcription import Transcription
    from scvx.build import setup_values, subproblem_for
    from scvx.options import load_options

    tr = Transcription(dataclasses.replace(load_problem(), nodes=3), "rk4", objective="min-fuel")
    o = load_options()
    L, sub, _ = subproblem_for(tr, o)
    sub.set(setup_values(L, o))
    cones = cone_list(sub.cones)
    be = QocoCustomBackend(build_root=root)
    be.setup(sub.P, sub.q, sub.A, sub.b, cones, TIGHT)
    r = be.solve()
    S = clarabel_solve(sub.P, sub.q, sub.A, sub.b, cones)
    assert_matches(be, r, S, x=False)
    # x: as feasible as Clarabel's and as good
    slack = sub.b - sub.A @ r.x
    p = sum(d for k, d in cones if k == "zero")
    assert np.abs(slack[:p]).max() <= 1e-8
