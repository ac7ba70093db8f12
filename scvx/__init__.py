"""How SCvx solves it: linearize the transcription, a convex subproblem per iteration, trust region,
virtual control. `solve(transcription, guess=None, options=None) -> ocp.solution.Solution`,
`load_options(path="scvx.toml", **overrides)`; `SCVX` is the family behind `ocp.solver.Solver`."""
from .options import load_options
from .solver import SCVX, solve, solve_from

__all__ = ["solve", "solve_from", "load_options", "SCVX"]
