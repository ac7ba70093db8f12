"""The polish's KKT matrices with a lifted scheme's stages condensed out (scvx/kkt_condense.py): the same
solutions as the full factor to round-off, the same SCvx iterates, and the full factor where the blocks are
small (TR-BDF2) or not whole. Reduced real transcriptions (6 nodes) keep it to a few seconds."""
import dataclasses

import numpy as np
import pytest

from compare import solvers
from ocp.problem import load_problem, straight_line_guess
from ocp.transcription import Transcription
from scvx import polish as P


def _tr(scheme, objective="min-fuel", nodes=6):
    return Transcription(dataclasses.replace(load_problem(), nodes=nodes), scheme, objective=objective)


def _patterns(t, z, y):
    """(full, condensed) KKTPattern of the active set at z, with the Hessian and Jacobian nonzeros."""
    full, cond = P.NewtonPolish(t, condense=False), P.NewtonPolish(t)
    g, jn, _gf, _f = full.parts(z)
    rows, _b, bnd, _bv = full.identify(z, g, np.arange(t.n_z), 1e-2)
    F = np.setdiff1d(np.arange(t.n_z), bnd)
    scale = np.ones(t.n_z)
    return full.pattern(rows, F, scale), cond.pattern(rows, F, scale), full.hess_nz(z, y), jn


@pytest.mark.parametrize("scheme", ["gl3", "gl2"])
def test_condensed_factor_solves_the_same_system(scheme):
    t = _tr(scheme)
    ref = solvers.get("ipopt").solve(t, straight_line_guess(t.problem, 5.0, lateral_thrust=0.1))
    z = t.pack(ref.X, ref.U, ref.s, ref.Y)
    y = np.random.default_rng(0).normal(size=t.g.shape[0])
    full, cond, hn, jn = _patterns(t, z, y)
    assert full.condensed is None and cond.condensed is not None
    rhs = np.random.default_rng(1).normal(size=full.n)
    for a, b in ((full.newton(hn, jn, 1e-3), cond.newton(hn, jn, 1e-3)), (full.rows(jn), cond.rows(jn))):
        xa, xb = a.solve(rhs), b.solve(rhs)
        assert np.max(np.abs(xa - xb)) <= 1e-9 * max(1.0, np.max(np.abs(xa)))


def test_every_lifted_scheme_condenses_and_an_explicit_one_has_nothing_to():
    # TR-BDF2 lifts one stage (NX unknowns) per interval, the fewest of the lifted schemes
    assert len(P.NewtonPolish(_tr("trbdf2")).stages) == _tr("trbdf2").problem.nodes - 1
    assert P.NewtonPolish(_tr("rk4")).stages is None


def test_scvx_iterates_are_the_same_condensed(monkeypatch):
    t = _tr("gl2")
    assert P.polisher_for(t).stages is not None
    g = straight_line_guess(t.problem, 5.0, lateral_thrust=0.1)
    S = solvers.get("scvx")
    o = S.load_options()
    runs = {True: S.solve(t, g, o)}
    monkeypatch.setattr(P, "CONDENSE_MIN_STAGES", 10 ** 9)  # a fresh transcription's polisher: full factor
    tr = _tr("gl2")
    assert P.polisher_for(tr).stages is None
    runs[False] = S.solve(tr, g, o)
    a, b = runs[False], runs[True]
    assert a.status == b.status == "converged" and a.stats["polished"] and b.stats["polished"]
    assert a.stats["iterations"] == b.stats["iterations"]
    assert [e[:3] for e in a.stats["polish_log"]] == [e[:3] for e in b.stats["polish_log"]]
    assert abs(a.objective - b.objective) <= 1e-12 and np.max(np.abs(a.X - b.X)) <= 1e-10
