"""Reading and validating TOML configuration.

Every value a solver or model uses comes through here. A bad or missing value fails loudly with the
key's dotted name and the allowed range, before anything is built.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type, or out of range."""


def load_toml(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def config_path(name: str) -> Path:
    """A file of the project's `configs/` folder (or any path given as is)."""
    p = Path(name)
    if p.is_file():
        return p
    return CONFIG_DIR / name


def _lookup(data: dict, key: str) -> Any:
    node: Any = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(f"missing config key '{key}'")
        node = node[part]
    return node


def number(data: dict, key: str, lo: float = -math.inf, hi: float = math.inf,
           *, lo_open: bool = False, hi_open: bool = False, integer: bool = False) -> float:
    """Fetch a finite number and check it lies in [lo, hi] (or an open end)."""
    val = _lookup(data, key)
    # an infinite end is never attained (values must be finite), so it is shown open
    rng = (f"{'(' if lo_open or lo == -math.inf else '['}{lo}, {hi}"
           f"{')' if hi_open or hi == math.inf else ']'}")
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        raise ConfigError(f"config key '{key}' must be a number in {rng}, got {val!r}")
    # finiteness first: int(inf) raises OverflowError and int(nan) a plain ValueError
    if not math.isfinite(val):
        raise ConfigError(f"config key '{key}' must be a finite number in {rng}, got {val!r}")
    if integer and int(val) != val:
        raise ConfigError(f"config key '{key}' must be an integer in {rng}, got {val!r}")
    bad_lo = val <= lo if lo_open else val < lo
    bad_hi = val >= hi if hi_open else val > hi
    if bad_lo or bad_hi:
        raise ConfigError(f"config key '{key}' = {val!r} is outside the allowed range {rng}")
    return int(val) if integer else float(val)


def vector(data: dict, key: str, size: int, lo: float = -math.inf, hi: float = math.inf) -> tuple:
    val = _lookup(data, key)
    if not isinstance(val, list) or len(val) != size:
        raise ConfigError(f"config key '{key}' must be a list of {size} numbers, got {val!r}")
    out = []
    for i, v in enumerate(val):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"config key '{key}[{i}]' must be a finite number, got {v!r}")
        if not lo <= v <= hi:
            raise ConfigError(f"config key '{key}[{i}]' = {v!r} is outside the allowed range [{lo}, {hi}]")
        out.append(float(v))
    return tuple(out)


def choice(data: dict, key: str, allowed: tuple[str, ...]) -> str:
    val = _lookup(data, key)
    if val not in allowed:
        raise ConfigError(f"config key '{key}' = {val!r} must be one of {', '.join(map(repr, allowed))}")
    return val


def flag(data: dict, key: str) -> bool:
    val = _lookup(data, key)
    if not isinstance(val, bool):
        raise ConfigError(f"config key '{key}' must be true or false, got {val!r}")
    return val
