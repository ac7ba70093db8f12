"""The NLP families at compiled speed (nlp/compiled_nlp.py) and Fatrop's two-phase recipe (nlp/fatrop.py):
the compiled functions are the plugin's own to round-off, the solver runs them, their builds are cached by
expression, a missing compiler is an error; Ipopt gives the same iterates either way, and Fatrop after
Ipopt's limited-memory phase reaches Ipopt's point. A 5-node trapezoidal problem keeps each build under
two seconds (its own build root per module, so the suite never touches the machine's cache)."""
import dataclasses

import casadi as ca
import numpy as np
import pytest

from compare import solvers
from nlp import compiled_nlp, fatrop
from ocp.build_cache import BUILD_DIR_ENV, BuildError
from ocp.problem import load_problem, straight_line_guess
from ocp.transcription import Transcription

PLAIN = {"print_time": False, "ipopt.sb": "yes", "ipopt.print_level": 0}


def _tr(objective="min-fuel", nodes=5):
    return Transcription(dataclasses.replace(load_problem(), nodes=nodes), "trapezoidal", objective=objective)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("nlp_builds")


@pytest.fixture()
def builds(root, monkeypatch):
    monkeypatch.setenv(BUILD_DIR_ENV, str(root))
    return root


def _problem(tr):
    return {"x": tr.z, "f": tr.f, "g": tr.g}


def test_compiled_functions_are_the_plugins_own_and_are_run(builds):
    tr = _tr()
    plain, none = compiled_nlp.nlpsol("p", "ipopt", _problem(tr), PLAIN, compiled=False)
    comp, facts = compiled_nlp.nlpsol("c", "ipopt", _problem(tr), PLAIN, compiled=True)
    assert none == {} and set(facts["compiled"]) == set(compiled_nlp.COMPILED)
    rng = np.random.default_rng(3)
    for name in compiled_nlp.COMPILED:
        a, b = plain.get_function(name), comp.get_function(name)
        assert b.is_a("External") and not a.is_a("External")  # the solver holds the generated C
        args = [rng.normal(size=a.sparsity_in(i).shape) for i in range(a.n_in())]
        for i in range(a.n_out()):
            assert a.sparsity_out(i) == b.sparsity_out(i)
            x, y = np.asarray(ca.DM(a(*args)[i] if a.n_out() > 1 else a(*args))), \
                np.asarray(ca.DM(b(*args)[i] if b.n_out() > 1 else b(*args)))
            assert np.max(np.abs(x - y)) <= 1e-12 * max(1.0, np.max(np.abs(x))), name


def test_builds_are_reused_and_rebuilt_when_the_expression_changes(builds):
    tr = _tr()
    compiled_nlp.nlpsol("c", "ipopt", _problem(tr), PLAIN, compiled=True)
    _, again = compiled_nlp.nlpsol("c2", "ipopt", _problem(_tr()), PLAIN, compiled=True)
    assert not any(f["built_now"] for f in again["compiled"].values())
    # max-fuel: the same constraints, and an objective (+m_N against -m_N) linear like min-fuel's, so the same
    # Lagrangian Hessian: only the gradient is another expression
    _, facts = compiled_nlp.nlpsol("c3", "ipopt", _problem(_tr("max-fuel")), PLAIN, compiled=True)
    assert {n for n, f in facts["compiled"].items() if f["built_now"]} == {"nlp_grad_f"}
    # another grid: every expression is another one
    _, facts = compiled_nlp.nlpsol("c4", "ipopt", _problem(_tr(nodes=4)), PLAIN, compiled=True)
    assert all(f["built_now"] for f in facts["compiled"].values())


def test_ipopt_compiled_gives_the_same_iterates(builds):
    tr = _tr()
    g = straight_line_guess(tr.problem, 5.0, lateral_thrust=0.1)
    ip = solvers.get("ipopt")
    a = ip.solve(tr, g, ip.load_options())
    b = ip.solve(tr, g, ip.load_options(**{"build.compiled_functions": True}))
    assert a.success and b.success
    assert [p["iterations"] for p in a.stats["phases"]] == [p["iterations"] for p in b.stats["phases"]]
    assert abs(a.objective - b.objective) <= 1e-10
    assert np.max(np.abs(a.X - b.X)) <= 1e-8


def test_a_missing_compiler_is_a_build_error_for_the_nlp_families(tmp_path, monkeypatch):
    monkeypatch.setenv(BUILD_DIR_ENV, str(tmp_path))
    monkeypatch.setenv("CC", "/nonexistent/cc")
    tr = _tr(nodes=4)
    g = straight_line_guess(tr.problem, 5.0, lateral_thrust=0.1)
    for name in ("ipopt", "fatrop"):
        s = solvers.get(name)
        with pytest.raises(BuildError, match="/nonexistent/cc"):
            s.solve(tr, g, s.load_options(**{"build.compiled_functions": True}))


def test_fatrop_after_the_limited_memory_phase_reaches_ipopts_point(builds):
    tr = _tr()
    g = straight_line_guess(tr.problem, 5.0, lateral_thrust=0.1)
    ip, fat = solvers.get("ipopt"), solvers.get("fatrop")
    ref = ip.solve(tr, g, ip.load_options())
    o = fat.load_options()
    assert o["phase1"]["enabled"] and o["phase1"]["settings"]["hessian_approximation"] == "limited-memory"
    for compiled in (False, True):
        s = fat.solve(tr, g, fat.load_options(**{"build.compiled_functions": compiled}))
        assert s.success, s.status
        assert [p["phase"] for p in s.stats["phases"]] == ["phase1", "fatrop"]
        # phase 1 is Ipopt's own: the same iterations as Ipopt's phase 1 from the same guess
        assert s.stats["phases"][0]["iterations"] == ref.stats["phases"][0]["iterations"]
        assert abs(s.m_final - ref.m_final) <= 1e-7
        assert np.max(np.abs(s.X - ref.X)) <= 1e-5
    # a near-minimizer goes to Fatrop alone; phase 1 off is the one-phase recipe
    warm = fat.solve(tr, ref, o, warm=True)
    assert warm.success and [p["phase"] for p in warm.stats["phases"]] == ["fatrop"]
    cold = fat.solve(tr, g, fat.load_options(**{"phase1.enabled": False}))
    assert [p["phase"] for p in cold.stats["phases"]] == ["fatrop"]


@pytest.mark.parametrize("over, key", [
    ({"phase2.mu_init": 0.0}, "phase2.mu_init"), ({"phase2.bound_push": 2.0}, "phase2.bound_push"),
    ({"phase1.enabled": 1}, "phase1.enabled"), ({"build.compiled_functions": "yes"}, "build.compiled_functions"),
    ({"phase3.mu_init": 1.0}, "phase3.mu_init"), ({"warm.bound_push": 1e-3}, "warm.bound_push"),
])
def test_fatrop_options_name_the_bad_key(over, key):
    from ocp.config import ConfigError
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        fatrop.load_options(**over)
