"""The one interface every optimizer family implements, and the one guess normalizer they share.

A solver is a small object with a `name`, an options loader and

    solve(transcription, guess=None, options=None, warm=False) -> Solution

`guess=None` runs the deterministic multi-start set (`configs/study.toml` [multistart]) and returns the
best start; a guess (a Solution, a flat z, or (X, U, s[, Y])) runs one start; `warm=True` says the guess is
already a near-minimizer (the solver may skip its globalization phase). A solve never raises on solver
failure: it returns a Solution whose `status` says what happened.

Every Solution's `stats` carries the keys in `STAT_KEYS`, measured the same way by every family:
iterations, wall_s (the solve alone), build_s (building solver objects, zero when cached), eval_s
(function and derivative evaluation: CasADi's timers under Ipopt, linearization and assembly under SCvx),
other_s (the rest of the solver: Ipopt's linear algebra, Clarabel), max_violation (constraint rows and
bounds at the answer, the same measure for all), and, after a multi-start, `starts`.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .config import config_path, load_toml
from .solution import Solution

STAT_KEYS = ("iterations", "wall_s", "build_s", "eval_s", "other_s", "max_violation")


@runtime_checkable
class Solver(Protocol):
    name: str       # the --solver name
    label: str      # as tables show it

    def load_options(self, path: str | None = None, **overrides) -> dict: ...

    def solve(self, transcription, guess=None, options=None, warm: bool = False) -> Solution: ...


def as_z(transcription, guess) -> np.ndarray:
    """Any accepted guess as a flat decision vector of the transcription (a copy).

    A Solution of the same scheme keeps its lifted vectors; of another scheme (or none) they are guessed
    from the nodes (`Transcription.stage_guess`)."""
    t = transcription
    if isinstance(guess, Solution):
        Y = guess.Y if np.size(guess.Y) == t.n_z - t.ix_Y else None
        return t.pack(guess.X, guess.U, guess.s, Y)
    if isinstance(guess, tuple):
        if len(guess) not in (3, 4):
            raise ValueError("a guess tuple is (X, U, s) or (X, U, s, Y)")
        return t.pack(*guess)
    z = np.array(guess, dtype=float).ravel()
    if z.size != t.n_z:
        raise ValueError(f"guess vector has {z.size} entries, the transcription has {t.n_z} variables")
    return z


def multistart_set(path: str = "study.toml") -> tuple[list, list]:
    """The (s values, lateral thrusts) of the one multi-start set, from `configs/study.toml` [multistart]."""
    from .config import ConfigError

    d = load_toml(config_path(path)).get("multistart", {})
    out = []
    for key in ("s", "lateral_thrust"):
        vals = d.get(key)
        if not isinstance(vals, list) or not vals or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in vals):
            raise ConfigError(f"config key 'multistart.{key}' in {path} must be a non-empty list of finite numbers, "
                              f"got {vals!r}")
        out.append([float(v) for v in vals])
    if any(v <= 0 for v in out[0]):
        raise ConfigError(f"config key 'multistart.s' in {path} must hold positive final times (0, inf)")
    return out[0], out[1]
