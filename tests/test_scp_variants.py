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
from scvx.models import model_for
from scvx.solver import start_state
from scvx.state import IterationRecord
from scvx.step import model_values


def _fo(**overrides) -> scvx.Options:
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


def test_second_order_step_equals_newtons_step_for_a_quadratic_objective():
    variant = "second-order"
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
    st, _ = start_state(t, L, model_for(o), z_ref_holder["z0"], o)
    rec = IterationRecord(iteration=1, objective=0.0, radius=st.eta, defect_inf=0.0, lambda_scale=1.0)
    vals = model_values(L, st, model_for(o), o, rec)
    sub.set(vals)
    r = sub.solve(o.clarabel)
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
    st1, _ = start_state(t, L1, model_for(o1), z_ref_holder["z0"], o1)
    vals1 = model_values(L1, st1, model_for(o1), o1, rec)
    sub1.set(vals1)
    r1 = sub1.solve(o1.clarabel)
    assert np.max(np.abs((r1.z - st1.z)[L1.free] - d_newton)) > 1e-2


# --- reduced real cases: deterministic counts ---------------------------------------------------------
@pytest.fixture(scope="module")
def rk4_8():
    return Transcription(dataclasses.replace(load_problem(), nodes=8), "rk4", objective="min-fuel")


# Deterministic (one BLAS thread, fixed start, fixed Clarabel settings): measured once, asserted exactly.
# rk4 min-fuel on 8 nodes from the default guess; all three reach the same m_N to 1e-8.
EXPECTED_ITERATIONS = {"scvx": 42, "second-order": 19, "ptr": 57}


@pytest.mark.parametrize("variant", ["scvx", "second-order", "ptr"])
def test_variants_converge_in_a_bounded_number_of_iterations(rk4_8, variant):
    sol = scvx.solve_from(rk4_8, None, _fo(algorithm=variant))
    again = scvx.solve_from(rk4_8, None, _fo(algorithm=variant))
    assert sol.status == "converged", (variant, sol.status)
    assert sol.stats["iterations"] == again.stats["iterations"]  # deterministic
    assert np.array_equal(sol.X, again.X)
    assert sol.stats["algorithm"] == variant
    assert sol.stats["iterations"] == EXPECTED_ITERATIONS[variant]
    assert sol.m_final == pytest.approx(1.6109559, abs=1e-6)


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
    st, _ = start_state(t, L, model_for(o), z, o)
    rec = IterationRecord(iteration=1, objective=0.0, radius=1e-3, defect_inf=0.0, lambda_scale=1.0)
    st.eta = 1e-3
    vals = model_values(L, st, model_for(o), o, rec)
    sub.set(vals)
    res = sub.solve(o.clarabel)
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
    from compare.sweeps import scp

    root = Path(__file__).resolve().parent.parent / "results"
    out = tmp_path / "out"
    ip = out / "ipopt" / "cases" / "rk4_min-fuel.json"
    var = scp.case_file(out, "scvx-fo", "rk4", "min-fuel")
    for src, dst in ((root / "ipopt" / "cases" / "rk4_min-fuel.json", ip),
                     (scp.case_file(root, "scvx-fo", "rk4", "min-fuel"), var)):
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, dst)
    argv = ["scp", "--variants", "scvx-fo", "--methods", "rk4", "--objectives", "min-fuel", "--out", str(out)]

    def same_cell():  # the 'same as Ipopt' column of the row
        lines = (out / "scvx" / "variants.md").read_text().splitlines()
        head = next(l for l in lines if l.startswith("| variant |")).split("|")
        row = next(l for l in lines if l.startswith("| scvx-fo | rk4 |")).split("|")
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


# rk4 min-fuel, 15 nodes, second-order model from s = 4 (measured once, deterministic)
KKT_CASE = dict(algorithm="second-order", s_guess=4.0)
KKT_LOOSE_STOP, KKT_STOP = 33, 35


def test_a_small_prediction_with_a_kkt_residual_above_kkt_tol_does_not_stop_the_iteration():
    """At iteration 33 the model predicts a reduction below the convergence tolerance for a step whose
    first-order KKT residual is 1.2e-5: without the KKT test (kkt_tol = 1) that is "converged"; under the
    default kkt_tol = 1e-5 the iteration goes on, to a step whose residual is within it, two iterations
    later, landing at least as much mass."""
    t = Transcription(load_problem(), "rk4", objective="min-fuel")
    loose = scvx.solve_from(t, None, _fo(kkt_tol=1.0, **KKT_CASE))
    strict = scvx.solve_from(t, None, _fo(**KKT_CASE))
    assert loose.status == strict.status == "converged"
    assert loose.stats["iterations"] == KKT_LOOSE_STOP and strict.stats["iterations"] == KKT_STOP
    at = strict.history[KKT_LOOSE_STOP - 1]
    assert at["predicted"] <= 1e-8 * (2.0 + abs(at["objective"])) and at["stationarity"] > strict.options["kkt_tol"]
    assert strict.history[-1]["stationarity"] <= strict.options["kkt_tol"]
    assert strict.m_final >= loose.m_final - 1e-12


def test_one_scp_case_validates_its_options_once(tmp_path, monkeypatch, capsys):
    """`scp` validates each variant's options once for the command (the CLI's pre-check) and every start
    and every solve of the case uses that frozen value: one `scvx.options.validate` call in all, where the
    case's 15 starts once re-read and re-validated the file about 30 times."""
    import compare.cli as cli
    import scvx.options as so

    calls = []
    real = so.validate
    monkeypatch.setattr(so, "validate", lambda data: calls.append(1) or real(data))
    argv = ["scp", "--variants", "ptr", "--methods", "rk4", "--objectives", "min-fuel", "--max-iter", "3",
            "--workers", "0", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    rec = __import__("json").loads((tmp_path / "scvx" / "variants" / "cases" / "ptr_rk4_min-fuel.json").read_text())
    assert rec["starts"] == 15 and rec["median_iterations"] == 3  # every start ran, at the cap
    assert len(calls) == 1


def test_one_name_per_recipe_everywhere():
    """Every SCvx recipe has one name, the same under --solver, scp --variants and the results: the
    registry's SCvx-family entries, the recipes and the scp table's variants are one set, with no alias."""
    from compare.sweeps import scp
    from scvx.recipes import RECIPES, SOLVERS

    family = {name for name, target in solvers.REGISTRY.items() if target.startswith("scvx.")}
    assert family == set(RECIPES) == set(SOLVERS) == set(scp.VARIANTS)
    assert len({tuple(sorted(pinned.items())) for _, pinned in RECIPES.values()}) == len(RECIPES)  # no alias
    assert all(solvers.get(n).name == n for n in family)
