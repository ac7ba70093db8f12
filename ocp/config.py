"""Reading and validating TOML configuration.

Every value a solver or model uses comes through here. A bad or missing value fails loudly with the
key's dotted name and the allowed range, before anything is built.
"""
from __future__ import annotations

import difflib
import math
import os
import stat
import tomllib
from pathlib import Path
from typing import Any

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
# Another folder of configs (same file names) for a whole run: `python -m compare --configs DIR` sets it,
# and so does this environment variable. A name is looked up there first (--configs, then the variable),
# then in CONFIG_DIR, and nowhere else: never in the working folder.
CONFIGS_ENV = "TJUDGE_CONFIGS"
_override: Path | None = None
# every config file read by load_toml in this process, once each, in the order first read (what a run
# prints; a dict, so that a worker reading its configs for every case keeps one entry per file)
_read: dict = {}


def set_config_dir(folder: str | Path | None) -> None:
    """Point config_path() at another folder (None: back to the environment / the project's configs/)."""
    global _override
    if folder is not None:
        folder = Path(folder)
        if not folder.is_dir():
            raise ConfigError(f"--configs {folder}: not a folder of config files")
    _override = folder


def files_read() -> list:
    """The config files read since the last `clear_files_read`, each once, in the order first read."""
    return list(_read)


def clear_files_read() -> None:
    """Start a new run's list of config files read."""
    _read.clear()


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type, or out of range."""


def load_toml(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML (not UTF-8 text: {exc.reason})") from None
    except ValueError as exc:  # an integer past Python's digit limit (tomllib's int() refuses it)
        raise ConfigError(f"{path}: not readable as TOML: {clip(str(exc).split(';')[0], 200)}") from None
    _read[str(path)] = None
    return data


def in_file(name: str, load):
    """load(), for a command's own config file `name`: a ConfigError that does not name the file gets it in
    front, so every error a plugin's config check raises names file and key."""
    try:
        return load()
    except ConfigError as exc:
        path = str(config_path(name))
        raise ConfigError(exc if path in str(exc) else f"{path}: {exc}") from None


def load_checked(name: str | Path, parse):
    """parse(the TOML of config file `name`): read and checked in one place, so that every ConfigError the
    parse raises names the file in front of the dotted key (once, even when the parse named it already)."""
    file = config_path(str(name))
    data = load_toml(file)
    try:
        return parse(data)
    except ConfigError as exc:
        raise ConfigError(exc if str(file) in str(exc) else f"{file}: {exc}") from None


def _folders() -> list:
    """(how it was named, folder) of the config folders searched before CONFIG_DIR, in order."""
    out = []
    if _override is not None:
        out.append((f"--configs {_override}", _override))
    env = os.environ.get(CONFIGS_ENV)
    if env:
        folder = Path(env)
        if not folder.is_dir():
            raise ConfigError(f"{CONFIGS_ENV}={env}: not a folder of config files")
        out.append((f"{CONFIGS_ENV}={env}", folder))
    return out


def _regular(path: Path, where: str) -> Path:
    """path itself when it is a regular file (through a working symlink), else a one-line error saying what
    it is: a directory, a dangling symlink, a symlink loop, a FIFO or another special file."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ConfigError(f"{where}: {path} is a dangling symlink" if path.is_symlink()
                          else f"{where}: {path} not found") from None
    except OSError as exc:  # ELOOP and friends
        raise ConfigError(f"{where}: {path} cannot be read ({exc.strerror or exc})") from None
    if stat.S_ISREG(mode):
        return path
    kind = "a directory" if stat.S_ISDIR(mode) else "not a regular file"
    raise ConfigError(f"{where}: {path} is {kind}, not a config file")


def config_path(name: str) -> Path:
    """The config file `name`: a bare name (rocket.toml) from the --configs folder, then TJUDGE_CONFIGS, then
    the project's configs/ (never the working folder); a name with a folder part (./my.toml, /x/y.toml) is
    that path. Whatever is found must be a regular file: a directory, a dangling symlink or a special file
    in its place is an error naming it, never a silent fall-back to the project's file."""
    p = Path(name)
    if p.parent != Path("."):
        return _regular(p, "config file")
    for where, folder in _folders():
        candidate = folder / name
        if os.path.lexists(candidate):
            return _regular(candidate, where)
    return CONFIG_DIR / name


def check_keys(data: dict, known, where: str, prefix: str = "") -> None:
    """Refuse any key of `data` (nested tables, dotted names) not in `known`, suggesting the nearest name.
    `known` holds dotted leaf names; a table whose name prefixes a known key is walked into."""
    known = set(known)
    for key, val in data.items():
        dotted = f"{prefix}{key}"
        if dotted in known:
            continue
        if isinstance(val, dict) and any(k.startswith(dotted + ".") for k in known):
            check_keys(val, known, where, dotted + ".")
            continue
        near = difflib.get_close_matches(dotted, sorted(known), n=1, cutoff=0.6)
        hint = f"; did you mean '{near[0]}'?" if near else f"; known keys: {', '.join(sorted(known))}"
        raise ConfigError(f"unknown config key '{dotted}' in {where}{hint}")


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
        raise ConfigError(f"config key '{key}' must be a number in {rng}, got {short(val)}")
    # finiteness first: int(inf) raises OverflowError and int(nan) a plain ValueError
    if not _finite(val) and isinstance(val, int):  # too large for a float: beyond every key's range
        raise ConfigError(f"config key '{key}' = {short(val)} is outside the allowed range {rng}")
    if not _finite(val):
        raise ConfigError(f"config key '{key}' must be a finite number in {rng}, got {short(val)}")
    if integer and int(val) != val:
        raise ConfigError(f"config key '{key}' must be an integer in {rng}, got {short(val)}")
    bad_lo = val <= lo if lo_open else val < lo
    bad_hi = val >= hi if hi_open else val > hi
    if bad_lo or bad_hi:
        raise ConfigError(f"config key '{key}' = {short(val)} is outside the allowed range {rng}")
    return int(val) if integer else float(val)


def _finite(val) -> bool:
    """math.isfinite, with an integer too large for a float (a 400-digit TOML integer) not finite: no
    key's range reaches it, and float() of it would raise OverflowError."""
    try:
        return math.isfinite(val)
    except OverflowError:
        return False


def vector(data: dict, key: str, size: int, lo: float = -math.inf, hi: float = math.inf) -> tuple:
    val = _lookup(data, key)
    if not isinstance(val, list) or len(val) != size:
        raise ConfigError(f"config key '{key}' must be a list of {size} numbers, got {short(val)}")
    out = []
    for i, v in enumerate(val):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v):
            raise ConfigError(f"config key '{key}[{i}]' must be a finite number, got {short(v)}")
        if not lo <= v <= hi:
            raise ConfigError(f"config key '{key}[{i}]' = {short(v)} is outside the allowed range [{lo}, {hi}]")
        out.append(float(v))
    return tuple(out)


def choice(data: dict, key: str, allowed: tuple[str, ...]) -> str:
    val = _lookup(data, key)
    if val not in allowed:
        raise ConfigError(f"config key '{key}' = {short(val)} must be one of {', '.join(map(repr, allowed))}")
    return val


def number_list(data: dict, key: str, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
                min_len: int = 1, max_len: int | None = None, integer: bool = False) -> list:
    """A list (a TOML array, never a string) of finite numbers in [lo, hi] (or (lo, ...) with lo_open), with
    at least min_len and at most max_len entries."""
    val = _lookup(data, key)
    if not isinstance(val, list) or len(val) < min_len:
        raise ConfigError(f"config key '{key}' must be a list of at least {min_len} numbers, got {short(val)}")
    if max_len is not None and len(val) > max_len:
        raise ConfigError(f"config key '{key}' holds {len(val)} values, at most {max_len} allowed")
    out = []
    for i, v in enumerate(val):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v):
            raise ConfigError(f"config key '{key}[{i}]' must be a finite number, got {short(v)}")
        if (v <= lo if lo_open else v < lo) or v > hi:
            raise ConfigError(f"config key '{key}[{i}]' = {short(v)} is outside the allowed range "
                              f"{'(' if lo_open or lo == -math.inf else '['}{lo}, {hi}{')' if hi == math.inf else ']'}")
        if integer and int(v) != v:
            raise ConfigError(f"config key '{key}[{i}]' must be an integer, got {short(v)}")
        out.append(int(v) if integer else float(v))
    return out


def short(val, limit: int = 120) -> str:
    """repr of a value for an error line, cut to `limit` characters with its length said: a 2,000-entry list
    or a 100,000-character string is quoted, not echoed whole (an integer past Python's digit limit for
    repr is described, where repr would raise)."""
    try:
        text = repr(val)
    except ValueError:
        return f"an integer of about {int(abs(val).bit_length() * 0.30103) + 1:,} digits"
    return clip(text, limit)


def clip(text: str, limit: int = 120) -> str:
    """text itself when it fits in `limit` characters, else its head and tail around how much is left out
    (the tail kept: a long path ends with the file's name)."""
    if len(text) <= limit:
        return text
    tail = max(limit // 4, 1)
    head = max(limit - tail - 30, 1)
    return f"{text[:head]}[... {len(text) - head - tail:,} characters ...]{text[-tail:]}"


def choice_list(data: dict, key: str, allowed, min_len: int = 1) -> list:
    """A list (never a bare string: "rk4" would be iterated letter by letter) of names from `allowed`."""
    val = _lookup(data, key)
    if not isinstance(val, list) or len(val) < min_len:
        raise ConfigError(f"config key '{key}' must be a list of names (e.g. [\"{next(iter(allowed))}\"]), "
                          f"got {short(val)}")
    for i, v in enumerate(val):
        if v not in allowed:
            near = difflib.get_close_matches(str(v), list(allowed), n=1) if isinstance(v, str) else []
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ConfigError(f"config key '{key}[{i}]' = {short(v)} must be one of {', '.join(map(repr, allowed))}{hint}")
    if len(set(val)) != len(val):
        raise ConfigError(f"config key '{key}' lists a name twice: {short(val)}")
    return list(val)


def flag(data: dict, key: str) -> bool:
    val = _lookup(data, key)
    if not isinstance(val, bool):
        raise ConfigError(f"config key '{key}' must be true or false, got {short(val)}")
    return val
