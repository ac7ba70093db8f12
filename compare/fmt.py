"""Table cells: how every generated table and progress line writes a number or a mark.

One rule for a value that is not there: None (a check that did not run, a case without that number) and
NaN (what a failed solve leaves in a float) are both written as DASH, so a table never shows "None" or
"nan" and a missing number looks the same in every table. The formats are plain `format` specs; a table
that writes its cells otherwise (the analysis' em dash, the study's ASCII marks) says so with `empty`,
`yes` and `no`, so its output stays as it is.
"""
from __future__ import annotations

import math
import numbers

DASH = "-"
CHECK, CROSS = "✓", "×"


def missing(v) -> bool:
    """None, or a NaN: no number to show."""
    return v is None or (isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isnan(v))


def num(v, spec: str, empty: str = DASH) -> str:
    """`v` in the format spec `spec` (".3g", ".6f", ...), or `empty`."""
    return empty if missing(v) else format(v, spec)


def sci(v, digits: int = 2, empty: str = DASH) -> str:
    """Exponent format with `digits` after the point: 1.38e-04."""
    return num(v, f".{digits}e", empty)


def fixed(v, digits: int = 3, empty: str = DASH) -> str:
    """Fixed-point with `digits` after the point: 2.737."""
    return num(v, f".{digits}f", empty)


def mark(v, yes: str = CHECK, no: str = CROSS, empty: str = DASH) -> str:
    """A pass/fail mark: `yes` for a true value, `no` for a false one, `empty` for none."""
    return empty if missing(v) else (yes if v else no)
