"""Anderson acceleration of the SCP fixed-point map (type II, Walker & Ni 2011).

An accepted SCP step is a map z -> F(z) (the subproblem's answer from the reference z). Where the model
cannot follow the problem's reduced curvature, that map converges linearly: on max-fuel the exact cones
carry more curvature than the NLP's reduced Hessian (the dynamics add negative curvature no
positive-semidefinite P can represent), so every step is a fixed fraction of the way and the predicted
reductions fall by a constant ratio for hundreds of iterations. Anderson's extrapolation from the last m
pairs (z_i, F(z_i)) removes such a dominant linear mode:

    f_i = F(z_i) - z_i,   gamma = argmin || f_k - dF gamma ||,   z+ = F(z_k) - dG gamma

with dF, dG the differences of consecutive f_i and F(z_i). Everything is in scaled units (z / scale), so
that no variable dominates the least squares. The solver keeps z+ only when the merit function says it is
better than F(z_k) and it violates the path constraints no more (scvx/accelerate.py).
"""
from __future__ import annotations

import numpy as np

# Relative cut-off of the least squares' singular values: keeps gamma bounded when two residual
# differences are parallel (the memory then holds one direction twice).
RCOND = 1e-10


class AndersonMemory:
    """The last m + 1 pairs (z_i, F(z_i)), scaled; `extrapolate` gives Anderson's point or None."""

    def __init__(self, m: int, scale: np.ndarray):
        self.m, self.scale = int(m), np.asarray(scale, float)
        self.x, self.g = [], []

    def reset(self) -> None:
        self.x, self.g = [], []

    def push(self, z_free: np.ndarray, Fz_free: np.ndarray) -> None:
        self.x.append(np.asarray(z_free, float) / self.scale)
        self.g.append(np.asarray(Fz_free, float) / self.scale)
        if len(self.x) > self.m + 1:
            self.x.pop(0)
            self.g.pop(0)

    def extrapolate(self) -> np.ndarray | None:
        """Anderson's next point (unscaled free variables), None with fewer than two pairs."""
        if len(self.x) < 2:
            return None
        G = np.array(self.g).T
        F = G - np.array(self.x).T
        dF, dG = np.diff(F, axis=1), np.diff(G, axis=1)
        # least squares by the SVD, not the normal equations: the residual differences of a slowly
        # converging iteration are nearly parallel, and squaring their condition number loses the answer.
        # Singular values below RCOND times the largest are dropped (a direction held twice).
        try:
            gamma = np.linalg.lstsq(dF, F[:, -1], rcond=RCOND)[0]
        except np.linalg.LinAlgError:
            return None
        out = (G[:, -1] - dG @ gamma) * self.scale
        return out if np.all(np.isfinite(out)) else None
