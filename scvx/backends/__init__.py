"""Conic back-ends of the SCP subproblem, one module each, behind one interface (`base.ConicBackend`).

* "clarabel": Clarabel, the library (the default);
* "qoco": QOCO, the library;
* "qoco-custom": a solver QOCOGEN generates for the subproblem's sparsity pattern, compiled once per
  pattern with the system compiler and cached (ocp/build_cache.py), called through ctypes.

The SCP loop never knows which one runs: the subproblem (scvx/conic.py) writes its data once in
Clarabel's form and hands values to whichever back-end the options name ([subproblem] solver).
"""
from __future__ import annotations

from .base import ConicBackend, ConicResult

NAMES = ("clarabel", "qoco", "qoco-custom")


def make(name: str) -> ConicBackend:
    """A new, not yet set up back-end by name."""
    if name == "clarabel":
        from .clarabel_backend import ClarabelBackend
        return ClarabelBackend()
    if name == "qoco":
        from .qoco_backend import QocoBackend
        return QocoBackend()
    if name == "qoco-custom":
        from .qoco_custom import QocoCustomBackend
        return QocoCustomBackend()
    raise ValueError(f"unknown conic solver {name!r} (allowed: {', '.join(NAMES)})")
