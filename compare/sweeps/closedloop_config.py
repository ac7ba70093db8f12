"""configs/closedloop.toml: the guidance settings, the campaign and the disturbances, every key checked
before any solve (one line naming the key, its value and the allowed range)."""
from __future__ import annotations

import math

from ocp import methods as M
from ocp.config import ConfigError, check_keys, choice, choice_list, flag, load_checked, number

from compare import solvers
from compare.sweeps import dispersion

OBJECTIVES = ("min-fuel", "max-fuel")
FIRST_PLANS = ("nominal", "multistart")
DISTRIBUTIONS = ("uniform", "normal")
PERIOD_RANGE = (0.05, 20.0)        # Delta: below 0.05 a landing of t_f ~ 5 is ~100 re-plans
EPISODES_RANGE = (1, 10000)
SEED_RANGE = dispersion.SEED_RANGE
MAX_PERIODS = 20

# The drawn quantities: table -> {key: (lo, hi) allowed for each end of its range}; gust_count is an
# integer range.
RANGES = {
    "wind": {"speed": (0.0, 1.0), "gust_count": (0, 10), "gust_amplitude": (0.0, 1.0),
             "gust_duration": (0.05, 20.0), "gust_onset": (0.0, 20.0)},
    "thrust": {"magnitude_error": (-0.2, 0.2), "misalignment_deg": (0.0, 5.0)},
    "vehicle": {"mass_error": (-0.2, 0.2), "inertia_error": (-0.5, 0.5), "cp_offset": (-0.2, 0.2)},
}
INTEGER_RANGES = ("gust_count",)
KEYS = ("guidance.objective", "guidance.periods", "guidance.min_time_to_go", "guidance.first_plan",
        "guidance.warm", "timing.check_late", "timing.time_unit_s", "timing.budget", "judge.velocity_tol",
        "judge.attitude_tol_deg", "judge.rate_tol", "judge.path_tol", "campaign.methods", "campaign.solvers",
        "campaign.episodes", "campaign.seed", "initial.dispersion", "wind.shear_exponent",
        *(f"{t}.distribution" for t in RANGES), *(f"{t}.{k}" for t, keys in RANGES.items() for k in keys))


def load_config(path: str = "closedloop.toml", problem=None) -> dict:
    """The checked config; the time-to-go threshold is checked against `problem` when given, and the
    initial dispersion's box is configs/dispersion.toml's (checked there)."""
    return load_checked(path, lambda d: _config(d, problem))


def _config(d: dict, problem) -> dict:
    check_keys(d, KEYS, "closedloop.toml")
    cfg = {
        "objective": choice(d, "guidance.objective", OBJECTIVES),
        "periods": period_list(d.get("guidance", {}).get("periods"), "config key 'guidance.periods'"),
        "min_time_to_go": number(d, "guidance.min_time_to_go", 0.0, 1e3, lo_open=True),
        "first_plan": choice(d, "guidance.first_plan", FIRST_PLANS),
        "warm": flag(d, "guidance.warm"),
        "timing": {"check_late": flag(d, "timing.check_late"),
                   "time_unit_s": number(d, "timing.time_unit_s", 0.0, 1e3, lo_open=True),
                   "budget": number(d, "timing.budget", 0.0, 1.0, lo_open=True)},
        "judge": {"velocity_tol": number(d, "judge.velocity_tol", 0.0, 10.0, lo_open=True),
                  "attitude_tol_deg": number(d, "judge.attitude_tol_deg", 0.0, 180.0, lo_open=True),
                  "rate_tol": number(d, "judge.rate_tol", 0.0, 10.0, lo_open=True),
                  "path_tol": number(d, "judge.path_tol", 0.0, 10.0)},
        "methods": choice_list(d, "campaign.methods", M.ALL_IDS),
        "solvers": choice_list(d, "campaign.solvers", solvers.names()),
        "episodes": number(d, "campaign.episodes", *EPISODES_RANGE, integer=True),
        "seed": number(d, "campaign.seed", *SEED_RANGE, integer=True),
        "disturbances": disturbance_config(d),
    }
    if problem is not None:
        check_against(problem, cfg)
    return cfg


def disturbance_config(d: dict) -> dict:
    out = {"initial": {"dispersion": flag(d, "initial.dispersion")},
           "wind": {"shear_exponent": number(d, "wind.shear_exponent", 0.0, 1.0)}}
    for table, keys in RANGES.items():
        out.setdefault(table, {})["distribution"] = choice(d, f"{table}.distribution", DISTRIBUTIONS)
        for key, (lo, hi) in keys.items():
            out[table][key] = _range(d.get(table, {}).get(key), f"{table}.{key}", lo, hi, key in INTEGER_RANGES)
    return out


def _range(val, key: str, lo: float, hi: float, integer: bool) -> list:
    kind = "integers" if integer else "numbers"
    if not isinstance(val, list) or len(val) != 2:
        raise ConfigError(f"config key '{key}' must be a list [lo, hi] of two {kind} in [{lo}, {hi}], got {val!r}")
    for i, v in enumerate(val):
        bad = isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int))
        if bad or not math.isfinite(v) or not lo <= v <= hi:
            raise ConfigError(f"config key '{key}[{i}]' = {v!r} must be a finite {kind[:-1]} in [{lo}, {hi}]")
    if val[0] > val[1]:
        raise ConfigError(f"config key '{key}' = {val!r} must have lo <= hi")
    return [int(v) for v in val] if integer else [float(v) for v in val]


def period_list(val, where: str) -> list:
    """Delta values: a list of distinct finite numbers in PERIOD_RANGE (at most MAX_PERIODS), sorted."""
    lo, hi = PERIOD_RANGE
    if not isinstance(val, list) or not 1 <= len(val) <= MAX_PERIODS:
        raise ConfigError(f"{where} must be a list of 1 to {MAX_PERIODS} numbers in [{lo}, {hi}], got {val!r}")
    for v in val:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise ConfigError(f"{where}: {v!r} must be a finite number in [{lo}, {hi}]")
    if len({float(v) for v in val}) != len(val):
        raise ConfigError(f"{where} = {val!r} names a period twice")
    return sorted(float(v) for v in val)


def check_against(problem, cfg: dict) -> None:
    """What only the problem decides: the time to go a re-plan stops at is at most s_max (below s_min, the
    re-plans may ask for t_f down to it: guidance.final_time_floor); and the dispersion box, when one is
    drawn."""
    hi = problem.s_max
    if not cfg["min_time_to_go"] <= hi:
        raise ConfigError(f"config key 'guidance.min_time_to_go' = {cfg['min_time_to_go']!r} must lie in "
                          f"(0, s_max] = (0, {hi:g}] of rocket.toml")
    if cfg["disturbances"]["initial"]["dispersion"]:
        dispersion.load_config(problem=problem)  # its box, checked there (an error names dispersion.toml)


# The sizes of the disturbances: all zero is the nominal closed loop (a gust's duration and onset, a wind's
# direction, say nothing without an amplitude).
SIZES = {"wind": ("speed", "gust_count", "gust_amplitude"), "thrust": ("magnitude_error", "misalignment_deg"),
         "vehicle": ("mass_error", "inertia_error", "cp_offset")}


def zero(disturbances: dict) -> dict:
    """The same disturbance tables with every size [0, 0] and no initial dispersion: the nominal closed
    loop (what --nominal flies)."""
    out = {t: dict(v) for t, v in disturbances.items()}
    out["initial"] = {"dispersion": False}
    for table, keys in SIZES.items():
        for key in keys:
            out[table][key] = [0, 0] if key in INTEGER_RANGES else [0.0, 0.0]
    return out


def is_zero(disturbances: dict) -> bool:
    return not disturbances["initial"]["dispersion"] and all(
        disturbances[t][k] == [0, 0] for t, keys in SIZES.items() for k in keys)


def check_periods_arg(text: str) -> list:
    """--periods 0.25,0.5,1: the same rules as guidance.periods."""
    try:
        vals = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ConfigError(f"--periods must be a comma list of numbers, got {text!r}") from None
    return period_list(vals, "--periods")


def check_count(n, flag_name: str, rng: tuple) -> int:
    lo, hi = rng
    if isinstance(n, bool) or not isinstance(n, int) or not lo <= n <= hi:
        raise ConfigError(f"{flag_name} must be an integer in [{lo}, {hi}], got {n!r}")
    return n
