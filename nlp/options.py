"""Ipopt options from `configs/ipopt.toml`, validated with errors that name the key.

The multi-start set is not an Ipopt setting: it is the study's, shared by every family, and comes from
`configs/study.toml` [multistart] (overridable here as `multistart.s` / `multistart.lateral_thrust`).
"""
from __future__ import annotations

import copy

from ocp.config import ConfigError, choice, config_path, load_toml, number
from ocp.solver import multistart_set


def load_options(path: str = "ipopt.toml", **overrides) -> dict:
    d = load_toml(config_path(path))
    if "multistart" in d:
        raise ConfigError(f"config key 'multistart' does not belong in {path}: the multi-start set is the "
                          f"study's, in configs/study.toml")
    s_values, lateral = multistart_set()
    d["multistart"] = {"s": s_values, "lateral_thrust": lateral}
    for dotted, value in overrides.items():
        node = d
        *head, last = dotted.split(".")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = value
    number(d, "ipopt.tol", 0.0, 1e-2, lo_open=True)
    number(d, "ipopt.constr_viol_tol", 0.0, 1e-2, lo_open=True)
    number(d, "ipopt.acceptable_tol", 0.0, 1.0, lo_open=True)
    number(d, "ipopt.print_level", 0, 12, integer=True)
    choice(d, "ipopt.mu_strategy", ("monotone", "adaptive"))
    number(d, "phase1.max_iter", 0, 100000, integer=True)
    number(d, "phase2.max_iter", 0, 100000, integer=True)
    choice(d, "phase1.hessian_approximation", ("limited-memory", "exact"))
    ms = d.get("multistart", {})
    for key in ("s", "lateral_thrust"):
        vals = ms.get(key)
        if not isinstance(vals, list) or not vals:
            raise ConfigError(f"config key 'multistart.{key}' must be a non-empty list of numbers")
    for i, s in enumerate(ms["s"]):
        if not isinstance(s, (int, float)) or not 0 < s:
            raise ConfigError(f"config key 'multistart.s[{i}]' must be a positive number, got {s!r}")
    return copy.deepcopy(d)
