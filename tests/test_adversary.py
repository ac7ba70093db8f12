"""The J_r adversary: Lie derivatives, the stage samples, Proposition 2, and the transcription hook."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ocp import adversary as A
from ocp import load_problem
from ocp.model import vector_field_np
from ocp.transcription import Transcription

from compare.judge.reference import load_reference, reference_arrays

RESULTS = Path(__file__).resolve().parent.parent / "results"


@pytest.fixture(scope="module")
def problem():
    return load_problem()


@pytest.fixture(scope="module")
def maxfuel():
    rec = load_reference(RESULTS, "max-fuel")
    if rec is None:
        pytest.skip("no stored max-fuel reference")
    return reference_arrays(rec)


def test_lie_derivative_closed_form_on_a_linear_field():
    # dx/dt = M x + b: x^(n) = M^(n-1) (M x + b)
    rng = np.random.default_rng(0)
    n = 5
    Mx, b, x0 = rng.normal(size=(n, n)), rng.normal(size=n), rng.normal(size=n)
    x = ca.SX.sym("x", n)
    for order in range(1, 6):
        D = ca.Function("D", [x], [A.time_derivative_sx(ca.mtimes(ca.DM(Mx), x) + ca.DM(b), x, order)])
        expect = np.linalg.matrix_power(Mx, order - 1) @ (Mx @ x0 + b)
        assert np.allclose(np.asarray(D(x0)).ravel(), expect, rtol=1e-12, atol=1e-12)


def test_third_derivative_matches_finite_differences_of_an_adaptive_replay(problem, maxfuel):
    # p = 2: x''' in tau from s^3 L_f^2 f, against a central difference of DOP853 (rtol 1e-13) around a node.
    X, U, s = maxfuel["X"], maxfuel["U"], maxfuel["s"]
    k = 5
    x0, u = X[k], U[k]

    def flow(dtau):
        if dtau == 0.0:
            return x0
        sol = solve_ivp(lambda _t, y: s * vector_field_np(y, u, problem), (0.0, dtau), x0, method="DOP853",
                        rtol=1e-13, atol=1e-13)
        return sol.y[:, -1]

    def central(d):  # O(d^2) third-derivative stencil
        return (flow(2 * d) - 2 * flow(d) + 2 * flow(-d) - flow(-2 * d)) / (2 * d ** 3)

    # Richardson: O(d^4) truncation; round-off ~1e-13 |x| / d^3 stays below 1e-4 absolute at d = 2e-3
    fd = (4 * central(2e-3) - central(4e-3)) / 3
    sym = s ** 3 * np.asarray(A.lie_derivative(problem, 3)(x0, u)).ravel()
    assert np.linalg.norm(fd - sym) <= 1e-5 * np.linalg.norm(sym)
    # and the first derivative is the scaled field itself
    assert np.allclose(s * np.asarray(A.lie_derivative(problem, 1)(x0, u)).ravel(),
                       s * vector_field_np(x0, u, problem), rtol=1e-14, atol=1e-14)


def _admissible_points(rng, n):
    """n stored converged Ipopt answers (each admissible for its own scheme), picked at random."""
    import json
    files = sorted((RESULTS / "ipopt" / "cases").glob("*.json"))
    if not files:
        pytest.skip("no stored Ipopt cases")
    out = []
    for i in rng.choice(len(files), size=min(n, len(files)), replace=False):
        sol = json.loads(files[i].read_text())["solution"]
        if sol["success"]:
            out.append((np.array(sol["X"]), np.array(sol["U"]), float(sol["s"])))
    return out


def test_proposition_2_bounds_on_random_admissible_points(problem):
    # J_inf <= J_r <= m^(1/r) J_inf (paper Prop. 2) at randomly chosen converged answers of the Table I
    # study, for random r and each p.
    rng = np.random.default_rng(1)
    points = _admissible_points(rng, 4)
    assert len(points) >= 3
    for X, U, s in points:
        for p in (2, 3, 4):
            r = float(rng.uniform(1.0, 40.0))
            v = A.jr_value(problem, X, U, s, p, r, samples="substep")
            m = v["m"]
            assert m == 3
            assert v["J_inf"] <= v["J_r"] * (1 + 1e-14)
            assert v["J_r"] <= m ** (1.0 / r) * v["J_inf"] * (1 + 1e-14)
            assert v["J_r"] < m ** (1.0 / r) * v["J_inf"] and v["J_inf"] < v["J_r"]  # strict: samples differ


def test_substep_samples_follow_the_exact_local_trajectory(problem, maxfuel):
    X, U, s = maxfuel["X"], maxfuel["U"], maxfuel["s"]
    ex = A.samples_exact(problem, X, U, s)
    sub = A.samples_substep(problem, X, U, s, substeps=2)
    assert ex.shape == sub.shape == (problem.intervals, 3, 14)
    assert np.max(np.abs(ex - sub)) < 1e-5
    for p in (2, 3, 4):
        a = A.jr_value(problem, X, U, s, p, 20.0, samples="exact")["J_r"]
        b = A.jr_value(problem, X, U, s, p, 20.0, samples="substep")["J_r"]
        assert abs(a - b) <= 1e-5 * a


def test_objective_is_minus_j_r_for_lifted_and_substep_samples():
    small = dataclasses.replace(load_problem(), nodes=6)
    rng = np.random.default_rng(2)
    for method, source in (("gl3", "stages"), ("rk4", "substep")):
        tr = Transcription(small, method, objective="j_r-p2")
        assert tr.objective_info["samples"] == source
        X = np.tile(np.array(small.x_init), (tr.N, 1)) + 0.01 * rng.normal(size=(tr.N, 14))
        U = np.tile([3.0, 0.1, 0.2], (tr.K, 1))
        z = tr.pack(X, U, 4.0)
        f = float(tr.function("f")(z))
        cfg = A.load_config()
        if source == "stages":
            Y = A.gl3_stage_states(tr, z)
            v = A.jr_value(small, X, U, 4.0, 2, cfg["r"], samples="stages", Y=Y)
        else:
            v = A.jr_value(small, X, U, 4.0, 2, cfg["r"], samples="substep", substeps=cfg["substeps"])
        assert A.jr_from_objective(f, tr.objective_info) == pytest.approx(v["J_r"], rel=1e-10)
        # the speed-floor rows: one per sample, after the path constraints
        assert tr.n_path == Transcription(small, method, objective="max-fuel").n_path + 3 * tr.K
        assert np.all(np.isfinite(np.asarray(tr.function("grad_f")(z)).ravel()))


def test_objective_names_are_checked():
    small = dataclasses.replace(load_problem(), nodes=5)
    with pytest.raises(ValueError, match="j_r-p"):
        Transcription(small, "rk4", objective="j_r-3")
    with pytest.raises(ValueError, match="outside the allowed range"):
        Transcription(small, "rk4", objective="j_r-p9")
    assert A.objective_names() == ("j_r-p2", "j_r-p3", "j_r-p4")
    # the existing objectives are untouched
    for name in ("min-fuel", "max-fuel", "feasibility"):
        assert Transcription(small, "rk4", objective=name).objective_info is None


def test_samples_are_unbounded_at_zero_speed_for_p_3_and_4(problem, maxfuel):
    # The drag ||v|| v is homogeneous of degree 2 in v, so omega^(n) ~ ||v||^(2-(n-1)) as v -> 0: x^(p+1) stays
    # bounded for p = 2 and grows like 1/||v|| (p = 3) and 1/||v||^2 (p = 4). Hence the speed floor.
    x = np.array(maxfuel["X"][5], float)
    u = maxfuel["U"][5]
    direction = x[4:7] / np.linalg.norm(x[4:7])

    def a(p, speed):
        y = x.copy()
        y[4:7] = speed * direction
        return np.linalg.norm(np.asarray(A.lie_derivative(problem, p + 1)(y, u)).ravel())

    slopes = {p: np.log10(a(p, 1e-5) / a(p, 1e-4)) for p in (2, 3, 4)}
    assert abs(slopes[2]) < 0.05
    assert slopes[3] == pytest.approx(1.0, abs=0.05)
    assert slopes[4] == pytest.approx(2.0, abs=0.05)


def test_objective_rows_are_the_speed_floor():
    small = dataclasses.replace(load_problem(), nodes=5)
    tr = Transcription(small, "gl3", objective="j_r-p3")
    rows = tr.objective_rows
    assert rows.stop == tr.g.shape[0] and rows.stop - rows.start == 3 * tr.K
    floor = A.load_config()["speed_floor"]
    assert np.all(tr.lbg[rows] == floor ** 2) and np.all(np.isinf(tr.ubg[rows]))
    assert Transcription(small, "gl3", objective="max-fuel").objective_rows == slice(0, 0)


def test_ipopt_maximizes_j_r_on_a_reduced_gl3_case():
    # A real solve on 6 nodes: converged, J_r above its value at the start, speed floor held at every sample.
    from compare import solvers
    from ocp import straight_line_guess

    small = dataclasses.replace(load_problem(), nodes=6)
    tr = Transcription(small, "gl3", objective="j_r-p2")
    S = solvers.get("ipopt")
    guess = straight_line_guess(small, 5.0, lateral_thrust=0.1)
    sol = S.solve(tr, guess, S.load_options())
    assert sol.success, sol.status
    z0 = tr.pack(*guess)
    j0 = A.jr_from_objective(float(tr.function("f")(z0)), tr.objective_info)
    j = A.jr_from_objective(sol.objective, tr.objective_info)
    assert j > j0
    Y = A.gl3_stage_states(tr, tr.pack(sol.X, sol.U, sol.s, sol.Y))
    assert np.min(np.linalg.norm(Y[:, :, 4:7], axis=2)) >= A.load_config()["speed_floor"] - 1e-7
    assert A.jr_value(small, sol.X, sol.U, sol.s, 2, A.load_config()["r"], samples="stages", Y=Y)["J_r"] == \
        pytest.approx(j, rel=1e-10)


def test_the_jr_study_table_covers_every_scheme_stored(problem, tmp_path):
    """The J_r study table is a view of the store: the committed cases of the schemes a run did not name are
    listed (current setup, re-judged in memory), the run's own left to it, a case of another start left out."""
    import json
    import shutil

    from compare.judge.validate import load_validation
    from compare.sweeps.jr_study import stored_jr_cases

    cases = tmp_path / "ipopt" / "cases"
    cases.mkdir(parents=True)
    for f in (RESULTS / "adversarial" / "ipopt" / "cases").glob("*_j_r-p3.json"):
        shutil.copy(f, cases)
    rec = json.loads((cases / "gl2_j_r-p3.json").read_text())
    (cases / "gl2_j_r-p3.json").write_text(json.dumps({**rec, "start_objective": 1.0, "fingerprint": None}))
    ref = load_reference(RESULTS, "j_r-p3")
    found = stored_jr_cases(problem, 3, tmp_path, ref, load_validation(), {"rk4"}, print)
    assert set(found) == {f.name.split("_")[0] for f in cases.glob("*.json")} - {"rk4", "gl2"}
    assert all(r["objective"] == "j_r-p3" and r["start"] for r in found.values())
