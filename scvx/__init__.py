"""How SCvx solves it: linearize the transcription, a convex subproblem per iteration, trust region,
virtual control. `solve(transcription, guess=None, options=None) -> ocp.solution.Solution`,
`load_options(path="scvx.toml", **overrides)`; `SCVX` is the family behind `ocp.solver.Solver`, with the
default SCP of configs/scvx.toml; `FIRST_ORDER` the overrides that make any options first-order SCvx;
`SUBPROBLEM_AS_MEASURED` those that write and solve the subproblem as the named variants were measured
(lifted, Clarabel)."""
from .options import load_options
from .solver import FIRST_ORDER, SCVX, SUBPROBLEM_AS_MEASURED, solve, solve_from

__all__ = ["solve", "solve_from", "load_options", "SCVX", "FIRST_ORDER", "SUBPROBLEM_AS_MEASURED"]
