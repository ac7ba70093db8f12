"""Build once, solve many: one subproblem per transcription (and structural options), cached on it.

The cache belongs to this family (a weak map from transcription to its subproblems, so nothing is hung
on the shared Transcription and a cache goes when its transcription goes), keyed by what changes the
subproblem's structure: back-end, trust-region norm and scales. Everything else (lambda and weights,
radius, tolerances, Clarabel settings) is a parameter value or a solver setting and needs no rebuild.
"""
from __future__ import annotations

import time
import weakref

import cvxpy as cp

from ocp.problem import straight_line_guess

from .conic import ClarabelSubproblem
from .condense import CondensedSubproblem
from .subproblem import CvxpySubproblem, Layout, all_finite, reference_values

_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _structure_key(o) -> tuple:
    scales = (o.scale_m, o.scale_r, o.scale_v, o.scale_q, o.scale_omega, o.scale_thrust, o.scale_s)
    return (o.backend, o.conic_solver, o.compiled, o.condense, o.dense_blocks, o.tr_norm, scales, o.algorithm != "scvx")


def subproblem_for(transcription, options):
    """The cached (layout, subproblem, build seconds) of a transcription; built and warmed on first use.

    Build = layout (CasADi functions, Jacobian block structure) + subproblem construction + one warm-up
    solve at the straight-line guess (CVXPY's DPP compile happens there for the cvxpy back-end).
    """
    cache = _CACHE.setdefault(transcription, {})
    key = _structure_key(options)
    if key not in cache:
        t0 = time.perf_counter()
        layout = Layout(transcription, options)
        if options.backend == "cvxpy":
            sub = CvxpySubproblem(layout)
        else:
            kind = CondensedSubproblem if layout.condensed else ClarabelSubproblem
            sub = kind(layout, options.conic_solver, options.dense_blocks)
        vals = setup_values(layout, options)
        if all_finite(vals):
            sub.set(vals)
            try:
                sub.solve(options.conic_settings())
            except cp.error.SolverError:
                pass  # the real solve will meet and record it
        cache[key] = (layout, sub, time.perf_counter() - t0)
    return cache[key]


def cached_subproblems(transcription) -> dict:
    """The built subproblems of a transcription, by structure key (empty before the first solve)."""
    return dict(_CACHE.get(transcription, {}))


def setup_values(layout, options) -> dict:
    """The subproblem's values at the set-up point: the planar straight-line guess at options' s_guess,
    linear model (no curvature). The build's warm-up solve and every solve's Clarabel set-up
    (`ClarabelSubproblem.fresh`) use it, so Clarabel's equilibration depends on the options only."""
    t = layout.t
    X, U, s = straight_line_guess(t.problem, options.s_guess)
    z = layout.project(t.pack(X, U, s))
    return reference_values(layout, z, layout.lin.residual(z), options.eta0, layout.penalty_rows(options))
