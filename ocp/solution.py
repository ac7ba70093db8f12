"""`Solution`: what either optimizer family returns, whatever happened.

A failed solve is still a Solution: `success` is False and `status` says why. Arrays are numpy; `to_dict`
gives a JSON-ready record with the versions that produced it.
"""
from __future__ import annotations

import platform
from dataclasses import dataclass, field

import numpy as np


def versions() -> dict:
    import casadi
    import clarabel
    import cvxpy
    import scipy

    from importlib import metadata

    out = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
           "casadi": casadi.__version__, "cvxpy": cvxpy.__version__, "clarabel": clarabel.__version__}
    for name in ("qoco", "qocogen"):  # the other conic back-ends (scvx/backends), where installed
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return {**out, "machine": f"{platform.machine()} {platform.system()}", "processor": platform.processor()}


@dataclass
class Solution:
    method: str
    solver: str                     # "ipopt" | "scvx"
    objective_name: str
    status: str
    success: bool
    X: np.ndarray
    U: np.ndarray
    s: float
    Y: np.ndarray
    objective: float
    stats: dict = field(default_factory=dict)      # iterations, wall_s, timings, violation, ...
    history: list = field(default_factory=list)    # per-iteration records (SCvx)
    options: dict = field(default_factory=dict)    # solver options used
    transcription: dict = field(default_factory=dict)
    guess: str = ""

    @property
    def m_final(self) -> float:
        return float(self.X[-1, 0])

    @property
    def t_final(self) -> float:
        return float(self.s)

    def to_dict(self) -> dict:
        def clean(v):
            if isinstance(v, np.ndarray):
                return v.tolist()
            if isinstance(v, (np.floating, np.integer)):
                return v.item()
            if isinstance(v, dict):
                return {k: clean(w) for k, w in v.items()}
            if isinstance(v, (list, tuple)):
                return [clean(w) for w in v]
            return v

        return clean({
            "method": self.method, "solver": self.solver, "objective_name": self.objective_name,
            "status": self.status, "success": self.success, "objective": self.objective,
            "m_final": self.m_final, "t_final": self.t_final, "X": self.X, "U": self.U, "s": self.s,
            "Y": self.Y, "stats": self.stats, "history": self.history, "options": self.options,
            "transcription": self.transcription, "guess": self.guess, "versions": versions(),
        })

    @classmethod
    def from_dict(cls, d: dict) -> "Solution":
        return cls(method=d["method"], solver=d["solver"], objective_name=d["objective_name"],
                   status=d["status"], success=d["success"], X=np.array(d["X"]), U=np.array(d["U"]),
                   s=float(d["s"]), Y=np.array(d["Y"]), objective=d["objective"], stats=d.get("stats", {}),
                   history=d.get("history", []), options=d.get("options", {}),
                   transcription=d.get("transcription", {}), guess=d.get("guess", ""))


def best_of(runs: list, violation_key: str) -> Solution:
    """The best start of a multi-start run: the lowest objective among successes, else the least
    violated finite answer. Its stats record every start (`starts`) and their summed wall time."""
    ok = [r for r in runs if r.success]
    if ok:
        best = min(ok, key=lambda r: r.objective)
    else:
        finite = [r for r in runs if np.isfinite(r.objective)]
        best = min(finite, key=lambda r: r.stats.get(violation_key, np.inf)) if finite else runs[0]
    best.stats["starts"] = [{"guess": r.guess, "status": r.status, "objective": r.objective,
                             "iterations": r.stats.get("iterations"), "wall_s": r.stats.get("wall_s")} for r in runs]
    best.stats["multistart_wall_s"] = float(sum(r.stats.get("wall_s", 0.0) for r in runs))
    return best
