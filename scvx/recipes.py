"""The SCvx family's named recipes behind the `ocp.solver.Solver` interface: configs/scvx.toml with a few
options pinned, one name each, the same name under `--solver`, `scp --variants`, the results folders and
the tables. Which recipes are kept and why: docs/scp.md (each earns its place in results/scvx/variants.md).
"""
from __future__ import annotations

from .options import Options, as_options, load_options
from .solver import solve

# The first-order SCvx of the paper's setup, the baseline: each entry but `scvx` pins every option its
# recipe depends on, so a change of the file's defaults changes only the `scvx` entry (the default) and
# never what a named variant computes (or its stored results' fingerprints).
FIRST_ORDER = {"algorithm": "scvx", "acceleration": "none", "curvature_scaling": "none", "polish": "none",
               "max_iter": 1500}
# How the subproblem is written and solved, as the first-order and PTR recipes were measured: the lifted
# form on Clarabel with CasADi's virtual machine. FIRST_ORDER itself stays the algorithm's overrides
# (tests add both to any options).
SUBPROBLEM_AS_MEASURED = {"conic_solver": "clarabel", "condense": False, "dense_blocks": False, "compiled": False}

# name -> (label, the options it pins over configs/scvx.toml)
RECIPES = {
    "scvx": ("SCvx", {}),  # the file as it stands: the default SCP (docs/scp.md)
    "scvx-aa": ("SCvx (Anderson)", {"acceleration": "anderson"}),  # the default with Anderson acceleration
    "scvx-fo": ("SCvx (first order)", {**FIRST_ORDER, **SUBPROBLEM_AS_MEASURED}),
    "ptr": ("PTR", {**FIRST_ORDER, **SUBPROBLEM_AS_MEASURED, "algorithm": "ptr"}),
}


class ScvxSolver:
    """One recipe of the SCvx family; `pinned` holds the options (flat names) it fixes over
    configs/scvx.toml. `warm` changes nothing: the trust region (or PTR's proximal term) already keeps a
    start from a near-minimizer local."""

    def __init__(self, name: str, label: str, pinned: dict):
        self.name, self.label, self.pinned = name, label, dict(pinned)

    def load_options(self, path: str | None = None, **overrides) -> Options:
        """The recipe's options, validated once: pass the value to every solve of the command."""
        return load_options(path or "scvx.toml", **{**self.pinned, **overrides})

    def solve(self, transcription, guess=None, options=None, warm: bool = False):
        return solve(transcription, guess=guess, options=as_options(options) if options is not None
                     else self.load_options())


SOLVERS = {name: ScvxSolver(name, label, pinned) for name, (label, pinned) in RECIPES.items()}
