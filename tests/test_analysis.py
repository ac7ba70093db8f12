"""The mechanism analysis: B-series estimate, invariant drift, global-error linearization, stiffness."""
import casadi as ca
import numpy as np
import pytest

from compare.analyses.bseries import principal_error
from compare.analyses.mechanisms import global_error, spectrum_summary
from compare.analyses.rkstep import fine_flow, rk_step
from ocp import methods as M


def _test_field():
    # integrators.md section 7: f(y) = (sin y2 + y1^2/3, cos y1 - y1 y2)
    y = ca.SX.sym("y", 2)
    return ca.Function("g", [y], [ca.vertcat(ca.sin(y[1]) + y[0] ** 2 / 3, ca.cos(y[0]) - y[0] * y[1])])


def test_bseries_estimate_matches_rk4_one_step_error():
    g, y0 = _test_field(), np.array([0.3, -0.2])
    dev = []
    for h in (0.04, 0.02, 0.01):
        delta = rk_step(M.get("rk4"), g, y0, h) - fine_flow(g, y0, h)
        ratio = delta / principal_error(M.get("rk4"), g, y0, h)
        assert np.all(np.abs(ratio - 1) < 0.10), (h, ratio)
        dev.append(np.max(np.abs(ratio - 1)))
    assert dev[0] > dev[1] > dev[2]  # the O(h^6) remainder shrinks: ratio -> 1 linearly in h
    assert dev[2] < 0.02


def test_bseries_estimate_sign_and_weights_for_gl2():
    g, y0 = _test_field(), np.array([0.3, -0.2])
    h = 0.01
    ratio = (rk_step(M.get("gl2"), g, y0, h) - fine_flow(g, y0, h)) / principal_error(M.get("gl2"), g, y0, h)
    np.testing.assert_allclose(ratio, 1.0, atol=0.02)


def _omega_matrix(w):
    w1, w2, w3 = w
    return 0.5 * np.array([[0, w3, -w2, w1], [-w3, 0, w1, w2], [w2, -w1, 0, w3], [-w1, -w2, -w3, 0]])


def _quaternion_drift(method_id, steps=100, h=0.1, seed=3):
    rng = np.random.default_rng(seed)
    q = np.array([0.0, 0.0, 0.0, 1.0])
    for _ in range(steps):
        Om = _omega_matrix(rng.normal(size=3))
        q = rk_step(M.get(method_id), lambda x: Om @ x, q, h, lambda x: Om)
    return abs(np.linalg.norm(q) - 1.0)


@pytest.mark.parametrize("mid", ["gl1", "gl2", "gl3"])
def test_symplectic_schemes_keep_the_quaternion_norm(mid):
    assert _quaternion_drift(mid) < 1e-12


@pytest.mark.parametrize("mid", ["rk4", "dopri5"])
def test_explicit_schemes_drift(mid):
    assert _quaternion_drift(mid) > 1e-9


def _coupled_drift(method_id, steps=100, h=0.1, seed=5):
    """q' = Omega(w) q / 2, w' = a (a random per step): the rate varies within a step, as on the rocket."""
    rng = np.random.default_rng(seed)
    x = np.concatenate([[0.0, 0.0, 0.0, 1.0], rng.normal(size=3)])
    y = ca.SX.sym("y", 7)
    a = ca.SX.sym("a", 3)
    q, w = y[:4], y[4:]
    Om = 0.5 * ca.vertcat(ca.horzcat(0, w[2], -w[1], w[0]), ca.horzcat(-w[2], 0, w[0], w[1]),
                          ca.horzcat(w[1], -w[0], 0, w[2]), ca.horzcat(-w[0], -w[1], -w[2], 0))
    e = ca.vertcat(Om @ q, a)
    g, dg = ca.Function("g", [y, a], [e]), ca.Function("dg", [y, a], [ca.jacobian(e, y)])
    for _ in range(steps):
        ak = rng.normal(size=3)
        x = rk_step(M.get(method_id), lambda v: np.asarray(g(v, ak)).ravel(), x, h, lambda v: np.asarray(dg(v, ak)))
    return abs(np.linalg.norm(x[:4]) - 1.0)


def test_lobatto_drifts_only_when_the_rate_varies_within_a_step():
    # With omega held per step the field is linear and skew, and Lobatto IIIA's map is its stability
    # function R(h Omega), the (2,2) Pade approximant, which is orthogonal: no drift. With omega changing
    # inside the step it drifts, while GL2 (symplectic) still keeps q'q.
    assert _quaternion_drift("lobatto3a") < 1e-12
    assert _coupled_drift("lobatto3a") > 1e-9
    assert _coupled_drift("gl2") < 1e-12


def test_linearized_global_error_matches_nonlinear():
    g, method = _test_field(), M.get("rk4")
    x0, h, K = np.array([0.3, -0.2]), 0.05, 12
    X = [x0]
    for _ in range(K):
        X.append(fine_flow(g, X[-1], h, substeps=16))
    X = np.array(X)
    steps = [rk_step(method, g, X[k], h, jacobian=True) for k in range(K)]
    le = {"delta": np.array([s[0] - X[k + 1] for k, s in enumerate(steps)]), "M": np.array([s[1] for s in steps])}
    # the global_error bookkeeping works on 14-states; embed the 2-D problem in the first two components
    pad = lambda v: np.concatenate([v, np.zeros(12)])  # noqa: E731
    Ms = np.array([np.eye(14) for _ in range(K)])
    Ms[:, :2, :2] = le["M"]
    ge = global_error({"delta": np.array([pad(d) for d in le["delta"]]), "M": Ms})
    x = x0.copy()
    for _ in range(K):
        x = rk_step(method, g, x, h)
    e_nonlinear = x - X[-1]
    np.testing.assert_allclose(ge["e_N"][:2], e_nonlinear, rtol=1e-4)
    assert np.linalg.norm(e_nonlinear) > 1e-9  # a real, not a round-off, error


def test_stiffness_ratio_of_a_linear_system():
    # eigenvalues -1, -10, -2 +- 20i, and a neutral mode: |lambda| from 1 to sqrt(404)
    J = np.zeros((5, 5))
    J[0, 0], J[1, 1] = -1.0, -10.0
    J[2:4, 2:4] = [[-2.0, 20.0], [-20.0, -2.0]]
    out = spectrum_summary(J, zero_rtol=1e-9)
    assert out["zero_count"] == 1
    assert out["ratio"] == pytest.approx(np.sqrt(404.0), rel=1e-12)
    assert out["ratio_decaying"] == pytest.approx(10.0, rel=1e-12)
    assert spectrum_summary(np.diag([-1.0, -1000.0]), 1e-9)["ratio"] == pytest.approx(1000.0)


def test_plot_command_writes_a_png_for_a_stored_case(tmp_path):
    import json
    from pathlib import Path

    from compare.plot import plot_case
    from ocp import load_problem

    src = Path(__file__).resolve().parents[1] / "results" / "scvx" / "cases" / "rk4_min-fuel.json"
    rec = json.loads(src.read_text())
    case = tmp_path / "case.json"
    case.write_text(json.dumps(rec))
    out = plot_case(case, load_problem())
    assert out == tmp_path / "case.png" and out.stat().st_size > 10_000
    rec["solution"]["X"] = rec["solution"]["X"][:-1]  # malformed: one node short
    case.write_text(json.dumps(rec))
    with pytest.raises(SystemExit, match="solution X must be"):
        plot_case(case, load_problem())


@pytest.mark.parametrize("mid", ["rk4", "gl2", "lobatto3a"])
def test_rk_step_is_the_transcription_map(mid):
    # the analysis steps from arbitrary states with compare.rkstep; it must be the scheme's own map
    import dataclasses

    from compare.analyses.mechanisms import Field
    from ocp import load_problem, straight_line_guess
    from ocp.map_replay import through_map
    from ocp.transcription import Transcription

    p = dataclasses.replace(load_problem(), nodes=5)
    _X, U, s = straight_line_guess(p, 6.0, lateral_thrust=0.2)
    X = through_map(Transcription(p, mid, objective="max-fuel"), U, s).X_nodes
    field = Field(p)
    for k in range(p.intervals):
        g, dg = field.held(U[k], s)
        np.testing.assert_allclose(rk_step(M.get(mid), g, X[k], p.h, dg), X[k + 1], rtol=0, atol=1e-11)


def test_analysis_parts_key_on_the_study_answers_they_read(tmp_path):
    """The stiffness part reads the stored study answers: a regenerated study must make the parts stale."""
    import json

    from pathlib import Path

    from compare.analyses.analyze import _answer_sources
    from compare.sweeps.study import case_path

    results = Path(__file__).resolve().parent.parent / "results"

    p = case_path(tmp_path, "scvx", "rk4", "max-fuel")
    p.parent.mkdir(parents=True)
    rec = json.loads(case_path(results, "scvx", "rk4", "max-fuel").read_text())  # a sound case
    p.write_text(json.dumps(rec))
    before = _answer_sources(tmp_path)
    assert list(before) == ["scvx/rk4/max-fuel"]
    assert _answer_sources(tmp_path) == before  # the same answer, the same key
    rec["solution"]["X"][1][1] += 1e-3  # another answer, as plausible
    p.write_text(json.dumps(rec))
    assert _answer_sources(tmp_path) != before
