"""The conic back-ends' settings tables of configs/scvx.toml ([clarabel], [qoco], [qoco_custom]): each key
checked against the back-end's own settings (type and range), so a typo or a bad value is refused when the
options are validated, naming the key, and never at the first solve.
"""
from __future__ import annotations

import difflib
import math

from ocp.config import ConfigError, number

# The generated solver's settings are named once, in their C order, by scvx/backends/qoco_custom.py
# (verbose excepted: the SCP keeps its back-ends quiet); here only their ranges. generate_ruiz shapes the
# code itself (Ruiz equilibration compiled in or not), so it is part of the build's key.
_CUSTOM_INT_RANGE = {"max_iters": (1, 10000)}


def _custom_settings() -> dict:
    from .qoco_custom import FLOAT_SETTINGS, INT_SETTINGS

    out = {k: (*_CUSTOM_INT_RANGE.get(k, (0, 100)), True) for k in INT_SETTINGS if k != "verbose"}
    out.update({k: (0.0, 1.0, False) for k in FLOAT_SETTINGS})
    return out



def clarabel_settings(data: dict) -> dict:
    import clarabel

    raw = data.get("clarabel", {})
    if not isinstance(raw, dict):
        raise ConfigError("config key 'clarabel' must be a table of clarabel.DefaultSettings fields")
    defaults = clarabel.DefaultSettings()
    out = {}
    for key, val in raw.items():
        if key == "verbose":  # only a boolean: "no" would read as true
            if not isinstance(val, bool):
                raise ConfigError(f"config key 'clarabel.verbose' must be true or false, got {val!r}")
            out[key] = val
            continue
        if not hasattr(defaults, key):
            fields = [f for f in dir(defaults) if not f.startswith("_")]
            near = difflib.get_close_matches(key, fields, n=1)
            hint = f"; did you mean 'clarabel.{near[0]}'?" if near else ""
            raise ConfigError(f"unknown config key 'clarabel.{key}' (not a clarabel.DefaultSettings field{hint})")
        ref = getattr(defaults, key)
        if isinstance(ref, bool):
            if not isinstance(val, bool):
                raise ConfigError(f"config key 'clarabel.{key}' must be true or false, got {val!r}")
        elif isinstance(ref, int):  # iteration counts: their cost grows without bound
            val = number(data, f"clarabel.{key}", 0, CLARABEL_INT_MAX, integer=True)
        elif isinstance(ref, float):
            val = number(data, f"clarabel.{key}", 0.0, math.inf)
        elif isinstance(ref, str) and not isinstance(val, str):
            raise ConfigError(f"config key 'clarabel.{key}' must be a string (default {ref!r}), got {val!r}")
        out[key] = val
    _probe_clarabel(out)
    return out


CLARABEL_INT_MAX = 1_000_000


def _table(data: dict, name: str) -> dict:
    raw = data.get(name, {})
    if not isinstance(raw, dict):
        raise ConfigError(f"config key '{name}' must be a table of settings")
    return raw


def _unknown_setting(name: str, key: str, fields) -> ConfigError:
    near = difflib.get_close_matches(key, sorted(fields), n=1)
    hint = f"did you mean '{name}.{near[0]}'?" if near else f"allowed: {', '.join(sorted(fields))}"
    return ConfigError(f"unknown config key '{name}.{key}' ({hint})")


def qoco_settings(data: dict) -> dict:
    """[qoco]: fields of the QOCO library's settings (QOCOSettings), each checked against its default's type."""
    from .qoco_backend import settings_fields

    fields, out = settings_fields(), {}
    for key, val in _table(data, "qoco").items():
        if key not in fields:
            raise _unknown_setting("qoco", key, fields)
        if key == "verbose":
            raise ConfigError("config key 'qoco.verbose' is not settable here (the SCP keeps its back-ends quiet)")
        if isinstance(fields[key], int) and not isinstance(fields[key], bool):
            out[key] = number(data, f"qoco.{key}", 0, CLARABEL_INT_MAX, integer=True)
        else:
            out[key] = number(data, f"qoco.{key}", 0.0, math.inf)
    return out


def qoco_custom_settings(data: dict) -> dict:
    """[qoco_custom]: the generated solver's settings (`_custom_settings`) and generate_ruiz (true/false)."""
    out, allowed = {}, _custom_settings()
    for key, val in _table(data, "qoco_custom").items():
        if key == "generate_ruiz":
            if not isinstance(val, bool):
                raise ConfigError(f"config key 'qoco_custom.generate_ruiz' must be true or false, got {val!r}")
            out[key] = val
            continue
        if key not in allowed:
            raise _unknown_setting("qoco_custom", key, [*allowed, "generate_ruiz"])
        lo, hi, integer = allowed[key]
        out[key] = number(data, f"qoco_custom.{key}", lo, hi, integer=integer)
    return out


def _probe_clarabel(settings: dict) -> None:
    """Clarabel checks a string setting's value only when a solver is made: make one on a one-variable
    problem, so that a bad value is refused here, naming the key, and not at the first solve."""
    import re

    import clarabel
    import numpy as np
    import scipy.sparse as sp

    s = clarabel.DefaultSettings()
    for key, val in settings.items():
        setattr(s, key, val)
    s.verbose = False
    try:
        clarabel.DefaultSolver(sp.csc_matrix((1, 1)), np.ones(1), sp.csc_matrix(-np.ones((1, 1))), np.zeros(1),
                               [clarabel.NonnegativeConeT(1)], s)
    except Exception as exc:
        m = re.search(r'field "([a-z_]+)"', str(exc))
        key = m.group(1) if m else "?"
        raise ConfigError(f"config key 'clarabel.{key}' = {settings.get(key)!r} is refused by Clarabel "
                          f"({' '.join(str(exc).split())})") from None
