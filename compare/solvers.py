"""The solver registry: `--solver` names to implementations of `ocp.solver.Solver`.

Adding a solver is one module implementing the interface plus one line here. Studies, benches, the
reference search and the reports look solvers up by name and never branch on it. Entries are imported
lazily so that, e.g., `python -m compare methods` loads no solver at all.
"""
from __future__ import annotations

import importlib

from ocp.solver import Solver

# name -> "module:attribute" of a Solver instance
REGISTRY = {
    "ipopt": "nlp.solver:IPOPT",
    "scvx": "scvx.solver:SCVX",
    "scvx-fo": "scvx.solver:SCVX_FIRST_ORDER",
    "scvx-so": "scvx.solver:SCVX_SECOND_ORDER",
    "scvx-aug": "scvx.solver:SCVX_AUGMENTED",
    "scvx-aa": "scvx.solver:SCVX_AA",
    "scvx-so-aa": "scvx.solver:SCVX_SECOND_ORDER_AA",
    "scvx-polish": "scvx.solver:SCVX_POLISH",
    "scvx-so-aa-polish": "scvx.solver:SCVX_SECOND_ORDER_AA_POLISH",
    "scvx-so-aa-polish-cs": "scvx.solver:SCVX_SECOND_ORDER_AA_POLISH_CS",
    "ptr": "scvx.solver:PTR",
    "fatrop": "nlp.fatrop:FATROP",
    "pipeline": "compare.pipeline:PIPELINE",
}


def names() -> tuple[str, ...]:
    return tuple(REGISTRY)


def get(name: str) -> Solver:
    if name not in REGISTRY:
        raise ValueError(f"unknown solver {name!r}; known: {', '.join(REGISTRY)}")
    module, attr = REGISTRY[name].split(":")
    solver = getattr(importlib.import_module(module), attr)
    if not isinstance(solver, Solver):
        raise TypeError(f"registry entry {name!r} ({REGISTRY[name]}) does not implement ocp.solver.Solver")
    return solver
