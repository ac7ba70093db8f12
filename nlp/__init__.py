"""How Ipopt solves it: the transcription as a CasADi nlpsol problem."""
from .options import load_options
from .solver import guesses, max_violation, solve, solve_from, warm_options
