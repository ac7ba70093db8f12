"""The fourteen transcription schemes and the 12-stage reference, as data.

A Runge-Kutta scheme is a Butcher tableau given by exact expressions (evaluated here in float64; the
property checks evaluate the same strings exactly with sympy). A BDF scheme is its normalized multistep
coefficients plus the rule for its first k-1 intervals. Nothing about a scheme's properties is typed in:
`ocp.properties` computes them from these coefficients.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _f(expr: str) -> float:
    return float(eval(expr, {"__builtins__": {}}, {"sqrt": math.sqrt}))


@dataclass(frozen=True)
class RungeKutta:
    id: str
    name: str
    A: tuple  # tuple of row tuples of exact expressions (strings)
    b: tuple
    c: tuple
    # How the paper's Table I lifts the stages: "auto" lifts only stages that are not determined by the
    # node states (see Transcription); "all" lifts every stage vector, redundant ones included.
    paper_lifting: str = "auto"
    source: str = ""

    @property
    def s(self) -> int:
        return len(self.b)

    @property
    def A_float(self) -> np.ndarray:
        return np.array([[_f(a) for a in row] for row in self.A])

    @property
    def b_float(self) -> np.ndarray:
        return np.array([_f(v) for v in self.b])

    @property
    def c_float(self) -> np.ndarray:
        return np.array([_f(v) for v in self.c])

    @property
    def explicit(self) -> bool:
        A = self.A_float
        return bool(np.all(np.triu(A) == 0.0))


@dataclass(frozen=True)
class BDF:
    id: str
    name: str
    k: int
    alpha: tuple  # alpha_0 .. alpha_k (alpha_k = 1) as exact expressions
    beta: str     # beta_k: sum_j alpha_j x_{n+j} = h beta_k f(x_{n+k})
    source: str = ""

    @property
    def alpha_float(self) -> np.ndarray:
        return np.array([_f(a) for a in self.alpha])

    @property
    def beta_float(self) -> float:
        return _f(self.beta)

    explicit = False


Z = "0"


def _rows(n, entries: dict) -> tuple:
    """Build an n x n tableau from {(i, j): expr} with 1-based indices."""
    return tuple(tuple(entries.get((i, j), Z) for j in range(1, n + 1)) for i in range(1, n + 1))


def _dop853() -> RungeKutta:
    # The 12 propagation stages of Dormand-Prince 8(5,3) as scipy carries them (30-digit decimals).
    from scipy.integrate._ivp import dop853_coefficients as dc

    A = tuple(tuple(repr(float(v)) for v in row) for row in dc.A[:12, :12])
    return RungeKutta("dop853", "DOP853 (12-stage reference)", A,
                      tuple(repr(float(v)) for v in dc.B), tuple(repr(float(v)) for v in dc.C[:12]),
                      source="Hairer-Wanner dop853; scipy dop853_coefficients")


R21 = "sqrt(21)"
_LUTHER = _rows(7, {
    (2, 1): "1",
    (3, 1): "3/8", (3, 2): "1/8",
    (4, 1): "8/27", (4, 2): "2/27", (4, 3): "8/27",
    (5, 1): f"(-21+9*{R21})/392", (5, 2): f"(-56+8*{R21})/392", (5, 3): f"(336-48*{R21})/392",
    (5, 4): f"(-63+3*{R21})/392",
    (6, 1): f"(-1155-255*{R21})/1960", (6, 2): f"(-280-40*{R21})/1960", (6, 3): f"(-320*{R21})/1960",
    (6, 4): f"(63+363*{R21})/1960", (6, 5): f"(2352+392*{R21})/1960",
    (7, 1): f"(330+105*{R21})/180", (7, 2): "120/180", (7, 3): f"(-200+280*{R21})/180",
    (7, 4): f"(126-189*{R21})/180", (7, 5): f"(-686-126*{R21})/180", (7, 6): f"(490-70*{R21})/180",
})

_DOPRI5 = _rows(7, {
    (2, 1): "1/5",
    (3, 1): "3/40", (3, 2): "9/40",
    (4, 1): "44/45", (4, 2): "-56/15", (4, 3): "32/9",
    (5, 1): "19372/6561", (5, 2): "-25360/2187", (5, 3): "64448/6561", (5, 4): "-212/729",
    (6, 1): "9017/3168", (6, 2): "-355/33", (6, 3): "46732/5247", (6, 4): "49/176", (6, 5): "-5103/18656",
    (7, 1): "35/384", (7, 3): "500/1113", (7, 4): "125/192", (7, 5): "-2187/6784", (7, 6): "11/84",
})


def _avf(nodes: tuple, weights: tuple) -> tuple:
    # a_ij = c_i b_j: the m-node Gauss quadrature of the average vector field
    return tuple(tuple(f"({ci})*({bj})" for bj in weights) for ci in nodes)


_G2 = ("1/2 - sqrt(3)/6", "1/2 + sqrt(3)/6")
_G3 = ("1/2 - sqrt(15)/10", "1/2", "1/2 + sqrt(15)/10")
_W3 = ("5/18", "4/9", "5/18")

SCHEMES: dict = {}


def _add(m):
    SCHEMES[m.id] = m
    return m


_add(BDF("bdf4", "BDF4", 4, ("3/25", "-16/25", "36/25", "-48/25", "1"), "12/25",
         source="Curtiss & Hirschfelder 1952; HNW I III.1"))
_add(BDF("bdf6", "BDF6", 6, ("10/147", "-24/49", "75/49", "-400/147", "150/49", "-120/49", "1"), "20/49",
         source="Curtiss & Hirschfelder 1952; HNW I III.1"))
_add(RungeKutta("trapezoidal", "Implicit Trapezoidal", (("0", "0"), ("1/2", "1/2")), ("1/2", "1/2"), ("0", "1"),
                source="Lobatto IIIA s=2; HNW II IV.5"))
_add(RungeKutta("rk38", "RK38", _rows(4, {(2, 1): "1/3", (3, 1): "-1/3", (3, 2): "1", (4, 1): "1", (4, 2): "-1",
                                          (4, 3): "1"}),
                ("1/8", "3/8", "3/8", "1/8"), ("0", "1/3", "2/3", "1"), source="Kutta 1901"))
_add(RungeKutta("rk4", "RK4", _rows(4, {(2, 1): "1/2", (3, 2): "1/2", (4, 3): "1"}),
                ("1/6", "1/3", "1/3", "1/6"), ("0", "1/2", "1/2", "1"), source="Kutta 1901"))
_add(RungeKutta("dopri5", "RK5 (DoPri5)", _DOPRI5, ("35/384", "0", "500/1113", "125/192", "-2187/6784", "11/84", "0"),
                ("0", "1/5", "3/10", "4/5", "8/9", "1", "1"), source="Dormand & Prince 1980"))
_add(RungeKutta("rk6", "RK6 (Luther)", _LUTHER, ("9/180", "0", "64/180", "0", "49/180", "49/180", "9/180"),
                ("0", "1", "1/2", "2/3", f"(7-{R21})/14", f"(7+{R21})/14", "1"),
                source="Luther 1968 (nu = 1, surd = -sqrt(21); Apache Commons Math LutherIntegrator)"))
_add(RungeKutta("avf2", "AVF 2s", _avf(_G2, ("1/2", "1/2")), ("1/2", "1/2"), _G2,
                source="Quispel & McLaren 2008, 2-node Gauss quadrature"))
_add(RungeKutta("avf3", "AVF 3s", _avf(_G3, _W3), _W3, _G3,
                source="Quispel & McLaren 2008, 3-node Gauss quadrature"))
_add(RungeKutta("gl1", "Implicit Midpoint (GL1)", (("1/2",),), ("1",), ("1/2",), source="Gauss s=1"))
_add(RungeKutta("trbdf2", "TR-BDF2",
                _rows(3, {(2, 1): "1 - sqrt(2)/2", (2, 2): "1 - sqrt(2)/2", (3, 1): "sqrt(2)/4",
                          (3, 2): "sqrt(2)/4", (3, 3): "1 - sqrt(2)/2"}),
                ("sqrt(2)/4", "sqrt(2)/4", "1 - sqrt(2)/2"), ("0", "2 - sqrt(2)", "1"),
                source="Bank et al. 1985; Hosea & Shampine 1996 (gamma = 2 - sqrt(2))"))
_add(RungeKutta("gl2", "Gauss-Legendre 2s (GL2)",
                (("1/4", "1/4 - sqrt(3)/6"), ("1/4 + sqrt(3)/6", "1/4")), ("1/2", "1/2"), _G2,
                source="Butcher 1964"))
_add(RungeKutta("lobatto3a", "Lobatto IIIA 3-stage",
                (("0", "0", "0"), ("5/24", "1/3", "-1/24"), ("1/6", "2/3", "1/6")), ("1/6", "2/3", "1/6"),
                ("0", "1/2", "1"), paper_lifting="all", source="Ehle 1969"))
_add(RungeKutta("gl3", "Gauss-Legendre 3s (GL3)",
                (("5/36", "2/9 - sqrt(15)/15", "5/36 - sqrt(15)/30"),
                 ("5/36 + sqrt(15)/24", "2/9", "5/36 - sqrt(15)/24"),
                 ("5/36 + sqrt(15)/30", "2/9 + sqrt(15)/15", "5/36")), _W3, _G3, source="Butcher 1964"))
_add(_dop853())

# The paper's Table I order (rows 1..14); dop853 is the reference, not a row.
TABLE_ORDER = ("bdf4", "bdf6", "trapezoidal", "rk38", "rk4", "dopri5", "rk6", "avf2", "avf3", "gl1",
               "trbdf2", "gl2", "lobatto3a", "gl3")
ALL_IDS = TABLE_ORDER + ("dop853",)


def get(method_id: str):
    try:
        return SCHEMES[method_id]
    except KeyError:
        raise KeyError(f"unknown scheme '{method_id}'; known: {', '.join(ALL_IDS)}") from None
