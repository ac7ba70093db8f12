"""How SCvx solves it: linearize the transcription, a convex subproblem per iteration, trust region,
virtual control. `solve(transcription, guess=None, options=None) -> ocp.solution.Solution`,
`load_options(path="scvx.toml", **overrides)`, `bench(transcription, repeats=5)`."""
from .options import load_options
from .bench import bench
from .solver import solve, solve_from

__all__ = ["solve", "solve_from", "load_options", "bench"]
