"""How the paper's Table I must have counted NNZ: its lifted schemes counted in the stage-derivative form.

Our transcription lifts an implicit Runge-Kutta stage as its stage *state* Y_i (Y_i = x_k + h s Σ_j a_ij f(Y_j)),
so the Hessian of each f(Y_j) touches only Y_j, u_k and s. Written with the stage *derivatives* K_i as the
variables (K_i = s f(x_k + h Σ_j a_ij K_j, u_k), x_{k+1} = x_k + h Σ_i b_i K_i), the same map couples every
stage of an interval with x_k in the Hessian: same variable count, many more non-zeros. TR-BDF2 is the same
scheme written as its two steps (a trapezoidal step to x_k+γ, lifted, then BDF2 to x_{k+1}), which lifts one
state where the tableau form lifts one and couples more. Both are the same discrete maps as ours; only the
count differs. The path constraints and the objective are the project's (those of the explicit schemes,
where our count and the paper's agree to a few entries).

The counts are structural (CasADi sparsity propagation), Jacobian plus lower Hessian of the Lagrangian, as
Transcription.footprint counts ours.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ocp import methods as M
from ocp.model import vector_field_sx
from ocp.problem import NU, NX
from ocp.transcription import Transcription

# The schemes whose stages Table I lifts (its Vars column above 253), and how the paper's count writes them.
K_FORM = ("gl2", "lobatto3a", "gl3")   # every stage's derivative a variable (Lobatto IIIA: all three, 841 vars)
TWO_STEP = ("trbdf2",)                 # the trapezoidal step's end state a variable, then BDF2


def _count(base: Transcription, lifted: list, dynamics: list) -> dict:
    """Jacobian + lower-Hessian non-zeros of base's path constraints and objective with `dynamics` rows
    over base's nodes, controls, dilation and the `lifted` variables."""
    z = ca.vertcat(base.z, *lifted)
    g = ca.vertcat(*dynamics, base.g[base.n_dyn:])
    lam = ca.SX.sym("lam", g.shape[0])
    jac = ca.jacobian_sparsity(g, z)
    hess = ca.jacobian_sparsity(ca.gradient(base.f + ca.dot(lam, g), z), z)
    rows, cols = (np.asarray(v) for v in hess.get_triplet())
    return {"vars": int(z.shape[0]), "nnz": int(jac.nnz() + (rows >= cols).sum())}


def _nodes(base: Transcription, k: int):
    z, N = base.z, base.problem.nodes
    x = [z[base.ix_X + i * NX: base.ix_X + (i + 1) * NX] for i in (k, k + 1)]
    return x[0], x[1], z[base.ix_U + k * NU: base.ix_U + (k + 1) * NU], z[base.ix_s]


def k_form(problem, mid: str) -> dict:
    """Every stage derivative K_i of every interval a variable."""
    m, h = M.get(mid), problem.h
    A, b, S = m.A_float, m.b_float, m.s
    base = Transcription(problem, "rk4", objective="max-fuel")  # explicit: nodes, controls, s, no stages
    lifted, rows = [], []
    for k in range(problem.intervals):
        xk, x1, u, s = _nodes(base, k)
        Kv = ca.SX.sym(f"K{k}", NX * S)
        lifted.append(Kv)
        Ks = [Kv[i * NX:(i + 1) * NX] for i in range(S)]
        for i in range(S):
            rows.append(Ks[i] - s * vector_field_sx(xk + h * sum(A[i, j] * Ks[j] for j in range(S) if A[i, j]),
                                                    u, problem))
        rows.append(x1 - xk - h * sum(b[i] * Ks[i] for i in range(S)))
    return _count(base, lifted, rows)


def two_step_trbdf2(problem) -> dict:
    """TR-BDF2 as the trapezoidal step to x_k+γ (lifted) followed by BDF2 (Hosea & Shampine 1996, γ = 2 − √2)."""
    g, h = 2.0 - np.sqrt(2.0), problem.h
    base = Transcription(problem, "rk4", objective="max-fuel")
    lifted, rows = [], []
    for k in range(problem.intervals):
        xk, x1, u, s = _nodes(base, k)
        y = ca.SX.sym(f"Y{k}", NX)
        lifted.append(y)

        def f(v):
            return s * vector_field_sx(v, u, problem)

        rows.append(y - xk - (g * h / 2) * (f(xk) + f(y)))
        rows.append(x1 - y / (g * (2 - g)) + ((1 - g) ** 2 / (g * (2 - g))) * xk - ((1 - g) / (2 - g)) * h * f(x1))
    return _count(base, lifted, rows)


def paper_form_counts(problem) -> dict:
    """{scheme: {vars, nnz, form}} for every Table I scheme: the lifted ones counted as the paper must have
    (K_FORM, TWO_STEP), the others as our transcription counts them (nothing is lifted there)."""
    out = {}
    for mid in M.TABLE_ORDER:
        if mid in K_FORM:
            out[mid] = {**k_form(problem, mid), "form": "stage derivatives K_i lifted"}
        elif mid in TWO_STEP:
            out[mid] = {**two_step_trbdf2(problem), "form": "trapezoidal step end state lifted, then BDF2"}
        else:
            fp = Transcription(problem, mid, objective="max-fuel").footprint()
            out[mid] = {"vars": fp["vars"], "nnz": fp["nnz"], "form": "as our transcription (no stage lifted)"}
    return out
