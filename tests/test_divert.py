"""The divert benchmark: the glide-slope cone at the landing site in every rendering, one real divert case
per solver, Fatrop's stage-wise NLP equal to the Transcription's, resumable sweeps, config errors."""
import dataclasses
import json
import math

import casadi as ca
import cvxpy as cp
import numpy as np
import pytest

import ocp
from compare.sweeps import divert, divert_report
from compare import solvers
from compare.judge.validate import load_validation
from nlp.fatrop import load_options as fatrop_options
from nlp.fatrop_nlp import FatropNLP, FatropStructureError
from ocp.config import ConfigError
from ocp.constraints import by_name
from ocp.problem import IR, NX
from ocp.transcription import Transcription

SITE = 3.0


@pytest.fixture(scope="module")
def p():
    return ocp.load_problem()


def _renderings(x, p):
    """Glide-slope value in the three renderings at a numeric state: numpy residual (<= 0 feasible),
    the CasADi rows' slack (>= 0 feasible, min over rows) and the CVXPY constraint's violation."""
    gs = by_name("glide_slope")
    num = gs.residual(x, None, 1.0, p)
    xs = ca.SX.sym("x", NX)
    rows = gs.casadi(xs, None, None, p)
    f = ca.Function("g", [xs], [ca.vertcat(*[e for e, _, _ in rows])])
    vals = f(x).full().ravel()
    cas = min(v - lo for v, (_, lo, _) in zip(vals, rows))
    xv = cp.Variable(NX)
    xv.value = np.asarray(x, float)
    cvx = max(c.violation().max() for c in gs.cvxpy(xv, None, None, p))
    return num, cas, cvx


@pytest.mark.parametrize("inside", [True, False])
def test_glide_slope_cone_apex_at_the_site(p, inside):
    q = p.with_target((0.0, 0.0, SITE))
    tan = math.tan(math.radians(p.glide_slope_deg))
    h = 2.0
    for phi in np.linspace(0.0, 2 * math.pi, 7):
        radius = h * tan * (0.9 if inside else 1.1)
        x = np.zeros(NX)
        x[1], x[2], x[3] = h, radius * math.cos(phi), SITE + radius * math.sin(phi)
        num, cas, cvx = _renderings(x, q)
        assert (num < 0) == inside and (cas > 0) == inside and (cvx <= 1e-12) == inside
        # the same point shifted by the site is the nominal problem's point: the same value
        x_nominal = x.copy()
        x_nominal[3] -= SITE
        assert _renderings(x_nominal, p)[0] == pytest.approx(num, abs=1e-12)
    apex = np.zeros(NX)
    apex[3] = SITE
    assert all(abs(v) < 1e-12 for v in _renderings(apex, q))


def test_nominal_glide_slope_expressions_unchanged(p):
    """Site at the origin: the CasADi rows are exactly the original ones (nothing subtracted)."""
    xs = ca.SX.sym("x", NX)
    rows = by_name("glide_slope").casadi(xs, None, None, p)
    t2 = math.tan(math.radians(p.glide_slope_deg)) ** 2
    orig = [xs[1], xs[1] * xs[1] * t2 - (xs[2] * xs[2] + xs[3] * xs[3])]
    for (e, _, _), o in zip(rows, orig):
        assert str(e) == str(o)


def test_site_outside_the_initial_cone_is_rejected(p):
    with pytest.raises(ValueError, match="glide_slope"):
        Transcription(divert.site_problem(p, 21.0), "rk4", objective="feasibility")


@pytest.mark.parametrize("solver", ["ipopt", "scvx", "fatrop"])
def test_one_real_divert_case_per_solver(p, solver):
    small = dataclasses.replace(p, nodes=8)
    cfg = divert.load_divert()
    rec = divert.run_case(small, {"site": "D1", "distance": SITE}, "rk4", solver, cfg, load_validation(), repeats=1)
    assert rec["feasible"], rec["status"]
    assert set(divert_report.ROW_KEYS) <= set(rec)
    X = np.array(rec["X"])
    assert np.allclose(X[-1, IR], [0.0, 0.0, SITE], atol=1e-9)     # the target reached
    q = divert.site_problem(small, SITE)
    gs = by_name("glide_slope")
    assert max(gs.residual(x, None, 1.0, q) for x in X[:-1]) <= 1e-6   # inside the cone at the site
    assert rec["eps_ol"] is not None and rec["eps_ol"] < 1.0
    assert rec["iterations"] > 0 and rec["wall_s"] > 0 and rec["eval_s"] >= 0 and rec["other_s"] >= 0


@pytest.mark.parametrize("method", ["rk4", "gl2", "trapezoidal", "lobatto3a"])
def test_fatrop_stage_form_is_the_same_nlp(p, method):
    small = dataclasses.replace(p, nodes=6).with_target((0.0, 0.0, SITE))
    tr = Transcription(small, method, objective="max-fuel")
    F = FatropNLP(tr)
    rng = np.random.default_rng(7)
    z = rng.normal(size=tr.n_z)
    z[tr.ix_s] = 4.0
    w = F.embed(z)
    assert np.array_equal(F.unembed(w), z)
    g = tr.function("g")(z).full().ravel()
    gF = ca.Function("gF", [F.w], [F.g])(w).full().ravel()
    src = F.row_source
    mapped = [i for i, r in enumerate(src) if r is not None]
    assert sorted(src[i] for i in mapped) == list(range(tr.g.shape[0]))   # every row once
    assert np.allclose(gF[mapped], g[[src[i] for i in mapped]], rtol=0, atol=1e-12)
    assert np.all(gF[[i for i, r in enumerate(src) if r is None]] == 0.0)  # s and end-node copies agree
    assert np.array_equal(F.lbg[mapped], tr.lbg[[src[i] for i in mapped]])
    assert float(ca.Function("fF", [F.w], [F.f])(w)) == float(tr.function("f")(z))
    for iw, iz in F._perm.items():
        assert F.lbw[iw] == tr.lbz[iz] and F.ubw[iw] == tr.ubz[iz]
    st = F.structure()
    assert sum(st["nx"]) + sum(st["nu"]) == F.n_w and sum(st["ng"]) + sum(st["nx"][1:]) == F.g.shape[0]
    assert F.end_lifted == [method in ("trapezoidal",)] * tr.K


def test_fatrop_refuses_multistep_with_reason(p):
    small = dataclasses.replace(p, nodes=8)
    tr = Transcription(small, "bdf4", objective="feasibility")
    with pytest.raises(FatropStructureError, match="4-step"):
        FatropNLP(tr)
    sol = solvers.get("fatrop").solve(tr, ocp.straight_line_guess(small, 5.0, lateral_thrust=0.1))
    assert not sol.success and sol.status.startswith("structure:")


def test_sweep_resumes_from_case_files(p, tmp_path, monkeypatch):
    small = dataclasses.replace(p, nodes=8)
    cfg = divert.load_divert()
    site = {"site": "D1", "distance": SITE}
    recs = divert.sweep(small, cfg, tmp_path, ["ipopt"], ["rk4"], [site], repeats=1, progress=lambda *_: None)
    assert recs[0]["feasible"] and divert.case_path(tmp_path, "D1", "rk4", "ipopt").is_file()
    monkeypatch.setattr(divert, "run_case", lambda *a, **k: pytest.fail("a finished case was solved again"))
    again = divert.sweep(small, cfg, tmp_path, ["ipopt"], ["rk4"], [site], repeats=1, progress=lambda *_: None)
    assert again[0]["wall_s"] == recs[0]["wall_s"]
    assert json.loads(divert.case_path(tmp_path, "D1", "rk4", "ipopt").read_text())["status"] == recs[0]["status"]


def test_config_errors_name_the_key(tmp_path):
    bad = tmp_path / "fatrop.toml"
    bad.write_text("[fatrop]\ntol = 1e-8\nconstr_viol_tol = 1e-8\nacceptable_iter = 15\nmax_iter = 0\n"
                   "print_level = 0\n")
    with pytest.raises(ConfigError, match="fatrop.max_iter"):
        fatrop_options(str(bad))
    bad.write_text("[fatrop]\ntol = 1e-8\nwarm_start = true\n")
    with pytest.raises(ConfigError, match="fatrop.warm_start"):
        fatrop_options(str(bad))
    dv = tmp_path / "divert.toml"
    dv.write_text("[sites]\ndistances = [6.0, 3.0]\n")
    with pytest.raises(ConfigError, match="sites.distances"):
        divert.load_divert(str(dv))
