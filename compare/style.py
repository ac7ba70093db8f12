"""How a scheme appears in every figure: one display name (the paper's short name, as its text writes it:
RK5 for Dormand-Prince 5(4), GL2, Lobatto IIIA) and one colour, the same in every plot.

Tables keep the full Table I names of `ocp.methods` ("RK5 (DoPri5)"); a legend or a tick label has room
for the short one only.
"""
from __future__ import annotations

from ocp import methods as M

# the paper's words for each scheme in its text and figures
NAME = {"bdf4": "BDF4", "bdf6": "BDF6", "trapezoidal": "Trapezoidal", "rk38": "RK38", "rk4": "RK4",
        "dopri5": "RK5", "rk6": "RK6", "avf2": "AVF 2s", "avf3": "AVF 3s", "gl1": "GL1", "trbdf2": "TR-BDF2",
        "gl2": "GL2", "lobatto3a": "Lobatto IIIA", "gl3": "GL3", "dop853": "DOP853"}
# the schemes the paper's analysis is about get the strong colours; the others the muted ones
COLOR = {"rk4": "tab:red", "gl2": "tab:blue", "dopri5": "tab:orange", "rk6": "tab:green", "lobatto3a": "tab:purple",
         "gl3": "tab:cyan", "bdf4": "tab:brown", "bdf6": "tab:pink", "trapezoidal": "tab:olive", "rk38": "goldenrod",
         "avf2": "tab:gray", "avf3": "darkseagreen", "gl1": "navy", "trbdf2": "magenta", "dop853": "black"}
FOCUS = ("rk4", "dopri5", "rk6", "gl2", "lobatto3a", "gl3")


def name(mid: str) -> str:
    """The display name of a scheme id (an id that is no scheme is shown as it is)."""
    return NAME.get(mid, mid)


def color(mid: str) -> str:
    return COLOR.get(mid, "0.3")


def missing() -> set:
    """Scheme ids without a name or a colour here (the test keeps this empty)."""
    return {m for m in M.ALL_IDS if m not in NAME or m not in COLOR}
