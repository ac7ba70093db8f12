"""What is solved: the rocket model, the schemes as data, the transcription, constraints, objectives."""
from .config import ConfigError
from .problem import Problem, load_problem, straight_line_guess
