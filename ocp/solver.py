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

    # Optional: `refuses(method_id) -> str | None`, the reason a solver cannot take a scheme at all (Fatrop and
    # BDF's multistep rows); the study leaves those schemes out of that solver's table and says why.


def refuses(solver, method_id: str) -> str | None:
    """Why `solver` cannot take scheme `method_id`, or None when it takes it (or says nothing)."""
    check = getattr(solver, "refuses", None)
    return check(method_id) if check is not None else None


def check_call(options, warm) -> None:
    """The arguments every Solver.solve takes, checked the same way: options a dict (or None for the
    config's), warm a bool ("no" would read as true)."""
    if options is not None and not isinstance(options, dict):
        raise ValueError(f"options must be a dict (the solver's load_options()) or None, got {type(options).__name__}")
    if not isinstance(warm, bool):
        raise ValueError(f"warm must be True or False, got {warm!r}")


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
    try:
        z = np.array(guess, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"a guess is a Solution, a flat vector of {t.n_z} numbers or a tuple (X, U, s[, Y]), "
                         f"got {type(guess).__name__}") from None
    if z.size != t.n_z:
        raise ValueError(f"guess vector has {z.size} entries, the transcription has {t.n_z} variables")
    return z


# The multi-start set's ranges: the same as `bench --s-guess` / `--lateral-thrust`. Every start is a full
# solve of every case, so the number of starts is capped (the paper's set has 5 x 3 = 15).
MULTISTART_S = (1e-3, 1e3)
MULTISTART_LATERAL = (-1e3, 1e3)
MULTISTART_MAX = 50


def check_multistart(ms: dict, where: str) -> tuple[list, list]:
    """(s values, lateral thrusts) of a [multistart] table, each a list (never a bare number or string) of
    finite numbers in its range, at most MULTISTART_MAX values and MULTISTART_MAX starts in all."""
    from .config import ConfigError, number_list

    if not isinstance(ms, dict):
        raise ConfigError(f"{where}: config key 'multistart' must be a table")
    try:
        s = number_list({"multistart": ms}, "multistart.s", *MULTISTART_S, lo_open=True, max_len=MULTISTART_MAX)
        lat = number_list({"multistart": ms}, "multistart.lateral_thrust", *MULTISTART_LATERAL,
                          max_len=MULTISTART_MAX)
        if len(s) * len(lat) > MULTISTART_MAX:
            raise ConfigError(f"config keys 'multistart.s' x 'multistart.lateral_thrust' make {len(s) * len(lat)} "
                              f"starts, at most {MULTISTART_MAX} allowed (each start is a full solve of every case)")
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return s, lat


def multistart_set(path: str = "study.toml") -> tuple[list, list]:
    """The (s values, lateral thrusts) of the one multi-start set, from `configs/study.toml` [multistart]."""
    file = config_path(path)
    return check_multistart(load_toml(file).get("multistart", {}), str(file))
