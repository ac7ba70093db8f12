"""How Ipopt solves it: the transcription as a CasADi nlpsol problem. `IPOPT` is the family behind
`ocp.solver.Solver`."""
from .options import load_options
from .solver import IPOPT, guesses, max_violation, solve, solve_from, warm_options
