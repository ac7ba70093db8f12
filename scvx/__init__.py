"""How SCvx solves it: linearize the transcription, a convex subproblem per iteration, trust region,
virtual control. `solve(transcription, guess=None, options=None) -> ocp.solution.Solution`,
`load_options(path="scvx.toml", **overrides) -> Options` (validated once, frozen); `SCVX` is the family
behind `ocp.solver.Solver`, with the default SCP of configs/scvx.toml, and `recipes.SOLVERS` every named
recipe; `FIRST_ORDER` the overrides that make any options first-order SCvx; `SUBPROBLEM_AS_MEASURED` those
that write and solve the subproblem as the first-order and PTR recipes were measured (lifted, Clarabel)."""
from .options import Options, load_options
from .recipes import FIRST_ORDER, SOLVERS, SUBPROBLEM_AS_MEASURED
from .solver import solve, solve_from

SCVX = SOLVERS["scvx"]

__all__ = ["solve", "solve_from", "load_options", "Options", "SCVX", "SOLVERS", "FIRST_ORDER",
           "SUBPROBLEM_AS_MEASURED"]
