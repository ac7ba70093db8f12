"""Ipopt options from `configs/ipopt.toml`, validated with errors that name the key.

Every key is known here with its type and range, in the file as in the overrides: an unknown key fails
(with the nearest known one suggested), so a typo never silently keeps a default; booleans are only
booleans and numbers only finite numbers. The multi-start set is not an Ipopt setting: it is the study's,
shared by every family, and comes from `configs/study.toml` [multistart] (overridable here as
`multistart.s` / `multistart.lateral_thrust`).
"""
from __future__ import annotations

import copy
import difflib

from ocp.config import ConfigError, choice, config_path, load_toml, number, short
from ocp.solver import check_multistart, multistart_set

_YES_NO = ("yes", "no")


def _num(lo, hi, *, integer=False, lo_open=False):
    return lambda d, key: number(d, key, lo, hi, integer=integer, lo_open=lo_open)


def _choice(*allowed):
    return lambda d, key: choice(d, key, allowed)


def _bool(d, key):
    node = d
    for part in key.split("."):
        node = node[part]
    if not isinstance(node, bool):
        raise ConfigError(f"config key '{key}' must be true or false, got {node!r}")


# section -> key -> validator (Ipopt's own names; CasADi passes them as ipopt.<key>)
SCHEMA = {
    "ipopt": {
        "tol": _num(0.0, 1e-2, lo_open=True), "constr_viol_tol": _num(0.0, 1e-2, lo_open=True),
        "acceptable_tol": _num(0.0, 1.0, lo_open=True), "acceptable_iter": _num(0, 1000, integer=True),
        "mu_strategy": _choice("monotone", "adaptive"), "linear_solver": _choice("mumps"),
        "print_level": _num(0, 12, integer=True),
    },
    "phase1": {
        "enabled": _bool, "max_iter": _num(0, 100000, integer=True),
        "hessian_approximation": _choice("limited-memory", "exact"),
        "limited_memory_max_history": _num(1, 1000, integer=True),
    },
    "phase2": {
        "max_iter": _num(0, 100000, integer=True), "mu_init": _num(0.0, 1e3, lo_open=True),
        "warm_start_init_point": _choice(*_YES_NO), "warm_start_bound_push": _num(0.0, 1.0, lo_open=True),
        "warm_start_mult_bound_push": _num(0.0, 1.0, lo_open=True),
    },
    "warm": {"mu_init": _num(0.0, 1e3, lo_open=True), "warm_start_init_point": _choice(*_YES_NO)},
    "acceptance": {"max_violation": _num(0.0, 1e-2, lo_open=True)},
    "build": {"compiled_functions": _bool},
}


def _unknown(kind: str, name: str, known) -> ConfigError:
    near = difflib.get_close_matches(name, known, n=1)
    hint = f" (did you mean '{near[0]}'?)" if near else f" (known: {', '.join(known)})"
    return ConfigError(f"unknown {kind} '{name}' in ipopt.toml{hint}")


def _check(d: dict) -> None:
    for section, body in d.items():
        if section == "multistart":
            continue
        if section not in SCHEMA:
            raise _unknown("config section", section, list(SCHEMA))
        if not isinstance(body, dict):
            raise ConfigError(f"config key '{section}' must be a table")
        for key in body:
            if key not in SCHEMA[section]:
                raise _unknown("config key", f"{section}.{key}", [f"{section}.{k}" for k in SCHEMA[section]])
        for key, check in SCHEMA[section].items():
            if key in body:
                check(d, f"{section}.{key}")
    for section in SCHEMA:
        if section not in d:
            raise ConfigError(f"missing config section '{section}' in ipopt.toml")
        # a missing key is refused like an unknown one: it would silently fall back to Ipopt's own default
        missing = [k for k in SCHEMA[section] if k not in d[section]]
        if missing:
            raise ConfigError(f"missing config key '{section}.{missing[0]}' in ipopt.toml")
    number(d, "acceptance.max_violation", 0.0, 1e-2, lo_open=True)
    check_multistart(d.get("multistart", {}), "multistart overrides")


def load_options(path: str = "ipopt.toml", **overrides) -> dict:
    d = load_toml(config_path(path))
    if "multistart" in d:
        raise ConfigError(f"config key 'multistart' does not belong in {path}: the multi-start set is the "
                          f"study's, in configs/study.toml")
    s_values, lateral = multistart_set()
    d["multistart"] = {"s": s_values, "lateral_thrust": lateral}
    for dotted, value in overrides.items():
        if "." not in dotted:
            raise ConfigError(f"Ipopt option overrides are dotted 'section.key', got {short(dotted)}")
        node = d
        *head, last = dotted.split(".")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = value
    _check(d)
    return copy.deepcopy(d)
