"""The fourteen transcription schemes and the 12-stage reference, as data.

A Runge-Kutta scheme is a Butcher tableau given by exact expressions. Like diffrax's ButcherTableau, it
is an immutable value that checks itself when it is created: the strings are parsed once with sympy (no
`eval`), the exact and the float64 arrays are kept, and the shapes, the row-sum condition A 1 = c and the
consistency sum(b) = 1 are verified (exactly for exact tableaux, to round-off for decimal ones). A BDF
scheme is its normalized multistep coefficients (alpha_k = 1, sum alpha = 0) plus the rule for its first
k-1 intervals. Nothing about a scheme's properties is typed in: `ocp.properties` computes them from these
coefficients.
"""
from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field

import numpy as np
import sympy

from .config import short

# A decimal tableau (dop853, from scipy's 30-digit constants) meets A 1 = c and sum(b) = 1 to this.
FLOAT_CONDITION_TOL = 1e-13


class TableauError(ValueError):
    """A scheme's coefficients are malformed (shape, A 1 != c, sum(b) != 1, alpha_k != 1, ...)."""


_DECIMAL = re.compile(r"[-+]?(\d+\.\d*|\.\d+|\d+\.?)([eE][-+]?\d+)?")


def _parse(expr: str, where: str):
    try:
        return _parse_cached(expr)
    except (sympy.SympifyError, SyntaxError, TypeError) as exc:
        raise TableauError(f"{where}: cannot parse {expr!r}") from exc


# What a coefficient may be written with: numbers, + - * / ( ) and sqrt. sympify evaluates its input, so
# anything else is refused before it gets there.
_ALLOWED = re.compile(r"[0-9+\-*/(). eE]*")


@functools.lru_cache(maxsize=None)
def _parse_cached(expr: str):
    if not isinstance(expr, str) or not _ALLOWED.fullmatch(expr.replace("sqrt", "")):
        raise sympy.SympifyError(expr)
    if "." in expr and _DECIMAL.fullmatch(expr):  # a decimal literal: exact as written (17 digits)
        return sympy.Float(expr, 20)
    return sympy.sympify(expr, locals={"sqrt": sympy.sqrt}, rational=False)


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _holds(expr, exact: bool, where: str, what: str) -> None:
    """expr == 0, exactly (sympy) or to round-off."""
    if exact:  # rationals and surds: zero iff zero to 60 significant digits (far below any rounding here)
        ok = abs(sympy.N(expr, 60)) < 1e-50
    else:
        ok = abs(float(expr)) <= FLOAT_CONDITION_TOL
    if not ok:
        raise TableauError(f"{where}: {what} does not hold (residual {float(expr):.3e})")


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
    # derived once in __post_init__ (not compared, not hashed: they follow from the strings)
    A_exact: sympy.Matrix = field(init=False, repr=False, compare=False)
    b_exact: sympy.Matrix = field(init=False, repr=False, compare=False)
    c_exact: sympy.Matrix = field(init=False, repr=False, compare=False)
    A_float: np.ndarray = field(init=False, repr=False, compare=False)
    b_float: np.ndarray = field(init=False, repr=False, compare=False)
    c_float: np.ndarray = field(init=False, repr=False, compare=False)
    exact: bool = field(init=False, repr=False, compare=False)
    explicit: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        s, where = len(self.b), f"scheme '{self.id}'"
        if s == 0 or len(self.c) != s or len(self.A) != s or any(len(row) != s for row in self.A):
            raise TableauError(f"{where}: A must be {s} x {s} and c of length {s} (b has {s} entries)")
        if self.paper_lifting not in ("auto", "all"):
            raise TableauError(f"{where}: paper_lifting must be 'auto' or 'all', got {self.paper_lifting!r}")
        A = sympy.Matrix([[_parse(a, where) for a in row] for row in self.A])
        b = sympy.Matrix([_parse(v, where) for v in self.b])
        c = sympy.Matrix([_parse(v, where) for v in self.c])
        exact = not any(e.atoms(sympy.Float) for e in (*A, *b, *c))
        Af, bf, cf = (_frozen([[float(a) for a in A.row(i)] for i in range(s)]), _frozen([float(v) for v in b]),
                      _frozen([float(v) for v in c]))
        for name, val in (("A_exact", A), ("b_exact", b), ("c_exact", c), ("A_float", Af), ("b_float", bf),
                          ("c_float", cf), ("exact", exact), ("explicit", bool(np.all(np.triu(Af) == 0.0)))):
            object.__setattr__(self, name, val)
        for i in range(s):
            _holds(sum(A.row(i)) - c[i], exact, where, f"row sum of A = c at stage {i + 1}")
        _holds(sum(b) - 1, exact, where, "sum(b) = 1")

    @property
    def s(self) -> int:
        return len(self.b)


@dataclass(frozen=True)
class BDF:
    id: str
    name: str
    k: int
    alpha: tuple  # alpha_0 .. alpha_k (alpha_k = 1) as exact expressions
    beta: str     # beta_k: sum_j alpha_j x_{n+j} = h beta_k f(x_{n+k})
    source: str = ""
    alpha_float: np.ndarray = field(init=False, repr=False, compare=False)
    beta_float: float = field(init=False, repr=False, compare=False)

    explicit = False

    def __post_init__(self):
        where = f"scheme '{self.id}'"
        if len(self.alpha) != self.k + 1:
            raise TableauError(f"{where}: alpha must have k + 1 = {self.k + 1} entries, got {len(self.alpha)}")
        alpha = [_parse(a, where) for a in self.alpha]
        beta = _parse(self.beta, where)
        _holds(alpha[-1] - 1, True, where, "alpha_k = 1 (normalized)")
        _holds(sum(alpha), True, where, "sum(alpha) = 0 (consistency)")
        object.__setattr__(self, "alpha_float", _frozen([float(a) for a in alpha]))
        object.__setattr__(self, "beta_float", float(beta))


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
        raise KeyError(f"unknown scheme {short(method_id)}; known: {', '.join(ALL_IDS)}") from None
