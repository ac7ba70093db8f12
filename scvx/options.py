"""SCvx options: read `configs/scvx.toml`, apply overrides, validate, return one flat dict.

Every knob has a flat name (what `solve` reads, what a Solution records) and a TOML key (what an error
names). Overrides may use either: `load_options(lam=1e4)` or `load_options(**{"penalty.lambda": 1e4})`.
Unknown keys fail, in the file as in the overrides, so a typo never silently keeps a default.
"""
from __future__ import annotations

import copy
import difflib
import math

from ocp.config import ConfigError, choice, config_path, flag, load_toml, number
from ocp.solver import multistart_set

# flat name -> TOML key
KEYS = {
    "algorithm": "algorithm.variant",
    "ptr_weight": "algorithm.ptr_weight",
    "ptr_step_tol": "algorithm.ptr_step_tol",
    "ptr_radius": "algorithm.ptr_radius",
    "noise": "algorithm.noise",
    "sigma": "algorithm.sigma",
    "hessian_repair": "algorithm.hessian_repair",
    "sigma_increase": "algorithm.shift_increase",
    "delta0": "algorithm.delta0",
    "active_tol": "algorithm.active_tol",
    "aug_increase": "algorithm.augment_increase",
    "aug_sigma_max": "algorithm.augment_sigma_max",
    "aug_rho_grow": "algorithm.augment_rho_grow",
    "aug_model": "algorithm.augment_model",
    "acceleration": "algorithm.acceleration",
    "aa_memory": "algorithm.anderson_memory",
    "curvature_scaling": "algorithm.curvature_scaling",
    "curv_over": "algorithm.curvature_over",
    "curv_down": "algorithm.curvature_down",
    "curv_min": "algorithm.curvature_min",
    "polish": "polish.method",
    "polish_trigger": "polish.trigger",
    "polish_act_tol": "polish.act_tol",
    "polish_stat_tol": "polish.stat_tol",
    "polish_mult_tol": "polish.mult_tol",
    "polish_max_iter": "polish.max_iter",
    "polish_max_changes": "polish.max_changes",
    "polish_max_gap": "polish.max_gap",
    "vc_tol": "penalty.vc_tol",
    "worse_streak": "penalty.worse_streak",
    "backend": "subproblem.backend",
    "conic_solver": "subproblem.solver",
    "compiled": "subproblem.compiled_functions",
    "condense": "subproblem.condense_stages",
    "dense_blocks": "subproblem.dense_blocks",
    "lam": "penalty.lambda",
    "lam_increase": "penalty.increase",
    "lam_max_increases": "penalty.max_increases",
    "weight_m": "penalty.weight_m",
    "weight_r": "penalty.weight_r",
    "weight_v": "penalty.weight_v",
    "weight_q": "penalty.weight_q",
    "weight_omega": "penalty.weight_omega",
    "weight_stage": "penalty.weight_stage",
    "tr_norm": "trust_region.norm",
    "eta0": "trust_region.eta0",
    "eta_min": "trust_region.eta_min",
    "eta_max": "trust_region.eta_max",
    "rho0": "trust_region.rho0",
    "rho1": "trust_region.rho1",
    "rho2": "trust_region.rho2",
    "shrink": "trust_region.shrink",
    "grow": "trust_region.grow",
    "eps_abs": "convergence.eps_abs",
    "eps_rel": "convergence.eps_rel",
    "feas_tol": "convergence.feas_tol",
    "kkt_tol": "convergence.kkt_tol",
    "max_iter": "convergence.max_iter",
    "max_failures": "convergence.max_failures",
    "s_guess": "guess.s",
    "tz_guess": "guess.lateral_thrust",
    "multistart_s": "multistart.s",
    "multistart_lateral": "multistart.lateral_thrust",
    "scale_m": "scaling.m",
    "scale_r": "scaling.r",
    "scale_v": "scaling.v",
    "scale_q": "scaling.q",
    "scale_omega": "scaling.omega",
    "scale_thrust": "scaling.thrust",
    "scale_s": "scaling.s",
}
TOML_TO_FLAT = {v: k for k, v in KEYS.items()}
# Options only some variants read (every other option is read by all four). A stored solve of a variant
# not listed did the same arithmetic whatever their value, so a change to one is no difference for it.
_CURVATURE = ("second-order", "augmented")
_STEP_TEST = ("scvx", "second-order", "augmented")  # the variants that accept or reject a step by rho
VARIANT_ONLY = {
    "ptr_weight": ("ptr",), "ptr_step_tol": ("ptr",), "ptr_radius": ("ptr",),
    "sigma": _CURVATURE, "hessian_repair": _CURVATURE, "sigma_increase": _CURVATURE, "delta0": _CURVATURE,
    "kkt_tol": _CURVATURE, "active_tol": ("augmented",), "aug_increase": ("augmented",),
    "aug_sigma_max": ("augmented",), "aug_rho_grow": ("augmented",), "aug_model": ("augmented",),
    "acceleration": _STEP_TEST, "aa_memory": _STEP_TEST,
    "curvature_scaling": ("second-order",), "curv_over": ("second-order",), "curv_down": ("second-order",),
    "curv_min": ("second-order",),
}


# Options added after records were fingerprinted, each with (option, value): while that option has that
# value the added one leaves the arithmetic as it was before it existed. `fingerprint_view` leaves them out
# then, so adding an option does not make every stored solve stale.
ADDED_OPTIONS = {
    "conic_solver": ("conic_solver", "clarabel"),
    "compiled": ("compiled", False),
    "condense": ("condense", False),
    "dense_blocks": ("dense_blocks", False),
    "qoco": ("conic_solver", "clarabel"),
    "qoco_custom": ("conic_solver", "clarabel"),
    "acceleration": ("acceleration", "none"),
    "aa_memory": ("acceleration", "none"),
    **{k: ("curvature_scaling", "none") for k in ("curvature_scaling", "curv_over", "curv_down", "curv_min")},
    **{k: ("polish", "none") for k in ("polish", "polish_trigger", "polish_act_tol", "polish_stat_tol",
                                        "polish_mult_tol", "polish_max_iter", "polish_max_changes",
                                        "polish_max_gap")},
}


# Revisions of code whose arithmetic the options do not show: (option, value) -> revision, e.g.
# {("polish", "newton"): 2}. A change that moves the iterates of solves under that setting adds or bumps
# its entry, and `fingerprint_view` adds it as "code_<option>", so the records solved before go stale while
# every other record stays valid. Revision 1 (no entry, no key) is everything up to the first bump.
CODE_REVISIONS: dict = {}


def fingerprint_view(o: dict) -> dict:
    """The options a fingerprint hashes: all but the added options at their neutral setting, with the
    code revisions (`CODE_REVISIONS`) of the settings they hold."""
    view = {k: v for k, v in o.items()
            if not (k in ADDED_OPTIONS and o.get(ADDED_OPTIONS[k][0], ADDED_OPTIONS[k][1]) == ADDED_OPTIONS[k][1])}
    for (key, value), revision in CODE_REVISIONS.items():
        if o.get(key) == value:
            view[f"code_{key}"] = revision
    return view


def unread_by(algorithm: str) -> set:
    """The option names `algorithm` never reads."""
    return {k for k, users in VARIANT_ONLY.items() if algorithm not in users}
TR_NORMS = ("inf", "2")
ALGORITHMS = ("scvx", "ptr", "second-order", "augmented")
BACKENDS = ("direct", "cvxpy")
CONIC_SOLVERS = ("clarabel", "qoco", "qoco-custom")
# The generated solver's settings are named once, in their C order, by scvx/backends/qoco_custom.py
# (verbose excepted: the SCP keeps its back-ends quiet); here only their ranges. generate_ruiz shapes the
# code itself (Ruiz equilibration compiled in or not), so it is part of the build's key.
_CUSTOM_INT_RANGE = {"max_iters": (1, 10000)}


def _custom_settings() -> dict:
    from .backends.qoco_custom import FLOAT_SETTINGS, INT_SETTINGS

    out = {k: (*_CUSTOM_INT_RANGE.get(k, (0, 100)), True) for k in INT_SETTINGS if k != "verbose"}
    out.update({k: (0.0, 1.0, False) for k in FLOAT_SETTINGS})
    return out


AUGMENT_MODELS = ("finsler", "clip", "shift")
ACCELERATIONS = ("none", "anderson")
POLISHES = ("none", "newton")
CURVATURE_SCALINGS = ("none", "adaptive")


def _set(data: dict, dotted: str, value) -> None:
    node = data
    *parents, leaf = dotted.split(".")
    for part in parents:
        node = node.setdefault(part, {})
    node[leaf] = value


def _check_unknown(data: dict) -> None:
    for section, body in data.items():
        if section in ("clarabel", "qoco", "qoco_custom"):
            continue
        if not isinstance(body, dict):
            raise ConfigError(f"unknown config key '{section}' (SCvx keys: {', '.join(sorted(TOML_TO_FLAT))})")
        for key in body:
            dotted = f"{section}.{key}"
            if dotted not in TOML_TO_FLAT:
                near = difflib.get_close_matches(dotted, sorted(TOML_TO_FLAT), n=1)
                hint = f"did you mean '{near[0]}'?" if near else f"SCvx keys: {', '.join(sorted(TOML_TO_FLAT))}"
                raise ConfigError(f"unknown config key '{dotted}' in scvx.toml ({hint})")


def _clarabel_settings(data: dict) -> dict:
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


def _qoco_settings(data: dict) -> dict:
    """[qoco]: fields of the QOCO library's settings (QOCOSettings), each checked against its default's type."""
    from .backends.qoco_backend import settings_fields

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


def _qoco_custom_settings(data: dict) -> dict:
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


def conic_settings(o: dict) -> dict:
    """The settings table of the conic solver the options name."""
    return {"clarabel": o["clarabel"], "qoco": o["qoco"], "qoco-custom": o["qoco_custom"]}[o["conic_solver"]]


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


def validate(data: dict) -> dict:
    """A nested TOML-shaped dict -> the flat, checked options dict."""
    _check_unknown(data)
    o = {}
    pos = dict(lo=0.0, lo_open=True)
    o["algorithm"] = choice(data, "algorithm.variant", ALGORITHMS)
    o["ptr_weight"] = number(data, "algorithm.ptr_weight", **pos)
    o["ptr_step_tol"] = number(data, "algorithm.ptr_step_tol", **pos)
    o["ptr_radius"] = number(data, "algorithm.ptr_radius", **pos)
    o["noise"] = number(data, "algorithm.noise", 0.0, 1e-6)
    o["sigma"] = number(data, "algorithm.sigma", 0.0)
    o["hessian_repair"] = choice(data, "algorithm.hessian_repair", ("clip", "shift", "global-clip"))
    o["sigma_increase"] = number(data, "algorithm.shift_increase", 1.0, lo_open=True)
    o["delta0"] = number(data, "algorithm.delta0", **pos)
    o["active_tol"] = number(data, "algorithm.active_tol", **pos)
    o["aug_increase"] = number(data, "algorithm.augment_increase", 1.0, 1e3, lo_open=True)
    o["aug_sigma_max"] = number(data, "algorithm.augment_sigma_max", 1.0, 1e16)
    o["aug_rho_grow"] = number(data, "algorithm.augment_rho_grow", 0.0, 1.0, lo_open=True)
    o["aug_model"] = choice(data, "algorithm.augment_model", AUGMENT_MODELS)
    o["acceleration"] = choice(data, "algorithm.acceleration", ACCELERATIONS)
    o["aa_memory"] = number(data, "algorithm.anderson_memory", 1, 50, integer=True)
    if o["acceleration"] != "none" and o["algorithm"] not in _STEP_TEST:
        raise ConfigError(f"config key 'algorithm.acceleration' must be 'none' for algorithm.variant = "
                          f"{o['algorithm']!r} (Anderson's point is judged by a step test: "
                          f"{', '.join(_STEP_TEST)})")
    o["curvature_scaling"] = choice(data, "algorithm.curvature_scaling", CURVATURE_SCALINGS)
    o["curv_over"] = number(data, "algorithm.curvature_over", 1.0, lo_open=True)
    o["curv_down"] = number(data, "algorithm.curvature_down", 0.0, 1.0, lo_open=True, hi_open=True)
    o["curv_min"] = number(data, "algorithm.curvature_min", 0.0, 1.0, lo_open=True)
    if o["curvature_scaling"] != "none" and o["algorithm"] != "second-order":
        raise ConfigError(f"config key 'algorithm.curvature_scaling' must be 'none' for algorithm.variant = "
                          f"{o['algorithm']!r} (it scales the second-order model's Lagrangian blocks)")
    o["polish"] = choice(data, "polish.method", POLISHES)
    o["polish_trigger"] = number(data, "polish.trigger", 0.0)
    o["polish_act_tol"] = number(data, "polish.act_tol", 0.0, 1.0, lo_open=True)
    o["polish_stat_tol"] = number(data, "polish.stat_tol", 0.0, 1e-3, lo_open=True)
    o["polish_mult_tol"] = number(data, "polish.mult_tol", 0.0, 1e-3)
    o["polish_max_iter"] = number(data, "polish.max_iter", 1, 1000, integer=True)
    o["polish_max_changes"] = number(data, "polish.max_changes", 0, 1000, integer=True)
    o["polish_max_gap"] = number(data, "polish.max_gap", 1, 100000, integer=True)
    o["backend"] = choice(data, "subproblem.backend", BACKENDS)
    if o["algorithm"] != "scvx" and o["backend"] != "direct":
        raise ConfigError(f"config key 'subproblem.backend' must be 'direct' for algorithm.variant = "
                          f"{o['algorithm']!r} (its quadratic model is assembled as Clarabel data)")
    o["conic_solver"] = choice(data, "subproblem.solver", CONIC_SOLVERS)
    if o["backend"] != "direct" and o["conic_solver"] != "clarabel":
        raise ConfigError(f"config key 'subproblem.solver' must be 'clarabel' for subproblem.backend = "
                          f"{o['backend']!r} (CVXPY hands its problem to Clarabel)")
    o["compiled"] = flag(data, "subproblem.compiled_functions")
    o["condense"] = flag(data, "subproblem.condense_stages")
    o["dense_blocks"] = flag(data, "subproblem.dense_blocks")
    o["vc_tol"] = number(data, "penalty.vc_tol", **pos)
    o["worse_streak"] = number(data, "penalty.worse_streak", 1, 1000, integer=True)
    o["lam"] = number(data, "penalty.lambda", 0.0, lo_open=True)
    o["lam_increase"] = number(data, "penalty.increase", 1.0, lo_open=True)
    o["lam_max_increases"] = number(data, "penalty.max_increases", 0, 100, integer=True)
    for flat in ("weight_m", "weight_r", "weight_v", "weight_q", "weight_omega", "weight_stage"):
        o[flat] = number(data, KEYS[flat], **pos)
    o["tr_norm"] = choice(data, "trust_region.norm", TR_NORMS)
    o["eta_min"] = number(data, "trust_region.eta_min", **pos)
    o["eta_max"] = number(data, "trust_region.eta_max", o["eta_min"], 1e6)  # scaled units: variables are O(1)
    o["eta0"] = number(data, "trust_region.eta0", o["eta_min"], o["eta_max"])
    o["rho0"] = number(data, "trust_region.rho0", 0.0, 1.0, hi_open=True)
    o["rho1"] = number(data, "trust_region.rho1", o["rho0"], 1.0, lo_open=True, hi_open=True)
    o["rho2"] = number(data, "trust_region.rho2", o["rho1"], 1.0, lo_open=True)
    o["shrink"] = number(data, "trust_region.shrink", 0.0, 1.0, lo_open=True, hi_open=True)
    o["grow"] = number(data, "trust_region.grow", 1.0, lo_open=True)
    o["eps_abs"] = number(data, "convergence.eps_abs", 0.0)
    o["eps_rel"] = number(data, "convergence.eps_rel", 0.0)
    o["feas_tol"] = number(data, "convergence.feas_tol", **pos)
    o["kkt_tol"] = number(data, "convergence.kkt_tol", 0.0, 1.0, lo_open=True)
    o["max_iter"] = number(data, "convergence.max_iter", 1, 100000, integer=True)
    o["max_failures"] = number(data, "convergence.max_failures", 1, 1000, integer=True)
    o["s_guess"] = number(data, "guess.s", **pos)
    o["tz_guess"] = number(data, "guess.lateral_thrust")
    for flat, key in (("multistart_s", "multistart.s"), ("multistart_lateral", "multistart.lateral_thrust")):
        vals = data.get("multistart", {}).get(key.split(".")[1], [])
        if not isinstance(vals, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                 and math.isfinite(v) for v in vals):
            raise ConfigError(f"config key '{key}' must be a list of finite numbers, got {vals!r}")
        o[flat] = [float(v) for v in vals]
    if any(v <= 0 for v in o["multistart_s"]):
        raise ConfigError("config key 'multistart.s' must hold positive final times (0, inf)")
    for flat in ("scale_m", "scale_r", "scale_v", "scale_q", "scale_omega", "scale_thrust", "scale_s"):
        o[flat] = number(data, KEYS[flat], **pos)
    if o["eps_abs"] == 0.0 and o["eps_rel"] == 0.0:
        raise ConfigError("config keys 'convergence.eps_abs' and 'convergence.eps_rel' cannot both be 0")
    o["clarabel"] = _clarabel_settings(data)
    o["qoco"] = _qoco_settings(data)
    o["qoco_custom"] = _qoco_custom_settings(data)
    return o


def load_options(path: str = "scvx.toml", **overrides) -> dict:
    """Options from a TOML file (a name in `configs/` or a path) with overrides by flat or TOML name.

    `clarabel={...}` merges into the Clarabel settings table. Raises `ocp.ConfigError` naming the key.
    """
    data = copy.deepcopy(load_toml(config_path(path)))
    if "multistart" in data:
        raise ConfigError(f"config key 'multistart' does not belong in {path}: the multi-start set is the "
                          f"study's, in configs/study.toml")
    s_values, lateral = multistart_set()
    data["multistart"] = {"s": s_values, "lateral_thrust": lateral}
    for key, val in overrides.items():
        if key in ("clarabel", "qoco", "qoco_custom"):
            if not isinstance(val, dict):
                raise ConfigError(f"override '{key}' must be a dict of {key} settings")
            data.setdefault(key, {}).update(val)
        elif key in KEYS:
            _set(data, KEYS[key], val)
        elif key in TOML_TO_FLAT or key.split(".")[0] in ("clarabel", "qoco", "qoco_custom"):
            _set(data, key, val)
        else:
            raise ConfigError(f"unknown SCvx option '{key}' (flat names: {', '.join(KEYS)}, clarabel, qoco, qoco_custom)")
    return validate(data)


def as_options(options) -> dict:
    """None -> defaults; a dict (full or partial, flat names) -> defaults overridden and re-validated."""
    if options is None:
        return load_options()
    if not isinstance(options, dict):
        raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
    return load_options(**options)
