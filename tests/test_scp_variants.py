"""The SCP variants: PSD repair, the second-order model's step against Newton's, deterministic iteration
counts on reduced real cases, and the SCvx -> Ipopt pipeline."""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

import scvx
from compare import solvers
from ocp.problem import load_problem, straight_line_guess
from ocp.transcription import Transcription
from scvx.build import subproblem_for
from scvx.curvature import psd_clip
from scvx.solver import IterationRecord, _model, _start


def _fo(**overrides) -> dict:
    """SCvx options on the first-order recipe (scvx.FIRST_ORDER) and the lifted Clarabel subproblem, the base
    these tests were measured on."""
    return scvx.load_options(**{**scvx.FIRST_ORDER, **scvx.SUBPROBLEM_AS_MEASURED, **overrides})


# --- PSD repair -------------------------------------------------------------------------------------
def test_psd_clip_makes_a_block_psd_and_is_the_nearest():
    rng = np.random.default_rng(0)
    for n in (3, 14, 32):
        A = rng.standard_normal((n, n))
        B = A + A.T  # indefinite
        assert np.linalg.eigvalsh(B).min() < -1e-3
        C = psd_clip(B)
        assert np.allclose(C, C.T) and np.linalg.eigvalsh(C).min() >= -1e-10
        # nearest PSD matrix in the Frobenius norm: no other PSD candidate we try is closer
        w, V = np.linalg.eigh(B)
        shifted = B - w.min() * np.eye(n)
        assert np.linalg.norm(C - B) < np.linalg.norm(shifted - B)
        assert np.linalg.norm(C - B) == pytest.approx(np.linalg.norm(w[w < 0]), rel=1e-10)


def test_psd_clip_leaves_a_psd_block_unchanged():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((10, 6))
    B = A @ A.T  # PSD, rank 6
    assert np.array_equal(psd_clip(B), 0.5 * (B + B.T))


# --- the second-order step is Newton's step ------------------------------------------------------------
def _relaxed_problem():
    """Every path constraint far from active, so the step is decided by the dynamics and the objective."""
    return dataclasses.replace(load_problem(), nodes=8, T_min=0.05, T_max=100.0, gimbal_max_deg=89.0,
                               tilt_max_deg=179.0, glide_slope_deg=89.0, omega_max=100.0, V_max=100.0,
                               s_min=0.1, s_max=100.0)


@pytest.mark.parametrize("variant", ["second-order", "augmented"])
def test_second_order_step_equals_newtons_step_for_a_quadratic_objective(variant):
    p = _relaxed_problem()
    z_ref_holder = {}

    # the reference: a dynamically feasible point (Ipopt's answer of the feasibility problem)
    feas = Transcription(p, "rk4", objective="feasibility")
    ref = solvers.get("ipopt").solve(feas, straight_line_guess(p, 5.0, lateral_thrust=0.1))
    assert ref.success

    def quadratic(t):  # 1/2 sum_i w_i (z_i - zhat_i)^2 over the free variables
        z0 = t.pack(ref.X, ref.U, ref.s)
        rng = np.random.default_rng(2)
        free = np.nonzero(t.lbz != t.ubz)[0]
        zhat = z0.copy()
        zhat[free] += 0.05 * rng.standard_normal(free.size)
        w = np.zeros(t.n_z)
        w[free] = rng.uniform(0.5, 2.0, free.size)
        z_ref_holder.update(z0=z0, zhat=zhat, w=w)
        d = t.z - ca.DM(zhat)
        return 0.5 * ca.sum1(ca.DM(w) * d * d)

    t = Transcription(p, "rk4", objective=quadratic)
    o = _fo(algorithm=variant, lam=1e3, eta0=1e3, eta_max=1e3)
    L, sub, _ = subproblem_for(t, o)
    st, _ = _start(t, L, z_ref_holder["z0"], o)
    rec = IterationRecord(iteration=1, objective=0.0, radius=st.eta, defect_inf=0.0, lambda_scale=1.0)
    vals = _model(L, st, o, rec)
    if variant == "augmented":  # H = W is definite: the Newton-mode model, nothing clipped
        assert vals["newton"] and rec.delta >= 0.0 and rec.sigma == o["sigma"]
    sub.set(vals)
    r = sub.solve(o["clarabel"])
    assert r.ok and r.nu_l1 < 1e-8
    d_model = (r.z - st.z)[L.free]
    # Newton's step on the problem with linearized dynamics: [W J^T; J 0] [d; y] = -[grad f; g]
    f = L.free
    W = np.diag(z_ref_holder["w"][f])
    Jfull = np.asarray(t.function("jac_g_dyn")(st.z).full())[:, f]
    grad = np.asarray(t.function("grad_f")(st.z)).ravel()[f]
    n, m = f.size, Jfull.shape[0]
    K = np.block([[W, Jfull.T], [Jfull, np.zeros((m, m))]])
    sol = np.linalg.solve(K, -np.concatenate([grad, st.g]))
    d_newton = sol[:n]
    assert np.max(np.abs(d_newton)) > 1e-3  # a real step
    assert np.max(np.abs(sol[n:])) < 0.1 * L.penalty_rows(o).min()  # the l1 penalty is exact there
    assert np.max(np.abs(d_model - d_newton)) <= 1e-6 * max(1.0, np.max(np.abs(d_newton)))
    # the first-order model takes a trust-region vertex instead
    o1 = _fo(lam=1e3)
    L1, sub1, _ = subproblem_for(t, o1)
    st1, _ = _start(t, L1, z_ref_holder["z0"], o1)
    vals1 = _model(L1, st1, o1, rec)
    sub1.set(vals1)
    r1 = sub1.solve(o1["clarabel"])
    assert np.max(np.abs((r1.z - st1.z)[L1.free] - d_newton)) > 1e-2


# --- reduced real cases: deterministic counts ---------------------------------------------------------
@pytest.fixture(scope="module")
def rk4_8():
    return Transcription(dataclasses.replace(load_problem(), nodes=8), "rk4", objective="min-fuel")


# augmented: rk4 min-fuel on 8 nodes from the default guess (the table below), and from a perturbed KKT point
AUG_MIN_FUEL = 17
AUG_LOCAL = {"min-fuel": 16, "max-fuel": 8}


# Deterministic (one BLAS thread, fixed start, fixed Clarabel settings): measured once, asserted exactly.
# rk4 min-fuel on 8 nodes from the default guess; all three reach the same m_N to 1e-8.
EXPECTED_ITERATIONS = {"scvx": 42, "second-order": 19, "ptr": 57, "augmented": AUG_MIN_FUEL}


@pytest.mark.parametrize("variant", ["scvx", "second-order", "ptr", "augmented"])
def test_variants_converge_in_a_bounded_number_of_iterations(rk4_8, variant):
    sol = scvx.solve_from(rk4_8, None, _fo(algorithm=variant))
    again = scvx.solve_from(rk4_8, None, _fo(algorithm=variant))
    assert sol.status == "converged", (variant, sol.status)
    assert sol.stats["iterations"] == again.stats["iterations"]  # deterministic
    assert np.array_equal(sol.X, again.X)
    assert sol.stats["algorithm"] == variant
    assert sol.stats["iterations"] == EXPECTED_ITERATIONS[variant]
    assert sol.m_final == pytest.approx(1.6109559, abs=1e-6)


@pytest.mark.parametrize("objective, s_guess, expected", [("min-fuel", 5.0, AUG_LOCAL["min-fuel"]),
                                                        ("max-fuel", 14.0, AUG_LOCAL["max-fuel"])])
def test_augmented_converges_like_newton_near_the_answer(objective, s_guess, expected):
    """From Ipopt's KKT point perturbed by 1e-3 (scaled), the augmented model ends within 1e-4 of that
    point in a few iterations, the last steps shrinking superlinearly (the second-order model: 12 and 342
    iterations, 2.1e-4 and 4.0e-4 away, linear)."""
    from scvx.subproblem import scale_vector

    t = Transcription(dataclasses.replace(load_problem(), nodes=8), "rk4", objective=objective)
    ip = solvers.get("ipopt").solve(t, straight_line_guess(t.problem, s_guess, lateral_thrust=0.1))
    assert ip.success
    zs = t.pack(ip.X, ip.U, ip.s, ip.Y)
    free = np.nonzero(t.lbz != t.ubz)[0]
    z0 = zs.copy()
    z0[free] += 1e-3 * scale_vector(t, _fo())[free] * np.random.default_rng(0).standard_normal(free.size)
    sol = scvx.solve_from(t, z0, _fo(algorithm="augmented"))
    assert sol.status == "converged" and sol.stats["iterations"] == expected
    assert np.max(np.abs(t.pack(sol.X, sol.U, sol.s, sol.Y) - zs)) <= 1e-4
    steps = [h["step"] for h in sol.history if h["accepted"]][-3:]  # (a step refused on rounding noise repeats)
    assert steps[-1] < 0.1 * steps[-2] and steps[-2] < 0.1 * steps[-3]
    assert all(h["delta"] >= 0.0 for h in sol.history[-3:])  # Newton mode: nothing clipped


def test_cone_site_is_the_constraint():
    """The augmented model's cone data read back from Clarabel: phi is the paper's residual of the
    constraint times one positive factor per constraint (its compiled scaling: 1 / cos(gimbal) for the
    gimbal cone, 1 for the others), its gradient matches finite differences, its Hessian is PSD."""
    from ocp.constraints import Placement

    t = Transcription(dataclasses.replace(load_problem(), nodes=6), "rk4", objective="min-fuel")
    L, sub, _ = subproblem_for(t, _fo(algorithm="augmented"))
    assert {c.name for c in sub.cone_sites} == {"glide_slope", "tilt", "angular_rate", "thrust_max", "gimbal", "speed"}
    rng = np.random.default_rng(3)
    X, U, s = straight_line_guess(t.problem, 5.0, lateral_thrust=0.1)
    z = L.project(t.pack(X + 0.1 * rng.standard_normal(X.shape), U + rng.standard_normal(U.shape), s))
    zf = z[L.free]
    cons = {con.name: con for con, _ in t.path_sites}
    for c in sub.cone_sites:
        con = cons[c.name]
        x = t.unpack(z)["X"][c.k] if con.where is Placement.NODE else None
        u = t.unpack(z)["U"][c.k] if con.where is Placement.CONTROL else None
        factor = 1.0 / np.cos(np.radians(t.problem.gimbal_max_deg)) if c.name == "gimbal" else 1.0
        assert c.phi(zf) == pytest.approx(factor * con.residual(x, u, float(t.unpack(z)["s"]), t.problem), abs=1e-12)
        gr, h = c.grad(zf), 1e-6
        fd = np.array([(c.phi(zf + h * e) - c.phi(zf - h * e)) / (2 * h) for e in np.eye(zf.size)[c.cols]])
        assert np.max(np.abs(gr - fd)) < 1e-6
        assert np.linalg.eigvalsh(c.hess(zf)).min() >= -1e-10


def test_pipeline_adds_both_stages(rk4_8):
    P = solvers.get("pipeline")
    sol = P.solve(rk4_8, straight_line_guess(rk4_8.problem, 5.0, lateral_thrust=0.1), P.load_options())
    st = sol.stats["stages"]
    assert sol.success and sol.solver == "pipeline"
    assert sol.stats["iterations"] == st["scvx"]["iterations"] + st["ipopt"]["iterations"]
    assert sol.stats["wall_s"] == pytest.approx(st["scvx"]["wall_s"] + st["ipopt"]["wall_s"])
    # Ipopt's exact-Hessian phase finishes what the loose SCvx stage left: a KKT point of the NLP
    assert sol.stats["max_violation"] <= 1e-7


def test_clarabel_duals_are_the_nlp_multipliers(rk4_8):
    """The second-order model's multipliers: at Ipopt's KKT point, the first nd duals of the subproblem
    equal Ipopt's multipliers of the dynamics rows (same sign convention: grad f + J^T y = 0)."""
    import casadi as ca

    t = rk4_8
    sol = solvers.get("ipopt").solve(t, straight_line_guess(t.problem, 5.0, lateral_thrust=0.1))
    S = ca.nlpsol("kkt", "ipopt", {"x": t.z, "f": t.f, "g": t.g},
                  {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10})
    r = S(x0=t.pack(sol.X, sol.U, sol.s, sol.Y), lbx=t.lbz, ubx=t.ubz, lbg=t.lbg, ubg=t.ubg)
    z, lam = r["x"].full().ravel(), r["lam_g"].full().ravel()[: t.n_dyn]
    o = _fo(algorithm="second-order")
    L, sub, _ = subproblem_for(t, o)
    st, _ = _start(t, L, z, o)
    rec = IterationRecord(iteration=1, objective=0.0, radius=1e-3, defect_inf=0.0, lambda_scale=1.0)
    st.eta = 1e-3
    vals = _model(L, st, o, rec)
    sub.set(vals)
    res = sub.solve(o["clarabel"])
    assert res.ok and np.max(np.abs(lam)) > 0.1
    assert np.max(np.abs(res.duals[: t.n_dyn] - lam)) < 1e-4 * max(1.0, np.max(np.abs(lam)))


# --- the 'same as Ipopt' column follows the Ipopt case stored now ---------------------------------------
def test_same_as_ipopt_is_judged_again_when_the_ipopt_case_changes(tmp_path, capsys):
    """A reused variants case keeps its SCP starts, but its Ipopt columns are judged against the Ipopt case
    in the folder now: a changed Ipopt answer flips the column without a solve (the committed case is
    reused), a removed one clears it."""
    import json
    import shutil
    from pathlib import Path

    import compare.cli as cli
    from compare import scp

    root = Path(__file__).resolve().parent.parent / "results"
    out = tmp_path / "out"
    ip = out / "ipopt" / "cases" / "rk4_min-fuel.json"
    var = scp.case_file(out, "scvx", "rk4", "min-fuel")
    for src, dst in ((root / "ipopt" / "cases" / "rk4_min-fuel.json", ip),
                     (scp.case_file(root, "scvx", "rk4", "min-fuel"), var)):
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, dst)
    argv = ["scp", "--variants", "scvx", "--methods", "rk4", "--objectives", "min-fuel", "--out", str(out)]

    def same_cell():  # the 'same as Ipopt' column of the row
        lines = (out / "scvx" / "variants.md").read_text().splitlines()
        head = next(l for l in lines if l.startswith("| variant |")).split("|")
        row = next(l for l in lines if l.startswith("| scvx | rk4 |")).split("|")
        return row[head.index(" same as Ipopt ")].strip()

    def run():
        assert cli.main(argv) == 0
        text = capsys.readouterr().out
        assert "converged, median" not in text  # reused: no SCP start was solved
        return text, json.loads(var.read_text())

    text, rec = run()
    assert rec["same_as_ipopt"] is True and rec["ipopt_case"] is not None
    assert rec["kkt_node_distance"] is not None and rec["kkt_within"] is not None  # its own KKT point too
    assert same_cell() == "✓"

    moved = json.loads(ip.read_text())
    moved["solution"]["X"] = [[x + (0.5 if j in (1, 2) else 0.0) for j, x in enumerate(node)]
                              for node in moved["solution"]["X"]]
    ip.write_text(json.dumps(moved))
    text, rec = run()
    assert "'same as Ipopt' judged again against the current Ipopt case: True -> False" in text
    assert rec["same_as_ipopt"] is False and rec["node_distance_to_ipopt"] >= 0.5
    assert same_cell() == "×"

    ip.unlink()
    text, rec = run()
    assert rec["same_as_ipopt"] is None and rec["ipopt_case"] is None


KKT_CASE = dict(algorithm="augmented", aug_model="shift", s_guess=5.0)  # rk4 max-fuel, 15 nodes


def test_a_small_prediction_far_from_a_kkt_point_does_not_stop_the_iteration():
    """The default run's half of the next test (one solve of 126 iterations instead of two): at iteration
    125 the model predicts a reduction below zero for a step whose first-order KKT residual is above 1e-3,
    and under the default KKT test the iteration goes on."""
    t = Transcription(load_problem(), "rk4", objective="max-fuel")
    strict = scvx.solve_from(t, None, _fo(max_iter=126, **KKT_CASE))
    assert strict.status == "max_iterations" and strict.stats["iterations"] == 126
    at = strict.history[124]
    assert at["iteration"] == 125 and at["predicted"] < 0.0 and at["stationarity"] > 1e-3


@pytest.mark.slow
def test_a_small_prediction_far_from_a_kkt_point_is_not_convergence():
    """rk4 max-fuel (15 nodes) from s = 5 under the tangent-shift augmented model: at iteration 125 the
    model predicts a reduction below the tolerance (here, below zero) for a step whose first-order KKT
    residual is 7e-3, at m_N = 1.108 where Ipopt, warm from there, goes on to 1.041. Without the KKT test
    (kkt_tol = 1) that is "converged"; with it the iteration goes on."""
    t = Transcription(load_problem(), "rk4", objective="max-fuel")
    base = KKT_CASE
    loose = scvx.solve_from(t, None, _fo(kkt_tol=1.0, max_iter=200, **base))
    assert loose.status == "converged" and loose.stats["iterations"] == 125
    assert loose.history[-1]["predicted"] < 0.0 and loose.history[-1]["stationarity"] > 1e-3
    strict = scvx.solve_from(t, None, _fo(max_iter=126, **base))
    assert strict.status == "max_iterations" and strict.stats["iterations"] == 126
