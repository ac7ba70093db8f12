"""The solver registry: `--solver` names to implementations of `ocp.solver.Solver`.

Adding a solver is one module implementing the interface plus one line here. Studies, benches, the
reference search and the reports look solvers up by name and never branch on it. Entries are imported
lazily so that, e.g., `python -m compare methods` loads no solver at all.
"""
from __future__ import annotations

import importlib

from ocp.config import ConfigError, config_path, short
from ocp.solver import Solver

# name -> "module:attribute" of a Solver instance ("module:TABLE.key": an entry of a dict of them)
REGISTRY = {
    "ipopt": "nlp.solver:IPOPT",
    "scvx": "scvx.recipes:SOLVERS.scvx",
    "scvx-aa": "scvx.recipes:SOLVERS.scvx-aa",
    "scvx-fo": "scvx.recipes:SOLVERS.scvx-fo",
    "ptr": "scvx.recipes:SOLVERS.ptr",
    "fatrop": "nlp.fatrop:FATROP",
    "pipeline": "compare.pipeline:PIPELINE",
}


def names() -> tuple[str, ...]:
    return tuple(REGISTRY)


def get(name: str) -> Solver:
    if name not in REGISTRY:
        raise ValueError(f"unknown solver {short(name)}; known: {', '.join(REGISTRY)}")
    module, attr = REGISTRY[name].split(":")
    table, _, key = attr.partition(".")
    solver = getattr(importlib.import_module(module), table)
    solver = solver[key] if key else solver
    if not isinstance(solver, Solver):
        raise TypeError(f"registry entry {name!r} ({REGISTRY[name]}) does not implement ocp.solver.Solver")
    return solver


# the options file of each solver module (for naming it in an error; the modules' own messages name the key)
OPTIONS_FILE = {"nlp.solver": "ipopt.toml", "scvx.recipes": "scvx.toml", "nlp.fatrop": "fatrop.toml",
                "compare.pipeline": "pipeline.toml"}


def checked_options(names, overrides=None) -> dict:
    """{name: its options, loaded and validated} for each named solver (with its overrides by name); an
    error names file and key. A command validates its solvers' options here, once."""
    out = {}
    for name in sorted(set(names)):
        try:
            out[name] = get(name).load_options(**(overrides or {}).get(name, {}))
        except ConfigError as exc:
            module = REGISTRY[name].split(":")[0]
            file = config_path(OPTIONS_FILE[module]) if module in OPTIONS_FILE else f"options of solver '{name}'"
            raise ConfigError(exc if str(file) in str(exc) else f"{file}: {exc}") from None
    return out
