"""SCvx options: read `configs/scvx.toml`, apply overrides, validate once, return a frozen `Options`.

Every knob has a flat name (the `Options` field, what a Solution records) and a TOML key (what an error
names). Overrides may use either: `load_options(lam=1e4)` or `load_options(**{"penalty.lambda": 1e4})`.
Unknown keys fail, in the file as in the overrides, so a typo never silently keeps a default. A command
validates its options once and passes the value down: `solve` takes an `Options` as it is.
"""
from __future__ import annotations

import copy
import dataclasses
import difflib
import math
from dataclasses import dataclass

from ocp.config import ConfigError, choice, config_path, flag, load_toml, number, short
from ocp.solver import multistart_set

from .backends import settings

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
TR_NORMS = ("inf", "2")
# [algorithm] variant: the convex model (scvx/models/)
ALGORITHMS = ("scvx", "ptr", "second-order")
# the variants that accept or reject a step by rho (Anderson's point is judged by that test)
STEP_TEST = ("scvx", "second-order")
BACKENDS = ("direct", "cvxpy")
CONIC_SOLVERS = ("clarabel", "qoco", "qoco-custom")
ACCELERATIONS = ("none", "anderson")
POLISHES = ("none", "newton")
HESSIAN_REPAIRS = ("clip", "shift")
CURVATURE_SCALINGS = ("none", "adaptive")


SETTINGS_TABLES = ("clarabel", "qoco", "qoco_custom")
CONIC_TABLE = {"clarabel": "clarabel", "qoco": "qoco", "qoco-custom": "qoco_custom"}  # [subproblem] solver -> table


@dataclass(frozen=True)
class Options:
    """One validated set of SCvx options (flat names; `KEYS` gives each one's TOML key). Frozen: what a
    command validated is what every start and every solve of it reads. The settings tables are stored as
    sorted (key, value) pairs so the value pickles (Dask) and cannot change; their properties give dicts."""
    # [algorithm]
    algorithm: str
    ptr_weight: float
    ptr_step_tol: float
    ptr_radius: float
    noise: float
    sigma: float
    hessian_repair: str
    sigma_increase: float
    delta0: float
    acceleration: str
    aa_memory: int
    curvature_scaling: str
    curv_over: float
    curv_down: float
    curv_min: float
    # [polish]
    polish: str
    polish_trigger: float
    polish_act_tol: float
    polish_stat_tol: float
    polish_mult_tol: float
    polish_max_iter: int
    polish_max_changes: int
    polish_max_gap: int
    # [subproblem]
    backend: str
    conic_solver: str
    compiled: bool
    condense: bool
    dense_blocks: bool
    # [penalty]
    vc_tol: float
    worse_streak: int
    lam: float
    lam_increase: float
    lam_max_increases: int
    weight_m: float
    weight_r: float
    weight_v: float
    weight_q: float
    weight_omega: float
    weight_stage: float
    # [trust_region]
    tr_norm: str
    eta_min: float
    eta_max: float
    eta0: float
    rho0: float
    rho1: float
    rho2: float
    shrink: float
    grow: float
    # [convergence]
    eps_abs: float
    eps_rel: float
    feas_tol: float
    kkt_tol: float
    max_iter: int
    max_failures: int
    # [guess] and the study's multi-start set
    s_guess: float
    tz_guess: float
    multistart_s: tuple
    multistart_lateral: tuple
    # [scaling]
    scale_m: float
    scale_r: float
    scale_v: float
    scale_q: float
    scale_omega: float
    scale_thrust: float
    scale_s: float
    # [clarabel], [qoco], [qoco_custom]: (key, value) pairs
    clarabel_items: tuple = ()
    qoco_items: tuple = ()
    qoco_custom_items: tuple = ()

    @property
    def clarabel(self) -> dict:
        return dict(self.clarabel_items)

    @property
    def qoco(self) -> dict:
        return dict(self.qoco_items)

    @property
    def qoco_custom(self) -> dict:
        return dict(self.qoco_custom_items)

    def conic_settings(self) -> dict:
        """The settings table of the conic solver these options name (read once per conic solve: only
        that table is built)."""
        return dict(getattr(self, CONIC_TABLE[self.conic_solver] + "_items"))

    def to_dict(self) -> dict:
        """The flat dict a Solution and a stored record hold (lists for the multi-start set, the settings
        tables as dicts): what fingerprints hash."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name.endswith("_items"):
                out[f.name[:-len("_items")]] = dict(v)
            else:
                out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def replace(self, **overrides) -> "Options":
        """These options with overrides (flat or TOML names), validated (no file is read)."""
        return _with_overrides(_nested(self.to_dict()), overrides)


def _nested(flat: dict) -> dict:
    """A flat options dict back in the TOML's shape (the multi-start set under its own table)."""
    data = {}
    for k, v in flat.items():
        if k in SETTINGS_TABLES:
            data[k] = dict(v)
        elif k in KEYS:
            _set(data, KEYS[k], copy.deepcopy(v))
    return data


def _set(data: dict, dotted: str, value) -> None:
    node = data
    *parents, leaf = dotted.split(".")
    for part in parents:
        node = node.setdefault(part, {})
    node[leaf] = value


def _check_unknown(data: dict) -> None:
    for section, body in data.items():
        if section in SETTINGS_TABLES:
            continue
        if not isinstance(body, dict):
            raise ConfigError(f"unknown config key '{section}' (SCvx keys: {', '.join(sorted(TOML_TO_FLAT))})")
        for key in body:
            dotted = f"{section}.{key}"
            if dotted not in TOML_TO_FLAT:
                near = difflib.get_close_matches(dotted, sorted(TOML_TO_FLAT), n=1)
                hint = f"did you mean '{near[0]}'?" if near else f"SCvx keys: {', '.join(sorted(TOML_TO_FLAT))}"
                raise ConfigError(f"unknown config key '{dotted}' in scvx.toml ({hint})")


def validate(data: dict) -> Options:
    """A nested TOML-shaped dict -> the checked, frozen options (the one place options are validated)."""
    _check_unknown(data)
    o = {}
    pos = dict(lo=0.0, lo_open=True)
    o["algorithm"] = choice(data, "algorithm.variant", ALGORITHMS)
    o["ptr_weight"] = number(data, "algorithm.ptr_weight", **pos)
    o["ptr_step_tol"] = number(data, "algorithm.ptr_step_tol", **pos)
    o["ptr_radius"] = number(data, "algorithm.ptr_radius", **pos)
    o["noise"] = number(data, "algorithm.noise", 0.0, 1e-6)
    o["sigma"] = number(data, "algorithm.sigma", 0.0)
    o["hessian_repair"] = choice(data, "algorithm.hessian_repair", HESSIAN_REPAIRS)
    o["sigma_increase"] = number(data, "algorithm.shift_increase", 1.0, lo_open=True)
    o["delta0"] = number(data, "algorithm.delta0", **pos)
    o["acceleration"] = choice(data, "algorithm.acceleration", ACCELERATIONS)
    o["aa_memory"] = number(data, "algorithm.anderson_memory", 1, 50, integer=True)
    if o["acceleration"] != "none" and o["algorithm"] not in STEP_TEST:
        raise ConfigError(f"config key 'algorithm.acceleration' must be 'none' for algorithm.variant = "
                          f"{o['algorithm']!r} (Anderson's point is judged by a step test: "
                          f"{', '.join(STEP_TEST)})")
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
    o["multistart_s"], o["multistart_lateral"] = tuple(o["multistart_s"]), tuple(o["multistart_lateral"])
    for name, table in (("clarabel", settings.clarabel_settings(data)), ("qoco", settings.qoco_settings(data)),
                        ("qoco_custom", settings.qoco_custom_settings(data))):
        o[f"{name}_items"] = tuple(sorted(table.items()))
    return Options(**o)


def load_options(path: str = "scvx.toml", **overrides) -> Options:
    """Options from a TOML file (a name in `configs/` or a path) with overrides by flat or TOML name.

    `clarabel={...}` merges into the Clarabel settings table. Raises `ocp.ConfigError` naming the key.
    """
    data = copy.deepcopy(load_toml(config_path(path)))
    if "multistart" in data:
        raise ConfigError(f"config key 'multistart' does not belong in {path}: the multi-start set is the "
                          f"study's, in configs/study.toml")
    s_values, lateral = multistart_set()
    data["multistart"] = {"s": s_values, "lateral_thrust": lateral}
    return _with_overrides(data, overrides)


def _with_overrides(data: dict, overrides: dict) -> Options:
    for key, val in overrides.items():
        if key in SETTINGS_TABLES:
            if not isinstance(val, dict):
                raise ConfigError(f"override '{key}' must be a dict of {key} settings")
            data.setdefault(key, {}).update(val)
        elif key in KEYS:
            _set(data, KEYS[key], list(val) if isinstance(val, tuple) else val)
        elif key in TOML_TO_FLAT or key.split(".")[0] in SETTINGS_TABLES:
            _set(data, key, val)
        else:
            raise ConfigError(f"unknown SCvx option {short(key)} (flat names: {', '.join(KEYS)}, clarabel, qoco, qoco_custom)")
    return validate(data)


def as_options(options) -> Options:
    """None -> the file's defaults; an `Options` -> itself, not validated again; a dict (a recorded
    Solution's options, or overrides by flat name) -> the defaults overridden and validated."""
    if options is None:
        return load_options()
    if isinstance(options, Options):
        return options
    if not isinstance(options, dict):
        raise TypeError(f"options must be scvx Options, a dict or None, got {type(options).__name__}")
    return load_options(**options)
