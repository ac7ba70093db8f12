"""The paper's Table I marks, kept only to print a cell-by-cell comparison with our measured marks.

Columns: (min-fuel Optim, min-fuel OL, max-fuel Optim, max-fuel OL, max-fuel Ref OL).
"""
TABLE1 = {
    "bdf4": (False, False, False, False, False),
    "bdf6": (False, False, False, False, False),
    "trapezoidal": (False, False, False, False, False),
    "rk38": (True, True, False, False, False),
    "rk4": (True, True, False, True, False),
    "dopri5": (True, True, False, False, False),
    "rk6": (True, True, True, True, True),
    "avf2": (False, False, False, False, False),
    "avf3": (False, False, False, False, False),
    "gl1": (False, False, False, False, False),
    "trbdf2": (False, False, False, False, False),
    "gl2": (True, True, True, True, True),
    "lobatto3a": (True, True, False, True, True),
    "gl3": (True, True, True, True, True),
}
# Left half of Table I as printed (Type, Order, Stages, Symplectic, A-stable, Vars, NNZ).
PROPERTIES = {
    "bdf4": ("Implicit", 4, 1, False, False, 253, 4091),
    "bdf6": ("Implicit", 6, 1, False, False, 253, 4425),
    "trapezoidal": ("Implicit", 2, 1, False, True, 253, 4542),
    "rk38": ("Explicit", 4, 4, False, False, 253, 5041),
    "rk4": ("Explicit", 4, 4, False, False, 253, 5041),
    "dopri5": ("Explicit", 5, 6, False, False, 253, 5041),
    "rk6": ("Explicit", 6, 7, False, False, 253, 5041),
    "avf2": ("Implicit", 2, 2, True, True, 253, 5858),     # paper: "structure-preserving" (*)
    "avf3": ("Implicit", 2, 3, True, True, 253, 5858),     # paper: "structure-preserving" (*)
    "gl1": ("Implicit", 2, 1, True, True, 253, 5858),
    "trbdf2": ("Implicit", 2, 2, False, True, 449, 7552),
    "gl2": ("Implicit", 4, 2, True, True, 645, 15526),
    "lobatto3a": ("Implicit", 4, 3, False, True, 841, 24318),
    "gl3": ("Implicit", 6, 3, True, True, 841, 27258),
}
COLUMNS = ("min_fuel.optim", "min_fuel.ol", "max_fuel.optim", "max_fuel.ol", "max_fuel.ref_ol")
