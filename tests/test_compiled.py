"""CasADi functions as generated C (ocp/compiled.py) and SCvx with `subproblem.compiled_functions`: the
compiled function is the symbolic one, its build is cached by expression, a missing compiler is an error,
and an SCvx solve gives the same answer either way. A 5-node trapezoidal problem keeps the builds small."""
import dataclasses

import numpy as np
import pytest

import ocp.compiled as C
import scvx
from ocp.build_cache import BUILD_DIR_ENV, BuildError
from ocp.problem import IM, NX, load_problem, straight_line_guess
from ocp.transcription import Transcription
from scvx.build import subproblem_for
from scvx.polish import polisher_for


def _tr(scheme="trapezoidal", nodes=5, objective="min-fuel"):
    return Transcription(dataclasses.replace(load_problem(), nodes=nodes), scheme, objective=objective)


@pytest.fixture(scope="module")
def tr5():
    return _tr()


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """One build root for the module: the solve test reuses the Jacobian test's build."""
    return tmp_path_factory.mktemp("builds")


def _folders(root):
    return sorted(p.name for p in (root / C.KIND).iterdir() if (p / "key.json").is_file())


def test_compiled_jacobian_equals_the_symbolic_one(tr5, root):
    f = tr5.function("jac_g_dyn")
    c = C.compiled(f, root)
    assert c.is_a("External") and c.name() == f.name()
    assert c.sparsity_in(0) == f.sparsity_in(0) and c.sparsity_out(0) == f.sparsity_out(0)
    rng = np.random.default_rng(0)
    for _ in range(3):
        z = rng.uniform(0.5, 2.0, tr5.n_z)  # positive mass and dilation, any state
        a, b = np.asarray(f(z).nonzeros()), np.asarray(c(z).nonzeros())
        assert np.all(np.isfinite(a))
        assert np.max(np.abs(a - b)) <= 1e-13 * max(1.0, np.max(np.abs(a)))
    # the buffered call (what the hot paths use) gives the same nonzeros
    assert np.array_equal(C.Buffered(c)(z)[0], b)
    info = C.build_info(f, root)
    assert info["folder"] and info["compile_flags"] == list(C.default_flags()) and info["compile_s"] > 0


def test_build_is_reused_and_rebuilt_when_the_expression_changes(tr5, root, monkeypatch):
    f = tr5.function("jac_g_dyn")
    C.compiled(f, root)
    before = _folders(root)
    # a new process (empty memo) with a new transcription of the same problem: the same folder, no build
    monkeypatch.setattr(C, "_MEMO", {})
    monkeypatch.setattr(C, "_build", lambda *a: pytest.fail("rebuilt an expression that is in the cache"))
    again = C.compiled(_tr().function("jac_g_dyn"), root)
    assert _folders(root) == before
    z = np.full(tr5.n_z, 0.5)
    assert np.array_equal(np.asarray(again(z).nonzeros()), np.asarray(f(z).nonzeros()))
    assert C.compiled(f, root) is again  # the memo: loaded once per process
    monkeypatch.undo()
    # another objective, another scheme: other expressions, other folders
    lo, hi = C.compiled(tr5.function("f"), root), C.compiled(_tr(objective="max-fuel").function("f"), root)
    C.compiled(_tr("gl1", nodes=4).function("g_dyn"), root)
    assert len(_folders(root)) == len(before) + 3
    m_N = z[(tr5.N - 1) * NX + IM]
    assert float(lo(z)) == -m_N and float(hi(z)) == m_N  # two libraries, one symbol name: each its own


def test_a_missing_compiler_is_a_build_error(tmp_path, monkeypatch, tr5):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(BuildError, match="/nonexistent/cc"):
        C.compiled(tr5.function("f"), tmp_path)
    assert not list(tmp_path.glob(f"{C.KIND}/*/key.json"))  # nothing that looks finished
    monkeypatch.setenv(BUILD_DIR_ENV, str(tmp_path / "other"))
    with pytest.raises(BuildError, match="/nonexistent/cc"):  # the SCvx option says the same, no fall-back
        subproblem_for(_tr(nodes=4), scvx.load_options(compiled=True))


@pytest.mark.slow  # compiles the linearization, Hessian blocks and polish of a real transcription (~13 s)
def test_scvx_with_compiled_functions_gives_the_same_answer(tr5, root, monkeypatch):
    monkeypatch.setenv(BUILD_DIR_ENV, str(root))
    g = straight_line_guess(tr5.problem, 5.0, lateral_thrust=0.1)
    plain = scvx.solve_from(tr5, g, scvx.load_options(compiled=False))
    o = scvx.load_options(compiled=True)
    comp = scvx.solve_from(tr5, g, o)
    assert plain.status == comp.status == "converged"
    assert plain.stats["iterations"] == comp.stats["iterations"]
    assert abs(plain.m_final - comp.m_final) <= 1e-9
    assert plain.stats["polished"] == comp.stats["polished"]
    assert (plain.stats["polish"] or {}).get("status") == (comp.stats["polish"] or {}).get("status")
    assert np.max(np.abs(plain.X - comp.X)) <= 1e-9
    # the compiled run did run generated C: linearization, model Hessian blocks and polish
    L = subproblem_for(tr5, o)[0]
    assert L.lin.jac_fun.is_a("External") and L.hessian.block_fun.is_a("External")
    pol = polisher_for(tr5, o)
    assert pol.compiled and pol is not polisher_for(tr5) and not polisher_for(tr5).compiled
