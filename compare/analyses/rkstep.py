"""One Runge-Kutta step of an autonomous field g(x), and its Jacobian dPsi/dx, from the tableau alone.

Used by the mechanism analysis (per-step local error, global-error linearization) and its tests, so that
a step can start from any state (the reference state of each node) without building a transcription.
The map is the same as the transcription's (tests hold the two together): stage slopes K_i = g(Y_i),
Y_i = x + h sum_j a_ij K_j, computed in order for explicit tableaux and by Newton's method on all stages at
once otherwise.

`g` is a callable x -> g(x) (a CasADi Function of x alone, or a closure that holds the control and the
dilation s); `dg` its Jacobian, built by AD when g is a CasADi Function and dg is not given.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

# Stage residual tolerance relative to max(1, |K|): slopes here reach ~20 (s f with s ~ 14), where 1e-14 is
# already a few ulps; one more Newton step after meeting it takes the stages to round-off (the quadratic
# convergence), so invariants such as ||q|| of the Gauss schemes are not blurred by the tolerance.
NEWTON_RTOL = 1e-12
NEWTON_MAX_ITER = 30


class StepError(RuntimeError):
    """Newton on the stage equations did not converge."""


def field_functions(g: ca.Function) -> tuple[ca.Function, ca.Function]:
    """(g, dg/dx) as CasADi Functions of one 14- (or n-) vector."""
    x = ca.SX.sym("x", g.size1_in(0))
    return g, ca.Function("dg", [x], [ca.jacobian(g(x), x)])


def _tableau(method):
    return method.A_float, method.b_float


def rk_step(method, g: ca.Function, x, h: float, dg: ca.Function | None = None, jacobian: bool = False):
    """x1 = Psi_h(x) for the tableau of `method`; with jacobian=True also dPsi_h/dx (n x n)."""
    A, b = _tableau(method)
    s = len(b)
    x = np.asarray(x, float).ravel()
    n = x.size
    if dg is None:
        g, dg = field_functions(g)
    K = np.tile(np.asarray(g(x)).ravel(), (s, 1))  # stage slopes, start at g(x)

    def stages(K):
        return x[None, :] + h * (A @ K)

    explicit = bool(np.all(np.triu(A) == 0.0))
    if explicit:  # in order: exact, no iteration
        K = np.zeros((s, n))
        for i in range(s):
            K[i] = np.asarray(g(x + h * (A[i, :i] @ K[:i]))).ravel()
    else:
        polish = False
        for it in range(NEWTON_MAX_ITER + 1):
            Y = stages(K)
            R = K - np.array([np.asarray(g(Y[i])).ravel() for i in range(s)])
            r = float(np.max(np.abs(R)))
            if not np.isfinite(r):
                raise StepError(f"{method.id}: non-finite stage residual")
            if polish:
                break
            if it == NEWTON_MAX_ITER:
                raise StepError(f"{method.id}: stage Newton did not converge (residual {r:.2e})")
            polish = r <= NEWTON_RTOL * max(1.0, float(np.max(np.abs(K))))
            Js = [np.asarray(dg(Y[i])) for i in range(s)]
            M = np.eye(s * n)
            for i in range(s):
                for j in range(s):
                    if A[i, j] != 0.0:
                        M[i * n:(i + 1) * n, j * n:(j + 1) * n] -= h * A[i, j] * Js[i]
            K = K - np.linalg.solve(M, R.ravel()).reshape(s, n)
    x1 = x + h * (b @ K)
    if not jacobian:
        return x1
    # dK = diag(J_i) (1 (x) I dx + h (A (x) I) dK)  =>  (I - h diag(J_i)(A (x) I)) dK = diag(J_i)(1 (x) I) dx
    Y = stages(K)
    Js = [np.asarray(dg(Y[i])) for i in range(s)]
    M = np.eye(s * n)
    rhs = np.zeros((s * n, n))
    for i in range(s):
        rhs[i * n:(i + 1) * n] = Js[i]
        for j in range(s):
            if A[i, j] != 0.0:
                M[i * n:(i + 1) * n, j * n:(j + 1) * n] -= h * A[i, j] * Js[i]
    dK = np.linalg.solve(M, rhs).reshape(s, n, n)
    return x1, np.eye(n) + h * np.einsum("i,ijk->jk", b, dK)


def fine_flow(g: ca.Function, x, h: float, substeps: int = 64):
    """The exact flow over h to near round-off: the 12-stage order-8 reference tableau (dop853) on
    `substeps` equal substeps (error ~ (h/substeps)^9), for smooth test fields where no adaptive
    integrator is wanted."""
    from ocp.methods import get

    ref = get("dop853")
    g, dg = field_functions(g)
    x = np.asarray(x, float).ravel()
    for _ in range(substeps):
        x = rk_step(ref, g, x, h / substeps, dg)
    return x
